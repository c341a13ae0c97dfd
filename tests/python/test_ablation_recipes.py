"""Every recipe of scripts/ablation.py is a valid config, and each changes what its name says."""

import importlib.util
from pathlib import Path

import pytest

from lbmpc.config import load

REPO = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("ablation", REPO / "scripts" / "ablation.py")
ablation = importlib.util.module_from_spec(spec)
spec.loader.exec_module(ablation)


@pytest.mark.parametrize("name", sorted(n for n in ablation.RECIPES if not n.startswith("recommended")))
def test_every_recipe_is_a_valid_config_whose_name_matches_its_keys(name):
    config = ablation.recipe_config(name, 2, "validation", [0.3])
    assert (config.experiment.seeds, config.experiment.trajectories, config.experiment.levels) == (
        2,
        "validation",
        (0.3,),
    )
    kinds = ("parametric", "physics_lstm", "physics", "hybrid", "linear")
    kind = next((k for k in kinds if name.startswith(k) or f"_{k}" in name), "lstm")
    assert config.model.kind == kind
    assert not config.gate.enabled  # the ablation measures the learners; the gate is the recommended recipe's
    source = "closed_loop" if "closed_loop" in name else "paper"
    assert config.data.source == source
    assert config.experiment.lbmpc_reference == ("model" if "model_ref" in name else "nominal")


def test_the_paper_recipe_is_configs_paper_toml_and_recommended_is_configs_recommended_toml():
    paper = ablation.recipe_config("paper", 1, "evaluation", None)
    assert paper == load(REPO / "configs" / "paper.toml", {"experiment": {"seeds": 1}})
    recommended = ablation.recipe_config("recommended", 1, "evaluation", None)
    assert recommended == load(REPO / "configs" / "recommended.toml")
    osqp = ablation.recipe_config("recommended_osqp", 1, "evaluation", None)
    assert osqp == load(REPO / "configs" / "recommended.toml", {"mpc": {"qp_solver": "osqp"}})
    assert osqp.mpc_settings().qp_solver == "osqp" and recommended.mpc_settings().qp_solver == "active_set"
    # the recipe chosen on the validation paths: the arm with fitted inertias, friction and gravity, the paper's
    # data, the fitted arm's reference, behind the validation gate
    physics = ablation.recipe_config("physics_paper_model_ref", 1, "evaluation", None)
    assert ablation.same_config(recommended, physics.with_values({"gate": {"enabled": True}}))
