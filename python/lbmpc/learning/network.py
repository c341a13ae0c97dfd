"""The residual network: a stacked LSTM with a linear head, and its prediction on raw windows.

Dropout follows PyTorch ``nn.LSTM`` semantics: it acts only between stacked LSTM layers (not after the last
layer, not on the head), so it has no effect with one layer.
"""

from __future__ import annotations

import numpy as np
import torch

from lbmpc._core import LSTM_LIMITS
from lbmpc.arguments import finite_array
from lbmpc.learning.normalization import Normalization

__all__ = ["ResidualLSTM", "predict_raw"]


class ResidualLSTM(torch.nn.Module):
    """Stacked LSTM + linear head: normalized windows (batch, p, n_in) -> normalized dx (batch, n_out).

    n_in is the width of a feature row (``lbmpc.FeatureLayout.of(feature_set, nx).width``), n_out = nx; hidden,
    layers and nx are bounded by ``lbmpc.LSTM_LIMITS`` (what the C++ ``lbmpc.Lstm`` loads)."""

    def __init__(self, n_in: int, n_out: int, hidden: int = 512, layers: int = 2, dropout: float = 0.3):
        super().__init__()
        limits = {"n_out": LSTM_LIMITS["nx"], "hidden": LSTM_LIMITS["hidden"], "layers": LSTM_LIMITS["layers"]}
        for name, value in (("n_out", n_out), ("hidden", hidden), ("layers", layers)):
            lo, hi = limits[name]
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise ValueError(f"ResidualLSTM.{name}: expected an integer in {lo}..{hi}, got {value!r}")
        if isinstance(n_in, bool) or not isinstance(n_in, int) or n_in < 1:
            raise ValueError(f"ResidualLSTM.n_in: expected an integer >= 1, got {n_in!r}")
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
    w = finite_array(windows, "windows", 3)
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
