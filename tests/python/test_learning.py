"""Residual data sets, training, export and the `lbmpc fit` job (lbmpc.learning, lbmpc.cli)."""

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import lbmpc
from lbmpc import cli
from lbmpc.config import Config
from lbmpc.learning import (
    REQUIRED_METADATA,
    Normalization,
    ResidualData,
    ResidualLSTM,
    export,
    feature_rows,
    fit,
    make_windows,
    predict_raw,
    residuals,
    split_windows,
    train,
)
from lbmpc.learning.training import _mse
from lbmpc.validation_gate import GateWarning

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(autouse=True)
def one_torch_thread():
    # Tiny models train faster on one thread, and two spinning threads stall badly on a busy 2-vCPU machine.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


class DoublingArm:
    """A fake nominal model: f(x, u) = 2 x + sum(u)."""

    def step(self, x, u, dt, substeps=1):
        return 2.0 * np.asarray(x) + np.sum(u)


def test_residual_is_measured_minus_nominal_prediction():
    x = np.array([[1.0, 0.0], [3.0, 1.0], [7.0, 4.0]])
    u = np.array([[1.0, 0.0], [0.0, 1.0]])
    # f(x0, u0) = [3, 1] -> dx1 = [0, 0];  f(x1, u1) = [7, 3] -> dx2 = [0, 1]
    np.testing.assert_array_equal(residuals(DoublingArm(), x, u, 0.01), [[0.0, 0.0], [0.0, 1.0]])


def test_residual_of_the_nominal_arm_on_its_own_trajectory_is_zero_and_on_the_plant_is_not():
    arm = lbmpc.FlexibleArm(lbmpc.ArmParams())
    u = np.full((20, 2), 3.0)
    x = [np.zeros(arm.nx)]
    for k in range(20):
        x.append(arm.step(x[-1], u[k], 0.01))
    np.testing.assert_allclose(residuals(arm, np.array(x), u, 0.01), 0.0, atol=1e-14)
    other = lbmpc.FlexibleArm(lbmpc.ArmParams().perturbed(0.2, 0))
    x2 = [np.zeros(arm.nx)]
    for k in range(20):
        x2.append(other.step(x2[-1], u[k], 0.01))
    assert np.max(np.abs(residuals(arm, np.array(x2), u, 0.01))) > 1e-6


def synthetic_sequence(n, nx=2):
    # Distinct recognizable numbers: x_k = 100 k + i, u_k = [1000 + k, 2000 + k], dx_k = 10 k + i.
    k = np.arange(n + 1)[:, None]
    x = 100.0 * k + np.arange(nx)
    u = np.hstack([1000.0 + k[:n], 2000.0 + k[:n]])
    dx = 10.0 * k[1:] + np.arange(nx)
    return x, u, dx


def test_paper_feature_rows_and_targets_are_aligned():
    x, u, dx = synthetic_sequence(4)
    features, targets = feature_rows("paper", x, u, dx)
    # rows k = 1, 2, 3: [dx_k, u_k], target dx_{k+1}
    np.testing.assert_array_equal(features, [[10, 11, 1001, 2001], [20, 21, 1002, 2002], [30, 31, 1003, 2003]])
    np.testing.assert_array_equal(targets, [[20, 21], [30, 31], [40, 41]])


def test_state_feature_rows_prepend_the_state():
    x, u, dx = synthetic_sequence(3)
    features, _ = feature_rows("state", x, u, dx)
    np.testing.assert_array_equal(features, [[100, 101, 10, 11, 1001, 2001], [200, 201, 20, 21, 1002, 2002]])


def test_windows_hold_consecutive_rows_oldest_first_with_the_next_residual_as_target():
    x, u, dx = synthetic_sequence(7)
    features, targets = feature_rows("paper", x, u, dx)
    w, y = make_windows(features, targets, 3)
    assert w.shape == (4, 3, 4) and y.shape == (4, 2)
    # first window: rows k = 1, 2, 3; target dx_4
    np.testing.assert_array_equal(w[0, :, 0], [10, 20, 30])
    np.testing.assert_array_equal(y[0], [40, 41])
    np.testing.assert_array_equal(w[-1, :, 2], [1004, 1005, 1006])
    np.testing.assert_array_equal(y[-1], [70, 71])


def test_split_keeps_test_rows_out_of_training_windows_and_statistics():
    n, n_train = 50, 40
    features = np.zeros((n, 2))
    features[:n_train:2, 0], features[1:n_train:2, 0] = 0.0, 2.0  # train column 0: mean 1, std 1
    features[:, 1] = np.arange(n)  # row index
    features[n_train:, 0] = 1e6  # test rows: would wreck the statistics if they leaked in
    targets = np.column_stack([features[:, 1], -features[:, 1]])
    data = split_windows(features, targets, window=5, train_fraction=0.8)
    np.testing.assert_allclose(data.norm.x_mean, [1.0, np.mean(np.arange(n_train))])
    np.testing.assert_allclose(data.norm.x_std[0], 1.0)
    np.testing.assert_allclose(data.norm.y_mean, [19.5, -19.5])
    assert data.train_windows[..., 1].max() == n_train - 1  # no test row in a training window
    assert data.test_windows[..., 1].min() == n_train  # no training row in a test window
    assert data.train_windows.shape == (36, 5, 2) and data.test_windows.shape == (6, 5, 2)
    # test target of the window ending at row r is row r's target; row r is sample k = r + 1, target dx_{r+2}
    np.testing.assert_array_equal(data.test_targets[:, 0], np.arange(44, 50))
    np.testing.assert_array_equal(data.test_time_index, np.arange(44, 50) + 2)


def ar_data(n=1200, seed=0):
    # A learnable residual: a noisy damped oscillation in dx, driven by u.
    rng = np.random.default_rng(seed)
    u = np.column_stack([np.sin(0.05 * np.arange(n)), np.cos(0.03 * np.arange(n))])
    dx = np.zeros((n, 2))
    for k in range(2, n):
        dx[k] = 1.6 * dx[k - 1] - 0.8 * dx[k - 2] + 0.1 * u[k - 1] + 0.01 * rng.normal(size=2)
    x = np.vstack([np.zeros((1, 2)), np.cumsum(dx, axis=0)])
    features, targets = feature_rows("paper", x, u[:n], dx)
    return split_windows(features, targets, window=5)


def small_model(seed):
    torch.manual_seed(seed)
    return ResidualLSTM(4, 2, hidden=16, layers=2, dropout=0.1)


def normalized(data: ResidualData):
    n = data.norm
    w = torch.from_numpy(n.normalize_features(data.test_windows).astype(np.float32))
    return w, torch.from_numpy(n.normalize_targets(data.test_targets).astype(np.float32))


def test_training_lowers_the_test_loss():
    data = ar_data(n=800)
    model = small_model(0)
    before = _mse(model, *normalized(data))
    history = train(model, data, lr=1e-2, epochs=3, batch_size=64, seed=0, progress=False)
    assert len(history["train_loss"]) == len(history["test_loss"]) == 3
    assert history["test_loss"][-1] < 0.3 * before
    assert history["test_loss"][-1] == pytest.approx(_mse(model, *normalized(data)))


def test_seeded_training_is_reproducible_and_the_seed_matters():
    data = ar_data(n=400)
    runs = []
    for seed in (3, 3, 4):
        model = small_model(seed)
        history = train(model, data, lr=1e-3, epochs=2, batch_size=16, seed=seed, progress=False)
        runs.append((history, model.state_dict()))
    assert runs[0][0] == runs[1][0]
    for name, value in runs[0][1].items():
        assert torch.equal(value, runs[1][1][name])
    assert runs[0][0] != runs[2][0]


def test_dropout_only_between_layers():
    assert ResidualLSTM(4, 2, hidden=8, layers=1, dropout=0.3).lstm.dropout == 0.0
    assert ResidualLSTM(4, 2, hidden=8, layers=2, dropout=0.3).lstm.dropout == 0.3


def test_normalization_from_data():
    x = np.array([[1.0, 5.0], [3.0, 5.0]])
    y = np.array([[2.0], [6.0]])
    n = Normalization.from_data(x, y, min_std=1e-3)
    np.testing.assert_array_equal(n.x_mean, [2.0, 5.0])
    np.testing.assert_array_equal(n.x_std, [1.0, 1e-3])
    np.testing.assert_array_equal(n.denormalize_targets(n.normalize_targets(y)), y)
    with pytest.raises(ValueError, match="std must be > 0"):
        Normalization([0.0], [0.0], [0.0], [1.0])


TINY = ["--hidden", "16", "--epochs", "2", "--duration", "8", "--batch-size", "128", "--quiet"]


def test_fit_command_writes_model_metrics_and_figure(tmp_path, capsys):
    # The validation gate (on by default) refuses so tiny an LSTM: it warns, and `lbmpc fit` reports the decision.
    with pytest.warns(GateWarning, match="refused lstm: .* the nominal model is used"):
        assert cli.main(["fit", "--uncertainty", "0.2", "--out", str(tmp_path), *TINY]) == 0
    printed = capsys.readouterr().out
    assert str(tmp_path / "model.safetensors") in printed and " s" in printed
    assert re.search(r"validation gate: refused lstm: mean validation tip RMSE .* the nominal model is used", printed)
    assert (tmp_path / "fig5_residuals.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    metrics = json.loads((tmp_path / "fit_metrics.json").read_text())
    assert metrics["kind"] == "nominal" and metrics["fitted_kind"] == "lstm" and metrics["gate"]["chosen"] == "nominal"
    assert metrics["config"]["model"]["hidden"] == 16 and metrics["config"]["plant"]["uncertainty"] == 0.2
    assert metrics["seed"] == 0 and {"plant", "data", "model", "training"} <= set(metrics["config"])
    assert len(metrics["train_loss"]) == len(metrics["test_loss"]) == 2
    nx = lbmpc.FlexibleArm(lbmpc.ArmParams()).nx
    for key in ("rmse", "r2", "rmse_zero_prediction"):
        assert len(metrics["test"][key]) == nx
    lstm = lbmpc.Lstm.load(tmp_path / "model.safetensors")
    assert (lstm.hidden, lstm.window, lstm.nx, lstm.n_in) == (16, 5, nx, nx + 2)
    assert lstm.nominal_fingerprint == lbmpc.ArmParams().fingerprint()
    # The training history is also stored in the model file's metadata.
    from safetensors import safe_open

    with safe_open(tmp_path / "model.safetensors", "np") as f:
        stored = f.metadata()
    assert json.loads(stored["train_loss"]) == metrics["train_loss"]


def tiny(**data):
    """A tiny fit config: {"data": {...}} entries as keywords."""
    values = {"model": {"hidden": 16}, "training": {"epochs": 1, "batch_size": 128}, "data": {"duration": 8.0}}
    values["data"].update(data)
    return Config().with_values(values)


def test_fit_metrics_match_the_exported_model(tmp_path):
    c = tiny()
    result = fit(c, tmp_path, progress=False)
    lstm = lbmpc.Lstm.load(result.model_path, precision="float32")  # the weights as trained
    # rebuild the test windows the way fit did, then predict with C++
    from lbmpc.plant import ActualPlant, paper_excitation, simulate

    d, seed = c.data, c.training.seed
    params = lbmpc.ArmParams().perturbed(c.plant.uncertainty, seed)
    sim = simulate(ActualPlant(params, dt=d.dt, noise_variance=c.plant.noise_variance, seed=seed),
                   np.zeros(8), paper_excitation(800, d.dt, d.amplitude, d.omega))  # fmt: skip
    dx = residuals(lbmpc.FlexibleArm(lbmpc.ArmParams()), sim.x, sim.u, d.dt)
    data = split_windows(*feature_rows("paper", sim.x, sim.u, dx), d.window, d.train_fraction)
    predicted = np.array([lstm.predict(w) for w in data.test_windows])
    rmse = np.sqrt(np.mean((predicted - data.test_targets) ** 2, axis=0))
    np.testing.assert_allclose(rmse, result.metrics["test"]["rmse"], rtol=1e-4)


def test_predict_raw_denormalizes():
    model = small_model(0)
    norm = Normalization(np.zeros(4), np.ones(4), np.array([5.0, -5.0]), np.array([2.0, 3.0]))
    w = np.zeros((3, 5, 4))
    with torch.inference_mode():
        z = model.eval()(torch.zeros(3, 5, 4)).double().numpy()
    np.testing.assert_allclose(predict_raw(model, norm, w), z * [2.0, 3.0] + [5.0, -5.0], rtol=1e-6)


def paper_metadata(**changes):
    meta = {"feature_set": "paper", "window": 5, "nx": 2, "dt": 0.01, "nominal_fingerprint": "0123456789abcdef"}
    return {**meta, **changes}


@pytest.mark.parametrize("missing", REQUIRED_METADATA)
def test_export_refuses_missing_required_metadata_and_names_it(tmp_path, missing):
    model = small_model(0)  # n_in = 4 = FeatureLayout.of("paper", 2).width
    norm = Normalization(np.zeros(4), np.ones(4), np.zeros(2), np.ones(2))
    meta = paper_metadata()
    del meta[missing]
    with pytest.raises(ValueError, match=re.escape(f"missing required key(s) {missing}") + "$"):
        export(model, tmp_path / "m.safetensors", norm, meta)
    assert not (tmp_path / "m.safetensors").exists()
    with pytest.raises(ValueError, match="window, nx, dt, nominal_fingerprint"):
        export(model, tmp_path / "m.safetensors", norm, {"feature_set": "paper"})


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"feature_set": "state"}, "n_in = 4 is not the width 6 of feature set 'state' with nx = 2"),
        ({"nx": 3}, "nx: expected the model's n_out = 2, got 3"),
        ({"window": 0}, "window: expected an integer in 1..64, got 0"),
        ({"dt": 0.0}, "dt: expected a sampling time > 0"),
        ({"nominal_fingerprint": ""}, "nominal_fingerprint: expected ArmParams.fingerprint()"),
        ({"hidden": 16}, "hidden are written from the model"),
    ],
)
def test_export_refuses_metadata_that_does_not_fit_the_model(tmp_path, changes, message):
    norm = Normalization(np.zeros(4), np.ones(4), np.zeros(2), np.ones(2))
    with pytest.raises(ValueError, match=re.escape(message)):
        export(small_model(0), tmp_path / "m.safetensors", norm, paper_metadata(**changes))


def test_export_writes_the_given_metadata_for_the_cpp_loader(tmp_path):
    norm = Normalization(np.zeros(4), np.ones(4), np.zeros(2), np.ones(2))
    path = export(small_model(0), tmp_path / "m.safetensors", norm, paper_metadata(window=np.int64(3), dt=0.02))
    lstm = lbmpc.Lstm.load(path)
    assert (lstm.feature_set, lstm.window, lstm.nx, lstm.n_in, lstm.hidden, lstm.layers) == ("paper", 3, 2, 4, 16, 2)
    assert lstm.dt == 0.02 and lstm.nominal_fingerprint == "0123456789abcdef"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--uncertainty", "1.5"], "[plant] uncertainty: expected [0, 1), got 1.5"),
        (["--hidden", "4"], "[model] hidden: expected 8..1024"),
        (["--config", "MISSING.toml"], "MISSING.toml: no such file"),
        (["--feature-set", "all"], "[data] feature_set: expected paper or state"),
    ],
)
def test_fit_command_bad_input_exits_2_with_a_message(tmp_path, capsys, args, message):
    assert cli.main(["fit", "--out", str(tmp_path), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_fit_command_malformed_config_exits_2(tmp_path, capsys):
    (tmp_path / "bad.toml").write_text("[model\nhidden = ")
    assert cli.main(["fit", "--out", str(tmp_path), "--config", str(tmp_path / "bad.toml")]) == 2
    assert "invalid TOML" in capsys.readouterr().err


def test_fit_command_unknown_option_exits_2_without_traceback(tmp_path):
    run = subprocess.run(
        [sys.executable, "-m", "lbmpc.cli", "fit", "--out", str(tmp_path), "--bogus", "3"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert run.returncode == 2
    assert "--bogus" in run.stderr and "Traceback" not in run.stderr


def test_without_noise_the_noise_free_residual_is_the_measured_one(tmp_path):
    quiet = tiny(duration=6.0).with_values({"plant": {"noise_variance": 0.0}})
    m = fit(quiet, tmp_path, False).metrics
    np.testing.assert_allclose(m["test_vs_noise_free_residual"]["rmse"], m["test"]["rmse"], rtol=1e-12)
    noisy = fit(tiny(duration=6.0), tmp_path / "noisy", False).metrics
    # with noise, the measured residual carries the unpredictable noise on top of the noise-free one
    assert np.all(
        np.array(noisy["test"]["rmse_zero_prediction"])
        > np.array(noisy["test_vs_noise_free_residual"]["rmse_zero_prediction"])
    )
