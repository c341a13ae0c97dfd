"""Writes the task of bench/step_latency: the default circle of the tip and its feasible reference, as CSV.

One row per sample k = 0 .. N (N = 2000, 20 s at dt = 0.01): the tip target r_k [m] (``circle_reference()``), the
state x_k of the nominal model's motion along it and the input u_k applied at sample k [N m]
(``feasible_reference(FlexibleArm(ArmParams()), circle_reference())``, the last input repeated in row N). Columns:
``tip_x, tip_y, x_0 .. x_{nx-1}, u_0, u_1``. step_latency reads the file and gives the controller the windows of
``FeasibleReference.window`` (states k+1 .. k+H, inputs k .. k+H-1, the last row repeated past the end).

Usage: python bench/make_circle_reference.py OUT.csv  (about 5 s; ``make bench`` runs it once).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import lbmpc
from lbmpc.feasible_reference import feasible_reference
from lbmpc.reference import circle_reference


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="CSV file to write")
    out = parser.parse_args().out
    arm = lbmpc.FlexibleArm(lbmpc.ArmParams())
    tips = circle_reference()
    feasible = feasible_reference(arm, tips)
    if not feasible.converged:
        raise SystemExit(f"feasible_reference did not converge ({feasible.iterations} iterations)")
    header = ",".join(["tip_x", "tip_y", *(f"x_{i}" for i in range(arm.nx)), "u_0", "u_1"])
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(
        out,
        np.column_stack([tips, feasible.states, feasible.inputs]),
        delimiter=",",
        header=header,
        comments="",
        fmt="%.17g",
    )
    print(f"{out}: {len(tips)} samples, feasible tip RMSE {1e3 * feasible.tip_rmse:.3f} mm")


if __name__ == "__main__":
    main()
