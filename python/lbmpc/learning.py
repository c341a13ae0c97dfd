"""Residual learning (paper Sec. II, III-A, IV): data sets, the ResidualLSTM, training, export, and `fit`.

The residual of the nominal model is ``dx_k = x_k - f_nom(x_{k-1}, u_{k-1})`` (eq. 13). Feature rows are
``[dx_k, u_k]`` ("paper") or ``[x_k, dx_k, u_k]`` ("state"); a window holds the rows ``k-p+1 .. k``
(oldest first) and its target is ``dx_{k+1}``. The exported ``.safetensors`` file is read by the C++
``lbmpc.Lstm``.

Dropout follows PyTorch ``nn.LSTM`` semantics: it acts only between stacked LSTM layers (not after the last
layer, not on the head), so it has no effect with one layer.
"""

from __future__ import annotations

import json
import math
import os
import time
import tomllib
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import save_file

from lbmpc._core import FEATURE_SETS, LSTM_LIMITS

FORMAT_NAME = "lbmpc.residual_lstm"
FORMAT_VERSION = "1"


def _finite_array(value: Any, name: str, ndim: int) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.ndim != ndim:
        raise ValueError(f"{name}: expected a {ndim}-d float array, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected finite values")
    return a


# ---- normalization -----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Normalization:
    """Z-score statistics of the input features (n_in) and of the target residual (n_out)."""

    x_mean: np.ndarray
    x_std: np.ndarray
    y_mean: np.ndarray
    y_std: np.ndarray

    def __post_init__(self) -> None:
        for name in ("x_mean", "x_std", "y_mean", "y_std"):
            object.__setattr__(self, name, _finite_array(getattr(self, name), name, 1).copy())
        if self.x_mean.shape != self.x_std.shape or self.y_mean.shape != self.y_std.shape:
            raise ValueError("Normalization: mean and std must have the same length")
        if np.any(self.x_std <= 0) or np.any(self.y_std <= 0):
            raise ValueError("Normalization: std must be > 0 everywhere")

    @classmethod
    def from_data(cls, features: np.ndarray, targets: np.ndarray, min_std: float = 1e-8) -> Normalization:
        """Mean and std per column of `features` (n, n_in) and `targets` (n, n_out), std >= `min_std`."""
        x = _finite_array(features, "features", 2)
        y = _finite_array(targets, "targets", 2)
        return cls(x.mean(0), np.maximum(x.std(0), min_std), y.mean(0), np.maximum(y.std(0), min_std))

    @property
    def n_in(self) -> int:
        return self.x_mean.shape[0]

    @property
    def n_out(self) -> int:
        return self.y_mean.shape[0]

    def normalize_features(self, x: np.ndarray) -> np.ndarray:
        return (x - self.x_mean) / self.x_std

    def normalize_targets(self, y: np.ndarray) -> np.ndarray:
        return (y - self.y_mean) / self.y_std

    def denormalize_targets(self, y: np.ndarray) -> np.ndarray:
        return y * self.y_std + self.y_mean


# ---- the network -------------------------------------------------------------------------------------------


class ResidualLSTM(torch.nn.Module):
    """Stacked LSTM + linear head: normalized windows (batch, p, n_in) -> normalized dx (batch, n_out)."""

    def __init__(self, n_in: int, n_out: int, hidden: int = 512, layers: int = 2, dropout: float = 0.3):
        super().__init__()
        limits = {"n_in": (1, 1000), "n_out": LSTM_LIMITS["nx"], "hidden": LSTM_LIMITS["hidden"],
                  "layers": LSTM_LIMITS["layers"]}  # fmt: skip
        for name, value in (("n_in", n_in), ("n_out", n_out), ("hidden", hidden), ("layers", layers)):
            lo, hi = limits[name]
            if not isinstance(value, int) or not lo <= value <= hi:
                raise ValueError(f"ResidualLSTM.{name}: expected an integer in {lo}..{hi}, got {value!r}")
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"ResidualLSTM.dropout: expected [0, 1), got {dropout!r}")
        self.n_in, self.n_out, self.hidden, self.layers = n_in, n_out, hidden, layers
        # PyTorch applies dropout between layers only; with one layer it is 0 (avoids its warning).
        self.lstm = torch.nn.LSTM(n_in, hidden, num_layers=layers, batch_first=True,
                                  dropout=dropout if layers > 1 else 0.0)  # fmt: skip
        self.head = torch.nn.Linear(hidden, n_out)

    def forward(self, windows: torch.Tensor) -> torch.Tensor:
        sequence, _ = self.lstm(windows)
        return self.head(sequence[:, -1, :])


def predict_raw(model: ResidualLSTM, norm: Normalization, windows: np.ndarray, batch: int = 4096) -> np.ndarray:
    """Raw windows (n, p, n_in) -> raw residual predictions (n, n_out) with the model in eval mode (CPU)."""
    w = _finite_array(windows, "windows", 3)
    was_training = model.training
    model.eval()
    device = next(model.parameters()).device
    out = []
    with torch.inference_mode():
        for start in range(0, w.shape[0], batch):
            z = torch.from_numpy(norm.normalize_features(w[start : start + batch]).astype(np.float32))
            out.append(model(z.to(device)).cpu().numpy().astype(np.float64))
    model.train(was_training)
    if not out:
        return np.zeros((0, norm.n_out))
    return norm.denormalize_targets(np.concatenate(out))


# ---- export ------------------------------------------------------------------------------------------------


def export(model: ResidualLSTM, path: str | os.PathLike, norm: Normalization, metadata: dict | None = None) -> Path:
    """Write `model` (float32 weights), `norm` (float64) and JSON-able `metadata` to one .safetensors file.

    Required metadata keys: feature_set ("paper" | "state"), nx, dt, nominal_fingerprint; window (5).
    Optional: state_layout, training history, config... (non-string values are stored as JSON text).
    """
    meta = {"window": 5, "feature_set": "paper", "dt": 0.01, "nominal_fingerprint": ""}
    meta.update(metadata or {})
    if "nx" not in meta:
        meta["nx"] = model.n_out
    if norm.n_in != model.n_in or norm.n_out != model.n_out:
        raise ValueError(
            f"export: normalization sizes ({norm.n_in}, {norm.n_out}) differ from the model's "
            f"({model.n_in}, {model.n_out})"
        )
    meta.update(format=FORMAT_NAME, format_version=FORMAT_VERSION, n_in=model.n_in, n_out=model.n_out,
                hidden=model.hidden, layers=model.layers)  # fmt: skip
    text = {k: v if isinstance(v, str) else (repr(v) if isinstance(v, float) else json.dumps(v))
            for k, v in meta.items()}  # fmt: skip
    tensors = {k: v.detach().to("cpu", torch.float32).contiguous() for k, v in model.state_dict().items()}
    for name in ("x_mean", "x_std", "y_mean", "y_std"):
        tensors[f"norm.{name}"] = torch.from_numpy(getattr(norm, name).astype(np.float64))
    path = Path(path)
    save_file(tensors, str(path), metadata=text)
    return path


# ---- residual data sets ---------------------------------------------------------------------------------------------


def residuals(nominal_arm: Any, x: np.ndarray, u: np.ndarray, dt: float, substeps: int = 1) -> np.ndarray:
    """One-step residuals of the nominal model (eq. 13): row k-1 holds ``dx_k = x_k - f_nom(x_{k-1}, u_{k-1})``.

    Args:
        nominal_arm: object with ``step(x, u, dt, substeps)`` (e.g. ``lbmpc.FlexibleArm`` of the nominal params).
        x: measured states x_0 .. x_n, shape (n+1, nx).
        u: applied inputs u_0 .. u_{n-1}, shape (n, 2) (the commanded input; the controller does not know noise).
        dt: sampling time [s].
    Returns:
        (n, nx): dx_1 .. dx_n.
    """
    x = _finite_array(x, "x", 2)
    u = _finite_array(u, "u", 2)
    if x.shape[0] != u.shape[0] + 1 or u.shape[0] < 1:
        raise ValueError(f"x, u: expected shapes (n+1, nx) and (n, nu) with n >= 1, got {x.shape} and {u.shape}")
    predicted = np.array([nominal_arm.step(x[k], u[k], dt, substeps) for k in range(u.shape[0])])
    return x[1:] - predicted.reshape(x[1:].shape)


def feature_rows(feature_set: str, x: np.ndarray, u: np.ndarray, dx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Feature rows and their one-step-ahead targets for k = 1 .. n-1, in the column layout of
    ``lbmpc.FeatureLayout.of(feature_set, nx)`` (the controller's own definition).

    Args:
        feature_set: "paper" (row ``[dx_k, u_k]``) or "state" (row ``[x_k, dx_k, u_k]``).
        x: x_0 .. x_n (n+1, nx); u: u_0 .. u_{n-1} (n, 2); dx: dx_1 .. dx_n (n, nx) from `residuals`.
    Returns:
        features (n-1, n_in) for k = 1 .. n-1 and targets (n-1, nx) = dx_{k+1}.
    """
    from lbmpc._core import FeatureLayout

    if feature_set not in FEATURE_SETS:
        raise ValueError(f"feature_set: expected one of {FEATURE_SETS}, got {feature_set!r}")
    n = u.shape[0]
    if x.shape[0] != n + 1 or dx.shape != (n, x.shape[1]) or n < 2:
        raise ValueError(f"x, u, dx: expected (n+1, nx), (n, 2), (n, nx), n >= 2; got {x.shape}, {u.shape}, {dx.shape}")
    nx, nu = x.shape[1], u.shape[1]
    layout = FeatureLayout.of(feature_set, nx, nu)
    k = np.arange(1, n)  # feature time indices
    rows = np.empty((n - 1, layout.width))
    if layout.has_state:
        rows[:, layout.x_column : layout.x_column + nx] = x[k]
    rows[:, layout.dx_column : layout.dx_column + nx] = dx[k - 1]
    rows[:, layout.u_column : layout.u_column + nu] = u[k]
    return rows, dx[k]


def make_windows(features: np.ndarray, targets: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray]:
    """All windows of `window` consecutive rows (oldest first) and the target of each window's last row.

    Returns (m, window, n_in) and (m, n_out) with m = len(features) - window + 1: window j holds rows
    j .. j+window-1 and its target is targets[j+window-1].
    """
    if not isinstance(window, int) or window < 1:
        raise ValueError(f"window: expected an integer >= 1, got {window!r}")
    m = features.shape[0] - window + 1
    if m < 1:
        raise ValueError(f"window: {window} rows do not fit in {features.shape[0]} samples")
    index = np.arange(m)[:, None] + np.arange(window)[None, :]
    return features[index], targets[window - 1 :]


@dataclass(frozen=True)
class ResidualData:
    """Windows of the time-ordered train and test parts, raw (not normalized), and the training statistics."""

    train_windows: np.ndarray  # (m_train, p, n_in)
    train_targets: np.ndarray  # (m_train, nx)
    test_windows: np.ndarray  # (m_test, p, n_in)
    test_targets: np.ndarray  # (m_test, nx)
    test_time_index: np.ndarray  # (m_test,) sample index k+1 of each test target dx_{k+1}
    norm: Normalization


def split_windows(features: np.ndarray, targets: np.ndarray, window: int, train_fraction: float = 0.8) -> ResidualData:
    """Split the rows in time order (first `train_fraction` train, the rest test), then window each part on its own,
    so no test row enters a training window; the normalization uses the training rows only."""
    if not 0.0 < train_fraction < 1.0:
        raise ValueError(f"train_fraction: expected a value in (0, 1), got {train_fraction!r}")
    n = features.shape[0]
    n_train = round(train_fraction * n)
    if n_train < window or n - n_train < window:
        raise ValueError(f"{n} samples are too few for window {window} with train_fraction {train_fraction}")
    norm = Normalization.from_data(features[:n_train], targets[:n_train])
    train_w, train_y = make_windows(features[:n_train], targets[:n_train], window)
    test_w, test_y = make_windows(features[n_train:], targets[n_train:], window)
    # Row r of `features` is sample k = r + 1; its target is dx_{k+1} = dx at sample r + 2.
    test_index = np.arange(n_train + window - 1, n) + 2
    return ResidualData(train_w, train_y, test_w, test_y, test_index, norm)


# ---- training ----------------------------------------------------------------------------------------------------


def _resolve_device(device: str) -> torch.device:
    if device not in ("cpu", "cuda") and not device.startswith("cuda:"):
        raise ValueError(f"device: expected 'cpu' or 'cuda', got {device!r}")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device: {device!r} was asked for but torch.cuda.is_available() is False")
    return torch.device(device)


def _mse(model: ResidualLSTM, windows: torch.Tensor, targets: torch.Tensor, batch: int = 4096) -> float:
    model.eval()
    total = 0.0
    with torch.inference_mode():
        for start in range(0, windows.shape[0], batch):
            diff = model(windows[start : start + batch]) - targets[start : start + batch]
            total += float(diff.pow(2).sum())
    return total / (windows.shape[0] * targets.shape[1])


def train(
    model: ResidualLSTM,
    data: ResidualData,
    *,
    lr: float = 5e-4,
    epochs: int = 6,
    batch_size: int = 64,
    seed: int = 0,
    device: str = "cpu",
    progress: bool = True,
) -> dict[str, list[float]]:
    """Adam on the MSE of the normalized residual (eq. 7), shuffled mini-batches from a seeded generator.

    Returns the history ``{"train_loss": [...], "test_loss": [...]}`` (per epoch; train = mean over the epoch's
    batches with dropout on, test = eval mode after the epoch), both in normalized units.
    """
    from tqdm import tqdm

    for name, value in (("epochs", epochs), ("batch_size", batch_size)):
        if not isinstance(value, int) or value < 1:
            raise ValueError(f"{name}: expected an integer >= 1, got {value!r}")
    if not (math.isfinite(lr) and lr > 0):
        raise ValueError(f"lr: expected a finite value > 0, got {lr!r}")
    dev = _resolve_device(device)
    torch.manual_seed(seed)  # dropout masks
    generator = torch.Generator().manual_seed(seed)
    norm = data.norm

    def tensors(windows: np.ndarray, targets: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        w = torch.from_numpy(norm.normalize_features(windows).astype(np.float32)).to(dev)
        return w, torch.from_numpy(norm.normalize_targets(targets).astype(np.float32)).to(dev)

    train_w, train_y = tensors(data.train_windows, data.train_targets)
    test_w, test_y = tensors(data.test_windows, data.test_targets)
    model.to(dev)
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    loss_fn = torch.nn.MSELoss()
    history: dict[str, list[float]] = {"train_loss": [], "test_loss": []}
    n = train_w.shape[0]
    for epoch in range(epochs):
        model.train()
        order = torch.randperm(n, generator=generator).to(dev)
        total = 0.0
        batches = tqdm(range(0, n, batch_size), desc=f"epoch {epoch + 1}/{epochs}", disable=not progress, leave=False)
        for start in batches:
            idx = order[start : start + batch_size]
            optimizer.zero_grad()
            loss = loss_fn(model(train_w[idx]), train_y[idx])
            loss.backward()
            optimizer.step()
            total += loss.item() * idx.shape[0]
        history["train_loss"].append(total / n)
        history["test_loss"].append(_mse(model, test_w, test_y))
    model.to("cpu").eval()
    return history


# ---- configuration and the Fig. 5 job ---------------------------------------------------------------------------


# Tables of a config file that belong to `lbmpc reproduce`, not to the fit (see lbmpc.experiments).
OTHER_COMMAND_TABLES = ("mpc", "feedback", "experiment")


def _within(value: int, limit: str) -> bool:
    lo, hi = LSTM_LIMITS[limit]
    return lo <= value <= hi


@dataclass(frozen=True)
class FitConfig:
    """Every setting of `fit`; the defaults are the paper's values (configs/paper.toml holds the same)."""

    # [plant]: the actual plant the data come from
    uncertainty: float = 0.2  # parameter perturbation level in [0, 1)
    n_modes: int = 2  # assumed modes of the flexible link
    noise_variance: float = 0.2  # joint-torque noise variance [(N m)^2]
    substeps: int = 1  # RK4 substeps per sample (plant and nominal model)
    # [data]
    duration: float = 150.0  # excitation length [s]
    dt: float = 0.01  # sampling time [s]
    amplitude: float = 6.0  # excitation u_k = -amplitude cos(omega k dt) on both joints [N m]
    omega: float = 0.1  # [rad/s]
    feature_set: str = "paper"  # "paper" [dx, u] or "state" [x, dx, u]
    window: int = 5  # p
    train_fraction: float = 0.8
    # [model]
    hidden: int = 512
    layers: int = 2
    dropout: float = 0.3  # between LSTM layers only (PyTorch semantics)
    # [training]
    lr: float = 5e-4
    epochs: int = 6
    batch_size: int = 64
    device: str = "cpu"
    threads: int = 1  # torch CPU threads for training (0: PyTorch's default; 1: no stalls on shared cores)
    seed: int = 0  # perturbation signs, torque noise, weight init, dropout, batch order

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            wanted = {"float": float, "int": int, "str": str}[f.type]
            if wanted is float and isinstance(value, int) and not isinstance(value, bool):
                object.__setattr__(self, f.name, float(value))
            elif not isinstance(value, wanted) or isinstance(value, bool):
                raise ValueError(f"{f.name}: expected a {f.type}, got {value!r}")
        checks = [
            ("uncertainty", 0.0 <= self.uncertainty < 1.0, "[0, 1)"),
            ("n_modes", 1 <= self.n_modes <= 4, "1..4"),
            ("noise_variance", 0.0 <= self.noise_variance < math.inf, ">= 0"),
            ("substeps", 1 <= self.substeps <= 100, "1..100"),
            ("duration", 0.0 < self.duration < math.inf, "> 0"),
            ("dt", 0.0 < self.dt <= 1.0, "(0, 1]"),
            ("amplitude", math.isfinite(self.amplitude), "finite"),
            ("omega", math.isfinite(self.omega), "finite"),
            ("feature_set", self.feature_set in FEATURE_SETS, " or ".join(FEATURE_SETS)),
            ("window", _within(self.window, "window"), "{}..{}".format(*LSTM_LIMITS["window"])),
            ("train_fraction", 0.0 < self.train_fraction < 1.0, "(0, 1)"),
            ("hidden", _within(self.hidden, "hidden"), "{}..{}".format(*LSTM_LIMITS["hidden"])),
            ("layers", _within(self.layers, "layers"), "{}..{}".format(*LSTM_LIMITS["layers"])),
            ("dropout", 0.0 <= self.dropout < 1.0, "[0, 1)"),
            ("lr", 0.0 < self.lr < math.inf, "> 0"),
            ("epochs", 1 <= self.epochs <= 10000, "1..10000"),
            ("batch_size", 1 <= self.batch_size <= 1_000_000, "1..1000000"),
            ("threads", 0 <= self.threads <= 1024, "0..1024"),
            ("seed", self.seed >= 0, ">= 0"),
        ]
        for name, ok, allowed in checks:
            if not ok:
                raise ValueError(f"{name}: expected {allowed}, got {getattr(self, name)!r}")

    @classmethod
    def from_toml(cls, path: str | os.PathLike, **overrides: Any) -> FitConfig:
        """Read a config file ([plant], [data], [model], [training] tables of the fields), then apply overrides."""
        with open(path, "rb") as f:
            try:
                document = tomllib.load(f)
            except tomllib.TOMLDecodeError as error:
                raise ValueError(f"{path}: invalid TOML: {error}") from error
        values: dict[str, Any] = {}
        known = {f.name for f in fields(cls)}
        for table, entries in document.items():
            if table in OTHER_COMMAND_TABLES:
                continue
            if table not in ("plant", "data", "model", "training") or not isinstance(entries, dict):
                raise ValueError(f"{path}: unknown table [{table}] (expected plant, data, model, training)")
            for key, value in entries.items():
                if key not in known:
                    raise ValueError(f"{path}: unknown setting '{key}' in [{table}]")
                values[key] = value
        values.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**values)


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


def fit(config: FitConfig, out_dir: str | os.PathLike, progress: bool = True) -> FitResult:
    """The paper's Fig. 5 job: data from the actual plant, training, export, metrics and the residual figure.

    Writes out_dir/model.safetensors, out_dir/fit_metrics.json and out_dir/fig5_residuals.png.
    """
    from lbmpc import ArmParams, FlexibleArm
    from lbmpc.plant import ActualPlant, paper_excitation, simulate
    from lbmpc.plots import plot_residual_fit

    start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    c = config
    nominal_params = ArmParams(n_modes=c.n_modes)
    actual_params = nominal_params.perturbed(c.uncertainty, c.seed)
    plant = ActualPlant(actual_params, dt=c.dt, noise_variance=c.noise_variance, seed=c.seed, substeps=c.substeps)
    n = round(c.duration / c.dt)
    sim = simulate(plant, np.zeros(plant.nx), paper_excitation(n, c.dt, c.amplitude, c.omega), progress=progress)
    dx = residuals(FlexibleArm(nominal_params), sim.x, sim.u, c.dt, c.substeps)
    # The part of dx that the data can explain: f_actual - f_nom at the measured states, without the torque noise.
    noise_free = dx - residuals(plant.arm, sim.x, sim.u, c.dt, c.substeps)
    features, targets = feature_rows(c.feature_set, sim.x, sim.u, dx)
    data = split_windows(features, targets, c.window, c.train_fraction)

    threads = torch.get_num_threads()
    if c.threads:
        torch.set_num_threads(c.threads)
    torch.manual_seed(c.seed)
    model = ResidualLSTM(features.shape[1], targets.shape[1], hidden=c.hidden, layers=c.layers, dropout=c.dropout)
    try:
        history = train(model, data, lr=c.lr, epochs=c.epochs, batch_size=c.batch_size, seed=c.seed,
                        device=c.device, progress=progress)  # fmt: skip
    finally:
        torch.set_num_threads(threads)
    predicted = predict_raw(model, data.norm, data.test_windows)
    test_noise_free = noise_free[data.test_time_index - 1]  # row j of dx is dx_{j+1}
    layout = state_layout(c.n_modes)
    metrics = {
        "config": asdict(c),
        "seed": c.seed,
        "nominal_fingerprint": nominal_params.fingerprint(),
        "actual_fingerprint": actual_params.fingerprint(),
        "state_layout": layout,
        "n_train_windows": int(data.train_windows.shape[0]),
        "n_test_windows": int(data.test_windows.shape[0]),
        **history,
        "test": residual_metrics(data.test_targets, predicted),
        "test_vs_noise_free_residual": residual_metrics(test_noise_free, predicted),
    }
    model_path = export(
        model,
        out / "model.safetensors",
        data.norm,
        {
            "feature_set": c.feature_set,
            "window": c.window,
            "nx": plant.nx,
            "dt": c.dt,
            "nominal_fingerprint": nominal_params.fingerprint(),
            "actual_fingerprint": actual_params.fingerprint(),
            "state_layout": layout,
            "dropout": c.dropout,
            "train_loss": history["train_loss"],
            "test_loss": history["test_loss"],
            "config": asdict(c),
        },
    )
    figure_path = plot_residual_fit(
        data.test_time_index * c.dt, data.test_targets, predicted, layout, out / "fig5_residuals.png",
        title=f"residual fit on the test data, uncertainty {c.uncertainty}", noise_free=test_noise_free,
    )  # fmt: skip
    wall = time.perf_counter() - start
    metrics["wall_time_s"] = wall
    metrics_path = out / "fit_metrics.json"
    metrics_path.write_text(json.dumps(metrics, indent=2) + "\n")
    return FitResult(model_path, metrics_path, figure_path, metrics, wall)
