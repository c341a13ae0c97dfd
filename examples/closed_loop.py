"""Nominal MPC of the flexible arm in closed loop on the "actual" plant (perturbed parameters, torque noise).

Run: .venv/bin/python examples/closed_loop.py   (a few seconds)
"""

import numpy as np

import lbmpc
from lbmpc.plant import ActualPlant
from lbmpc.reference import circle_reference

nominal = lbmpc.FlexibleArm(lbmpc.ArmParams())
plant = ActualPlant(lbmpc.ArmParams().perturbed(level=0.2, seed=0), dt=0.01, noise_variance=0.2, seed=0)
settings = lbmpc.MpcSettings(horizon=20, dt=0.01, u_max=20.0, du_max=1.0)

# The reference motion of the controller's own model along the path (once, offline), then the MPC on it.
# residual=lbmpc.Lstm.load(path) (or any residual model) makes it LB-MPC with the motion of nominal + residual.
tracker = lbmpc.PathTracker(nominal, circle_reference(), settings, residual=None)
x = np.zeros(plant.nx)
tracker.reset(x)
errors = []
for k in range(tracker.steps):
    x = plant.step(x, tracker.step(x))
    errors.append(plant.arm.tip_position(x) - tracker.targets[k + 1])
errors = np.array(errors)
print(
    f"tip RMSE {1e3 * np.sqrt(np.mean(np.sum(errors**2, axis=1))):.1f} mm, last step: {tracker.info['status']}, "
    f"{tracker.info['time_total_us']:.0f} us"
)
