"""The physics-structured residual model: the nominal arm with its physical parameters fitted to data.

The mismatch between the nominal model and a plant whose parameters differ is exactly the residual

    dx_{k+1} = f(x_k, u_k; p) - f(x_k, u_k; p_nom),

so a model of it needs only the parameters p. ``fit_parameters`` finds them by Levenberg-Marquardt on the one-step
prediction error of measured transitions, each group of parameters in coordinates theta of its own with a Gaussian
prior on theta:

- ``FITTED_PARAMETERS`` (inertias and stiffness): log-ratios theta = log(p / p_nom), theta ~ N(0, prior_std^2).
  Some of them enter the arm's equations only in combinations (I_h + I_j; J_L1 + M_j L1^2 with the payload and
  beam masses): the data fix the combinations and the prior fixes the split, which no motion can tell apart
  (docs/model.md, "Mass matrix").
- ``FRICTION_PARAMETERS`` (viscous and Coulomb joint friction, which every robot model has; the nominal arm has
  none): p = FRICTION_SCALE softplus(theta) >= 0, theta ~ N(0, friction_prior_std^2), weak against the data (the
  default 10 allows several N m). The Stribeck terms are not fitted (they are left to a learned residual).
- ``GRAVITY_PARAMETERS`` (the in-plane gravity of a tilted base) [m/s^2]: additive, p = p_nom + theta,
  theta ~ N(0, gravity_prior_std^2).

The fitted model is a ``lbmpc.FlexibleArm``: the controller uses it as its prediction model (the same as the
nominal model plus this residual, at no extra cost), and ``feasible_reference`` of it is the reference motion of the
learned model.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from lbmpc._core import ArmParams, FlexibleArm
from lbmpc.arguments import check_positive

__all__ = [
    "FITTED_PARAMETERS",
    "FRICTION_PARAMETERS",
    "FRICTION_SCALE",
    "GRAVITY_PARAMETERS",
    "PHYSICS_PARAMETERS",
    "ParameterFit",
    "fit_parameters",
    "one_step_predictions",
]

# The parameters that ArmParams.perturbed scales and that enter the dynamics (m_L1 does not: J_L1 already holds it).
FITTED_PARAMETERS = ("J_L1", "I_h", "rhoA", "EI", "M_j", "I_j", "m_L2")
# Joint friction [N m s/rad] and [N m], >= 0 (not the Stribeck terms).
FRICTION_PARAMETERS = ("viscous_1", "viscous_2", "coulomb_1", "coulomb_2")
# In-plane gravity of the base frame [m/s^2].
GRAVITY_PARAMETERS = ("gravity_x", "gravity_y")
# Every parameter fit_parameters accepts: the arm's physics of kind "physics".
PHYSICS_PARAMETERS = FITTED_PARAMETERS + FRICTION_PARAMETERS + GRAVITY_PARAMETERS
# The friction coefficient per unit of softplus(theta) [N m s/rad or N m].
FRICTION_SCALE = 0.1


@dataclass(frozen=True)
class ParameterFit:
    """``params``: the fitted ArmParams; ``values``: the fitted value of every fitted name (units of ArmParams);
    ``log_ratios``: log(p / p_nominal) of the fitted names of ``FITTED_PARAMETERS``; ``rms_before`` (= 1) /
    ``rms_after``: RMS of the one-step error with the nominal and the fitted parameters, each component in units of
    its RMS with the nominal parameters; ``iterations``; ``seconds``: wall time."""

    params: ArmParams
    values: dict[str, float]
    log_ratios: dict[str, float]
    rms_before: float
    rms_after: float
    iterations: int
    seconds: float


def _softplus(t: float) -> float:
    return float(np.logaddexp(0.0, t))


def _inverse_softplus(p: float) -> float:
    return float(p + np.log(-np.expm1(-p))) if p < 30.0 else float(p)


def _value(nominal: ArmParams, name: str, theta: float) -> float:
    """The parameter ``name`` at coordinate ``theta`` (module docstring)."""
    if name in FRICTION_PARAMETERS:
        return FRICTION_SCALE * _softplus(theta)
    if name in GRAVITY_PARAMETERS:
        return getattr(nominal, name) + theta
    return getattr(nominal, name) * float(np.exp(theta))


def _start(nominal: ArmParams, name: str) -> float:
    """theta of the nominal value (friction: the prior's mean when the nominal arm has none)."""
    if name in FRICTION_PARAMETERS:
        p = getattr(nominal, name)
        return _inverse_softplus(p / FRICTION_SCALE) if p > 0.0 else 0.0
    return 0.0


def _with_values(nominal: ArmParams, names: tuple[str, ...], theta: np.ndarray) -> ArmParams:
    params = nominal.perturbed(0.0, 0)  # a copy
    for name, t in zip(names, theta, strict=True):
        setattr(params, name, _value(nominal, name, float(t)))
    return params


def one_step_predictions(arm: FlexibleArm, x: np.ndarray, u: np.ndarray, dt: float, substeps: int = 1) -> np.ndarray:
    """f(x_k, u_k) of ``arm`` for every row of x (n, nx) and u (n, 2): (n, nx)."""
    if hasattr(arm, "step_batch"):
        return np.asarray(arm.step_batch(np.asarray(x, dtype=float), np.asarray(u, dtype=float), dt, substeps))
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


def _check_names(nominal: ArmParams, names) -> tuple[str, ...]:
    names = tuple(names)
    unknown = [n for n in names if n not in PHYSICS_PARAMETERS]
    if unknown or not names or len(set(names)) != len(names):
        raise ValueError(f"names: expected distinct names out of {PHYSICS_PARAMETERS}, got {names!r}")
    missing = [n for n in names if not hasattr(nominal, n)]
    if missing:
        raise ValueError(f"names: this build's lbmpc.ArmParams has no field {', '.join(missing)}")
    return names


def fit_parameters(
    nominal: ArmParams,
    trajectories,
    dt: float,
    *,
    substeps: int = 1,
    names: tuple[str, ...] = FITTED_PARAMETERS,
    prior_std: float = 0.5,
    friction_prior_std: float = 10.0,
    gravity_prior_std: float = 9.81,
    max_iterations: int = 30,
    tolerance: float = 1e-7,
    stride: int = 1,
) -> ParameterFit:
    """Fit the parameters ``names`` of ``nominal`` to measured transitions.

    Args:
        nominal: the nominal parameters (the prior's mean; the other fields are kept).
        trajectories: iterable of (x (n+1, nx), u (n, 2)): measured states and the inputs the controller commanded.
        dt: sampling time [s]; substeps: RK4 substeps per sample.
        names: distinct names out of ``PHYSICS_PARAMETERS``, e.g. ``FITTED_PARAMETERS + FRICTION_PARAMETERS``.
        prior_std: standard deviation of the prior on each log-ratio (0.5: a factor 1.65 at one sigma).
        friction_prior_std: of the prior on each friction coordinate theta, p = FRICTION_SCALE softplus(theta).
        gravity_prior_std: of the prior on each in-plane gravity component [m/s^2].
        stride: use every stride-th transition (the fit's cost is linear in the transitions).
        tolerance: stop when no coordinate changes by more than this in an iteration.
    The one-step errors of each state component are weighted by the inverse of their RMS at the current fit (its
    noise scale), re-estimated at every iteration. Raises ValueError for bad arguments.
    """
    start = time.perf_counter()
    check_positive("dt", dt)
    check_positive("prior_std", prior_std)
    check_positive("friction_prior_std", friction_prior_std)
    check_positive("gravity_prior_std", gravity_prior_std)
    names = _check_names(nominal, names)
    if isinstance(stride, bool) or not isinstance(stride, int) or stride < 1:
        raise ValueError(f"stride: expected an integer >= 1, got {stride!r}")
    x, u, x_next = _transitions(trajectories)
    x, u, x_next = x[::stride], u[::stride], x_next[::stride]
    sigma = np.array([
        friction_prior_std if n in FRICTION_PARAMETERS else gravity_prior_std if n in GRAVITY_PARAMETERS else prior_std
        for n in names
    ])  # fmt: skip
    prior_mean = np.zeros(len(names))

    def errors(theta: np.ndarray) -> np.ndarray:
        arm = FlexibleArm(_with_values(nominal, names, theta))
        return x_next - one_step_predictions(arm, x, u, dt, substeps)

    def noise_weights(e: np.ndarray, floor: np.ndarray) -> np.ndarray:
        return 1.0 / np.maximum(np.sqrt(np.mean(e**2, axis=0)), floor)

    theta = np.array([_start(nominal, n) for n in names])
    nominal_rms = np.sqrt(
        np.mean((x_next - one_step_predictions(FlexibleArm(nominal), x, u, dt, substeps)) ** 2, axis=0)
    )
    e = errors(theta)
    floor = np.maximum(1e-9 * nominal_rms, 1e-300)
    damping = 1e-3
    iterations = 0
    for iteration in range(1, max_iterations + 1):
        iterations = iteration
        # The noise scale of every component is re-estimated from the current errors (the likelihood of Gaussian
        # errors with unknown variance), so the prior only decides what the data cannot.
        weight = noise_weights(e, floor)

        def cost_of(e_: np.ndarray, theta_: np.ndarray, weight: np.ndarray = weight) -> float:
            return float(np.sum((e_ * weight) ** 2) + np.sum(((theta_ - prior_mean) / sigma) ** 2))

        cost = cost_of(e, theta)
        r = (e * weight).ravel()
        jacobian = np.empty((r.size, len(names)))
        for i in range(len(names)):
            step = np.zeros(len(names))
            step[i] = 1e-6
            jacobian[:, i] = ((errors(theta - step) - errors(theta + step)) * weight).ravel() / 2e-6
        hessian = jacobian.T @ jacobian + np.diag(1.0 / sigma**2)
        gradient = jacobian.T @ r - (theta - prior_mean) / sigma**2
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
    params = _with_values(nominal, names, theta)
    return ParameterFit(
        params=params,
        values={n: float(getattr(params, n)) for n in names},
        log_ratios={n: float(t) for n, t in zip(names, theta, strict=True) if n in FITTED_PARAMETERS},
        rms_before=1.0,
        rms_after=rms_after,
        iterations=iterations,
        seconds=time.perf_counter() - start,
    )
