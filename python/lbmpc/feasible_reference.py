"""A dynamically consistent reference for the MPC: a motion of its prediction model whose tip follows a tip path.

The tip reference alone does not say how the flexible link must bend along the way, and a rigid inverse kinematics
(modes at rest) is not a motion of the arm: the first flexible mode of the paper's arm has a period of 11 s, far
beyond any real-time horizon. ``feasible_reference`` solves, once and offline, the whole-trajectory problem

    minimize  sum_{k=1..N} |tip(x_k) - r_k|^2_Q + sum_{k=0..N-1} |u_k - u_{k-1}|^2_R + |v(x_N)|^2_S
    subject to x_{k+1} = f_nom(x_k, u_k) + d_k,  |u_k| <= u_max,  |u_k - u_{k-1}| <= du_max,  x_0, u_{-1} given,

(v: the joint and modal rates, S a weight that brings the arm to rest at the end; d_k the learned residual along
the motion, or 0) with the C++ planner ``lbmpc.ReferenceMotionPlanner``: box-constrained iterative LQR (Gauss-Newton
with a Riccati backward pass, each stage's increment minimized over its box of the bounds, a line search on the
nonlinear cost). Knowing the whole path, it bends the link ahead of time, which a causal controller with a 0.2 s
preview cannot do. The MPC then tracks the tip with this (state, input) pair as its state and increment reference
(``Controller.step(x, ref, state_ref, input_ref)``). With a residual model the reference is a motion of the
LB-MPC's own prediction model (nominal + residual, the residual run autoregressively along the whole path), so the
feedforward anticipates the mismatch the model learned.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from lbmpc._core import ReferenceMotionPlanner, ReferenceMotionSettings
from lbmpc.reference import horizon_indices

__all__ = ["FeasibleReference", "ReferenceBoundWarning", "feasible_reference"]


class ReferenceBoundWarning(UserWarning):
    """The path needs more than the input bounds: the reference is the best motion within them, off the path."""


@dataclass
class FeasibleReference:
    """``states`` (n, nx): x_0 .. x_N; ``inputs`` (n, 2): u_0 .. u_{N-1} [N m] and the last input repeated (row k is
    the input applied at sample k); ``tip`` (n, 2) the tip of ``states`` [m]; ``residuals`` (N, nx): the residual
    model's d_k = x_{k+1} - f_nom(x_k, u_k) along the motion (zero without one); ``tip_rmse`` and ``max_tip_error``
    [m] against the tip reference over samples 1 .. N; ``iterations`` Gauss-Newton iterations; ``converged`` whether
    the relative cost decrease fell below the tolerance; ``bound_active_samples`` samples with an input or an
    increment at its bound; ``cost`` the optimized cost; ``model_passes`` evaluations of the residual model along the
    whole path; ``seconds`` the planner's wall time."""

    states: np.ndarray
    inputs: np.ndarray
    tip: np.ndarray
    residuals: np.ndarray
    tip_rmse: float
    max_tip_error: float
    iterations: int
    converged: bool
    bound_active_samples: int
    cost: float
    model_passes: int
    seconds: float

    def window(self, k: int, horizon: int) -> tuple[np.ndarray, np.ndarray]:
        """The (horizon, nx) states of samples k+1 .. k+horizon and the (horizon, 2) inputs of samples k ..
        k+horizon-1 for the controller step at sample k, the last sample repeated past the end."""
        n = len(self.states)
        return self.states[horizon_indices(n, k, horizon)], self.inputs[horizon_indices(n, k, horizon, offset=0)]


def feasible_reference(
    arm,
    tip_reference: np.ndarray,
    dt: float = 0.01,
    *,
    substeps: int = 1,
    x0: np.ndarray | None = None,
    u_prev: np.ndarray | None = None,
    tip_weight: float = 1e4,
    du_weight: float = 1e-2,
    rest_weight: float = 1e2,
    u_max: float | np.ndarray = 20.0,
    du_max: float | np.ndarray = 1.0,
    max_iterations: int = 50,
    tolerance: float = 1e-9,
    residual=None,
    initial_inputs: np.ndarray | None = None,
    allow_fingerprint_mismatch: bool = False,
) -> FeasibleReference:
    """Motion (x_k, u_k) of the prediction model (the nominal ``arm``, an ``lbmpc.FlexibleArm``, plus ``residual``:
    None, an ``lbmpc.Lstm``, or a Python residual model as accepted by ``lbmpc.Controller``) whose tip follows
    ``tip_reference`` (n, 2) [m] (row k: the target at t = k dt; row 0 is the start), from the state ``x0``
    (default: rest at zero) with the previous input ``u_prev`` (default zero), within ``|u| <= u_max`` and
    ``|du| <= du_max`` (per joint: a number or two values). Weights as in the module docstring (Q = tip_weight I
    [1/m^2], R = du_weight I [1/(N m)^2], S = rest_weight I on the rates at the end). Started from the closed loop
    of the rigid-reference MPC run on the prediction model, or from ``initial_inputs`` (n - 1 or n, 2) [N m] (a warm
    start, e.g. the inputs of an earlier reference; projected onto the bounds).

    If the path needs more than the bounds, the result is the best motion within them and a
    ``ReferenceBoundWarning`` names how far its tip is from the path. Raises ValueError for bad arguments (or a
    residual model that does not fit ``arm``), TypeError for a ``residual`` of the wrong kind.
    """
    ref = np.asarray(tip_reference, dtype=float)
    if ref.ndim != 2 or ref.shape[1] != 2 or len(ref) < 2:
        raise ValueError(f"tip_reference: expected shape (n, 2) with n >= 2, got {ref.shape}")
    if not np.all(np.isfinite(ref)):
        raise ValueError("tip_reference: contains NaN or inf")
    settings = ReferenceMotionSettings(
        dt=dt,
        substeps=substeps,
        tip_weight=tip_weight,
        du_weight=du_weight,
        rest_weight=rest_weight,
        u_max=u_max,
        du_max=du_max,
        max_iterations=max_iterations,
        tolerance=tolerance,
        allow_fingerprint_mismatch=allow_fingerprint_mismatch,
    )
    planner = ReferenceMotionPlanner(nominal=arm, settings=settings, samples=len(ref), residual=residual)
    x0 = np.zeros(arm.nx) if x0 is None else x0
    u_prev = np.zeros(2) if u_prev is None else u_prev
    motion = planner.solve(ref, x0, u_prev, initial_inputs)
    result = FeasibleReference(
        states=np.array(motion.states),
        inputs=np.array(motion.inputs),
        tip=np.array(motion.tip),
        residuals=np.array(motion.residuals),
        tip_rmse=motion.tip_rmse,
        max_tip_error=motion.max_tip_error,
        iterations=motion.iterations,
        converged=motion.converged,
        bound_active_samples=motion.bound_active_samples,
        cost=motion.cost,
        model_passes=motion.model_passes,
        seconds=motion.seconds,
    )
    if result.bound_active_samples > 0:
        du = np.diff(np.vstack([np.asarray(u_prev, dtype=float), result.inputs]), axis=0)
        warnings.warn(
            f"tip_reference: the path needs more than the bounds |u| <= {settings.u_max} N m, |du| <= "
            f"{settings.du_max} N m per sample (reached: |u| up to {np.abs(result.inputs).max(axis=0)}, |du| up to "
            f"{np.abs(du).max(axis=0)}, at {result.bound_active_samples} samples); the motion within them has its "
            f"tip up to {1e3 * result.max_tip_error:.3g} mm from the path (RMSE {1e3 * result.tip_rmse:.3g} mm)",
            ReferenceBoundWarning,
            stacklevel=2,
        )
    return result
