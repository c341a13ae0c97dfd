"""The offline gate of models fitted to logged runs (lbmpc.offline_gate) and `lbmpc fit --data` of every kind."""

import json
import warnings

import numpy as np
import pytest

import lbmpc
from lbmpc import cli
from lbmpc.logs import record, save_run
from lbmpc.offline_gate import horizon_tip_errors, offline_gate, split_runs
from lbmpc.plant import paper_excitation
from lbmpc.validation_gate import GateWarning

DT = 0.01
H20 = {"horizon": 20, "dt": DT}


def friction_params():
    """The 20 % arm of seed 3 with viscous and Coulomb friction on both joints."""
    params = lbmpc.ArmParams().perturbed(0.2, 3)
    params.viscous_1 = params.viscous_2 = 0.5  # [N m s/rad]
    params.coulomb_1 = params.coulomb_2 = 0.5  # [N m]
    return params


class RobotWithFriction:
    """A user's plant with nothing but ``step``: the arm with joint friction, torque noise of variance 0.2 (N m)^2."""

    def __init__(self, noise_std=0.2**0.5, seed=0):
        self.arm = lbmpc.FlexibleArm(friction_params())
        self.noise_std, self.rng = noise_std, np.random.default_rng(seed)

    def step(self, x, u):
        return self.arm.step(x, u + self.noise_std * self.rng.normal(size=2), DT, 1)


@pytest.fixture(scope="module")
def friction_run():
    return record(RobotWithFriction(), np.zeros(8), paper_excitation(2000, DT), dt=DT)


def nominal_arm():
    return lbmpc.FlexibleArm(lbmpc.ArmParams())


def test_physics_on_logs_of_a_friction_arm_is_the_same_model_from_npz_and_csv_and_passes_the_gate(
    tmp_path, capsys, friction_run
):
    fitted = {}
    for suffix in (".npz", ".csv"):
        path = save_run(friction_run, tmp_path / f"run{suffix}")
        out = tmp_path / f"out{suffix}"
        code = cli.main(["fit", "--quiet", "--out", str(out), "--data", str(path), "--kind", "physics"])
        printed = capsys.readouterr()
        assert code == 0, printed.err
        assert "offline gate (open-loop prediction of the held-out last 20% of every run" in printed.out
        assert "chosen physics" in printed.out and "model used: physics" in printed.out
        metrics = json.loads((out / "fit_metrics.json").read_text())
        assert metrics["kind"] == metrics["fitted_kind"] == "physics"
        assert metrics["data"] == {"source": "logs", "files": [str(path)]}
        assert metrics["in_sample_vs_noise_free_residual"] is None and "actual_log_ratios" not in metrics
        gate = metrics["gate"]
        assert gate["gate"] == "offline" and gate["chosen"] == "physics" and gate["passed"] == {"physics": True}
        # the fit saw the first 80 %: 1600 of the 2000 transitions
        assert metrics["rounds"] == [{"round": 0, "transitions": 1600}]
        fitted[suffix] = json.loads((out / "parameters.json").read_text())
    assert fitted[".npz"] == fitted[".csv"]
    # Independent truths: the friction the data were made with, and the plant's own arm on the held-out part.
    values = fitted[".npz"]
    assert values["coulomb_1"] == pytest.approx(0.5, rel=0.3) and values["coulomb_2"] == pytest.approx(0.5, rel=0.3)
    _, held_out = split_runs([(friction_run.x, friction_run.u)])
    errors = {name: gate["mean_horizon_tip_error"][name] for name in ("physics", "nominal")}
    plant_error = np.mean(horizon_tip_errors(lbmpc.FlexibleArm(friction_params()), None, held_out, horizon=20,
                                             dt=DT, tip_arm=nominal_arm()))  # fmt: skip
    assert errors["physics"] < 0.2 * errors["nominal"]
    assert errors["physics"] < 2.0 * plant_error


def test_a_wrong_model_is_refused_with_a_gate_warning(friction_run):
    _, held_out = split_runs([(friction_run.x, friction_run.u)])
    wrong = lbmpc.ArmParams()
    wrong.J_L1 /= 3.0  # a third of the inertia: the arm responds 3x too fast
    plant = lbmpc.FlexibleArm(friction_params())
    with pytest.warns(GateWarning, match=r"offline gate: refused .* wrong: mean horizon tip error .* nominal model"):
        decision = offline_gate({"wrong": (lbmpc.FlexibleArm(wrong), None)}, nominal_arm(), held_out, horizon=20,
                                dt=DT)  # fmt: skip
    assert decision.chosen == "nominal" and decision.passed == {"wrong": False}
    assert decision.error["wrong"] > decision.nominal_error
    # beside the plant's own arm the wrong one is not chosen, without a warning
    with warnings.catch_warnings():
        warnings.simplefilter("error", GateWarning)
        decision = offline_gate({"wrong": (lbmpc.FlexibleArm(wrong), None), "plant": (plant, None)}, nominal_arm(),
                                held_out, horizon=20, dt=DT, margin=0.5)  # fmt: skip
    assert decision.chosen == "plant" and decision.passed == {"wrong": False, "plant": True}


class DelayResidual:
    """The exact residual of a plant whose input arrives one sample late, x_{k+1} = f(x_k, u_{k-1}), of the arm f:
    "state" features, a window of 2 rows [x, dx, u]: dx_{k+1} = f(x_k, u_{k-1}) - f(x_k, u_k)."""

    feature_set, window = "state", 2

    def __init__(self, arm):
        self.arm, self.layout = arm, lbmpc.FeatureLayout.of("state", arm.nx)

    def predict(self, window):
        c = self.layout
        x, u_now, u_before = window[1, c.x_column : c.x_column + 8], window[1, c.u_column :], window[0, c.u_column :]
        return self.arm.step(x, u_before, DT, 1) - self.arm.step(x, u_now, DT, 1)


class DelayedPlant:
    def __init__(self, arm):
        self.arm, self.u_before = arm, np.zeros(2)

    def step(self, x, u):
        x_next, self.u_before = self.arm.step(x, self.u_before, DT, 1), u.copy()
        return x_next


def test_the_rollout_with_the_exact_model_reproduces_the_logs_window_memory_included():
    arm = nominal_arm()
    rng = np.random.default_rng(4)
    inputs = rng.normal(scale=5.0, size=(300, 2))  # [N m], white: a one-sample delay matters
    run = record(DelayedPlant(arm), np.zeros(8), inputs, dt=DT)
    _, held_out = split_runs([(run.x, run.u)], holdout=0.5)
    exact = horizon_tip_errors(arm, DelayResidual(arm), held_out, horizon=10, dt=DT, starts=40)
    alone = horizon_tip_errors(arm, None, held_out, horizon=10, dt=DT, starts=40)
    assert exact.shape == alone.shape == (40, 10)
    assert np.mean(alone) > 1e-6 and np.max(exact) < 1e-9 * np.mean(alone)


def test_split_runs_holds_out_the_last_part_of_every_run():
    x, u = np.arange(11.0)[:, None] * [1.0, 2.0], np.arange(10.0)[:, None] * [1.0, -1.0]
    (fit_x, fit_u), (held_x, held_u) = (pair for part in split_runs([(x, u)], 0.2) for pair in part)
    np.testing.assert_array_equal(fit_x, x[:9])
    np.testing.assert_array_equal(fit_u, u[:8])
    np.testing.assert_array_equal(held_x, x[8:])
    np.testing.assert_array_equal(held_u, u[8:])


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: split_runs([(np.zeros((3, 2)), np.zeros((2, 2)))], 0.2), r"trajectories\[0\]: 2 transitions are too"),
        (lambda: split_runs([(np.zeros((3, 2)), np.zeros((2, 2)))], 1.0), r"holdout: expected a fraction in \(0, 1\)"),
        (lambda: split_runs([(np.zeros((3, 2)), np.zeros((3, 2)))]), r"trajectories\[0\]: expected x \(n\+1, nx\)"),
        (lambda: split_runs([]), "trajectories: expected a non-empty list"),
        (
            lambda: horizon_tip_errors(nominal_arm(), None, [(np.zeros((11, 8)), np.zeros((10, 2)))], **H20),
            r"held_out: no run has 21 transitions",
        ),
        (lambda: offline_gate({}, nominal_arm(), [], horizon=20, dt=DT), "candidates: expected a non-empty mapping"),
        (
            lambda: offline_gate({"nominal": (nominal_arm(), None)}, nominal_arm(), [], horizon=20, dt=DT),
            "candidates: expected names other than 'nominal'",
        ),
        (
            lambda: offline_gate({"a": nominal_arm()}, nominal_arm(), [], horizon=20, dt=DT),
            r"candidates\['a'\]: expected a pair",
        ),
        (
            lambda: offline_gate({"a": (nominal_arm(), None)}, nominal_arm(), [], horizon=20, dt=DT, margin=1.0),
            r"margin: expected a value in \[0, 1\)",
        ),
    ],
)
def test_bad_arguments_name_themselves(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_fit_on_logs_without_the_gate_uses_all_of_them_and_says_so(tmp_path, capsys, friction_run):
    path = save_run(friction_run, tmp_path / "run.npz")
    out, config = tmp_path / "out", tmp_path / "no_gate.toml"
    config.write_text("[gate]\nenabled = false\n")
    code = cli.main(["fit", "--quiet", "--out", str(out), "--config", str(config), "--data", str(path), "--kind",
                     "parametric"])  # fmt: skip
    printed = capsys.readouterr()
    assert code == 0, printed.err
    assert "validation gate: not run ([gate] enabled = false): the fitted model is used" in printed.out
    metrics = json.loads((out / "fit_metrics.json").read_text())
    assert metrics["gate"] is None and metrics["rounds"] == [{"round": 0, "transitions": 2000}]


def test_fit_on_logs_too_short_for_the_gate_stops_before_any_work(tmp_path, capsys):
    short = record(RobotWithFriction(), np.zeros(8), paper_excitation(50, DT), dt=DT)  # 10 held-out transitions
    path = save_run(short, tmp_path / "short.npz")
    out = tmp_path / "out"
    assert cli.main(["fit", "--quiet", "--out", str(out), "--data", str(path), "--kind", "physics"]) == 2
    assert "held_out: no run has 21 transitions (1 of history for a window, a horizon of 20)" in capsys.readouterr().err
    assert not out.exists()
