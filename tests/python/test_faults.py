"""Fault injection through the public API: bad measurements, a measurement far from the plan, a QP solver that
keeps failing, a residual model that returns NaN. In every case the applied input stays within the exact bounds."""

import numpy as np
import pytest

import lbmpc
from lbmpc.reference import circle_reference, horizon_window

U_MAX, DU_MAX = 20.0, 1.0


def swing_reference(k, horizon):
    """A reference that drives the tip 0.6 rad around joint 1 in about 1.5 s: saturates u and du."""
    t = 0.01 * (np.arange(horizon) + k + 1)
    angle = 0.6 * np.sin(2.0 * t)
    return np.column_stack([1.8 * np.cos(angle), 1.8 * np.sin(angle)])


def assert_within_bounds(u, u_prev):
    assert np.all(np.isfinite(u))
    assert np.all(np.abs(u) <= U_MAX + 1e-9)
    assert np.all(np.abs(u - u_prev) <= DU_MAX + 1e-9)


def sample(controller, x, k, real_time_iteration):
    ref = swing_reference(k, controller.settings.horizon)
    if real_time_iteration:
        controller.prepare(ref)
        return controller.feedback(x)
    return controller.step(x, ref)


@pytest.mark.parametrize("real_time_iteration", [False, True])
def test_a_nan_or_inf_measurement_raises_naming_x_and_the_controller_stays_usable(arm, real_time_iteration):
    controller = lbmpc.Controller(nominal=arm, settings=lbmpc.MpcSettings(horizon=10))
    x, u_prev = np.zeros(8), np.zeros(2)
    controller.reset(x, u_prev)
    for k in range(20):
        u = sample(controller, x, k, real_time_iteration)
        x, u_prev = arm.step(x, u, 0.01), u
    for bad_value in (np.nan, np.inf, -np.inf):
        bad = x.copy()
        bad[3] = bad_value
        if real_time_iteration:
            controller.prepare(swing_reference(20, 10))
            with pytest.raises(ValueError, match="x: expected finite values"):
                controller.feedback(bad)
            assert controller.prepared  # the preparation is kept: a valid measurement can follow
            u = controller.feedback(x)
        else:
            with pytest.raises(ValueError, match="x: expected finite values"):
                controller.step(bad, swing_reference(20, 10))
            u = controller.step(x, swing_reference(20, 10))
        assert_within_bounds(u, u_prev)
        assert controller.info["solved"]
        x, u_prev = arm.step(x, u, 0.01), u
    # And after reset the controller runs a new loop as usual.
    x, u_prev = np.zeros(8), np.zeros(2)
    controller.reset(x, u_prev)
    for k in range(10):
        u = sample(controller, x, k, real_time_iteration)
        assert_within_bounds(u, u_prev)
        x, u_prev = arm.step(x, u, 0.01), u


@pytest.mark.parametrize("real_time_iteration", [False, True])
def test_a_measurement_far_from_the_plan_keeps_every_input_within_bounds(arm, real_time_iteration):
    # The arm is kicked far from the plan mid-run (0.5 rad, 1 rad/s on both joints, 5 cm and 0.5 m/s on the modes):
    # the deviation is far beyond the first-order correction's range, the QP and the projection keep the bounds.
    controller = lbmpc.Controller(nominal=arm, settings=lbmpc.MpcSettings())
    x, u_prev = np.zeros(8), np.zeros(2)
    controller.reset(x, u_prev)
    kick = np.array([0.5, 0.5, 0.05, 0.05, 1.0, 1.0, 0.5, 0.5])
    solved = 0
    for k in range(400):
        if k == 50:
            x = x + kick
        u = sample(controller, x, k, real_time_iteration)
        assert_within_bounds(u, u_prev)
        solved += controller.info["solved"]
        x, u_prev = arm.step(x, u, 0.01), u
    assert solved >= 390  # it keeps solving (the kick is a large but ordinary QP)


def test_a_qp_that_keeps_failing_applies_the_shifted_plan_then_brakes_the_arm(arm):
    # Definition (Controller docs): while the QP fails, the entries of the last solved plan are applied in turn;
    # after H - 1 of them the plan has run out and the brake u = -D thetadot is approached within the du bound.
    horizon = 10
    settings = lbmpc.MpcSettings(horizon=horizon, brake_damping=[60.0, 40.0])
    controller = lbmpc.Controller(nominal=arm, settings=settings)
    x, u_prev = np.zeros(8), np.zeros(2)
    controller.reset(x, u_prev)
    for k in range(60):  # a solved run: the arm moves
        u = sample(controller, x, k, True)
        assert controller.info["solved"]
        x, u_prev = arm.step(x, u, 0.01), u
    plan = controller.info["planned_u"]  # planned at the last solved sample: u_k .. u_{k+H-1}
    controller.set_qp_iteration_limit(1)
    energy_at_brake, braking_inputs = None, []
    for j in range(1, 120):
        u = sample(controller, x, 60 + j, True)
        info = controller.info
        assert info["fallback"] and not info["solved"] and info["failed_samples"] == j
        assert_within_bounds(u, u_prev)
        if j < horizon:
            assert not info["braking"] and info["status"].startswith("fallback: ")
            expected = u_prev + np.clip(plan[j] - u_prev, -DU_MAX, DU_MAX)
            np.testing.assert_allclose(u, np.clip(expected, -U_MAX, U_MAX), rtol=0, atol=1e-12)
        else:
            assert info["braking"] and info["status"].startswith("brake: ")
            target = -np.array([60.0, 40.0]) * x[4:6]
            expected = np.clip(u_prev + np.clip(target - u_prev, -DU_MAX, DU_MAX), -U_MAX, U_MAX)
            np.testing.assert_allclose(u, expected, rtol=0, atol=1e-12)
            if energy_at_brake is None:
                energy_at_brake, rates_at_brake = arm.energy(x), np.abs(x[4:6]).max()
            braking_inputs.append(u)
        x, u_prev = arm.step(x, u, 0.01), u
    # The brake took energy out of the arm (a held input would have kept accelerating it).
    assert arm.energy(x) < 0.7 * energy_at_brake
    assert np.abs(x[4:6]).max() < 0.7 * rates_at_brake
    # The solver recovers: the QP solves again and the plan is its solution.
    controller.set_qp_iteration_limit(4000)
    u = sample(controller, x, 200, True)
    assert controller.info["solved"] and not controller.info["fallback"] and controller.info["failed_samples"] == 0
    assert_within_bounds(u, u_prev)
    with pytest.raises(ValueError, match="max_iter"):
        controller.set_qp_iteration_limit(0)


def test_failing_from_reset_holds_u_prev_for_h_samples_then_brakes(arm):
    horizon = 8
    settings = lbmpc.MpcSettings(horizon=horizon, max_iter=1, check_termination=1, eps_abs=1e-12, eps_rel=1e-12)
    controller = lbmpc.Controller(nominal=arm, settings=settings)
    x = np.array([0.0, 0.0, 0.0, 0.0, 0.3, -0.2, 0.0, 0.0])  # moving
    u_prev = np.array([5.0, -5.0])
    controller.reset(x, u_prev)
    energies = []
    for k in range(3 * horizon + 200):
        u = sample(controller, x, k, k % 2 == 0)
        info = controller.info
        assert info["fallback"] and info["failed_samples"] == k + 1
        assert_within_bounds(u, u_prev)
        if k < horizon:  # reset's plan: hold u_prev
            assert not info["braking"]
            np.testing.assert_array_equal(u, u_prev)
        else:
            assert info["braking"]
            energies.append(arm.energy(x))
        x, u_prev = arm.step(x, u, 0.01), u
    assert energies[-1] < 0.6 * max(energies)  # about 2 s of braking


class NanModel:
    """A "paper" residual model in Python returning NaN (on every call, or on the calls `every` divides)."""

    feature_set = "paper"
    window = 3
    nx = 8
    dt = 0.01
    nominal_fingerprint = lbmpc.ArmParams().fingerprint()

    def __init__(self, every=1):
        self.every = every
        self.calls = 0

    def predict(self, window):
        self.calls += 1
        return np.full(8, np.nan) if self.calls % self.every == 0 else np.full(8, 1e-5)


@pytest.mark.parametrize("real_time_iteration", [False, True])
def test_a_residual_model_returning_nan_is_never_applied(arm, real_time_iteration):
    # Always NaN: every sample falls back to the nominal prediction, so LB-MPC must give nominal MPC's inputs.
    settings = lbmpc.MpcSettings(horizon=6)
    lbmpc_controller = lbmpc.Controller(nominal=arm, settings=settings, residual=NanModel())
    nominal = lbmpc.Controller(nominal=arm, settings=settings)
    x = np.zeros(8)
    for c in (lbmpc_controller, nominal):
        c.reset(x, np.zeros(2))
    for k in range(40):
        u = sample(lbmpc_controller, x, k, real_time_iteration)
        assert lbmpc_controller.info["residual_rejected"]
        np.testing.assert_array_equal(u, sample(nominal, x, k, real_time_iteration))
        np.testing.assert_array_equal(lbmpc_controller.info["predicted_tip"], nominal.info["predicted_tip"])
        x = arm.step(x, u, 0.01)
    # NaN now and then: those samples are flagged, the others use the model.
    controller = lbmpc.Controller(nominal=arm, settings=settings, residual=NanModel(every=9))
    controller.reset(np.zeros(8), np.zeros(2))
    x, u_prev, flagged = np.zeros(8), np.zeros(2), []
    for k in range(40):
        u = sample(controller, x, k, real_time_iteration)
        assert_within_bounds(u, u_prev)
        flagged.append(controller.info["residual_rejected"])
        x, u_prev = arm.step(x, u, 0.01), u
    assert 0 < sum(flagged) < 40


def test_settings_reject_bad_values_naming_the_field():
    bad_values = {
        "horizon": 0,
        "dt": 0.0,
        "substeps": 0,
        "u_max": -1.0,
        "du_max": 0.0,
        "tip_weight": -1.0,
        "du_weight": 0.0,
        "joint_angle_weight": np.nan,
        "joint_rate_weight": -2.0,
        "modal_weight": -1.0,
        "modal_rate_weight": np.inf,
        "terminal_input_weight": 0.0,
        "sqp_iterations": 0,
        "brake_damping": -1.0,
        "eps_abs": 0.0,
        "eps_rel": -1.0,
        "max_iter": 0,
        "rho": 0.0,
        "adaptive_rho_interval": -1,
        "check_termination": 0,
        "scaling": -1,
    }
    for field, value in bad_values.items():
        with pytest.raises(ValueError, match=field):
            lbmpc.MpcSettings(**{field: value})
    reference = horizon_window(circle_reference(), 0, 20)
    assert reference.shape == (20, 2)
