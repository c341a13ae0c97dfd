"""Random smooth training paths for the tip: where the closed-loop training data come from (never the evaluation paths).

Every path starts and ends at rest at the zero-state tip position (L1 + L2, 0), like the evaluation circle and figure
eight, and is a loop traversed once with the quintic time scaling s = 2 pi quintic(t / T):

    p(s) = (L - a1 (1 - cos s) - a2 (1 - cos 2 s),  sigma b1 sin s + b2 sin 2 s + c2 (1 - cos 2 s)),   L = L1 + L2,

an ellipse through the start point (semi-axes a1 inward, b1 sideways, direction sigma = +-1) bent by a second
harmonic. The start velocity is tangential to the outer edge |p| = L, and a path is kept only if it stays inside the
reachable annulus (with a margin from the inner edge), asks of the rigid inverse dynamics a peak torque in the band of
the evaluation tasks, and keeps at least ``min_distance`` (Hausdorff distance of the point sets) from every path in
``exclude``: the evaluation trajectories are never drawn, and ``check_not_evaluation`` asserts it for any data set.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lbmpc.arguments import check_positive
from lbmpc.reference import quintic_time_scaling

__all__ = ["TrainingPathSettings", "check_not_evaluation", "hausdorff_distance", "training_paths"]


@dataclass(frozen=True)
class TrainingPathSettings:
    """The family of random paths (lengths [m], durations [s], torques [N m])."""

    duration_min: float = 15.0  # traversal time T, drawn uniformly in [duration_min, duration_max]
    duration_max: float = 25.0
    inward_min: float = 0.08  # a1, the inward semi-axis
    inward_max: float = 0.30
    sideways_min: float = 0.05  # b1, the sideways semi-axis
    sideways_max: float = 0.30
    harmonic: float = 0.03  # largest |a2|, |b2|, |c2| of the second harmonic
    inner_margin: float = 0.2  # distance kept from the inner edge |L2 - L1| of the annulus
    peak_torque_min: float = 3.0  # band of the rigid inverse dynamics' peak |u| (the evaluation tasks: 9-12 N m)
    peak_torque_max: float = 13.0
    min_distance: float = 0.03  # from every excluded (evaluation) path

    def __post_init__(self) -> None:
        for name in ("duration_min", "inward_min", "sideways_min", "peak_torque_min", "min_distance"):
            check_positive(name, getattr(self, name))
        for low, high in (("duration_min", "duration_max"), ("inward_min", "inward_max"),
                          ("sideways_min", "sideways_max"), ("peak_torque_min", "peak_torque_max")):  # fmt: skip
            if not getattr(self, high) >= getattr(self, low):
                raise ValueError(f"{high}: expected >= {low} = {getattr(self, low)}, got {getattr(self, high)!r}")
        check_positive("harmonic", self.harmonic, allow_zero=True)
        check_positive("inner_margin", self.inner_margin, allow_zero=True)


def hausdorff_distance(a: np.ndarray, b: np.ndarray, stride: int = 5) -> float:
    """Hausdorff distance [m] between the point sets of two sampled paths (n, 2) and (m, 2), every ``stride``-th
    sample (the paths are smooth at 1 cm per sample or finer, so the error is below a few mm)."""
    a = np.asarray(a, dtype=float)[::stride]
    b = np.asarray(b, dtype=float)[::stride]
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    return float(max(d.min(axis=1).max(), d.min(axis=0).max()))


def check_not_evaluation(paths, evaluation: dict[str, np.ndarray], min_distance: float) -> None:
    """Raise AssertionError if any path comes within ``min_distance`` [m] (Hausdorff) of an evaluation path."""
    for i, path in enumerate(paths):
        for name, other in evaluation.items():
            distance = hausdorff_distance(path, other)
            if distance < min_distance:
                raise AssertionError(
                    f"training path {i} is {distance:.4f} m from the evaluation path '{name}' (< {min_distance} m)"
                )


def _rigid_peak_torque(arm, path: np.ndarray, dt: float) -> float:
    from lbmpc.baselines import rigid_feedforward

    return float(np.max(np.abs(rigid_feedforward(arm, path, dt)[1])))


def training_paths(
    count: int,
    seed: int,
    arm,
    dt: float = 0.01,
    *,
    settings: TrainingPathSettings | None = None,
    exclude: dict[str, np.ndarray] | None = None,
    max_draws: int = 10000,
) -> list[np.ndarray]:
    """``count`` random paths (each (n_i, 2) [m], row k at t = k dt) for ``arm`` (``lbmpc.FlexibleArm``: its link
    lengths and, for the torque band, its nominal inverse dynamics), drawn from ``seed`` (numpy PCG64), none within
    ``settings.min_distance`` of the paths in ``exclude`` (name -> (m, 2)). ValueError if ``max_draws`` draws do not
    give ``count`` paths (the settings leave no room)."""
    if isinstance(count, bool) or not isinstance(count, int | np.integer) or count < 0:
        raise ValueError(f"count: expected an integer >= 0, got {count!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed: expected a non-negative integer, got {seed!r}")
    check_positive("dt", dt)
    s = settings or TrainingPathSettings()
    exclude = exclude or {}
    L1, L2 = arm.params.L1, arm.params.L2
    outer, inner = L1 + L2, abs(L2 - L1) + s.inner_margin
    rng = np.random.default_rng(seed)
    paths: list[np.ndarray] = []
    for _ in range(max_draws):
        if len(paths) == count:
            return paths
        duration = rng.uniform(s.duration_min, s.duration_max)
        a1 = rng.uniform(s.inward_min, s.inward_max)
        b1 = rng.uniform(s.sideways_min, s.sideways_max)
        sigma = rng.choice([-1.0, 1.0])
        a2, b2, c2 = rng.uniform(-s.harmonic, s.harmonic, size=3)
        phase = 2.0 * np.pi * quintic_time_scaling(np.arange(round(duration / dt) + 1) * dt / duration)
        path = np.column_stack([
            outer - a1 * (1.0 - np.cos(phase)) - a2 * (1.0 - np.cos(2.0 * phase)),
            sigma * b1 * np.sin(phase) + b2 * np.sin(2.0 * phase) + c2 * (1.0 - np.cos(2.0 * phase)),
        ])  # fmt: skip
        radius = np.linalg.norm(path, axis=1)
        if radius.max() > outer + 1e-12 or radius.min() < inner:
            continue
        if any(hausdorff_distance(path, other) < s.min_distance for other in exclude.values()):
            continue
        if not s.peak_torque_min <= _rigid_peak_torque(arm, path, dt) <= s.peak_torque_max:
            continue
        paths.append(path)
    if len(paths) == count:
        return paths
    raise ValueError(f"training_paths: only {len(paths)} of {count} paths in {max_draws} draws; widen the settings")
