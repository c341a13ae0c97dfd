"""The LQR against truths that do not come from a Riccati solver: the Riccati equation itself, the closed-loop
cost summed along simulated trajectories, and the cost of other gains."""

import numpy as np
import pytest

from lbmpc.lqr import lqr_gain, solve_dare


def random_system(seed, n=6, m=2):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n)) * 0.6  # may be open-loop unstable
    B = rng.normal(size=(n, m))
    L = rng.normal(size=(n, n))
    return A, B, L @ L.T + 0.1 * np.eye(n), np.diag(rng.uniform(0.5, 2.0, m))


def riccati_residual(A, B, Q, R, X):
    """|| A'XA - A'XB (R + B'XB)^-1 B'XA + Q - X || / || X ||, 0 for a solution."""
    gain = np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A)
    return np.linalg.norm(A.T @ X @ A - A.T @ X @ B @ gain + Q - X) / np.linalg.norm(X)


def summed_cost(A, B, Q, R, K, x0):
    """sum_k x_k'Q x_k + u_k'R u_k of u = -K x from x0, by simulation until the state has decayed by 1e-10."""
    total, x = 0.0, x0.copy()
    while np.linalg.norm(x) > 1e-10 * np.linalg.norm(x0):
        u = -K @ x
        total += x @ Q @ x + u @ R @ u
        x = A @ x + B @ u
    return total


@pytest.mark.parametrize("seed", range(5))
def test_lqr_solves_the_riccati_equation_and_its_cost_is_the_summed_closed_loop_cost(seed):
    A, B, Q, R = random_system(seed)
    K, X = lqr_gain(A, B, Q, R)
    assert riccati_residual(A, B, Q, R, X) < 1e-10
    np.testing.assert_array_equal(X, X.T)
    assert np.min(np.linalg.eigvalsh(X)) > 0.0
    assert np.max(np.abs(np.linalg.eigvals(A - B @ K))) < 1.0  # the stabilizing solution
    x0 = np.random.default_rng(100 + seed).normal(size=A.shape[0])
    optimal = summed_cost(A, B, Q, R, K, x0)
    assert optimal == pytest.approx(x0 @ X @ x0, rel=1e-8)
    # Any other gain that still stabilizes costs more from the same start.
    rng = np.random.default_rng(200 + seed)
    for _ in range(5):
        other = K + 0.02 * np.linalg.norm(K) * rng.normal(size=K.shape)
        if np.max(np.abs(np.linalg.eigvals(A - B @ other))) < 0.99:
            assert summed_cost(A, B, Q, R, other, x0) > optimal


def test_lqr_stabilizes_the_linearized_arm():
    import lbmpc

    arm = lbmpc.FlexibleArm(lbmpc.ArmParams())
    A, B = arm.linearize(np.zeros(arm.nx), np.zeros(2), 0.01)
    Q = np.diag([1e3, 1e3, 1e2, 1e2, 1.0, 1.0, 1.0, 1.0])
    R = np.eye(2) * 1e-2
    K, X = lqr_gain(A, B, Q, R)
    assert riccati_residual(A, B, Q, R, X) < 1e-9
    assert np.max(np.abs(np.linalg.eigvals(A - B @ K))) < 1.0


def test_dare_rejects_bad_arguments():
    with pytest.raises(ValueError, match="R: expected a symmetric positive definite"):
        solve_dare(np.eye(2), np.eye(2), np.eye(2), -np.eye(2))
    with pytest.raises(ValueError, match=r"B: expected a finite \(2, m\) matrix, got shape \(3, 3\)"):
        solve_dare(np.eye(2), np.eye(3), np.eye(2), np.eye(3))
    with pytest.raises(ValueError, match=r"Q: expected a finite \(2, 2\) matrix"):
        solve_dare(np.eye(2), np.eye(2), np.full((2, 2), np.nan), np.eye(2))
    with pytest.raises(ValueError, match="stabilizable"):
        solve_dare(np.eye(2) * 2.0, np.zeros((2, 1)), np.eye(2), np.eye(1))
