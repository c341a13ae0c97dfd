"""Runs of any plant, recorded or logged on disk: the data that ``lbmpc fit --data`` learns from.

A run is one open- or closed-loop trajectory sampled every ``dt`` seconds: the states x_0 .. x_n (n+1, nx) and the
inputs u_0 .. u_{n-1} (n, nu), where u_k is the input applied (held) from sample k to sample k+1, so x_{k+1}
follows from x_k under u_k; no input follows the last state. ``record`` makes one from any object with
``step(x, u)`` (the ``Plant`` protocol; ``lbmpc.plant.ActualPlant`` is one, a real robot's driver can be another),
``save_run`` writes it and ``load_runs`` reads and checks logged runs. For the arm, x = [q, qdot] with
q = [theta1, theta2, delta_1 .. delta_m] (``lbmpc.learning.state_layout``) and u the two joint torques [N m].

File formats (chosen by the suffix; docs/logged_data.md has examples):

- ``.npz`` (``numpy.savez``): arrays ``x`` (n+1, nx), ``u`` (n, nu) and ``dt`` (a scalar, [s]); real numbers;
  other arrays are ignored.
- ``.csv``: a header ``t,x0,..,x{nx-1},u0,..,u{nu-1}`` (these columns in this order), then one row per sample
  k = 0 .. n: the time t_k [s], the state x_k and the input u_k. The last row's u cells are empty (no input
  follows the last state); every other cell holds a finite number. t must be evenly spaced (every step within
  0.1 % of the median step, so timestamps printed to a microsecond pass); dt is the mean step (t_n - t_0) / n;
  ``save_run`` writes t_k = k dt and every number with Python's ``repr``, which reads back exactly. Blank lines are
  skipped; spaces around cells are allowed.

Both need n >= 1. ``load_runs`` stops at the first bad file with a ValueError naming the file and the problem:
a file that does not exist, is empty or has an unknown suffix; missing arrays or columns; wrong shapes (1-D arrays,
x without n+1 rows for n inputs); NaN or inf (with the row and column); uneven t; a dt other than the expected
one or than the first file's (relative tolerance 1e-6); nx or nu other than the expected ones or than the first
file's.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
import zipfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
from tqdm import tqdm

__all__ = ["DT_RTOL", "Plant", "Run", "load_runs", "record", "save_run"]

DT_RTOL = 1e-6  # relative tolerance of a run's dt against the expected dt
T_STEP_RTOL = 1e-3  # a CSV's time steps may differ from their mean by this fraction of dt (printed timestamps)


class Plant(Protocol):
    """Anything that advances a state by one sample: ``step(x, u) -> x_next``.

    ``x`` (nx,) is the state, ``u`` (nu,) the input held over one sample, both numpy float arrays; the result is
    the state one sample later (nx,). A plant may also have ``dt`` [s], its sampling time (``record`` uses it).
    ``lbmpc.plant.ActualPlant`` is one; so is a wrapper around a real robot's driver that applies u for dt and
    returns the measured state.
    """

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class Run:
    """One run: states ``x`` (n+1, nx), inputs ``u`` (n, nu) (u_k is held from sample k to k+1), sampling time
    ``dt`` [s], and ``source``, where it came from (a file name or the plant's class). Checked on creation:
    ValueError naming the source and the problem."""

    x: np.ndarray
    u: np.ndarray
    dt: float
    source: str = "run"

    def __post_init__(self) -> None:
        x, u = (_real_array(self.source, name, a) for name, a in (("x", self.x), ("u", self.u)))
        if x.ndim != 2 or u.ndim != 2:
            raise ValueError(
                f"{self.source}: expected 2-D arrays x (n+1, nx) and u (n, nu), got shapes {x.shape} and {u.shape}"
            )
        n = u.shape[0]
        if n < 1 or x.shape[0] != n + 1 or x.shape[1] < 1 or u.shape[1] < 1:
            raise ValueError(
                f"{self.source}: expected x with n+1 rows for n >= 1 inputs (x (n+1, nx), u (n, nu)), got x of shape "
                f"{x.shape} and u of shape {u.shape}"
            )
        for name, a in (("x", x), ("u", u)):
            bad = np.argwhere(~np.isfinite(a))
            if len(bad):
                k, j = bad[0]
                raise ValueError(
                    f"{self.source}: {name} row {k} (sample {k}), column {name}{j} is {a[k, j]}: expected finite values"
                )
        dt = float(self.dt)
        if not math.isfinite(dt) or dt <= 0.0:
            raise ValueError(f"{self.source}: dt: expected a finite value > 0 [s], got {self.dt!r}")
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "u", u)
        object.__setattr__(self, "dt", dt)

    @property
    def n(self) -> int:
        """Number of inputs (transitions)."""
        return self.u.shape[0]

    @property
    def nx(self) -> int:
        return self.x.shape[1]

    @property
    def nu(self) -> int:
        return self.u.shape[1]

    @property
    def t(self) -> np.ndarray:
        """Sample times k dt, k = 0 .. n [s]."""
        return np.arange(self.n + 1) * self.dt


def _real_array(source: str, name: str, value: object) -> np.ndarray:
    a = np.asarray(value)
    if a.dtype.kind not in "biuf":
        raise ValueError(f"{source}: {name}: expected real numbers, got dtype {a.dtype}")
    return a.astype(np.float64)


def record(plant: Plant, x0: np.ndarray, inputs: np.ndarray, *, dt: float | None = None, progress: bool = False) -> Run:
    """Apply ``inputs`` (n, nu) to ``plant`` from ``x0`` (nx,): x_{k+1} = plant.step(x_k, u_k), recorded as a Run.

    ``dt`` [s] is the plant's ``dt`` if it has one (then ``dt``, if given, must equal it), else required.
    """
    source = type(plant).__name__
    plant_dt = getattr(plant, "dt", None)
    if plant_dt is not None and dt is not None and not math.isclose(float(dt), float(plant_dt), rel_tol=DT_RTOL):
        raise ValueError(f"dt: expected the plant's dt = {plant_dt!r} s or None, got {dt!r}")
    dt = plant_dt if dt is None else dt
    if dt is None:
        raise ValueError(f"dt: {source} has no dt attribute: give the sampling time, record(..., dt=...)")
    x0 = np.asarray(x0, dtype=float)
    if x0.ndim != 1 or x0.size < 1 or not np.all(np.isfinite(x0)):
        raise ValueError(f"x0: expected a finite 1-D array (nx,), got shape {x0.shape}")
    inputs = np.asarray(inputs, dtype=float)
    if inputs.ndim != 2 or inputs.shape[0] < 1 or inputs.shape[1] < 1 or not np.all(np.isfinite(inputs)):
        raise ValueError(f"inputs: expected a finite array of shape (n, nu) with n >= 1, got shape {inputs.shape}")
    x = np.empty((inputs.shape[0] + 1, x0.size))
    x[0] = x0
    for k in tqdm(range(inputs.shape[0]), desc="record", unit="step", disable=not progress, leave=False):
        x_next = np.asarray(plant.step(x[k].copy(), inputs[k].copy()), dtype=float)
        if x_next.shape != x0.shape or not np.all(np.isfinite(x_next)):
            raise ValueError(
                f"{source}.step at sample {k}: expected a finite state of shape {x0.shape}, got shape "
                f"{x_next.shape}{'' if x_next.shape != x0.shape else ' with NaN or inf'}"
            )
        x[k + 1] = x_next
    return Run(x, inputs.copy(), dt, source)


def save_run(run: Run, path: str | os.PathLike) -> Path:
    """Write ``run`` to ``path`` (.npz or .csv, module docstring) and return the path."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npz":
        np.savez(path, x=run.x, u=run.u, dt=np.float64(run.dt))
    elif suffix == ".csv":
        with path.open("w", newline="") as f:
            writer = csv.writer(f, lineterminator="\n")
            writer.writerow(["t", *_names("x", run.nx), *_names("u", run.nu)])
            for k in range(run.n + 1):
                u = [repr(float(v)) for v in run.u[k]] if k < run.n else [""] * run.nu
                writer.writerow([repr(k * run.dt), *(repr(float(v)) for v in run.x[k]), *u])
    else:
        raise ValueError(f"{path}: unknown suffix {path.suffix!r}: expected .npz or .csv")
    return path


def _names(prefix: str, count: int) -> list[str]:
    return [f"{prefix}{i}" for i in range(count)]


def load_runs(
    paths: str | os.PathLike | Iterable[str | os.PathLike],
    dt: float | None = None,
    nx: int | None = None,
    nu: int | None = None,
) -> list[Run]:
    """Read and check logged runs (.npz or .csv, module docstring), one Run per file, in order.

    Args:
        paths: one file or several.
        dt: the expected sampling time [s] (None: the first file's); every file's dt must match it.
        nx, nu: the expected state and input sizes (None: the first file's); every file must have them.
    Raises:
        ValueError naming the file and the problem (module docstring) at the first bad file.
    """
    paths = [Path(paths)] if isinstance(paths, str | os.PathLike) else [Path(p) for p in paths]
    if not paths:
        raise ValueError("paths: expected at least one file, got none")
    runs: list[Run] = []
    dt_of = "the expected"
    for path in paths:
        run = _load(path)
        for name, expected, value in (("nx", nx, run.nx), ("nu", nu, run.nu)):
            if expected is not None and value != expected:
                raise ValueError(f"{path}: {name} = {value}, expected {name} = {expected}")
        if dt is not None and not math.isclose(run.dt, dt, rel_tol=DT_RTOL):
            raise ValueError(f"{path}: dt = {run.dt!r} s does not match {dt_of} dt = {dt!r} s")
        if runs:
            first = runs[0]
            for name in ("nx", "nu"):
                if getattr(run, name) != getattr(first, name):
                    raise ValueError(
                        f"{path}: {name} = {getattr(run, name)} differs from {name} = {getattr(first, name)} of "
                        f"{first.source}"
                    )
        if dt is None:
            dt, dt_of = run.dt, f"the first file's ({run.source})"
        runs.append(run)
    return runs


def _load(path: Path) -> Run:
    if not path.exists():
        raise ValueError(f"{path}: no such file")
    if not path.is_file():
        raise ValueError(f"{path}: not a file")
    suffix = path.suffix.lower()
    if suffix not in (".npz", ".csv"):
        raise ValueError(f"{path}: unknown suffix {path.suffix!r}: expected .npz or .csv")
    if path.stat().st_size == 0:
        raise ValueError(f"{path}: the file is empty")
    return _load_npz(path) if suffix == ".npz" else _load_csv(path)


def _load_npz(path: Path) -> Run:
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: data[name] for name in data.files}
    except (OSError, EOFError, ValueError, zipfile.BadZipFile) as error:
        raise ValueError(f"{path}: not a readable .npz file ({error})") from error
    missing = [name for name in ("x", "u", "dt") if name not in arrays]
    if missing:
        raise ValueError(
            f"{path}: missing array(s) {', '.join(missing)} (found: {', '.join(arrays) or 'none'}); a run's .npz "
            "holds x (n+1, nx), u (n, nu) and the scalar dt [s]"
        )
    x, u, dt = arrays["x"], arrays["u"], arrays["dt"]
    dt = _real_array(str(path), "dt", dt)
    if dt.size != 1 or dt.ndim > 1:
        raise ValueError(f"{path}: dt: expected a scalar [s], got an array of shape {dt.shape}")
    return Run(x, u, float(dt.reshape(())), str(path))


def _load_csv(path: Path) -> Run:
    text = path.read_text()
    rows = [(line, row) for line, row in enumerate(csv.reader(io.StringIO(text)), start=1) if "".join(row).strip()]
    if not rows:
        raise ValueError(f"{path}: the file is empty")
    header = [name.strip() for name in rows[0][1]]
    nx, nu = _check_header(path, header)
    data = rows[1:]
    if len(data) < 2:
        raise ValueError(f"{path}: expected at least 2 rows of samples (one input), got {len(data)}")
    width = 1 + nx + nu
    values = np.empty((len(data), width))
    last = len(data) - 1
    for i, (line, row) in enumerate(data):
        if len(row) != width:
            raise ValueError(f"{path}: line {line}: expected {width} cells (t, x0..x{nx - 1}, u0..u{nu - 1}), "
                             f"got {len(row)}")  # fmt: skip
        cells = [cell.strip() for cell in row]
        if i == last:
            if any(cells[1 + nx :]):
                raise ValueError(
                    f"{path}: line {line} (the last sample): the u cells must be empty, no input follows the last state"
                )
            cells[1 + nx :] = ["nan"] * nu
        for j, cell in enumerate(cells[: 1 + nx] if i == last else cells):
            name = header[j]
            if not cell:
                raise ValueError(f"{path}: line {line}, column {name}: empty cell (only the last row's u cells are)")
            try:
                value = float(cell)
            except ValueError:
                raise ValueError(f"{path}: line {line}, column {name}: {cell!r} is not a number") from None
            if not math.isfinite(value):
                raise ValueError(f"{path}: line {line} (sample {i}), column {name} is {cell}: expected finite values")
            values[i, j] = value
    t = values[:, 0]
    steps = np.diff(t)
    typical = float(np.median(steps))
    uneven = np.flatnonzero(~(np.abs(steps - typical) <= T_STEP_RTOL * abs(typical)) | (steps <= 0.0))
    if len(uneven):
        k = uneven[0]
        raise ValueError(
            f"{path}: t is not evenly spaced: line {data[k + 1][0]}: t = {float(t[k + 1])!r} s is "
            f"{float(steps[k])!r} s after the previous sample, the median step is {typical!r} s (tolerance "
            f"{T_STEP_RTOL:g} of it)"
        )
    dt = (t[-1] - t[0]) / (len(t) - 1)
    return Run(values[:, 1 : 1 + nx], values[:-1, 1 + nx :], dt, str(path))


def _check_header(path: Path, header: list[str]) -> tuple[int, int]:
    """(nx, nu) of a header t,x0..x{nx-1},u0..u{nu-1}, else ValueError naming the missing or unknown columns."""
    expected_form = "t,x0,..,x{nx-1},u0,..,u{nu-1}"
    unknown = [name for name in header if name != "t" and not re.fullmatch(r"[xu](0|[1-9]\d*)", name)]
    if unknown:
        raise ValueError(f"{path}: line 1: unknown column(s) {', '.join(map(repr, unknown))}: expected {expected_form}")
    duplicate = sorted({name for name in header if header.count(name) > 1})
    if duplicate:
        raise ValueError(f"{path}: line 1: duplicate column(s) {', '.join(duplicate)}")
    if "t" not in header:
        raise ValueError(f"{path}: line 1: missing column t (the sample time [s]): expected {expected_form}")
    counts = {}
    for prefix, what in (("x", "state"), ("u", "input")):
        indices = {int(name[1:]) for name in header if name[0] == prefix}
        count = max(indices) + 1 if indices else 0
        missing = [f"{prefix}{i}" for i in range(max(count, 1)) if i not in indices]
        if missing:
            raise ValueError(
                f"{path}: line 1: missing column(s) {', '.join(missing)} (the {what} columns): expected {expected_form}"
            )
        counts[prefix] = count
    nx, nu = counts["x"], counts["u"]
    if header != ["t", *_names("x", nx), *_names("u", nu)]:
        raise ValueError(f"{path}: line 1: expected the columns in the order {expected_form}, got {','.join(header)}")
    return nx, nu
