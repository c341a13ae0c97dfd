"""The C++ lbmpc.Lstm reproduces the PyTorch ResidualLSTM (eval mode, normalization applied) in float32."""

import numpy as np
import pytest
import torch

import lbmpc
from lbmpc.learning import Normalization, ResidualLSTM, export

# (hidden, layers, nx, window): n_in = nx + 2 ("paper") or 2 nx + 2 ("state") covers 6..14.
CASES = [
    (8, 1, 4, 5, "paper"),
    (8, 3, 12, 1, "paper"),
    (64, 1, 6, 5, "paper"),
    (64, 2, 8, 5, "paper"),
    (64, 3, 4, 7, "state"),
    (512, 2, 8, 5, "paper"),
    (512, 3, 6, 3, "state"),
    (512, 1, 10, 5, "paper"),
]


def metadata(feature_set, nx, window):
    return {"feature_set": feature_set, "nx": nx, "window": window, "dt": 0.01, "nominal_fingerprint": "test"}


def torch_reference(model, norm, window):
    z = torch.from_numpy(norm.normalize_features(window)[None].astype(np.float32))
    with torch.inference_mode():
        y = model(z)[0].double().numpy()
    return norm.denormalize_targets(y)


@pytest.mark.parametrize(("hidden", "layers", "nx", "window", "feature_set"), CASES)
def test_cpp_forward_pass_matches_pytorch(tmp_path, hidden, layers, nx, window, feature_set):
    n_in = lbmpc.FeatureLayout.of(feature_set, nx).width
    torch.manual_seed(hidden * 100 + layers * 10 + nx)
    model = ResidualLSTM(n_in, nx, hidden=hidden, layers=layers, dropout=0.3)
    # Non-zero biases everywhere (PyTorch's default init already draws them uniformly).
    rng = np.random.default_rng(hidden + layers + nx)
    norm = Normalization(
        rng.normal(size=n_in), rng.uniform(0.5, 2.0, n_in), rng.normal(size=nx), rng.uniform(0.5, 2.0, nx)
    )
    path = export(model, tmp_path / "model.safetensors", norm, metadata(feature_set, nx, window))
    model.eval()  # dropout off, as the exported model is used
    lstm = lbmpc.Lstm.load(path, precision="float32")
    assert lstm.precision == "float32"
    assert (lstm.window, lstm.n_in, lstm.n_out, lstm.hidden, lstm.layers) == (
        window,
        n_in,
        nx,
        hidden,
        layers,
    )
    assert lstm.feature_set == feature_set and lstm.nx == nx and lstm.dt == 0.01
    for _ in range(10):
        w = norm.x_mean + norm.x_std * rng.normal(scale=2.0, size=(window, n_in))
        expected = torch_reference(model, norm, w)
        got = lstm.predict(w)
        assert got.shape == (nx,)
        # 1e-5 relative to the size of the output (single elements may sit near zero after denormalization).
        np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-5 * np.max(np.abs(expected)))


def test_parity_detects_a_wrong_gate_order(tmp_path):
    # The comparison above can fail: swapping the g and o gate rows moves the prediction far beyond 1e-5.
    torch.manual_seed(0)
    model = ResidualLSTM(10, 8, hidden=16, layers=1).eval()
    rng = np.random.default_rng(0)
    norm = Normalization(np.zeros(10), np.ones(10), np.zeros(8), np.ones(8))
    w = rng.normal(size=(5, 10))
    expected = torch_reference(model, norm, w)
    with torch.no_grad():
        for name in ("weight_ih_l0", "weight_hh_l0", "bias_ih_l0", "bias_hh_l0"):
            p = getattr(model.lstm, name)
            p.copy_(torch.cat([p[:32], p[48:64], p[32:48]]))
    export(model, tmp_path / "swapped.safetensors", norm, metadata("paper", 8, 5))
    got = lbmpc.Lstm.load(tmp_path / "swapped.safetensors", precision="float32").predict(w)
    assert np.max(np.abs(got - expected)) > 1e-3 * np.max(np.abs(expected))


def test_random_model_round_trips_through_save(tmp_path):
    lstm = lbmpc.Lstm.random(feature_set="state", nx=6, window=4, hidden=32, layers=2, seed=3)
    lstm.save(tmp_path / "r.safetensors")
    again = lbmpc.Lstm.load(tmp_path / "r.safetensors", precision="float32")
    w = np.random.default_rng(1).normal(size=(4, 14))
    np.testing.assert_array_equal(lstm.predict(w), again.predict(w))
    assert again.n_in == 14 and again.nx == 6


@pytest.mark.parametrize("hidden", [512, 64])
def test_autoregressive_pass_matches_pytorch_with_feedback(tmp_path, hidden):
    # The horizon pass of the controller: window l = rows l..l+4, its output fed back into row l+5's dx columns.
    nx, window, count = 8, 5, 12
    torch.manual_seed(hidden)
    model = ResidualLSTM(nx + 2, nx, hidden=hidden, layers=2).eval()
    rng = np.random.default_rng(hidden)
    norm = Normalization(
        rng.normal(size=nx + 2), rng.uniform(0.5, 2.0, nx + 2), rng.normal(size=nx), rng.uniform(0.5, 2.0, nx)
    )
    path = export(model, tmp_path / "m.safetensors", norm, metadata("paper", nx, window))
    lstm = lbmpc.Lstm.load(path, precision="float32")
    rows = norm.x_mean + norm.x_std * rng.normal(size=(count + window - 1, nx + 2))
    expected_rows, expected = rows.copy(), []
    for stage in range(count):
        expected.append(torch_reference(model, norm, expected_rows[stage : stage + window]))
        if stage + window < len(expected_rows):
            expected_rows[stage + window, :nx] = expected[-1]
    outputs, fed_back = lstm.predict_autoregressive(rows, count, 0)
    expected = np.array(expected)
    assert outputs.shape == (count, nx)
    atol = 1e-5 * np.max(np.abs(expected))
    np.testing.assert_allclose(outputs, expected, rtol=1e-5, atol=atol)
    np.testing.assert_allclose(fed_back, expected_rows, rtol=1e-5, atol=atol)


def round_gate_weights_to_bfloat16(model):
    """PyTorch's own float32 -> bfloat16 rounding (to nearest even) of the LSTM gate weights, in place."""
    with torch.no_grad():
        for name, parameter in model.lstm.named_parameters():
            if name.startswith("weight_"):
                parameter.copy_(parameter.to(torch.bfloat16).to(torch.float32))


@pytest.mark.parametrize(("hidden", "layers", "nx", "window", "feature_set"), CASES[::2])
def test_bfloat16_matches_pytorch_with_rounded_weights(tmp_path, hidden, layers, nx, window, feature_set):
    n_in = nx + 2 if feature_set == "paper" else 2 * nx + 2
    torch.manual_seed(hidden + layers + nx)
    model = ResidualLSTM(n_in, nx, hidden=hidden, layers=layers).eval()
    rng = np.random.default_rng(hidden)
    norm = Normalization(
        rng.normal(size=n_in), rng.uniform(0.5, 2.0, n_in), rng.normal(size=nx), rng.uniform(0.5, 2.0, nx)
    )
    path = export(model, tmp_path / "m.safetensors", norm, metadata(feature_set, nx, window))
    lstm = lbmpc.Lstm.load(path, precision="bfloat16")
    assert lstm.precision == "bfloat16" and lbmpc.Lstm.load(path).precision == "bfloat16"  # the default
    assert lstm.weight_bytes < lbmpc.Lstm.load(path, precision="float32").weight_bytes
    windows = [norm.x_mean + norm.x_std * rng.normal(scale=2.0, size=(window, n_in)) for _ in range(5)]
    unrounded = np.array([torch_reference(model, norm, w) for w in windows])
    round_gate_weights_to_bfloat16(model)
    expected = np.array([torch_reference(model, norm, w) for w in windows])
    got = np.array([lstm.predict(w) for w in windows])
    # 1e-6 of the outputs' size: the float32 sums differ by about 5e-8 here, while the rounding itself moves the
    # outputs by 2e-5 .. 7e-4, so the comparison tells the precisions apart.
    tolerance = 1e-6 * np.max(np.abs(expected))
    np.testing.assert_allclose(got, expected, rtol=0, atol=tolerance)
    assert np.max(np.abs(unrounded - expected)) > 10 * tolerance


def test_precision_is_checked_and_reduced_models_are_not_saved(tmp_path):
    with pytest.raises(ValueError, match='precision: expected "float32" or "bfloat16", got "float16"'):
        lbmpc.Lstm.random(precision="float16")
    lstm = lbmpc.Lstm.random(nx=8, window=5, hidden=16, layers=1, seed=2)
    reduced = lstm.with_precision("bfloat16")
    assert reduced.precision == "bfloat16" and "bfloat16" in repr(reduced)
    with pytest.raises(RuntimeError, match="float32"):
        reduced.save(tmp_path / "r.safetensors")
    with pytest.raises(ValueError, match=r"Lstm\.load: precision"):
        lbmpc.Lstm.load(tmp_path / "missing.safetensors", precision="int8")


def test_autoregressive_pass_rejects_bad_arguments():
    lstm = lbmpc.Lstm.random(nx=8, window=5, hidden=16, layers=1)
    rows = np.zeros((10, 10))
    with pytest.raises(ValueError, match="count"):
        lstm.predict_autoregressive(rows, 0, 0)
    with pytest.raises(ValueError, match="rows: expected shape"):
        lstm.predict_autoregressive(rows, 7, 0)
    with pytest.raises(ValueError, match="feedback_column"):
        lstm.predict_autoregressive(rows, 6, 3)
    with pytest.raises(ValueError, match="rows"):
        lstm.predict_autoregressive(np.zeros((10, 9)), 6, 0)
    rows[9, 4] = np.inf
    with pytest.raises(ValueError, match="finite"):
        lstm.predict_autoregressive(rows, 6, 0)
    with pytest.raises(ValueError, match="output_scale"):
        lbmpc.Lstm.random(output_scale=0.0)


def test_random_output_scale_multiplies_every_output():
    w = np.random.default_rng(2).normal(size=(5, 10))
    plain = lbmpc.Lstm.random(nx=8, window=5, hidden=16, layers=1, seed=4).predict(w)
    scaled = lbmpc.Lstm.random(nx=8, window=5, hidden=16, layers=1, seed=4, output_scale=1e-3).predict(w)
    np.testing.assert_allclose(scaled, 1e-3 * plain, rtol=1e-12)
    assert np.max(np.abs(plain)) > 0.1
