"""The ``lbmpc`` command. Each subcommand has one function that adds its parser; the work lives in modules."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def _add_demo(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="simulate the actual plant under the paper's excitation and plot it")
    p.add_argument("--out", type=Path, default=Path("results"), help="output folder (default: results)")
    p.add_argument("--uncertainty", type=float, default=0.2, help="parameter perturbation level in [0, 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of the perturbation signs and of the noise")
    p.add_argument("--duration", type=float, default=150.0, help="simulated time [s]")
    p.add_argument("--noise-variance", type=float, default=0.2, help="joint-torque noise variance [(N m)^2]")
    p.set_defaults(run=_run_demo)


def _run_demo(args: argparse.Namespace) -> int:
    import numpy as np

    from lbmpc import ArmParams
    from lbmpc.plant import ActualPlant, paper_excitation, simulate
    from lbmpc.plots import plot_open_loop

    if not 0.0 <= args.uncertainty < 1.0:
        raise ValueError(f"--uncertainty: expected a value in [0, 1), got {args.uncertainty}")
    if args.duration <= 0.0:
        raise ValueError(f"--duration: expected a value > 0, got {args.duration}")
    start = time.perf_counter()
    dt = 0.01
    params = ArmParams().perturbed(args.uncertainty, args.seed)
    plant = ActualPlant(params, dt=dt, noise_variance=args.noise_variance, seed=args.seed)
    n = round(args.duration / dt)
    result = simulate(plant, np.zeros(plant.nx), paper_excitation(n, dt), progress=True)
    args.out.mkdir(parents=True, exist_ok=True)
    figure = plot_open_loop(
        result, plant.arm, args.out / "demo_open_loop.png", title=f"actual plant, uncertainty {args.uncertainty}"
    )
    config = {
        "command": "demo",
        "uncertainty": args.uncertainty,
        "seed": args.seed,
        "duration_s": args.duration,
        "dt": dt,
        "noise_variance": args.noise_variance,
        "actual_params_fingerprint": params.fingerprint(),
    }
    (args.out / "demo_config.json").write_text(json.dumps(config, indent=2) + "\n")
    print(f"wrote {figure} and {args.out / 'demo_config.json'} in {time.perf_counter() - start:.1f} s")
    return 0


def _fit_options() -> list[tuple[str, str, object]]:
    """(table, key, dataclass field) of every key of the fit's tables: one `lbmpc fit` option each."""
    from dataclasses import fields

    from lbmpc.config import FIT_TABLES, TABLE_CLASSES

    return [(table, f.name, f) for table in FIT_TABLES for f in fields(TABLE_CLASSES[table])]


def _add_fit(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "fit",
        help="learn the model of the actual plant (the paper's Fig. 5: the residual LSTM)",
        description="Collect the training data on the actual plant ([data] source), or read logged runs of any "
        "plant (--data), fit the [model] kind (the "
        "residual LSTM by default, exported as model.safetensors) and write fit_metrics.json and "
        "fig5_residuals.png to --out. Settings come from --config "
        "(default: the paper's values, as in configs/paper.toml); every key of its [plant], [data], [model] and "
        "[training] tables can be overridden below.",
    )
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--config", type=Path, default=None, help="TOML config file (default: the paper's settings)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--data", type=Path, nargs="+", metavar="FILE", default=None,
                   help="fit on these logged runs (.npz or .csv, docs/logged_data.md; their dt must be [data] dt) "
                   "instead of simulating the actual plant; the offline gate judges the fit on the last 20 %% of "
                   "each")  # fmt: skip
    for table, name, f in _fit_options():
        p.add_argument(f"--{name.replace('_', '-')}", dest=name, type=f.type, default=None,
                       metavar=f.type.__name__.upper(),
                       help=f"[{table}] {f.metadata['help']} (default {f.default!r})")  # fmt: skip
    p.set_defaults(run=_run_fit)


def _run_fit(args: argparse.Namespace) -> int:
    from lbmpc.config import load
    from lbmpc.experiments import _fit_summary
    from lbmpc.learned_model import learn

    overrides: dict[str, dict] = {}
    for table, name, _ in _fit_options():
        if getattr(args, name) is not None:
            overrides.setdefault(table, {})[name] = getattr(args, name)
    config = load(args.config, overrides)
    if args.data:
        model = _fit_logs(config, args.data, args.out, progress=not args.quiet)
    else:
        model = learn(config, config.plant.uncertainty, config.training.seed, args.out, progress=not args.quiet)
    metrics = model.metrics
    summary = _fit_summary(config.training.seed, metrics)
    files = {"lstm": ["model.safetensors"], "linear": ["linear_residual.npz"], "parametric": ["parameters.json"],
             "physics": ["parameters.json"], "hybrid": ["parameters.json", "linear_residual.npz"],
             "physics_lstm": ["parameters.json", "model.safetensors"]}  # fmt: skip
    written = [args.out / name for name in files[metrics["fitted_kind"]]]
    print(f"wrote {', '.join(map(str, [*written, args.out / 'fit_metrics.json']))} and "
          f"{args.out / 'fig5_residuals.png'} in {metrics['wall_time_s']:.1f} s")  # fmt: skip
    gate = metrics.get("gate")
    if gate is None:
        print("validation gate: not run ([gate] enabled = false): the fitted model is used")
    elif gate.get("gate") == "offline":
        print(f"offline gate (open-loop prediction of the held-out last {gate['holdout']:.0%} of every run; not "
              f"closed-loop tracking, which needs the plant): {gate['reason']}")  # fmt: skip
    else:
        print(f"validation gate: {gate['reason']}")
    print(f"model used: {model.kind}")
    if summary["r2_vs_noise_free"] is not None:
        print("R^2 against the noise-free residual per state component: "
              + ", ".join(f"{r:.3f}" for r in summary["r2_vs_noise_free"]))  # fmt: skip
    return 0


def _fit_logs(config, paths: list[Path], out: Path, progress: bool):
    """The [model] kind of `config` fitted to the logged runs in ``paths`` and chosen by the offline gate
    (``lbmpc.offline_gate.fit_logged``); their dt must be [data] dt and their nx, nu those of the arm with [plant]
    n_modes."""
    from lbmpc import ArmParams, FlexibleArm
    from lbmpc.logs import load_runs
    from lbmpc.offline_gate import fit_logged

    if config.data.rounds:
        raise ValueError(f"--data: [data] rounds = {config.data.rounds} needs the plant to collect closed-loop data "
                         "after each refit; logged runs are a fixed data set: use rounds = 0")  # fmt: skip
    nx = FlexibleArm(ArmParams(n_modes=config.plant.n_modes)).nx
    runs = load_runs(paths, dt=config.data.dt, nx=nx, nu=2)
    return fit_logged(config, [(run.x, run.u) for run in runs], out, progress, data_files=[str(p) for p in paths])


def _parse_set(items: list[str] | None) -> dict[str, dict]:
    """--set TABLE.KEY=VALUE (VALUE in TOML syntax; a bare word is a string) as {table: {key: value}}."""
    import tomllib

    overrides: dict[str, dict] = {}
    for item in items or []:
        name, sep, text = item.partition("=")
        table, dot, key = name.partition(".")
        if not (sep and dot and table and key):
            raise ValueError(f"--set: expected TABLE.KEY=VALUE, got {item!r}")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text
        overrides.setdefault(table, {})[key] = value
    return overrides


def _add_reproduce(sub: argparse._SubParsersAction) -> None:
    from lbmpc.config import PLANT_FAMILIES

    p = sub.add_parser(
        "reproduce",
        help="the paper's Sec. IV: LB-MPC, nominal MPC, feedback and the oracle at each uncertainty level (Figs. 5-8)",
        description="For each level and seed: build the actual plant, learn its model by the config's recipe (the "
        "paper's data set and LSTM by default), run LB-MPC, nominal MPC, the feedback baseline and the oracle MPC "
        "(the actual plant's own model: a lower bound) on the actual plant with noise (default circle and held-out "
        "figure eight), and write results.json (with the gap closure of LB-MPC), the figures and report.md to --out.",
    )
    p.add_argument("--config", type=Path, default=None, help="TOML config (default: the paper's settings)")
    p.add_argument("--levels", type=float, nargs="+", default=None, help="[experiment] levels: uncertainty levels")
    p.add_argument("--seeds", type=int, default=None, help="[experiment] seeds: number of seeds per level")
    p.add_argument("--quick", action="store_true", help="small network, 3 s runs, one level: a smoke test")
    p.add_argument("--set", action="append", metavar="TABLE.KEY=VALUE", help="override one key of the config "
                   "(TOML syntax, e.g. --set model.kind='\"linear\"' or --set data.rounds=1); repeatable")  # fmt: skip
    p.add_argument("--plants", nargs="+", default=None, metavar="FAMILY",
                   help=f"plant families to run, from {', '.join(PLANT_FAMILIES)} (default: [plant] family, "
                   "parametric)")  # fmt: skip
    p.add_argument("--workers", type=int, default=None, help="local worker processes for the independent runs "
                   "(default: one per core; 1: in this process)")  # fmt: skip
    p.add_argument("--ray-address", default=None, help="run on the Ray cluster at this address instead ('local': a "
                   "local Ray instance; needs pip install 'lbmpc[ray]')")  # fmt: skip
    p.add_argument("--out", type=Path, default=Path("results"), help="output folder (default: results)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(run=_run_reproduce)


def _run_reproduce(args: argparse.Namespace) -> int:
    from lbmpc.experiments import TABLE_TITLES, load_config, reproduce

    config = load_config(args.config, quick=args.quick, levels=args.levels, seeds=args.seeds,
                         overrides=_parse_set(args.set))  # fmt: skip
    results = reproduce(config, args.out, progress=not args.quiet, plants=args.plants, workers=args.workers,
                        ray_address=args.ray_address)  # fmt: skip
    for family, tables in results["plants"].items():
        for table, title in TABLE_TITLES.items():
            for level, entry in tables.get(table, {}).items():
                names = [n for n in ("lbmpc", "mpc", "feedback", "oracle") if n in entry]
                row = ", ".join(f"{name} {1e3 * entry[name]['rmse']:.2f} mm" for name in names)
                gap = entry["gap_closed"]["mean"]
                print(f"{family}, {title}, uncertainty {level}: tip RMSE {row}; gap closed "
                      f"{'n/a' if gap is None else f'{gap:.2f}'}")  # fmt: skip
    print(
        f"wrote {args.out / 'results.json'}, {args.out / 'report.md'} and the figures in {results['wall_time_s']:.0f} s"
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="lbmpc", description="learning-based MPC for the flexible arm")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (_add_demo, _add_fit, _add_reproduce):
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except (ValueError, OSError) as error:
        print(f"lbmpc {args.command}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
