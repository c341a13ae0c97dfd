"""The offline gate: a model learned from logged runs is used only if it predicts held-out logs better than nominal.

The validation gate of ``lbmpc.validation_gate`` runs LB-MPC and nominal MPC in closed loop on the plant; logged
runs of a user's robot come without the plant, so that gate cannot run. What logged data can check is the
prediction the MPC relies on: ``fit_logged`` holds out the last ``holdout`` part of every run (the fit sees only the
first part) and ``offline_gate`` judges every fitted candidate on it:

- from ``starts`` start samples k spread evenly over the held-out parts (each with the p samples of history that
  the longest window p needs, x_{k-p} .. x_k, inside the held-out part), the model's prediction (its arm plus its
  residual, as the MPC's horizon runs it: ``lbmpc.ResidualPredictor``) and the nominal arm are each rolled out open
  loop over the MPC's horizon, H samples, from the logged state x_k under the logged inputs u_k .. u_{k+H-1};
- the horizon tip error of a start is the mean over j = 1 .. H of |tip(x^_{k+j}) - tip(x_{k+j})| [m], the
  distance between the predicted and the logged tip, both through one fixed map, the nominal arm's ``tip_position``
  (a model with other kinematics is judged on its predicted states);
- a candidate passes if its mean horizon tip error over the starts is below (1 - margin) x the nominal arm's; the
  passing candidate with the lowest error is chosen (a tie: the first); if none passes, "nominal" is, with a
  ``lbmpc.validation_gate.GateWarning`` naming each refused candidate and its error against nominal's.

A residual model (``lbmpc.Lstm``, ``lbmpc.linear_residual.LinearResidual``) predicts from windows of feature rows
[x_j, dx_j, u_j] (``lbmpc.FeatureLayout``), dx_j = x_j - f_arm(x_{j-1}, u_{j-1}): the rows up to sample k hold the
logged states and their residuals, the later ones the predicted state and residual and the logged input, as in the
controller's horizon (paper eq. 17-18). So every kind is judged, the LSTM's window memory included.

This is a weaker check than the closed-loop gate: it judges the open-loop prediction over one horizon on the motions
of the logs, not the tracking. A model can predict these motions better and still track worse (the MPC also uses
its Jacobians and its reference motion, and drives the arm where the logs never went), so check a model fitted on
logs on the robot before relying on it. It is the check available without the plant, and it does refuse a model
whose prediction, the thing the MPC optimizes through, is worse than the nominal arm's.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from lbmpc._core import FeatureLayout, FlexibleArm
from lbmpc.validation_gate import NOMINAL, GateWarning

__all__ = ["HOLDOUT", "OfflineGateDecision", "fit_logged", "horizon_tip_errors", "offline_gate", "split_runs"]

HOLDOUT = 0.2  # the last fifth of every run is held out from the fit
STARTS = 200  # start samples of the open-loop predictions


@dataclass(frozen=True)
class OfflineGateDecision:
    """What the offline gate decided. ``chosen``: a candidate's name or "nominal"; ``error``: candidate name -> mean
    horizon tip error [m] (inf for a prediction that diverged); ``nominal_error``: the nominal arm's; ``passed``:
    candidate name -> whether it passed; ``reason``: the decision in words; ``margin``, ``horizon`` [samples],
    ``starts``: the number of start samples."""

    chosen: str
    error: Mapping[str, float]
    nominal_error: float
    passed: Mapping[str, bool]
    reason: str
    margin: float
    horizon: int
    starts: int

    def as_dict(self) -> dict:
        """JSON-able (inf as None); "gate": "offline" tells it from the closed-loop gate's record."""

        def number(v: float) -> float | None:
            return float(v) if np.isfinite(v) else None

        return {
            "gate": "offline",
            "chosen": self.chosen,
            "reason": self.reason,
            "margin": self.margin,
            "horizon": self.horizon,
            "starts": self.starts,
            "mean_horizon_tip_error": {**{n: number(v) for n, v in self.error.items()}, NOMINAL: self.nominal_error},
            "passed": dict(self.passed),
        }


def _check_trajectories(name: str, trajectories) -> list[tuple[np.ndarray, np.ndarray]]:
    if isinstance(trajectories, np.ndarray) or not isinstance(trajectories, Sequence) or not trajectories:
        raise ValueError(f"{name}: expected a non-empty list of (x (n+1, nx), u (n, nu)) pairs")
    checked = []
    for i, pair in enumerate(trajectories):
        x, u = (np.asarray(a, dtype=float) for a in pair)
        if x.ndim != 2 or u.ndim != 2 or len(u) < 1 or len(x) != len(u) + 1:
            raise ValueError(f"{name}[{i}]: expected x (n+1, nx) and u (n, nu) with n >= 1, got {x.shape}, {u.shape}")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
            raise ValueError(f"{name}[{i}]: expected finite values")
        checked.append((x, u))
    return checked


def split_runs(trajectories, holdout: float = HOLDOUT) -> tuple[list, list]:
    """(fit part, held-out part) of every run (x (n+1, nx), u (n, nu)): the first m = n - round(holdout n)
    transitions (x_0 .. x_m, u_0 .. u_{m-1}) and the rest (x_m .. x_n, u_m .. u_{n-1}); both keep x_m, which the fit
    uses only as the target of its last transition. ValueError if a part would have no transition."""
    if not (np.isfinite(holdout) and 0.0 < holdout < 1.0):
        raise ValueError(f"holdout: expected a fraction in (0, 1), got {holdout!r}")
    fit, held_out = [], []
    for i, (x, u) in enumerate(_check_trajectories("trajectories", trajectories)):
        n = len(u)
        m = n - round(holdout * n)
        if m < 1 or m >= n:
            raise ValueError(f"trajectories[{i}]: {n} transitions are too few to hold out {holdout:g} of them")
        fit.append((x[: m + 1], u[:m]))
        held_out.append((x[m:], u[m:]))
    return fit, held_out


def _start_samples(held_out: list, history: int, horizon: int, starts: int) -> list[tuple[int, int]]:
    """(run, k) of up to ``starts`` start samples spread evenly over every run's admissible k (history <= k <=
    n - horizon), in order."""
    admissible = [(i, k) for i, (_, u) in enumerate(held_out) for k in range(history, len(u) - horizon + 1)]
    if not admissible:
        raise ValueError(
            f"held_out: no run has {history + horizon} transitions ({history} of history for a window, a horizon of "
            f"{horizon}): hold out more of the runs or log longer ones"
        )
    picks = np.unique(np.round(np.linspace(0, len(admissible) - 1, min(starts, len(admissible)))).astype(int))
    return [admissible[p] for p in picks]


def horizon_tip_errors(
    arm: FlexibleArm,
    residual,
    held_out,
    *,
    horizon: int,
    dt: float,
    substeps: int = 1,
    starts: int = STARTS,
    history: int = 1,
    tip_arm: FlexibleArm | None = None,
) -> np.ndarray:
    """Tip errors [m] (n_starts, horizon) of the open-loop prediction of ``arm`` plus ``residual`` (None, or a model
    with ``predict(window)``, ``window`` and ``feature_set``, e.g. an ``lbmpc.Lstm``) from the start samples of the
    held-out runs (module docstring): samples k with at least max(history, the residual's window) samples before;
    ``tip_arm``: the arm whose ``tip_position`` maps states to tips (default ``arm``). A prediction that leaves the
    finite numbers gives inf from there on."""
    held_out = _check_trajectories("held_out", held_out)
    if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
        raise ValueError(f"horizon: expected an integer >= 1 [samples], got {horizon!r}")
    tip_arm = arm if tip_arm is None else tip_arm
    window = 1 if residual is None else int(residual.window)
    if isinstance(history, bool) or not isinstance(history, int) or history < 1:
        raise ValueError(f"history: expected an integer >= 1 [samples], got {history!r}")
    picks = _start_samples(held_out, max(history, window), horizon, starts)
    nx, nu = held_out[0][0].shape[1], held_out[0][1].shape[1]
    layout = None if residual is None else FeatureLayout.of(residual.feature_set, nx, nu)
    # Measured residuals dx_j of every held-out run: row j - 1 holds dx_j (j = 1 .. n).
    measured = [x[1:] - arm.step_batch(x[:-1], u, dt, substeps) for x, u in held_out] if residual is not None else None
    errors = np.empty((len(picks), horizon))
    for s, (i, k) in enumerate(picks):
        x_log, u_log = held_out[i]
        rows = None
        if layout is not None:
            # rows of samples k - window + 1 .. k + horizon - 1: [x_j, dx_j, u_j]
            rows = np.zeros((window + horizon - 1, layout.width))
            j = np.arange(k - window + 1, k + 1)
            if layout.has_state:
                rows[:window, layout.x_column : layout.x_column + nx] = x_log[j]
            rows[:window, layout.dx_column : layout.dx_column + nx] = measured[i][j - 1]
            rows[:, layout.u_column : layout.u_column + nu] = u_log[k - window + 1 : k + horizon]
        x = x_log[k]
        for step in range(horizon):
            x = arm.step(x, u_log[k + step], dt, substeps)
            if rows is not None:
                dx = residual.predict(rows[step : step + window])
                x = x + dx
                if step + 1 < horizon:
                    last = window + step
                    rows[last, layout.dx_column : layout.dx_column + nx] = dx
                    if layout.has_state:
                        rows[last, layout.x_column : layout.x_column + nx] = x
            if not np.all(np.isfinite(x)):
                errors[s, step:] = np.inf
                break
            errors[s, step] = np.linalg.norm(tip_arm.tip_position(x) - tip_arm.tip_position(x_log[k + step + 1]))
    return errors


def offline_gate(
    candidates: Mapping[str, tuple[FlexibleArm, object]],
    nominal: FlexibleArm,
    held_out,
    *,
    horizon: int,
    dt: float,
    substeps: int = 1,
    margin: float = 0.02,
    starts: int = STARTS,
    progress: bool = False,
) -> OfflineGateDecision:
    """Decide whether a model learned from logs may be used (module docstring: the rule).

    Args:
        candidates: name -> (arm, residual): the prediction model of each learned model (residual None or a model
            with ``predict(window)``), e.g. ``{m.kind: (m.arm, m.residual) for m in models}``.
        nominal: the nominal arm (also the tip map of every state).
        held_out: the held-out runs, list of (x (n+1, nx), u (n, nu)) (``split_runs``), never used by the fit.
        horizon: the MPC's horizon [samples]; dt [s] and substeps: the models' sample and RK4 substeps.
        margin: in [0, 1); starts: >= 1, the number of start samples.
        progress: a tqdm bar over the models.
    Returns an ``OfflineGateDecision``; warns ``GateWarning`` when the nominal model is chosen. Raises ValueError
    for bad arguments.
    """
    if not isinstance(candidates, Mapping) or not candidates:
        raise ValueError(f"candidates: expected a non-empty mapping name -> (arm, residual), got {candidates!r}")
    for name, candidate in candidates.items():
        if not isinstance(name, str) or not name or name == NOMINAL:
            raise ValueError(f"candidates: expected names other than {NOMINAL!r} and '', got {name!r}")
        if not (isinstance(candidate, tuple) and len(candidate) == 2 and isinstance(candidate[0], FlexibleArm)):
            raise ValueError(f"candidates[{name!r}]: expected a pair (lbmpc.FlexibleArm, residual or None)")
    if not isinstance(nominal, FlexibleArm):
        raise ValueError(f"nominal: expected an lbmpc.FlexibleArm, got {type(nominal).__name__}")
    if not (np.isfinite(margin) and 0.0 <= margin < 1.0):
        raise ValueError(f"margin: expected a value in [0, 1), got {margin!r}")
    if isinstance(starts, bool) or not isinstance(starts, int) or starts < 1:
        raise ValueError(f"starts: expected an integer >= 1, got {starts!r}")
    # Every model is judged from the same start samples: those the longest window allows.
    history = max([1] + [int(r.window) for _, r in candidates.values() if r is not None])
    held_out = _check_trajectories("held_out", held_out)
    n_starts = len(_start_samples(held_out, history, horizon, starts))
    common = dict(horizon=horizon, dt=dt, substeps=substeps, starts=starts, history=history, tip_arm=nominal)

    def mean_error(arm, residual) -> float:
        return float(np.mean(horizon_tip_errors(arm, residual, held_out, **common)))

    with tqdm(total=len(candidates) + 1, desc="offline gate", unit="model", disable=not progress, leave=False) as bar:
        nominal_error = mean_error(nominal, None)
        bar.update()
        error = {}
        for name, (arm, residual) in candidates.items():
            error[name] = mean_error(arm, residual)
            bar.update()
    passed, why = {}, {}
    for name, value in error.items():
        passed[name] = bool(value < (1.0 - margin) * nominal_error)
        why[name] = (
            f"{name}: mean horizon tip error {1e3 * value:.3g} mm against the nominal arm's {1e3 * nominal_error:.3g} "
            f"mm (needed below {1e3 * (1.0 - margin) * nominal_error:.3g} mm)"
        )
    where = f"on {n_starts} starts of the held-out logs, {horizon}-sample open-loop predictions"
    winners = [name for name in error if passed[name]]
    if winners:
        chosen = min(winners, key=lambda name: error[name])  # min keeps the first of a tie
        reason = f"chosen {chosen} {where}: " + "; ".join(why.values())
    else:
        chosen = NOMINAL
        reason = f"refused {where}: " + "; ".join(why.values()) + ": the nominal model is used"
        warnings.warn(f"offline gate: {reason}", GateWarning, stacklevel=2)
    return OfflineGateDecision(chosen, error, nominal_error, passed, reason, float(margin), horizon, n_starts)


def fit_logged(config, trajectories, out_dir, progress: bool = True, *, data_files=None, holdout: float = HOLDOUT):
    """The [model] kind of ``config`` fitted to logged runs (list of (x (n+1, nx), u (n, 2))) and chosen by the
    offline gate: with [gate] enabled, fitted on the first 1 - holdout of every run (``split_runs``) and judged on
    the rest with the [mpc] horizon and [gate] margin (``offline_gate``); without, fitted on all of it and used.
    Writes out_dir as ``lbmpc.learned_model.learn_from_runs`` does, metrics["gate"] the decision (None: not run).
    Returns the ``LearnedModel`` (kind "nominal" when the gate refused the fit)."""
    from lbmpc._core import ArmParams
    from lbmpc.learned_model import learn_from_runs

    if not config.gate.enabled:
        return learn_from_runs(config, trajectories, out_dir, progress, data_files=data_files)
    fit, held_out = split_runs(trajectories, holdout)
    horizon = config.mpc_settings().horizon
    window = config.data.window if config.model.kind in ("lstm", "physics_lstm") else 1
    _start_samples(held_out, window, horizon, 1)  # enough held-out samples for the gate, before the fit's work
    nominal = FlexibleArm(ArmParams(n_modes=config.plant.n_modes))

    def choose(models):
        decision = offline_gate(
            {m.kind: (m.arm, m.residual) for m in models}, nominal, held_out, horizon=horizon,
            dt=config.data.dt, substeps=config.plant.substeps, margin=config.gate.margin, progress=progress,
        )  # fmt: skip
        return decision.chosen, {**decision.as_dict(), "holdout": holdout}

    return learn_from_runs(config, fit, out_dir, progress, data_files=data_files, choose=choose)
