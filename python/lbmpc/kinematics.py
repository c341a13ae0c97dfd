"""Rigid two-link kinematics of the arm (modes at rest): the map between joint angles and the tip."""

from __future__ import annotations

import numpy as np

__all__ = ["joint_trajectory", "rigid_forward_kinematics", "rigid_inverse_kinematics"]


def rigid_forward_kinematics(theta: np.ndarray, L1: float, L2: float) -> np.ndarray:
    """Tip positions (n, 2) [m] of joint angles ``theta`` (n, 2) [rad] with the flexible link undeformed."""
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    phi = theta[:, 0] + theta[:, 1]
    return np.column_stack([L1 * np.cos(theta[:, 0]) + L2 * np.cos(phi), L1 * np.sin(theta[:, 0]) + L2 * np.sin(phi)])


def rigid_inverse_kinematics(tip: np.ndarray, L1: float, L2: float, elbow_sign: float = 1.0) -> np.ndarray:
    """Joint angles (n, 2) [rad] that put the undeformed tip at ``tip`` (n, 2) [m].

    ``elbow_sign`` (+1 or -1) picks the branch of theta2 = +-acos(...). Points outside the annulus
    |L2 - L1| <= |p| <= L1 + L2 raise ValueError; points on its edges (cos theta2 = +-1 up to 1e-12) are accepted.
    Angles are unwrapped along the path so that a continuous tip path gives continuous joint angles.
    """
    tip = np.atleast_2d(np.asarray(tip, dtype=float))
    if tip.ndim != 2 or tip.shape[1] != 2 or not np.all(np.isfinite(tip)):
        raise ValueError(f"tip: expected a finite (n, 2) array, got shape {tip.shape}")
    if elbow_sign not in (1.0, -1.0):
        raise ValueError(f"elbow_sign: expected +1 or -1, got {elbow_sign!r}")
    r2 = np.sum(tip**2, axis=1)
    cos_theta2 = (r2 - L1**2 - L2**2) / (2.0 * L1 * L2)
    outside = np.abs(cos_theta2) > 1.0 + 1e-12
    if np.any(outside):
        k = int(np.argmax(outside))
        raise ValueError(
            f"tip: sample {k} at |p| = {np.sqrt(r2[k]):.4f} m is outside the reachable annulus "
            f"[{abs(L2 - L1):.4f}, {L1 + L2:.4f}] m"
        )
    theta2 = elbow_sign * np.arccos(np.clip(cos_theta2, -1.0, 1.0))
    theta1 = np.arctan2(tip[:, 1], tip[:, 0]) - np.arctan2(L2 * np.sin(theta2), L1 + L2 * np.cos(theta2))
    return np.unwrap(np.column_stack([theta1, theta2]), axis=0)


def joint_trajectory(
    tip: np.ndarray, dt: float, L1: float, L2: float, elbow_sign: float = 1.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rigid joint angles, rates and accelerations (each (n, 2)) along a sampled tip path.

    Rates and accelerations are second-order finite differences of the sampled angles (np.gradient), accurate
    to O(dt^2) for smooth paths.
    """
    if not np.isfinite(dt) or dt <= 0.0:
        raise ValueError(f"dt: expected a finite value > 0, got {dt!r}")
    theta = rigid_inverse_kinematics(tip, L1, L2, elbow_sign)
    if theta.shape[0] < 3:
        raise ValueError(f"tip: expected at least 3 samples to differentiate, got {theta.shape[0]}")
    theta_dot = np.gradient(theta, dt, axis=0, edge_order=2)
    theta_ddot = np.gradient(theta_dot, dt, axis=0, edge_order=2)
    return theta, theta_dot, theta_ddot
