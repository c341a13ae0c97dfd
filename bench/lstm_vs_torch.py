"""One window prediction: the C++ lbmpc.Lstm against the same PyTorch model, one thread, in the same run.

    .venv/bin/python bench/lstm_vs_torch.py [--build build/release]

Builds ResidualLSTM models (hidden 64 and 512, 2 layers, p = 5, n_in = 10) with seeded random weights, exports
them, times them in PyTorch (torch.set_num_threads(1), torch.inference_mode, eval mode, one (1, 5, 10) window,
normalization not included) and through lbmpc.Lstm.predict, then runs the C++ benchmark `lstm_latency` on the
exported files (predict_into, float32, one thread, normalization included) and prints one JSON object with the times
and the ratio.
Times are the best of many blocks of about 1 ms (the machine is shared); medians are printed beside them.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

import lbmpc
from lbmpc.learning import Normalization, ResidualLSTM, export

REPO = Path(__file__).resolve().parents[1]


def latency_us(call, seconds: float = 0.5) -> tuple[float, float]:
    """(best, median) over blocks of about 1 ms of the mean time per call [us] (the machine is shared)."""
    for _ in range(20):
        call()
    start = time.perf_counter()
    for _ in range(5):
        call()
    first = (time.perf_counter() - start) / 5
    calls = max(1, int(1e-3 / first))
    per_call = []
    for _ in range(max(31, int(seconds / (first * calls)))):
        start = time.perf_counter()
        for _ in range(calls):
            call()
        per_call.append((time.perf_counter() - start) / calls)
    return float(np.min(per_call) * 1e6), float(np.median(per_call) * 1e6)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--build", type=Path, default=REPO / "build" / "release", help="CMake build folder")
    args = parser.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    n_in, nx, window = 10, 8, 5
    norm = Normalization(rng.normal(size=n_in), rng.uniform(0.5, 2, n_in), rng.normal(size=nx), rng.uniform(0.5, 2, nx))
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        paths, models = [], []
        for hidden in (64, 512):
            torch.manual_seed(hidden)
            model = ResidualLSTM(n_in, nx, hidden=hidden, layers=2).eval()
            meta = {"feature_set": "paper", "nx": nx, "window": window, "dt": 0.01, "nominal_fingerprint": "bench"}
            paths.append(export(model, Path(tmp) / f"h{hidden}.safetensors", norm, meta))
            models.append(model)
        z = torch.from_numpy(rng.normal(size=(1, window, n_in)).astype(np.float32))
        with torch.inference_mode():
            torch_us = [latency_us(lambda m=m: m(z)) for m in models]
        raw = norm.x_mean + norm.x_std * z[0].double().numpy()
        loaded = [lbmpc.Lstm.load(p, precision="float32") for p in paths]
        binding_us = [latency_us(lambda lstm=lstm: lstm.predict(raw)) for lstm in loaded]
        run = subprocess.run(
            [str(args.build / "bench" / "lstm_latency"), "--threads", "1", "--precision", "float32", *map(str, paths)],
            capture_output=True,
            text=True,
            check=True,
        )
        cpp = json.loads(run.stdout)
    for k, hidden in enumerate((64, 512)):
        c = cpp["runs"][k]["window_us"]
        results.append(
            {
                "hidden": hidden,
                "cpp_predict_into_us": c["best"],
                "cpp_predict_into_median_us": c["median"],
                "cpp_from_python_predict_us": round(binding_us[k][0], 3),
                "torch_us": round(torch_us[k][0], 3),
                "torch_median_us": round(torch_us[k][1], 3),
                "torch_over_cpp": round(torch_us[k][0] / c["best"], 2),
                "bytes_bound_us": c["bytes_bound"],
                "mac_bound_us": c["mac_bound"],
            }
        )
    print(json.dumps({"machine": cpp["machine"], "models": results}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
