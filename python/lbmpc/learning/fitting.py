"""The paper's Fig. 5 job (`lbmpc fit`): data from the actual plant, training, export, metrics and the figure."""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from lbmpc.config import FIT_TABLES, Config
from lbmpc.learning.datasets import feature_rows, residuals, split_trajectory_windows
from lbmpc.learning.model_file import export
from lbmpc.learning.network import ResidualLSTM, predict_raw
from lbmpc.learning.training import train

__all__ = ["FitResult", "fit", "fit_lstm", "residual_metrics", "state_layout"]


@dataclass(frozen=True)
class FitResult:
    model_path: Path
    metrics_path: Path
    figure_path: Path
    metrics: dict
    wall_time_s: float


def state_layout(n_modes: int) -> list[str]:
    """Names of the state components x = [q, qdot], q = [theta1, theta2, delta_1..delta_m]."""
    q = ["theta1", "theta2"] + [f"delta{i + 1}" for i in range(n_modes)]
    return q + [f"d{name}" for name in q]


def residual_metrics(actual: np.ndarray, predicted: np.ndarray) -> dict[str, list[float]]:
    """Per component: RMSE of the prediction, RMSE of predicting zero (the nominal model alone), and R^2.

    ``fit`` reports them against the measured residual (noise included) and against its noise-free part
    ``f_actual(x, u) - f_nom(x, u)`` at the measured states, the part a predictor can learn."""
    error = predicted - actual
    ss_res = np.sum(error**2, axis=0)
    ss_tot = np.sum((actual - actual.mean(axis=0)) ** 2, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        r2 = np.where(ss_tot > 0, 1.0 - ss_res / np.where(ss_tot > 0, ss_tot, 1.0), np.nan)
    return {
        "rmse": np.sqrt(np.mean(error**2, axis=0)).tolist(),
        "rmse_zero_prediction": np.sqrt(np.mean(actual**2, axis=0)).tolist(),
        "r2": r2.tolist(),
    }


def fit(config: Config, out_dir: str | os.PathLike, progress: bool = True) -> FitResult:
    """The paper's Fig. 5 job on the [plant], [data], [model] and [training] tables of `config`: the paper's
    excitation on the actual plant, then ``fit_lstm`` on that one trajectory.

    Writes out_dir/model.safetensors, out_dir/fit_metrics.json and out_dir/fig5_residuals.png.
    """
    from lbmpc import ArmParams
    from lbmpc.plant import ActualPlant, paper_excitation, simulate

    plant_c, data_c = config.plant, config.data
    seed, dt = config.training.seed, data_c.dt
    actual_params = ArmParams(n_modes=plant_c.n_modes).perturbed(plant_c.uncertainty, seed)
    plant = ActualPlant(actual_params, dt=dt, noise_variance=plant_c.noise_variance, seed=seed,
                        substeps=plant_c.substeps)  # fmt: skip
    excitation = paper_excitation(round(data_c.duration / dt), dt, data_c.amplitude, data_c.omega)
    sim = simulate(plant, np.zeros(plant.nx), excitation, progress=progress)
    return fit_lstm(config, [(sim.x, sim.u)], actual_params, out_dir, progress)


def fit_lstm(
    config: Config,
    trajectories: list,
    actual_params,
    out_dir: str | os.PathLike,
    progress: bool = True,
    base_params=None,
) -> FitResult:
    """Train the residual LSTM of [model] with [training] on measured trajectories (x (n+1, nx), u (n, 2)) of the
    plant with ``actual_params`` (used only to report the fit against the noise-free residual; None for a plant
    whose model is unknown, e.g. logged data: then that report is left out), with the feature set, window and train
    fraction of [data]; export it and write its metrics and the residual figure into out_dir.

    The residual is that of the arm of ``base_params`` (an ``ArmParams``; None: the nominal arm of [plant]
    n_modes), ``x_{k+1} - f_base(x_k, u_k)``, and the exported model's nominal_fingerprint is base_params'
    fingerprint: the controller accepts it with that arm as its prediction model."""
    from lbmpc import ArmParams, FlexibleArm
    from lbmpc.plots import plot_residual_fit

    start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plant_c, data_c, model_c, training_c = config.plant, config.data, config.model, config.training
    seed, dt = training_c.seed, data_c.dt
    if base_params is None:
        base_params = ArmParams(n_modes=plant_c.n_modes)
    elif not isinstance(base_params, ArmParams) or base_params.n_modes != plant_c.n_modes:
        raise ValueError(
            f"base_params: expected None or an ArmParams with n_modes = [plant] n_modes = {plant_c.n_modes}, "
            f"got {base_params!r}"
        )
    base = FlexibleArm(base_params)
    actual = None if actual_params is None else FlexibleArm(actual_params)
    pieces, noise_free = [], []
    for x, u in trajectories:
        dx = residuals(base, x, u, dt, plant_c.substeps)
        if actual is not None:
            # The part of dx that the data can explain: f_actual - f_base at the measured states, without the noise.
            noise_free.append(dx - residuals(actual, x, u, dt, plant_c.substeps))
        pieces.append(feature_rows(data_c.feature_set, x, u, dx))
    data = split_trajectory_windows(pieces, data_c.window, data_c.train_fraction)
    nx, n_in = base.nx, pieces[0][0].shape[1]

    threads = torch.get_num_threads()
    if training_c.threads:
        torch.set_num_threads(training_c.threads)
    torch.manual_seed(seed)
    model = ResidualLSTM(n_in, nx, hidden=model_c.hidden, layers=model_c.layers, dropout=model_c.dropout)
    try:
        history = train(model, data, lr=training_c.lr, epochs=training_c.epochs, batch_size=training_c.batch_size,
                        seed=seed, device=training_c.device, progress=progress)  # fmt: skip
    finally:
        torch.set_num_threads(threads)
    predicted = predict_raw(model, data.norm, data.test_windows)
    test_noise_free = np.vstack(noise_free)[data.test_time_index - 1] if noise_free else None  # row j: dx_{j+1}
    known = {} if actual_params is None else {"actual_fingerprint": actual_params.fingerprint()}
    layout = state_layout(plant_c.n_modes)
    fit_config = {table: config.as_dict()[table] for table in FIT_TABLES}
    metrics = {
        "config": fit_config,
        "seed": seed,
        "nominal_fingerprint": base_params.fingerprint(),
        **known,
        "state_layout": layout,
        "n_trajectories": len(pieces),
        "n_train_windows": int(data.train_windows.shape[0]),
        "n_test_windows": int(data.test_windows.shape[0]),
        **history,
        "test": residual_metrics(data.test_targets, predicted),
    }
    if test_noise_free is not None:
        metrics["test_vs_noise_free_residual"] = residual_metrics(test_noise_free, predicted)
    model_path = export(
        model,
        out / "model.safetensors",
        data.norm,
        {
            "feature_set": data_c.feature_set,
            "window": data_c.window,
            "nx": nx,
            "dt": dt,
            "nominal_fingerprint": base_params.fingerprint(),
            **known,
            "state_layout": layout,
            "dropout": model_c.dropout,
            "train_loss": history["train_loss"],
            "test_loss": history["test_loss"],
            "config": fit_config,
        },
    )
    plant_name = "unknown plant" if actual is None else f"uncertainty {plant_c.uncertainty}"
    figure_path = plot_residual_fit(
        data.test_time_index * dt, data.test_targets, predicted, layout, out / "fig5_residuals.png",
        title=f"residual fit on the test data, {plant_name}", noise_free=test_noise_free,
    )  # fmt: skip
    wall = time.perf_counter() - start
    metrics["wall_time_s"] = wall
    metrics_path = out / "fit_metrics.json"
    metrics_path.write_text(json.dumps(metrics, indent=2) + "\n")
    return FitResult(model_path, metrics_path, figure_path, metrics, wall)
