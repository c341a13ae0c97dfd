"""Training of the residual network: Adam on the MSE of the normalized residual (paper eq. 7)."""

from __future__ import annotations

import math

import numpy as np
import torch

from lbmpc.learning.datasets import ResidualData
from lbmpc.learning.network import ResidualLSTM

__all__ = ["train"]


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
