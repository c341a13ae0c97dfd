"""Checks of arguments shared by the Python modules: a clear ValueError naming the argument."""

from __future__ import annotations

import numpy as np

__all__ = ["check_positive", "finite_array"]


def check_positive(name: str, value: float, allow_zero: bool = False) -> float:
    """``value`` as a float if it is finite and > 0 (>= 0 with ``allow_zero``), else ValueError naming ``name``."""
    value = float(value)
    if not np.isfinite(value) or (value < 0.0 if allow_zero else value <= 0.0):
        raise ValueError(f"{name}: expected a finite value {'>= 0' if allow_zero else '> 0'}, got {value!r}")
    return value


def finite_array(value: object, name: str, ndim: int) -> np.ndarray:
    """``value`` as a float64 array with ``ndim`` dimensions and finite entries, else ValueError naming ``name``."""
    a = np.asarray(value, dtype=np.float64)
    if a.ndim != ndim:
        raise ValueError(f"{name}: expected a {ndim}-d float array, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected finite values")
    return a
