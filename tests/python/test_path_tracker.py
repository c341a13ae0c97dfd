"""PathTracker's reference motion on a plant that needs its input bounds: the better of two starts.

The 40 % plant of seed 2 follows the default circle only with inputs at their bounds. From the planner's default
start (the closed loop of the rigid-reference MPC) the box-constrained Gauss-Newton ends in a local optimum about
54 mm from the path; started from the nominal arm's motion it finds one within 1 mm. PathTracker keeps the lower
cost of both, and neither ever leaves the bounds.
"""

import warnings

import numpy as np

import lbmpc
from lbmpc.feasible_reference import ReferenceBoundWarning, feasible_reference
from lbmpc.reference import circle_reference


def test_the_alternative_start_is_used_when_it_costs_less_and_bounds_hold():
    nominal = lbmpc.FlexibleArm(lbmpc.ArmParams())
    actual = lbmpc.FlexibleArm(lbmpc.ArmParams().perturbed(0.4, 2))
    path = circle_reference()
    mpc = lbmpc.PathTracker(nominal, path)
    assert mpc.motion.bound_active_samples == 0  # the nominal arm follows the circle freely
    settings = lbmpc.MpcSettings()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ReferenceBoundWarning)
        default = feasible_reference(actual, mpc.targets)
        oracle = lbmpc.PathTracker(actual, path, settings, alternative_start=mpc.motion.inputs)
    motion = oracle.motion
    assert default.bound_active_samples > 0 and default.tip_rmse > 0.01  # the local optimum of the default start
    assert motion.cost < 1e-3 * default.cost
    assert motion.tip_rmse < 1e-3
    du = np.diff(np.vstack([np.zeros(2), motion.inputs]), axis=0)
    assert np.all(np.abs(motion.inputs) <= np.asarray(settings.u_max) + 1e-9)
    assert np.all(np.abs(du) <= np.asarray(settings.du_max) + 1e-9)
    # the motion is the actual arm's: its inputs replayed on the arm give its states
    x = motion.states[0]
    for k in range(len(motion.states) - 1):
        x = actual.step(x, motion.inputs[k], settings.dt)
    np.testing.assert_allclose(x, motion.states[-1], atol=1e-6)


def test_without_bound_activity_the_alternative_start_is_not_solved():
    nominal = lbmpc.FlexibleArm(lbmpc.ArmParams())
    path = circle_reference()[:401]
    plain = lbmpc.PathTracker(nominal, path)
    # a start that would be a worse motion: it is not even tried, the motion is the default one
    other = lbmpc.PathTracker(nominal, path, alternative_start=np.zeros((len(plain.targets), 2)))
    assert other.motion.cost == plain.motion.cost
    np.testing.assert_array_equal(other.motion.inputs, plain.motion.inputs)
