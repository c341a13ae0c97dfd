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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="lbmpc", description="learning-based MPC for the flexible arm")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (_add_demo,):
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
