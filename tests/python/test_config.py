"""The one config schema and loader of `lbmpc fit` and `lbmpc reproduce` (lbmpc.config)."""

import re
from dataclasses import fields, replace
from pathlib import Path

import pytest

import lbmpc
from lbmpc import config as cfg
from lbmpc.baselines import FeedbackSettings
from lbmpc.cli import main as cli_main

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def write(tmp_path, text):
    path = tmp_path / "config.toml"
    path.write_text(text)
    return path


def test_the_paper_config_file_holds_the_defaults():
    # configs/paper.toml restates every default of the fit tables and of [experiment]; [mpc] and [feedback] set
    # some fields of MpcSettings and FeedbackSettings to their library defaults.
    # The one exception: [gate] enabled = false, the paper's method as published (the library's default is on).
    config = cfg.load(CONFIGS / "paper.toml")
    for table in cfg.TABLE_CLASSES:
        default = getattr(cfg.Config(), table)
        expected = replace(default, enabled=False) if table == "gate" else default
        assert getattr(config, table) == expected, table
    assert config.mpc == {"horizon": 20, "u_max": 20.0, "du_max": 1.0}
    assert config.feedback == {"q_tip": 1e4, "r_increment": 1e-2}
    assert (config.model.hidden, config.model.layers, config.model.dropout) == (512, 2, 0.3)
    assert (config.training.lr, config.training.epochs, config.training.batch_size) == (5e-4, 6, 64)
    assert round(config.data.duration / config.data.dt) == 15000 and config.data.window == 5
    assert config.experiment.levels == (0.2, 0.4) and config.experiment.reference == "feasible"


def test_the_state_features_config_differs_from_the_paper_only_in_the_feature_set():
    paper, state = cfg.load(CONFIGS / "paper.toml"), cfg.load(CONFIGS / "state_features.toml")
    assert state.data.feature_set == "state"
    assert replace(state, data=replace(state.data, feature_set="paper")) == paper


def test_values_are_converted_to_the_key_type_and_the_settings_get_the_data_dt():
    config = cfg.load(overrides={"data": {"duration": 30, "dt": 0.02}, "experiment": {"levels": [0, 0.1]}})
    assert config.data.duration == 30.0 and isinstance(config.data.duration, float)
    assert config.experiment.levels == (0.0, 0.1)
    assert config.mpc_settings().dt == 0.02 and config.feedback_settings().dt == 0.02
    assert isinstance(config.mpc_settings(), lbmpc.MpcSettings)
    assert isinstance(config.feedback_settings(), FeedbackSettings)


def test_overrides_apply_on_top_of_the_file(tmp_path):
    path = write(tmp_path, "[model]\nhidden = 64\nlayers = 1\n[mpc]\nhorizon = 10\n")
    config = cfg.load(path, {"model": {"hidden": 32}, "mpc": {"u_max": 15.0}})
    assert (config.model.hidden, config.model.layers) == (32, 1)
    assert config.mpc == {"horizon": 10, "u_max": 15.0}


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[mpc\nhorizon = 3", "invalid TOML"),
        ("[nonsense]\nx = 1", "[nonsense]: unknown table (expected one of plant, data, model"),
        ("plant = 3", "[plant]: expected a table of keys"),
        (
            "[model]\nwidth = 3",
            "[model] width: unknown key (expected one of dropout, friction_prior_std, gravity, gravity_prior_std",
        ),
        (
            '[model]\nkind = "gp"',
            "[model] kind: expected lstm or linear or parametric or physics or hybrid or physics_lstm, got 'gp'",
        ),
        ("[model]\ngravity = 1", "[model] gravity: expected true or false, got 1"),
        ("[gate]\nenabled = 0", "[gate] enabled: expected true or false, got 0"),
        ("[gate]\npaths = 0", "[gate] paths: expected 1..100, got 0"),
        ("[gate]\nrun_time = -1.0", "[gate] run_time: expected a finite value > 0, got -1.0"),
        ("[gate]\nmargin = 1.0", "[gate] margin: expected [0, 1), got 1.0"),
        ("[gate]\nmax_ratio = 0", "[gate] max_ratio: expected a finite value > 0, got 0.0"),
        ('[data]\nsource = "sim"', "[data] source: expected paper or closed_loop, got 'sim'"),
        ("[data]\nrounds = -1", "[data] rounds: expected 0..100, got -1"),
        ("[data]\ntraining_paths = 0", "[data] training_paths: expected 1..1000, got 0"),
        ('[experiment]\nlbmpc_reference = "best"', "[experiment] lbmpc_reference: expected nominal or model"),
        ('[experiment]\ntrajectories = "all"', "[experiment] trajectories: expected evaluation or validation"),
        ("[plant]\nuncertainty = 1.0", "[plant] uncertainty: expected [0, 1), got 1.0"),
        ("[model]\nhidden = 4", "[model] hidden: expected 8..1024, got 4"),
        ("[model]\nhidden = 2.5", "[model] hidden: expected an integer, got 2.5"),
        ("[model]\nlayers = true", "[model] layers: expected an integer, got True"),
        ('[data]\nfeature_set = "all"', "[data] feature_set: expected paper or state, got 'all'"),
        ("[data]\nwindow = 65", "[data] window: expected 1..64"),
        ('[data]\ndt = "fast"', "[data] dt: expected a number, got 'fast'"),
        ('[training]\ndevice = "gpu"', "[training] device: expected cpu, cuda or cuda:N"),
        ("[training]\nepochs = 0", "[training] epochs: expected 1..10000, got 0"),
        ("[experiment]\nlevels = [1.5]", "[experiment] levels: expected a non-empty list of values in [0, 1)"),
        ("[experiment]\nlevels = 0.2", "[experiment] levels: expected a list of numbers"),
        ('[experiment]\nreference = "ideal"', "[experiment] reference: expected feasible or rigid, got 'ideal'"),
        ("[experiment]\nrun_time = 30.0", "[experiment] run_time: expected at most duration = 20.0"),
        ("[mpc]\nno_such_weight = 1.0", "[mpc] no_such_weight: unknown key (expected one of"),
        ("[mpc]\nhorizon = 0", "[mpc] MpcSettings.horizon: expected >= 1, got 0"),
        ("[mpc]\ndt = 0.02", "[mpc] dt: unknown key (the sampling time is [data] dt)"),
        ("[feedback]\nq_tip = -1.0", "[feedback] q_tip"),
        ("[feedback]\nelbow = 1", "[feedback] elbow: unknown key"),
    ],
)
def test_bad_files_raise_a_value_error_naming_the_file_table_and_key(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(ValueError) as error:
        cfg.load(path)
    assert str(error.value).startswith(f"{path}: ")
    assert message in str(error.value)


def test_a_missing_file_is_named():
    with pytest.raises(ValueError, match=re.escape("/no/such/file.toml: no such file")):
        cfg.load("/no/such/file.toml")


def test_replace_checks_like_the_file():
    with pytest.raises(ValueError, match=r"\[training\] seed: expected >= 0, got -1"):
        replace(cfg.Config().training, seed=-1)
    with pytest.raises(ValueError, match=r"\[model\] size: unknown key"):
        cfg.Config().with_values({"model": {"size": 3}})


@pytest.mark.parametrize("command", ["fit", "reproduce"])
@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[model]\nwidth = 3", "[model] width: unknown key"),
        ("[plant]\nuncertainty = 2", "[plant] uncertainty: expected [0, 1), got 2.0"),
        ("[experiment]\nseeds = 0", "[experiment] seeds: expected 1..10000, got 0"),
        ('[data]\nsource = "sim"', "[data] source: expected paper or closed_loop, got 'sim'"),
        ("[data]\nrounds = -2", "[data] rounds: expected 0..100, got -2"),
        ("[feedback]\nr_increment = 0.0", "[feedback] r_increment"),
    ],
)
def test_both_commands_exit_2_with_the_message_of_the_one_loader(tmp_path, capsys, command, text, message):
    arguments = [command, "--quiet", "--config", str(write(tmp_path, text)), "--out", str(tmp_path / "out")]
    assert cli_main(arguments) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()  # refused before any work


def test_fit_options_are_the_keys_of_the_fit_tables_and_are_checked_like_the_file(tmp_path, capsys):
    assert cli_main(["fit", "--quiet", "--out", str(tmp_path), "--hidden", "4"]) == 2
    assert "[model] hidden: expected 8..1024, got 4" in capsys.readouterr().err
    names = [f.name for table in cfg.FIT_TABLES for f in fields(cfg.TABLE_CLASSES[table])]
    assert len(names) == len(set(names))  # one option per key needs unique names over the fit tables


def test_every_table_class_is_named_as_its_field_and_every_key_is_documented():
    assert cfg.TABLES == ("plant", "data", "model", "training", "mpc", "feedback", "experiment", "gate")
    assert set(cfg.TABLE_CLASSES) == set(cfg.TABLES) - {"mpc", "feedback"}
    for name, table in cfg.TABLE_CLASSES.items():
        assert table.NAME == name
        for f in fields(table):
            assert f.metadata["help"] and isinstance(f.metadata["allowed"], cfg.Allowed), (name, f.name)


def test_the_gate_table_loads_from_a_file(tmp_path):
    config = cfg.load(write(tmp_path, '[gate]\nenabled = false\nmargin = 0.05\n[model]\nkind = "hybrid"'))
    assert (config.gate.enabled, config.gate.margin, config.gate.paths) == (False, 0.05, 2)
    assert config.model.kind == "hybrid"
    assert config.as_dict()["gate"]["max_ratio"] == 1.0
