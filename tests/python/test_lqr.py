"""Our doubling DARE solver against scipy's independent Schur-method solution."""

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from lbmpc.lqr import lqr_gain, solve_dare


@pytest.mark.parametrize("seed", range(5))
def test_dare_matches_scipy_on_random_systems(seed):
    rng = np.random.default_rng(seed)
    n, m = 6, 2
    A = rng.normal(size=(n, n)) * 0.6  # may be open-loop unstable
    B = rng.normal(size=(n, m))
    L = rng.normal(size=(n, n))
    Q = L @ L.T + 0.1 * np.eye(n)
    R = np.diag(rng.uniform(0.5, 2.0, m))
    X = solve_dare(A, B, Q, R)
    X_ref = solve_discrete_are(A, B, Q, R)
    np.testing.assert_allclose(X, X_ref, rtol=1e-8, atol=1e-10 * np.abs(X_ref).max())
    K, _ = lqr_gain(A, B, Q, R)
    K_ref = np.linalg.solve(R + B.T @ X_ref @ B, B.T @ X_ref @ A)
    np.testing.assert_allclose(K, K_ref, rtol=1e-7, atol=1e-10)
    assert np.max(np.abs(np.linalg.eigvals(A - B @ K))) < 1.0


def test_dare_on_the_linearized_arm_matches_scipy():
    import lbmpc

    arm = lbmpc.FlexibleArm(lbmpc.ArmParams())
    A, B = arm.linearize(np.zeros(arm.nx), np.zeros(2), 0.01)
    Q = np.diag([1e3, 1e3, 1e2, 1e2, 1.0, 1.0, 1.0, 1.0])
    R = np.eye(2) * 1e-2
    X = solve_dare(A, B, Q, R)
    X_ref = solve_discrete_are(A, B, Q, R)
    np.testing.assert_allclose(X, X_ref, rtol=1e-6, atol=1e-9 * np.abs(X_ref).max())


def test_dare_rejects_bad_arguments():
    with pytest.raises(ValueError, match="R"):
        solve_dare(np.eye(2), np.eye(2), np.eye(2), -np.eye(2))
    with pytest.raises(ValueError, match="B"):
        solve_dare(np.eye(2), np.eye(3), np.eye(2), np.eye(3))
    with pytest.raises(ValueError, match="stabilizable"):
        solve_dare(np.eye(2) * 2.0, np.zeros((2, 1)), np.eye(2), np.eye(1))
