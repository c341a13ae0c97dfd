"""Track a tip path with the MPC: the one obvious way to use lbmpc on a task.

``PathTracker(arm, tip_path, settings, residual=model)`` computes, once, the reference motion of the controller's
own prediction model along the path (``feasible_reference`` of ``arm`` plus the learned residual: a motion the model
can follow within the input bounds, which bends the flexible link ahead of time), builds the ``Controller`` with
the same model, and then at every sample gives the controller its tip targets and that motion over the horizon:

    tracker = lbmpc.PathTracker(nominal, circle_reference(), lbmpc.MpcSettings(), residual=lstm)
    tracker.reset(x0)
    for k in range(tracker.steps):
        x = plant.step(x, tracker.step(x))

With a residual model the model's own motion can be much worse than the nominal arm's: a learned model run along
the whole path can drift where the planner cannot make its tip follow the path (a trained 2 x 64 "state" LSTM on the
default circle: 75 mm RMSE from the path, against 0.03 mm for the nominal arm). PathTracker then tracks the nominal
arm's motion instead and says so (``ReferenceFallbackWarning``, ``fallback_used``): see ``fallback_motion``.

``Controller.step(x, tip_targets)`` alone (no motion) uses the rigid inverse kinematics of the targets as state
reference, which is not a motion of this arm and tracks the default circle with about 56 mm RMSE even on the exact
plant; ``reference="rigid"`` keeps that behaviour for comparisons.
"""

from __future__ import annotations

import warnings

import numpy as np

from lbmpc._core import Controller, FlexibleArm, MpcSettings
from lbmpc.feasible_reference import FeasibleReference, feasible_reference
from lbmpc.reference import horizon_window

__all__ = ["FALLBACK_TOLERANCE", "REST_AFTER_PATH", "PathTracker", "ReferenceFallbackWarning"]

# Seconds of the path's last point added after its end for the reference motion, so that the motion's own end (brought
# to rest) does not shape the part a run uses, and the horizon past the last sample has targets.
REST_AFTER_PATH = 2.0

# PathTracker's default fallback_tolerance [m]: a reference motion more than 10 mm (RMSE) farther from the path than
# the nominal arm's is no use for tracking it; closer than that, the model's own motion can be right where the nominal
# arm's is not (a heavier plant that needs its input bounds: the linear residual's motion on the 40 % plant of seed 2
# is 1.1 mm from the circle, and LB-MPC tracks with 8.7 mm with it, 51 mm with the nominal arm's motion: the
# linear_closed_loop_model_ref ablation with a 1 mm tolerance, revision 754cb66).
FALLBACK_TOLERANCE = 1e-2


class ReferenceFallbackWarning(UserWarning):
    """The model's own reference motion follows the path worse than the fallback motion: the fallback is tracked."""


def _warn_fallback(own: FeasibleReference, fallback: FeasibleReference, tolerance: float) -> None:
    warnings.warn(
        f"residual: the reference motion of the prediction model (arm + residual) follows the path with a tip RMSE of "
        f"{1e3 * own.tip_rmse:.3g} mm (max {1e3 * own.max_tip_error:.3g} mm, planner converged: {own.converged}), "
        f"more than {1e3 * tolerance:.3g} mm above the fallback motion's {1e3 * fallback.tip_rmse:.3g} mm: tracking "
        "the fallback motion instead",
        ReferenceFallbackWarning,
        stacklevel=3,
    )


class PathTracker:
    """The MPC and its reference motion for one tip path.

    Args:
        arm: the prediction model's physics (``lbmpc.FlexibleArm``: the nominal model, or one with fitted parameters).
        tip_path: (n, 2) tip positions [m] at t = k dt, k = 0 .. n-1 (row 0: where the run starts).
        settings: ``lbmpc.MpcSettings`` (horizon, dt, bounds, weights); default ``MpcSettings()``.
        residual: None, an ``lbmpc.Lstm`` or a residual model written in Python (see ``lbmpc.Controller``).
        reference: "model" (the reference motion of arm + residual) or "rigid" (tip targets only).
        motion: a reference motion computed before (``FeasibleReference`` of the same path with its rest, e.g.
            ``other_tracker.motion``) to use instead of the model's own: to give several controllers one reference.
        x0, u_prev: the state (nx) and previous input (2) the motion starts from (default: rest, zero).
        alternative_start: inputs (n - 1 or n, 2) [N m] of another motion along the same path with its rest, e.g.
            the nominal arm's ``motion.inputs``. The reference motion is a local optimum of its start; when the one
            from the default start (the closed loop of the rigid-reference MPC) has inputs at their bounds, a
            second solve starts from these inputs and the lower cost wins. (The 40 % plant of seed 2 on the
            default circle: 54 mm from the path from the default start, 0.40 mm from the nominal arm's inputs.)
        fallback_motion: with a residual model (and reference "model", no ``motion``), the motion tracked instead
            of the model's own when the model's follows the path worse, its tip RMSE more than
            ``fallback_tolerance`` above the fallback's: "nominal" (default) the motion of ``arm`` alone, computed
            here (one more planner solve, about 1 s for the 20 s circle); a ``FeasibleReference`` of the same path
            with its rest (e.g. the ``motion`` of a nominal tracker); None: never. A ``ReferenceFallbackWarning``
            names both RMSEs when it is used, and ``fallback_used`` records it.
        fallback_tolerance: [m], >= 0 (default ``FALLBACK_TOLERANCE``, 10 mm).
    The tracker runs ``steps = n - 1`` samples; ``motion`` is the ``FeasibleReference`` tracked (None for "rigid"),
    whose ``max_tip_error`` says how closely it follows the path within the bounds.
    """

    def __init__(
        self,
        arm: FlexibleArm,
        tip_path: np.ndarray,
        settings: MpcSettings | None = None,
        *,
        residual=None,
        reference: str = "model",
        motion: FeasibleReference | None = None,
        x0: np.ndarray | None = None,
        u_prev: np.ndarray | None = None,
        alternative_start: np.ndarray | None = None,
        fallback_motion: FeasibleReference | str | None = "nominal",
        fallback_tolerance: float = FALLBACK_TOLERANCE,
    ) -> None:
        if not isinstance(arm, FlexibleArm):
            raise ValueError(f"arm: expected an lbmpc.FlexibleArm, got {type(arm).__name__}")
        path = np.asarray(tip_path, dtype=float)
        if path.ndim != 2 or path.shape[1] != 2 or len(path) < 2 or not np.all(np.isfinite(path)):
            raise ValueError(f"tip_path: expected a finite (n, 2) array with n >= 2, got shape {path.shape}")
        if reference not in ("model", "rigid"):
            raise ValueError(f"reference: expected 'model' or 'rigid', got {reference!r}")
        self.settings = settings if settings is not None else MpcSettings()
        self.arm = arm
        self.residual = residual
        self.x0 = np.zeros(arm.nx) if x0 is None else np.asarray(x0, dtype=float)
        self.u_prev = np.zeros(2) if u_prev is None else np.asarray(u_prev, dtype=float)
        rest = self.settings.horizon + round(REST_AFTER_PATH / self.settings.dt)
        self.targets = np.vstack([path, np.repeat(path[-1:], rest, axis=0)])
        self.steps = len(path) - 1
        self.motion: FeasibleReference | None = motion
        if motion is not None and (reference != "model" or len(motion.states) != len(self.targets)):
            raise ValueError(
                f"motion: expected a motion of {len(self.targets)} samples (the path and its rest) with reference "
                f"'model', got {len(motion.states)} samples with reference {reference!r}"
            )
        if not (
            fallback_motion is None
            or isinstance(fallback_motion, FeasibleReference)
            or (isinstance(fallback_motion, str) and fallback_motion == "nominal")
        ):
            shown = repr(fallback_motion) if isinstance(fallback_motion, str) else f"a {type(fallback_motion).__name__}"
            raise ValueError(f"fallback_motion: expected 'nominal', a FeasibleReference or None, got {shown}")
        if isinstance(fallback_motion, FeasibleReference) and len(fallback_motion.states) != len(self.targets):
            raise ValueError(
                f"fallback_motion: expected a motion of {len(self.targets)} samples (the path and its rest), got "
                f"{len(fallback_motion.states)}"
            )
        if not (np.isfinite(fallback_tolerance) and fallback_tolerance >= 0.0):
            raise ValueError(f"fallback_tolerance: expected a finite value >= 0 [m], got {fallback_tolerance}")
        self.fallback_used = False
        if reference == "model" and motion is None:
            self.motion, caught = self._reference_motion(alternative_start)
            if residual is not None and fallback_motion is not None:
                fallback, fallback_caught = (
                    self._solve(None, None) if isinstance(fallback_motion, str) else (fallback_motion, [])
                )
                if self.motion.tip_rmse > fallback.tip_rmse + fallback_tolerance:
                    _warn_fallback(self.motion, fallback, fallback_tolerance)
                    self.motion, caught, self.fallback_used = fallback, fallback_caught, True
            for w in caught:  # the warnings of the motion tracked only
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        self.controller = Controller(nominal=arm, settings=self.settings, residual=residual)
        self.k = 0

    def _solve(self, initial_inputs, residual):
        """The motion of arm (+ residual) along the targets from initial_inputs (None: the default start), and the
        warnings the solve gave (not yet shown)."""
        s = self.settings
        extra = {} if residual is None else {"residual": residual}
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            motion = feasible_reference(
                self.arm, self.targets, s.dt, substeps=s.substeps, x0=self.x0, u_prev=self.u_prev, u_max=s.u_max,
                du_max=s.du_max, initial_inputs=initial_inputs, **extra,
            )  # fmt: skip
        return motion, caught

    def _reference_motion(self, alternative_start: np.ndarray | None) -> tuple[FeasibleReference, list]:
        """The model's motion from the default start, or from alternative_start if that one binds and costs less,
        and the warnings of the motion returned."""
        motion, caught = self._solve(None, self.residual)
        if alternative_start is not None and motion.bound_active_samples > 0:
            other, other_caught = self._solve(np.asarray(alternative_start, dtype=float), self.residual)
            if other.cost < motion.cost:
                motion, caught = other, other_caught
        return motion, caught

    def reset(self, x0: np.ndarray | None = None, u_prev: np.ndarray | None = None) -> None:
        """Start a run at sample 0 from x0 (default: the motion's start) with the previous input u_prev."""
        self.controller.reset(self.x0 if x0 is None else x0, self.u_prev if u_prev is None else u_prev)
        self.k = 0

    def step(self, x: np.ndarray) -> np.ndarray:
        """The input (2,) [N m] at the current sample for the measured state x; advances the sample."""
        if self.k >= len(self.targets) - 1:
            raise ValueError(f"step: the path has {self.steps} steps (and its rest); {self.k} were taken")
        horizon = self.settings.horizon
        tips = horizon_window(self.targets, self.k, horizon)
        if self.motion is None:
            u = np.array(self.controller.step(x, tips))
        else:
            states, inputs = self.motion.window(self.k, horizon)
            u = np.array(self.controller.step(x, tips, states, inputs))
        self.k += 1
        return u

    @property
    def info(self) -> dict:
        """The controller's info of the last step (status, times, planned inputs, ...)."""
        return self.controller.info
