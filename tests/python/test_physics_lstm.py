"""[model] kind "physics_lstm": the fitted arm plus the residual LSTM of its remaining one-step error."""

import numpy as np
import pytest

import lbmpc
from lbmpc.closed_loop import TrackerPolicy, run_closed_loop
from lbmpc.config import Config
from lbmpc.data_sources import actual_plant, plant_effects
from lbmpc.learned_model import learn
from lbmpc.learning import fit_lstm, fitting
from lbmpc.reference import circle_reference

LEVEL, SEED = 0.2, 0
# A plant with memory (actuator lag and delay), 8 s of the paper's excitation, a tiny LSTM: a few seconds to fit.
CONFIG = Config().with_values(
    {
        "plant": {"family": "actuator"},
        "model": {"kind": "physics_lstm", "hidden": 8},
        "training": {"epochs": 1, "batch_size": 128},
        "data": {"duration": 8.0},
        "gate": {"enabled": False},
    }
)


@pytest.fixture(scope="module")
def learned(tmp_path_factory):
    """The learned model and the (x, u, dx) that fit_lstm turned into feature rows, per trajectory."""
    seen = []
    original = fitting.feature_rows

    def spy(feature_set, x, u, dx):
        seen.append((np.array(x), np.array(u), np.array(dx)))
        return original(feature_set, x, u, dx)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(fitting, "feature_rows", spy)
        model = learn(CONFIG, LEVEL, SEED, tmp_path_factory.mktemp("physics_lstm"), progress=False)
    return model, seen


def test_the_lstm_is_trained_for_the_fitted_arm(learned):
    model, _ = learned
    nominal = lbmpc.ArmParams(n_modes=CONFIG.plant.n_modes)
    assert model.kind == "physics_lstm" and isinstance(model.residual, lbmpc.Lstm)
    # The prediction arm is the fitted one (friction fitted, inertias moved), not the nominal arm.
    assert model.arm.params.fingerprint() != nominal.fingerprint()
    assert model.arm.params.viscous_1 > 0 and model.arm.params.J_L1 != nominal.J_L1
    assert model.residual.nominal_fingerprint == model.arm.params.fingerprint()
    assert model.metrics["nominal_fingerprint"] == model.arm.params.fingerprint()
    assert "log_ratios" in model.metrics and len(model.metrics["test_loss"]) == CONFIG.training.epochs


def test_the_lstm_learns_the_fitted_arms_remaining_residual(learned):
    model, seen = learned
    dt, substeps = CONFIG.data.dt, CONFIG.plant.substeps
    ((x, u, dx),) = seen  # the paper's excitation: one trajectory
    nominal = lbmpc.FlexibleArm(lbmpc.ArmParams(n_modes=CONFIG.plant.n_modes))
    rows = np.linspace(0, len(u) - 1, 7).astype(int)
    for k in rows:
        # Row k holds x_{k+1} - f_fit(x_k, u_k): one step of the fitted arm from the measured state.
        expected = x[k + 1] - model.arm.step(x[k], u[k], dt, substeps)
        np.testing.assert_allclose(dx[k], expected, rtol=0, atol=1e-12)
    # ...which is not the nominal arm's residual (the fit explains most of it).
    nominal_dx = np.array([x[k + 1] - nominal.step(x[k], u[k], dt, substeps) for k in rows])
    assert np.linalg.norm(nominal_dx - dx[rows]) > 10 * np.linalg.norm(dx[rows]) * 1e-3
    assert np.sqrt(np.mean(dx[rows] ** 2)) < np.sqrt(np.mean(nominal_dx**2))


def test_the_controller_runs_with_the_fitted_arm_and_its_lstm(learned):
    model, _ = learned
    settings = CONFIG.mpc_settings()
    path = circle_reference(20.0, CONFIG.data.dt, 0.15, 0.3, 1.7)
    tracker = model.tracker(path, settings, CONFIG)
    effects = plant_effects(CONFIG, LEVEL, SEED)
    plant = actual_plant(CONFIG, lbmpc.ArmParams().perturbed(LEVEL, SEED), effects, 7)
    run = run_closed_loop(TrackerPolicy(tracker), plant, path, steps=300)  # the first 3 s
    assert not run.diverged and np.all(np.isfinite(run.x)) and np.all(np.isfinite(run.u))
    # The fingerprint is checked: the nominal arm refuses this LSTM.
    with pytest.raises(ValueError, match="nominal_fingerprint"):
        lbmpc.Controller(nominal=lbmpc.FlexibleArm(lbmpc.ArmParams()), settings=settings, residual=model.residual)


def test_fit_lstm_checks_base_params(tmp_path):
    x, u = np.zeros((11, 8)), np.zeros((10, 2))
    with pytest.raises(ValueError, match=r"base_params: expected None or an ArmParams with n_modes = .* 2"):
        fit_lstm(CONFIG, [(x, u)], None, tmp_path, progress=False, base_params=lbmpc.ArmParams(n_modes=3))
