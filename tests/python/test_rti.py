"""The real-time iteration split: prepare() before the measurement, feedback(x) with it, against step(x)."""

import numpy as np
import pytest

import lbmpc
from lbmpc.plant import ActualPlant
from lbmpc.reference import circle_reference, horizon_window


def run_circle(controller, plant_step, feasible, samples, real_time_iteration, x0=None):
    """Closed loop on the default circle with the feasible reference; returns the inputs (samples, 2) and tips."""
    reference = circle_reference()
    horizon = controller.settings.horizon
    x = np.zeros(8) if x0 is None else np.array(x0, dtype=float)
    controller.reset(x, np.zeros(2))
    inputs, tips = [], []
    arm = controller.nominal
    for k in range(samples):
        tip_targets = horizon_window(reference, k, horizon)
        states, input_ref = feasible.window(k, horizon)
        if real_time_iteration:
            controller.prepare(tip_targets, states, input_ref)
            u = controller.feedback(x)
        else:
            u = controller.step(x, tip_targets, states, input_ref)
        inputs.append(u)
        x = plant_step(x, u)
        tips.append(arm.tip_position(x))
    return np.array(inputs), np.array(tips)


def test_prepare_feedback_equals_step_when_the_prediction_is_exact(arm, feasible):
    # Nominal MPC on the nominal plant: the predicted state is the measured one to the last bit, the deviation is
    # zero, and the first-order correction must vanish exactly: the same inputs as step, bit for bit.
    settings = lbmpc.MpcSettings(horizon=10)
    nominal_step = lambda x, u: arm.step(x, u, 0.01)  # noqa: E731
    by_step, _ = run_circle(lbmpc.Controller(nominal=arm, settings=settings), nominal_step, feasible, 300, False)
    by_rti, _ = run_circle(lbmpc.Controller(nominal=arm, settings=settings), nominal_step, feasible, 300, True)
    np.testing.assert_array_equal(by_rti, by_step)
    assert np.abs(by_step).max() > 1.0  # the arm was driven


def test_rti_on_the_perturbed_noisy_plant_stays_within_the_stated_tolerance_of_step(arm, feasible):
    # The 20 % plant with torque noise: the prediction is off by the model error every sample, feedback corrects the
    # deviation to first order. Stated tolerance (Controller docs): inputs within 0.01 N m of step's and tip RMSE
    # within 0.5 % over the circle (measured: 6.7e-4 N m and 0.002 %).
    settings = lbmpc.MpcSettings()
    results = {}
    for rti in (False, True):
        plant = ActualPlant(lbmpc.ArmParams().perturbed(0.2, 0), dt=0.01, noise_variance=0.2, seed=0)
        inputs, tips = run_circle(lbmpc.Controller(nominal=arm, settings=settings), plant.step, feasible, 2000, rti)
        rmse = np.sqrt(np.mean(np.sum((tips - circle_reference()[1:2001]) ** 2, axis=1)))
        results[rti] = (inputs, rmse)
    (u_step, rmse_step), (u_rti, rmse_rti) = results[False], results[True]
    assert np.abs(u_rti - u_step).max() <= 0.01
    assert abs(rmse_rti - rmse_step) <= 0.005 * rmse_step
    assert np.abs(u_rti - u_step).max() > 0.0  # the deviations were not zero: the correction was exercised


class StateRecorder:
    """A "state" residual model in Python predicting the constant `value` and recording its windows."""

    feature_set = "state"
    window = 2
    nx = 8
    dt = 0.01
    nominal_fingerprint = lbmpc.ArmParams().fingerprint()

    def __init__(self, value):
        self.value = value
        self.windows = []

    def predict(self, window):
        self.windows.append(np.array(window))
        return np.full(8, self.value)


def test_prepare_linearizes_about_the_predicted_state_and_residual(arm):
    # What prepare uses for LB-MPC: window 0 from the finished history predicts r^_k; the horizon's first row has the
    # predicted state x^_k = f_nom(x_{k-1}, u_{k-1}) + r^_k and r^_k as its residual. step uses the measured ones.
    horizon, value = 4, 1e-4
    model = StateRecorder(value)
    controller = lbmpc.Controller(nominal=arm, settings=lbmpc.MpcSettings(horizon=horizon), residual=model)
    x0 = np.linspace(0.0, 0.07, 8)
    controller.reset(x0, np.zeros(2))
    tips = horizon_window(circle_reference(), 0, horizon)
    controller.prepare(tips)
    assert len(model.windows) == horizon  # after reset x_0 is known: windows 1..H
    u0 = controller.feedback(x0)
    x1 = arm.step(x0, u0, 0.01) + 0.003  # the plant differs from the model
    model.windows.clear()
    controller.prepare(tips)
    assert len(model.windows) == horizon + 1  # window 0 predicts r^_1
    finished = np.concatenate([x0, np.zeros(8), u0])  # sample 0: measured state, residual 0 (first sample), input
    np.testing.assert_array_equal(model.windows[0][-1], finished)
    predicted = arm.step(x0, u0, 0.01) + value
    np.testing.assert_allclose(model.windows[1][-1, :8], predicted, rtol=0, atol=1e-15)
    np.testing.assert_allclose(model.windows[1][-1, 8:16], np.full(8, value), rtol=0, atol=0)
    controller.feedback(x1)
    # The next preparation's history has the measured residual of sample 1.
    model.windows.clear()
    controller.prepare(tips)
    np.testing.assert_allclose(model.windows[0][-1, 8:16], x1 - arm.step(x0, u0, 0.01), rtol=0, atol=1e-15)
    # step: the measured state and residual in the first row, H windows.
    controller.feedback(x1)
    model.windows.clear()
    x2 = x1 + 0.001
    controller.step(x2, tips)
    assert len(model.windows) == horizon
    assert np.array_equal(model.windows[0][-1, :8], x2)


def test_feedback_and_prepare_errors_and_state(arm):
    controller = lbmpc.Controller(nominal=arm, settings=lbmpc.MpcSettings(horizon=5))
    tips = horizon_window(circle_reference(), 0, 5)
    with pytest.raises(RuntimeError, match="reset"):
        controller.prepare(tips)
    controller.reset(np.zeros(8), np.zeros(2))
    with pytest.raises(RuntimeError, match="prepare"):
        controller.feedback(np.zeros(8))
    assert not controller.prepared
    controller.prepare(tips)
    assert controller.prepared
    with pytest.raises(ValueError, match="x: expected shape"):
        controller.feedback(np.zeros(7))
    assert controller.prepared  # a bad measurement keeps the preparation
    controller.feedback(np.zeros(8))
    assert not controller.prepared
    with pytest.raises(ValueError, match=r"ref: expected shape \(5, 2\)"):
        controller.prepare(tips[:4])
    with pytest.raises(ValueError, match="together"):
        controller.prepare(tips, np.zeros((5, 8)))
    info = controller.info
    for key in ("time_prepare_us", "time_feedback_us", "time_total_us"):
        assert info[key] > 0.0
    assert info["time_total_us"] == pytest.approx(info["time_prepare_us"] + info["time_feedback_us"])
    assert info["time_lstm_us"] == 0.0  # no residual model


def test_feedback_corrects_the_gradient_for_the_measured_deviation_to_first_order(arm, feasible):
    # Three controllers with the same history; at sample k the state is moved by d off its prediction. feedback's
    # gradient q(d) = q + Q_x d must be close to the gradient of a QP linearized at the moved state itself (step),
    # far closer than the uncorrected q, and the error must shrink faster than d (second order plus the change of
    # the Jacobians, which RTI keeps from the prediction).
    settings = lbmpc.MpcSettings(horizon=10)
    reference = circle_reference()
    errors = []
    for scale in (1e-3, 5e-4):
        controllers = [lbmpc.Controller(nominal=arm, settings=settings) for _ in range(3)]
        x = np.zeros(8)
        for c in controllers:
            c.reset(x, np.zeros(2))
        for k in range(80):
            args = (horizon_window(reference, k, 10), *feasible.window(k, 10))
            if k < 79:
                inputs = [c.step(x, *args) for c in controllers]  # all three, the same inputs
                x = arm.step(x, inputs[0], 0.01)
                continue
            moved = x + scale * np.array([1.0, -1.0, 0.1, 0.1, 2.0, -2.0, 0.5, 0.5])
            corrected, uncorrected, exact = controllers
            corrected.prepare(*args)
            corrected.feedback(moved)
            uncorrected.prepare(*args)
            uncorrected.feedback(x)  # the prediction itself: q(0)
            exact.step(moved, *args)
            q_corrected, q_uncorrected, q_exact = (c.last_qp()[1] for c in controllers)
        error, change = np.abs(q_corrected - q_exact).max(), np.abs(q_uncorrected - q_exact).max()
        assert error < 0.05 * change
        errors.append(error)
    assert errors[1] < 0.35 * errors[0]
