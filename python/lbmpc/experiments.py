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
# Wall-clock fields: the only ones that differ between two runs of the same config (and between workers).
TIMING_FIELDS = ("step_us_mean", "step_us_p99", "wall_time_s", "fit_seconds", "seconds", "workers")


# `lbmpc reproduce --quick`: a small network and short runs, one level (the tests use it).
QUICK = {
    "model": {"hidden": 16, "layers": 1},
    "training": {"epochs": 1, "batch_size": 64, "threads": 1},
    "data": {"duration": 30.0, "training_paths": 1},
    "experiment": {"levels": (0.2,), "run_time": 3.0, "validation_paths": 1},
    "gate": {"paths": 1, "run_time": 3.0},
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


def oracle_model(config: Config, level: float, seed: int):
    """The oracle's model of the actual plant of (level, seed): (ArmParams, substeps), or (None, reason) when no
    exact oracle exists (backlash: the arm model's state cannot hold the gears' states). With an actuator lag or an
    input delay the model is the arm with its actuators' states, which the oracle is given from the plant."""
    from lbmpc import ArmParams
    from lbmpc.data_sources import plant_effects

    actual_params = ArmParams(n_modes=config.plant.n_modes).perturbed(level, seed)
    effects = plant_effects(config, level, seed)
    if effects is None:
        return actual_params, config.plant.substeps
    from lbmpc.plant_effects import oracle_params

    exact = oracle_params(actual_params, effects)
    if exact is None:
        return None, NO_ORACLE
    return exact, max(config.plant.substeps, config.plant.effect_substeps)


# Why a plant family with gear backlash gets no oracle (and so no G).
NO_ORACLE = (
    "no exact oracle: the gear backlash's motor angles and rates are hidden states that the arm model's state (and "
    "so the MPC) cannot hold; an oracle needs a model with the gears' states"
)


def run_level_seed(config: Config, level: float, seed: int, out_dir: Path, progress: bool = True) -> dict:
    """Learn the model of one actual plant ([plant] family, level, seed), then run the controllers on every
    trajectory: LB-MPC, nominal MPC, feedback, and the oracle where an exact one exists."""
    from lbmpc import ArmParams, FlexibleArm
    from lbmpc.baselines import FeedbackController
    from lbmpc.closed_loop import FeedbackPolicy, TrackerPolicy, run_closed_loop
    from lbmpc.data_sources import actual_plant, plant_effects
    from lbmpc.learned_model import learn
    from lbmpc.tracking import REST_AFTER_PATH, PathTracker

    family = config.plant.family
    model = learn(config, level, seed, out_dir / "fits" / family / f"level_{level:g}_seed_{seed}", progress)
    nominal_params = ArmParams(n_modes=config.plant.n_modes)
    nominal = FlexibleArm(nominal_params)
    actual_params = nominal_params.perturbed(level, seed)
    effects = plant_effects(config, level, seed)
    oracle_params, oracle_substeps = oracle_model(config, level, seed)
    settings = config.mpc_settings()
    oracle_settings = None
    if oracle_params is not None:
        oracle_settings = config.with_values({"mpc": {"substeps": oracle_substeps}}).mpc_settings()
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
        trackers = {"lbmpc": model.tracker(used, settings, config, nominal_motion=mpc.motion), "mpc": mpc}
        if oracle_params is not None:
            trackers["oracle"] = PathTracker(FlexibleArm(oracle_params), used, oracle_settings, reference=kind,
                                             alternative_start=_inputs(mpc.motion))  # fmt: skip
        feedback = FeedbackController(nominal, mpc.targets, config.feedback_settings(), mpc.motion)
        policies = {"lbmpc": TrackerPolicy(trackers["lbmpc"]), "mpc": TrackerPolicy(mpc),
                    "feedback": FeedbackPolicy(feedback)}  # fmt: skip
        if "oracle" in trackers:
            policies["oracle"] = TrackerPolicy(trackers["oracle"])
        references[name] = {c: _reference_quality(t) for c, t in trackers.items()}
        runs[name] = {}
        for controller, policy in policies.items():
            plant = actual_plant(config, actual_params, effects, seed + e.noise_seed_offset, e.noise_variance)
            if controller == "oracle" and trackers["oracle"].arm.nx > nominal.nx:  # the arm with its actuators
                policy = TrackerPolicy(trackers["oracle"], hidden_state=plant.actuator_state)
            label = f"{controller:8s} {family} level {level:g} seed {seed} {name}"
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


def run_task(config: Config, family: str, level: float, seed: int, out_dir: str, progress: bool = False) -> dict:
    """One independent run of the suite (plant family, level, seed), in a form that crosses process boundaries:
    the per-trajectory metrics of every controller, the fit's metrics (with the gate's decision), the reference
    qualities, and for seed 0 the closed-loop runs themselves (for the figures)."""
    config = config.with_values({"plant": {"family": family}})
    outcome = run_level_seed(config, level, seed, Path(out_dir), progress)
    model = outcome["model"]
    metrics: dict = {}
    for trajectory, runs in outcome["runs"].items():
        m = {c: r.metrics() for c, r in runs.items()}
        m["lbmpc"]["gap_closed"] = (
            gap_closed(m["lbmpc"]["rmse"], m["mpc"]["rmse"], m["oracle"]["rmse"]) if "oracle" in m else None
        )
        metrics[trajectory] = m
    return {
        "family": family,
        "level": level,
        "seed": seed,
        "metrics": metrics,
        "fit": json.loads(json.dumps(model.metrics, default=float)),
        "figure": None if model.figure is None else str(model.figure),
        "references": outcome["references"],
        "runs": outcome["runs"] if seed == 0 else None,
    }


def run_tasks(config: Config, tasks: list[tuple[str, float, int]], out_dir, *, workers: int | None = None,
              ray_address: str | None = None, progress: bool = True) -> list[dict]:  # fmt: skip
    """``run_task`` of every (family, level, seed), in order of ``tasks``: in this process (workers = 1), in local
    worker processes (workers > 1; None: one per core), or as Ray tasks on the cluster at ``ray_address`` ("local"
    starts a local Ray instance; needs the optional ``ray`` package). The runs are independent and seeded, so every
    way gives the same results."""
    from tqdm import tqdm

    out = str(out_dir)
    bar = tqdm(total=len(tasks), desc="suite", unit="run", disable=not progress)
    if ray_address is not None:
        return _run_on_ray(config, tasks, out, ray_address, bar)
    workers = (os.cpu_count() or 1) if workers is None else workers
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers: expected an integer >= 1, got {workers!r}")
    if workers == 1 or len(tasks) == 1:
        results = []
        for family, level, seed in tasks:
            results.append(run_task(config, family, level, seed, out, progress))
            bar.update()
        bar.close()
        return results
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    # spawn: a fresh interpreter per worker (fork would copy torch's and the core's threads' state).
    with ProcessPoolExecutor(max_workers=min(workers, len(tasks)),
                             mp_context=multiprocessing.get_context("spawn")) as pool:  # fmt: skip
        futures = [pool.submit(run_task, config, f, level, seed, out, False) for f, level, seed in tasks]
        for future in futures:
            future.add_done_callback(lambda _: bar.update())
        results = [future.result() for future in futures]
    bar.close()
    return results


def _run_on_ray(config: Config, tasks, out: str, address: str, bar) -> list[dict]:
    try:
        import ray
    except ImportError:
        raise ValueError("ray_address: Ray is not installed (pip install 'lbmpc[ray]')") from None
    started = not ray.is_initialized()
    if started:
        ray.init(address=None if address == "local" else address, include_dashboard=False, log_to_driver=False)
    try:
        remote = ray.remote(run_task)
        pending = {remote.remote(config, f, level, seed, out, False): i for i, (f, level, seed) in enumerate(tasks)}
        results: list = [None] * len(tasks)
        waiting = list(pending)
        while waiting:
            done, waiting = ray.wait(waiting, num_returns=1)
            for ref in done:
                results[pending[ref]] = ray.get(ref)
                bar.update()
        bar.close()
        return results
    finally:
        if started:
            ray.shutdown()


def _family_results(outcomes: list[dict]) -> dict:
    """The tables of one plant family: "levels" (circle), "heldout" (figure eight) or "validation", each
    {level: {controller: mean entry with per_seed}, "gap_closed": summary}, with the fit and gate per seed."""
    table_of = {"default": "levels", "heldout": "heldout"}
    per_run: dict = {}
    fit_metrics: dict = {}
    references: dict = {}
    gate: dict = {}
    oracle = "exact"
    for outcome in outcomes:
        lv, seed = f"{outcome['level']:g}", outcome["seed"]
        fit_metrics.setdefault(lv, []).append(_fit_summary(seed, outcome["fit"]))
        references.setdefault(lv, []).append({"seed": seed, **outcome["references"]})
        decision = outcome["fit"].get("gate")
        gate.setdefault(lv, []).append({"seed": seed, **(decision or {"chosen": None, "reason": "gate disabled"})})
        for trajectory, metrics in outcome["metrics"].items():
            if "oracle" not in metrics:
                oracle = NO_ORACLE
            table = table_of.get(trajectory, "validation")
            for controller, m in metrics.items():
                entry = {"seed": seed, **({"path": trajectory} if table == "validation" else {}), **m}
                per_run.setdefault(table, {}).setdefault(lv, {}).setdefault(controller, []).append(entry)
    return {
        **{table: _table(runs) for table, runs in per_run.items()},
        "oracle": oracle,
        "fit": fit_metrics,
        "gate": gate,
        "references": references,
    }


def reproduce(config: Config, out_dir: str | os.PathLike, progress: bool = True, *, plants=None,
              workers: int | None = 1, ray_address: str | None = None) -> dict:  # fmt: skip
    """Run everything, write results.json, the figures and report.md into out_dir; return the results.

    ``plants``: the plant families to run (default: [plant] family alone); each (family, level, seed) is one
    independent run (``run_tasks``: ``workers`` local processes, or a Ray cluster at ``ray_address``).
    results.json has ``plants[family]`` with that family's "levels" / "heldout" tables (or "validation"), its fits,
    gate decisions and whether it has an exact oracle; the top-level "levels" / "heldout" / "fit" / "references" are
    those of the first family."""
    from lbmpc import plots
    from lbmpc.config import PLANT_FAMILIES

    start = time.perf_counter()
    revision = git_revision()  # of the code that runs, not of a checkout changed meanwhile
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    families = tuple(plants) if plants else (config.plant.family,)
    for family in families:
        if family not in PLANT_FAMILIES:
            raise ValueError(f"plants: expected names from {', '.join(PLANT_FAMILIES)}, got {family!r}")
    e = config.experiment
    tasks = [(family, level, seed) for family in families for level in e.levels for seed in range(e.seeds)]
    outcomes = run_tasks(config, tasks, out, workers=workers, ray_address=ray_address, progress=progress)
    by_family = {family: [o for o in outcomes if o["family"] == family] for family in families}
    results = {"config": config.as_dict(), "plant_families": list(families)}
    results["plants"] = {family: _family_results(by_family[family]) for family in families}
    first = results["plants"][families[0]]
    results.update({k: v for k, v in first.items() if k in ("levels", "heldout", "validation", "fit", "references")})
    results["git_revision"] = revision
    # The figures of the first family's first level, seed 0.
    first_outcomes = [o for o in by_family[families[0]] if o["runs"] is not None]
    examples: dict = {}
    for outcome in first_outcomes:
        for trajectory, runs in outcome["runs"].items():
            examples.setdefault(trajectory, {})[f"{outcome['level']:g}"] = runs
    if first_outcomes and first_outcomes[0]["figure"] is not None:
        shutil.copyfile(first_outcomes[0]["figure"], out / "fig5_residuals.png")
    shown = {t: examples[t] for t in list(examples)[:2]}
    head = next(iter(shown))
    figures = {
        "fig5": "fig5_residuals.png",
        "fig6": plots.plot_tracking_errors(shown[head], out / "fig6_tracking_error.png").name,
        "fig7": plots.plot_torques(shown[head], out / "fig7_torques.png").name,
        "fig8": plots.plot_rmse_levels(results, out / "fig8_rmse.png").name,
        "tip_paths": plots.plot_tip_paths(shown, out / "tip_paths.png").name,
    }
    if len(families) > 1 or families[0] != "parametric":
        figures["families"] = plots.plot_family_gaps(results, out / "plant_families.png").name
    results["figures"] = figures
    results["workers"] = "ray" if ray_address is not None else workers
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


def _gate_counts(gate: dict) -> tuple[int, int]:
    """(runs whose learned model the gate let through, runs with a gate decision)."""
    decisions = [d for per_seed in gate.values() for d in per_seed if d.get("chosen") is not None]
    return sum(d["chosen"] != "nominal" for d in decisions), len(decisions)


def _summary_lines(results: dict) -> list[str]:
    """One row per plant family, level and path: G, runs beaten, worst ratio, mean RMSEs, the gate."""
    lines = [
        "## Summary per plant family",
        "",
        "| family | level | path | G mean (min .. max) | LB-MPC beats nominal MPC | worst LB-MPC / nominal MPC | "
        "RMSE LB-MPC / nominal MPC / oracle [mm] | learned model used (gate) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for family, tables in results["plants"].items():
        used, decided = _gate_counts(tables["gate"])
        gate = f"{used} of {decided}" if decided else "gate off"
        for key, title in TABLE_TITLES.items():
            for level, entry in tables.get(key, {}).items():
                g = entry["gap_closed"]
                oracle = f"{1e3 * entry['oracle']['rmse']:.2f}" if "oracle" in entry else "none"
                g_text = f"{_number(g['mean'])} ({_number(g['min'])} .. {_number(g['max'])})"
                if "oracle" not in entry:
                    g_text = "n/a (no exact oracle)"
                lines.append(
                    f"| {family} | {level} | {title.split(' (')[0]} | {g_text} | {g['lbmpc_beats_mpc']} of {g['runs']} "
                    f"| {g['worst_lbmpc_over_mpc']:.2f} | {1e3 * entry['lbmpc']['rmse']:.2f} / "
                    f"{1e3 * entry['mpc']['rmse']:.2f} / {oracle} | {gate} |"
                )
    lines.append("")
    for family, tables in results["plants"].items():
        if tables["oracle"] != "exact":
            lines += [f"- {family}: {tables['oracle']}; G is not reported.", ""]
    return lines


def _millimetres(run: dict | None) -> str:
    return "none" if run is None else f"{1e3 * run['rmse']:.2f}"


def _table_lines(tables: dict) -> list[str]:
    lines: list[str] = []
    for key, title in TABLE_TITLES.items():
        if key not in tables:
            continue
        lines += [
            f"### Tip tracking, {title}",
            "",
            "| level | G mean (min .. max) | LB-MPC beats nominal MPC | worst LB-MPC / nominal MPC |",
            "|---|---|---|---|",
        ]
        for level, entry in tables[key].items():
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
        for level, entry in tables[key].items():
            for c in CONTROLLERS:
                if c not in entry:
                    continue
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
        for level, entry in tables[key].items():
            oracle_runs = entry["oracle"]["per_seed"] if "oracle" in entry else [None] * len(entry["lbmpc"]["per_seed"])
            rows = zip(entry["lbmpc"]["per_seed"], entry["mpc"]["per_seed"], oracle_runs, strict=True)
            cells = [
                f"seed {a['seed']}{' ' + a['path'] if 'path' in a else ''}: {1e3 * a['rmse']:.2f} / "
                f"{1e3 * b['rmse']:.2f} / {_millimetres(c)}, G {_number(a['gap_closed'])}"
                for a, b, c in rows
            ]
            lines.append(f"- level {level}: " + "; ".join(cells))
        lines.append("")
    return lines


def _gate_lines(tables: dict) -> list[str]:
    lines = []
    for level, per_seed in tables["gate"].items():
        for d in per_seed:
            if d.get("chosen") is None:
                continue
            lines.append(f"- level {level} seed {d['seed']}: {d['chosen']} ({d.get('reason', '')})")
    if not lines:
        return []
    return ["Validation gate (closed loop on random validation paths, never the evaluation paths):", "", *lines, ""]


def report_markdown(results: dict) -> str:
    """The summary per plant family (with the gap closure), each family's tables and gate decisions, the figures,
    the config and seeds, the wall time, the revision."""
    from lbmpc.tracking import FALLBACK_TOLERANCE

    e, m = results["config"]["experiment"], results["config"]["model"]
    lines = [
        "# lbmpc reproduce: report",
        "",
        f"git revision `{results['git_revision']}`, wall time {results['wall_time_s']:.0f} s, plant families "
        f"{', '.join(results['plant_families'])}, levels {e['levels']}, seeds 0..{e['seeds'] - 1}, closed-loop runs of "
        f"{e['run_time']} s (of {e['duration']} s references) with torque noise variance {e['noise_variance']} (noise "
        f"seed = seed + {e['noise_seed_offset']}). Learned model: {m['kind']} from "
        f"{results['config']['data']['source']} data; LB-MPC reference: {e['lbmpc_reference']} motion. The oracle "
        "MPC has the actual plant's exact model (effects included) and reference motion: a lower bound, not a "
        "competitor.",
        "",
        "Gap closure G = (RMSE nominal MPC - RMSE LB-MPC) / (RMSE nominal MPC - RMSE oracle): 1 is as good as the "
        "oracle, 0 no better than nominal MPC, < 0 worse.",
        "",
        *_summary_lines(results),
    ]
    for family, tables in results["plants"].items():
        lines += [f"## Plant family `{family}`", ""]
        motions = [
            run["lbmpc"]
            for per_seed in tables.get("references", {}).values()
            for entry in per_seed
            for run in entry.values()
            if isinstance(run, dict) and run.get("lbmpc")
        ]
        if e["lbmpc_reference"] == "model" and motions:
            fallbacks = sum(motion.get("fallback_used", False) for motion in motions)
            lines += [
                f"LB-MPC tracked the nominal arm's motion instead of its own model's (PathTracker's fallback: the "
                f"model's motion more than {1e3 * FALLBACK_TOLERANCE:g} mm RMSE farther from the path) in {fallbacks} "
                f"of {len(motions)} runs.",
                "",
            ]
        lines += _gate_lines(tables)
        lines += _table_lines(tables)
    lines += ["## Figures", ""]
    for name, file in results["figures"].items():
        lines += [f"![{name}]({file})", ""]
    lines += ["## Config", "", "```json", json.dumps(results["config"], indent=2), "```", ""]
    return "\n".join(lines)


def strip_timings(results: dict) -> dict:
    """A copy of results without the wall-clock fields (for comparing runs)."""

    def strip(value):
        if isinstance(value, dict):
            return {k: strip(v) for k, v in value.items() if k not in TIMING_FIELDS}
        if isinstance(value, list):
            return [strip(v) for v in value]
        return value

    return strip(results)
