"""Tracking metrics (paper eq. 26)."""

from __future__ import annotations

import numpy as np

__all__ = ["tip_rmse"]


def tip_rmse(tip: np.ndarray, reference: np.ndarray) -> dict[str, float]:
    """RMSE of the tip path against the reference, both (n, 2) [m]: eq. (26) per coordinate, combined
    (sqrt of the mean squared Euclidean error) and the largest Euclidean error."""
    tip = np.asarray(tip, dtype=float)
    reference = np.asarray(reference, dtype=float)
    if tip.ndim != 2 or tip.shape[1] != 2 or tip.shape != reference.shape or tip.shape[0] < 1:
        raise ValueError(f"tip, reference: expected (n, 2) arrays of one shape, got {tip.shape} and {reference.shape}")
    error = tip - reference
    if not np.all(np.isfinite(error)):
        return {"rmse": float("inf"), "rmse_x": float("inf"), "rmse_y": float("inf"), "max_err": float("inf")}
    squared = np.mean(error**2, axis=0)
    return {
        "rmse": float(np.sqrt(squared.sum())),
        "rmse_x": float(np.sqrt(squared[0])),
        "rmse_y": float(np.sqrt(squared[1])),
        "max_err": float(np.max(np.linalg.norm(error, axis=1))),
    }
