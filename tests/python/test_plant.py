"""lbmpc.plant: the actual plant, its noise, the paper's excitation, and the demo command."""

import json

import numpy as np
import pytest

import lbmpc
from lbmpc.cli import main as cli_main
from lbmpc.plant import ActualPlant, paper_excitation, simulate

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def test_paper_excitation_matches_its_formula_at_known_phases():
    dt = 0.01
    # 0.1 k dt = pi/2 at k = 500 pi / 0.1 / ... : choose k where cos is known exactly.
    u = paper_excitation(15000, dt)
    assert u.shape == (15000, 2)
    np.testing.assert_array_equal(u[:, 0], u[:, 1])
    assert u[0, 0] == -6.0
    k_quarter = round((np.pi / 2) / (0.1 * dt))  # cos crosses zero here (to rounding of k)
    assert abs(u[k_quarter, 0]) < 6.0 * 0.1 * dt
    assert np.max(np.abs(u)) <= 6.0


def test_noise_has_the_requested_variance_and_is_reproducible():
    plant = ActualPlant(lbmpc.ArmParams(), noise_variance=0.2, seed=3)
    draws = np.array([plant.draw_noise() for _ in range(20000)])
    assert abs(draws.mean()) < 4 * np.sqrt(0.2 / draws.size)
    # variance of the sample variance of a Gaussian: 2 sigma^4 / n
    assert abs(draws.var() - 0.2) < 4 * np.sqrt(2 * 0.2**2 / draws.size)
    again = ActualPlant(lbmpc.ArmParams(), noise_variance=0.2, seed=3)
    other = ActualPlant(lbmpc.ArmParams(), noise_variance=0.2, seed=4)
    first = np.array([again.draw_noise() for _ in range(5)])
    np.testing.assert_array_equal(first, draws[:5])
    assert not np.allclose(first, [other.draw_noise() for _ in range(5)])


def test_noise_free_plant_is_the_arm_step_and_noise_enters_as_torque():
    params = lbmpc.ArmParams().perturbed(0.2, 1)
    quiet = ActualPlant(params, noise_variance=0.0, seed=0)
    noisy = ActualPlant(params, noise_variance=0.2, seed=0)
    x = np.zeros(quiet.nx)
    u = np.array([1.0, -2.0])
    np.testing.assert_array_equal(quiet.step(x, u), quiet.arm.step(x, u, 0.01))
    x_noisy = noisy.step(x, u)
    np.testing.assert_allclose(x_noisy, noisy.arm.step(x, u + noisy.last_noise, 0.01), rtol=0, atol=0)
    assert not np.allclose(x_noisy, quiet.step(x, u))


def test_simulate_records_consistent_arrays():
    plant = ActualPlant(lbmpc.ArmParams(), noise_variance=0.2, seed=5)
    inputs = paper_excitation(50)
    result = simulate(plant, np.zeros(plant.nx), inputs)
    assert result.x.shape == (51, plant.nx)
    assert result.u.shape == (50, 2)
    assert result.noise.shape == (50, 2)
    np.testing.assert_allclose(result.t[-1], 0.5)
    replay = plant.arm.step(result.x[10], result.u[10] + result.noise[10], 0.01)
    np.testing.assert_allclose(result.x[11], replay, rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize(
    ("kwargs", "argument"),
    [
        ({"dt": 0.0}, "dt"),
        ({"dt": float("nan")}, "dt"),
        ({"noise_variance": -0.1}, "noise_variance"),
        ({"seed": -1}, "seed"),
        ({"substeps": 0}, "substeps"),
    ],
)
def test_bad_plant_settings_name_the_argument(kwargs, argument):
    with pytest.raises(ValueError, match=argument):
        ActualPlant(lbmpc.ArmParams(), **kwargs)


def test_bad_simulation_inputs_name_the_argument():
    plant = ActualPlant(lbmpc.ArmParams(), seed=0)
    with pytest.raises(ValueError, match="params"):
        ActualPlant("not params")
    with pytest.raises(ValueError, match="x0"):
        simulate(plant, np.zeros(3), paper_excitation(3))
    with pytest.raises(ValueError, match="inputs"):
        simulate(plant, np.zeros(plant.nx), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="inputs"):
        simulate(plant, np.zeros(plant.nx), np.full((3, 2), np.nan))
    with pytest.raises(ValueError, match="n_steps"):
        paper_excitation(0)
    with pytest.raises(ValueError, match="u"):
        plant.step(np.zeros(plant.nx), np.zeros(3))


def test_demo_command_writes_a_figure_and_its_config(tmp_path, capsys):
    code = cli_main(["demo", "--out", str(tmp_path), "--duration", "2", "--seed", "7"])
    assert code == 0
    assert (tmp_path / "demo_open_loop.png").read_bytes()[:8] == PNG_SIGNATURE
    config = json.loads((tmp_path / "demo_config.json").read_text())
    assert config["seed"] == 7
    assert config["uncertainty"] == 0.2
    assert str(tmp_path) in capsys.readouterr().out


def test_demo_command_rejects_bad_input_without_traceback(capsys):
    assert cli_main(["demo", "--uncertainty", "1.5"]) == 2
    err = capsys.readouterr().err
    assert "--uncertainty" in err
    assert "Traceback" not in err
    with pytest.raises(SystemExit) as exit_info:
        cli_main(["demo", "--no-such-option"])
    assert exit_info.value.code == 2
