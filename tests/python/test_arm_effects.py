"""Joint friction and in-plane gravity of lbmpc.ArmParams / FlexibleArm from Python: keywords, validation, pickling,
and the batched step."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import lbmpc

EFFECT_DEFAULTS = {
    "viscous_1": 0.0,
    "viscous_2": 0.0,
    "coulomb_1": 0.0,
    "coulomb_2": 0.0,
    "stribeck_1": 0.0,
    "stribeck_2": 0.0,
    "stribeck_velocity": 0.05,
    "friction_smoothing": 0.01,
    "gravity_x": 0.0,
    "gravity_y": 0.0,
    "c_L1": 0.15,
}

EFFECTS = {
    "viscous_1": 3.0,
    "viscous_2": 1.5,
    "coulomb_1": 4.0,
    "coulomb_2": 2.5,
    "stribeck_1": 3.0,
    "stribeck_2": 2.0,
    "stribeck_velocity": 0.08,
    "friction_smoothing": 0.02,
    "gravity_x": 1.5,
    "gravity_y": -4.0,
    "c_L1": 0.12,
}


def test_defaults_are_without_effects_and_keep_the_fingerprint():
    p = lbmpc.ArmParams()
    for name, value in EFFECT_DEFAULTS.items():
        assert getattr(p, name) == value, name
    assert not p.has_friction() and not p.has_gravity()
    assert p.fingerprint() == "5a89afec2e81ea79"  # printed by the code before the effect fields existed
    assert "viscous_1" not in repr(p)


def test_keywords_attributes_repr_and_equality():
    p = lbmpc.ArmParams(n_modes=3, **EFFECTS)
    for name, value in EFFECTS.items():
        assert getattr(p, name) == value, name
        assert f"{name}={value:g}" in repr(p)
    assert p.has_friction() and p.has_gravity()
    assert p == lbmpc.ArmParams(n_modes=3, **EFFECTS)
    for name in EFFECTS:
        q = lbmpc.ArmParams(n_modes=3, **EFFECTS)
        setattr(q, name, getattr(q, name) * 2)
        assert q != p, name
        assert q.fingerprint() != p.fingerprint(), name
    assert lbmpc.ArmParams(gravity_y=-9.81).has_gravity() and not lbmpc.ArmParams(gravity_y=-9.81).has_friction()
    assert lbmpc.ArmParams(stribeck_2=1.0).has_friction()


@pytest.mark.parametrize(
    ("name", "value", "expected"),
    [
        ("viscous_1", -1.0, "expected a finite value >= 0"),
        ("viscous_2", float("nan"), "expected a finite value >= 0"),
        ("coulomb_1", -0.1, "expected a finite value >= 0"),
        ("coulomb_2", float("inf"), "expected a finite value >= 0"),
        ("stribeck_1", -2.0, "expected a finite value >= 0"),
        ("stribeck_2", -2.0, "expected a finite value >= 0"),
        ("stribeck_velocity", 0.0, "expected a finite value > 0"),
        ("friction_smoothing", -0.01, "expected a finite value > 0"),
        ("gravity_x", float("inf"), "expected a finite value"),
        ("gravity_y", float("nan"), "expected a finite value"),
        ("c_L1", -0.2, "expected a finite value >= 0"),
    ],
)
def test_validation_names_the_field(name, value, expected):
    with pytest.raises(ValueError, match=rf"ArmParams\.{name}: {expected}, got"):
        lbmpc.ArmParams(**{name: value})
    p = lbmpc.ArmParams()
    setattr(p, name, value)
    with pytest.raises(ValueError, match=rf"ArmParams\.{name}"):
        p.validate()
    with pytest.raises(ValueError, match=rf"ArmParams\.{name}"):
        lbmpc.FlexibleArm(p)


def test_pickle_round_trip_new_and_old_state():
    p = lbmpc.ArmParams(EI=18.0, n_modes=3, **EFFECTS)
    restored = pickle.loads(pickle.dumps(p))
    assert restored == p and restored.fingerprint() == p.fingerprint()
    # The 12-value state of parameters pickled before the effect fields existed: the effects take their defaults.
    old = (0.3, 26.07, 20.86, 30.0, 54.98, 18.0, 5.0, 15.0, 1.7, 10.0, 3, 0.02)
    q = lbmpc.ArmParams.__new__(lbmpc.ArmParams)
    q.__setstate__(old)
    assert q == lbmpc.ArmParams(EI=18.0, n_modes=3, damping_ratio=0.02)
    for name, value in EFFECT_DEFAULTS.items():
        assert getattr(q, name) == value
    assert len(p.__getstate__()) == 26  # the base values, the effect fields, the actuator fields
    bad = lbmpc.ArmParams.__new__(lbmpc.ArmParams)
    with pytest.raises(ValueError, match="expected a tuple of 26"):
        bad.__setstate__(old[:11])
    state = list(p.__getstate__())
    state[12] = -1.0  # viscous_1
    with pytest.raises(ValueError, match="viscous_1"):
        lbmpc.ArmParams.__new__(lbmpc.ArmParams).__setstate__(tuple(state))


def test_friction_opposes_the_joint_rates():
    """With the arm at theta2 = 0, zero deflection and only joint 1 moving, the friction torque of the documented
    formula is M qdd's difference between the arms with and without friction."""
    p = lbmpc.ArmParams(**EFFECTS)
    p.gravity_x = p.gravity_y = 0.0
    arm, plain = lbmpc.FlexibleArm(p), lbmpc.FlexibleArm(lbmpc.ArmParams())
    for w1, w2 in [(0.003, -0.02), (-0.3, 0.7)]:
        x = np.zeros(arm.nx)
        x[arm.nq] = w1
        x[arm.nq + 1] = w2
        u = np.array([1.0, -2.0])
        M = arm.mass_matrix(x[: arm.nq])
        generalized = M @ (arm.dynamics(x, u)[arm.nq :] - plain.dynamics(x, u)[arm.nq :])
        expected = [
            -(v * w + (c + s * np.exp(-((w / p.stribeck_velocity) ** 2))) * np.tanh(w / p.friction_smoothing))
            for w, v, c, s in [
                (w1, p.viscous_1, p.coulomb_1, p.stribeck_1),
                (w2, p.viscous_2, p.coulomb_2, p.stribeck_2),
            ]
        ]
        np.testing.assert_allclose(generalized[:2], expected, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(generalized[2:], 0.0, atol=1e-9)


def test_energy_includes_the_gravity_potential_of_point_masses():
    """At zero deflection V = -g . (m_L1 c_L1 e1 + (M_j + m_beam + m_L2) L1 e1 + (m_beam L2 / 2 + m_L2 L2) e_phi)."""
    p = lbmpc.ArmParams(gravity_x=1.5, gravity_y=-4.0, n_modes=2)
    arm = lbmpc.FlexibleArm(p)
    x = np.zeros(arm.nx)
    x[:2] = [0.7, -1.9]
    beam = p.rhoA * p.L2
    e1 = np.array([np.cos(x[0]), np.sin(x[0])])
    ephi = np.array([np.cos(x[0] + x[1]), np.sin(x[0] + x[1])])
    moment = (p.m_L1 * p.c_L1 + (p.M_j + beam + p.m_L2) * p.L1) * e1 + (beam * p.L2 / 2 + p.m_L2 * p.L2) * ephi
    assert arm.energy(x) == pytest.approx(-np.dot([p.gravity_x, p.gravity_y], moment), rel=1e-12)
    assert lbmpc.FlexibleArm(lbmpc.ArmParams()).energy(x) == 0.0


@pytest.mark.parametrize("n_modes", [1, 4])
def test_step_batch_equals_a_loop_of_step(n_modes):
    arm = lbmpc.FlexibleArm(lbmpc.ArmParams(n_modes=n_modes, **EFFECTS))
    rng = np.random.default_rng(3)
    X = rng.normal(scale=0.5, size=(9, arm.nx))
    U = rng.normal(scale=10.0, size=(9, 2))
    for substeps in (1, 3):
        batch = arm.step_batch(X, U, 0.01, substeps=substeps)
        assert batch.shape == (9, arm.nx) and batch.dtype == np.float64
        loop = np.array([arm.step(x, u, 0.01, substeps) for x, u in zip(X, U, strict=True)])
        np.testing.assert_array_equal(batch, loop)
    # Non-contiguous and integer input is converted; zero rows give zero rows.
    np.testing.assert_array_equal(arm.step_batch(X[::2], U[::2], 0.01), arm.step_batch(X[::2].copy(), U[::2], 0.01))
    assert arm.step_batch(np.zeros((0, arm.nx)), np.zeros((0, 2)), 0.01).shape == (0, arm.nx)
    assert arm.step_batch(np.zeros((1, arm.nx), dtype=int), [[1, 2]], 0.01).shape == (1, arm.nx)


def test_step_batch_rejects_bad_input():
    arm = lbmpc.FlexibleArm(lbmpc.ArmParams(n_modes=2))
    X, U = np.zeros((4, arm.nx)), np.zeros((4, 2))
    with pytest.raises(ValueError, match=r"X: expected shape \(n, 8\), got \(4, 7\)"):
        arm.step_batch(X[:, :7], U, 0.01)
    with pytest.raises(ValueError, match=r"X: expected shape \(n, 8\), got \(8,\)"):
        arm.step_batch(X[0], U, 0.01)
    with pytest.raises(ValueError, match=r"U: expected shape \(4 = the rows of X, 2\), got \(3, 2\)"):
        arm.step_batch(X, U[:3], 0.01)
    with pytest.raises(ValueError, match=r"U: expected shape \(4 = the rows of X, 2\), got \(4, 3\)"):
        arm.step_batch(X, np.zeros((4, 3)), 0.01)
    with pytest.raises(ValueError, match="X: expected an array of floats"):
        arm.step_batch("states", U, 0.01)
    bad = X.copy()
    bad[2, 5] = np.nan
    with pytest.raises(ValueError, match="X: expected finite values"):
        arm.step_batch(bad, U, 0.01)
    with pytest.raises(ValueError, match="dt: expected a finite step > 0"):
        arm.step_batch(X, U, 0.0)
    with pytest.raises(ValueError, match="substeps: expected an integer >= 1"):
        arm.step_batch(X, U, 0.01, substeps=0)
