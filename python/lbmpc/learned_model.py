"""What learning produces for LB-MPC: a prediction model (physics + learned residual), from the config's recipe.

``learn(config, level, seed, out_dir)`` builds the actual plant of (level, seed), collects its training data
([data] source: the paper's excitation or closed-loop runs on random training paths, with [data] rounds of
refits on the data of the latest model) and fits the [model] kind:

- "lstm": the residual LSTM (the paper's model; [data] feature_set, window; [model] hidden, layers; [training]);
- "linear": the linear residual on physics-shaped features (``lbmpc.linear_residual``, [model] ridge);
- "parametric": the nominal arm with its inertial and stiffness parameters fitted to the data
  (``lbmpc.identification``, [model] prior_std): the residual f(x, u; p_fit) - f(x, u; p_nom), used by the
  controller as its prediction model directly.

The result, a ``LearnedModel``, gives the LB-MPC of a path (``tracker``) and is written into out_dir with its
metrics (fit_metrics.json, with the config, seed and git revision) and the residual figure (fig5_residuals.png).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lbmpc._core import ArmParams, FlexibleArm
from lbmpc.config import Config

__all__ = ["LearnedModel", "learn"]


@dataclass
class LearnedModel:
    """``arm``: the physics of the prediction model (the nominal arm, or the arm with fitted parameters);
    ``residual``: None, an ``lbmpc.Lstm`` or an ``lbmpc.linear_residual.LinearResidual``; ``metrics``: JSON-able fit
    metrics; ``figure``: the residual figure."""

    kind: str
    arm: FlexibleArm
    residual: object | None
    metrics: dict = field(default_factory=dict)
    figure: Path | None = None

    def tracker(self, path: np.ndarray, settings, config: Config, nominal_motion=None):
        """The LB-MPC of ``path``: a ``PathTracker`` of this model, with the reference motion of [experiment]
        lbmpc_reference ("model": this model's own, with ``nominal_motion``'s inputs as the alternative start and
        ``nominal_motion`` as the fallback when the model's follows the path more than 10 mm (RMSE) worse;
        "nominal": ``nominal_motion``, computed if not given)."""
        from lbmpc.tracking import PathTracker

        if config.experiment.reference == "rigid":
            return PathTracker(self.arm, path, settings, residual=self.residual, reference="rigid")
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


def _fit(config: Config, trajectories: list, actual_params: ArmParams, out: Path, progress: bool) -> LearnedModel:
    from lbmpc._core import Lstm
    from lbmpc.identification import fit_parameters
    from lbmpc.learning import fit_lstm
    from lbmpc.linear_residual import fit_linear_residual

    nominal_params = ArmParams(n_modes=config.plant.n_modes)
    nominal = FlexibleArm(nominal_params)
    dt, substeps, kind = config.data.dt, config.plant.substeps, config.model.kind
    if kind == "lstm":
        fitted = fit_lstm(config, trajectories, actual_params, out, progress)
        return LearnedModel(
            kind,
            nominal,
            Lstm.load(str(fitted.model_path), precision=config.model.precision),
            fitted.metrics,
            fitted.figure_path,
        )
    if kind == "linear":
        residual = fit_linear_residual(trajectories, nominal, dt, ridge=config.model.ridge, substeps=substeps)
        np.savez(out / "linear_residual.npz", weights=residual.weights, mean=residual.mean, scale=residual.scale)
        model = LearnedModel(kind, nominal, residual)
    else:
        fit = fit_parameters(nominal_params, trajectories, dt, substeps=substeps, prior_std=config.model.prior_std)
        true_ratios = {n: float(np.log(getattr(actual_params, n) / getattr(nominal_params, n))) for n in fit.log_ratios}
        model = LearnedModel(kind, FlexibleArm(fit.params), None)
        model.metrics = {
            "log_ratios": fit.log_ratios,
            "actual_log_ratios": true_ratios,  # for the record only: never used by the fit
            "rms_before": fit.rms_before,
            "rms_after": fit.rms_after,
            "iterations": fit.iterations,
            "fit_seconds": fit.seconds,
        }
        (out / "parameters.json").write_text(json.dumps({n: getattr(fit.params, n) for n in fit.log_ratios}) + "\n")
    model.metrics.update(_one_step_metrics(model, trajectories, nominal, FlexibleArm(actual_params), config))
    model.figure = _residual_figure(model, trajectories[-1], nominal, FlexibleArm(actual_params), config, out)
    return model


def _predicted_residual(model: LearnedModel, x: np.ndarray, u: np.ndarray, nominal: FlexibleArm, dt, substeps):
    """The model's one-step residual dx_{k+1} at the measured (x_k, u_k) (not for the LSTM, which needs windows)."""
    if model.kind == "linear":
        return model.residual.predict_state_input(x, u)
    return np.array(
        [model.arm.step(a, b, dt, substeps) - nominal.step(a, b, dt, substeps) for a, b in zip(x, u, strict=True)]
    )


def _one_step_metrics(model, trajectories, nominal, actual, config: Config) -> dict:
    from lbmpc.learning import residual_metrics

    if model.kind == "lstm":
        return {}  # fit_lstm reports its own test metrics
    dt, substeps = config.data.dt, config.plant.substeps
    x = np.vstack([t[0][:-1] for t in trajectories])
    u = np.vstack([t[1] for t in trajectories])
    noise_free = np.array(
        [actual.step(a, b, dt, substeps) - nominal.step(a, b, dt, substeps) for a, b in zip(x, u, strict=True)]
    )
    predicted = _predicted_residual(model, x, u, nominal, dt, substeps)
    return {"n_transitions": len(x), "in_sample_vs_noise_free_residual": residual_metrics(noise_free, predicted)}


def _residual_figure(model, trajectory, nominal, actual, config: Config, out: Path) -> Path | None:
    from lbmpc.learning import residuals, state_layout
    from lbmpc.plots import plot_residual_fit

    if model.kind == "lstm":
        return model.figure
    dt, substeps = config.data.dt, config.plant.substeps
    x, u = trajectory
    start = round(0.8 * len(u))
    measured = residuals(nominal, x[start:], u[start:], dt, substeps)
    noise_free = measured - residuals(actual, x[start:], u[start:], dt, substeps)
    predicted = _predicted_residual(model, x[start:-1], u[start:], nominal, dt, substeps)
    return plot_residual_fit(
        (np.arange(start, len(u)) + 1) * dt, measured, predicted, state_layout(config.plant.n_modes),
        out / "fig5_residuals.png", title=f"{model.kind} residual, last 20 % of the last data trajectory",
        noise_free=noise_free,
    )  # fmt: skip


def learn(config: Config, level: float, seed: int, out_dir, progress: bool = True) -> LearnedModel:
    """The learned model of the actual plant of (level, seed) by the recipe of `config` (module docstring)."""
    from lbmpc.data_sources import closed_loop_data, paper_data
    from lbmpc.experiments import git_revision

    start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    config = config.with_values({"plant": {"uncertainty": level}, "training": {"seed": seed}})
    actual_params = ArmParams(n_modes=config.plant.n_modes).perturbed(level, seed)
    if config.data.source == "paper":
        trajectories = paper_data(config, actual_params, seed, progress)
    else:
        trajectories = closed_loop_data(config, actual_params, seed, 0, None, progress)
    model = _fit(config, trajectories, actual_params, out, progress)
    history = [dict(round=0, transitions=sum(len(u) for _, u in trajectories))]
    for round_index in range(1, config.data.rounds + 1):
        trajectories = trajectories + closed_loop_data(config, actual_params, seed, round_index, model, progress)
        model = _fit(config, trajectories, actual_params, out, progress)
        history.append(dict(round=round_index, transitions=sum(len(u) for _, u in trajectories)))
    np.savez_compressed(out / "training_data.npz", **{f"x{i}": x for i, (x, _) in enumerate(trajectories)},
                        **{f"u{i}": u for i, (_, u) in enumerate(trajectories)})  # fmt: skip
    model.metrics.update(
        kind=model.kind, source=config.data.source, rounds=history, level=level, seed=seed,
        config=config.as_dict(), git_revision=git_revision(), wall_time_s=time.perf_counter() - start,
    )  # fmt: skip
    (out / "fit_metrics.json").write_text(json.dumps(model.metrics, indent=2, default=float) + "\n")
    return model
