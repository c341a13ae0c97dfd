"""feasible_reference: a motion of the nominal model whose tip follows the path, within the bounds."""

import numpy as np
import pytest

import lbmpc
from lbmpc.feasible_reference import feasible_reference
from lbmpc.reference import circle_reference


@pytest.fixture(scope="module")
def arm():
    return lbmpc.FlexibleArm(lbmpc.ArmParams())


@pytest.fixture(scope="module")
def circle(arm):
    return feasible_reference(arm, circle_reference())


def test_states_are_the_nominal_motion_of_the_inputs(arm, circle):
    # Re-simulated independently from the returned inputs, the states must be reproduced exactly.
    x = np.zeros(arm.nx)
    for k in range(len(circle.states) - 1):
        assert np.allclose(x, circle.states[k], rtol=0.0, atol=1e-12)
        x = arm.step(x, circle.inputs[k], 0.01)
    assert np.allclose(x, circle.states[-1], rtol=0.0, atol=1e-12)
    tips = np.array([arm.tip_position(s) for s in circle.states])
    assert np.allclose(tips, circle.tip, rtol=0.0, atol=1e-14)


def test_tip_follows_the_circle_within_the_bounds_and_ends_at_rest(arm, circle):
    reference = circle_reference()
    assert circle.converged
    error = np.linalg.norm(circle.tip[1:] - reference[1:], axis=1)
    assert np.sqrt(np.mean(error**2)) == pytest.approx(circle.tip_rmse)
    assert circle.tip_rmse < 1e-3 and error.max() < 3e-3
    assert np.all(np.abs(circle.inputs) <= 20.0)
    assert np.all(np.abs(np.diff(np.vstack([np.zeros(2), circle.inputs]), axis=0)) <= 1.0)
    # The flexible link bends on the way (a rigid motion would not follow the path): modal amplitudes well above 0.
    modes = circle.states[:, 2 : arm.nq]
    assert np.abs(modes).max() > 1e-3
    rates = circle.states[-1, arm.nq :]
    assert np.abs(rates).max() < 0.05


def test_window_repeats_the_last_sample(circle):
    n = len(circle.states)
    states, inputs = circle.window(n - 3, 5)
    assert states.shape == (5, circle.states.shape[1]) and inputs.shape == (5, 2)
    assert np.array_equal(states[0], circle.states[n - 2]) and np.array_equal(states[-1], circle.states[-1])
    assert np.array_equal(inputs[0], circle.inputs[n - 3]) and np.array_equal(inputs[-1], circle.inputs[-1])
    with pytest.raises(ValueError, match="horizon"):
        circle.window(0, 0)


def test_rejects_bad_arguments_and_too_fast_paths(arm):
    reference = circle_reference(duration=2.0)
    with pytest.raises(ValueError, match=r"tip_reference: expected shape \(n, 2\)"):
        feasible_reference(arm, reference[:, :1])
    bad = reference.copy()
    bad[3, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        feasible_reference(arm, bad)
    with pytest.raises(ValueError, match="dt"):
        feasible_reference(arm, reference, dt=0.0)
    with pytest.raises(ValueError, match="x0"):
        feasible_reference(arm, reference, x0=np.zeros(3))
    with pytest.raises(ValueError, match="too fast"):
        feasible_reference(arm, reference, max_iterations=3)
