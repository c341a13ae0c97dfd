"""Where the training data come from: the paper's excitation, or closed-loop runs where the task is.

``paper_data``: the paper's open-loop cosine excitation u_k = -A cos(omega k dt) on the actual plant ([data]
duration, amplitude, omega), one trajectory. ``closed_loop_data``: the MPC tracking random training paths
(``lbmpc.training_paths``, never within [experiment]-independent 3 cm of the evaluation circle and figure eight,
checked) on the actual plant with torque noise; in the first round the nominal MPC with the nominal reference
motion, in later rounds the LB-MPC of the model learned so far (DAgger-style: data from the states the learned
controller visits). Every draw is seeded from the run's seed and the round.
"""

from __future__ import annotations

import numpy as np

from lbmpc.config import Config

__all__ = [
    "DATA_SEED_OFFSET",
    "actual_plant",
    "closed_loop_data",
    "evaluation_paths",
    "paper_data",
    "plant_effects",
    "random_paths",
]

# Seeds of the closed-loop data: training paths of round r: DATA_SEED_OFFSET + 100 seed + r; the noise of path i:
# that seed * 1000 + i. Validation paths: VALIDATION_SEED_OFFSET + seed. Far from the evaluation noise seeds.
DATA_SEED_OFFSET = 10_000
VALIDATION_SEED_OFFSET = 30_000


def plant_effects(config: Config, level: float, seed: int):
    """The unmodeled effects of the actual plant of (level, seed) for [plant] family (None for "parametric" and
    whenever the effects are all zero, as at level 0: then the plant is exactly the parametric one)."""
    from lbmpc.plant_effects import PlantEffects, draw_effects

    effects = draw_effects(config.plant.family, level, seed)
    return None if effects == PlantEffects() else effects


def actual_plant(config: Config, actual_params, effects, noise_seed: int, noise_variance: float | None = None):
    """A fresh actual plant (zero hidden states): ``actual_params`` (the perturbed arm) with ``effects`` (None: none;
    simulated with [plant] effect_substeps) and torque noise of ``noise_variance`` (default [plant] noise_variance)
    from ``noise_seed``."""
    from lbmpc.plant import ActualPlant

    p = config.plant
    variance = p.noise_variance if noise_variance is None else noise_variance
    if effects is None:
        return ActualPlant(actual_params, dt=config.data.dt, noise_variance=variance, seed=noise_seed,
                           substeps=p.substeps)  # fmt: skip
    return ActualPlant(actual_params, effects=effects, dt=config.data.dt, noise_variance=variance, seed=noise_seed,
                       substeps=max(p.substeps, p.effect_substeps))  # fmt: skip


def evaluation_paths(config: Config, L1: float, L2: float) -> dict[str, np.ndarray]:
    """The default circle and the held-out figure eight of [experiment]."""
    from lbmpc.reference import circle_reference, lemniscate_reference

    e, dt = config.experiment, config.data.dt
    return {
        "default": circle_reference(e.duration, dt, e.circle_radius, L1, L2),
        "heldout": lemniscate_reference(e.duration, dt, e.lemniscate_depth, e.lemniscate_width, L1, L2),
    }


def random_paths(config: Config, arm, count: int, seed: int) -> list[np.ndarray]:
    """``count`` random paths for ``arm`` from ``seed``, never near the evaluation paths (asserted)."""
    from lbmpc.training_paths import TrainingPathSettings, check_not_evaluation, training_paths

    evaluation = evaluation_paths(config, arm.params.L1, arm.params.L2)
    settings = TrainingPathSettings()
    paths = training_paths(count, seed, arm, config.data.dt, settings=settings, exclude=evaluation)
    check_not_evaluation(paths, evaluation, settings.min_distance)
    return paths


def paper_data(
    config: Config, actual_params, seed: int, progress: bool = False, effects=None
) -> list[tuple[np.ndarray, np.ndarray]]:
    """One trajectory (x (n+1, nx), u (n, 2)) of the paper's excitation on the actual plant (``actual_params`` with
    ``effects``; noise seed = seed)."""
    from lbmpc.plant import paper_excitation, simulate

    d = config.data
    plant = actual_plant(config, actual_params, effects, seed)
    sim = simulate(plant, np.zeros(plant.nx), paper_excitation(round(d.duration / d.dt), d.dt, d.amplitude, d.omega),
                   progress=progress)  # fmt: skip
    return [(sim.x, sim.u)]


def closed_loop_data(
    config: Config, actual_params, seed: int, round_index: int, model=None, progress: bool = False, effects=None
) -> list[tuple[np.ndarray, np.ndarray]]:
    """[data] training_paths closed-loop trajectories (x (n+1, nx), u (n, 2)) on the actual plant: with ``model``
    None the nominal MPC and the nominal reference motion, else the LB-MPC of ``model`` (an
    ``lbmpc.learned_model.LearnedModel``) with the reference of [experiment] lbmpc_reference."""
    from tqdm import tqdm

    from lbmpc import ArmParams, FlexibleArm
    from lbmpc.closed_loop import TrackerPolicy, run_closed_loop
    from lbmpc.tracking import PathTracker

    nominal = FlexibleArm(ArmParams(n_modes=config.plant.n_modes))
    settings = config.mpc_settings()
    path_seed = DATA_SEED_OFFSET + 100 * seed + round_index
    paths = random_paths(config, nominal, config.data.training_paths, path_seed)
    trajectories = []
    label = f"data round {round_index} seed {seed}"
    for i, path in enumerate(tqdm(paths, desc=label, unit="path", disable=not progress, leave=False)):
        if model is None:
            tracker = PathTracker(nominal, path, settings, reference=_reference_kind(config))
        else:
            tracker = model.tracker(path, settings, config)
        plant = actual_plant(config, actual_params, effects, path_seed * 1000 + i)
        run = run_closed_loop(TrackerPolicy(tracker), plant, path)
        if run.diverged:
            continue  # a run that left the finite range has no usable transitions after it; keep the others
        trajectories.append((run.x, run.u))
    if not trajectories:
        raise ValueError(f"closed_loop_data: every run of {label} diverged")
    return trajectories


def _reference_kind(config: Config) -> str:
    return "model" if config.experiment.reference == "feasible" else "rigid"
