"""The physics-structured residual model: the nominal arm with its inertial and stiffness parameters fitted to data.

The mismatch between the nominal model and a plant whose parameters differ is exactly the residual

    dx_{k+1} = f(x_k, u_k; p) - f(x_k, u_k; p_nom),

so a model of it needs only the parameters p. ``fit_parameters`` finds them by Levenberg-Marquardt on the one-step
prediction error of measured transitions, in log-ratios theta_i = log(p_i / p_nom,i) with a Gaussian prior
theta_i ~ N(0, prior_std^2). Some parameters enter the arm's equations only in combinations (I_h + I_j; J_L1 +
M_j L1^2 with the payload and beam masses): the data fix the combinations and the prior fixes the split, which no
motion can tell apart (docs/model.md, "Mass matrix"). The fitted model is a ``lbmpc.FlexibleArm``: the controller
uses it as its prediction model (the same as the nominal model plus this residual, at no extra cost), and
``feasible_reference`` of it is the reference motion of the learned model.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from lbmpc._core import ArmParams, FlexibleArm
from lbmpc.arguments import check_positive

__all__ = ["FITTED_PARAMETERS", "ParameterFit", "fit_parameters", "one_step_predictions"]

# The parameters that ArmParams.perturbed scales and that enter the dynamics (m_L1 does not: J_L1 already holds it).
FITTED_PARAMETERS = ("J_L1", "I_h", "rhoA", "EI", "M_j", "I_j", "m_L2")


@dataclass(frozen=True)
class ParameterFit:
    """``params``: the fitted ArmParams; ``log_ratios``: log(p / p_nominal) per fitted name; ``rms_before``
    (= 1) / ``rms_after``: RMS of the one-step error with the nominal and the fitted parameters, each component in
    units of its RMS with the nominal parameters; ``iterations``; ``seconds``: wall time."""

    params: ArmParams
    log_ratios: dict[str, float]
    rms_before: float
    rms_after: float
    iterations: int
    seconds: float


def _with_log_ratios(nominal: ArmParams, names: tuple[str, ...], theta: np.ndarray) -> ArmParams:
    params = nominal.perturbed(0.0, 0)  # a copy
    for name, value in zip(names, theta, strict=True):
        setattr(params, name, getattr(nominal, name) * float(np.exp(value)))
    return params


def one_step_predictions(arm: FlexibleArm, x: np.ndarray, u: np.ndarray, dt: float, substeps: int = 1) -> np.ndarray:
    """f(x_k, u_k) of ``arm`` for every row of x (n, nx) and u (n, 2): (n, nx)."""
    return np.array([arm.step(xk, uk, dt, substeps) for xk, uk in zip(x, u, strict=True)])


def _transitions(trajectories) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stack (x (n+1, nx), u (n, 2)) pairs into x_k, u_k, x_{k+1}."""
    xs, us, nexts = [], [], []
    for i, (x, u) in enumerate(trajectories):
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        if x.ndim != 2 or u.ndim != 2 or u.shape[1] != 2 or x.shape[0] != u.shape[0] + 1 or u.shape[0] < 1:
            raise ValueError(f"trajectories[{i}]: expected x (n+1, nx) and u (n, 2), got {x.shape} and {u.shape}")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
            raise ValueError(f"trajectories[{i}]: expected finite values")
        xs.append(x[:-1])
        us.append(u)
        nexts.append(x[1:])
    if not xs:
        raise ValueError("trajectories: expected at least one (x, u) pair")
    return np.vstack(xs), np.vstack(us), np.vstack(nexts)


def fit_parameters(
    nominal: ArmParams,
    trajectories,
    dt: float,
    *,
    substeps: int = 1,
    names: tuple[str, ...] = FITTED_PARAMETERS,
    prior_std: float = 0.5,
    max_iterations: int = 30,
    tolerance: float = 1e-7,
    stride: int = 1,
) -> ParameterFit:
    """Fit the parameters ``names`` of ``nominal`` to measured transitions.

    Args:
        nominal: the nominal parameters (the prior's mean; the other fields are kept).
        trajectories: iterable of (x (n+1, nx), u (n, 2)): measured states and the inputs the controller commanded.
        dt: sampling time [s]; substeps: RK4 substeps per sample.
        prior_std: standard deviation of the prior on each log-ratio (0.5: a factor 1.65 at one sigma).
        stride: use every stride-th transition (the fit's cost is linear in the transitions).
        tolerance: stop when no log-ratio changes by more than this in an iteration.
    The one-step errors of each state component are weighted by the inverse of their RMS at the current fit (its
    noise scale), re-estimated at every iteration. Raises ValueError for bad arguments.
    """
    start = time.perf_counter()
    check_positive("dt", dt)
    check_positive("prior_std", prior_std)
    unknown = [n for n in names if n not in FITTED_PARAMETERS]
    if unknown or not names:
        raise ValueError(f"names: expected a non-empty subset of {FITTED_PARAMETERS}, got {names!r}")
    if isinstance(stride, bool) or not isinstance(stride, int) or stride < 1:
        raise ValueError(f"stride: expected an integer >= 1, got {stride!r}")
    x, u, x_next = _transitions(trajectories)
    x, u, x_next = x[::stride], u[::stride], x_next[::stride]
    names = tuple(names)

    def errors(theta: np.ndarray) -> np.ndarray:
        arm = FlexibleArm(_with_log_ratios(nominal, names, theta))
        return x_next - one_step_predictions(arm, x, u, dt, substeps)

    def noise_weights(e: np.ndarray, floor: np.ndarray) -> np.ndarray:
        return 1.0 / np.maximum(np.sqrt(np.mean(e**2, axis=0)), floor)

    theta = np.zeros(len(names))
    e = errors(theta)
    nominal_rms = np.sqrt(np.mean(e**2, axis=0))
    floor = np.maximum(1e-9 * nominal_rms, 1e-300)
    rms_before = 1.0
    damping = 1e-3
    iterations = 0
    for iteration in range(1, max_iterations + 1):
        iterations = iteration
        # The noise scale of every component is re-estimated from the current errors (the likelihood of Gaussian
        # errors with unknown variance), so the prior only decides what the data cannot.
        weight = noise_weights(e, floor)

        def cost_of(e_: np.ndarray, theta_: np.ndarray, weight: np.ndarray = weight) -> float:
            return float(np.sum((e_ * weight) ** 2) + np.sum(theta_**2) / prior_std**2)

        cost = cost_of(e, theta)
        r = (e * weight).ravel()
        jacobian = np.empty((r.size, len(names)))
        for i in range(len(names)):
            step = np.zeros(len(names))
            step[i] = 1e-6
            jacobian[:, i] = ((errors(theta - step) - errors(theta + step)) * weight).ravel() / 2e-6
        hessian = jacobian.T @ jacobian + np.eye(len(names)) / prior_std**2
        gradient = jacobian.T @ r - theta / prior_std**2
        improved = False
        for _ in range(10):
            delta = np.linalg.solve(hessian + damping * np.diag(np.diag(hessian)), gradient)
            trial = theta + delta
            e_trial = errors(trial)
            trial_cost = cost_of(e_trial, trial)
            if trial_cost < cost:
                improved = True
                break
            damping *= 10.0
        if not improved:
            break
        step_size = float(np.max(np.abs(delta)))
        theta, e = trial, e_trial
        damping = max(damping / 10.0, 1e-9)
        if step_size < tolerance:
            break
    rms_after = float(np.sqrt(np.mean((e / nominal_rms) ** 2)))
    params = _with_log_ratios(nominal, names, theta)
    return ParameterFit(
        params=params,
        log_ratios={n: float(t) for n, t in zip(names, theta, strict=True)},
        rms_before=rms_before,
        rms_after=rms_after,
        iterations=iterations,
        seconds=time.perf_counter() - start,
    )
