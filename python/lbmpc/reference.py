"""Tip reference trajectories for the arm, sampled at the controller's dt.

The default task: the tip starts at rest at its zero-state position (L1 + L2, 0), on the outer, singular edge of
the reachable annulus |L2 - L1| <= |p| <= L1 + L2, and runs once around a circle tangent to that edge at the start
(centre (L1 + L2 - R, 0), radius R = 0.2 m) in 20 s, with a quintic time scaling so that it starts and ends at
rest (zero velocity and acceleration).
"""

from __future__ import annotations

import numpy as np

from lbmpc.arguments import check_positive

__all__ = ["circle_reference", "horizon_indices", "horizon_window", "lemniscate_reference", "quintic_time_scaling"]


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
        check_positive(name, value)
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
    return reference[horizon_indices(len(reference), k, horizon)]


def horizon_indices(n: int, k: int, horizon: int, offset: int = 1) -> np.ndarray:
    """Indices k + offset .. k + offset + horizon - 1 into n samples, the last one (n - 1) repeated past the end:
    for the controller step at sample k, offset 1 gives the targets (samples k+1 .. k+H), offset 0 the inputs."""
    if horizon < 1 or k < 0:
        raise ValueError(f"horizon >= 1 and k >= 0 expected, got horizon={horizon}, k={k}")
    return np.minimum(np.arange(k + offset, k + offset + horizon), n - 1)


def lemniscate_reference(
    duration: float = 20.0,
    dt: float = 0.01,
    depth: float = 0.25,
    width: float = 0.12,
    L1: float = 0.3,
    L2: float = 1.7,
) -> np.ndarray:
    """The held-out trajectory (never used to tune anything): a figure eight from the zero-state tip position.

    p(s) = (L1 + L2 - depth (1 - cos s) / 2, width sin(2 s) / 2), s = 2 pi quintic(t / duration): it starts and
    ends at rest at (L1 + L2, 0), reaches depth metres inward at s = pi, spans width metres sideways and crosses
    itself at (L1 + L2 - depth / 2, 0). Near the start |p|^2 = (L1 + L2)^2 - ((L1 + L2) depth / 2 - width^2) s^2 + ...,
    so it stays inside the outer edge only for width^2 < (L1 + L2) depth / 2; that and the inner edge are checked.
    The defaults ask of the rigid inverse dynamics a peak torque of about 11.5 N m on joint 1 (the default circle:
    9.3 N m), so that both tasks fit the 20 N m bound with similar margins.
    """
    for name, value in (("duration", duration), ("dt", dt), ("depth", depth), ("width", width), ("L1", L1), ("L2", L2)):
        check_positive(name, value)
    outer, inner = L1 + L2, abs(L2 - L1)
    if width**2 >= outer * depth / 2.0:
        raise ValueError(
            f"width: expected width^2 < (L1 + L2) depth / 2 = {outer * depth / 2:.4f} m^2 (else the figure eight leaves"
            f" the reachable annulus at its start), got width = {width}"
        )
    steps = round(duration / dt)
    if steps < 1:
        raise ValueError(f"duration: expected at least one sample of dt = {dt}, got {duration}")
    s = 2.0 * np.pi * quintic_time_scaling(np.arange(steps + 1) * dt / duration)
    path = np.column_stack([outer - 0.5 * depth * (1.0 - np.cos(s)), 0.5 * width * np.sin(2.0 * s)])
    radius = np.linalg.norm(path, axis=1)
    if np.any(radius > outer + 1e-12) or np.any(radius < inner):
        raise ValueError(f"depth, width: the figure eight leaves the annulus [{inner}, {outer}] m")
    return path
