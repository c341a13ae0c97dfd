"""Tip reference trajectories for the arm, sampled at the controller's dt.

The default task: the tip starts at rest at its zero-state position (L1 + L2, 0), on the outer, singular edge of
the reachable annulus |L2 - L1| <= |p| <= L1 + L2, and runs once around a circle tangent to that edge at the start
(centre (L1 + L2 - R, 0), radius R = 0.2 m) in 20 s, with a quintic time scaling so that it starts and ends at
rest (zero velocity and acceleration).
"""

from __future__ import annotations

import numpy as np

__all__ = ["circle_reference", "horizon_window", "quintic_time_scaling"]


def quintic_time_scaling(tau: np.ndarray) -> np.ndarray:
    """s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 on [0, 1]: s(0) = 0, s(1) = 1, zero rate and acceleration at both ends."""
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def circle_reference(
    duration: float = 20.0, dt: float = 0.01, radius: float = 0.2, L1: float = 0.3, L2: float = 1.7
) -> np.ndarray:
    """Samples (n, 2) [m] at t = 0, dt, .., duration (n = round(duration / dt) + 1) of the default circle.

    The circle is tangent to the outer edge |p| = L1 + L2 at the start (L1 + L2, 0) and traversed once,
    counter-clockwise, with the quintic time scaling. radius must lie in (0, L1 + L2 - |L2 - L1|) / 2] so that the
    circle stays inside the reachable annulus.
    """
    for name, value in (("duration", duration), ("dt", dt), ("radius", radius), ("L1", L1), ("L2", L2)):
        if not np.isfinite(value) or value <= 0.0:
            raise ValueError(f"{name}: expected a finite value > 0, got {value!r}")
    outer, inner = L1 + L2, abs(L2 - L1)
    if radius > 0.5 * (outer - inner):
        raise ValueError(f"radius: expected at most {(outer - inner) / 2:.4f} m (half the annulus width), got {radius}")
    steps = round(duration / dt)
    if steps < 1:
        raise ValueError(f"duration: expected at least one sample of dt = {dt}, got {duration}")
    t = np.arange(steps + 1) * dt
    angle = 2.0 * np.pi * quintic_time_scaling(t / duration)
    centre = outer - radius
    return np.column_stack([centre + radius * np.cos(angle), radius * np.sin(angle)])


def horizon_window(reference: np.ndarray, k: int, horizon: int) -> np.ndarray:
    """The (horizon, 2) tip targets of samples k+1 .. k+horizon for the controller step at sample k, the last
    sample of ``reference`` (n, 2) repeated past its end."""
    reference = np.asarray(reference, dtype=float)
    if reference.ndim != 2 or reference.shape[1] != 2 or len(reference) < 1:
        raise ValueError(f"reference: expected shape (n, 2), got {reference.shape}")
    if horizon < 1 or k < 0:
        raise ValueError(f"horizon >= 1 and k >= 0 expected, got horizon={horizon}, k={k}")
    index = np.minimum(np.arange(k + 1, k + 1 + horizon), len(reference) - 1)
    return reference[index]
