"""The saturation, the rigid feedforward and the decoupled feedback baseline."""

import numpy as np
import pytest

import lbmpc
from lbmpc.baselines import FeedbackController, FeedbackSettings, rigid_feedforward, saturate
from lbmpc.feasible_reference import feasible_reference

L1, L2 = 0.3, 1.7


def circle(duration=20.0, dt=0.01, radius=0.2):
    t = np.arange(round(duration / dt) + 1) * dt
    tau = t / duration
    s = 2 * np.pi * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    return np.column_stack([L1 + L2 - radius + radius * np.cos(s), radius * np.sin(s)])


def test_saturate_returns_the_closest_input_within_both_bounds():
    rng = np.random.default_rng(1)
    for _ in range(500):
        u_prev = rng.uniform(-20, 20, 2)
        desired = rng.uniform(-40, 40, 2)
        u = saturate(desired, u_prev, 20.0, 1.0)
        low = np.maximum(-20.0, u_prev - 1.0)
        high = np.minimum(20.0, u_prev + 1.0)
        assert np.all(u >= low - 1e-15) and np.all(u <= high + 1e-15)
        np.testing.assert_allclose(u, np.minimum(np.maximum(desired, low), high), atol=1e-15)


def test_feedforward_drives_a_stiff_arm_along_the_reference_open_loop():
    # With a nearly rigid flexible link, the rigid inverse dynamics must reproduce the joint path by itself.
    params = lbmpc.ArmParams(EI=1e4)
    arm = lbmpc.FlexibleArm(params)
    ref = circle(duration=10.0)
    states, torques = rigid_feedforward(arm, ref, 0.01)
    x = states[0].copy()
    worst = 0.0
    for k in range(len(ref) - 1):
        x = arm.step(x, torques[k], 0.01, 4)
        worst = max(worst, np.linalg.norm(arm.tip_position(x) - ref[k + 1]))
    assert worst < 2e-3  # metres, after 10 s open loop


def track_circle_on_the_nominal_plant(feasible=None):
    arm = lbmpc.FlexibleArm(lbmpc.ArmParams())
    ref = circle()
    controller = FeedbackController(arm, ref, feasible=feasible(arm, ref) if feasible else None)
    x = np.zeros(arm.nx)
    u_prev = np.zeros(2)
    errors = []
    for k in range(len(ref) - 1):
        u = controller.step(x, k)
        assert np.all(np.abs(u) <= 20.0) and np.all(np.abs(u - u_prev) <= 1.0 + 1e-12)
        u_prev = u
        x = arm.step(x, u, 0.01)
        errors.append(arm.tip_position(x) - ref[k + 1])
    return np.sqrt(np.mean(np.sum(np.square(errors), axis=1)))


def test_feedback_baseline_tracks_the_circle_on_the_nominal_plant():
    # The rigid feedforward ignores the quasi-static deflection of this very flexible link (first mode
    # 0.56 rad/s): 48 mm measured; the bound leaves room for platform rounding only.
    assert track_circle_on_the_nominal_plant() < 0.06


def test_feedback_with_the_feasible_feedforward_follows_the_circle_exactly_on_the_nominal_plant():
    # The feasible reference is a motion of the nominal model: its inputs as feedforward reproduce it (0.04 mm).
    assert track_circle_on_the_nominal_plant(feasible_reference) < 1e-3
    arm = lbmpc.FlexibleArm(lbmpc.ArmParams())
    short = feasible_reference(arm, circle()[:300])
    with pytest.raises(ValueError, match="feasible: expected 2001 samples"):
        FeedbackController(arm, circle(), feasible=short)


def test_feedback_settings_are_validated():
    arm = lbmpc.FlexibleArm(lbmpc.ArmParams())
    with pytest.raises(ValueError, match="du_max"):
        FeedbackController(arm, circle(duration=1.0), FeedbackSettings(du_max=0.0))
    with pytest.raises(ValueError, match="q_tip"):
        FeedbackController(arm, circle(duration=1.0), FeedbackSettings(q_tip=-1.0))
    controller = FeedbackController(arm, circle(duration=1.0))
    with pytest.raises(ValueError, match="x"):
        controller.step(np.zeros(3), 0)
    with pytest.raises(ValueError, match="u_prev"):
        controller.reset(np.array([25.0, 0.0]))
