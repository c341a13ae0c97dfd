"""The "actual" plant of the experiments: the arm with perturbed parameters plus joint-torque noise, and optionally
unmodeled effects (``lbmpc.plant_effects``: friction, actuator lag and delay, gear backlash, a tilted base).

Every inertial and stiffness parameter is scaled by (1 + level * s_i), s_i = +-1 from a seed
(``ArmParams.perturbed``; the paper's levels are 0.2 and 0.4), and a Gaussian white torque
``w_k ~ N(0, noise_variance)`` is added to each joint and held over one sample. Every random draw takes a seed.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from lbmpc._core import ArmParams, FlexibleArm
from lbmpc.arguments import check_positive
from lbmpc.plant_effects import PlantEffects

__all__ = ["ActualPlant", "SimResult", "paper_excitation", "simulate"]


def _check_seed(seed: int) -> int:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed: expected a non-negative integer, got {seed!r}")
    return int(seed)


class ActualPlant:
    """The arm that the controller does not know exactly: ``params`` (usually perturbed), torque noise and optionally
    unmodeled effects.

    One sample: the command u_k passes the input delay, the actuator lag and the gear backlash of ``effects`` (in
    this order, see ``lbmpc.plant_effects``) and becomes the joint torque, to which the noise sample is added; the
    arm is integrated with ``substeps`` RK4 substeps, with the lag and the gear advanced at each substep and their
    output held over it. Friction and gravity act inside the arm's RK4 (``self.arm`` is the arm of
    ``effects.arm_params(params)``). A new plant, or one after ``reset()``, starts with zero hidden states (an
    empty delay line of zero commands, zero lag torque, the motors centred in their dead bands and at rest relative
    to the joints).

    Args:
        params: physical parameters of the actual arm (e.g. ``ArmParams().perturbed(0.2, seed=0)``).
        effects: the unmodeled effects (``PlantEffects``), or None for the ideal actuators of the nominal model.
        dt: sampling time [s]; the command and the noise are held over one sample.
        noise_variance: variance of the Gaussian torque noise on each joint [(N m)^2]; 0 switches it off.
        seed: seed of the noise sequence (numpy PCG64).
        substeps: RK4 substeps per sample; with backlash at least ``effects.min_substeps(dt)``.
    """

    def __init__(
        self,
        params: ArmParams,
        *,
        effects: PlantEffects | None = None,
        dt: float = 0.01,
        noise_variance: float = 0.2,
        seed: int = 0,
        substeps: int = 1,
    ) -> None:
        if not isinstance(params, ArmParams):
            raise ValueError(f"params: expected lbmpc.ArmParams, got {type(params).__name__}")
        if effects is not None and not isinstance(effects, PlantEffects):
            raise ValueError(
                f"effects: expected lbmpc.plant_effects.PlantEffects or None, got {type(effects).__name__}"
            )
        self.dt = check_positive("dt", dt)
        noise_variance = float(noise_variance)
        if not np.isfinite(noise_variance) or noise_variance < 0.0:
            raise ValueError(f"noise_variance: expected a finite value >= 0, got {noise_variance!r}")
        if isinstance(substeps, bool) or not isinstance(substeps, int | np.integer) or substeps < 1:
            raise ValueError(f"substeps: expected an integer >= 1, got {substeps!r}")
        if effects is not None and substeps < effects.min_substeps(self.dt):
            raise ValueError(
                f"substeps: expected >= {effects.min_substeps(self.dt)} to resolve the gear contact "
                f"(omega_c = {effects.contact_frequency:.0f} rad/s at dt = {self.dt} s), got {substeps}"
            )
        self.noise_variance = noise_variance
        self.substeps = int(substeps)
        self.seed = _check_seed(seed)
        self.effects = effects
        self.arm = FlexibleArm(params if effects is None else effects.arm_params(params))
        self._rng = np.random.default_rng(self.seed)
        self.last_noise = np.zeros(2)
        self.last_torque = np.zeros(2)
        self._lag = effects is not None and effects.has_lag
        self._backlash = effects is not None and effects.has_backlash
        if self._lag:
            # substep i of a sample that starts at tau_0 under u: mean torque u + (tau_0 - u) e^(-i h / T) (T / h)
            # (1 - e^(-h / T)), held over the substep; the sample ends at u + (tau_0 - u) e^(-dt / T)
            h = self.dt / self.substeps
            T = np.array(effects.lag)
            safe = np.where(T > 0.0, T, 1.0)
            decay = np.where(T > 0.0, np.exp(-h / safe), 0.0)
            i = np.arange(self.substeps)[:, None]
            self._lag_weights = np.where(T > 0.0, decay**i * safe / h * (1.0 - decay), 0.0)  # (substeps, 2)
            self._lag_decay = np.where(T > 0.0, np.exp(-self.dt / safe), 0.0)
        self.reset()

    @property
    def nx(self) -> int:
        return self.arm.nx

    def reset(self) -> None:
        """Clear the hidden states of the effects (delay line, lag torque, motor angles and rates); not the noise."""
        delay = 0 if self.effects is None else self.effects.delay
        self._queue = deque(np.zeros(2) for _ in range(delay))
        self._lag_torque = np.zeros(2)
        self._motor_offset = [0.0, 0.0]
        self._motor_rate = [0.0, 0.0]

    def hidden_state(self) -> dict[str, np.ndarray]:
        """The effects' hidden states: ``delayed_commands`` (d, 2) [N m] the commands still in the delay line, oldest
        first (the next one applied first); ``lag_torque`` (2,) [N m] the lag's output; ``motor_offset`` (2,) [rad]
        the motor angles relative to the joints (theta_m - theta_j); ``motor_rate`` (2,) [rad/s] their rates."""
        return {
            "delayed_commands": np.array(list(self._queue)).reshape(-1, 2),
            "lag_torque": self._lag_torque.copy(),
            "motor_offset": np.array(self._motor_offset),
            "motor_rate": np.array(self._motor_rate),
        }

    def actuator_state(self) -> np.ndarray:
        """The hidden states in the layout of the actuator states of ``FlexibleArm`` (``oracle_params``): the lag
        torques (2, when the plant has a lag), then the queued commands (2 d, oldest first)."""
        lag = self._lag_torque if self._lag else np.zeros(0)
        return np.concatenate([lag, *self._queue])

    def draw_noise(self) -> np.ndarray:
        """The next torque-noise sample (2,) [N m]."""
        if self.noise_variance == 0.0:
            return np.zeros(2)
        return self._rng.normal(0.0, np.sqrt(self.noise_variance), size=2)

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """x_{k+1} from x_k under the command u_k plus a fresh noise sample held over the sample.

        Sets ``last_noise`` and ``last_torque``, the joint torque applied without the noise, averaged over the
        sample [N m] (u_k itself without effects)."""
        self.last_noise = self.draw_noise()
        u = np.asarray(u, dtype=float)
        if u.shape != (2,):
            raise ValueError(f"u: expected shape (2,), got {u.shape}")
        if self._queue:
            self._queue.append(u.copy())
            u = self._queue.popleft()
        if not (self._lag or self._backlash):
            self.last_torque = u
            return self.arm.step(x, u + self.last_noise, self.dt, self.substeps)
        return self._substeps(np.asarray(x, dtype=float), u)

    def _substeps(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The lag and the gear advanced with the arm over the plant's substeps (see ``lbmpc.plant_effects``)."""
        h = self.dt / self.substeps
        nq = self.arm.nq
        noise = self.last_noise
        applied = np.zeros(2)
        torques = np.broadcast_to(u, (self.substeps, 2))
        if self._lag:
            torques = u + (self._lag_torque - u) * self._lag_weights
            self._lag_torque = u + (self._lag_torque - u) * self._lag_decay
        if not self._backlash:
            for torque in torques + noise:
                x = self.arm.step(x, torque, h, 1)
            self.last_torque = torques.mean(axis=0)
            return x
        effects = self.effects
        k_g, c_g, inv_jm = effects.gear_stiffness, effects.contact_damping, 1.0 / effects.motor_inertia
        joint = np.empty(2)
        motor_rate = [0.0, 0.0]
        for torque in torques.tolist():
            for j in range(2):
                phi, rate, beta = self._motor_offset[j], self._motor_rate[j], effects.backlash[j]
                t = 0.0
                if phi > beta:
                    t = max(k_g * (phi - beta) + c_g * rate, 0.0)
                elif phi < -beta:
                    t = min(k_g * (phi + beta) + c_g * rate, 0.0)
                joint[j] = t
                motor_rate[j] = rate + x[nq + j] + h * inv_jm * (torque[j] - t)  # absolute, symplectic Euler
            x_next = self.arm.step(x, joint + noise, h, 1)
            for j in range(2):
                self._motor_offset[j] += h * motor_rate[j] - (x_next[j] - x[j])
                self._motor_rate[j] = motor_rate[j] - x_next[nq + j]
            applied += joint
            x = x_next
        self.last_torque = applied / self.substeps
        return x


@dataclass(frozen=True)
class SimResult:
    """An open-loop simulation: ``t`` (n+1,) [s], ``x`` (n+1, nx), ``u`` (n, 2) applied inputs [N m] (without
    noise), ``noise`` (n, 2) the torque noise that was added."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    noise: np.ndarray


def paper_excitation(n_steps: int, dt: float = 0.01, amplitude: float = 6.0, omega: float = 0.1) -> np.ndarray:
    """The paper's data-collection input u_k = [-A cos(w k dt), -A cos(w k dt)], shape (n_steps, 2) [N m]."""
    if isinstance(n_steps, bool) or not isinstance(n_steps, int | np.integer) or n_steps < 1:
        raise ValueError(f"n_steps: expected an integer >= 1, got {n_steps!r}")
    dt = check_positive("dt", dt)
    if not np.isfinite(amplitude) or not np.isfinite(omega):
        raise ValueError(f"amplitude, omega: expected finite values, got {amplitude!r}, {omega!r}")
    column = -amplitude * np.cos(omega * np.arange(n_steps) * dt)
    return np.column_stack([column, column])


def simulate(plant: ActualPlant, x0: np.ndarray, inputs: np.ndarray, progress: bool = False) -> SimResult:
    """Apply ``inputs`` (n, 2) to ``plant`` from ``x0`` (nx,) and record the trajectory."""
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (plant.nx,) or not np.all(np.isfinite(x0)):
        raise ValueError(f"x0: expected a finite array of shape ({plant.nx},), got shape {x0.shape}")
    inputs = np.asarray(inputs, dtype=float)
    if inputs.ndim != 2 or inputs.shape[1] != 2 or inputs.shape[0] < 1:
        raise ValueError(f"inputs: expected shape (n, 2) with n >= 1, got {inputs.shape}")
    if not np.all(np.isfinite(inputs)):
        raise ValueError("inputs: expected finite values, got NaN or inf")
    n = inputs.shape[0]
    x = np.empty((n + 1, plant.nx))
    noise = np.empty((n, 2))
    x[0] = x0
    for k in tqdm(range(n), desc="simulate", unit="step", disable=not progress, leave=False):
        x[k + 1] = plant.step(x[k], inputs[k])
        noise[k] = plant.last_noise
    return SimResult(t=np.arange(n + 1) * plant.dt, x=x, u=inputs.copy(), noise=noise)
