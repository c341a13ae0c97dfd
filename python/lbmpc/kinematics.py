"""Rigid two-link kinematics of the arm (modes at rest) along a sampled tip path.

There is one rigid inverse kinematics, the C++ ``lbmpc.rigid_inverse_kinematics`` (cpp/src/inverse_kinematics.cpp)
that the controller uses for its rigid state reference; here it is chained along a path the way the controller
chains it over its horizon: each sample takes the elbow branch (and the multiple of 2 pi) nearest to the angles of
the sample before, the first sample those nearest to ``start``. A tip outside the reachable annulus
``|L2 - L1| <= |p| <= L1 + L2`` is mapped to the nearest reachable radius in the same direction (it is not refused).
"""

from __future__ import annotations

import numpy as np

from lbmpc._core import rigid_inverse_kinematics

__all__ = ["joint_angles", "joint_trajectory"]


def joint_angles(tip: np.ndarray, L1: float, L2: float, start: np.ndarray = (0.0, 0.0)) -> np.ndarray:
    """Joint angles (n, 2) [rad] of the rigid arm along the tip path ``tip`` (n, 2) [m], continuous along the path.

    Sample k is ``lbmpc.rigid_inverse_kinematics(L1, L2, tip[k], near)`` with ``near`` the angles of sample k-1
    (of sample 0: ``start``, e.g. the joint angles of the initial state; the zero state is where every task starts).
    """
    tip = np.asarray(tip, dtype=float)
    if tip.ndim != 2 or tip.shape[1] != 2 or len(tip) < 1 or not np.all(np.isfinite(tip)):
        raise ValueError(f"tip: expected a finite (n, 2) array with n >= 1, got shape {tip.shape}")
    angles = np.empty_like(tip)
    near = np.asarray(start, dtype=float)
    for k, point in enumerate(tip):
        near = angles[k] = rigid_inverse_kinematics(L1, L2, point, near)
    return angles


def joint_trajectory(
    tip: np.ndarray, dt: float, L1: float, L2: float, start: np.ndarray = (0.0, 0.0)
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rigid joint angles (``joint_angles``), rates and accelerations (each (n, 2)) along a sampled tip path.

    Rates and accelerations are second-order finite differences of the sampled angles (np.gradient), accurate
    to O(dt^2) for smooth paths.
    """
    if not np.isfinite(dt) or dt <= 0.0:
        raise ValueError(f"dt: expected a finite value > 0, got {dt!r}")
    theta = joint_angles(tip, L1, L2, start)
    if theta.shape[0] < 3:
        raise ValueError(f"tip: expected at least 3 samples to differentiate, got {theta.shape[0]}")
    theta_dot = np.gradient(theta, dt, axis=0, edge_order=2)
    theta_ddot = np.gradient(theta_dot, dt, axis=0, edge_order=2)
    return theta, theta_dot, theta_ddot
