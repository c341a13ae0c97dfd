"""The plant-family suite of `lbmpc reproduce --plants`: an oracle per family, parallel runs, results per family."""

import json
from pathlib import Path

import numpy as np
import pytest

from lbmpc.cli import main as cli_main
from lbmpc.experiments import NO_ORACLE, load_config, oracle_model, reproduce, strip_timings

# A learned model from 10 s of data may need more than the bounds for its own motion, or be refused by the gate:
# the tests here are about the suite, not about the models.
pytestmark = [
    pytest.mark.filterwarnings("ignore::lbmpc.feasible_reference.ReferenceBoundWarning"),
    pytest.mark.filterwarnings("ignore::lbmpc.tracking.ReferenceFallbackWarning"),
    pytest.mark.filterwarnings("ignore::lbmpc.validation_gate.GateWarning"),
]
RECOMMENDED = str(Path(__file__).resolve().parents[2] / "configs" / "recommended.toml")


def tiny_config(**experiment):
    """The recommended recipe, small: 10 s of excitation, 0.5 s closed loops, a gate of one short path."""
    config = load_config(RECOMMENDED, quick=True, seeds=1)
    return config.with_values(
        {
            "data": {"duration": 10.0},
            "experiment": {"run_time": 0.5, **experiment},
            "gate": {"paths": 1, "run_time": 1.0},
        }
    )


def test_parallel_and_ray_runs_give_the_sequential_results(tmp_path):
    config = tiny_config()
    plants = ["parametric", "friction"]
    sequential = reproduce(config, tmp_path / "seq", progress=False, plants=plants, workers=1)
    parallel = reproduce(config, tmp_path / "par", progress=False, plants=plants, workers=2)
    assert strip_timings(sequential) == strip_timings(parallel)
    ray = pytest.importorskip("ray")  # an extra of the package; `make` installs it, so this runs in CI
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        on_ray = reproduce(config, tmp_path / "ray", progress=False, plants=plants, ray_address="local")
    finally:
        ray.shutdown()
    assert strip_timings(sequential) == strip_timings(on_ray)
    # The comparison can tell runs apart: the two families' plants give different runs.
    runs = {f: sequential["plants"][f]["levels"]["0.2"]["mpc"]["rmse"] for f in plants}
    assert runs["parametric"] != runs["friction"]


def test_results_hold_every_family_and_say_where_there_is_no_oracle(tmp_path):
    small = ["data.duration=10.0", "experiment.run_time=0.5", "gate.paths=1", "gate.run_time=1.0"]
    arguments = ["reproduce", "--config", RECOMMENDED, "--quick", "--quiet", "--workers", "1", "--out", str(tmp_path)]
    arguments += [word for item in small for word in ("--set", item)] + ["--plants", "friction", "backlash"]
    assert cli_main(arguments) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["plant_families"] == ["friction", "backlash"]
    friction, backlash = results["plants"]["friction"], results["plants"]["backlash"]
    assert friction["oracle"] == "exact"
    assert backlash["oracle"] == NO_ORACLE
    for key in ("levels", "heldout"):
        assert {"lbmpc", "mpc", "feedback", "oracle"} <= set(friction[key]["0.2"])
        assert "oracle" not in backlash[key]["0.2"]
        assert backlash[key]["0.2"]["gap_closed"]["mean"] is None
        assert len(backlash[key]["0.2"]["lbmpc"]["per_seed"]) == 1
    assert results["levels"] == friction["levels"]  # the top-level tables are the first family's
    for family in ("friction", "backlash"):
        decision = results["plants"][family]["gate"]["0.2"][0]
        assert decision["chosen"] in ("nominal", "physics")  # the recommended kind, or refused
    report = (tmp_path / "report.md").read_text()
    assert "| backlash | 0.2 | default trajectory | n/a (no exact oracle) |" in report
    assert (tmp_path / "plant_families.png").read_bytes()[:4] == b"\x89PNG"


def _closed_loop_rmse(arm_params, substeps, plant, path, settings):
    from lbmpc import FlexibleArm, PathTracker
    from lbmpc.closed_loop import TrackerPolicy, run_closed_loop

    settings.substeps = substeps
    arm = FlexibleArm(arm_params)
    tracker = PathTracker(arm, path, settings)
    hidden = plant.actuator_state if arm.nx > plant.nx else None  # the arm with its actuators: the plant's states
    return run_closed_loop(TrackerPolicy(tracker, hidden), plant, path, steps=600), tracker


@pytest.mark.parametrize("family", ["friction", "tilt", "actuator"])
def test_the_oracle_of_a_family_tracks_its_plant_five_times_better_than_nominal_mpc(family):
    """Without noise, on the circle's first 6 s: the oracle (the plant's exact model, effects included, and for the
    actuator family its actuators' states from the plant) against nominal MPC (the nominal arm); at level 0 (every
    effect zero) the oracle is nominal MPC, bit for bit."""
    from lbmpc import ArmParams, MpcSettings
    from lbmpc.data_sources import actual_plant, plant_effects
    from lbmpc.reference import circle_reference

    config = tiny_config().with_values({"plant": {"family": family}})
    path = circle_reference()[:900]
    rmse = {}
    for level in (0.2, 0.0):
        exact, substeps = oracle_model(config, level, 0)
        effects = plant_effects(config, level, 0)
        actual = ArmParams().perturbed(level, 0)
        runs = {}
        for name, (params, steps) in {"oracle": (exact, substeps), "mpc": (ArmParams(), 1)}.items():
            plant = actual_plant(config, actual, effects, noise_seed=0, noise_variance=0.0)
            runs[name], _ = _closed_loop_rmse(params, steps, plant, path, MpcSettings())
        rmse[level] = {name: run.metrics()["rmse"] for name, run in runs.items()}
        if level == 0.0:
            assert effects is None and substeps == 1
            np.testing.assert_array_equal(runs["oracle"].u, runs["mpc"].u)
    assert rmse[0.2]["oracle"] * 5.0 < rmse[0.2]["mpc"], rmse


def test_no_oracle_for_effects_with_memory():
    config = tiny_config().with_values({"plant": {"family": "backlash"}})
    assert oracle_model(config, 0.2, 0) == (None, NO_ORACLE)
    assert oracle_model(config, 0.0, 0)[0] is not None  # no effect at level 0: the parametric oracle


def test_an_unknown_family_is_refused_with_the_known_names(tmp_path, capsys):
    with pytest.raises(ValueError, match="plants: expected names from parametric, friction"):
        reproduce(tiny_config(), tmp_path, progress=False, plants=["gravity"])
    assert cli_main(["reproduce", "--quiet", "--set", 'plant.family="gravity"', "--out", str(tmp_path)]) == 2
    assert "[plant] family: expected parametric or friction" in capsys.readouterr().err
