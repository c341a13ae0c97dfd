"""Residual data sets (paper Sec. II, eq. 13): residuals of the nominal model, feature rows, windows, the split.

The residual of the nominal model is ``dx_k = x_k - f_nom(x_{k-1}, u_{k-1})``. Row k of the features holds
``x_k``, ``dx_k`` and ``u_k`` in the columns of ``lbmpc.FeatureLayout.of(feature_set, nx)`` (the one definition,
shared with the controller); a window holds the rows ``k-p+1 .. k`` (oldest first) and its target is ``dx_{k+1}``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from lbmpc._core import FEATURE_SETS, FeatureLayout
from lbmpc.arguments import finite_array
from lbmpc.learning.normalization import Normalization

__all__ = ["ResidualData", "feature_rows", "make_windows", "residuals", "split_trajectory_windows", "split_windows"]


def residuals(nominal_arm: Any, x: np.ndarray, u: np.ndarray, dt: float, substeps: int = 1) -> np.ndarray:
    """One-step residuals of the nominal model (eq. 13): row k-1 holds ``dx_k = x_k - f_nom(x_{k-1}, u_{k-1})``.

    Args:
        nominal_arm: object with ``step(x, u, dt, substeps)`` (e.g. ``lbmpc.FlexibleArm`` of the nominal params).
        x: measured states x_0 .. x_n, shape (n+1, nx).
        u: applied inputs u_0 .. u_{n-1}, shape (n, 2) (the commanded input; the controller does not know noise).
        dt: sampling time [s].
    Returns:
        (n, nx): dx_1 .. dx_n.
    """
    x = finite_array(x, "x", 2)
    u = finite_array(u, "u", 2)
    if x.shape[0] != u.shape[0] + 1 or u.shape[0] < 1:
        raise ValueError(f"x, u: expected shapes (n+1, nx) and (n, nu) with n >= 1, got {x.shape} and {u.shape}")
    predicted = np.array([nominal_arm.step(x[k], u[k], dt, substeps) for k in range(u.shape[0])])
    return x[1:] - predicted.reshape(x[1:].shape)


def feature_rows(feature_set: str, x: np.ndarray, u: np.ndarray, dx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Feature rows and their one-step-ahead targets for k = 1 .. n-1, in the column layout of
    ``lbmpc.FeatureLayout.of(feature_set, nx)`` (the controller's own definition).

    Args:
        feature_set: one of ``lbmpc.FEATURE_SETS`` ("paper": row ``[dx_k, u_k]``; "state": ``[x_k, dx_k, u_k]``).
        x: x_0 .. x_n (n+1, nx); u: u_0 .. u_{n-1} (n, nu); dx: dx_1 .. dx_n (n, nx) from `residuals`.
    Returns:
        features (n-1, width) for k = 1 .. n-1 and targets (n-1, nx) = dx_{k+1}.
    """
    if feature_set not in FEATURE_SETS:
        raise ValueError(f"feature_set: expected one of {FEATURE_SETS}, got {feature_set!r}")
    x, u, dx = finite_array(x, "x", 2), finite_array(u, "u", 2), finite_array(dx, "dx", 2)
    n = u.shape[0]
    if x.shape[0] != n + 1 or dx.shape != (n, x.shape[1]) or n < 2:
        raise ValueError(
            f"x, u, dx: expected (n+1, nx), (n, nu), (n, nx), n >= 2; got {x.shape}, {u.shape}, {dx.shape}"
        )
    nx, nu = x.shape[1], u.shape[1]
    layout = FeatureLayout.of(feature_set, nx, nu)
    k = np.arange(1, n)  # feature time indices
    rows = np.empty((n - 1, layout.width))
    if layout.has_state:
        rows[:, layout.x_column : layout.x_column + nx] = x[k]
    rows[:, layout.dx_column : layout.dx_column + nx] = dx[k - 1]
    rows[:, layout.u_column : layout.u_column + nu] = u[k]
    return rows, dx[k]


def make_windows(features: np.ndarray, targets: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray]:
    """All windows of `window` consecutive rows (oldest first) and the target of each window's last row.

    Returns (m, window, n_in) and (m, n_out) with m = len(features) - window + 1: window j holds rows
    j .. j+window-1 and its target is targets[j+window-1].
    """
    if isinstance(window, bool) or not isinstance(window, int) or window < 1:
        raise ValueError(f"window: expected an integer >= 1, got {window!r}")
    m = features.shape[0] - window + 1
    if m < 1:
        raise ValueError(f"window: {window} rows do not fit in {features.shape[0]} samples")
    index = np.arange(m)[:, None] + np.arange(window)[None, :]
    return features[index], targets[window - 1 :]


@dataclass(frozen=True)
class ResidualData:
    """Windows of the time-ordered train and test parts, raw (not normalized), and the training statistics."""

    train_windows: np.ndarray  # (m_train, p, n_in)
    train_targets: np.ndarray  # (m_train, nx)
    test_windows: np.ndarray  # (m_test, p, n_in)
    test_targets: np.ndarray  # (m_test, nx)
    test_time_index: np.ndarray  # (m_test,) sample index k+1 of each test target dx_{k+1}
    norm: Normalization


def split_windows(features: np.ndarray, targets: np.ndarray, window: int, train_fraction: float = 0.8) -> ResidualData:
    """Split the rows in time order (first `train_fraction` train, the rest test), then window each part on its own,
    so no test row enters a training window; the normalization uses the training rows only."""
    if not 0.0 < train_fraction < 1.0:
        raise ValueError(f"train_fraction: expected a value in (0, 1), got {train_fraction!r}")
    n = features.shape[0]
    n_train = round(train_fraction * n)
    if n_train < window or n - n_train < window:
        raise ValueError(f"{n} samples are too few for window {window} with train_fraction {train_fraction}")
    norm = Normalization.from_data(features[:n_train], targets[:n_train])
    train_w, train_y = make_windows(features[:n_train], targets[:n_train], window)
    test_w, test_y = make_windows(features[n_train:], targets[n_train:], window)
    # Row r of `features` is sample k = r + 1; its target is dx_{k+1} = dx at sample r + 2.
    test_index = np.arange(n_train + window - 1, n) + 2
    return ResidualData(train_w, train_y, test_w, test_y, test_index, norm)


def split_trajectory_windows(
    pieces: list[tuple[np.ndarray, np.ndarray]], window: int, train_fraction: float = 0.8
) -> ResidualData:
    """``split_windows`` over several trajectories' (features, targets): each is split in time and windowed on its
    own (no window crosses two trajectories), the parts are stacked, and the normalization uses every training row.
    ``test_time_index`` counts samples over the trajectories one after the other (trajectory i's sample k is
    k + the samples of trajectories 0 .. i-1), as the rows of their residuals stacked."""
    if not pieces:
        raise ValueError("pieces: expected at least one trajectory's (features, targets)")
    parts = [split_windows(f, t, window, train_fraction) for f, t in pieces]
    offsets = np.cumsum([0] + [f.shape[0] + 1 for f, _ in pieces[:-1]])  # dx rows per trajectory: features + 1
    n_train = [round(train_fraction * f.shape[0]) for f, _ in pieces]
    train_rows = np.vstack([f[:n] for (f, _), n in zip(pieces, n_train, strict=True)])
    train_targets = np.vstack([t[:n] for (_, t), n in zip(pieces, n_train, strict=True)])
    return ResidualData(
        train_windows=np.concatenate([p.train_windows for p in parts]),
        train_targets=np.concatenate([p.train_targets for p in parts]),
        test_windows=np.concatenate([p.test_windows for p in parts]),
        test_targets=np.concatenate([p.test_targets for p in parts]),
        test_time_index=np.concatenate([p.test_time_index + o for p, o in zip(parts, offsets, strict=True)]),
        norm=Normalization.from_data(train_rows, train_targets),
    )
