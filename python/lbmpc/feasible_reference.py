"""A dynamically consistent reference for the MPC: a trajectory of the nominal model whose tip follows a tip path.

The tip reference alone does not say how the flexible link must bend along the way, and a rigid inverse kinematics
(modes at rest) is not a motion of the arm: the first flexible mode of the paper's arm has a period of 11 s, far
beyond any real-time horizon. ``feasible_reference`` solves, once and offline, the whole-trajectory problem

    minimize  sum_{k=1..N} |tip(x_k) - r_k|^2_Q + sum_{k=0..N-1} |u_k - u_{k-1}|^2_R + |v(x_N)|^2_S
    subject to x_{k+1} = f_nom(x_k, u_k),  x_0, u_{-1} given,

(v: the joint and modal rates, S a weight that brings the arm to rest at the end) by Gauss-Newton iterations with
a Riccati backward pass and a line search on the nonlinear cost (iterative LQR). Knowing the whole path, it bends
the link ahead of time, which a causal controller with a 0.2 s preview cannot do. The MPC then tracks the tip with
this (state, input) pair as its state and increment reference (``Controller.step(x, ref, state_ref, input_ref)``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lbmpc._core import Controller, MpcSettings
from lbmpc.arguments import check_positive
from lbmpc.reference import horizon_indices, horizon_window

__all__ = ["FeasibleReference", "feasible_reference"]


@dataclass
class FeasibleReference:
    """``states`` (n, nx): x_0 .. x_N; ``inputs`` (n, 2): u_0 .. u_{N-1} [N m] and the last input repeated (row k is
    the input applied at sample k); ``tip`` (n, 2) the tip of ``states`` [m]; ``tip_rmse`` [m] against the tip
    reference over samples 1 .. N; ``iterations`` Gauss-Newton iterations; ``converged`` whether the relative cost
    decrease fell below the tolerance."""

    states: np.ndarray
    inputs: np.ndarray
    tip: np.ndarray
    tip_rmse: float
    iterations: int
    converged: bool

    def window(self, k: int, horizon: int) -> tuple[np.ndarray, np.ndarray]:
        """The (horizon, nx) states of samples k+1 .. k+horizon and the (horizon, 2) inputs of samples k ..
        k+horizon-1 for the controller step at sample k, the last sample repeated past the end."""
        n = len(self.states)
        return self.states[horizon_indices(n, k, horizon)], self.inputs[horizon_indices(n, k, horizon, offset=0)]


def _initial_inputs(arm, ref, dt, substeps, x0, u_prev, u_max, du_max) -> np.ndarray:
    # The Gauss-Newton iterations start from the closed loop of the real-time MPC with the rigid reference (on the
    # nominal model): a motion near the path, so that the first linearization is already a good model. Linearized
    # about the rest state instead, the tip cannot move radially at the stretched start and the first steps fail.
    settings = MpcSettings(dt=dt, substeps=substeps, u_max=u_max, du_max=du_max)
    controller = Controller(nominal=arm, settings=settings)
    controller.reset(x0, u_prev)
    N = len(ref) - 1
    inputs = np.empty((N, 2))
    x = x0.copy()
    for k in range(N):
        inputs[k] = controller.step(x, horizon_window(ref, k, settings.horizon))
        x = arm.step(x, inputs[k], dt, substeps)
    return inputs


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
) -> FeasibleReference:
    """Trajectory (x_k, u_k) of the nominal model ``arm`` (``lbmpc.FlexibleArm``) whose tip follows
    ``tip_reference`` (n, 2) [m] (row k: the target at t = k dt; row 0 is the start), from the state ``x0`` (default:
    rest at zero) with the previous input ``u_prev`` (default zero). Weights as in the module docstring (Q =
    tip_weight I [1/m^2], R = du_weight I [1/(N m)^2], S = rest_weight I on the rates at the end). Raises ValueError
    for bad arguments, or if the trajectory needs an input beyond ``u_max`` or an increment beyond ``du_max`` (then
    the path is too fast for the arm; no controller could follow it within the bounds).
    """
    ref = np.asarray(tip_reference, dtype=float)
    if ref.ndim != 2 or ref.shape[1] != 2 or len(ref) < 2:
        raise ValueError(f"tip_reference: expected shape (n, 2) with n >= 2, got {ref.shape}")
    if not np.all(np.isfinite(ref)):
        raise ValueError("tip_reference: contains NaN or inf")
    check_positive("dt", dt)
    check_positive("tip_weight", tip_weight)
    check_positive("du_weight", du_weight)
    check_positive("rest_weight", rest_weight, allow_zero=True)
    if substeps < 1:
        raise ValueError(f"substeps: expected >= 1, got {substeps}")
    if max_iterations < 1:
        raise ValueError(f"max_iterations: expected >= 1, got {max_iterations}")
    nx, nq, nu = arm.nx, arm.nq, 2
    x0 = np.zeros(nx) if x0 is None else np.asarray(x0, dtype=float)
    u_prev = np.zeros(nu) if u_prev is None else np.asarray(u_prev, dtype=float)
    if x0.shape != (nx,) or not np.all(np.isfinite(x0)):
        raise ValueError(f"x0: expected {nx} finite values, got shape {x0.shape}")
    if u_prev.shape != (nu,) or not np.all(np.isfinite(u_prev)):
        raise ValueError(f"u_prev: expected 2 finite values, got shape {u_prev.shape}")
    u_max = np.broadcast_to(np.asarray(u_max, dtype=float), (nu,))
    du_max = np.broadcast_to(np.asarray(du_max, dtype=float), (nu,))

    N = len(ref) - 1
    ns = nx + nu  # augmented state s = [x, u_{k-1}], control w = du
    Q = tip_weight * np.eye(2)
    R = du_weight * np.eye(nu)
    rates = np.zeros(nx)
    rates[nq:] = rest_weight

    def rollout(du: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u = u_prev + np.cumsum(du, axis=0)
        x = np.empty((N + 1, nx))
        x[0] = x0
        for k in range(N):
            x[k + 1] = arm.step(x[k], u[k], dt, substeps)
        return x, u

    def total_cost(x: np.ndarray, du: np.ndarray) -> float:
        tips = np.array([arm.tip_position(xk) for xk in x[1:]])
        return float(tip_weight * np.sum((tips - ref[1:]) ** 2) + du_weight * np.sum(du**2) + rates @ x[N] ** 2)

    du = np.diff(np.vstack([u_prev, _initial_inputs(arm, ref, dt, substeps, x0, u_prev, u_max, du_max)]), axis=0)
    x, u = rollout(du)
    cost = total_cost(x, du)
    converged = False
    iterations = 0
    A_s = np.eye(ns)
    B_s = np.zeros((ns, nu))
    B_s[nx:] = np.eye(nu)
    gains = np.empty((N, nu, ns))
    feedforward = np.empty((N, nu))
    for iteration in range(1, max_iterations + 1):
        iterations = iteration
        # Backward pass (Gauss-Newton): V is the quadratic cost-to-go in the deviation of s_{k+1}.
        Vxx = np.zeros((ns, ns))
        Vx = np.zeros(ns)
        Vxx[:nx, :nx] = np.diag(rates)
        Vx[:nx] = rates * x[N]
        for k in range(N - 1, -1, -1):
            C = arm.tip_jacobian(x[k + 1])
            e = arm.tip_position(x[k + 1]) - ref[k + 1]
            Vxx[:nx, :nx] += C.T @ Q @ C
            Vx[:nx] += C.T @ (Q @ e)
            A, B = arm.linearize(x[k], u[k], dt, substeps)
            A_s[:nx, :nx] = A
            A_s[:nx, nx:] = B
            B_s[:nx] = B
            VA = Vxx @ A_s
            VB = Vxx @ B_s
            Qww = R + B_s.T @ VB
            Qsw = A_s.T @ VB
            Qw = R @ du[k] + B_s.T @ Vx
            Qs = A_s.T @ Vx
            Qss = A_s.T @ VA
            K = -np.linalg.solve(Qww, Qsw.T)
            d = -np.linalg.solve(Qww, Qw)
            gains[k] = K
            feedforward[k] = d
            Vx = Qs + Qsw @ d
            Vxx = Qss + Qsw @ K
            Vxx = 0.5 * (Vxx + Vxx.T)
        # Forward pass with a backtracking line search on the nonlinear cost.
        accepted = False
        for alpha in (1.0, 0.5, 0.25, 0.125, 0.0625, 0.03125):
            s = np.concatenate([x0, u_prev])
            new_du = np.empty_like(du)
            new_x = np.empty_like(x)
            new_x[0] = x0
            finite = True
            for k in range(N):
                ds = s - np.concatenate([x[k], u[k - 1] if k > 0 else u_prev])
                new_du[k] = du[k] + alpha * feedforward[k] + gains[k] @ ds
                uk = s[nx:] + new_du[k]
                if not (np.all(np.isfinite(uk)) and np.all(np.abs(s) < 1e6)):
                    finite = False
                    break
                new_x[k + 1] = arm.step(s[:nx], uk, dt, substeps)
                s = np.concatenate([new_x[k + 1], uk])
            if not finite:
                continue
            new_cost = total_cost(new_x, new_du)
            if new_cost < cost:
                accepted = True
                break
        if not accepted:
            converged = True  # no descent left along the Gauss-Newton direction
            break
        decrease = (cost - new_cost) / max(cost, 1e-300)
        du, x, u, cost = new_du, new_x, u_prev + np.cumsum(new_du, axis=0), new_cost
        if decrease < tolerance:
            converged = True
            break

    tips = np.array([arm.tip_position(xk) for xk in x])
    over_u = np.max(np.abs(u), axis=0) - u_max
    over_du = np.max(np.abs(du), axis=0) - du_max
    if np.any(over_u > 0.0) or np.any(over_du > 0.0):
        raise ValueError(
            f"tip_reference: following it needs |u| up to {np.max(np.abs(u), axis=0)} N m (u_max {u_max}) and |du| up"
            f" to {np.max(np.abs(du), axis=0)} N m per sample (du_max {du_max}): the path is too fast for the arm"
        )
    inputs = np.vstack([u, u[-1:]])
    rmse = float(np.sqrt(np.mean(np.sum((tips[1:] - ref[1:]) ** 2, axis=1))))
    return FeasibleReference(
        states=x, inputs=inputs, tip=tips, tip_rmse=rmse, iterations=iterations, converged=converged
    )
