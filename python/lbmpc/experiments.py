"""The paper reproduction (Sec. IV): three controllers on the actual plant at each uncertainty level and seed.

For each level and seed: the actual plant (nominal parameters perturbed by ``level`` with that seed), the paper's
data set and LSTM (``lbmpc.learning.fit``), then LB-MPC (nominal model + that LSTM), nominal MPC (same settings, no
LSTM) and the decoupled feedback baseline, each run for ``duration`` seconds on the actual plant with torque noise,
the same noise sequence for all three, on the default circle and on the held-out lemniscate (never used to tune
anything). The three controllers get the same state and input reference along each trajectory: by default the
``feasible_reference`` of the nominal model (computed once, offline; the MPCs' state and increment reference, the
feedback baseline's feedforward and LQR set point), or the rigid inverse kinematics and rigid inverse dynamics
(``reference = "rigid"``, modes at rest; the paper's decoupled design). Metrics: tip RMSE of eq. (26) in x, y and
combined, and the input and timing statistics.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import time
import tomllib
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

CONTROLLERS = ("lbmpc", "mpc", "feedback")
TRAJECTORIES = ("default", "heldout")
TIMING_FIELDS = ("step_us_mean", "step_us_p99")
FIT_TABLES = ("plant", "data", "model", "training")


@dataclass(frozen=True)
class ExperimentConfig:
    """[experiment] table: what is run."""

    levels: tuple[float, ...] = (0.2, 0.4)
    seeds: int = 1  # seeds 0 .. seeds-1: perturbation signs, data noise, weight init
    duration: float = 20.0  # length of the reference trajectories [s]
    run_time: float = 20.0  # closed-loop run [s]: the first run_time seconds of the references (<= duration)
    noise_variance: float = 0.2  # joint-torque noise variance in the closed loop [(N m)^2]
    noise_seed_offset: int = 1000  # closed-loop noise seed = seed + offset (independent of the data's noise)
    circle_radius: float = 0.2  # default trajectory [m]
    lemniscate_depth: float = 0.25  # held-out trajectory: inward extent [m]
    lemniscate_width: float = 0.12  # held-out trajectory: lateral extent [m]
    reference: str = "feasible"  # state/input reference of all three controllers: "feasible" or "rigid"

    def __post_init__(self) -> None:
        object.__setattr__(self, "levels", tuple(float(v) for v in self.levels))
        if not self.levels:
            raise ValueError("levels: expected at least one uncertainty level")
        for level in self.levels:
            if not 0.0 <= level < 1.0:
                raise ValueError(f"levels: expected values in [0, 1), got {level}")
        if isinstance(self.seeds, bool) or not isinstance(self.seeds, int) or self.seeds < 1:
            raise ValueError(f"seeds: expected an integer >= 1, got {self.seeds!r}")
        if not 0.0 < self.run_time <= self.duration:
            raise ValueError(f"run_time: expected a value in (0, duration = {self.duration}], got {self.run_time!r}")
        for name in ("duration", "circle_radius", "lemniscate_depth", "lemniscate_width"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"{name}: expected a finite value > 0, got {value!r}")
        if self.reference not in ("feasible", "rigid"):
            raise ValueError(f"reference: expected 'feasible' or 'rigid', got {self.reference!r}")
        if not self.noise_variance >= 0.0:
            raise ValueError(f"noise_variance: expected a value >= 0, got {self.noise_variance!r}")


@dataclass(frozen=True)
class ReproduceConfig:
    """Everything `lbmpc reproduce` runs: the fit settings, the MPC and feedback settings, the experiment."""

    fit: Any  # lbmpc.learning.FitConfig (uncertainty and seed are set per run)
    mpc: dict
    feedback: dict
    experiment: ExperimentConfig

    def as_dict(self) -> dict:
        return {
            "fit": asdict(self.fit),
            "mpc": self.mpc,
            "feedback": self.feedback,
            "experiment": asdict(self.experiment),
        }


QUICK = {
    "fit": {"hidden": 16, "layers": 1, "epochs": 1, "duration": 30.0, "batch_size": 64, "threads": 1},
    "experiment": {"levels": (0.2,), "run_time": 3.0},
}


def load_config(path: str | os.PathLike | None = None, *, quick: bool = False, levels=None, seeds=None):
    """Read a reproduce config (TOML: [plant] [data] [model] [training] for the fit, [mpc], [feedback],
    [experiment]); every table is optional and defaults to the paper's values. ``quick`` shrinks the network and
    the runs (the tests use it); explicit ``levels`` / ``seeds`` override the file."""
    from lbmpc import MpcSettings
    from lbmpc.baselines import FeedbackSettings
    from lbmpc.learning import FitConfig

    document: dict = {}
    if path is not None:
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"--config: no such file: {path}")
        try:
            document = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as error:
            raise ValueError(f"{path}: invalid TOML: {error}") from error
    known = {*FIT_TABLES, "mpc", "feedback", "experiment"}
    for table, entries in document.items():
        if table not in known or not isinstance(entries, dict):
            raise ValueError(f"{path}: unknown table [{table}] (expected one of {', '.join(sorted(known))})")
    fit_values: dict = {}
    fit_fields = {f.name for f in fields(FitConfig)}
    for table in FIT_TABLES:
        for key, value in document.get(table, {}).items():
            if key not in fit_fields:
                raise ValueError(f"{path}: unknown setting '{key}' in [{table}]")
            fit_values[key] = value
    experiment_values = dict(document.get("experiment", {}))
    known_experiment = {f.name for f in fields(ExperimentConfig)}
    for key in experiment_values:
        if key not in known_experiment:
            raise ValueError(f"{path}: unknown setting '{key}' in [experiment]")
    if quick:
        fit_values.update(QUICK["fit"])
        experiment_values.update(QUICK["experiment"])
    if levels is not None:
        experiment_values["levels"] = tuple(levels)
    if seeds is not None:
        experiment_values["seeds"] = seeds
    mpc = dict(document.get("mpc", {}))
    feedback = dict(document.get("feedback", {}))
    try:
        MpcSettings(**mpc).validate()  # unknown keys and bad values fail here, before any work
    except TypeError as error:
        raise ValueError(f"{path}: [mpc]: {error}") from error
    known_feedback = {f.name for f in fields(FeedbackSettings)}
    for key in feedback:
        if key not in known_feedback:
            raise ValueError(f"{path}: unknown setting '{key}' in [feedback]")
    FeedbackSettings(**feedback).validate()
    return ReproduceConfig(
        fit=FitConfig(**fit_values), mpc=mpc, feedback=feedback, experiment=ExperimentConfig(**experiment_values)
    )


def trajectories(config: ReproduceConfig, L1: float, L2: float) -> dict[str, np.ndarray]:
    from lbmpc.reference import circle_reference, lemniscate_reference

    e, dt = config.experiment, config.fit.dt
    return {
        "default": circle_reference(e.duration, dt, e.circle_radius, L1, L2),
        "heldout": lemniscate_reference(e.duration, dt, e.lemniscate_depth, e.lemniscate_width, L1, L2),
    }


def run_level_seed(config: ReproduceConfig, level: float, seed: int, out_dir: Path, progress: bool = True) -> dict:
    """Fit the LSTM for one actual plant, then run the three controllers on both trajectories."""
    from lbmpc import ArmParams, Controller, FlexibleArm, Lstm, MpcSettings
    from lbmpc.baselines import FeedbackController, FeedbackSettings
    from lbmpc.closed_loop import FeedbackPolicy, MpcPolicy, run_closed_loop
    from lbmpc.feasible_reference import feasible_reference
    from lbmpc.learning import fit
    from lbmpc.plant import ActualPlant

    fit_config = replace(config.fit, uncertainty=level, seed=seed)
    fit_dir = out_dir / "fits" / f"level_{level:g}_seed_{seed}"
    fitted = fit(fit_config, fit_dir, progress=progress)
    lstm = Lstm.load(str(fitted.model_path))

    nominal_params = ArmParams(n_modes=fit_config.n_modes)
    nominal = FlexibleArm(nominal_params)
    actual_params = nominal_params.perturbed(level, seed)
    mpc_settings = MpcSettings(**{"dt": fit_config.dt, **config.mpc})
    feedback_settings = FeedbackSettings(**{"dt": fit_config.dt, **config.feedback})
    e = config.experiment
    runs: dict = {}
    for name, reference in trajectories(config, nominal_params.L1, nominal_params.L2).items():
        used_reference, feasible = reference, None
        if e.reference == "feasible":
            # Over the samples the run uses (its steps plus one horizon) and 2 s more, so that the end of the
            # optimized motion (brought to rest) does not shape the part the controllers see.
            used = min(
                len(reference),
                round(e.run_time / fit_config.dt) + mpc_settings.horizon + round(2.0 / fit_config.dt) + 1,
            )
            used_reference = reference[:used]
            feasible = feasible_reference(
                nominal, used_reference, fit_config.dt, substeps=mpc_settings.substeps, u_max=mpc_settings.u_max,
                du_max=mpc_settings.du_max,
            )  # fmt: skip
        policies = {
            "lbmpc": MpcPolicy(
                Controller(nominal=nominal, settings=mpc_settings, residual=lstm), used_reference, feasible
            ),
            "mpc": MpcPolicy(Controller(nominal=nominal, settings=mpc_settings), used_reference, feasible),
            "feedback": FeedbackPolicy(FeedbackController(nominal, used_reference, feedback_settings, feasible)),
        }
        runs[name] = {}
        for controller, policy in policies.items():
            plant = ActualPlant(
                actual_params,
                dt=fit_config.dt,
                noise_variance=e.noise_variance,
                seed=seed + e.noise_seed_offset,
                substeps=fit_config.substeps,
            )
            label = f"{controller:8s} level {level:g} seed {seed} {name}"
            runs[name][controller] = run_closed_loop(
                policy, plant, reference, progress=progress, label=label, steps=round(e.run_time / fit_config.dt)
            )
    return {"fit": fitted, "runs": runs}


def _mean_entry(per_seed: list[dict]) -> dict:
    entry: dict = {}
    for key in per_seed[0]:
        if key == "seed":
            continue
        values = [m[key] for m in per_seed]
        if isinstance(values[0], bool):
            entry[key] = any(values)
        elif isinstance(values[0], int):
            entry[key] = int(sum(values))
        else:
            entry[key] = float(np.mean(values))
    entry["per_seed"] = per_seed
    return entry


def git_revision() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True,
            cwd=Path(__file__).resolve().parent,
        ).stdout.strip()  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def reproduce(config: ReproduceConfig, out_dir: str | os.PathLike, progress: bool = True) -> dict:
    """Run everything, write results.json, the figures and report.md into out_dir; return the results."""
    from lbmpc import plots

    start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    e = config.experiment
    per_seed: dict = {t: {f"{lv:g}": {c: [] for c in CONTROLLERS} for lv in e.levels} for t in TRAJECTORIES}
    examples: dict = {t: {} for t in TRAJECTORIES}  # the first seed's runs, for the figures
    fit_metrics: dict = {}
    for level in e.levels:
        for seed in range(e.seeds):
            outcome = run_level_seed(config, level, seed, out, progress)
            fit_metrics.setdefault(f"{level:g}", []).append(
                {
                    "seed": seed,
                    "test_loss": outcome["fit"].metrics["test_loss"][-1],
                    "r2": outcome["fit"].metrics["test"]["r2"],
                }
            )
            if level == e.levels[0] and seed == 0:
                shutil.copyfile(outcome["fit"].figure_path, out / "fig5_residuals.png")
            for trajectory, runs in outcome["runs"].items():
                for controller, result in runs.items():
                    per_seed[trajectory][f"{level:g}"][controller].append({"seed": seed, **result.metrics()})
                if seed == 0:
                    examples[trajectory][f"{level:g}"] = runs
    results = {
        "config": config.as_dict(),
        "levels": {lv: {c: _mean_entry(v[c]) for c in CONTROLLERS} for lv, v in per_seed["default"].items()},
        "heldout": {lv: {c: _mean_entry(v[c]) for c in CONTROLLERS} for lv, v in per_seed["heldout"].items()},
        "fit": fit_metrics,
        "git_revision": git_revision(),
    }
    figures = {
        "fig5": "fig5_residuals.png",
        "fig6": plots.plot_tracking_errors(examples["default"], out / "fig6_tracking_error.png").name,
        "fig7": plots.plot_torques(examples["default"], out / "fig7_torques.png").name,
        "fig8": plots.plot_rmse_levels(results, out / "fig8_rmse.png").name,
        "tip_paths": plots.plot_tip_paths(examples, out / "tip_paths.png").name,
    }
    results["figures"] = figures
    results["wall_time_s"] = time.perf_counter() - start
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    (out / "report.md").write_text(report_markdown(results))
    return results


def report_markdown(results: dict) -> str:
    """The results table, the figures, the config and seeds, the wall time and the git revision."""
    e = results["config"]["experiment"]
    lines = [
        "# lbmpc reproduce: report",
        "",
        f"git revision `{results['git_revision']}`, wall time {results['wall_time_s']:.0f} s, "
        f"levels {e['levels']}, seeds 0..{e['seeds'] - 1}, closed-loop runs of {e['run_time']} s (of {e['duration']} s "
        f"references) with torque noise "
        f"variance {e['noise_variance']} (noise seed = seed + {e['noise_seed_offset']}).",
        "",
    ]
    names = {"lbmpc": "LB-MPC", "mpc": "nominal MPC", "feedback": "feedback (FF + LQR)"}
    for key, title in (("levels", "default trajectory (circle)"), ("heldout", "held-out trajectory (lemniscate)")):
        lines += [
            f"## Tip tracking, {title}",
            "",
            "| level | controller | RMSE [mm] | RMSE x [mm] | RMSE y [mm] | max err [mm] | max abs u [N m] | "
            "max abs du [N m] | step mean [us] | step p99 [us] | QP fallbacks |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for level, entry in results[key].items():
            for c in CONTROLLERS:
                m = entry[c]
                cells = [
                    level,
                    names[c],
                    *(f"{1e3 * m[k]:.2f}" for k in ("rmse", "rmse_x", "rmse_y", "max_err")),
                    f"{m['max_abs_u']:.2f}",
                    f"{m['max_abs_du']:.3f}",
                    f"{m['step_us_mean']:.0f}",
                    f"{m['step_us_p99']:.0f}",
                    str(m["qp_failures"]),
                ]
                lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    lines += ["## Figures", ""]
    for name, file in results["figures"].items():
        lines += [f"![{name}]({file})", ""]
    lines += ["## Config", "", "```json", json.dumps(results["config"], indent=2), "```", ""]
    return "\n".join(lines)


def strip_timings(results: dict) -> dict:
    """A copy of results without the wall-clock fields (for comparing runs)."""

    def strip(value):
        if isinstance(value, dict):
            return {k: strip(v) for k, v in value.items() if k not in (*TIMING_FIELDS, "wall_time_s")}
        if isinstance(value, list):
            return [strip(v) for v in value]
        return value

    return strip(results)
