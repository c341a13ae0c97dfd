"""Discrete-time infinite-horizon LQR on SciPy's Riccati solver (``scipy.linalg.solve_discrete_are``)."""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_discrete_are

__all__ = ["lqr_gain", "solve_dare"]


def _matrix(name: str, matrix: np.ndarray, shape: tuple[int | None, int | None]) -> np.ndarray:
    matrix = np.asarray(matrix, dtype=float)
    ok = matrix.ndim == 2 and all(want is None or got == want for got, want in zip(matrix.shape, shape, strict=True))
    if not ok or not np.all(np.isfinite(matrix)):
        wanted = ", ".join("m" if s is None else str(s) for s in shape)
        raise ValueError(f"{name}: expected a finite ({wanted}) matrix, got shape {matrix.shape}")
    return matrix


def solve_dare(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Stabilizing solution X of X = A'XA - A'XB (R + B'XB)^-1 B'XA + Q, symmetric.

    A (n, n), B (n, m), Q (n, n) symmetric positive semidefinite, R (m, m) symmetric positive definite; ValueError
    when no stabilizing solution exists ((A, B) not stabilizable or (A, Q^1/2) not detectable on the unit circle).
    """
    A = np.asarray(A, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"A: expected a square matrix, got shape {A.shape}")
    n = A.shape[0]
    A = _matrix("A", A, (n, n))
    B = _matrix("B", B, (n, None))
    Q = _matrix("Q", Q, (n, n))
    R = _matrix("R", R, (B.shape[1], B.shape[1]))
    if np.min(np.linalg.eigvalsh(0.5 * (R + R.T))) <= 0.0:
        raise ValueError("R: expected a symmetric positive definite matrix")
    try:
        X = solve_discrete_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as error:
        raise ValueError(f"solve_dare: no stabilizing solution (is (A, B) stabilizable?): {error}") from None
    return 0.5 * (X + X.T)


def lqr_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Infinite-horizon discrete LQR: (K, X) with u = -K x and cost-to-go x' X x of sum_k x_k'Q x_k + u_k'R u_k."""
    X = solve_dare(A, B, Q, R)
    B = np.asarray(B, dtype=float)
    K = np.linalg.solve(np.asarray(R, dtype=float) + B.T @ X @ B, B.T @ X @ np.asarray(A, dtype=float))
    return K, X
