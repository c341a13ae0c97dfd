"""A linear residual model on physics-shaped features: the simple, non-LSTM baseline of the learned residual.

The residual of the arm's one-step map depends on the elbow angle theta2 (the mass matrix does, theta1 does not
enter), linearly on the torques, the modal amplitudes and the rates, and quadratically on the joint rates
(centrifugal and Coriolis terms). The features are

    b = [u, delta, qdot, 1]                 (2 + m + (2 + m) + 1 values, m modes)
    c = [theta1dot^2, theta1dot theta2dot, theta2dot^2]
    phi(x, u) = [b, cos(theta2) b, sin(theta2) b, c, cos(theta2) c, sin(theta2) c],

and the model is dx_{k+1} = W' (phi(x_k, u_k) - mean) / scale, fitted by ridge regression (``fit_linear_residual``).
It is a residual model in the "state" feature set with a window of one row and exact, cheap derivatives
(``row_jacobian``), so the controller and ``feasible_reference`` take it as ``residual=``; it runs in Python (the
controller takes the GIL for every prediction), which is fine for experiments, not for a real-time loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lbmpc._core import FeatureLayout
from lbmpc.arguments import check_positive

__all__ = ["LinearResidual", "arm_features", "arm_features_jacobian", "fit_linear_residual"]


def _parts(x: np.ndarray, u: np.ndarray, nq: int):
    theta2 = x[..., 1]
    return np.cos(theta2), np.sin(theta2), x[..., 2:nq], x[..., nq:], u


def arm_features(x: np.ndarray, u: np.ndarray, nq: int) -> np.ndarray:
    """phi (module docstring) of states x (..., 2 nq) and inputs u (..., 2): (..., 3 (2 nq + 1) + 9)."""
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    c, s, delta, qd, u = _parts(x, u, nq)
    base = np.concatenate([u, delta, qd, np.ones((*x.shape[:-1], 1))], axis=-1)
    rates = np.stack([qd[..., 0] ** 2, qd[..., 0] * qd[..., 1], qd[..., 1] ** 2], axis=-1)
    c, s = c[..., None], s[..., None]
    return np.concatenate([base, c * base, s * base, rates, c * rates, s * rates], axis=-1)


def arm_features_jacobian(x: np.ndarray, u: np.ndarray, nq: int) -> tuple[np.ndarray, np.ndarray]:
    """d phi / d x (n_features, 2 nq) and d phi / d u (n_features, 2) at one state x and input u."""
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    nx = 2 * nq
    c, s, delta, qd, u = _parts(x, u, nq)
    base = np.concatenate([u, delta, qd, [1.0]])
    nb = base.size
    d_base_x = np.zeros((nb, nx))
    d_base_u = np.zeros((nb, 2))
    d_base_u[0:2, :] = np.eye(2)
    d_base_x[2 : 2 + nq - 2, 2:nq] = np.eye(nq - 2)  # delta
    d_base_x[nq : 2 * nq, nq:] = np.eye(nq)  # qdot (base index nq.. holds qdot: 2 + (nq - 2) = nq)
    w1, w2 = qd[0], qd[1]
    rates = np.array([w1**2, w1 * w2, w2**2])
    d_rates_x = np.zeros((3, nx))
    d_rates_x[0, nq] = 2.0 * w1
    d_rates_x[1, nq], d_rates_x[1, nq + 1] = w2, w1
    d_rates_x[2, nq + 1] = 2.0 * w2
    d_c = np.zeros(nx)
    d_s = np.zeros(nx)
    d_c[1], d_s[1] = -s, c
    jx = np.vstack([
        d_base_x, c * d_base_x + np.outer(base, d_c), s * d_base_x + np.outer(base, d_s),
        d_rates_x, c * d_rates_x + np.outer(rates, d_c), s * d_rates_x + np.outer(rates, d_s),
    ])  # fmt: skip
    ju = np.vstack([d_base_u, c * d_base_u, s * d_base_u, np.zeros((9, 2))])
    return jx, ju


@dataclass
class LinearResidual:
    """dx_{k+1} = weights' ((phi(x_k, u_k) - mean) / scale): a residual model for ``Controller(residual=...)`` and
    ``feasible_reference(residual=...)`` ("state" features, window 1)."""

    weights: np.ndarray  # (n_features, nx)
    mean: np.ndarray  # (n_features,)
    scale: np.ndarray  # (n_features,)
    nq: int
    dt: float
    nominal_fingerprint: str
    feature_set: str = "state"
    window: int = 1

    @property
    def nx(self) -> int:
        return 2 * self.nq

    def _row(self, window: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        layout = FeatureLayout.of("state", self.nx)
        row = np.asarray(window, dtype=float)[-1]
        return row[layout.x_column : layout.x_column + self.nx], row[layout.u_column : layout.u_column + 2]

    def predict_state_input(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """dx_{k+1} (..., nx) for states (..., nx) and inputs (..., 2)."""
        return ((arm_features(x, u, self.nq) - self.mean) / self.scale) @ self.weights

    def predict(self, window: np.ndarray) -> np.ndarray:
        return self.predict_state_input(*self._row(window))

    def row_jacobian(self, window: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        jx, ju = arm_features_jacobian(*self._row(window), self.nq)
        scaled = self.weights.T / self.scale  # (nx, n_features)
        return scaled @ jx, scaled @ ju


def fit_linear_residual(
    trajectories, nominal_arm, dt: float, *, ridge: float = 1e-6, substeps: int = 1
) -> LinearResidual:
    """Ridge regression of the measured one-step residual dx_{k+1} = x_{k+1} - f_nom(x_k, u_k) on phi(x_k, u_k)
    over trajectories (iterable of (x (n+1, nx), u (n, 2))); ``ridge`` is the penalty per sample on the
    standardized features. ``nominal_arm``: the ``lbmpc.FlexibleArm`` of the nominal parameters."""
    check_positive("dt", dt)
    check_positive("ridge", ridge, allow_zero=True)
    nq = nominal_arm.nq
    features, targets = [], []
    for i, (x, u) in enumerate(trajectories):
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        if x.ndim != 2 or x.shape[1] != 2 * nq or u.shape != (x.shape[0] - 1, 2) or u.shape[0] < 1:
            raise ValueError(f"trajectories[{i}]: expected x (n+1, {2 * nq}) and u (n, 2), got {x.shape}, {u.shape}")
        nominal_next = np.array([nominal_arm.step(xk, uk, dt, substeps) for xk, uk in zip(x[:-1], u, strict=True)])
        features.append(arm_features(x[:-1], u, nq))
        targets.append(x[1:] - nominal_next)
    if not features:
        raise ValueError("trajectories: expected at least one (x, u) pair")
    phi, y = np.vstack(features), np.vstack(targets)
    mean, scale = phi.mean(axis=0), phi.std(axis=0)
    constant = scale < 1e-12 * np.maximum(np.abs(mean), 1.0)
    mean[constant], scale[constant] = 0.0, 1.0  # the constant feature (and any that never varied) stays as it is
    z = (phi - mean) / scale
    weights = np.linalg.solve(z.T @ z + ridge * len(z) * np.eye(z.shape[1]), z.T @ y)
    return LinearResidual(weights, mean, scale, nq, float(dt), nominal_arm.params.fingerprint())
