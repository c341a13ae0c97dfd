import numpy as np

import lbmpc
from lbmpc.closed_loop import run_closed_loop
from lbmpc.plant import ActualPlant


class ConstantTorque:
    def __init__(self, torque):
        self.torque = np.asarray(torque, dtype=float)

    def reset(self, x0, u_prev):
        self.reset_with = (x0.copy(), u_prev.copy())

    def step(self, x, k):
        return self.torque, {"failed": k % 2 == 0, "step_us": 1.0}


def test_run_records_the_plant_trajectory_and_counts_failures():
    params = lbmpc.ArmParams()
    plant = ActualPlant(params, noise_variance=0.0)
    reference = np.tile([2.0, 0.0], (11, 1))
    policy = ConstantTorque([0.5, -0.5])
    result = run_closed_loop(policy, plant, reference)
    x = np.zeros(plant.nx)
    for _ in range(10):
        x = plant.arm.step(x, np.array([0.5, -0.5]), 0.01)
    np.testing.assert_allclose(result.x[-1], x, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(result.tip[-1], plant.arm.tip_position(x))
    assert result.failures == 5
    metrics = result.metrics()
    assert metrics["max_abs_u"] == 0.5
    assert metrics["max_abs_du"] == 0.5  # the first move from u_{-1} = 0
    assert not metrics["diverged"]


class Destabilizing:
    def reset(self, x0, u_prev):
        pass

    def step(self, x, k):
        return np.array([1e9, -1e9]), {"failed": False, "step_us": 1.0}


def test_divergence_stops_the_run_and_gives_infinite_error():
    plant = ActualPlant(lbmpc.ArmParams(), noise_variance=0.0)
    reference = np.tile([2.0, 0.0], (200, 1))
    result = run_closed_loop(Destabilizing(), plant, reference)
    assert result.diverged
    assert result.metrics()["rmse"] == float("inf")
