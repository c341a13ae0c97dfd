"""The validation gate: a learned model is used only if it tracks better than nominal MPC on validation paths.

``gate(candidates, nominal, paths, make_plant, settings)`` runs, on every validation path (drawn like the training
paths, never the evaluation paths), nominal MPC (a ``PathTracker`` of the nominal arm with its own reference motion)
and every candidate LB-MPC in closed loop, each on a fresh plant ``make_plant(path_index)`` (the same noise sequence
for every controller on one path), and compares their tip RMSEs. The decision rule:

- a candidate passes if its mean tip RMSE over the paths is below (1 - margin) x nominal MPC's mean, and its tip
  RMSE on no path is above max_ratio x nominal MPC's on that path (a run that diverges fails);
- the passing candidate with the lowest mean RMSE is chosen (on a tie, the first in ``candidates``' order);
- if none passes, "nominal" is chosen and a ``GateWarning`` names each refused candidate with its validation RMSE
  against nominal MPC's.

So "never worse than nominal MPC on the validation paths" holds by construction; on other paths it holds as far as
the validation paths are like them.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from lbmpc._core import FlexibleArm, MpcSettings
from lbmpc.closed_loop import TrackerPolicy, run_closed_loop
from lbmpc.tracking import REST_AFTER_PATH, PathTracker

__all__ = ["NOMINAL", "GateDecision", "GateWarning", "decide", "gate"]

NOMINAL = "nominal"


class GateWarning(UserWarning):
    """No learned model passed the validation gate: the nominal model is used."""


@dataclass(frozen=True)
class GateDecision:
    """What the gate decided. ``chosen``: a candidate's name or "nominal"; ``rmse``: candidate name -> tip RMSE [m]
    per validation path (inf for a run that diverged); ``nominal_rmse``: nominal MPC's per path; ``passed``:
    candidate name -> whether it passed; ``reason``: the decision in words; ``margin``, ``max_ratio``,
    ``run_time`` [s] (None: the whole paths): the rule's settings."""

    chosen: str
    rmse: Mapping[str, tuple[float, ...]]
    nominal_rmse: tuple[float, ...]
    passed: Mapping[str, bool]
    reason: str
    margin: float
    max_ratio: float
    run_time: float | None

    def mean_rmse(self, name: str) -> float:
        """Mean tip RMSE [m] over the validation paths of a candidate or of "nominal"."""
        return float(np.mean(self.nominal_rmse if name == NOMINAL else self.rmse[name]))

    def as_dict(self) -> dict:
        """JSON-able (inf as None)."""

        def number(v: float) -> float | None:
            return float(v) if np.isfinite(v) else None

        return {
            "chosen": self.chosen,
            "reason": self.reason,
            "margin": self.margin,
            "max_ratio": self.max_ratio,
            "run_time": self.run_time,
            "nominal_rmse": [number(v) for v in self.nominal_rmse],
            "rmse": {name: [number(v) for v in values] for name, values in self.rmse.items()},
            "mean_rmse": {name: number(self.mean_rmse(name)) for name in (*self.rmse, NOMINAL)},
            "passed": dict(self.passed),
        }


def _check_arguments(candidates, nominal, paths, make_plant, settings, run_time, margin, max_ratio) -> list:
    if not isinstance(candidates, Mapping) or not candidates:
        raise ValueError(f"candidates: expected a non-empty mapping name -> tracker factory, got {candidates!r}")
    for name, candidate in candidates.items():
        if not isinstance(name, str) or not name or name == NOMINAL:
            raise ValueError(f"candidates: expected names other than {NOMINAL!r} and '', got {name!r}")
        if not callable(candidate):
            raise ValueError(f"candidates[{name!r}]: expected a callable (path, nominal_motion) -> PathTracker")
    if not isinstance(nominal, FlexibleArm):
        raise ValueError(f"nominal: expected an lbmpc.FlexibleArm, got {type(nominal).__name__}")
    if isinstance(paths, np.ndarray) or not isinstance(paths, Sequence) or not paths:
        raise ValueError("paths: expected a non-empty list of (n, 2) tip paths")
    checked = []
    for i, path in enumerate(paths):
        path = np.asarray(path, dtype=float)
        if path.ndim != 2 or path.shape[1] != 2 or len(path) < 2 or not np.all(np.isfinite(path)):
            raise ValueError(f"paths[{i}]: expected a finite (n, 2) array with n >= 2, got shape {path.shape}")
        checked.append(path)
    if not callable(make_plant):
        raise ValueError("make_plant: expected a callable path_index -> a fresh plant")
    if not isinstance(settings, MpcSettings):
        raise ValueError(f"settings: expected an lbmpc.MpcSettings, got {type(settings).__name__}")
    if run_time is not None and not (np.isfinite(run_time) and run_time > 0):
        raise ValueError(f"run_time: expected None or a finite value > 0 [s], got {run_time!r}")
    if not (np.isfinite(margin) and 0.0 <= margin < 1.0):
        raise ValueError(f"margin: expected a value in [0, 1), got {margin!r}")
    if not (np.isfinite(max_ratio) and max_ratio > 0.0):
        raise ValueError(f"max_ratio: expected a finite value > 0, got {max_ratio!r}")
    return checked


def _rmse(run) -> float:
    value = float(run.metrics()["rmse"])
    return value if (np.isfinite(value) and not run.diverged) else float("inf")


def gate(
    candidates: Mapping[str, Callable],
    nominal: FlexibleArm,
    paths: Sequence[np.ndarray],
    make_plant: Callable[[int], object],
    settings: MpcSettings,
    *,
    run_time: float | None = None,
    margin: float = 0.02,
    max_ratio: float = 1.0,
    reference: str = "model",
    progress: bool = False,
) -> GateDecision:
    """Decide whether a learned model may be used (module docstring: the rule).

    Args:
        candidates: name -> ``make_tracker(path, nominal_motion) -> PathTracker``: the LB-MPC of a learned model for
            a tip path, given nominal MPC's reference motion of that path (None for the rigid reference), e.g.
            ``lambda path, motion: model.tracker(path, settings, config, nominal_motion=motion)``.
        nominal: the nominal arm (nominal MPC: ``PathTracker(nominal, path, settings, reference=reference)``).
        paths: validation tip paths (n, 2) [m] at the sampling time of ``settings``.
        make_plant: ``path_index -> plant``: a fresh plant (``step(x, u)``, ``arm``, ``dt``, ``nx``; e.g. an
            ``lbmpc.plant.ActualPlant``), with the same noise sequence every time it is called with one index.
        settings: ``lbmpc.MpcSettings`` of every controller.
        run_time: seconds of each run from the path's start (None: the whole path).
        margin: in [0, 1); max_ratio: > 0 (the rule).
        reference: "model" (reference motions) or "rigid" (as ``PathTracker``).
        progress: a tqdm bar over the runs.
    Returns a ``GateDecision``; warns ``GateWarning`` when the nominal model is chosen. Raises ValueError for bad
    arguments.
    """
    checked = _check_arguments(candidates, nominal, paths, make_plant, settings, run_time, margin, max_ratio)
    if reference not in ("model", "rigid"):
        raise ValueError(f"reference: expected 'model' or 'rigid', got {reference!r}")
    rmse: dict[str, list[float]] = {name: [] for name in candidates}
    nominal_rmse: list[float] = []
    bar = tqdm(total=len(checked) * (len(candidates) + 1), desc="validation gate", unit="run", disable=not progress,
               leave=False)  # fmt: skip
    with bar:
        for i, path in enumerate(checked):
            steps = len(path) - 1 if run_time is None else min(len(path) - 1, round(run_time / settings.dt))
            # The part of the path a run uses, one horizon and the rest more (as the evaluation runs).
            used = path[: min(len(path), steps + settings.horizon + round(REST_AFTER_PATH / settings.dt) + 1)]
            mpc = PathTracker(nominal, used, settings, reference=reference)
            nominal_rmse.append(_rmse(run_closed_loop(TrackerPolicy(mpc), make_plant(i), used, steps=steps)))
            bar.update()
            for name, make_tracker in candidates.items():
                tracker = make_tracker(used, mpc.motion)
                if not isinstance(tracker, PathTracker):
                    raise ValueError(
                        f"candidates[{name!r}]: expected a PathTracker from it, got {type(tracker).__name__}"
                    )
                rmse[name].append(_rmse(run_closed_loop(TrackerPolicy(tracker), make_plant(i), used, steps=steps)))
                bar.update()
    return decide(rmse, nominal_rmse, margin=margin, max_ratio=max_ratio, run_time=run_time, stacklevel=3)


def decide(
    rmse: Mapping[str, Sequence[float]],
    nominal_rmse: Sequence[float],
    *,
    margin: float = 0.02,
    max_ratio: float = 1.0,
    run_time: float | None = None,
    stacklevel: int = 2,
) -> GateDecision:
    """The gate's decision (module docstring) from tip RMSEs [m] per validation path: ``rmse`` candidate name ->
    per path, ``nominal_rmse`` nominal MPC's per path (NaN counts as a diverged run, inf). Warns ``GateWarning``
    when no candidate passes."""
    nominal_rmse = tuple(float(v) if np.isfinite(v) else np.inf for v in nominal_rmse)
    rmse = {name: tuple(float(v) if np.isfinite(v) else np.inf for v in values) for name, values in rmse.items()}
    if not nominal_rmse or any(len(v) != len(nominal_rmse) for v in rmse.values()) or not rmse:
        shapes = {name: len(v) for name, v in rmse.items()}
        raise ValueError(
            f"rmse: expected at least one candidate with one value per path of nominal_rmse ({len(nominal_rmse)}), "
            f"got {shapes}"
        )
    if not (np.isfinite(margin) and 0.0 <= margin < 1.0):
        raise ValueError(f"margin: expected a value in [0, 1), got {margin!r}")
    if not (np.isfinite(max_ratio) and max_ratio > 0.0):
        raise ValueError(f"max_ratio: expected a finite value > 0, got {max_ratio!r}")
    margin, max_ratio = float(margin), float(max_ratio)
    nominal_mean = float(np.mean(nominal_rmse))
    passed, why = {}, {}
    for name, values in rmse.items():
        mean = float(np.mean(values))
        worst = max(v / n if n > 0 else (np.inf if v > 0 else 1.0) for v, n in zip(values, nominal_rmse, strict=True))
        passed[name] = bool(mean < (1.0 - margin) * nominal_mean and worst <= max_ratio)
        why[name] = (
            f"{name}: mean validation tip RMSE {1e3 * mean:.3g} mm against nominal MPC's {1e3 * nominal_mean:.3g} mm "
            f"(needed below {1e3 * (1.0 - margin) * nominal_mean:.3g} mm), worst path {worst:.3g} x nominal MPC's "
            f"(allowed {max_ratio:g})"
        )
    winners = [name for name in rmse if passed[name]]
    if winners:
        chosen = min(winners, key=lambda name: float(np.mean(rmse[name])))  # min keeps the first of a tie
        reason = f"chosen {chosen}: " + "; ".join(why.values())
    else:
        chosen = NOMINAL
        reason = "refused " + "; ".join(why.values()) + ": the nominal model is used"
        warnings.warn(f"validation gate: {reason}", GateWarning, stacklevel=stacklevel)
    return GateDecision(chosen, rmse, nominal_rmse, passed, reason, margin, max_ratio, run_time)
