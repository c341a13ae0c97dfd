"""lbmpc.plant_effects and the effects in ActualPlant, each against an independent truth (energy, the analytic lag
response, the free motor rotor, the shifted input sequence)."""

import json
import math

import numpy as np
import pytest

import lbmpc
from lbmpc.plant import ActualPlant, simulate
from lbmpc.plant_effects import FAMILIES, PlantEffects, draw_effects, oracle_params

DT = 0.01


def _inputs(n: int, seed: int, scale: float = 4.0) -> np.ndarray:
    return scale * np.random.default_rng(seed).standard_normal((n, 2))


def _friction_torque(e: PlantEffects, w: np.ndarray) -> np.ndarray:
    """tau_f,j(w) of the module docstring, written out independently of the C++ arm."""
    b, c, s = (np.array(v) for v in (e.viscous, e.coulomb, e.stribeck))
    return b * w + (c + s * np.exp(-((w / e.stribeck_velocity) ** 2))) * np.tanh(w / e.friction_smoothing)


@pytest.mark.parametrize(
    "rates",
    [(0.6, -0.9), (0.06, -0.04)],  # fast: viscous and Coulomb dominate; slow: the Stribeck excess too
)
def test_friction_only_removes_energy_from_the_unforced_arm_and_the_loss_is_its_work(rates):
    params = lbmpc.ArmParams(damping_ratio=0.0)
    effects = draw_effects("friction", 0.2, 1)
    plant = ActualPlant(params, effects=effects, noise_variance=0.0, substeps=10)
    free = ActualPlant(params, noise_variance=0.0, substeps=10)
    x0 = np.array([0.3, -0.5, 0.02, -0.01, *rates, 0.0, 0.0])
    x, x_free = x0.copy(), x0.copy()
    energy, energy_free, joint_rates = [plant.arm.energy(x0)], [free.arm.energy(x0)], [x0[4:6]]
    for _ in range(200):
        x, x_free = plant.step(x, np.zeros(2)), free.step(x_free, np.zeros(2))
        energy.append(plant.arm.energy(x))
        energy_free.append(free.arm.energy(x_free))
        joint_rates.append(x[4:6])
    energy, joint_rates = np.array(energy), np.array(joint_rates)
    e0 = energy[0]
    assert np.all(np.diff(energy) <= 1e-10 * e0), "friction added energy"
    assert abs(energy_free[-1] - e0) < 1e-6 * e0  # without friction the integrator conserves it
    assert energy[-1] < 0.9 * e0
    # E(0) - E(t) = int sum_j tau_f,j(w_j) w_j dt (trapezoid over the samples)
    power = np.sum(_friction_torque(effects, joint_rates) * joint_rates, axis=1)
    work = np.sum(0.5 * (power[1:] + power[:-1])) * DT
    np.testing.assert_allclose(e0 - energy[-1], work, rtol=1e-3)


def test_lag_step_response_reaches_63_percent_at_its_time_constant():
    lag = (0.05, 0.02)
    plant = ActualPlant(lbmpc.ArmParams(), effects=PlantEffects(lag=lag), noise_variance=0.0, substeps=4)
    u = np.array([2.0, -3.0])
    x = np.zeros(plant.nx)
    T = np.array(lag)
    for k in range(1, 11):
        x = plant.step(x, u)
        t = k * DT
        # the mean torque over sample k-1 is the integral of u (1 - exp(-t / T)) over [t - dt, t], over dt
        mean = u * (1.0 - T / DT * (np.exp(-(t - DT) / T) - np.exp(-t / T)))
        np.testing.assert_allclose(plant.last_torque, mean, rtol=1e-12)
        np.testing.assert_allclose(plant.hidden_state()["lag_torque"], u * (1.0 - np.exp(-t / T)), rtol=1e-12)
        if k == 5:  # t = T_1
            assert plant.hidden_state()["lag_torque"][0] == pytest.approx(0.632 * u[0], abs=1e-3 * abs(u[0]))
        if k == 2:  # t = T_2
            assert plant.hidden_state()["lag_torque"][1] == pytest.approx(0.632 * u[1], abs=1e-3 * abs(u[1]))


def test_backlash_passes_no_torque_inside_its_dead_band():
    """A small input that never closes the gap: the arm moves as the unforced arm, the motor as a free rotor."""
    params = lbmpc.ArmParams().perturbed(0.2, 2)
    beta, u, inertia = 0.05, np.array([0.3, -0.2]), 1.0
    effects = PlantEffects(backlash=(beta, beta), motor_inertia=inertia)
    plant = ActualPlant(params, effects=effects, noise_variance=0.0, substeps=10)
    free = lbmpc.FlexibleArm(params)
    x0 = np.array([0.1, -0.2, 0.01, 0.0, 0.0, 0.0, 0.0, 0.0])
    x, x_free = x0.copy(), x0.copy()
    for _ in range(30):
        x = plant.step(x, u)
        x_free = free.step(x_free, np.zeros(2), DT, 10)
        np.testing.assert_allclose(x, x_free, rtol=1e-13, atol=1e-15)
        np.testing.assert_array_equal(plant.last_torque, 0.0)
        offset = plant.hidden_state()["motor_offset"]
        assert np.all(np.abs(offset) < beta)
    # the free rotor: theta_m = theta_j(0) + u t^2 / (2 J_m) (symplectic Euler: u h^2 n (n + 1) / (2 J_m))
    n, h = 300, DT / 10
    theta_m = x0[:2] + u / inertia * h**2 * n * (n + 1) / 2
    np.testing.assert_allclose(plant.hidden_state()["motor_offset"], theta_m - x[:2], rtol=1e-9)


def test_backlash_engages_when_the_free_motor_has_crossed_the_gap():
    """From rest at the centre of the dead band the joint first moves once u t^2 / (2 J_m) = beta."""
    beta, torque = 0.01, 5.0
    effects = PlantEffects(backlash=(beta, beta))
    plant = ActualPlant(lbmpc.ArmParams(), effects=effects, noise_variance=0.0, substeps=10)
    t_contact = math.sqrt(2.0 * beta * effects.motor_inertia / torque)
    x = np.zeros(plant.nx)
    first_moving = None
    torques = []
    for k in range(1, 201):
        x = plant.step(x, np.array([torque, 0.0]))
        torques.append(plant.last_torque[0])
        if first_moving is None and np.any(x != 0.0):
            first_moving = k
    # the sample that moves the joint first is the one in which contact happens (to one substep)
    assert (first_moving - 1) * DT <= t_contact + DT / 10 and t_contact <= first_moving * DT
    # once engaged, the gear transmits the motor torque (less what accelerates the rotor with the joint)
    np.testing.assert_allclose(np.mean(torques[-50:]), torque, rtol=0.05)


def test_delay_of_d_samples_shifts_the_response_by_exactly_d_samples():
    params = lbmpc.ArmParams().perturbed(0.2, 3)
    inputs = _inputs(60, seed=4)
    for d in (1, 3):
        shifted = np.vstack([np.zeros((d, 2)), inputs[:-d]])
        for base in (PlantEffects(), PlantEffects(lag=(0.03, 0.05), backlash=(0.002, 0.003))):
            kwargs = {f: getattr(base, f) for f in ("lag", "backlash")}
            delayed = ActualPlant(
                params, effects=PlantEffects(delay=d, **kwargs), noise_variance=0.2, seed=5, substeps=10
            )
            undelayed = ActualPlant(params, effects=base, noise_variance=0.2, seed=5, substeps=10)
            a = simulate(delayed, np.zeros(delayed.nx), inputs).x
            b = simulate(undelayed, np.zeros(undelayed.nx), shifted).x
            np.testing.assert_array_equal(a, b)
    delayed = ActualPlant(params, effects=PlantEffects(delay=2), noise_variance=0.0)
    delayed.step(np.zeros(delayed.nx), inputs[0])
    delayed.step(np.zeros(delayed.nx), inputs[1])
    np.testing.assert_array_equal(delayed.hidden_state()["delayed_commands"], inputs[:2])


def test_parametric_family_and_level_zero_give_the_plant_without_effects():
    params = lbmpc.ArmParams().perturbed(0.2, 1)
    inputs = _inputs(80, seed=6)
    reference = simulate(ActualPlant(params, noise_variance=0.2, seed=7, substeps=10), np.zeros(8), inputs).x
    for effects in (draw_effects("parametric", 0.2, 3), draw_effects("full", 0.0, 3)):
        assert effects == PlantEffects() and not effects.has_memory
        plant = ActualPlant(params, effects=effects, noise_variance=0.2, seed=7, substeps=10)
        np.testing.assert_array_equal(simulate(plant, np.zeros(8), inputs).x, reference)


def test_draw_effects_is_reproducible_for_a_seed_and_different_across_seeds():
    for family in FAMILIES[1:]:
        assert draw_effects(family, 0.2, 11) == draw_effects(family, 0.2, 11)
        assert draw_effects(family, 0.2, 11) != draw_effects(family, 0.2, 12)
    full = draw_effects("full", 0.2, 11)
    assert full.viscous == draw_effects("friction", 0.2, 11).viscous
    assert full.lag == draw_effects("actuator", 0.2, 11).lag
    assert full.backlash == draw_effects("backlash", 0.2, 11).backlash
    assert full.gravity == draw_effects("tilt", 0.2, 11).gravity
    assert draw_effects("friction", 0.2, 11).lag == (0.0, 0.0)
    assert not draw_effects("friction", 0.2, 11).has_memory and draw_effects("backlash", 0.2, 11).has_memory


def test_magnitudes_are_the_documented_ones_and_scale_with_the_level():
    seeds = range(20)
    for seed in seeds:
        low, high = draw_effects("full", 0.2, seed), draw_effects("full", 0.4, seed)
        for name, nominal in (("viscous", 0.5), ("coulomb", 0.5), ("stribeck", 0.3), ("lag", 0.05), ("backlash", 0.01)):
            values = np.array(getattr(low, name))
            assert np.all((0.75 * nominal <= values) & (values <= 1.25 * nominal)), name
            np.testing.assert_allclose(getattr(high, name), 2.0 * values, rtol=1e-12)
        assert (low.delay, high.delay, draw_effects("actuator", 0.6, seed).delay) == (1, 2, 3)
        g = np.hypot(*low.gravity)
        tilt = np.degrees(np.arcsin(g / 9.81))
        assert 0.75 * 0.15 <= tilt <= 1.25 * 0.15
        np.testing.assert_allclose(np.arcsin(np.hypot(*high.gravity) / 9.81), 2.0 * np.radians(tilt), rtol=1e-12)
    directions = [np.arctan2(*reversed(draw_effects("tilt", 0.2, s).gravity)) for s in seeds]
    assert np.ptp(directions) > np.pi  # the direction is drawn, not fixed


def test_tilt_gravity_torque_at_joint_1_stays_within_5_newton_metres_at_level_0_2():
    worst = []
    for seed in range(10):
        params = lbmpc.ArmParams().perturbed(0.2, seed)
        arm = lbmpc.FlexibleArm(draw_effects("tilt", 0.2, seed).arm_params(params))
        torques = []
        for theta1 in np.linspace(-np.pi, np.pi, 73):
            x = np.zeros(arm.nx)
            x[0] = theta1
            step = 1e-6
            xp, xm = x.copy(), x.copy()
            xp[0] += step
            xm[0] -= step
            torques.append((arm.energy(xp) - arm.energy(xm)) / (2 * step))  # dV/dtheta1 at rest
        worst.append(np.max(np.abs(torques)))
    assert max(worst) <= 5.5
    assert min(worst) >= 1.5  # large enough to matter against |u| <= 20 N m


def test_arm_params_hold_the_memoryless_effects_and_the_oracle_is_exact_only_without_backlash():
    params = lbmpc.ArmParams().perturbed(0.2, 0)
    friction = draw_effects("friction", 0.2, 0)
    exact = friction.arm_params(params)
    assert (exact.viscous_1, exact.viscous_2) == friction.viscous
    assert (exact.coulomb_1, exact.coulomb_2) == friction.coulomb
    assert (exact.stribeck_1, exact.stribeck_2) == friction.stribeck
    tilt = draw_effects("tilt", 0.2, 0)
    assert (tilt.arm_params(params).gravity_x, tilt.arm_params(params).gravity_y) == tilt.gravity
    assert params.viscous_1 == 0.0 and params.gravity_x == 0.0  # a copy: the argument is unchanged
    assert oracle_params(params, friction) == exact
    assert oracle_params(params, None) == params
    for family in ("backlash", "full"):
        assert oracle_params(params, draw_effects(family, 0.2, 0)) is None
    actuator = draw_effects("actuator", 0.2, 0)
    with_actuators = oracle_params(params, actuator)  # the arm with its actuators' states
    assert (with_actuators.actuator_lag_1, with_actuators.actuator_lag_2) == actuator.lag
    assert with_actuators.input_delay == actuator.delay == 1
    assert lbmpc.FlexibleArm(with_actuators).nx == 8 + 2 + 2  # lag torques and one queued command
    assert ActualPlant(params, effects=actuator, noise_variance=0.0, substeps=10).actuator_state().shape == (4,)
    plant = ActualPlant(params, effects=friction, noise_variance=0.0)
    assert plant.arm.params == exact


def test_reset_clears_the_hidden_states():
    params = lbmpc.ArmParams().perturbed(0.2, 4)
    effects = PlantEffects(lag=(0.04, 0.06), delay=2, backlash=(0.01, 0.01))
    inputs = _inputs(40, seed=8)
    plant = ActualPlant(params, effects=effects, noise_variance=0.0, substeps=10)
    first = simulate(plant, np.zeros(8), inputs).x
    state = plant.hidden_state()
    assert all(np.any(state[key] != 0.0) for key in state)
    plant.reset()
    assert all(np.all(value == 0.0) for value in plant.hidden_state().values())
    assert plant.hidden_state()["delayed_commands"].shape == (2, 2)
    np.testing.assert_array_equal(simulate(plant, np.zeros(8), inputs).x, first)


def test_as_dict_is_json_and_rebuilds_the_effects():
    effects = draw_effects("full", 0.4, 9)
    record = json.loads(json.dumps(effects.as_dict()))
    assert record.pop("has_memory") is True
    assert PlantEffects(**record) == effects


@pytest.mark.parametrize(
    ("kwargs", "argument"),
    [
        ({"viscous": (0.5, -0.1)}, "viscous"),
        ({"coulomb": (0.5,)}, "coulomb"),
        ({"stribeck": (np.nan, 0.0)}, "stribeck"),
        ({"lag": (-0.01, 0.0)}, "lag"),
        ({"backlash": (0.01, np.inf)}, "backlash"),
        ({"gravity": (0.0, np.nan)}, "gravity"),
        ({"stribeck_velocity": 0.0}, "stribeck_velocity"),
        ({"friction_smoothing": -1.0}, "friction_smoothing"),
        ({"delay": 1.5}, "delay"),
        ({"delay": -1}, "delay"),
        ({"gear_stiffness": 0.0}, "gear_stiffness"),
        ({"motor_inertia": np.nan}, "motor_inertia"),
        ({"contact_damping_ratio": -0.5}, "contact_damping_ratio"),
    ],
)
def test_bad_effects_name_the_argument(kwargs, argument):
    with pytest.raises(ValueError, match=argument):
        PlantEffects(**kwargs)


def test_bad_draws_and_plants_name_the_argument():
    with pytest.raises(ValueError, match=r"family: expected one of parametric, friction, actuator, backlash, tilt"):
        draw_effects("payload", 0.2, 0)
    with pytest.raises(ValueError, match="level"):
        draw_effects("friction", 1.5, 0)
    with pytest.raises(ValueError, match="seed"):
        draw_effects("friction", 0.2, -1)
    with pytest.raises(ValueError, match="effects"):
        ActualPlant(lbmpc.ArmParams(), effects={"delay": 1})
    with pytest.raises(ValueError, match="effects"):
        oracle_params(lbmpc.ArmParams(), "friction")
    with pytest.raises(ValueError, match="params"):
        PlantEffects().arm_params("not params")
    backlash = PlantEffects(backlash=(0.01, 0.01))
    assert backlash.min_substeps(DT) == 4
    with pytest.raises(ValueError, match="substeps: expected >= 4"):
        ActualPlant(lbmpc.ArmParams(), effects=backlash, substeps=3)
