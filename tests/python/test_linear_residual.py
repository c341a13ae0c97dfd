"""The linear residual baseline: exact derivatives against finite differences, a fit against the true residual."""

import numpy as np
import pytest

import lbmpc
from lbmpc.linear_residual import arm_features, arm_features_jacobian, fit_linear_residual
from lbmpc.plant import ActualPlant, simulate

NOMINAL = lbmpc.FlexibleArm(lbmpc.ArmParams())


def test_feature_derivatives_match_finite_differences():
    rng = np.random.default_rng(0)
    x, u = rng.normal(0, 0.5, 8), rng.normal(0, 3.0, 2)
    jx, ju = arm_features_jacobian(x, u, 4)
    eps = 1e-6
    fd_x = np.column_stack([(arm_features(x + eps * e, u, 4) - arm_features(x - eps * e, u, 4)) / (2 * eps)
                            for e in np.eye(8)])  # fmt: skip
    fd_u = np.column_stack([(arm_features(x, u + eps * e, 4) - arm_features(x, u - eps * e, 4)) / (2 * eps)
                            for e in np.eye(2)])  # fmt: skip
    assert arm_features(x, u, 4).shape == (36,)
    np.testing.assert_allclose(jx, fd_x, atol=1e-8)
    np.testing.assert_allclose(ju, fd_u, atol=1e-8)


@pytest.fixture(scope="module")
def fitted():
    actual = lbmpc.ArmParams().perturbed(0.2, seed=0)
    plant = ActualPlant(actual, dt=0.01, noise_variance=0.0, seed=0)
    t = np.arange(1500) * 0.01
    u = np.column_stack([4 * np.sin(0.9 * t) + 2 * np.sin(2.3 * t), 3 * np.sin(1.3 * t + 1) + np.sin(3.1 * t)])
    run = simulate(plant, np.zeros(8), u)
    return lbmpc.FlexibleArm(actual), run, fit_linear_residual([(run.x, run.u)], NOMINAL, 0.01, ridge=1e-10)


def test_fit_explains_the_true_residual_on_its_data(fitted):
    actual_arm, run, model = fitted
    truth = np.array(
        [actual_arm.step(x, u, 0.01) - NOMINAL.step(x, u, 0.01) for x, u in zip(run.x[:-1], run.u, strict=True)]
    )
    predicted = model.predict_state_input(run.x[:-1], run.u)
    r2 = 1 - np.sum((predicted - truth) ** 2, axis=0) / np.sum((truth - truth.mean(axis=0)) ** 2, axis=0)
    assert np.all(r2 > 0.95), r2


def test_model_derivatives_and_its_use_as_a_residual_model(fitted):
    _, run, model = fitted
    layout = lbmpc.FeatureLayout.of("state", 8)
    row = np.zeros((1, layout.width))
    row[0, :8], row[0, layout.u_column :] = run.x[700], run.u[700]
    d_x, d_u = model.row_jacobian(row)
    eps = 1e-6
    for j in range(8):
        plus, minus = row.copy(), row.copy()
        plus[0, j] += eps
        minus[0, j] -= eps
        np.testing.assert_allclose(d_x[:, j], (model.predict(plus) - model.predict(minus)) / (2 * eps), atol=1e-9)
    for j in range(2):
        plus, minus = row.copy(), row.copy()
        plus[0, layout.u_column + j] += eps
        minus[0, layout.u_column + j] -= eps
        np.testing.assert_allclose(d_u[:, j], (model.predict(plus) - model.predict(minus)) / (2 * eps), atol=1e-9)
    controller = lbmpc.Controller(nominal=NOMINAL, settings=lbmpc.MpcSettings(horizon=5), residual=model)
    controller.reset(np.zeros(8), np.zeros(2))
    u = controller.step(np.zeros(8), np.tile([1.99, 0.01], (5, 1)))
    assert np.all(np.abs(u) <= 1.0 + 1e-12)


def test_bad_trajectories_name_the_problem():
    with pytest.raises(ValueError, match=r"trajectories\[0\]: expected x \(n\+1, 8\) and u \(n, 2\)"):
        fit_linear_residual([(np.zeros((3, 8)), np.zeros((3, 2)))], NOMINAL, 0.01)
    with pytest.raises(ValueError, match="ridge"):
        fit_linear_residual([(np.zeros((3, 8)), np.zeros((2, 2)))], NOMINAL, 0.01, ridge=-1.0)
