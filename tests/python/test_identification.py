"""The physics-structured residual model: fitted parameters against the plant's true ones."""

import numpy as np
import pytest

import lbmpc
from lbmpc.identification import (
    FITTED_PARAMETERS,
    FRICTION_PARAMETERS,
    GRAVITY_PARAMETERS,
    PHYSICS_PARAMETERS,
    fit_parameters,
    one_step_predictions,
)
from lbmpc.plant import ActualPlant, simulate


def excitation(n: int, seed: int) -> np.ndarray:
    """Smooth random torques (sum of sines) that move both joints and both modes."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.01
    u = np.zeros((n, 2))
    for _ in range(4):
        u += rng.uniform(1.0, 4.0, 2) * np.sin(rng.uniform(0.5, 6.0, 2) * t[:, None] + rng.uniform(0, 6.3, 2))
    return u


@pytest.fixture(scope="module")
def noise_free_run():
    actual = lbmpc.ArmParams().perturbed(0.3, seed=4)
    plant = ActualPlant(actual, dt=0.01, noise_variance=0.0, seed=0)
    run = simulate(plant, np.zeros(plant.nx), excitation(600, seed=1))
    return actual, run


def test_noise_free_data_give_the_identifiable_combinations_of_the_true_parameters(noise_free_run):
    actual, run = noise_free_run
    nominal = lbmpc.ArmParams()
    fit = fit_parameters(nominal, [(run.x, run.u)], 0.01)
    p = fit.params
    # Enter only as I_h + I_j and as J_L1 + M_j L1^2 (docs/model.md): compare those, and the beam's own parameters.
    np.testing.assert_allclose(p.I_h + p.I_j, actual.I_h + actual.I_j, rtol=1e-5)
    np.testing.assert_allclose(p.J_L1 + p.M_j * p.L1**2, actual.J_L1 + actual.M_j * actual.L1**2, rtol=1e-5)
    for name in ("rhoA", "EI", "m_L2"):
        np.testing.assert_allclose(getattr(p, name), getattr(actual, name), rtol=1e-5, err_msg=name)
    assert fit.rms_after < 1e-3 * fit.rms_before
    # The fitted model predicts the plant's transitions (an independent check of the whole model, not the fit).
    predicted = one_step_predictions(lbmpc.FlexibleArm(p), run.x[:-1], run.u, 0.01)
    np.testing.assert_allclose(predicted, run.x[1:], atol=1e-9)


def test_with_torque_noise_the_fit_stays_close():
    actual = lbmpc.ArmParams().perturbed(0.2, seed=0)
    plant = ActualPlant(actual, dt=0.01, noise_variance=0.2, seed=3)
    run = simulate(plant, np.zeros(plant.nx), excitation(1500, seed=2))
    p = fit_parameters(lbmpc.ArmParams(), [(run.x, run.u)], 0.01).params
    for name in ("rhoA", "EI", "m_L2"):
        assert abs(getattr(p, name) / getattr(actual, name) - 1.0) < 0.03, name
    assert abs((p.I_h + p.I_j) / (actual.I_h + actual.I_j) - 1.0) < 0.03


FRICTION_AND_GRAVITY = {"viscous_1": 0.5, "viscous_2": 0.2, "coulomb_1": 0.4, "coulomb_2": 0.6, "gravity_x": 0.7,
                        "gravity_y": -0.4}  # fmt: skip


def test_noise_free_data_of_a_plant_with_friction_and_gravity_give_its_friction_gravity_and_inertias():
    actual = lbmpc.ArmParams().perturbed(0.3, seed=4)
    for name, value in FRICTION_AND_GRAVITY.items():
        setattr(actual, name, value)
    plant = ActualPlant(actual, dt=0.01, noise_variance=0.0, seed=0)
    run = simulate(plant, np.zeros(plant.nx), excitation(1500, seed=1))
    fit = fit_parameters(lbmpc.ArmParams(), [(run.x, run.u)], 0.01, names=PHYSICS_PARAMETERS)
    p = fit.params
    for name in FRICTION_PARAMETERS + GRAVITY_PARAMETERS + ("rhoA", "EI", "m_L2"):
        np.testing.assert_allclose(getattr(p, name), getattr(actual, name), rtol=1e-3, err_msg=name)
    np.testing.assert_allclose(p.I_h + p.I_j, actual.I_h + actual.I_j, rtol=1e-3)
    np.testing.assert_allclose(p.J_L1 + p.M_j * p.L1**2, actual.J_L1 + actual.M_j * actual.L1**2, rtol=1e-3)
    assert set(fit.values) == set(PHYSICS_PARAMETERS) and set(fit.log_ratios) == set(FITTED_PARAMETERS)
    predicted = one_step_predictions(lbmpc.FlexibleArm(p), run.x[:-1], run.u, 0.01)
    np.testing.assert_allclose(predicted, run.x[1:], atol=1e-7)
    # The inertias alone explain the friction with wrong physics: the fitted J_L1 + M_j L1^2 is far off.
    wrong = fit_parameters(lbmpc.ArmParams(), [(run.x, run.u)], 0.01).params
    assert abs((wrong.J_L1 + wrong.M_j * wrong.L1**2) / (actual.J_L1 + actual.M_j * actual.L1**2) - 1.0) > 0.05


def test_friction_of_a_plant_without_it_is_fitted_near_zero():
    actual = lbmpc.ArmParams().perturbed(0.2, seed=1)
    plant = ActualPlant(actual, dt=0.01, noise_variance=0.0, seed=0)
    run = simulate(plant, np.zeros(plant.nx), excitation(800, seed=3))
    fit = fit_parameters(lbmpc.ArmParams(), [(run.x, run.u)], 0.01, names=FITTED_PARAMETERS + FRICTION_PARAMETERS)
    for name in FRICTION_PARAMETERS:
        assert 0.0 <= fit.values[name] < 1e-3, name
    np.testing.assert_allclose(fit.params.m_L2, actual.m_L2, rtol=1e-3)


def test_bad_arguments_name_themselves():
    x, u = np.zeros((3, 8)), np.zeros((2, 2))
    with pytest.raises(ValueError, match="names"):
        fit_parameters(lbmpc.ArmParams(), [(x, u)], 0.01, names=("L1",))
    with pytest.raises(ValueError, match="names: expected distinct names"):
        fit_parameters(lbmpc.ArmParams(), [(x, u)], 0.01, names=("EI", "EI"))
    with pytest.raises(ValueError, match="friction_prior_std"):
        fit_parameters(lbmpc.ArmParams(), [(x, u)], 0.01, friction_prior_std=-1.0)
    with pytest.raises(ValueError, match=r"trajectories\[0\]: expected x \(n\+1, nx\) and u \(n, 2\)"):
        fit_parameters(lbmpc.ArmParams(), [(x, np.zeros((3, 2)))], 0.01)
    with pytest.raises(ValueError, match="prior_std"):
        fit_parameters(lbmpc.ArmParams(), [(x, u)], 0.01, prior_std=0.0)
    with pytest.raises(ValueError, match="stride"):
        fit_parameters(lbmpc.ArmParams(), [(x, u)], 0.01, stride=0)
