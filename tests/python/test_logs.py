"""Runs of any plant and logged runs on disk (lbmpc.logs), and `lbmpc fit --data` on them."""

import json

import numpy as np
import pytest
from safetensors import safe_open

import lbmpc
from lbmpc import cli
from lbmpc.logs import Run, load_runs, record, save_run
from lbmpc.plant import ActualPlant, paper_excitation, simulate


class LinearPlant:
    """A user's plant with nothing but ``step``: x_{k+1} = A x_k + B u_k."""

    def __init__(self, a, b):
        self.a, self.b = np.asarray(a), np.asarray(b)

    def step(self, x, u):
        return self.a @ x + self.b @ u


class ArmWithFriction:
    """A user's stand-in for a real arm: the 20 % arm with viscous joint friction, only ``step``."""

    def __init__(self):
        self.arm = lbmpc.FlexibleArm(lbmpc.ArmParams().perturbed(0.2, 3))

    def step(self, x, u):
        return self.arm.step(x, u - 0.5 * x[4:6], 0.01, 1)


def small_run(n=6, nx=3, nu=2, dt=0.01, seed=0):
    rng = np.random.default_rng(seed)
    return Run(rng.normal(size=(n + 1, nx)), rng.normal(size=(n, nu)), dt, "small")


def test_record_applies_the_inputs_to_a_plain_plant_class_as_its_closed_form():
    rng = np.random.default_rng(1)
    a, b = np.eye(3) + 0.1 * rng.normal(size=(3, 3)), rng.normal(size=(3, 2))
    x0, inputs = rng.normal(size=3), rng.normal(size=(7, 2))
    run = record(LinearPlant(a, b), x0, inputs, dt=0.05)
    # x_k = A^k x0 + sum_j A^(k-1-j) B u_j
    power = np.linalg.matrix_power
    for k in range(8):
        expected = power(a, k) @ x0 + sum((power(a, k - 1 - j) @ b @ inputs[j] for j in range(k)), np.zeros(3))
        np.testing.assert_allclose(run.x[k], expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(run.u, inputs)
    assert (run.dt, run.source, run.n, run.nx, run.nu) == (0.05, "LinearPlant", 7, 3, 2)
    np.testing.assert_allclose(run.t, 0.05 * np.arange(8))
    with pytest.raises(ValueError, match=r"dt: LinearPlant has no dt attribute"):
        record(LinearPlant(a, b), x0, inputs)


class BrokenPlant:
    def __init__(self, result):
        self.result, self.dt = result, 0.01

    def step(self, x, u):
        return self.result


@pytest.mark.parametrize(
    ("plant", "x0", "inputs", "message"),
    [
        (LinearPlant(np.eye(2), np.eye(2)), [[0.0, 0.0]], np.zeros((3, 2)), r"x0: expected a finite 1-D array \(nx,\)"),
        (LinearPlant(np.eye(2), np.eye(2)), [0.0, np.nan], np.zeros((3, 2)), r"x0: expected a finite 1-D array"),
        (LinearPlant(np.eye(2), np.eye(2)), [0.0, 0.0], np.zeros(3), r"inputs: expected a finite array of shape"),
        (
            LinearPlant(np.eye(2), np.eye(2)),
            [0.0, 0.0],
            np.zeros((0, 2)),
            r"inputs: .* with n >= 1, got shape \(0, 2\)",
        ),
        (BrokenPlant([0.0, np.inf]), [0.0, 0.0], np.zeros((3, 2)), r"BrokenPlant.step at sample 0: .* with NaN or inf"),
        (
            BrokenPlant([0.0]),
            [0.0, 0.0],
            np.zeros((3, 2)),
            r"expected a finite state of shape \(2,\), got shape \(1,\)",
        ),
    ],
)
def test_record_refuses_bad_arguments_and_bad_plant_states(plant, x0, inputs, message):
    with pytest.raises(ValueError, match=message):
        record(plant, x0, inputs, dt=0.01)


def test_actual_plant_is_a_plant_and_record_uses_its_dt():
    params = lbmpc.ArmParams().perturbed(0.2, 0)
    inputs = paper_excitation(20, 0.02)
    run = record(ActualPlant(params, dt=0.02, seed=5), np.zeros(8), inputs)
    sim = simulate(ActualPlant(params, dt=0.02, seed=5), np.zeros(8), inputs)
    np.testing.assert_array_equal(run.x, sim.x)
    assert run.dt == 0.02
    with pytest.raises(ValueError, match=r"dt: expected the plant's dt = 0.02 s or None, got 0.01"):
        record(ActualPlant(params, dt=0.02), np.zeros(8), inputs, dt=0.01)


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_save_and_load_give_the_same_arrays(tmp_path, suffix):
    rng = np.random.default_rng(2)
    run = record(LinearPlant(np.eye(3) + 0.1 * rng.normal(size=(3, 3)), rng.normal(size=(3, 2))),
                 rng.normal(size=3), 1e3 * rng.normal(size=(40, 2)), dt=0.01)  # fmt: skip
    (loaded,) = load_runs([save_run(run, tmp_path / f"run{suffix}")], dt=0.01)
    np.testing.assert_array_equal(loaded.x, run.x)
    np.testing.assert_array_equal(loaded.u, run.u)
    assert loaded.dt == 0.01 and loaded.source == str(tmp_path / f"run{suffix}")


def test_the_csv_holds_one_row_per_sample_and_the_last_row_has_no_input(tmp_path):
    run = small_run(n=3, nx=2, nu=2, dt=0.5)
    lines = save_run(run, tmp_path / "run.csv").read_text().splitlines()
    assert lines[0] == "t,x0,x1,u0,u1" and len(lines) == 5
    assert [float(line.split(",")[0]) for line in lines[1:]] == [0.0, 0.5, 1.0, 1.5]
    assert lines[-1].endswith(",,") and float(lines[1].split(",")[3]) == run.u[0, 0]


def test_a_hand_written_csv_with_an_offset_and_printed_timestamps_loads(tmp_path):
    path = tmp_path / "robot.csv"
    times = 12.5 + 0.01 * np.arange(4)
    rows = [f"{t:.6f},{k},{-k},{0.5 * k}" for k, t in enumerate(times)]
    rows[-1] = rows[-1][: rows[-1].rindex(",") + 1]  # no input after the last state
    path.write_text("t, x0, x1, u0\n" + "\n".join(rows) + "\n\n")
    (run,) = load_runs(path)
    assert run.dt == pytest.approx(0.01, rel=1e-9)
    np.testing.assert_array_equal(run.x, [[0, 0], [1, -1], [2, -2], [3, -3]])
    np.testing.assert_array_equal(run.u, [[0.0], [0.5], [1.0]])


def fit_on(tmp_path, name, *extra):
    out = tmp_path / f"out_{name}"
    args = ["fit", "--quiet", "--out", str(out), "--hidden", "8", "--epochs", "1", "--batch-size", "128", *extra]
    return cli.main(args), out


def weights(path):
    with safe_open(str(path), "pt") as f:
        return {k: f.get_tensor(k) for k in f.keys()}, f.metadata()


def test_fit_on_a_logged_run_gives_the_same_model_from_npz_and_csv(tmp_path, capsys):
    n = 400
    run = record(ArmWithFriction(), np.zeros(8), paper_excitation(n, 0.01), dt=0.01)
    npz, csv = save_run(run, tmp_path / "run.npz"), save_run(run, tmp_path / "run.csv")
    models = {}
    for name, path in (("npz", npz), ("csv", csv)):
        code, out = fit_on(tmp_path, name, "--data", str(path))
        assert code == 0, capsys.readouterr().err
        metrics = json.loads((out / "fit_metrics.json").read_text())
        assert metrics["data"] == {"source": "logs", "files": [str(path)]}
        assert "test_vs_noise_free_residual" not in metrics and "actual_fingerprint" not in metrics
        # the fit gets the first m = 0.8 n inputs (the offline gate holds out the rest), which give m-1 feature
        # rows; the first round(0.8 (m-1)) of them train, windows of 5 rows
        m = n - round(0.2 * n)
        assert metrics["n_trajectories"] == 1 and metrics["n_train_windows"] == round(0.8 * (m - 1)) - 4
        assert metrics["gate"]["gate"] == "offline" and metrics["fitted_kind"] == "lstm"
        models[name] = weights(out / "model.safetensors")
    (w_npz, meta_npz), (w_csv, meta_csv) = models["npz"], models["csv"]
    assert meta_npz == meta_csv and "actual_fingerprint" not in meta_npz
    assert w_npz.keys() == w_csv.keys() and len(w_npz) > 0
    for key in w_npz:
        assert np.array_equal(w_npz[key].numpy(), w_csv[key].numpy()), key


def test_fit_refuses_logs_whose_dt_is_not_the_data_dt_and_writes_nothing(tmp_path, capsys):
    path = save_run(small_run(n=30, nx=8), tmp_path / "run.npz")
    code, out = fit_on(tmp_path, "x", "--data", str(path), "--dt", "0.02")
    assert code == 2 and not out.exists()
    assert f"lbmpc fit: error: {path}: dt = 0.01 s does not match the expected dt = 0.02 s" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--n-modes", "1"], "nx = 8, expected nx = 6"),
        (["--rounds", "1"], "--data: [data] rounds = 1 needs the plant"),
    ],
)
def test_fit_on_logs_refuses_what_logs_cannot_give(tmp_path, capsys, extra, message):
    path = save_run(small_run(n=30, nx=8), tmp_path / "run.npz")
    code, out = fit_on(tmp_path, "x", "--data", str(path), *extra)
    assert code == 2 and not out.exists()
    assert message in capsys.readouterr().err


def write_npz(**arrays):
    def write(path):
        np.savez(path.with_suffix(".npz"), **arrays)
        return [path.with_suffix(".npz")], {}

    return write


def write_csv(text, **kwargs):
    def write(path):
        path.with_suffix(".csv").write_text(text)
        return [path.with_suffix(".csv")], kwargs

    return write


def write_runs(*runs, suffixes=(".npz", ".npz"), **kwargs):
    def write(path):
        names = [path.with_name(f"{path.name}{i}{suffix}") for i, suffix in enumerate(suffixes[: len(runs)])]
        return [save_run(r, name) for r, name in zip(runs, names, strict=True)], kwargs

    return write


def with_nan(where, index, value):
    run = small_run()
    x, u = run.x.copy(), run.u.copy()
    {"x": x, "u": u}[where][index] = value
    return write_npz(x=x, u=u, dt=0.01)


R = small_run()
GOOD_CSV_HEAD = "t,x0,x1,u0\n0.0,1.0,2.0,0.5\n0.01,1.1,2.1,0.6\n"


@pytest.mark.parametrize(
    ("write", "message"),
    [
        (write_npz(x=R.x, dt=0.01), "missing array(s) u (found: x, dt)"),
        (write_npz(x=R.x, u=R.u), "missing array(s) dt (found: x, u)"),
        (write_npz(x=R.x[:, 0], u=R.u, dt=0.01), "expected 2-D arrays x (n+1, nx) and u (n, nu), got shapes (7,)"),
        (write_npz(x=R.x, u=R.u[:, 0], dt=0.01), "expected 2-D arrays x (n+1, nx) and u (n, nu)"),
        (write_npz(x=R.x[:-1], u=R.u, dt=0.01), "expected x with n+1 rows for n >= 1 inputs"),
        (write_npz(x=R.x[:1], u=R.u[:0], dt=0.01), "expected x with n+1 rows for n >= 1 inputs"),
        (write_npz(x=R.x.astype(str), u=R.u, dt=0.01), "x: expected real numbers, got dtype <U"),
        (write_npz(x=R.x, u=R.u, dt=[0.01, 0.01]), "dt: expected a scalar [s], got an array of shape (2,)"),
        (write_npz(x=R.x, u=R.u, dt=-0.01), "dt: expected a finite value > 0 [s], got -0.01"),
        (with_nan("x", (3, 2), np.nan), "x row 3 (sample 3), column x2 is nan: expected finite values"),
        (with_nan("u", (1, 0), -np.inf), "u row 1 (sample 1), column u0 is -inf: expected finite values"),
        (write_runs(small_run(dt=0.02), dt=0.01), "dt = 0.02 s does not match the expected dt = 0.01 s"),
        (write_runs(small_run(dt=0.01), small_run(dt=0.0101)), "dt = 0.0101 s does not match the first file's"),
        (write_runs(small_run(nx=3), nx=8), "nx = 3, expected nx = 8"),
        (write_runs(small_run(nu=2), nu=1), "nu = 2, expected nu = 1"),
        (write_runs(small_run(nx=3), small_run(nx=4), suffixes=(".csv", ".npz")), "nx = 4 differs from nx = 3 of"),
        (write_runs(small_run(nu=2), small_run(nu=1)), "nu = 1 differs from nu = 2 of"),
        (write_csv("t,x0,x1,u0\n0.0,1,2,0.5\n0.01,1,2,\n", dt=0.02), "dt = 0.01 s does not match"),
        (write_csv("x0,x1,u0\n1,2,3\n"), "line 1: missing column t (the sample time [s])"),
        (write_csv("t,x0,x2,u0\n"), "line 1: missing column(s) x1 (the state columns)"),
        (write_csv("t,x0,x1\n"), "line 1: missing column(s) u0 (the input columns)"),
        (write_csv("t,x0,x1,u0,y0\n"), "line 1: unknown column(s) 'y0'"),
        (write_csv("t,x0,x0,u0\n"), "line 1: duplicate column(s) x0"),
        (write_csv("t,x1,x0,u0\n"), "line 1: expected the columns in the order t,x0,..,x{nx-1},u0,..,u{nu-1}"),
        (write_csv("t,x0,x1,u0\n"), "expected at least 2 rows of samples (one input), got 0"),
        (write_csv(GOOD_CSV_HEAD + "0.02,nan,2.2,\n"), "line 4 (sample 2), column x0 is nan: expected finite values"),
        (write_csv(GOOD_CSV_HEAD + "0.02,1.2,2.2,0.7\n"), "line 4 (the last sample): the u cells must be empty"),
        (write_csv(GOOD_CSV_HEAD.replace("0.5", "") + "0.02,1,2,\n"), "line 2, column u0: empty cell"),
        (write_csv(GOOD_CSV_HEAD.replace("2.1", "abc") + "0.02,1,2,\n"), "line 3, column x1: 'abc' is not a number"),
        (write_csv(GOOD_CSV_HEAD + "0.02,1,2\n"), "line 4: expected 4 cells (t, x0..x1, u0..u0), got 3"),
        (write_csv(GOOD_CSV_HEAD + "0.021,1,2,0\n0.03,1,2,\n"), "t is not evenly spaced: line 4: t = 0.021 s"),
        (write_csv(GOOD_CSV_HEAD + "0.02,1,2,0\n0.02,1,2,\n"), "line 5: t = 0.02 s is 0.0 s after the previous"),
        (write_csv("\n \n"), "the file is empty"),
    ],
)
def test_every_bad_log_stops_with_the_file_and_the_problem(tmp_path, write, message):
    paths, kwargs = write(tmp_path / "bad")
    with pytest.raises(ValueError) as error:
        load_runs(paths, **kwargs)
    assert str(error.value).startswith(str(paths[-1]) + ": ") and message in str(error.value)


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("missing.npz", None, "no such file"),
        ("folder.csv", "dir", "not a file"),
        ("run.txt", b"t,x0,u0\n", "unknown suffix '.txt': expected .npz or .csv"),
        ("empty.npz", b"", "the file is empty"),
        ("empty.csv", b"", "the file is empty"),
        ("garbage.npz", b"not a zip file", "not a readable .npz file"),
    ],
)
def test_files_that_are_not_logs_stop_with_their_name(tmp_path, name, content, message):
    path = tmp_path / name
    if content == "dir":
        path.mkdir()
    elif content is not None:
        path.write_bytes(content)
    with pytest.raises(ValueError, match="^" + str(path).replace("\\", "\\\\") + ": ") as error:
        load_runs([path])
    assert message in str(error.value)
    with pytest.raises(ValueError, match="paths: expected at least one file"):
        load_runs([])
    with pytest.raises(ValueError, match=r"unknown suffix '.txt'"):
        save_run(small_run(), tmp_path / "run.txt")
