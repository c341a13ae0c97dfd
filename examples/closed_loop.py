"""Nominal MPC of the flexible arm in closed loop on the "actual" plant (perturbed parameters, torque noise).

Run: .venv/bin/python examples/closed_loop.py   (about 6 s)
"""

import numpy as np

import lbmpc
from lbmpc.feasible_reference import feasible_reference
from lbmpc.plant import ActualPlant
from lbmpc.reference import circle_reference, horizon_window

nominal = lbmpc.FlexibleArm(lbmpc.ArmParams())
plant = ActualPlant(lbmpc.ArmParams().perturbed(level=0.2, seed=0), dt=0.01, noise_variance=0.2, seed=0)
settings = lbmpc.MpcSettings(horizon=20, dt=0.01, u_max=20.0, du_max=1.0)
controller = lbmpc.Controller(nominal=nominal, settings=settings, residual=None)  # residual=lbmpc.Lstm.load(): LB-MPC

reference = circle_reference()  # (2001, 2): 20 s circle of the tip, starting at rest at (2.0, 0)
feasible = feasible_reference(nominal, reference)  # offline: a motion of the nominal model along the path (~4 s)
x = np.zeros(plant.nx)
controller.reset(x, np.zeros(2))
errors = []
for k in range(len(reference) - 1):
    states, inputs = feasible.window(k, settings.horizon)  # its states k+1 .. k+H and inputs k .. k+H-1
    u = controller.step(x, horizon_window(reference, k, settings.horizon), states, inputs)  # tip targets k+1 .. k+H
    x = plant.step(x, u)
    errors.append(plant.arm.tip_position(x) - reference[k + 1])
errors = np.array(errors)
print(
    f"tip RMSE {1e3 * np.sqrt(np.mean(np.sum(errors**2, axis=1))):.1f} mm, last step: {controller.info['status']}, "
    f"{controller.info['time_total_us']:.0f} us"
)
