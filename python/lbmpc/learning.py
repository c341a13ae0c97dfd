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
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import save_file

FORMAT_NAME = "lbmpc.residual_lstm"
FORMAT_VERSION = "1"
FEATURE_SETS = ("paper", "state")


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
        for name, value, lo, hi in (("n_in", n_in, 1, 1000), ("n_out", n_out, 1, 1000),
                                    ("hidden", hidden, 8, 1024), ("layers", layers, 1, 3)):  # fmt: skip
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


def predict_raw(
    model: ResidualLSTM, norm: Normalization, windows: np.ndarray, batch: int = 4096
) -> np.ndarray:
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


def export(
    model: ResidualLSTM, path: str | os.PathLike, norm: Normalization, metadata: dict | None = None
) -> Path:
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
