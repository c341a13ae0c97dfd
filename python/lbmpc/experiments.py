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
import os
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np

from lbmpc.config import Config, load

CONTROLLERS = ("lbmpc", "mpc", "feedback")
TRAJECTORIES = ("default", "heldout")
TIMING_FIELDS = ("step_us_mean", "step_us_p99")


# `lbmpc reproduce --quick`: a small network and short runs, one level (the tests use it).
QUICK = {
    "model": {"hidden": 16, "layers": 1},
    "training": {"epochs": 1, "batch_size": 64, "threads": 1},
    "data": {"duration": 30.0},
    "experiment": {"levels": (0.2,), "run_time": 3.0},
}


def load_config(path: str | os.PathLike | None = None, *, quick: bool = False, levels=None, seeds=None) -> Config:
    """The reproduce config of a TOML file (``lbmpc.config``; None: the paper's values). ``quick`` shrinks the
    network and the runs; explicit ``levels`` / ``seeds`` override the file."""
    overrides = {table: dict(values) for table, values in QUICK.items()} if quick else {}
    experiment = overrides.setdefault("experiment", {})
    if levels is not None:
        experiment["levels"] = tuple(levels)
    if seeds is not None:
        experiment["seeds"] = seeds
    return load(path, overrides)


def trajectories(config: Config, L1: float, L2: float) -> dict[str, np.ndarray]:
    from lbmpc.reference import circle_reference, lemniscate_reference

    e, dt = config.experiment, config.data.dt
    return {
        "default": circle_reference(e.duration, dt, e.circle_radius, L1, L2),
        "heldout": lemniscate_reference(e.duration, dt, e.lemniscate_depth, e.lemniscate_width, L1, L2),
    }


def run_level_seed(config: Config, level: float, seed: int, out_dir: Path, progress: bool = True) -> dict:
    """Fit the LSTM for one actual plant, then run the three controllers on both trajectories."""
    from lbmpc import ArmParams, Controller, FlexibleArm, Lstm
    from lbmpc.baselines import FeedbackController
    from lbmpc.closed_loop import FeedbackPolicy, MpcPolicy, run_closed_loop
    from lbmpc.feasible_reference import feasible_reference
    from lbmpc.learning import fit
    from lbmpc.plant import ActualPlant

    run_config = config.with_values({"plant": {"uncertainty": level}, "training": {"seed": seed}})
    fit_dir = out_dir / "fits" / f"level_{level:g}_seed_{seed}"
    fitted = fit(run_config, fit_dir, progress=progress)
    lstm = Lstm.load(str(fitted.model_path))

    nominal_params = ArmParams(n_modes=config.plant.n_modes)
    nominal = FlexibleArm(nominal_params)
    actual_params = nominal_params.perturbed(level, seed)
    mpc_settings = config.mpc_settings()
    feedback_settings = config.feedback_settings()
    e, dt, substeps = config.experiment, config.data.dt, config.plant.substeps
    runs: dict = {}
    for name, reference in trajectories(config, nominal_params.L1, nominal_params.L2).items():
        used_reference, feasible = reference, None
        if e.reference == "feasible":
            # Over the samples the run uses (its steps plus one horizon) and 2 s more, so that the end of the
            # optimized motion (brought to rest) does not shape the part the controllers see.
            used = min(
                len(reference),
                round(e.run_time / dt) + mpc_settings.horizon + round(2.0 / dt) + 1,
            )
            used_reference = reference[:used]
            feasible = feasible_reference(
                nominal, used_reference, dt, substeps=mpc_settings.substeps, u_max=mpc_settings.u_max,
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
                dt=dt,
                noise_variance=e.noise_variance,
                seed=seed + e.noise_seed_offset,
                substeps=substeps,
            )
            label = f"{controller:8s} level {level:g} seed {seed} {name}"
            runs[name][controller] = run_closed_loop(
                policy, plant, reference, progress=progress, label=label, steps=round(e.run_time / dt)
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


def reproduce(config: Config, out_dir: str | os.PathLike, progress: bool = True) -> dict:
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
