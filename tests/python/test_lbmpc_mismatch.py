"""LB-MPC against nominal MPC on a plant with a large, simple mismatch, the LSTM trained on noise-free data.

The actual plant has three times the joint-side inertias of the nominal model (J_L1 and I_h), the LSTM ("state"
features, hidden 64, 2 layers, the paper's 6 epochs) learns the residual from 150 s of the paper's excitation on
that plant without noise. Both controllers use the paper's MPC settings and the same feasible reference of the
nominal model, on the default circle, without noise. Measured: nominal MPC 21.7 mm, LB-MPC 14.4 mm (0.66x).
"""

import numpy as np
import pytest
import torch

import lbmpc
from lbmpc.closed_loop import TrackerPolicy, run_closed_loop
from lbmpc.learning import ResidualLSTM, export, feature_rows, residuals, split_windows, train
from lbmpc.plant import ActualPlant, paper_excitation, simulate
from lbmpc.reference import circle_reference
from lbmpc.tracking import PathTracker


@pytest.fixture(scope="module")
def heavy_joints():
    params = lbmpc.ArmParams()
    params.J_L1 *= 3.0
    params.I_h *= 3.0
    return params


def trained_lstm(tmp_path, nominal_params, actual_params):
    nominal = lbmpc.FlexibleArm(nominal_params)
    plant = ActualPlant(actual_params, dt=0.01, noise_variance=0.0, seed=0)
    sim = simulate(plant, np.zeros(plant.nx), paper_excitation(15000, 0.01))
    dx = residuals(nominal, sim.x, sim.u, 0.01)
    features, targets = feature_rows("state", sim.x, sim.u, dx)
    data = split_windows(features, targets, 5, 0.8)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        torch.manual_seed(0)
        model = ResidualLSTM(features.shape[1], targets.shape[1], hidden=64, layers=2, dropout=0.0)
        train(model, data, epochs=6, seed=0, progress=False)
    finally:
        torch.set_num_threads(threads)
    path = export(
        model,
        tmp_path / "heavy_joints.safetensors",
        data.norm,
        {"feature_set": "state", "window": 5, "nx": plant.nx, "dt": 0.01,
         "nominal_fingerprint": nominal_params.fingerprint()},
    )  # fmt: skip
    return lbmpc.Lstm.load(str(path))


def test_lbmpc_tracks_a_plant_with_three_times_the_joint_inertia_clearly_better(tmp_path, heavy_joints):
    nominal_params = lbmpc.ArmParams()
    nominal = lbmpc.FlexibleArm(nominal_params)
    lstm = trained_lstm(tmp_path, nominal_params, heavy_joints)
    reference = circle_reference()
    nominal_tracker = PathTracker(nominal, reference)
    rmse = {}
    for name, model in (("mpc", None), ("lbmpc", lstm)):
        # Both with the nominal model's reference motion: this test is about the model inside the horizon.
        tracker = PathTracker(nominal, reference, residual=model, motion=nominal_tracker.motion)
        plant = ActualPlant(heavy_joints, dt=0.01, noise_variance=0.0, seed=0)
        result = run_closed_loop(TrackerPolicy(tracker), plant, reference)
        assert not result.diverged and result.failures == 0
        rmse[name] = result.metrics()["rmse"]
    assert rmse["mpc"] > 0.01  # the mismatch matters: nominal MPC is off by more than 10 mm
    assert rmse["lbmpc"] < 0.8 * rmse["mpc"]  # clearly better: at least 20 % lower tip RMSE
