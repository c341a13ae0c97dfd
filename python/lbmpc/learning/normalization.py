"""Z-score normalization of the residual model's input features and target residual."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lbmpc.arguments import finite_array

__all__ = ["Normalization"]


@dataclass(frozen=True)
class Normalization:
    """Z-score statistics of the input features (n_in) and of the target residual (n_out)."""

    x_mean: np.ndarray
    x_std: np.ndarray
    y_mean: np.ndarray
    y_std: np.ndarray

    def __post_init__(self) -> None:
        for name in ("x_mean", "x_std", "y_mean", "y_std"):
            object.__setattr__(self, name, finite_array(getattr(self, name), name, 1).copy())
        if self.x_mean.shape != self.x_std.shape or self.y_mean.shape != self.y_std.shape:
            raise ValueError("Normalization: mean and std must have the same length")
        if np.any(self.x_std <= 0) or np.any(self.y_std <= 0):
            raise ValueError("Normalization: std must be > 0 everywhere")

    @classmethod
    def from_data(cls, features: np.ndarray, targets: np.ndarray, min_std: float = 1e-8) -> Normalization:
        """Mean and std per column of `features` (n, n_in) and `targets` (n, n_out), std >= `min_std`."""
        x = finite_array(features, "features", 2)
        y = finite_array(targets, "targets", 2)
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
