"""The residual-model contract in a closed loop: the windows the controller gives its model are the windows that
the training code (``lbmpc.learning.feature_rows`` and ``make_windows``) builds from the same trajectory.

The controller steps an actual plant (perturbed, with torque noise, so that the residuals are not zero) with a
Python residual model that records every window. From the measured states x_0 .. x_N and the applied inputs
u_0 .. u_{N-1}, the training code builds one window per sample k = p .. N-1, rows of samples k-p+1 .. k. At step
k the controller's window of stage 0 also holds the rows of samples k-p+1 .. k, and they must agree exactly (bit
for bit, every column through ``lbmpc.FeatureLayout``):

- the history rows, samples k-p+1 .. k-1: x, dx and the applied u;
- the row of sample k: x_k (the measured state) and dx_k = x_k - f_nom(x_{k-1}, u_{k-1}).

One entry differs by design: the u columns of the row of sample k hold the controller's guess of u_k (its plan of
the previous step shifted by one sample; at step 0 the u_prev of reset), because the model runs before the QP
chooses u_k. The applied u_k enters that row at commit, after the step, and is history from step k+1 on, where the
first comparison checks it. Before sample p the controller's windows begin with the rest rows of reset
([x_0, 0, u_prev]), for which training has no window; they are not compared.
"""

import numpy as np
import pytest

import lbmpc
from lbmpc.learning import feature_rows, make_windows, residuals
from lbmpc.plant import ActualPlant
from lbmpc.reference import circle_reference, horizon_window

HORIZON, STEPS, DT = 5, 60, 0.01


class Recorder:
    """A residual model in Python that records the windows it is given and predicts no residual."""

    nx, dt = 8, DT
    nominal_fingerprint = lbmpc.ArmParams().fingerprint()

    def __init__(self, feature_set, window):
        self.feature_set, self.window = feature_set, window
        self.windows = []

    def predict(self, window):
        self.windows.append(np.array(window))
        return np.zeros(self.nx)


def closed_loop(feature_set, window):
    """States x_0 .. x_N, applied inputs, the stage-0 window of every step and the guess of u_k at step k."""
    nominal = lbmpc.FlexibleArm(lbmpc.ArmParams())
    plant = ActualPlant(lbmpc.ArmParams().perturbed(0.2, seed=0), dt=DT, noise_variance=0.2, seed=0)
    model = Recorder(feature_set, window)
    controller = lbmpc.Controller(nominal=nominal, settings=lbmpc.MpcSettings(horizon=HORIZON, dt=DT), residual=model)
    reference = circle_reference()
    x, u_prev = np.zeros(nominal.nx), np.array([0.5, -0.25])
    controller.reset(x, u_prev)
    states, inputs, stage0, guesses = [x], [], [], [u_prev]
    for k in range(STEPS):
        before = len(model.windows)
        u = controller.step(x, horizon_window(reference, k, HORIZON))
        assert len(model.windows) == before + HORIZON  # one window per stage, stage 0 first
        stage0.append(model.windows[before])
        guesses.append(controller.info["planned_u"][1])  # the plan shifted by one: the next step's guess of u
        inputs.append(np.array(u))
        x = plant.step(x, u)
        states.append(x)
    return nominal, np.array(states), np.array(inputs), stage0, guesses[:-1]


@pytest.mark.parametrize("feature_set", lbmpc.FEATURE_SETS)
@pytest.mark.parametrize("window", [1, 4])
def test_the_controller_gives_its_model_the_windows_the_training_code_builds(feature_set, window):
    nominal, x, u, stage0, guesses = closed_loop(feature_set, window)
    layout = lbmpc.FeatureLayout.of(feature_set, nominal.nx)
    nx, nu = nominal.nx, 2
    dx = residuals(nominal, x, u, DT)
    assert np.min(np.abs(dx[1:]).max(axis=1)) > 0  # the plant differs from the nominal model
    rows, targets = feature_rows(feature_set, x, u, dx)
    trained, _ = make_windows(rows, targets, window)  # window j: samples j+1 .. j+p
    measured = [layout.dx_column + i for i in range(nx)]
    if layout.has_state:
        measured += [layout.x_column + i for i in range(nx)]
    u_columns = [layout.u_column + i for i in range(nu)]
    compared = 0
    for k in range(window, STEPS):
        ours, theirs = stage0[k], trained[k - window]
        assert ours.shape == theirs.shape == (window, layout.width)
        np.testing.assert_array_equal(ours[:-1], theirs[:-1], err_msg=f"history rows at step {k}")
        np.testing.assert_array_equal(ours[-1, measured], theirs[-1, measured], err_msg=f"x_k, dx_k at step {k}")
        np.testing.assert_array_equal(ours[-1, u_columns], guesses[k], err_msg=f"guess of u_k at step {k}")
        np.testing.assert_array_equal(theirs[-1, u_columns], u[k])
        compared += 1
    assert compared == STEPS - window
    # The guess is not the applied input (else the u columns above would not tell the two apart).
    assert any(np.any(guesses[k] != u[k]) for k in range(window, STEPS))
