"""The arm with its actuators (first-order torque lag, input delay) from Python: the same samples as the actual
plant with those effects, controllers running on it, keywords, validation and pickling."""

from __future__ import annotations

import pickle
import warnings

import numpy as np
import pytest

import lbmpc
from lbmpc.feasible_reference import ReferenceBoundWarning, feasible_reference
from lbmpc.plant import ActualPlant
from lbmpc.plant_effects import PlantEffects
from lbmpc.reference import circle_reference


def actuated(lag=(0.0, 0.0), delay=0, **params) -> lbmpc.FlexibleArm:
    return lbmpc.FlexibleArm(lbmpc.ArmParams(actuator_lag_1=lag[0], actuator_lag_2=lag[1], input_delay=delay, **params))


def hidden_states(plant: ActualPlant, lag: bool) -> np.ndarray:
    """The plant's hidden states in the arm's layout: lag torques (with a lag), then the queue, oldest first."""
    hidden = plant.hidden_state()
    return np.concatenate([hidden["lag_torque"] if lag else np.zeros(0), hidden["delayed_commands"].ravel()])


@pytest.mark.parametrize(
    ("lag", "delay", "n_modes"),
    [((0.05, 0.03), 0, 2), ((0.04, 0.0), 1, 2), ((0.0, 0.06), 3, 3), ((0.0, 0.0), 2, 2), ((0.03, 0.05), 2, 1)],
)
def test_equals_the_actual_plant_with_lag_and_delay(lag, delay, n_modes):
    params = lbmpc.ArmParams(n_modes=n_modes).perturbed(0.2, 3)
    p = pickle.loads(pickle.dumps(params))
    p.actuator_lag_1, p.actuator_lag_2, p.input_delay = lag[0], lag[1], delay
    arm = lbmpc.FlexibleArm(p)
    plant = ActualPlant(params, effects=PlantEffects(lag=lag, delay=delay), noise_variance=0.0, substeps=10)
    has_lag = max(lag) > 0.0
    assert arm.physical_nx == plant.nx and arm.n_actuator_states == (2 if has_lag else 0) + 2 * delay
    rng = np.random.default_rng(7)
    x, z = np.zeros(plant.nx), np.zeros(arm.nx)
    for k in range(300):
        u = rng.uniform(-15.0, 15.0, size=2)
        x = plant.step(x, u)
        z = arm.step(z, u, plant.dt, 10)
        np.testing.assert_allclose(z[: plant.nx], x, rtol=0.0, atol=1e-10, err_msg=f"sample {k}")
        np.testing.assert_allclose(z[plant.nx :], hidden_states(plant, has_lag), rtol=0.0, atol=1e-10)
    assert np.abs(x[:2]).max() > 1e-2  # the arm did move


def test_the_plant_state_plus_its_hidden_state_predicts_the_next_sample():
    # The oracle's use: at every sample the plant's true hidden states complete the model's state.
    lag, delay = (0.05, 0.04), 1
    params = lbmpc.ArmParams()
    arm = actuated(lag, delay)
    plant = ActualPlant(params, effects=PlantEffects(lag=lag, delay=delay), noise_variance=0.0, substeps=10)
    rng = np.random.default_rng(8)
    x = np.zeros(plant.nx)
    for _ in range(50):
        u = rng.uniform(-10.0, 10.0, size=2)
        predicted = arm.step(np.concatenate([x, hidden_states(plant, True)]), u, plant.dt, 10)
        x = plant.step(x, u)
        np.testing.assert_allclose(predicted, np.concatenate([x, hidden_states(plant, True)]), atol=1e-10)


def track(arm: lbmpc.FlexibleArm, plant: ActualPlant, path: np.ndarray, settings: lbmpc.MpcSettings) -> np.ndarray:
    """Run a PathTracker of arm on the plant (given its hidden states when arm has actuator states); check that
    every input is solved and within the bounds; the tip's distance from the tracked motion's tip [m] per sample."""
    tracker = lbmpc.PathTracker(arm, path, settings)
    assert tracker.motion.states.shape[1] == arm.nx
    tracker.reset()
    x, u_prev, errors = np.zeros(plant.nx), np.zeros(2), []
    for k in range(tracker.steps):
        u = tracker.step(np.concatenate([x, hidden_states(plant, True)]) if arm.n_actuator_states else x)
        assert tracker.info["solved"]
        assert np.all(np.abs(u) <= np.asarray(settings.u_max) + 1e-9)
        assert np.all(np.abs(u - u_prev) <= np.asarray(settings.du_max) + 1e-9)
        u_prev = u
        x = plant.step(x, u)
        errors.append(np.linalg.norm(plant.arm.tip_position(x) - tracker.motion.tip[k + 1]))
    return np.array(errors)


def test_path_tracker_on_the_arm_with_its_actuators_follows_its_motion_on_the_plant():
    lag, delay = (0.05, 0.03), 1
    effects = PlantEffects(lag=lag, delay=delay)
    settings = lbmpc.MpcSettings(substeps=10)
    path = circle_reference()[:301]
    exact = track(actuated(lag, delay), ActualPlant(lbmpc.ArmParams(), effects=effects, noise_variance=0.0,
                  substeps=10), path, settings)  # fmt: skip
    plain = track(lbmpc.FlexibleArm(lbmpc.ArmParams()), ActualPlant(lbmpc.ArmParams(), effects=effects,
                  noise_variance=0.0, substeps=10), path, settings)  # fmt: skip
    # The plant's exact model with its hidden states follows its own motion to well below a micrometre; the arm
    # without its actuators misses its motion by about a millimetre.
    assert exact.max() < 1e-5, exact.max()
    assert plain.max() > 100.0 * exact.max()


def test_with_a_negligible_lag_the_reference_motion_is_the_plain_arms():
    # A lag of 1 ns makes the arm with its actuators the plain arm to about 1e-6 of the torque (the first substep's
    # weight (T / h) (1 - e^(-h / T))), so the planner must give the plain arm's motion: its weights on the joint and
    # modal rates, none on the lag torques (which hold the gravity torque at the end).
    path = circle_reference()[:201]
    targets = np.vstack([path, np.repeat(path[-1:], 60, axis=0)])
    gravity = {"gravity_y": -0.03}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ReferenceBoundWarning)
        plain = feasible_reference(lbmpc.FlexibleArm(lbmpc.ArmParams(**gravity)), targets, 0.01)
        lagged = feasible_reference(actuated((1e-9, 1e-9), 0, **gravity), targets, 0.01)
    assert np.abs(plain.inputs[-1]).min() > 1.0  # the lag torques at the end are far from zero
    np.testing.assert_allclose(lagged.states[:, :8], plain.states, rtol=0.0, atol=1e-6)
    np.testing.assert_allclose(lagged.states[-1, 8:], plain.inputs[-1], rtol=0.0, atol=1e-4)
    np.testing.assert_allclose(lagged.inputs, plain.inputs, rtol=0.0, atol=1e-4)


def test_keywords_repr_equality_and_defaults():
    p = lbmpc.ArmParams()
    assert (p.actuator_lag_1, p.actuator_lag_2, p.input_delay) == (0.0, 0.0, 0)
    assert not p.has_actuator_lag() and p.n_actuator_states() == 0
    assert "actuator_lag_1" not in repr(p) and p.fingerprint() == "5a89afec2e81ea79"
    q = lbmpc.ArmParams(actuator_lag_2=0.05, input_delay=2)
    assert q.has_actuator_lag() and q.n_actuator_states() == 6
    assert "actuator_lag_1=0, actuator_lag_2=0.05" in repr(q) and repr(q).endswith(", input_delay=2)")
    assert eval(repr(q), {"ArmParams": lbmpc.ArmParams}) == q
    assert q != p and q.fingerprint() != p.fingerprint()
    assert q == lbmpc.ArmParams(actuator_lag_2=0.05, input_delay=2)
    assert q != lbmpc.ArmParams(actuator_lag_2=0.05, input_delay=3)
    assert q.perturbed(0.2, 1).input_delay == 2 and q.perturbed(0.2, 1).actuator_lag_2 == 0.05
    arm = lbmpc.FlexibleArm(q)
    assert (arm.nq, arm.physical_nx, arm.n_actuator_states, arm.nx) == (4, 8, 6, 14)
    assert lbmpc.FlexibleArm(p).nx == 8
    with pytest.raises(RuntimeError, match="dynamics: not defined for the arm with actuator states"):
        arm.dynamics(np.zeros(arm.nx), np.zeros(2))
    with pytest.raises(ValueError, match="x: expected"):
        arm.step(np.zeros(8), np.zeros(2), 0.01)


@pytest.mark.parametrize(
    ("name", "value", "expected"),
    [
        ("actuator_lag_1", -0.01, r"ArmParams\.actuator_lag_1: expected a finite value >= 0, got -0.01"),
        ("actuator_lag_2", float("nan"), r"ArmParams\.actuator_lag_2: expected a finite value >= 0, got nan"),
        ("input_delay", 9, r"ArmParams\.input_delay: expected an integer in 0\.\.8 \[samples\], got 9"),
        ("input_delay", -1, r"ArmParams\.input_delay: expected an integer in 0\.\.8 \[samples\], got -1"),
    ],
)
def test_validation_names_the_field(name, value, expected):
    with pytest.raises(ValueError, match=expected):
        lbmpc.ArmParams(**{name: value})
    p = lbmpc.ArmParams()
    setattr(p, name, value)
    with pytest.raises(ValueError, match=rf"ArmParams\.{name}"):
        lbmpc.FlexibleArm(p)


def test_pickle_round_trip_and_older_states():
    p = lbmpc.ArmParams(n_modes=3, viscous_1=0.5, actuator_lag_1=0.05, input_delay=2)
    restored = pickle.loads(pickle.dumps(p))
    assert restored == p and restored.fingerprint() == p.fingerprint()
    state = p.__getstate__()
    assert len(state) == 26 and state[23:] == (0.05, 0.0, 2)
    # The 23-value state of parameters pickled before the actuator fields existed: no actuators.
    old = lbmpc.ArmParams.__new__(lbmpc.ArmParams)
    old.__setstate__(state[:23])
    assert old == lbmpc.ArmParams(n_modes=3, viscous_1=0.5)
    bad = list(state)
    bad[25] = 11
    with pytest.raises(ValueError, match="input_delay"):
        lbmpc.ArmParams.__new__(lbmpc.ArmParams).__setstate__(tuple(bad))
    with pytest.raises(ValueError, match=r"expected a tuple of 26 \(or 23 or 12\) values, got 24"):
        lbmpc.ArmParams.__new__(lbmpc.ArmParams).__setstate__(state[:24])
