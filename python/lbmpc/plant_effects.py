"""Unmodeled effects of the actual plant: joint friction, actuator dynamics, gear backlash and a tilted base.

The nominal model is the ideal arm: the commanded torque u_k acts on the joints at once and without loss. A real
arm adds effects that no nominal model has. Each effect below is a physical model with its units; ``draw_effects``
draws a plant family's effects from a seed, with magnitudes proportional to the uncertainty level (the values
quoted are at level 0.2; per-joint values are multiplied by a factor U(0.75, 1.25) drawn from the seed).

Joint friction (memoryless; simulated inside the arm's RK4 through the ``ArmParams`` friction fields):
    tau_f,j(w) = b_j w + (c_j + s_j exp(-(w / v_s)^2)) tanh(w / eps)   [N m],  w = qdot_j [rad/s],
    M(q) qdd + h + K q + D qd = B (u - tau_f(qd)).
    b_j = 0.5 N m s/rad (viscous), c_j = 0.5 N m (Coulomb), s_j = 0.3 N m (Stribeck excess: breakaway 0.8 N m),
    v_s = 0.05 rad/s, eps = 0.01 rad/s. Coulomb friction of 2-5 % of the rated torque is typical of geared joints;
    here the rated torque is the controller's |u| <= 20 N m, so 0.5 N m is 2.5 % and the breakaway 4 %. At the
    joint rates of the tracking task (0.1-1 rad/s) the friction torque is 0.5-1 N m, comparable to the torques that
    the tracking corrections need, so a model without it tracks clearly worse (issue: 4.5 mm against 0.2 mm).
    tanh(w / eps) smooths the sign over |w| < eps; its slope (c + s) / eps = 80 N m s/rad against the joints'
    inverse inertias (M^-1)_jj <= 0.12 (kg m^2)^-1 gives a time constant of 0.1 s, far slower than an RK4 substep.

Base tilt (memoryless; the ``ArmParams`` gravity fields): the base is tilted by alpha about a horizontal axis, so
    gravity has the in-plane component g_plane = 9.81 sin(alpha) [m/s^2] in a direction psi ~ U(0, 2 pi) of the base
    frame, potential V(q) = -(g_plane . first moment of all masses). The arm's first moment about joint 1 is about
    133 kg m (stretched, nominal masses), so the gravity torque at joint 1 is up to 133 g_plane: alpha = 0.15 deg
    (x U(0.75, 1.25)) gives g_plane <= 0.032 m/s^2, i.e. at most 4.3 N m at joint 1 (5.1 N m with masses +20 %)
    against |u| <= 20 N m -- a tilt well inside a floor's tolerance, and a torque that changes with the pose.

Actuator dynamics (memory): an input delay of d whole samples, then a first-order torque lag per joint,
    the command applied at sample k is u_{k-d} (zeros before the start), d = round(level / 0.2) (half up),
    tau' = (u_applied - tau) / T_j,   T_j = 50 ms [s] (a torque loop of 3 Hz bandwidth, the slow end of a heavy arm's
    drive; with it the torque reaches the joint 10 degrees late at the second flexible mode, 3.6 rad/s).
    Over each plant substep of length h (u held) the lag is integrated exactly,
    tau(t + h) = u + (tau(t) - u) exp(-h / T), and the substep's input to the arm is its exact mean
    u + (tau(t) - u) (T / h) (1 - exp(-h / T)), held over the substep.

Gear backlash (memory): a motor rotor of reflected inertia J_m [kg m^2] (rotor inertia times the gear ratio
    squared) is driven by the actuator torque tau and coupled to the joint through a gear with a dead band of
    half-width beta_j [rad]. With phi = theta_m - theta_j the motor angle relative to the joint,
    tau_t = clip(k_g dz(phi, beta) + c_g phidot)   if |phi| > beta (in contact), else 0,
    dz(phi, beta) = phi - beta sign(phi),  c_g = 2 zeta sqrt(k_g J_m),
    where the clip keeps the contact pushing (no adhesion: tau_t has the sign of phi), and
    J_m theta_m'' = tau - tau_t,   the arm's joint torque is tau_t.
    beta_j = 0.01 rad (0.6 deg, a worn spur or planetary train), k_g = 2.5e4 N m/rad (a medium harmonic drive's
    stiffness), J_m = 1 kg m^2 (e.g. 1e-4 kg m^2 behind a 100:1 gear; 1-3 % of the joints' inertias, so the
    engaged gear barely changes the arm), zeta = 0.5 (a lubricated, strongly damped mesh). The contact frequency
    omega_c = sqrt(k_g / J_m) = 158 rad/s needs the plant substep h with omega_c h <= 0.5 (``min_substeps``: 4 at
    dt = 10 ms; the experiments use 10, omega_c h = 0.16). Each substep is split: tau_t is evaluated at the
    substep's start and held; the motor advances by symplectic Euler (its rate, then its angle with the new rate)
    and the arm by one RK4 step under tau_t; phi and phidot are then taken relative to the arm's new joint angle and
    rate. Hidden states per joint: phi [rad] and phidot [rad/s]; a reversal of the torque leaves the joint without
    torque while the motor crosses the gap 2 beta (about 0.1 s at 5 N m). The rotor's share of the rotation of the
    link that carries it (order 1 / gear ratio) is neglected.

Chain of one sample: command -> delay -> lag -> backlash -> joint torque (+ the plant's torque noise).
"""

from __future__ import annotations

import copy
import math
import zlib
from dataclasses import dataclass, fields

import numpy as np

from lbmpc._core import ArmParams

__all__ = ["FAMILIES", "PlantEffects", "draw_effects", "oracle_params"]

FAMILIES = ("parametric", "friction", "actuator", "backlash", "tilt", "full")
_FAMILY_EFFECTS = {
    "parametric": (),
    "friction": ("friction",),
    "actuator": ("actuator",),
    "backlash": ("backlash",),
    "tilt": ("tilt",),
    "full": ("friction", "actuator", "backlash", "tilt"),
}

# Magnitudes at level 0.2 (see the module docstring); per-joint values are multiplied by U(0.75, 1.25).
REFERENCE_LEVEL = 0.2
VISCOUS = 0.5  # N m s/rad
COULOMB = 0.5  # N m
STRIBECK = 0.3  # N m
STRIBECK_VELOCITY = 0.05  # rad/s
FRICTION_SMOOTHING = 0.01  # rad/s
LAG = 0.05  # s
BACKLASH = 0.01  # rad
TILT = math.radians(0.15)  # rad
STANDARD_GRAVITY = 9.81  # m/s^2
SPREAD = (0.75, 1.25)
MAX_CONTACT_STEP = 0.5  # omega_c h per plant substep


def _pair(name: str, value: object) -> tuple[float, float]:
    a = np.asarray(value, dtype=float)
    if a.shape != (2,) or not np.all(np.isfinite(a)) or np.any(a < 0.0):
        raise ValueError(f"{name}: expected two finite values >= 0 (one per joint), got {value!r}")
    return float(a[0]), float(a[1])


def _positive(name: str, value: object) -> float:
    v = float(value)
    if not np.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name}: expected a finite value > 0, got {value!r}")
    return v


@dataclass(frozen=True)
class PlantEffects:
    """The unmodeled effects of one actual plant; the defaults are "no effect" (see the module docstring).

    Args:
        viscous: viscous friction coefficient per joint [N m s/rad].
        coulomb: Coulomb friction torque per joint [N m].
        stribeck: breakaway friction in excess of Coulomb at zero speed, per joint [N m].
        stribeck_velocity: Stribeck velocity v_s [rad/s].
        friction_smoothing: eps of the smooth sign tanh(w / eps) [rad/s].
        gravity: in-plane gravity (g_x, g_y) in the base frame [m/s^2] (any sign).
        lag: time constant of the first-order torque lag per joint [s]; 0 = none.
        delay: input delay [whole samples].
        backlash: half-width of the gear's dead band per joint [rad]; 0 on both joints = no gear model.
        gear_stiffness: contact stiffness k_g of the gear [N m/rad].
        motor_inertia: reflected rotor inertia J_m [kg m^2].
        contact_damping_ratio: zeta of the contact damping c_g = 2 zeta sqrt(k_g J_m).
    """

    viscous: tuple[float, float] = (0.0, 0.0)
    coulomb: tuple[float, float] = (0.0, 0.0)
    stribeck: tuple[float, float] = (0.0, 0.0)
    stribeck_velocity: float = STRIBECK_VELOCITY
    friction_smoothing: float = FRICTION_SMOOTHING
    gravity: tuple[float, float] = (0.0, 0.0)
    lag: tuple[float, float] = (0.0, 0.0)
    delay: int = 0
    backlash: tuple[float, float] = (0.0, 0.0)
    gear_stiffness: float = 2.5e4
    motor_inertia: float = 1.0
    contact_damping_ratio: float = 0.5

    def __post_init__(self) -> None:
        for name in ("viscous", "coulomb", "stribeck", "lag", "backlash"):
            object.__setattr__(self, name, _pair(name, getattr(self, name)))
        g = np.asarray(self.gravity, dtype=float)
        if g.shape != (2,) or not np.all(np.isfinite(g)):
            raise ValueError(f"gravity: expected two finite values (g_x, g_y) [m/s^2], got {self.gravity!r}")
        object.__setattr__(self, "gravity", (float(g[0]), float(g[1])))
        for name in ("stribeck_velocity", "friction_smoothing", "gear_stiffness", "motor_inertia"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        zeta = float(self.contact_damping_ratio)
        if not np.isfinite(zeta) or zeta < 0.0:
            raise ValueError(f"contact_damping_ratio: expected a finite value >= 0, got {self.contact_damping_ratio!r}")
        object.__setattr__(self, "contact_damping_ratio", zeta)
        d = self.delay
        if isinstance(d, bool) or not isinstance(d, int | np.integer) or d < 0:
            raise ValueError(f"delay: expected an integer >= 0 [samples], got {d!r}")
        object.__setattr__(self, "delay", int(d))

    @property
    def has_friction(self) -> bool:
        return any(self.viscous) or any(self.coulomb) or any(self.stribeck)

    @property
    def has_gravity(self) -> bool:
        return any(self.gravity)

    @property
    def has_lag(self) -> bool:
        return any(self.lag)

    @property
    def has_backlash(self) -> bool:
        return any(self.backlash)

    @property
    def has_memory(self) -> bool:
        """True when the plant has hidden states (lag, delay or backlash): no model of x alone is exact."""
        return self.has_lag or self.delay > 0 or self.has_backlash

    @property
    def contact_frequency(self) -> float:
        """omega_c = sqrt(k_g / J_m) [rad/s], the fastest motion of the gear in contact."""
        return math.sqrt(self.gear_stiffness / self.motor_inertia)

    @property
    def contact_damping(self) -> float:
        """c_g = 2 zeta sqrt(k_g J_m) [N m s/rad]."""
        return 2.0 * self.contact_damping_ratio * math.sqrt(self.gear_stiffness * self.motor_inertia)

    def min_substeps(self, dt: float) -> int:
        """Fewest plant substeps per sample of ``dt`` [s] that resolve these effects (omega_c h <= 0.5 with
        backlash, else 1)."""
        dt = _positive("dt", dt)
        if not self.has_backlash:
            return 1
        return max(1, math.ceil(dt * self.contact_frequency / MAX_CONTACT_STEP - 1e-9))

    def arm_params(self, params: ArmParams) -> ArmParams:
        """A copy of ``params`` with the memoryless effects (friction, gravity) set in its fields: the exact arm of
        those effects. The fields of an absent effect are left at their defaults."""
        if not isinstance(params, ArmParams):
            raise ValueError(f"params: expected lbmpc.ArmParams, got {type(params).__name__}")
        out = copy.copy(params)
        if self.has_friction:
            out.viscous_1, out.viscous_2 = self.viscous
            out.coulomb_1, out.coulomb_2 = self.coulomb
            out.stribeck_1, out.stribeck_2 = self.stribeck
            out.stribeck_velocity = self.stribeck_velocity
            out.friction_smoothing = self.friction_smoothing
        if self.has_gravity:
            out.gravity_x, out.gravity_y = self.gravity
        out.validate()
        return out

    def as_dict(self) -> dict:
        """The fields (lists for the per-joint pairs) plus ``has_memory``, for results files (JSON)."""
        out = {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v) for f in fields(self)}
        out["has_memory"] = self.has_memory
        return out


def oracle_params(params: ArmParams, effects: PlantEffects | None) -> ArmParams | None:
    """The exact model of the plant ``params`` + ``effects`` as ArmParams: friction and gravity in its fields, and the
    actuator lag and input delay as the arm's actuator states (``actuator_lag_1/2``, ``input_delay``: the model's
    state then holds the lag torques and the queued commands, ``ActualPlant.actuator_state``). None with backlash:
    the arm model has no gear states."""
    if effects is None:
        effects = PlantEffects()
    if not isinstance(effects, PlantEffects):
        raise ValueError(f"effects: expected a PlantEffects or None, got {type(effects).__name__}")
    if effects.has_backlash:
        return None
    exact = effects.arm_params(params)
    if effects.has_lag:
        exact.actuator_lag_1, exact.actuator_lag_2 = effects.lag
    exact.input_delay = effects.delay
    exact.validate()
    return exact


def _rng(seed: int, effect: str) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(effect.encode())])


def draw_effects(family: str, level: float, seed: int) -> PlantEffects:
    """The effects of plant ``family`` (one of ``FAMILIES``) at uncertainty ``level`` in [0, 1], drawn from ``seed``.

    Magnitudes scale with level / 0.2 (the delay is level / 0.2 rounded half up); each effect's random values come
    from its own generator seeded with (seed, effect), so "full" has exactly the friction of "friction", the lag and
    delay of "actuator", and so on, for the same seed and level.
    """
    if family not in _FAMILY_EFFECTS:
        raise ValueError(f"family: expected one of {', '.join(FAMILIES)}, got {family!r}")
    lv = float(level)
    if not np.isfinite(lv) or not 0.0 <= lv <= 1.0:
        raise ValueError(f"level: expected a value in [0, 1], got {level!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed: expected a non-negative integer, got {seed!r}")
    seed = int(seed)
    scale = lv / REFERENCE_LEVEL
    kwargs: dict = {}
    for effect in _FAMILY_EFFECTS[family]:
        rng = _rng(seed, effect)
        if effect == "friction":
            factors = rng.uniform(*SPREAD, size=(3, 2))
            kwargs["viscous"] = tuple(scale * VISCOUS * factors[0])
            kwargs["coulomb"] = tuple(scale * COULOMB * factors[1])
            kwargs["stribeck"] = tuple(scale * STRIBECK * factors[2])
        elif effect == "actuator":
            kwargs["lag"] = tuple(scale * LAG * rng.uniform(*SPREAD, size=2))
            kwargs["delay"] = math.floor(scale + 0.5 + 1e-9)
        elif effect == "backlash":
            kwargs["backlash"] = tuple(scale * BACKLASH * rng.uniform(*SPREAD, size=2))
        else:  # tilt
            psi = rng.uniform(0.0, 2.0 * math.pi)
            g_plane = STANDARD_GRAVITY * math.sin(scale * TILT * rng.uniform(*SPREAD))
            kwargs["gravity"] = (g_plane * math.cos(psi), g_plane * math.sin(psi))
    return PlantEffects(**kwargs)
