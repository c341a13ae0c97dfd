"""The one rigid inverse kinematics (C++ ``lbmpc.rigid_inverse_kinematics``, chained by ``lbmpc.kinematics``),
checked against the closed-form forward kinematics p = L1 e(theta1) + L2 e(theta1 + theta2).

What it does, and what these tests pin down: each call returns the elbow branch (and the multiple of 2 pi of
each angle) nearest to the given ``near`` angles; a tip outside the reachable annulus |L2 - L1| <= |p| <= L1 + L2
is mapped to the nearest reachable radius in the same direction (theta2 = 0 outside, |theta2| = pi inside), it is
not refused. Along a path each sample starts from the previous one, as the controller does over its horizon.
"""

import numpy as np
import pytest

import lbmpc
from lbmpc.kinematics import joint_angles, joint_trajectory

L1, L2 = 0.3, 1.7


def forward(theta):
    theta = np.atleast_2d(theta)
    phi = theta[:, 0] + theta[:, 1]
    return np.column_stack([L1 * np.cos(theta[:, 0]) + L2 * np.cos(phi), L1 * np.sin(theta[:, 0]) + L2 * np.sin(phi)])


def test_inverse_kinematics_returns_the_angles_nearest_to_near_on_both_branches():
    rng = np.random.default_rng(0)
    for _ in range(200):
        theta = np.array([rng.uniform(-9, 9), rng.choice([-1, 1]) * rng.uniform(0.05, 3.0)])
        tip = forward(theta)[0]
        near = theta + rng.uniform(-0.02, 0.02, 2)
        np.testing.assert_allclose(lbmpc.rigid_inverse_kinematics(L1, L2, tip, near), theta, atol=1e-9)


def test_the_elbow_branch_follows_the_sign_of_near_and_both_branches_reach_the_tip():
    tip = np.array([1.2, 0.9])
    up = lbmpc.rigid_inverse_kinematics(L1, L2, tip, np.array([0.0, 1.0]))
    down = lbmpc.rigid_inverse_kinematics(L1, L2, tip, np.array([0.0, -1.0]))
    elbow = np.arccos((tip @ tip - L1**2 - L2**2) / (2 * L1 * L2))
    np.testing.assert_allclose([up[1], down[1]], [elbow, -elbow], atol=1e-12)
    np.testing.assert_allclose(forward(np.array([up, down])), [tip, tip], atol=1e-12)
    # theta1 is shifted by the multiple of 2 pi nearest to near[0]
    shifted = lbmpc.rigid_inverse_kinematics(L1, L2, tip, np.array([up[0] + 6 * np.pi + 0.5, 1.0]))
    np.testing.assert_allclose(shifted, up + np.array([6 * np.pi, 0.0]), atol=1e-12)


@pytest.mark.parametrize("direction", [0.0, 0.7, -2.5])
def test_a_tip_outside_the_annulus_goes_to_the_nearest_reachable_radius_in_its_direction(direction):
    e = np.array([np.cos(direction), np.sin(direction)])
    beyond = lbmpc.rigid_inverse_kinematics(L1, L2, 2.5 * e, np.array([direction, 0.3]))
    np.testing.assert_allclose(forward(beyond)[0], (L1 + L2) * e, atol=1e-12)
    assert beyond[1] == 0.0  # stretched out
    inside = lbmpc.rigid_inverse_kinematics(L1, L2, 0.5 * e, np.array([direction, 2.0]))
    np.testing.assert_allclose(forward(inside)[0], (L2 - L1) * e, atol=1e-12)
    assert abs(inside[1]) == pytest.approx(np.pi, abs=1e-12)  # folded
    # at the origin the direction is near[0]
    origin = lbmpc.rigid_inverse_kinematics(L1, L2, np.zeros(2), np.array([direction, 3.0]))
    np.testing.assert_allclose(forward(origin)[0], (L2 - L1) * e, atol=1e-12)


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="L1, L2: expected finite lengths > 0"):
        lbmpc.rigid_inverse_kinematics(0.0, L2, np.array([1.0, 0.0]), np.zeros(2))
    with pytest.raises(ValueError, match=r"tip: expected shape \(2,\), got \(3,\)"):
        lbmpc.rigid_inverse_kinematics(L1, L2, np.zeros(3), np.zeros(2))
    with pytest.raises(ValueError, match="near: expected finite values"):
        lbmpc.rigid_inverse_kinematics(L1, L2, np.array([1.0, 0.0]), np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match=r"tip: expected a finite \(n, 2\) array"):
        joint_angles(np.zeros((4, 3)), L1, L2)


def test_a_path_is_continuous_across_turns_and_stays_on_the_branch_it_starts_near():
    # Twice around the base at |p| = 1.8: theta1 runs on past pi (no wrap), theta2 keeps the sign of start.
    s = np.linspace(0.0, 4 * np.pi, 801)
    tip = 1.8 * np.column_stack([np.cos(s), np.sin(s)])
    for sign in (1.0, -1.0):
        angles = joint_angles(tip, L1, L2, start=np.array([0.0, sign]))
        np.testing.assert_allclose(forward(angles), tip, atol=1e-12)
        assert np.max(np.abs(np.diff(angles, axis=0))) < 0.02
        assert angles[-1, 0] - angles[0, 0] == pytest.approx(4 * np.pi, abs=1e-9)
        assert np.all(sign * angles[:, 1] > 0)


def test_the_default_circle_from_the_zero_state_bends_the_elbow_positive():
    # The circle starts at the outer edge (theta2 = 0, where both branches meet); from the zero state the nearest
    # branch is theta2 > 0, which is what the controller's rigid reference uses from x_0 = 0.
    from lbmpc.reference import circle_reference

    tip = circle_reference()
    angles = joint_angles(tip, L1, L2)
    np.testing.assert_allclose(angles[0], [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(forward(angles), tip, atol=1e-12)
    r2 = np.sum(tip**2, axis=1)
    elbow_up = np.arccos(np.clip((r2 - L1**2 - L2**2) / (2 * L1 * L2), -1.0, 1.0))
    np.testing.assert_allclose(angles[:, 1], elbow_up, atol=1e-7)  # acos is ill-conditioned at the edge
    assert np.all(angles[10:-10, 1] > 0.0)


def test_joint_trajectory_derivatives_match_the_analytic_ones():
    dt = 0.01
    t = np.arange(0, 5, dt)
    theta = np.column_stack([0.3 * np.sin(0.7 * t), 0.5 + 0.2 * np.cos(1.3 * t)])
    angles, rates, accelerations = joint_trajectory(forward(theta), dt, L1, L2, start=theta[0])
    np.testing.assert_allclose(angles, theta, atol=1e-12)
    exact_rates = np.column_stack([0.21 * np.cos(0.7 * t), -0.26 * np.sin(1.3 * t)])
    exact_acc = np.column_stack([-0.147 * np.sin(0.7 * t), -0.338 * np.cos(1.3 * t)])
    np.testing.assert_allclose(rates, exact_rates, atol=1e-4)
    np.testing.assert_allclose(accelerations[2:-2], exact_acc[2:-2], atol=1e-4)
