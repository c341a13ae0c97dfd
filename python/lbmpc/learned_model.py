"""What learning produces for LB-MPC: a prediction model (physics + learned residual), from the config's recipe.

``learn(config, level, seed, out_dir)`` builds the actual plant of (level, seed) (the perturbed arm with the
unmodeled effects of [plant] family), collects its training data ([data] source: the paper's excitation or
closed-loop runs on random training paths, with [data] rounds of refits on the data of the latest model) and fits
the [model] kind:

- "lstm": the residual LSTM (the paper's model; [data] feature_set, window; [model] hidden, layers; [training]);
- "linear": the linear residual on physics-shaped features (``lbmpc.linear_residual``, [model] ridge);
- "parametric": the nominal arm with its inertial and stiffness parameters fitted to the data
  (``lbmpc.identification``, [model] prior_std): the residual f(x, u; p_fit) - f(x, u; p_nom), used by the
  controller as its prediction model directly;
- "physics": the same with the joint friction (viscous and Coulomb) and, with [model] gravity, the in-plane gravity
  fitted too ([model] friction_prior_std, gravity_prior_std);
- "hybrid": "physics" plus the linear residual of the fitted arm's remaining one-step error ([model] ridge);
- "physics_lstm": "physics" plus the residual LSTM (as "lstm") of the fitted arm's remaining one-step error: the
  LSTM's window can see effects with memory (actuator lag, input delay, backlash) that a one-row model cannot
  (its test metrics are against the fitted arm's residual; its nominal_fingerprint is the fitted arm's).

Then, with [gate] enabled, the validation gate (``lbmpc.validation_gate``) runs LB-MPC of the fitted model (for
"hybrid" and "physics_lstm": of it and of its physics alone, the better one wins) against nominal MPC on [gate]
paths random validation paths of their own seed (GATE_SEED_OFFSET + seed, never the evaluation or the training
paths) on the actual plant: a model that is not better is not used; the returned model is then the nominal arm
(kind "nominal") and a ``GateWarning`` says so. ``metrics["gate"]`` records the decision.

The result, a ``LearnedModel``, gives the LB-MPC of a path (``tracker``) and is written into out_dir with its
metrics (fit_metrics.json, with the config, seed and git revision) and the residual figure (fig5_residuals.png).
The one-step metrics against the noise-free residual use the plant's exact model: its arm with its memoryless
effects (friction, gravity); for a plant with effects with memory (lag, delay, backlash) they are left out, and
fit_metrics.json says so.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lbmpc._core import ArmParams, FlexibleArm
from lbmpc.config import Config

__all__ = ["GATE_SEED_OFFSET", "LearnedModel", "learn", "learn_from_runs"]

# Validation paths of the gate: random paths of seed GATE_SEED_OFFSET + seed, the noise of path i: that seed * 1000 + i
# (distinct from the data's and the experiments' validation seeds, lbmpc.data_sources).
GATE_SEED_OFFSET = 50_000


@dataclass
class LearnedModel:
    """``kind``: [model] kind, or "nominal" when the gate refused the fitted model; ``arm``: the physics of the
    prediction model (the nominal arm, or the arm with fitted parameters); ``residual``: None, an ``lbmpc.Lstm`` or
    an ``lbmpc.linear_residual.LinearResidual``; ``metrics``: JSON-able fit metrics; ``figure``: the residual
    figure."""

    kind: str
    arm: FlexibleArm
    residual: object | None
    metrics: dict = field(default_factory=dict)
    figure: Path | None = None

    def tracker(self, path: np.ndarray, settings, config: Config, nominal_motion=None):
        """The LB-MPC of ``path``: a ``PathTracker`` of this model, with the reference motion of [experiment]
        lbmpc_reference ("model": this model's own, with ``nominal_motion``'s inputs as the alternative start and
        ``nominal_motion`` as the fallback when the model's follows the path more than 10 mm (RMSE) worse;
        "nominal": ``nominal_motion``, computed if not given). Kind "nominal" is nominal MPC itself: it tracks
        ``nominal_motion`` when given."""
        from lbmpc.tracking import PathTracker

        if config.experiment.reference == "rigid":
            return PathTracker(self.arm, path, settings, residual=self.residual, reference="rigid")
        if self.kind == "nominal" and nominal_motion is not None:
            return PathTracker(self.arm, path, settings, motion=nominal_motion)
        if config.experiment.lbmpc_reference == "nominal":
            if nominal_motion is None:
                nominal = FlexibleArm(ArmParams(n_modes=config.plant.n_modes))
                nominal_motion = PathTracker(nominal, path, settings).motion
            return PathTracker(self.arm, path, settings, residual=self.residual, motion=nominal_motion)
        if nominal_motion is None:
            return PathTracker(self.arm, path, settings, residual=self.residual)
        return PathTracker(
            self.arm, path, settings, residual=self.residual, alternative_start=nominal_motion.inputs,
            fallback_motion=nominal_motion,
        )  # fmt: skip


def _physics_names(config: Config) -> tuple[str, ...]:
    from lbmpc.identification import FITTED_PARAMETERS, FRICTION_PARAMETERS, GRAVITY_PARAMETERS

    return FITTED_PARAMETERS + FRICTION_PARAMETERS + (GRAVITY_PARAMETERS if config.model.gravity else ())


def _fit(
    config: Config,
    trajectories: list,
    actual_params: ArmParams | None,
    truth: ArmParams | None,
    out: Path,
    progress: bool,
) -> list[LearnedModel]:
    """The models of [model] kind fitted to ``trajectories``, the gate's candidates, best guess first ("hybrid",
    "physics_lstm": it and its physics alone). ``actual_params``: the plant's arm, for the record (None: unknown);
    ``truth``: the plant's exact one-step model for the noise-free metrics (None: none)."""
    from lbmpc._core import Lstm
    from lbmpc.identification import fit_parameters
    from lbmpc.learning import fit_lstm
    from lbmpc.linear_residual import fit_linear_residual

    nominal_params = ArmParams(n_modes=config.plant.n_modes)
    nominal = FlexibleArm(nominal_params)
    dt, substeps, kind, m = config.data.dt, config.plant.substeps, config.model.kind, config.model
    if kind == "lstm":
        fitted = fit_lstm(config, trajectories, truth, out, progress)
        return [
            LearnedModel(
                kind, nominal, Lstm.load(str(fitted.model_path), precision=m.precision), fitted.metrics,
                fitted.figure_path,
            )
        ]  # fmt: skip
    if kind == "linear":
        residual = fit_linear_residual(trajectories, nominal, dt, ridge=m.ridge, substeps=substeps)
        np.savez(out / "linear_residual.npz", weights=residual.weights, mean=residual.mean, scale=residual.scale)
        models = [LearnedModel(kind, nominal, residual)]
    else:
        names = None if kind == "parametric" else _physics_names(config)
        extra = {} if names is None else {"names": names}
        fit = fit_parameters(
            nominal_params, trajectories, dt, substeps=substeps, prior_std=m.prior_std,
            friction_prior_std=m.friction_prior_std, gravity_prior_std=m.gravity_prior_std, **extra,
        )  # fmt: skip
        metrics = {
            "log_ratios": fit.log_ratios,
            "values": fit.values,
            "rms_before": fit.rms_before,
            "rms_after": fit.rms_after,
            "iterations": fit.iterations,
            "fit_seconds": fit.seconds,
        }
        if actual_params is not None:  # for the record only: never used by the fit
            metrics["actual_log_ratios"] = {
                n: float(np.log(getattr(actual_params, n) / getattr(nominal_params, n))) for n in fit.log_ratios
            }
        if truth is not None:
            metrics["actual_values"] = {n: float(getattr(truth, n)) for n in fit.values}
        (out / "parameters.json").write_text(json.dumps(fit.values) + "\n")
        physics = FlexibleArm(fit.params)
        models = [LearnedModel("parametric" if kind == "parametric" else "physics", physics, None, dict(metrics))]
        if kind == "hybrid":
            residual = fit_linear_residual(trajectories, physics, dt, ridge=m.ridge, substeps=substeps)
            np.savez(out / "linear_residual.npz", weights=residual.weights, mean=residual.mean, scale=residual.scale)
            models.insert(0, LearnedModel("hybrid", physics, residual, dict(metrics)))
        if kind == "physics_lstm":
            fitted = fit_lstm(config, trajectories, truth, out, progress, base_params=fit.params)
            lstm = Lstm.load(str(fitted.model_path), precision=m.precision)
            lstm_metrics = {k: v for k, v in fitted.metrics.items() if k not in ("config", "seed", "wall_time_s")}
            models.insert(0, LearnedModel(kind, physics, lstm, {**metrics, **lstm_metrics}, fitted.figure_path))
    for model in models:
        model.metrics.update(_one_step_metrics(model, trajectories, nominal, truth, config))
    models[0].figure = _residual_figure(models[0], trajectories[-1], nominal, truth, config, out)
    for model in models[1:]:
        model.figure = models[0].figure
    return models


def _predicted_residual(model: LearnedModel, x: np.ndarray, u: np.ndarray, nominal: FlexibleArm, dt, substeps):
    """The model's one-step residual dx_{k+1} at the measured (x_k, u_k) (not for the LSTM, which needs windows)."""
    from lbmpc.identification import one_step_predictions

    if model.kind == "linear":
        return model.residual.predict_state_input(x, u)
    predicted = one_step_predictions(model.arm, x, u, dt, substeps) - one_step_predictions(nominal, x, u, dt, substeps)
    if model.kind == "hybrid":
        predicted = predicted + model.residual.predict_state_input(x, u)
    return predicted


def _one_step_metrics(model, trajectories, nominal, truth, config: Config) -> dict:
    from lbmpc.identification import one_step_predictions
    from lbmpc.learning import residual_metrics

    if model.kind in ("lstm", "physics_lstm"):
        return {}  # fit_lstm reports its own test metrics
    dt, substeps = config.data.dt, config.plant.substeps
    x = np.vstack([t[0][:-1] for t in trajectories])
    u = np.vstack([t[1] for t in trajectories])
    metrics = {"n_transitions": len(x)}
    if truth is None:
        metrics["in_sample_vs_noise_free_residual"] = None
        return metrics
    actual = FlexibleArm(truth)
    noise_free = one_step_predictions(actual, x, u, dt, substeps) - one_step_predictions(nominal, x, u, dt, substeps)
    predicted = _predicted_residual(model, x, u, nominal, dt, substeps)
    metrics["in_sample_vs_noise_free_residual"] = residual_metrics(noise_free, predicted)
    return metrics


def _residual_figure(model, trajectory, nominal, truth, config: Config, out: Path) -> Path | None:
    from lbmpc.learning import residuals, state_layout
    from lbmpc.plots import plot_residual_fit

    if model.kind in ("lstm", "physics_lstm"):
        return model.figure
    dt, substeps = config.data.dt, config.plant.substeps
    x, u = trajectory
    start = round(0.8 * len(u))
    measured = residuals(nominal, x[start:], u[start:], dt, substeps)
    noise_free = None
    if truth is not None:
        noise_free = measured - residuals(FlexibleArm(truth), x[start:], u[start:], dt, substeps)
    predicted = _predicted_residual(model, x[start:-1], u[start:], nominal, dt, substeps)
    return plot_residual_fit(
        (np.arange(start, len(u)) + 1) * dt, measured, predicted, state_layout(config.plant.n_modes),
        out / "fig5_residuals.png", title=f"{model.kind} residual, last 20 % of the last data trajectory",
        noise_free=noise_free,
    )  # fmt: skip


def _exact_model(actual_params: ArmParams, effects) -> tuple[ArmParams | None, str]:
    """The plant's exact one-step model for the noise-free metrics, and what it is in words."""
    if effects is None:
        return actual_params, "the actual arm (no unmodeled effects)"
    if effects.has_memory:
        return None, "left out: the plant's effects have memory (actuator lag, input delay or backlash)"
    return effects.arm_params(actual_params), "the actual arm with its memoryless effects (friction, gravity)"


def _gate(config: Config, models: list[LearnedModel], actual_params, effects, seed: int, progress: bool):
    """The gate's decision between the fitted ``models`` and nominal MPC (module docstring)."""
    from lbmpc.data_sources import actual_plant, random_paths
    from lbmpc.validation_gate import gate

    g = config.gate
    nominal = FlexibleArm(ArmParams(n_modes=config.plant.n_modes))
    settings = config.mpc_settings()
    path_seed = GATE_SEED_OFFSET + seed
    paths = random_paths(config, nominal, g.paths, path_seed)

    def make_tracker(model):
        return lambda path, motion: model.tracker(path, settings, config, nominal_motion=motion)

    candidates = {model.kind: make_tracker(model) for model in models}
    return gate(
        candidates, nominal, paths, lambda i: actual_plant(config, actual_params, effects, path_seed * 1000 + i),
        settings, run_time=g.run_time, margin=g.margin, max_ratio=g.max_ratio,
        reference="model" if config.experiment.reference == "feasible" else "rigid", progress=progress,
    )  # fmt: skip


def learn(config: Config, level: float, seed: int, out_dir, progress: bool = True) -> LearnedModel:
    """The learned model of the actual plant of (level, seed) by the recipe of `config` (module docstring), or the
    nominal model when the validation gate refuses it."""
    from lbmpc.data_sources import closed_loop_data, paper_data, plant_effects
    from lbmpc.experiments import git_revision

    start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    config = config.with_values({"plant": {"uncertainty": level}, "training": {"seed": seed}})
    actual_params = ArmParams(n_modes=config.plant.n_modes).perturbed(level, seed)
    effects = plant_effects(config, level, seed)
    truth, truth_note = _exact_model(actual_params, effects)
    if config.data.source == "paper":
        trajectories = paper_data(config, actual_params, seed, progress, effects=effects)
    else:
        trajectories = closed_loop_data(config, actual_params, seed, 0, None, progress, effects=effects)
    models = _fit(config, trajectories, actual_params, truth, out, progress)
    history = [dict(round=0, transitions=sum(len(u) for _, u in trajectories))]
    for round_index in range(1, config.data.rounds + 1):
        trajectories = trajectories + closed_loop_data(
            config, actual_params, seed, round_index, models[0], progress, effects=effects
        )
        models = _fit(config, trajectories, actual_params, truth, out, progress)
        history.append(dict(round=round_index, transitions=sum(len(u) for _, u in trajectories)))
    np.savez_compressed(out / "training_data.npz", **{f"x{i}": x for i, (x, _) in enumerate(trajectories)},
                        **{f"u{i}": u for i, (_, u) in enumerate(trajectories)})  # fmt: skip
    model = models[0]
    if config.gate.enabled:
        decision = _gate(config, models, actual_params, effects, seed, progress)
        chosen = {m.kind: m for m in models}.get(decision.chosen)
        if chosen is None:
            nominal = FlexibleArm(ArmParams(n_modes=config.plant.n_modes))
            chosen = LearnedModel("nominal", nominal, None, dict(models[0].metrics), models[0].figure)
        model = chosen
        model.metrics["gate"] = decision.as_dict()
    model.metrics.update(
        kind=model.kind, fitted_kind=config.model.kind, source=config.data.source, rounds=history, level=level,
        seed=seed, plant_family=config.plant.family, noise_free_reference=truth_note, config=config.as_dict(),
        git_revision=git_revision(), wall_time_s=time.perf_counter() - start,
    )  # fmt: skip
    (out / "fit_metrics.json").write_text(json.dumps(model.metrics, indent=2, default=float) + "\n")
    return model


def learn_from_runs(
    config: Config,
    trajectories: list,
    out_dir,
    progress: bool = True,
    *,
    data_files: list | None = None,
    choose=None,
) -> LearnedModel:
    """The [model] kind of ``config`` fitted to measured ``trajectories`` (list of (x (n+1, nx), u (n, 2)), e.g.
    logged runs of a plant whose model is unknown, ``lbmpc.logs``), written into out_dir as ``learn`` writes it.

    There is no plant: no noise-free metrics (fit_metrics.json says so), no closed-loop gate, [data] rounds must be
    0. ``choose``: None (the fitted model is used) or ``choose(models) -> (name, record)``, the decision between the
    fitted candidates (best guess first, as ``learn``'s gate gets them) and the nominal model: ``name`` is a
    candidate's kind or "nominal", ``record`` a JSON-able dict stored as metrics["gate"] (e.g.
    ``lbmpc.offline_gate``). ``data_files``: the files the data came from, for the record.
    """
    from lbmpc.experiments import git_revision

    start = time.perf_counter()
    if config.data.rounds:
        raise ValueError(
            f"[data] rounds = {config.data.rounds}: later rounds collect closed-loop data on the plant, which measured "
            "trajectories do not give: expected rounds = 0"
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    models = _fit(config, trajectories, None, None, out, progress)
    model, record = models[0], None
    if choose is not None:
        name, record = choose(models)
        model = {m.kind: m for m in models}.get(name)
        if model is None:
            nominal = FlexibleArm(ArmParams(n_modes=config.plant.n_modes))
            model = LearnedModel("nominal", nominal, None, dict(models[0].metrics), models[0].figure)
    model.metrics.update(
        gate=record, kind=model.kind, fitted_kind=config.model.kind, source="logs",
        data={"source": "logs", "files": [str(f) for f in data_files or []]},
        rounds=[dict(round=0, transitions=sum(len(u) for _, u in trajectories))], seed=config.training.seed,
        noise_free_reference="left out: the plant's model is unknown", config=config.as_dict(),
        git_revision=git_revision(), wall_time_s=time.perf_counter() - start,
    )  # fmt: skip
    (out / "fit_metrics.json").write_text(json.dumps(model.metrics, indent=2, default=float) + "\n")
    return model
