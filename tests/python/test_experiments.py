"""lbmpc reproduce: the paper's Sec. IV pipeline, its outputs, its reproducibility and its CLI errors."""

import json
import warnings

import numpy as np
import pytest

from lbmpc.cli import main as cli_main
from lbmpc.experiments import CONTROLLERS, load_config, reproduce, strip_timings
from lbmpc.feasible_reference import ReferenceBoundWarning
from lbmpc.tracking import ReferenceFallbackWarning

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
CONTROLLER_FIELDS = {
    "rmse",
    "rmse_x",
    "rmse_y",
    "max_err",
    "max_abs_u",
    "max_abs_du",
    "step_us_mean",
    "step_us_p99",
    "qp_failures",
    "per_seed",
}
FIGURES = ["fig5_residuals.png", "fig6_tracking_error.png", "fig7_torques.png", "fig8_rmse.png", "tip_paths.png"]


def tiny_config(seeds=1):
    """Smaller than --quick: a 10 s data set and 0.5 s closed loops, so that the pipeline can run twice; no gate (it
    would refuse the tiny LSTM: tests/python/test_validation_gate.py tests it)."""
    config = load_config(None, quick=True, seeds=seeds)
    return config.with_values(
        {
            "data": {"duration": 10.0},
            "model": {"hidden": 8},
            "experiment": {"run_time": 0.5},
            "gate": {"enabled": False},
        }
    )


@pytest.mark.filterwarnings("ignore::lbmpc.validation_gate.GateWarning")  # the gate may refuse the quick LSTM
def test_reproduce_quick_writes_every_field_and_valid_figures(tmp_path, capsys):
    assert cli_main(["reproduce", "--quick", "--quiet", "--out", str(tmp_path)]) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    assert set(results["config"]) == {"plant", "data", "model", "training", "mpc", "feedback", "experiment", "gate"}
    assert results["config"]["model"]["hidden"] == 16  # --quick
    for key in ("levels", "heldout"):
        assert list(results[key]) == ["0.2"]
        for controller in CONTROLLERS:
            entry = results[key]["0.2"][controller]
            assert CONTROLLER_FIELDS <= set(entry), (key, controller)
            assert len(entry["per_seed"]) == 1
            assert np.isfinite(entry["rmse"])
            assert entry["max_abs_u"] <= 20.0 + 1e-9
            assert entry["max_abs_du"] <= 1.0 + 1e-9
    for figure in FIGURES:
        assert (tmp_path / figure).read_bytes()[:8] == PNG_SIGNATURE, figure
    report = (tmp_path / "report.md").read_text()
    assert results["git_revision"] in report
    assert "| 0.2 | LB-MPC |" in report
    assert "results.json" in capsys.readouterr().out


def test_same_seed_gives_identical_results_and_other_seeds_differ(tmp_path):
    first = reproduce(tiny_config(seeds=2), tmp_path / "a", progress=False)
    second = reproduce(tiny_config(seeds=2), tmp_path / "b", progress=False)
    assert strip_timings(first) == strip_timings(second)
    runs = first["levels"]["0.2"]["feedback"]["per_seed"]
    assert runs[0]["rmse"] != runs[1]["rmse"]  # another perturbation and another noise sequence
    assert first["fit"]["0.2"][0]["test_loss"] != first["fit"]["0.2"][1]["test_loss"]


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["--levels", "-0.1"], "[experiment] levels: expected a non-empty list of values in [0, 1), got (-0.1,)"),
        (["--levels", "1.0"], "[experiment] levels"),
        (["--seeds", "0"], "[experiment] seeds: expected 1..10000, got 0"),
        (["--config", "/no/such/file.toml"], "no such file"),
    ],
)
def test_bad_cli_input_exits_2_with_a_message_and_no_traceback(arguments, message, capsys):
    assert cli_main(["reproduce", "--quiet", *arguments]) == 2
    err = capsys.readouterr().err
    assert message in err
    assert "Traceback" not in err


def test_unknown_option_exits_2():
    with pytest.raises(SystemExit) as exit_info:
        cli_main(["reproduce", "--no-such-option"])
    assert exit_info.value.code == 2


def test_on_the_nominal_plant_the_oracle_is_nominal_mpc(tmp_path):
    """Level 0: the actual plant is the nominal model, so the oracle (its model and its reference motion) is the
    nominal MPC itself: the same inputs and the same RMSE, bit for bit; its gap to close is zero."""
    from lbmpc.experiments import run_level_seed

    config = tiny_config().with_values({"experiment": {"levels": (0.0,)}})
    outcome = run_level_seed(config, 0.0, 0, tmp_path, progress=False)
    for runs in outcome["runs"].values():
        np.testing.assert_array_equal(runs["oracle"].u, runs["mpc"].u)
        assert runs["oracle"].metrics()["rmse"] == runs["mpc"].metrics()["rmse"]
    results = reproduce(config, tmp_path / "r", progress=False)
    assert results["levels"]["0"]["gap_closed"]["mean"] is None  # nothing to close


def test_gap_closure_is_one_for_the_oracle_and_zero_for_nominal_mpc():
    from lbmpc.experiments import gap_closed

    assert gap_closed(0.2e-3, 4.0e-3, 0.2e-3) == 1.0
    assert gap_closed(4.0e-3, 4.0e-3, 0.2e-3) == 0.0
    assert gap_closed(5.9e-3, 4.0e-3, 0.2e-3) == pytest.approx(-0.5)
    assert gap_closed(1e-3, 1e-3, 1e-3 - 1e-7) is None


def test_with_its_own_reference_lbmpc_records_and_reports_the_reference_fallback(tmp_path):
    config = tiny_config().with_values({"experiment": {"lbmpc_reference": "model"}})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ReferenceFallbackWarning)
        warnings.simplefilter("ignore", ReferenceBoundWarning)  # the tiny LSTM's own motion binds the bounds
        results = reproduce(config, tmp_path / "r", progress=False)
    motions = [entry[path]["lbmpc"] for entry in results["references"]["0.2"] for path in ("default", "heldout")]
    assert all(isinstance(motion["fallback_used"], bool) for motion in motions)
    fallbacks = sum(motion["fallback_used"] for motion in motions)
    report = (tmp_path / "r" / "report.md").read_text()
    assert (
        f"instead of its own model's (PathTracker's fallback: the model's motion more than 10 mm RMSE farther from "
        f"the path) in {fallbacks} of {len(motions)} runs" in report.replace("\n", " ")
    )
