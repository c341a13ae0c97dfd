"""The configuration of `lbmpc fit` and `lbmpc reproduce`: its TOML tables and keys, defined once, and the loader.

A config file (e.g. configs/paper.toml) has the tables of `Config`, each optional; a key left out takes its
default, the paper's value. A table is a frozen dataclass whose fields are its keys, each declared by ``key``:
type (the annotation), default, allowed values and help text. Constructing a table checks every key, so
``dataclasses.replace`` checks too. Errors are ValueError naming the table and the key, e.g.
``[model] hidden: expected 8..1024, got 4``.

To add a key: one ``key(...)`` field in its table class, e.g. in ``DataTable``
``source: str = key("paper", one_of("paper", "closed_loop"), "where the training data come from")``.
To add a table: one ``Table`` subclass with its ``NAME`` and one field of ``Config`` with that name, e.g.
``class ResidualTable(Table)`` with ``NAME = "residual"`` and ``model: str = key("lstm", one_of("lstm", "linear"),
"residual model")``, and ``residual: ResidualTable = field(default_factory=ResidualTable)`` in ``Config`` (plus its
name in ``FIT_TABLES`` if `lbmpc fit` reads it; its keys then become `lbmpc fit` options).

[mpc] and [feedback] hold fields of ``lbmpc.MpcSettings`` and ``lbmpc.baselines.FeedbackSettings``, which define
and check them; their sampling time is [data] dt, so they have no dt key.
"""

import math
import os
import re
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, ClassVar

from lbmpc._core import FEATURE_SETS, LSTM_LIMITS, MpcSettings
from lbmpc.baselines import FeedbackSettings
from lbmpc.plant_effects import FAMILIES as PLANT_FAMILIES

__all__ = [
    "FIT_TABLES",
    "TABLES",
    "TABLE_CLASSES",
    "Allowed",
    "Config",
    "DataTable",
    "ExperimentTable",
    "GateTable",
    "ModelTable",
    "PlantTable",
    "Table",
    "TrainingTable",
    "key",
    "load",
]


# ---- allowed values -----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Allowed:
    """The values a key accepts: a predicate and the words for the error message ("expected <text>")."""

    text: str
    test: Callable[[Any], bool]


def interval(lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False) -> Allowed:
    text = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    return Allowed(text, lambda v: (lo < v if lo_open else lo <= v) and (v < hi if hi_open else v <= hi))


def integers(lo: int, hi: int) -> Allowed:
    return Allowed(f"{lo}..{hi}", lambda v: lo <= v <= hi)


def lstm_limit(name: str) -> Allowed:
    """The range of an LSTM size in ``lbmpc.LSTM_LIMITS`` (what the C++ ``lbmpc.Lstm`` accepts)."""
    return integers(*LSTM_LIMITS[name])


def one_of(*choices: str) -> Allowed:
    return Allowed(" or ".join(choices), lambda v: v in choices)


POSITIVE = Allowed("a finite value > 0", lambda v: math.isfinite(v) and v > 0)
NON_NEGATIVE = Allowed("a finite value >= 0", lambda v: math.isfinite(v) and v >= 0)
FINITE = Allowed("a finite value", math.isfinite)
NON_NEGATIVE_INTEGER = Allowed(">= 0", lambda v: v >= 0)
BOOLEAN = Allowed("true or false", lambda v: True)  # the type check is the whole check
DEVICE = Allowed("cpu, cuda or cuda:N", lambda v: re.fullmatch(r"cpu|cuda(:\d+)?", v) is not None)


def key(default: Any, allowed: Allowed, help: str) -> Any:
    """A key of a table: its default, the values it accepts and one line of help (also `lbmpc fit --help`)."""
    return field(default=default, metadata={"allowed": allowed, "help": help})


# ---- types ---------------------------------------------------------------------------------------------------


def _number(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TypeError
    return float(value)


def _integer(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError
    return value


def _of_type(kind: type) -> Callable[[Any], Any]:
    def check(value: Any) -> Any:
        if not isinstance(value, kind):
            raise TypeError
        return value

    return check


def _numbers(value: Any) -> tuple[float, ...]:
    if not isinstance(value, list | tuple):
        raise TypeError
    return tuple(_number(v) for v in value)


# annotation -> (conversion that raises TypeError, the words for the error message)
_TYPES: dict[Any, tuple[Callable[[Any], Any], str]] = {
    float: (_number, "a number"),
    int: (_integer, "an integer"),
    str: (_of_type(str), "a string"),
    bool: (_of_type(bool), "true or false"),
    tuple[float, ...]: (_numbers, "a list of numbers"),
}


# ---- the tables ----------------------------------------------------------------------------------------------


class Table:
    """Base of the tables: on construction every key is converted to its annotated type and checked."""

    NAME: ClassVar[str]

    def __post_init__(self) -> None:
        for f in fields(self):
            convert, words = _TYPES[f.type]
            value = getattr(self, f.name)
            try:
                value = convert(value)
            except TypeError:
                raise ValueError(f"[{self.NAME}] {f.name}: expected {words}, got {value!r}") from None
            allowed: Allowed = f.metadata["allowed"]
            if not allowed.test(value):
                raise ValueError(f"[{self.NAME}] {f.name}: expected {allowed.text}, got {value!r}")
            object.__setattr__(self, f.name, value)
        self.check_together()

    def check_together(self) -> None:
        """Checks that involve several keys (ValueError naming the table and the keys)."""


@dataclass(frozen=True)
class PlantTable(Table):
    """[plant]: the actual plant the data come from."""

    NAME: ClassVar[str] = "plant"
    uncertainty: float = key(0.2, interval(0, 1, hi_open=True), "parameter perturbation level of the actual plant")
    n_modes: int = key(2, integers(1, 4), "assumed modes of the flexible link")
    noise_variance: float = key(0.2, NON_NEGATIVE, "joint-torque noise variance [(N m)^2], held over one sample")
    substeps: int = key(1, integers(1, 100), "RK4 substeps per sample (plant and nominal model)")
    family: str = key(
        "parametric", one_of(*PLANT_FAMILIES),
        "unmodeled effects of the actual plant (lbmpc.plant_effects): parametric (none), friction, actuator, "
        "backlash, tilt or full (all of them)",
    )  # fmt: skip
    effect_substeps: int = key(
        10, integers(1, 1000), "RK4 substeps per sample of a plant with unmodeled effects (the effects are stiffer)"
    )


@dataclass(frozen=True)
class DataTable(Table):
    """[data]: the excitation, the sampling and the residual data set."""

    NAME: ClassVar[str] = "data"
    duration: float = key(150.0, POSITIVE, "excitation length [s]")
    dt: float = key(0.01, interval(0, 1, lo_open=True), "sampling time [s] (also of the controllers)")
    amplitude: float = key(6.0, FINITE, "excitation u_k = -amplitude cos(omega k dt) on both joints [N m]")
    omega: float = key(0.1, FINITE, "excitation frequency [rad/s]")
    feature_set: str = key("paper", one_of(*FEATURE_SETS), 'feature rows: "paper" [dx, u] or "state" [x, dx, u]')
    window: int = key(5, lstm_limit("window"), "p, rows per window")
    train_fraction: float = key(0.8, interval(0, 1, lo_open=True, hi_open=True), "first part train, rest test")
    source: str = key(
        "paper", one_of("paper", "closed_loop"),
        'training data: "paper" (the cosine excitation above) or "closed_loop" (MPC runs on random training paths)',
    )  # fmt: skip
    training_paths: int = key(
        4, integers(1, 1000), "closed_loop: random training paths per round (never the evaluation)"
    )
    rounds: int = key(0, integers(0, 100), "closed_loop: refits after the first, each on the data of the last model")


@dataclass(frozen=True)
class ModelTable(Table):
    """[model]: the learned model: the residual LSTM, a linear residual or the arm with fitted physics."""

    NAME: ClassVar[str] = "model"
    kind: str = key(
        "lstm", one_of("lstm", "linear", "parametric", "physics", "hybrid", "physics_lstm"),
        "the residual LSTM, the linear residual on physics-shaped features, the arm with fitted inertias and "
        "stiffness (parametric), also with fitted joint friction and in-plane gravity (physics), or physics plus "
        "the linear residual (hybrid) or the residual LSTM (physics_lstm) of its remaining one-step error",
    )  # fmt: skip
    hidden: int = key(512, lstm_limit("hidden"), "lstm, physics_lstm: LSTM units per layer")
    layers: int = key(2, lstm_limit("layers"), "lstm, physics_lstm: stacked LSTM layers")
    dropout: float = key(0.3, interval(0, 1, hi_open=True), "between LSTM layers only (PyTorch semantics)")
    ridge: float = key(1e-6, NON_NEGATIVE, "linear, hybrid: ridge penalty per sample on the standardized features")
    prior_std: float = key(0.5, POSITIVE, "parametric, physics, hybrid, physics_lstm: prior std of each log ratio")
    friction_prior_std: float = key(
        10.0, POSITIVE,
        "physics, hybrid, physics_lstm: prior std of each friction coordinate theta, friction = 0.1 softplus(theta) "
        "[N m s/rad or N m]",
    )  # fmt: skip
    gravity: bool = key(True, BOOLEAN, "physics, hybrid, physics_lstm: also fit in-plane gravity")
    gravity_prior_std: float = key(9.81, POSITIVE, "physics, hybrid, physics_lstm: prior std of each gravity [m/s^2]")
    precision: str = key(
        "bfloat16",
        one_of("bfloat16", "float32"),
        "lstm, physics_lstm: weight storage of the C++ LSTM in the controller (lbmpc.Lstm.load)",
    )


@dataclass(frozen=True)
class TrainingTable(Table):
    """[training]: Adam on the normalized residual."""

    NAME: ClassVar[str] = "training"
    lr: float = key(5e-4, POSITIVE, "Adam learning rate")
    epochs: int = key(6, integers(1, 10000), "passes over the training windows")
    batch_size: int = key(64, integers(1, 1_000_000), "windows per mini-batch")
    device: str = key("cpu", DEVICE, "torch device")
    threads: int = key(1, integers(0, 1024), "torch CPU threads (0: PyTorch's default; 1: no stalls on shared cores)")
    seed: int = key(0, NON_NEGATIVE_INTEGER, "perturbation signs, torque noise, weight init, dropout, batch order")


@dataclass(frozen=True)
class ExperimentTable(Table):
    """[experiment]: what `lbmpc reproduce` runs."""

    NAME: ClassVar[str] = "experiment"
    levels: tuple[float, ...] = key(
        (0.2, 0.4),
        Allowed("a non-empty list of values in [0, 1)", lambda v: len(v) > 0 and all(0 <= x < 1 for x in v)),
        "parameter perturbation levels of the actual plant",
    )
    seeds: int = key(1, integers(1, 10000), "seeds 0 .. seeds-1 per level: perturbation signs, data noise, LSTM init")
    duration: float = key(20.0, POSITIVE, "length of the reference trajectories [s]")
    run_time: float = key(20.0, POSITIVE, "closed-loop run [s]: the first run_time seconds of the references")
    noise_variance: float = key(0.2, NON_NEGATIVE, "closed-loop joint-torque noise variance [(N m)^2]")
    noise_seed_offset: int = key(1000, NON_NEGATIVE_INTEGER, "closed-loop noise seed = seed + this offset")
    circle_radius: float = key(0.2, POSITIVE, "default trajectory: circle radius [m]")
    lemniscate_depth: float = key(0.25, POSITIVE, "held-out figure eight: inward extent [m]")
    lemniscate_width: float = key(0.12, POSITIVE, "held-out figure eight: lateral extent [m]")
    reference: str = key("feasible", one_of("feasible", "rigid"), "state/input reference of all the controllers")
    lbmpc_reference: str = key(
        "nominal", one_of("nominal", "model"),
        "feasible reference of LB-MPC: the nominal model's motion, or the motion of its own learned model",
    )  # fmt: skip
    trajectories: str = key(
        "evaluation", one_of("evaluation", "validation"),
        "run on the circle and the held-out figure eight, or on random validation paths (to choose a recipe)",
    )  # fmt: skip
    validation_paths: int = key(4, integers(1, 1000), "validation: random paths per level and seed")

    def check_together(self) -> None:
        if self.run_time > self.duration:
            raise ValueError(
                f"[experiment] run_time: expected at most duration = {self.duration}, got {self.run_time!r}"
            )


@dataclass(frozen=True)
class GateTable(Table):
    """[gate]: the validation gate of a learned model (``lbmpc.validation_gate``): LB-MPC and nominal MPC in closed
    loop on random validation paths (never the evaluation paths); the learned model is used only if it is better."""

    NAME: ClassVar[str] = "gate"
    enabled: bool = key(True, BOOLEAN, "run the gate (false: always use the model)")
    paths: int = key(2, integers(1, 100), "random validation paths")
    run_time: float = key(15.0, POSITIVE, "closed-loop run on each validation path [s]")
    margin: float = key(
        0.02, interval(0, 1, hi_open=True),
        "the model is used only if its mean validation tip RMSE is below (1 - margin) x nominal MPC's",
    )  # fmt: skip
    max_ratio: float = key(
        1.0, POSITIVE, "and only if its tip RMSE on no validation path is above max_ratio x nominal MPC's"
    )


def _settings_keys(settings_class: type) -> set[str]:
    """The fields of a settings class: a dataclass's fields or a bound C++ class's properties, without dt."""
    if hasattr(settings_class, "__dataclass_fields__"):
        names = {f.name for f in fields(settings_class)}
    else:
        names = {name for name, value in vars(settings_class).items() if isinstance(value, property)}
    return names - {"dt"}


# Tables whose keys and checks belong to a settings class of the library: table -> the class.
_SETTINGS_TABLES: dict[str, type] = {"mpc": MpcSettings, "feedback": FeedbackSettings}


@dataclass(frozen=True)
class Config:
    """Every setting of `lbmpc fit` and `lbmpc reproduce`, one field per table of the config file."""

    plant: PlantTable = field(default_factory=PlantTable)
    data: DataTable = field(default_factory=DataTable)
    model: ModelTable = field(default_factory=ModelTable)
    training: TrainingTable = field(default_factory=TrainingTable)
    mpc: dict[str, Any] = field(default_factory=dict)  # lbmpc.MpcSettings fields; absent ones: library defaults
    feedback: dict[str, Any] = field(default_factory=dict)  # lbmpc.baselines.FeedbackSettings fields
    experiment: ExperimentTable = field(default_factory=ExperimentTable)
    gate: GateTable = field(default_factory=GateTable)

    def __post_init__(self) -> None:
        for table in _SETTINGS_TABLES:
            self._settings(table)  # unknown keys and bad values fail here, before any work

    def _settings(self, table: str) -> Any:
        settings_class = _SETTINGS_TABLES[table]
        values = getattr(self, table)
        if "dt" in values:
            raise ValueError(f"[{table}] dt: unknown key (the sampling time is [data] dt)")
        _check_keys(table, values, _settings_keys(settings_class))
        try:
            settings = settings_class(dt=self.data.dt, **values)
            settings.validate()
        except (TypeError, ValueError) as error:
            raise ValueError(f"[{table}] {error}") from None
        return settings

    def mpc_settings(self) -> MpcSettings:
        """``lbmpc.MpcSettings`` of [mpc], dt = [data] dt."""
        return self._settings("mpc")

    def feedback_settings(self) -> FeedbackSettings:
        """``lbmpc.baselines.FeedbackSettings`` of [feedback], dt = [data] dt."""
        return self._settings("feedback")

    def as_dict(self) -> dict[str, dict[str, Any]]:
        """{table: {key: value}}, e.g. for results files."""
        return asdict(self)

    def with_values(self, values: Mapping[str, Mapping[str, Any]]) -> "Config":
        """A copy with ``{table: {key: value}}`` replaced, with the checks of a config file."""
        changes: dict[str, Any] = {}
        for table, entries in values.items():
            if table not in TABLES:
                raise ValueError(f"[{table}]: unknown table (expected one of {', '.join(TABLES)})")
            if not isinstance(entries, Mapping):
                raise ValueError(f"[{table}]: expected a table of keys, got {entries!r}")
            current = getattr(self, table)
            if isinstance(current, Table):
                _check_keys(table, entries, {f.name for f in fields(current)})
                changes[table] = replace(current, **entries)
            else:
                changes[table] = {**current, **entries}
        return replace(self, **changes)


# The table names, in file order, and the classes of those that are Table subclasses (not [mpc], [feedback]).
TABLES = tuple(f.name for f in fields(Config))
TABLE_CLASSES: dict[str, type[Table]] = {
    f.name: f.type for f in fields(Config) if isinstance(f.type, type) and issubclass(f.type, Table)
}
# The tables the `fit` job reads; `lbmpc fit` has one option per key of these (the names are unique over them).
FIT_TABLES = ("plant", "data", "model", "training")


def _check_keys(table: str, entries: Mapping[str, Any], known: set[str]) -> None:
    for name in entries:
        if name not in known:
            raise ValueError(f"[{table}] {name}: unknown key (expected one of {', '.join(sorted(known))})")


def load(path: str | os.PathLike | None = None, overrides: Mapping[str, Mapping[str, Any]] | None = None) -> Config:
    """The config of a TOML file (None: every default), then ``overrides`` {table: {key: value}} on top.

    Every table and key of the file must be known; errors about the file start with its path."""
    config = Config()
    if path is not None:
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"{path}: no such file")
        try:
            document = tomllib.loads(path.read_text())
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
            raise ValueError(f"{path}: invalid TOML: {error}") from error
        try:
            config = config.with_values(document)
        except ValueError as error:
            raise ValueError(f"{path}: {error}") from None
    if overrides:
        config = config.with_values(overrides)
    return config
