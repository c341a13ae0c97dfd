"""lbmpc.Lstm.load rejects bad files with OSError (unreadable) or ValueError (invalid), naming the file."""

import json
import math
import struct

import numpy as np
import pytest
import torch
from safetensors.numpy import save_file

import lbmpc
from lbmpc.learning import Normalization, ResidualLSTM, export


def raw_file(path, header, data=b""):
    text = json.dumps(header).encode() if not isinstance(header, bytes) else header
    path.write_bytes(struct.pack("<Q", len(text)) + text + data)
    return path


def good_tensors(nx=4, hidden=8):
    torch.manual_seed(0)
    model = ResidualLSTM(nx + 2, nx, hidden=hidden, layers=1)
    tensors = {k: v.detach().numpy().copy() for k, v in model.state_dict().items()}
    norm = {"norm.x_mean": np.zeros(nx + 2), "norm.x_std": np.ones(nx + 2)}
    norm |= {"norm.y_mean": np.zeros(nx), "norm.y_std": np.ones(nx)}
    return tensors | norm


def good_metadata(nx=4, hidden=8):
    return {"format": "lbmpc.residual_lstm", "format_version": "1", "feature_set": "paper", "window": "5",
            "n_in": str(nx + 2), "n_out": str(nx), "hidden": str(hidden), "layers": "1", "nx": str(nx),
            "dt": "0.01", "nominal_fingerprint": "abc"}  # fmt: skip


def load_error(path, kind=ValueError):
    with pytest.raises(kind) as info:
        lbmpc.Lstm.load(path)
    assert str(path) in str(info.value)
    return str(info.value)


def test_good_file_written_by_the_safetensors_package_loads(tmp_path):
    save_file(good_tensors(), tmp_path / "good.safetensors", metadata=good_metadata())
    lstm = lbmpc.Lstm.load(tmp_path / "good.safetensors")  # os.PathLike accepted
    assert (lstm.n_in, lstm.n_out, lstm.hidden, lstm.nominal_fingerprint) == (6, 4, 8, "abc")


def test_missing_file_is_file_not_found(tmp_path):
    msg = load_error(tmp_path / "absent.safetensors", FileNotFoundError)
    assert "no such file" in msg


def test_directory_is_os_error(tmp_path):
    load_error(tmp_path, OSError)


def test_truncated_file(tmp_path):
    save_file(good_tensors(), tmp_path / "m.safetensors", metadata=good_metadata())
    data = (tmp_path / "m.safetensors").read_bytes()
    (tmp_path / "m.safetensors").write_bytes(data[:-10])
    assert "truncated" in load_error(tmp_path / "m.safetensors")
    (tmp_path / "m.safetensors").write_bytes(data[:5])
    assert "truncated" in load_error(tmp_path / "m.safetensors")


def test_header_length_beyond_file(tmp_path):
    (tmp_path / "m").write_bytes(struct.pack("<Q", 1000) + b"{}")
    assert "beyond the end of the file" in load_error(tmp_path / "m")


def test_absurd_header_length(tmp_path):
    (tmp_path / "m").write_bytes(struct.pack("<Q", 2**62) + b"{}")
    assert "absurdly large" in load_error(tmp_path / "m")


def test_invalid_json(tmp_path):
    assert "invalid JSON" in load_error(raw_file(tmp_path / "m", b'{"a": [1, 2'))


def test_unknown_dtype(tmp_path):
    header = {"a": {"dtype": "Q7", "shape": [1], "data_offsets": [0, 4]}}
    assert "unknown dtype 'Q7'" in load_error(raw_file(tmp_path / "m", header, b"\0" * 4))


def test_offsets_out_of_range(tmp_path):
    header = {"a": {"dtype": "F32", "shape": [2], "data_offsets": [8, 16]}}
    assert "offsets out of range" in load_error(raw_file(tmp_path / "m", header, b"\0" * 8))


def test_overlapping_offsets(tmp_path):
    header = {"a": {"dtype": "F32", "shape": [2], "data_offsets": [0, 8]},
              "b": {"dtype": "F32", "shape": [2], "data_offsets": [4, 12]}}  # fmt: skip
    assert "overlap" in load_error(raw_file(tmp_path / "m", header, b"\0" * 12))


def test_shape_not_fitting_the_byte_range(tmp_path):
    header = {"a": {"dtype": "F32", "shape": [3], "data_offsets": [0, 8]}}
    assert "needs 12 bytes" in load_error(raw_file(tmp_path / "m", header, b"\0" * 8))


def test_missing_tensor(tmp_path):
    tensors = good_tensors()
    del tensors["head.bias"]
    save_file(tensors, tmp_path / "m", metadata=good_metadata())
    assert "missing tensor 'head.bias'" in load_error(tmp_path / "m")


def test_extra_tensor(tmp_path):
    tensors = good_tensors() | {"lstm.weight_ih_l1": np.zeros((32, 8), np.float32)}
    save_file(tensors, tmp_path / "m", metadata=good_metadata())
    assert "unexpected tensor 'lstm.weight_ih_l1'" in load_error(tmp_path / "m")


def test_shape_not_fitting_the_metadata(tmp_path):
    save_file(good_tensors(), tmp_path / "m", metadata=good_metadata() | {"hidden": "16"})
    assert "from the metadata" in load_error(tmp_path / "m")


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_weight(tmp_path, bad):
    tensors = good_tensors()
    tensors["lstm.weight_hh_l0"][3, 2] = bad
    save_file(tensors, tmp_path / "m", metadata=good_metadata())
    msg = load_error(tmp_path / "m")
    assert "'lstm.weight_hh_l0' holds a non-finite value" in msg and "flat index 26" in msg


@pytest.mark.parametrize(
    ("key", "value", "problem"),
    [
        ("feature_set", "state", "feature set 'state' with nx = 4 needs 10, got 6"),
        ("nx", "5", "needs 7, got 6"),
        ("window", "0", "window: expected 1..64, got 0"),
        ("window", "five", "'window' is not an integer"),
        ("dt", "-0.01", "dt: expected a sampling time"),
        ("format", "other", "'format' must be 'lbmpc.residual_lstm'"),
    ],
)
def test_metadata_mismatch(tmp_path, key, value, problem):
    save_file(good_tensors(), tmp_path / "m", metadata=good_metadata() | {key: value})
    assert problem in load_error(tmp_path / "m")


def test_missing_metadata_key(tmp_path):
    meta = good_metadata()
    del meta["dt"]
    save_file(good_tensors(), tmp_path / "m", metadata=meta)
    assert "lacks the key 'dt'" in load_error(tmp_path / "m")


def test_export_refuses_metadata_inconsistent_with_the_model(tmp_path):
    # The layout check of the loader (test_metadata_mismatch) is also made by export, before writing.
    torch.manual_seed(0)
    model = ResidualLSTM(6, 4, hidden=8, layers=1)
    norm = Normalization(np.zeros(6), np.ones(6), np.zeros(4), np.ones(4))
    meta = {"feature_set": "state", "nx": 4, "window": 5, "dt": 0.01, "nominal_fingerprint": "abc"}
    with pytest.raises(ValueError, match="feature set 'state'"):
        export(model, tmp_path / "m.safetensors", norm, meta)
    assert not (tmp_path / "m.safetensors").exists()


def test_predict_rejects_bad_windows():
    lstm = lbmpc.Lstm.random(nx=4, hidden=8, layers=1, window=5)
    with pytest.raises(ValueError, match=r"window: expected shape \(5, 6\), got \(4, 6\)"):
        lstm.predict(np.zeros((4, 6)))
    w = np.zeros((5, 6))
    w[1, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        lstm.predict(w)
    with pytest.raises(ValueError, match=r"hidden: expected 8\.\.1024, got 4"):
        lbmpc.Lstm.random(hidden=4)
