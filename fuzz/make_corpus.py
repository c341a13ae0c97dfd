"""Seed corpus for fuzz/lstm_load_fuzzer: small weight files written by our exporter, and broken variants of them.

    python fuzz/make_corpus.py OUT_DIR

Valid seeds: lbmpc.learning.export of tiny ResidualLSTMs (hidden 8, one and two layers, "paper" and "state"
features; seeded). Broken seeds, each one mistake: truncated data, a header length past the end, a header that is
not JSON, a wrong dtype, shape or data offsets, wrong or missing format metadata, out-of-range sizes, a NaN weight.
Each broken file must be rejected with a documented error; the fuzzer starts from all of them.
"""

import json
import struct
import sys
from pathlib import Path

import numpy as np
import torch

import lbmpc
from lbmpc.learning import Normalization, ResidualLSTM, export

NX = 8


def tiny_model(path: Path, feature_set: str, layers: int, seed: int) -> bytes:
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    n_in = NX + 2 if feature_set == "paper" else 2 * NX + 2
    model = ResidualLSTM(n_in, NX, hidden=8, layers=layers, dropout=0.0)
    norm = Normalization(rng.normal(size=n_in), rng.uniform(0.5, 2, n_in), rng.normal(size=NX), rng.uniform(0.5, 2, NX))
    metadata = {
        "feature_set": feature_set,
        "nx": NX,
        "window": 5,
        "dt": 0.01,
        "nominal_fingerprint": lbmpc.ArmParams().fingerprint(),
    }
    export(model, path, norm, metadata)
    return path.read_bytes()


def split(data: bytes) -> tuple[dict, bytes]:
    (length,) = struct.unpack("<Q", data[:8])
    return json.loads(data[8 : 8 + length]), data[8 + length :]


def join(header: dict, body: bytes) -> bytes:
    text = json.dumps(header).encode()
    text += b" " * (-len(text) % 8)
    return struct.pack("<Q", len(text)) + text + body


def broken_variants(data: bytes) -> dict[str, bytes]:
    header, body = split(data)
    first = sorted(k for k in header if k != "__metadata__")[0]

    def edited(change) -> bytes:
        h = json.loads(json.dumps(header))
        change(h)
        return join(h, body)

    nan_body = bytearray(body)
    start = header["head.weight"]["data_offsets"][0]
    nan_body[start : start + 4] = struct.pack("<f", float("nan"))
    return {
        "empty": b"",
        "length_only": data[:8],
        "truncated": data[: len(data) // 2],
        "header_past_end": struct.pack("<Q", len(data)) + data[8:],
        "header_not_json": data[:8] + b"[" + data[9:],
        "wrong_dtype": edited(lambda h: h[first].update(dtype="F64")),
        "unknown_dtype": edited(lambda h: h[first].update(dtype="Q9")),
        "wrong_shape": edited(lambda h: h[first].update(shape=[h[first]["shape"][0] + 1, *h[first]["shape"][1:]])),
        "negative_shape": edited(lambda h: h[first].update(shape=[-1])),
        "offsets_reversed": edited(lambda h: h[first].update(data_offsets=h[first]["data_offsets"][::-1])),
        "offsets_past_end": edited(lambda h: h[first].update(data_offsets=[0, len(body) + 8])),
        "wrong_format": edited(lambda h: h["__metadata__"].update(format="something.else")),
        "no_metadata": edited(lambda h: h.pop("__metadata__")),
        "format_version_2": edited(lambda h: h["__metadata__"].update(format_version="2")),
        "window_zero": edited(lambda h: h["__metadata__"].update(window="0")),
        "hidden_huge": edited(lambda h: h["__metadata__"].update(hidden="100000")),
        "layers_text": edited(lambda h: h["__metadata__"].update(layers="two")),
        "missing_tensor": edited(lambda h: h.pop("head.bias")),
        "nan_weight": join(header, bytes(nan_body)),
    }


def main() -> int:
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    seeds = {}
    for name, feature_set, layers in (("paper_1", "paper", 1), ("paper_2", "paper", 2), ("state_1", "state", 1)):
        seeds[f"valid_{name}"] = tiny_model(out / f"valid_{name}.safetensors", feature_set, layers, seed=len(seeds))
    for name, data in broken_variants(seeds["valid_paper_1"]).items():
        (out / f"broken_{name}.safetensors").write_bytes(data)
    for name in seeds:  # the valid seeds must load, or the fuzzer would only ever see rejected files
        lbmpc.Lstm.load(out / f"{name}.safetensors")
    print(f"seed corpus: {len(list(out.iterdir()))} files in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
