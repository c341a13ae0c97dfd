"""The LB-MPC pipeline can use a good model: with the exact residual it tracks like the oracle.

A test-only residual model returns the plant's true one-step mismatch f_actual(x, u) - f_nominal(x, u) (the
"state" features, one row), with its exact derivatives. LB-MPC = the reference motion of nominal + that residual
(``PathTracker`` computes it) and the MPC with it in the horizon. It must track within 2x of the oracle (the MPC
with the actual plant's own model and reference motion), on the same noisy plant; nominal MPC is far worse. This
separates what the pipeline can do from how good a learned model is.
"""

import numpy as np
import pytest

import lbmpc
from lbmpc.closed_loop import TrackerPolicy, run_closed_loop
from lbmpc.plant import ActualPlant
from lbmpc.reference import circle_reference

DT = 0.01


class ExactResidual:
    feature_set = "state"
    window = 1
    dt = DT

    def __init__(self, nominal: lbmpc.FlexibleArm, actual: lbmpc.FlexibleArm):
        self.nominal, self.actual = nominal, actual
        self.nx = nominal.nx
        self.nominal_fingerprint = nominal.params.fingerprint()
        self.layout = lbmpc.FeatureLayout.of("state", self.nx)

    def _row(self, window):
        row = np.asarray(window)[-1]
        return row[: self.nx], row[self.layout.u_column : self.layout.u_column + 2]

    def predict(self, window):
        x, u = self._row(window)
        return self.actual.step(x, u, DT) - self.nominal.step(x, u, DT)

    def row_jacobian(self, window):
        x, u = self._row(window)
        a_act, b_act = self.actual.linearize(x, u, DT, 1)
        a_nom, b_nom = self.nominal.linearize(x, u, DT, 1)
        return a_act - a_nom, b_act - b_nom


@pytest.mark.parametrize("residual_jacobians", [True, False])
def test_lbmpc_with_the_exact_residual_tracks_within_twice_the_oracle(residual_jacobians):
    params = lbmpc.ArmParams()
    nominal, actual = lbmpc.FlexibleArm(params), lbmpc.FlexibleArm(params.perturbed(0.2, 2))
    path = circle_reference()  # the default circle (and 2.2 s of rest after it)
    settings = lbmpc.MpcSettings(residual_jacobians=residual_jacobians)
    trackers = {
        "lbmpc": lbmpc.PathTracker(nominal, path, settings, residual=ExactResidual(nominal, actual)),
        "oracle": lbmpc.PathTracker(actual, path, settings),
        "mpc": lbmpc.PathTracker(nominal, path, settings),
    }
    rmse = {}
    for name, tracker in trackers.items():
        plant = ActualPlant(actual.params, dt=DT, noise_variance=0.2, seed=7)
        result = run_closed_loop(TrackerPolicy(tracker), plant, path)
        assert not result.diverged
        rmse[name] = result.metrics()["rmse"]
    assert rmse["lbmpc"] <= 2.0 * rmse["oracle"], rmse
    assert rmse["mpc"] > 5.0 * rmse["oracle"], rmse  # the mismatch is large: the pipeline, not luck
