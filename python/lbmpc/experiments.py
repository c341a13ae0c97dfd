"""The paper reproduction (Sec. IV) and its judge: LB-MPC against nominal MPC, feedback and the oracle.

For each level and seed: the actual plant (nominal parameters perturbed by ``level`` with that seed), the learned
model of the config's recipe (``lbmpc.learned_model.learn``: the paper's data set and LSTM by default), then four
controllers, each run for ``run_time`` seconds on the actual plant with the same torque-noise sequence, on the default
circle and on the held-out figure eight (never used to tune anything), or, with [experiment] trajectories =
"validation", on random validation paths (to choose a recipe without the evaluation paths):

- ``lbmpc``: the MPC with the learned prediction model; its reference motion is the nominal model's or, with
  [experiment] lbmpc_reference = "model", its own model's (``feasible_reference`` of the learned model);
- ``mpc``: the same MPC with the nominal model and the nominal reference motion;
- ``feedback``: the decoupled feedback baseline on the nominal reference motion;
- ``oracle``: the same MPC with the actual plant's own model and reference motion: a lower bound of what this
  controller can do with a perfect model, not a competitor.

With [experiment] reference = "rigid" every controller uses the rigid inverse kinematics (modes at rest) instead of
a reference motion (the paper's decoupled design). Metrics: tip RMSE of eq. (26), the input and timing statistics,
and the gap closure of LB-MPC, ``gap_closed = (rmse_mpc - rmse_lbmpc) / (rmse_mpc - rmse_oracle)`` (1: as good as
the oracle, 0: no better than nominal MPC), per seed and as a mean.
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

CONTROLLERS = ("lbmpc", "mpc", "feedback", "oracle")
TRAJECTORIES = ("default", "heldout")
TIMING_FIELDS = ("step_us_mean", "step_us_p99")


# `lbmpc reproduce --quick`: a small network and short runs, one level (the tests use it).
QUICK = {
    "model": {"hidden": 16, "layers": 1},
    "training": {"epochs": 1, "batch_size": 64, "threads": 1},
    "data": {"duration": 30.0, "training_paths": 1},
    "experiment": {"levels": (0.2,), "run_time": 3.0, "validation_paths": 1},
}


def load_config(path: str | os.PathLike | None = None, *, quick: bool = False, levels=None, seeds=None,
                overrides=None) -> Config:  # fmt: skip
    """The reproduce config of a TOML file (``lbmpc.config``; None: the paper's values). ``quick`` shrinks the
    network and the runs; explicit ``levels`` / ``seeds`` and ``overrides`` ({table: {key: value}}) replace the
    file's values."""
    merged = {table: dict(values) for table, values in QUICK.items()} if quick else {}
    for table, values in (overrides or {}).items():
        merged.setdefault(table, {}).update(values)
    experiment = merged.setdefault("experiment", {})
    if levels is not None:
        experiment["levels"] = tuple(levels)
    if seeds is not None:
        experiment["seeds"] = seeds
    return load(path, merged)


def trajectories(config: Config, seed: int, L1: float, L2: float) -> dict[str, np.ndarray]:
    """The paths the controllers run on: the evaluation paths, or [experiment] validation_paths random paths."""
    from lbmpc import ArmParams, FlexibleArm
    from lbmpc.data_sources import VALIDATION_SEED_OFFSET, evaluation_paths, random_paths

    if config.experiment.trajectories == "evaluation":
        return evaluation_paths(config, L1, L2)
    arm = FlexibleArm(ArmParams(n_modes=config.plant.n_modes))
    paths = random_paths(config, arm, config.experiment.validation_paths, VALIDATION_SEED_OFFSET + seed)
    return {f"validation_{i}": path for i, path in enumerate(paths)}


def _reference_quality(tracker) -> dict | None:
    """How the motion a tracker tracks follows its path, and whether it is the fallback (PathTracker)."""
    motion = tracker.motion
    if motion is None:
        return None
    return {
        "fallback_used": bool(tracker.fallback_used),
        "tip_rmse": float(motion.tip_rmse),
        "max_tip_error": float(getattr(motion, "max_tip_error", np.nan)),
        "bound_active_samples": int(getattr(motion, "bound_active_samples", 0)),
        "iterations": int(motion.iterations),
    }


def run_level_seed(config: Config, level: float, seed: int, out_dir: Path, progress: bool = True) -> dict:
    """Learn the model of one actual plant, then run the four controllers on every trajectory."""
    from lbmpc import ArmParams, FlexibleArm
    from lbmpc.baselines import FeedbackController
    from lbmpc.closed_loop import FeedbackPolicy, TrackerPolicy, run_closed_loop
    from lbmpc.learned_model import learn
    from lbmpc.plant import ActualPlant
    from lbmpc.tracking import REST_AFTER_PATH, PathTracker

    model = learn(config, level, seed, out_dir / "fits" / f"level_{level:g}_seed_{seed}", progress)
    nominal_params = ArmParams(n_modes=config.plant.n_modes)
    nominal = FlexibleArm(nominal_params)
    actual = FlexibleArm(nominal_params.perturbed(level, seed))
    settings = config.mpc_settings()
    e, dt = config.experiment, config.data.dt
    kind = "model" if e.reference == "feasible" else "rigid"
    steps = round(e.run_time / dt)
    runs: dict = {}
    references: dict = {}
    for name, path in trajectories(config, seed, nominal_params.L1, nominal_params.L2).items():
        # The part of the path a run uses, one horizon and 2 s more: the motion's own end (brought to rest) must not
        # shape what the controllers see.
        used = path[: min(len(path), steps + settings.horizon + round(REST_AFTER_PATH / dt) + 1)]
        mpc = PathTracker(nominal, used, settings, reference=kind)
        trackers = {
            "lbmpc": model.tracker(used, settings, config, nominal_motion=mpc.motion),
            "mpc": mpc,
            "oracle": PathTracker(actual, used, settings, reference=kind, alternative_start=_inputs(mpc.motion)),
        }
        feedback = FeedbackController(nominal, mpc.targets, config.feedback_settings(), mpc.motion)
        policies = {
            "lbmpc": TrackerPolicy(trackers["lbmpc"]),
            "mpc": TrackerPolicy(mpc),
            "feedback": FeedbackPolicy(feedback),
            "oracle": TrackerPolicy(trackers["oracle"]),
        }
        references[name] = {c: _reference_quality(t) for c, t in trackers.items()}
        runs[name] = {}
        for controller, policy in policies.items():
            plant = ActualPlant(actual.params, dt=dt, noise_variance=e.noise_variance, seed=seed + e.noise_seed_offset,
                                substeps=config.plant.substeps)  # fmt: skip
            label = f"{controller:8s} level {level:g} seed {seed} {name}"
            runs[name][controller] = run_closed_loop(
                policy, plant, path, progress=progress, label=label, steps=min(steps, len(path) - 1)
            )
    return {"model": model, "runs": runs, "references": references}


def _inputs(motion):
    """The inputs of a reference motion (None for the rigid reference)."""
    return None if motion is None else motion.inputs


def gap_closed(rmse_lbmpc: float, rmse_mpc: float, rmse_oracle: float) -> float | None:
    """(rmse_mpc - rmse_lbmpc) / (rmse_mpc - rmse_oracle); None when nominal MPC is as good as the oracle (within
    1 um), where the gap to close is no larger than the noise of the runs."""
    gap = rmse_mpc - rmse_oracle
    return float((rmse_mpc - rmse_lbmpc) / gap) if gap > 1e-6 else None


def _mean_entry(per_seed: list[dict]) -> dict:
    entry: dict = {}
    for key in per_seed[0]:
        if key in ("seed", "path", "gap_closed"):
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


def _fit_summary(seed: int, metrics: dict) -> dict:
    """The fit's figures per seed: the kind, R^2 of the residual against its noise-free part, the wall time."""
    noise_free = metrics.get("test_vs_noise_free_residual") or metrics.get("in_sample_vs_noise_free_residual") or {}
    summary = {"seed": seed, "kind": metrics.get("kind"), "r2_vs_noise_free": noise_free.get("r2"),
               "wall_time_s": metrics.get("wall_time_s")}  # fmt: skip
    if "test_loss" in metrics:
        summary["test_loss"] = metrics["test_loss"][-1]
        summary["r2"] = metrics["test"]["r2"]
    if "log_ratios" in metrics:
        summary["log_ratios"] = metrics["log_ratios"]
    return summary


def _gap_summary(per_seed_lbmpc: list[dict], per_seed_mpc: list[dict]) -> dict:
    """Mean, spread and count of the gap closure over the runs, and how often LB-MPC beats nominal MPC."""
    gaps = [m["gap_closed"] for m in per_seed_lbmpc]
    ratios = np.array([a["rmse"] / b["rmse"] for a, b in zip(per_seed_lbmpc, per_seed_mpc, strict=True)])
    defined = np.array([g for g in gaps if g is not None])

    def stat(f):
        return float(f(defined)) if len(defined) else None

    return {
        "mean": stat(np.mean),
        "std": stat(np.std),
        "min": stat(np.min),
        "max": stat(np.max),
        "per_seed": gaps,
        "runs": len(gaps),
        "lbmpc_beats_mpc": int(np.sum(ratios < 1.0)),
        "worst_lbmpc_over_mpc": float(np.max(ratios)),
    }


def _table(per_run: dict) -> dict:
    """{level: {controller: mean entry with per_seed}, "gap_closed": summary} from per-run metrics."""
    table = {}
    for level, by_controller in per_run.items():
        entry = {c: _mean_entry(runs) for c, runs in by_controller.items()}
        entry["gap_closed"] = _gap_summary(by_controller["lbmpc"], by_controller["mpc"])
        entry["lbmpc"]["gap_closed"] = entry["gap_closed"]["mean"]
        table[level] = entry
    return table


def reproduce(config: Config, out_dir: str | os.PathLike, progress: bool = True) -> dict:
    """Run everything, write results.json, the figures and report.md into out_dir; return the results."""
    from lbmpc import plots

    start = time.perf_counter()
    revision = git_revision()  # of the code that runs, not of a checkout changed meanwhile
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    e = config.experiment
    # table ("levels": the circle, "heldout": the figure eight, "validation": random paths) -> level -> controller
    table_of = {"default": "levels", "heldout": "heldout"}
    per_run: dict = {}
    examples: dict = {}  # the first seed's runs of each trajectory, for the figures
    fit_metrics: dict = {}
    references: dict = {}
    for level in e.levels:
        lv = f"{level:g}"
        for seed in range(e.seeds):
            outcome = run_level_seed(config, level, seed, out, progress)
            model = outcome["model"]
            fit_metrics.setdefault(lv, []).append(_fit_summary(seed, model.metrics))
            references.setdefault(lv, []).append({"seed": seed, **outcome["references"]})
            if level == e.levels[0] and seed == 0 and model.figure is not None:
                shutil.copyfile(model.figure, out / "fig5_residuals.png")
            for trajectory, runs in outcome["runs"].items():
                metrics = {c: r.metrics() for c, r in runs.items()}
                metrics["lbmpc"]["gap_closed"] = gap_closed(
                    metrics["lbmpc"]["rmse"], metrics["mpc"]["rmse"], metrics["oracle"]["rmse"]
                )
                table = table_of.get(trajectory, "validation")
                for controller, m in metrics.items():
                    entry = {"seed": seed, **({"path": trajectory} if table == "validation" else {}), **m}
                    per_run.setdefault(table, {}).setdefault(lv, {}).setdefault(controller, []).append(entry)
                if seed == 0:
                    examples.setdefault(trajectory, {})[lv] = runs
    results = {
        "config": config.as_dict(),
        **{table: _table(runs) for table, runs in per_run.items()},
        "fit": fit_metrics,
        "references": references,
        "git_revision": revision,
    }
    shown = {t: examples[t] for t in list(examples)[:2]}
    first = next(iter(shown))
    figures = {
        "fig5": "fig5_residuals.png",
        "fig6": plots.plot_tracking_errors(shown[first], out / "fig6_tracking_error.png").name,
        "fig7": plots.plot_torques(shown[first], out / "fig7_torques.png").name,
        "fig8": plots.plot_rmse_levels(results, out / "fig8_rmse.png").name,
        "tip_paths": plots.plot_tip_paths(shown, out / "tip_paths.png").name,
    }
    results["figures"] = figures
    results["wall_time_s"] = time.perf_counter() - start
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    (out / "report.md").write_text(report_markdown(results))
    return results


TABLE_TITLES = {
    "levels": "default trajectory (circle)",
    "heldout": "held-out trajectory (figure eight)",
    "validation": "random validation paths (for choosing a recipe)",
}
CONTROLLER_NAMES = {
    "lbmpc": "LB-MPC",
    "mpc": "nominal MPC",
    "feedback": "feedback (FF + LQR)",
    "oracle": "oracle MPC (lower bound)",
}


def _number(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.2f}"


def report_markdown(results: dict) -> str:
    """The results tables (with the gap closure), the figures, the config and seeds, the wall time, the revision."""
    from lbmpc.tracking import FALLBACK_TOLERANCE

    e, m = results["config"]["experiment"], results["config"]["model"]
    lines = [
        "# lbmpc reproduce: report",
        "",
        f"git revision `{results['git_revision']}`, wall time {results['wall_time_s']:.0f} s, "
        f"levels {e['levels']}, seeds 0..{e['seeds'] - 1}, closed-loop runs of {e['run_time']} s (of {e['duration']} s "
        f"references) with torque noise "
        f"variance {e['noise_variance']} (noise seed = seed + {e['noise_seed_offset']}). Learned model: "
        f"{m['kind']} from {results['config']['data']['source']} data; LB-MPC reference: {e['lbmpc_reference']} "
        f"motion. The oracle MPC has the actual plant's model and reference motion: a lower bound, not a competitor.",
        "",
        "Gap closure G = (RMSE nominal MPC - RMSE LB-MPC) / (RMSE nominal MPC - RMSE oracle): 1 is as good as the "
        "oracle, 0 no better than nominal MPC, < 0 worse.",
        "",
    ]
    motions = [
        run["lbmpc"]
        for per_seed in results.get("references", {}).values()
        for entry in per_seed
        for run in entry.values()
        if isinstance(run, dict) and run.get("lbmpc")
    ]
    if e["lbmpc_reference"] == "model" and motions:
        fallbacks = sum(motion.get("fallback_used", False) for motion in motions)
        lines += [
            f"LB-MPC tracked the nominal arm's motion instead of its own model's (PathTracker's fallback: the model's "
            f"motion more than {1e3 * FALLBACK_TOLERANCE:g} mm RMSE farther from the path) in {fallbacks} of "
            f"{len(motions)} runs.",
            "",
        ]
    for key, title in TABLE_TITLES.items():
        if key not in results:
            continue
        lines += [
            f"## Tip tracking, {title}",
            "",
            "| level | G mean (min .. max) | LB-MPC beats nominal MPC | worst LB-MPC / nominal MPC |",
            "|---|---|---|---|",
        ]
        for level, entry in results[key].items():
            g = entry["gap_closed"]
            lines.append(
                f"| {level} | {_number(g['mean'])} ({_number(g['min'])} .. {_number(g['max'])}) | "
                f"{g['lbmpc_beats_mpc']} of {g['runs']} | {g['worst_lbmpc_over_mpc']:.2f} |"
            )
        lines += [
            "",
            "| level | controller | RMSE [mm] | RMSE x [mm] | RMSE y [mm] | max err [mm] | max abs u [N m] | "
            "max abs du [N m] | step mean [us] | step p99 [us] | QP fallbacks |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for level, entry in results[key].items():
            for c in CONTROLLERS:
                mc = entry[c]
                cells = [
                    level,
                    CONTROLLER_NAMES[c],
                    *(f"{1e3 * mc[k]:.2f}" for k in ("rmse", "rmse_x", "rmse_y", "max_err")),
                    f"{mc['max_abs_u']:.2f}",
                    f"{mc['max_abs_du']:.3f}",
                    f"{mc['step_us_mean']:.0f}",
                    f"{mc['step_us_p99']:.0f}",
                    str(mc["qp_failures"]),
                ]
                lines.append("| " + " | ".join(cells) + " |")
        lines += ["", "Per seed, tip RMSE [mm] LB-MPC / nominal MPC / oracle and G:", ""]
        for level, entry in results[key].items():
            rows = zip(entry["lbmpc"]["per_seed"], entry["mpc"]["per_seed"], entry["oracle"]["per_seed"], strict=True)
            cells = [
                f"seed {a['seed']}{' ' + a['path'] if 'path' in a else ''}: {1e3 * a['rmse']:.2f} / "
                f"{1e3 * b['rmse']:.2f} / {1e3 * c['rmse']:.2f}, G {_number(a['gap_closed'])}"
                for a, b, c in rows
            ]
            lines.append(f"- level {level}: " + "; ".join(cells))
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
