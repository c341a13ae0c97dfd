"""Closed-loop runs of a controller on a plant, with the same bookkeeping for every controller.

A policy has ``reset(x0, u_prev)`` and ``step(x, k) -> (u, info)`` where ``info`` is a dict with at least
``"failed"`` (the solver did not return solved and a fallback was applied) and ``"step_us"`` (controller time).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from tqdm import tqdm

from lbmpc.baselines import FeedbackController
from lbmpc.metrics import tip_rmse
from lbmpc.plant import ActualPlant
from lbmpc.tracking import PathTracker

__all__ = ["ClosedLoopResult", "FeedbackPolicy", "Policy", "TrackerPolicy", "run_closed_loop"]


class Policy(Protocol):
    def reset(self, x0: np.ndarray, u_prev: np.ndarray) -> None: ...

    def step(self, x: np.ndarray, k: int) -> tuple[np.ndarray, dict]: ...


class TrackerPolicy:
    """An ``lbmpc.PathTracker`` (the MPC with the reference motion of its own prediction model, or a given one).

    ``hidden_state``: for a model whose state holds more than the plant's measured state (the arm with its actuators,
    ``FlexibleArm`` with ``actuator_lag_1/2`` or ``input_delay``), a callable that returns the rest of the state
    (e.g. ``plant.actuator_state``: the oracle is given the plant's true hidden states at every sample)."""

    def __init__(self, tracker: PathTracker, hidden_state=None):
        self.tracker = tracker
        self.hidden_state = hidden_state

    def _state(self, x: np.ndarray) -> np.ndarray:
        return x if self.hidden_state is None else np.concatenate([x, self.hidden_state()])

    def reset(self, x0: np.ndarray, u_prev: np.ndarray) -> None:
        self.tracker.reset(self._state(x0), u_prev)

    def step(self, x: np.ndarray, k: int) -> tuple[np.ndarray, dict]:
        if k != self.tracker.k:
            raise ValueError(f"step: the tracker is at sample {self.tracker.k}, the loop at {k}")
        u = self.tracker.step(self._state(x))
        info = self.tracker.info
        return u, {"failed": bool(info["fallback"]) or not bool(info["solved"]), "step_us": info["time_total_us"]}


class FeedbackPolicy:
    """The decoupled feedback baseline (feedforward + LQR)."""

    def __init__(self, controller: FeedbackController):
        self.controller = controller

    def reset(self, x0: np.ndarray, u_prev: np.ndarray) -> None:
        self.controller.reset(u_prev)

    def step(self, x: np.ndarray, k: int) -> tuple[np.ndarray, dict]:
        start = time.perf_counter()
        u = self.controller.step(x, k)
        return u, {"failed": False, "step_us": 1e6 * (time.perf_counter() - start)}


@dataclass
class ClosedLoopResult:
    """``t`` (n+1,), ``x`` (n+1, nx), ``u`` (n, 2) applied inputs, ``tip`` (n+1, 2), ``reference`` (n+1, 2),
    ``step_us`` (n,) controller time per step, ``failures`` solver fallbacks, ``diverged`` whether the state left
    the finite range (the remaining samples are NaN)."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    tip: np.ndarray
    reference: np.ndarray
    step_us: np.ndarray
    failures: int
    diverged: bool

    def metrics(self) -> dict[str, float]:
        m = tip_rmse(self.tip[1:], self.reference[1:])
        u = self.u[np.all(np.isfinite(self.u), axis=1)]
        du = np.diff(np.vstack([np.zeros((1, 2)), u]), axis=0)
        steps = self.step_us[np.isfinite(self.step_us)]
        m.update(
            max_abs_u=float(np.max(np.abs(u))) if len(u) else 0.0,
            max_abs_du=float(np.max(np.abs(du))) if len(du) else 0.0,
            step_us_mean=float(np.mean(steps)) if len(steps) else 0.0,
            step_us_p99=float(np.percentile(steps, 99)) if len(steps) else 0.0,
            qp_failures=int(self.failures),
            diverged=bool(self.diverged),
        )
        return m


def run_closed_loop(
    policy: Policy,
    plant: ActualPlant,
    reference: np.ndarray,
    x0: np.ndarray | None = None,
    progress: bool = False,
    label: str = "closed loop",
    steps: int | None = None,
) -> ClosedLoopResult:
    """Run ``steps`` samples (default and at most ``len(reference) - 1``) from x0 (default: rest at the zero
    state) with u_{-1} = 0. The policy sees the whole reference (it may look past the last run sample)."""
    reference = np.asarray(reference, dtype=float)
    n = len(reference) - 1 if steps is None else min(int(steps), len(reference) - 1)
    nx = plant.nx
    x = np.full((n + 1, nx), np.nan)
    u = np.full((n, 2), np.nan)
    tip = np.full((n + 1, 2), np.nan)
    step_us = np.full(n, np.nan)
    x[0] = np.zeros(nx) if x0 is None else np.asarray(x0, dtype=float)
    tip[0] = plant.arm.tip_position(x[0])
    policy.reset(x[0], np.zeros(2))
    failures = 0
    diverged = False
    for k in tqdm(range(n), desc=label, unit="step", disable=not progress, leave=False):
        u_k, info = policy.step(x[k], k)
        u[k] = u_k
        step_us[k] = info["step_us"]
        failures += int(info["failed"])
        x_next = plant.step(x[k], u_k)
        if not np.all(np.isfinite(x_next)) or np.max(np.abs(x_next)) > 1e6:
            diverged = True
            break
        x[k + 1] = x_next
        tip[k + 1] = plant.arm.tip_position(x_next)
    return ClosedLoopResult(
        t=np.arange(n + 1) * plant.dt,
        x=x,
        u=u,
        tip=tip,
        reference=reference[: n + 1],
        step_us=step_us,
        failures=failures,
        diverged=diverged,
    )
