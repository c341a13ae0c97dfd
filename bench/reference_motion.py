"""Wall and CPU time of lbmpc.feasible_reference (the C++ ReferenceMotionPlanner) on the default circle.

    .venv/bin/python bench/reference_motion.py [--large] [--repeat 3]

Cases (2001 samples, default weights and bounds): the nominal model from the MPC's closed loop and warm-started
from its own result; a path too fast for the bounds (the circle in 4 s); a window-1 "state" residual model written
in Python that is the exact mismatch of a 20 % perturbed arm, with exact row Jacobians; random residual LSTMs
("paper" features, p = 5, 2 layers, output_scale 1e-5) with hidden 64 and, with --large, 512. The best of
--repeat runs is printed (the machine is shared), with iterations, model passes and tip errors, as JSON lines.
"""

from __future__ import annotations

import argparse
import json
import os
import time
import warnings

import numpy as np

import lbmpc
from lbmpc.feasible_reference import ReferenceBoundWarning, feasible_reference
from lbmpc.reference import circle_reference


class ExactMismatch:
    """actual.step(x, u) - nominal.step(x, u) with its exact row Jacobians ("state" features, window 1)."""

    feature_set = "state"
    window = 1
    dt = 0.01

    def __init__(self, nominal, actual):
        self.nominal, self.actual = nominal, actual
        self.nx = nominal.nx
        self.nominal_fingerprint = nominal.params.fingerprint()
        self.layout = lbmpc.FeatureLayout.of("state", self.nx)

    def _row(self, window):
        row = window[-1]
        return row[: self.nx], row[self.layout.u_column : self.layout.u_column + 2]

    def predict(self, window):
        x, u = self._row(window)
        return self.actual.step(x, u, self.dt) - self.nominal.step(x, u, self.dt)

    def row_jacobian(self, window):
        x, u = self._row(window)
        a1, b1 = self.actual.linearize(x, u, self.dt)
        a0, b0 = self.nominal.linearize(x, u, self.dt)
        return a1 - a0, b1 - b0


def timed(call, repeat: int) -> tuple[float, float, object]:
    best_wall, best_cpu, result = np.inf, np.inf, None
    for _ in range(repeat):
        wall, cpu = time.perf_counter(), time.process_time()
        result = call()
        best_wall = min(best_wall, time.perf_counter() - wall)
        best_cpu = min(best_cpu, time.process_time() - cpu)
    return best_wall, best_cpu, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--large", action="store_true", help="also the hidden-512 LSTM (several minutes)")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    arm = lbmpc.FlexibleArm(lbmpc.ArmParams())
    circle = circle_reference()
    cold = feasible_reference(arm, circle)
    cases = {
        "nominal": lambda: feasible_reference(arm, circle),
        "nominal, warm start from its result": lambda: feasible_reference(arm, circle, initial_inputs=cold.inputs),
        "nominal, circle in 4 s (bounds active)": lambda: feasible_reference(arm, circle_reference(duration=4.0)),
        "python exact-mismatch model with row Jacobians": lambda: feasible_reference(
            arm, circle, residual=ExactMismatch(arm, lbmpc.FlexibleArm(lbmpc.ArmParams().perturbed(0.2, 0)))
        ),
    }
    for hidden in (64, 512) if args.large else (64,):
        lstm = lbmpc.Lstm.random(
            feature_set="paper", nx=arm.nx, hidden=hidden, nominal_fingerprint=arm.params.fingerprint(), seed=3,
            output_scale=1e-5,
        )  # fmt: skip
        cases[f"lstm hidden {hidden}"] = lambda lstm=lstm: feasible_reference(arm, circle, residual=lstm)
    print(json.dumps({"load_average": os.getloadavg(), "samples": len(circle)}))
    for name, call in cases.items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ReferenceBoundWarning)
            wall, cpu, r = timed(call, args.repeat)
        row = {
            "case": name, "wall_s": round(wall, 3), "cpu_s": round(cpu, 3), "planner_s": round(r.seconds, 3),
            "iterations": r.iterations, "model_passes": r.model_passes, "converged": r.converged,
            "tip_rmse_mm": round(1e3 * r.tip_rmse, 4), "max_tip_error_mm": round(1e3 * r.max_tip_error, 4),
            "bound_active_samples": r.bound_active_samples,
        }  # fmt: skip
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
