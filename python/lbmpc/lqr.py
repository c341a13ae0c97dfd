"""Discrete-time LQR: the Riccati solution by the structure-preserving doubling algorithm (SDA)."""

from __future__ import annotations

import numpy as np

__all__ = ["lqr_gain", "solve_dare"]


def _square(name: str, matrix: np.ndarray, n: int) -> np.ndarray:
    matrix = np.asarray(matrix, dtype=float)
    if matrix.shape != (n, n) or not np.all(np.isfinite(matrix)):
        raise ValueError(f"{name}: expected a finite ({n}, {n}) matrix, got shape {matrix.shape}")
    return matrix


def solve_dare(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, tol: float = 1e-12, max_iter: int = 100
) -> np.ndarray:
    """Stabilizing solution X of X = A'XA - A'XB (R + B'XB)^-1 B'XA + Q.

    Doubling iteration: A_{k+1} = A_k W^-1 A_k, G_{k+1} = G_k + A_k W^-1 G_k A_k',
    H_{k+1} = H_k + A_k' H_k W^-1 A_k with W = I + G_k H_k, from A_0 = A, G_0 = B R^-1 B', H_0 = Q;
    H_k converges quadratically to X when (A, B) is stabilizable and (A, Q^1/2) detectable.
    """
    A = np.asarray(A, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"A: expected a square matrix, got shape {A.shape}")
    n = A.shape[0]
    B = np.asarray(B, dtype=float)
    if B.ndim != 2 or B.shape[0] != n:
        raise ValueError(f"B: expected shape ({n}, m), got {B.shape}")
    Q = _square("Q", Q, n)
    R = _square("R", R, B.shape[1])
    if np.min(np.linalg.eigvalsh(0.5 * (R + R.T))) <= 0.0:
        raise ValueError("R: expected a symmetric positive definite matrix")
    a = A.copy()
    g = B @ np.linalg.solve(R, B.T)
    h = Q.copy()
    eye = np.eye(n)
    for _ in range(max_iter):
        try:
            with np.errstate(over="ignore", invalid="ignore"):
                w = eye + g @ h
                w_inv_a = np.linalg.solve(w, a)
                w_inv_g = np.linalg.solve(w, g)
                h_next = h + a.T @ h @ w_inv_a
                g = g + a @ w_inv_g @ a.T
                a = a @ w_inv_a
        except np.linalg.LinAlgError:
            break
        if not np.all(np.isfinite(h_next)):
            break
        if np.linalg.norm(h_next - h, ord=1) <= tol * max(1.0, np.linalg.norm(h_next, ord=1)):
            return 0.5 * (h_next + h_next.T)
        h = h_next
    raise ValueError(f"solve_dare: no convergence in {max_iter} doubling steps (is (A, B) stabilizable?)")


def lqr_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Infinite-horizon discrete LQR: (K, X) with u = -K x and cost-to-go x' X x."""
    X = solve_dare(A, B, Q, R)
    B = np.asarray(B, dtype=float)
    K = np.linalg.solve(np.asarray(R, dtype=float) + B.T @ X @ B, B.T @ X @ np.asarray(A, dtype=float))
    return K, X
