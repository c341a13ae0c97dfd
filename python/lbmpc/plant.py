"""The "actual" plant of the experiments: the arm with perturbed parameters plus joint-torque noise.

Every inertial and stiffness parameter is scaled by (1 + level * s_i), s_i = +-1 from a seed
(``ArmParams.perturbed``; the paper's levels are 0.2 and 0.4), and a Gaussian white torque
``w_k ~ N(0, noise_variance)`` is added to each joint and held over one sample. Every random draw takes a seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from lbmpc._core import ArmParams, FlexibleArm
from lbmpc.arguments import check_positive

__all__ = ["ActualPlant", "SimResult", "paper_excitation", "simulate"]


def _check_seed(seed: int) -> int:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed: expected a non-negative integer, got {seed!r}")
    return int(seed)


class ActualPlant:
    """The arm that the controller does not know exactly: ``params`` (usually perturbed) plus torque noise.

    Args:
        params: physical parameters of the actual arm (e.g. ``ArmParams().perturbed(0.2, seed=0)``).
        dt: sampling time [s]; the input and the noise are held over one sample.
        noise_variance: variance of the Gaussian torque noise on each joint [(N m)^2]; 0 switches it off.
        seed: seed of the noise sequence (numpy PCG64).
        substeps: RK4 substeps per sample.
    """

    def __init__(
        self,
        params: ArmParams,
        *,
        dt: float = 0.01,
        noise_variance: float = 0.2,
        seed: int = 0,
        substeps: int = 1,
    ) -> None:
        if not isinstance(params, ArmParams):
            raise ValueError(f"params: expected lbmpc.ArmParams, got {type(params).__name__}")
        self.dt = check_positive("dt", dt)
        noise_variance = float(noise_variance)
        if not np.isfinite(noise_variance) or noise_variance < 0.0:
            raise ValueError(f"noise_variance: expected a finite value >= 0, got {noise_variance!r}")
        if isinstance(substeps, bool) or not isinstance(substeps, int | np.integer) or substeps < 1:
            raise ValueError(f"substeps: expected an integer >= 1, got {substeps!r}")
        self.noise_variance = noise_variance
        self.substeps = int(substeps)
        self.seed = _check_seed(seed)
        self.arm = FlexibleArm(params)
        self._rng = np.random.default_rng(self.seed)
        self.last_noise = np.zeros(2)

    @property
    def nx(self) -> int:
        return self.arm.nx

    def draw_noise(self) -> np.ndarray:
        """The next torque-noise sample (2,) [N m]."""
        if self.noise_variance == 0.0:
            return np.zeros(2)
        return self._rng.normal(0.0, np.sqrt(self.noise_variance), size=2)

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """x_{k+1} from x_k under the input u_k plus a fresh noise sample held over the sample."""
        self.last_noise = self.draw_noise()
        u = np.asarray(u, dtype=float)
        if u.shape != (2,):
            raise ValueError(f"u: expected shape (2,), got {u.shape}")
        return self.arm.step(x, u + self.last_noise, self.dt, self.substeps)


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
