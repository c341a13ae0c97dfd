"""What the real-time iteration's approximation costs in tip RMSE: step(x) (prepared at the measured state) against
prepare() + feedback(x) (prepared at the predicted state, corrected to first order), on the same closed loop.

The task: the default circle with its feasible reference, the actual plant ArmParams().perturbed(0.2, 0) with the
paper's torque noise (variance 0.2, seed 0), H = 20, for nominal MPC and for LB-MPC with a small LSTM trained here
(lbmpc.learning.fit on the paper's excitation; --hidden, --epochs, --duration). Prints JSON: tip RMSE [mm] per
controller and mode, the largest input difference between the modes [N m], QP failures, and the ratio.

Usage: .venv/bin/python bench/rti_rmse.py [--hidden 32] [--epochs 6] [--duration 150] [--out DIR]  (about 30 s)
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np
from tqdm import tqdm

import lbmpc
from lbmpc.config import Config
from lbmpc.feasible_reference import feasible_reference
from lbmpc.learning import fit
from lbmpc.plant import ActualPlant
from lbmpc.reference import circle_reference, horizon_window


def closed_loop(controller, reference, feasible, real_time_iteration: bool, label: str) -> dict:
    plant = ActualPlant(lbmpc.ArmParams().perturbed(0.2, 0), dt=0.01, noise_variance=0.2, seed=0)
    horizon = controller.settings.horizon
    x = np.zeros(plant.nx)
    controller.reset(x, np.zeros(2))
    inputs, errors, failures = [], [], 0
    for k in tqdm(range(len(reference) - 1), desc=label, leave=False):
        tips = horizon_window(reference, k, horizon)
        states, input_ref = feasible.window(k, horizon)
        if real_time_iteration:
            controller.prepare(tips, states, input_ref)
            u = controller.feedback(x)
        else:
            u = controller.step(x, tips, states, input_ref)
        failures += int(not controller.info["solved"])
        inputs.append(np.array(u))
        x = plant.step(x, u)
        errors.append(plant.arm.tip_position(x) - reference[k + 1])
    errors = np.array(errors)
    return {
        "rmse_mm": 1e3 * float(np.sqrt(np.mean(np.sum(errors**2, axis=1)))),
        "failures": failures,
        "inputs": np.array(inputs),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hidden", type=int, default=32)
    parser.add_argument("--epochs", type=int, default=6)
    parser.add_argument("--duration", type=float, default=150.0, help="training excitation [s]")
    parser.add_argument("--out", type=Path, default=None, help="where the LSTM is written (default: a temp dir)")
    args = parser.parse_args()

    nominal = lbmpc.FlexibleArm(lbmpc.ArmParams())
    reference = circle_reference()
    feasible = feasible_reference(nominal, reference)
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        config = Config().with_values(
            {
                "model": {"hidden": args.hidden, "layers": 1, "dropout": 0.0},
                "training": {"epochs": args.epochs},
                "data": {"duration": args.duration},
            }
        )
        lstm = lbmpc.Lstm.load(fit(config, out, progress=False).model_path)
    settings = lbmpc.MpcSettings()
    results = {
        "task": "default circle, feasible reference, ArmParams().perturbed(0.2, 0), noise 0.2, H = 20",
        "lstm": {"hidden": args.hidden, "layers": 1, "epochs": args.epochs, "duration_s": args.duration},
    }
    for name, residual in (("nominal", None), ("lbmpc", lstm)):
        runs = {}
        for mode, rti in (("step", False), ("rti", True)):
            controller = lbmpc.Controller(nominal=nominal, settings=settings, residual=residual)
            runs[mode] = closed_loop(controller, reference, feasible, rti, f"{name} {mode}")
        results[name] = {
            "step_rmse_mm": round(runs["step"]["rmse_mm"], 4),
            "rti_rmse_mm": round(runs["rti"]["rmse_mm"], 4),
            "rti_over_step": round(runs["rti"]["rmse_mm"] / runs["step"]["rmse_mm"], 4),
            "max_input_difference": float(np.abs(runs["rti"]["inputs"] - runs["step"]["inputs"]).max()),
            "failures": {mode: runs[mode]["failures"] for mode in runs},
        }
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
