"""How much a reduced weight precision of ``lbmpc.Lstm`` changes its one-step residual predictions.

The criterion of issue 11: on the test windows of a fit, the prediction of the reduced-precision model may differ
from the float32 model by at most 1 % of the residual's standard deviation, per state component.

    .venv/bin/python -m lbmpc.lstm_precision FIT_DIR [--precision bfloat16]

FIT_DIR is an output folder of ``lbmpc fit`` (model.safetensors, fit_metrics.json); its data are simulated again
from the config stored in fit_metrics.json (the same seeds, so the same test windows). Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

#: The largest allowed change of a one-step prediction, as a fraction of the residual's standard deviation.
TOLERANCE = 0.01


def fit_test_windows(config) -> tuple[np.ndarray, np.ndarray]:
    """The test windows (m, p, n_in) and targets (m, nx) that ``lbmpc.learning.fit`` evaluates for `config` (an
    ``lbmpc.config.Config``)."""
    from lbmpc import ArmParams, FlexibleArm
    from lbmpc.learning import feature_rows, residuals, split_windows
    from lbmpc.plant import ActualPlant, paper_excitation, simulate

    plant_c, data_c, seed = config.plant, config.data, config.training.seed
    dt = data_c.dt
    nominal_params = ArmParams(n_modes=plant_c.n_modes)
    plant = ActualPlant(nominal_params.perturbed(plant_c.uncertainty, seed), dt=dt,
                        noise_variance=plant_c.noise_variance, seed=seed, substeps=plant_c.substeps)  # fmt: skip
    n = round(data_c.duration / dt)
    sim = simulate(plant, np.zeros(plant.nx), paper_excitation(n, dt, data_c.amplitude, data_c.omega), progress=False)
    dx = residuals(FlexibleArm(nominal_params), sim.x, sim.u, dt, plant_c.substeps)
    data = split_windows(*feature_rows(data_c.feature_set, sim.x, sim.u, dx), data_c.window, data_c.train_fraction)
    return data.test_windows, data.test_targets


def predictions(lstm, windows: np.ndarray) -> np.ndarray:
    """One prediction per window, (m, nx)."""
    return np.array([lstm.predict(w) for w in windows])


def precision_change(model_path: str | Path, windows: np.ndarray, targets: np.ndarray, precision: str) -> dict:
    """Per component: the largest and the RMS change of the prediction from float32 to `precision`, divided by the
    standard deviation of the residual (the targets), and whether the largest is within TOLERANCE."""
    from lbmpc import Lstm

    reference = predictions(Lstm.load(model_path, precision="float32"), windows)
    reduced = predictions(Lstm.load(model_path, precision=precision), windows)
    std = targets.std(axis=0)
    change = np.abs(reduced - reference)
    largest = change.max(axis=0) / std
    return {
        "precision": precision,
        "windows": int(windows.shape[0]),
        "residual_std": std.tolist(),
        "max_change_over_std": largest.tolist(),
        "rms_change_over_std": (np.sqrt(np.mean(change**2, axis=0)) / std).tolist(),
        "worst": float(largest.max()),
        "tolerance": TOLERANCE,
        "passes": bool(largest.max() <= TOLERANCE),
    }


def main(argv: list[str] | None = None) -> int:
    from lbmpc.config import Config

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("fit_dir", type=Path, help="output folder of `lbmpc fit`")
    parser.add_argument("--precision", default="bfloat16", help="reduced precision to compare with float32")
    args = parser.parse_args(argv)
    stored = json.loads((args.fit_dir / "fit_metrics.json").read_text())["config"]
    config = Config().with_values(stored)
    windows, targets = fit_test_windows(config)
    result = precision_change(args.fit_dir / "model.safetensors", windows, targets, args.precision)
    print(json.dumps(result, indent=2))
    return 0 if result["passes"] else 1


if __name__ == "__main__":
    sys.exit(main())
