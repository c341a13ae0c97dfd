"""PathTracker's reference motion on a plant that needs its input bounds: the better of two starts.

The 40 % plant of seed 2 follows the default circle only with inputs at their bounds. From the planner's default
start (the closed loop of the rigid-reference MPC) the box-constrained Gauss-Newton ends in a local optimum about
54 mm from the path; started from the nominal arm's motion it finds one within 1 mm. PathTracker keeps the lower
cost of both, and neither ever leaves the bounds. With a residual model whose own motion follows the path worse than
the nominal arm's, PathTracker tracks the nominal arm's motion instead (the fallback).
"""

import warnings

import numpy as np
import pytest

import lbmpc
from lbmpc.feasible_reference import ReferenceBoundWarning, feasible_reference
from lbmpc.reference import circle_reference
from lbmpc.tracking import ReferenceFallbackWarning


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


class ConstantResidual:
    """A test-only residual model: the same residual at every sample, a drift of joint 1's rate by ``rate_offset``
    [rad/s] per sample ("state" features, zero Jacobian)."""

    feature_set = "state"
    window = 1
    dt = 0.01

    def __init__(self, nominal: lbmpc.FlexibleArm, rate_offset: float):
        self.nx = nominal.nx
        self.nominal_fingerprint = nominal.params.fingerprint()
        self.layout = lbmpc.FeatureLayout.of("state", self.nx)
        self.residual = np.zeros(self.nx)
        self.residual[nominal.nx // 2] = rate_offset

    def predict(self, window):
        return self.residual

    def row_jacobian(self, window):
        return np.zeros((self.nx, self.nx)), np.zeros((self.nx, 2))


def test_the_nominal_motion_is_tracked_when_the_models_own_follows_the_path_worse():
    # A model whose drift of 4e-4 rad/s per sample (0.04 rad/s^2) on joint 1 the input bounds cannot fully cancel:
    # its own motion along the first 4 s of the circle ends up 27 mm from the path (RMSE), the nominal arm's 0.36 mm.
    nominal = lbmpc.FlexibleArm(lbmpc.ArmParams())
    path = circle_reference()[:401]
    residual = ConstantResidual(nominal, 4e-4)
    mpc = lbmpc.PathTracker(nominal, path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ReferenceBoundWarning)
        own = lbmpc.PathTracker(nominal, path, residual=residual, fallback_motion=None)
        tolerant = lbmpc.PathTracker(nominal, path, residual=residual, fallback_tolerance=1.0)
    assert own.motion.tip_rmse > mpc.motion.tip_rmse + lbmpc.tracking.FALLBACK_TOLERANCE and not own.fallback_used
    assert not tolerant.fallback_used and tolerant.motion.cost == own.motion.cost  # within 1 m: kept
    with pytest.warns(ReferenceFallbackWarning, match=r"tip RMSE of [\d.]+ mm .* tracking the fallback motion instead"):
        computed = lbmpc.PathTracker(nominal, path, residual=residual)  # fallback "nominal": computed here
    with pytest.warns(ReferenceFallbackWarning):
        given = lbmpc.PathTracker(nominal, path, residual=residual, fallback_motion=mpc.motion)
    for tracker in (computed, given):
        assert tracker.fallback_used
        np.testing.assert_array_equal(tracker.motion.inputs, mpc.motion.inputs)
        np.testing.assert_array_equal(tracker.motion.states, mpc.motion.states)


def test_a_model_motion_as_good_as_the_nominal_one_is_kept():
    nominal = lbmpc.FlexibleArm(lbmpc.ArmParams())
    path = circle_reference()[:401]
    mpc = lbmpc.PathTracker(nominal, path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no fallback (nor bound) warning
        tracker = lbmpc.PathTracker(nominal, path, residual=ConstantResidual(nominal, 1e-5))
    assert not tracker.fallback_used
    assert tracker.motion.tip_rmse < mpc.motion.tip_rmse + 1e-4
    assert np.abs(tracker.motion.residuals).max() > 0  # the model's own motion, not the nominal arm's


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"fallback_motion": "rigid"}, r"fallback_motion: expected 'nominal', a FeasibleReference or None, got 'rig"),
        ({"fallback_motion": np.zeros((101, 2))}, r"FeasibleReference or None, got a ndarray"),
        ({"fallback_tolerance": -1e-3}, r"fallback_tolerance: expected a finite value >= 0 \[m\], got -0.001"),
        ({"fallback_tolerance": float("nan")}, r"fallback_tolerance: expected a finite value >= 0"),
    ],
)
def test_bad_fallback_arguments_are_refused_by_name(kwargs, message):
    nominal = lbmpc.FlexibleArm(lbmpc.ArmParams())
    with pytest.raises(ValueError, match=message):
        lbmpc.PathTracker(nominal, circle_reference()[:101], **kwargs)


def test_a_fallback_motion_of_another_length_is_refused():
    nominal = lbmpc.FlexibleArm(lbmpc.ArmParams())
    short = lbmpc.PathTracker(nominal, circle_reference()[:101]).motion
    with pytest.raises(ValueError, match=r"fallback_motion: expected a motion of \d+ samples"):
        lbmpc.PathTracker(nominal, circle_reference()[:201], fallback_motion=short)
