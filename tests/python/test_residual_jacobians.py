"""MpcSettings.residual_jacobians: the residual model's row Jacobians in the prediction's linearization, against
finite differences of the full nonlinear prediction x_{l+1} = f_nom(x_l, u_l) + r(window_l)."""

import numpy as np

import lbmpc

H, NX = 6, 8


class SmoothStateModel:
    """A "state" residual model depending on its window's last row only: r = a tanh(M [x; s u]), with its exact
    row Jacobians (row_jacobian)."""

    feature_set = "state"
    window = 2
    nx = NX
    dt = 0.01
    nominal_fingerprint = lbmpc.ArmParams().fingerprint()

    def __init__(self, seed=0):
        rng = np.random.default_rng(seed)
        self.M = rng.normal(size=(NX, NX + 2))
        self.a, self.s = 2e-4, 0.5

    def _argument(self, row):
        return self.M @ np.concatenate([row[:NX], self.s * row[2 * NX :]])

    def predict(self, window):
        return self.a * np.tanh(self._argument(window[-1]))

    def row_jacobian(self, window):
        gain = self.a * (1.0 - np.tanh(self._argument(window[-1])) ** 2)
        return gain[:, None] * self.M[:, :NX], gain[:, None] * self.M[:, NX:] * self.s


def tips_of(arm, model, x0, u_prev, dU):
    """The tip path of the full prediction for the increments dU (H * 2,) from x0."""
    u = u_prev + np.cumsum(dU.reshape(H, 2), axis=0)
    x, tips = x0.copy(), []
    for stage in range(H):
        row = np.concatenate([x, np.zeros(NX), u[stage]])  # only the last row's x and u enter the model
        x = arm.step(x, u[stage], 0.01) + model.predict(row[None, :])
        tips.append(arm.tip_position(x))
    return np.concatenate(tips)


def test_condensed_hessian_matches_finite_differences_of_the_full_prediction_only_with_the_jacobians():
    arm = lbmpc.FlexibleArm(lbmpc.ArmParams())
    model = SmoothStateModel()
    x0 = np.array([0.2, 0.3, 0.01, -0.005, 0.3, -0.4, 0.02, 0.0])
    u_prev = np.array([3.0, -2.0])
    tip_weight = 1e4
    # Tip error only: P = 2 (J' Q J + R) with J = d tips / d dU (Gauss-Newton).
    settings = dict(horizon=H, joint_angle_weight=0.0, joint_rate_weight=0.0, terminal_lqr=False, du_weight=0.1)
    eps, n = 1e-3, 2 * H
    J = np.empty((2 * H, n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = eps
        J[:, j] = (tips_of(arm, model, x0, u_prev, e) - tips_of(arm, model, x0, u_prev, -e)) / (2 * eps)
    P_expected = 2.0 * (tip_weight * J.T @ J + 0.1 * np.eye(n))
    errors = {}
    for with_jacobians in (True, False):
        controller = lbmpc.Controller(
            nominal=arm,
            settings=lbmpc.MpcSettings(residual_jacobians=with_jacobians, **settings),
            residual=model,
        )
        controller.reset(x0, u_prev)  # the plan holds u_prev: the linearization is at dU = 0
        controller.step(x0, np.tile(arm.tip_position(x0), (H, 1)))
        P = controller.last_qp()[0]
        errors[with_jacobians] = np.abs(P - P_expected).max() / np.abs(P_expected).max()
    assert errors[True] <= 1e-6
    assert errors[False] >= 1e-2  # the model's input dependence matters: without it the Hessian is wrong
