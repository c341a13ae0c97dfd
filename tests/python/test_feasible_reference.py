"""feasible_reference: a motion of the prediction model whose tip follows the path, within the bounds."""

import warnings

import numpy as np
import pytest

import lbmpc
from lbmpc.feasible_reference import ReferenceBoundWarning, feasible_reference
from lbmpc.reference import circle_reference


@pytest.fixture(scope="module")
def circle(arm):
    return feasible_reference(arm, circle_reference())


def simulate(arm, x0, inputs, residuals=None):
    """States of ``inputs`` (rows u_0 ..) on ``arm`` from x0, with the residuals (rows) added if given."""
    x = [np.asarray(x0, dtype=float)]
    for k in range(len(inputs) - 1):
        nxt = arm.step(x[-1], inputs[k], 0.01)
        x.append(nxt if residuals is None else nxt + residuals[k])
    return np.array(x)


def test_states_are_the_nominal_motion_of_the_inputs(arm, circle):
    # Re-simulated independently from the returned inputs, the states must be reproduced exactly.
    x = np.zeros(arm.nx)
    for k in range(len(circle.states) - 1):
        assert np.allclose(x, circle.states[k], rtol=0.0, atol=1e-12)
        x = arm.step(x, circle.inputs[k], 0.01)
    assert np.allclose(x, circle.states[-1], rtol=0.0, atol=1e-12)
    tips = np.array([arm.tip_position(s) for s in circle.states])
    assert np.allclose(tips, circle.tip, rtol=0.0, atol=1e-14)
    assert not circle.residuals.any()


def test_tip_follows_the_circle_within_the_bounds_and_ends_at_rest(arm, circle):
    reference = circle_reference()
    assert circle.converged
    error = np.linalg.norm(circle.tip[1:] - reference[1:], axis=1)
    assert np.sqrt(np.mean(error**2)) == pytest.approx(circle.tip_rmse)
    assert error.max() == pytest.approx(circle.max_tip_error)
    assert circle.tip_rmse < 5e-5 and error.max() < 3e-4
    assert circle.bound_active_samples == 0
    assert np.all(np.abs(circle.inputs) <= 20.0)
    assert np.all(np.abs(np.diff(np.vstack([np.zeros(2), circle.inputs]), axis=0)) <= 1.0)
    # The flexible link bends on the way (a rigid motion would not follow the path): modal amplitudes well above 0.
    modes = circle.states[:, 2 : arm.nq]
    assert np.abs(modes).max() > 1e-3
    rates = circle.states[-1, arm.nq :]
    assert np.abs(rates).max() < 0.05
    assert circle.seconds > 0.0


def test_window_repeats_the_last_sample(circle):
    n = len(circle.states)
    states, inputs = circle.window(n - 3, 5)
    assert states.shape == (5, circle.states.shape[1]) and inputs.shape == (5, 2)
    assert np.array_equal(states[0], circle.states[n - 2]) and np.array_equal(states[-1], circle.states[-1])
    assert np.array_equal(inputs[0], circle.inputs[n - 3]) and np.array_equal(inputs[-1], circle.inputs[-1])
    with pytest.raises(ValueError, match="horizon"):
        circle.window(0, 0)


def test_rejects_bad_arguments(arm):
    reference = circle_reference(duration=2.0)
    with pytest.raises(ValueError, match=r"tip_reference: expected shape \(n, 2\)"):
        feasible_reference(arm, reference[:, :1])
    bad = reference.copy()
    bad[3, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        feasible_reference(arm, bad)
    with pytest.raises(ValueError, match="dt"):
        feasible_reference(arm, reference, dt=0.0)
    with pytest.raises(ValueError, match="du_max"):
        feasible_reference(arm, reference, du_max=-1.0)
    with pytest.raises(ValueError, match="x0"):
        feasible_reference(arm, reference, x0=np.zeros(3))
    with pytest.raises(ValueError, match=r"u_prev\[0\]"):
        feasible_reference(arm, reference, u_prev=np.array([25.0, 0.0]))
    with pytest.raises(ValueError, match="initial_inputs"):
        feasible_reference(arm, reference, initial_inputs=np.zeros((7, 2)))
    with pytest.raises(TypeError, match="residual"):
        feasible_reference(arm, reference, residual=42)


def test_a_path_too_fast_for_the_bounds_gives_the_best_motion_within_them_and_warns(arm):
    reference = circle_reference(duration=4.0)
    with pytest.warns(ReferenceBoundWarning, match=r"tip up to [0-9.]+ mm from the path"):
        fast = feasible_reference(arm, reference)
    du = np.diff(np.vstack([np.zeros(2), fast.inputs]), axis=0)
    assert np.all(np.abs(fast.inputs) <= 20.0) and np.all(np.abs(du) <= 1.0)
    assert fast.bound_active_samples > 0 and np.isclose(np.abs(du).max(), 1.0)
    error = np.linalg.norm(fast.tip[1:] - reference[1:], axis=1)
    assert error.max() == pytest.approx(fast.max_tip_error) and fast.max_tip_error > 1e-4
    np.testing.assert_allclose(simulate(arm, np.zeros(arm.nx), fast.inputs), fast.states, rtol=0, atol=1e-12)
    # Tighter bounds: still within them.
    with pytest.warns(ReferenceBoundWarning):
        tight = feasible_reference(arm, reference, u_max=[8.0, 6.0], du_max=0.3)
    du = np.diff(np.vstack([np.zeros(2), tight.inputs]), axis=0)
    assert np.all(np.abs(tight.inputs) <= [8.0, 6.0]) and np.all(np.abs(du) <= 0.3)


class ExactMismatch:
    """A "state" window-1 residual model that is the exact plant mismatch: actual.step(x, u) - nominal.step(x, u),
    with its exact row Jacobians (the difference of the two arms' linearizations)."""

    feature_set = "state"
    window = 1
    dt = 0.01

    def __init__(self, nominal, actual):
        self.nominal, self.actual = nominal, actual
        self.nx = nominal.nx
        self.nominal_fingerprint = nominal.params.fingerprint()
        self.layout = lbmpc.FeatureLayout.of("state", self.nx)

    def _row(self, window):
        row = window[-1]
        x = row[self.layout.x_column : self.layout.x_column + self.nx]
        return x, row[self.layout.u_column : self.layout.u_column + 2]

    def predict(self, window):
        x, u = self._row(window)
        return self.actual.step(x, u, self.dt) - self.nominal.step(x, u, self.dt)

    def row_jacobian(self, window):
        x, u = self._row(window)
        a_actual, b_actual = self.actual.linearize(x, u, self.dt)
        a_nominal, b_nominal = self.nominal.linearize(x, u, self.dt)
        return a_actual - a_nominal, b_actual - b_nominal


def test_a_model_of_the_exact_mismatch_gives_a_motion_of_the_actual_arm(arm):
    actual = lbmpc.FlexibleArm(lbmpc.ArmParams().perturbed(0.2, 0))
    reference = circle_reference()
    learned = feasible_reference(arm, reference, residual=ExactMismatch(arm, actual))
    assert learned.converged and learned.bound_active_samples == 0
    x0 = np.zeros(arm.nx)
    on_actual = simulate(actual, x0, learned.inputs)
    tips = np.array([actual.tip_position(s) for s in on_actual])
    assert np.abs(tips - learned.tip).max() < 1e-6
    assert learned.tip_rmse < 5e-5
    # The nominal reference does not follow the path on the actual arm.
    nominal_tips = np.array(
        [actual.tip_position(s) for s in simulate(actual, x0, feasible_reference(arm, reference).inputs)]
    )
    assert np.linalg.norm(nominal_tips - reference, axis=1).max() > 1e-2


@pytest.mark.parametrize("feature_set", ["paper", "state"])
def test_the_lstm_reference_is_a_motion_of_the_model(arm, feature_set):
    lstm = lbmpc.Lstm.random(
        feature_set=feature_set,
        nx=arm.nx,
        window=5,
        hidden=16,
        nominal_fingerprint=arm.params.fingerprint(),
        seed=4,
        output_scale=1e-5,
    )
    reference = circle_reference()[:1001]
    u_prev = np.array([0.2, -0.1])
    # The path stops mid-way: no rest weight at its end. The random model's residual at the start asks for an
    # immediate reaction that meets the du bound at a few samples.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ReferenceBoundWarning)
        learned = feasible_reference(arm, reference, residual=lstm, u_prev=u_prev, rest_weight=0.0)
    assert learned.converged and learned.tip_rmse < 1e-3
    assert np.abs(learned.residuals).max() > 5e-6 and learned.model_passes <= 12
    # The model run autoregressively by itself (its own feedback of dx) over the motion's rows gives the residuals,
    # and the nominal steps plus them the states.
    n, p, layout = len(reference) - 1, lstm.window, lbmpc.FeatureLayout.of(feature_set, arm.nx)
    rows = np.zeros((p - 1 + n, layout.width))
    rows[: p - 1, layout.u_column : layout.u_column + 2] = u_prev
    rows[p - 1 :, layout.u_column : layout.u_column + 2] = learned.inputs[:n]
    if layout.has_state:
        rows[: p - 1, layout.x_column : layout.x_column + arm.nx] = 0.0
        rows[p - 1 :, layout.x_column : layout.x_column + arm.nx] = learned.states[:n]
    outputs, _ = lstm.predict_autoregressive(rows, n, layout.dx_column)
    np.testing.assert_allclose(outputs, learned.residuals, rtol=0, atol=1e-12)
    resimulated = simulate(arm, np.zeros(arm.nx), learned.inputs, outputs)
    np.testing.assert_allclose(resimulated, learned.states, rtol=0, atol=1e-9)


def test_a_warm_start_from_the_solution_stays_there(arm, circle):
    reference = circle_reference()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again = feasible_reference(arm, reference, initial_inputs=circle.inputs)
    assert again.iterations <= 2 and again.cost <= circle.cost
