"""MpcSettings.qp_solver: the active-set solver gives OSQP's closed loop (to OSQP's tolerance); bad names fail."""

import numpy as np
import pytest

import lbmpc
from lbmpc.plant import ActualPlant
from lbmpc.reference import circle_reference, horizon_window


def run_circle(controller, plant_step, feasible, samples, x0):
    """Real-time iteration on the default circle with the feasible reference: inputs, tips and the StepInfos."""
    reference = circle_reference()
    horizon = controller.settings.horizon
    x = np.array(x0, dtype=float)
    controller.reset(x, np.zeros(2))
    inputs, tips, infos = [], [], []
    for k in range(samples):
        states, input_ref = feasible.window(k, horizon)
        controller.prepare(horizon_window(reference, k, horizon), states, input_ref)
        u = controller.feedback(x)
        inputs.append(u)
        infos.append(controller.info)
        x = plant_step(x, u)
        tips.append(controller.nominal.tip_position(x))
    return np.array(inputs), np.array(tips), infos


def test_active_set_tracks_like_osqp_on_the_noisy_perturbed_plant(arm, feasible):
    # OSQP stops at eps 1e-5; the active-set solution is exact to rounding. Over the circle on the 20 % plant with
    # torque noise the two closed loops must agree to OSQP's tolerance: inputs within 0.01 N m, tip RMSE within 0.5 %.
    results = {}
    for solver in ("osqp", "active_set"):
        plant = ActualPlant(lbmpc.ArmParams().perturbed(0.2, 0), dt=0.01, noise_variance=0.2, seed=0)
        controller = lbmpc.Controller(nominal=arm, settings=lbmpc.MpcSettings(qp_solver=solver))
        inputs, tips, infos = run_circle(controller, plant.step, feasible, 2000, np.zeros(8))
        assert all(info["solved"] for info in infos), solver
        rmse = np.sqrt(np.mean(np.sum((tips - circle_reference()[1:2001]) ** 2, axis=1)))
        results[solver] = (inputs, rmse)
    (u_osqp, rmse_osqp), (u_active, rmse_active) = results["osqp"], results["active_set"]
    assert np.abs(u_active - u_osqp).max() <= 0.01
    assert abs(rmse_active - rmse_osqp) <= 0.005 * rmse_osqp
    assert np.abs(u_active - u_osqp).max() > 0.0  # two different solvers, not one called twice


def test_active_set_handles_binding_bounds_after_a_kick(arm, feasible):
    # A 0.5 rad start error on joint 1: the increments sit at their bound for many samples, so the solver adds and
    # drops bounds. Every QP solves, every input is within the bounds, and the loop matches OSQP's.
    x0 = np.zeros(8)
    x0[0] = 0.5
    settings = {solver: lbmpc.MpcSettings(qp_solver=solver) for solver in ("osqp", "active_set")}
    nominal_step = lambda x, u: arm.step(x, u, 0.01)  # noqa: E731
    runs = {
        s: run_circle(lbmpc.Controller(nominal=arm, settings=settings[s]), nominal_step, feasible, 400, x0)
        for s in settings
    }
    u_osqp, _, _ = runs["osqp"]
    u_active, _, infos = runs["active_set"]
    assert all(info["solved"] for info in infos)
    du = np.diff(np.vstack([np.zeros(2), u_active]), axis=0)
    assert np.abs(u_active).max() <= 20.0 and np.abs(du).max() <= 1.0 + 1e-12
    assert np.isclose(np.abs(du).max(), 1.0)  # the du bound was reached
    assert max(info["qp_iterations"] for info in infos) >= 5  # bounds were added (and dropped)
    assert infos[-1]["solver_status"] == "solved"
    assert np.abs(u_active - u_osqp).max() <= 0.02


def test_qp_solver_names(arm):
    assert lbmpc.MpcSettings().qp_solver == "active_set"
    assert lbmpc.MpcSettings(qp_solver="osqp").qp_solver == "osqp"
    with pytest.raises(ValueError, match=r"MpcSettings\.qp_solver: expected \"osqp\" or \"active_set\", got \"dense\""):
        lbmpc.MpcSettings(qp_solver="dense")
    settings = lbmpc.MpcSettings()
    with pytest.raises(ValueError, match=r"MpcSettings\.qp_solver"):
        settings.qp_solver = "qpOASES"
    with pytest.raises(TypeError):
        settings.qp_solver = 1
