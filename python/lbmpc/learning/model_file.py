"""The residual-model file: a trained ResidualLSTM, its normalization and its metadata in one .safetensors file,
read by the C++ ``lbmpc.Lstm.load``."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import save_file

from lbmpc._core import FEATURE_SETS, LSTM_LIMITS, FeatureLayout
from lbmpc.learning.network import ResidualLSTM
from lbmpc.learning.normalization import Normalization

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "REQUIRED_METADATA", "export"]

FORMAT_NAME = "lbmpc.residual_lstm"  # C++ kLstmFormatName (cpp/include/lbmpc/lstm.hpp)
FORMAT_VERSION = "1"  # C++ kLstmFormatVersion
# What a controller must know to build the model's windows and to trust it: no defaults.
REQUIRED_METADATA = ("feature_set", "window", "nx", "dt", "nominal_fingerprint")
# Written by `export` from the model itself.
DERIVED_METADATA = ("format", "format_version", "n_in", "n_out", "hidden", "layers")


def _check_required(model: ResidualLSTM, metadata: dict[str, Any]) -> None:
    missing = [key for key in REQUIRED_METADATA if key not in metadata]
    if missing:
        raise ValueError(f"export: metadata: missing required key(s) {', '.join(missing)}")
    derived = [key for key in DERIVED_METADATA if key in metadata]
    if derived:
        raise ValueError(f"export: metadata: {', '.join(derived)} are written from the model, not given")
    feature_set, window, nx = metadata["feature_set"], metadata["window"], metadata["nx"]
    dt, fingerprint = metadata["dt"], metadata["nominal_fingerprint"]
    if feature_set not in FEATURE_SETS:
        raise ValueError(f"export: metadata feature_set: expected one of {FEATURE_SETS}, got {feature_set!r}")
    lo, hi = LSTM_LIMITS["window"]
    if isinstance(window, bool) or not isinstance(window, int | np.integer) or not lo <= window <= hi:
        raise ValueError(f"export: metadata window: expected an integer in {lo}..{hi}, got {window!r}")
    if isinstance(nx, bool) or not isinstance(nx, int | np.integer) or nx != model.n_out:
        raise ValueError(f"export: metadata nx: expected the model's n_out = {model.n_out}, got {nx!r}")
    width = FeatureLayout.of(feature_set, int(nx)).width
    if model.n_in != width:
        raise ValueError(
            f"export: the model's n_in = {model.n_in} is not the width {width} of feature set {feature_set!r} "
            f"with nx = {nx}"
        )
    if isinstance(dt, bool) or not isinstance(dt, int | float | np.number) or not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"export: metadata dt: expected a sampling time > 0 [s], got {dt!r}")
    if not isinstance(fingerprint, str) or not fingerprint:
        raise ValueError(f"export: metadata nominal_fingerprint: expected ArmParams.fingerprint(), got {fingerprint!r}")


def export(model: ResidualLSTM, path: str | os.PathLike, norm: Normalization, metadata: dict[str, Any]) -> Path:
    """Write `model` (float32 weights), `norm` (float64) and JSON-able `metadata` to one .safetensors file.

    Required metadata (ValueError naming the missing ones): feature_set (one of ``lbmpc.FEATURE_SETS``), window
    (rows per window), nx (= the model's n_out), dt [s] and nominal_fingerprint (``ArmParams.fingerprint()`` of
    the nominal model the residual belongs to). Optional: anything JSON-able (state_layout, training history,
    config...; non-string values are stored as JSON text). n_in, n_out, hidden, layers and the format come from
    the model.
    """
    _check_required(model, metadata)
    if norm.n_in != model.n_in or norm.n_out != model.n_out:
        raise ValueError(
            f"export: normalization sizes ({norm.n_in}, {norm.n_out}) differ from the model's "
            f"({model.n_in}, {model.n_out})"
        )
    meta = {**metadata, "window": int(metadata["window"]), "nx": int(metadata["nx"]), "dt": float(metadata["dt"])}
    meta.update(format=FORMAT_NAME, format_version=FORMAT_VERSION, n_in=model.n_in, n_out=model.n_out,
                hidden=model.hidden, layers=model.layers)  # fmt: skip
    text = {k: v if isinstance(v, str) else (repr(v) if isinstance(v, float) else json.dumps(v))
            for k, v in meta.items()}  # fmt: skip
    tensors = {k: v.detach().to("cpu", torch.float32).contiguous() for k, v in model.state_dict().items()}
    for name in ("x_mean", "x_std", "y_mean", "y_std"):
        tensors[f"norm.{name}"] = torch.from_numpy(getattr(norm, name).astype(np.float64))
    path = Path(path)
    save_file(tensors, str(path), metadata=text)
    return path
