"""The MPC controller from Python: an independent QP solver, the paper's eq. (25) rows, closed loops, bad input."""

import clarabel
import numpy as np
import pytest
import scipy.sparse as sp

import lbmpc
from lbmpc.feasible_reference import feasible_reference
from lbmpc.reference import circle_reference, horizon_window


def solve_with_clarabel(P, q, A, lower, upper):
    """min 1/2 x'Px + q'x s.t. lower <= A x <= upper, by the interior-point solver Clarabel."""
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-10
    G = sp.vstack([sp.csc_matrix(A), -sp.csc_matrix(A)]).tocsc()
    h = np.concatenate([upper, -lower])
    solver = clarabel.DefaultSolver(
        sp.triu(sp.csc_matrix(P)).tocsc(), q, G, h, [clarabel.NonnegativeConeT(len(h))], settings
    )
    solution = solver.solve()
    assert str(solution.status) == "Solved"
    return np.array(solution.x)


def swing_reference(k, horizon):
    """A reference that drives the tip 0.6 rad around joint 1 in about 1.5 s: saturates u and du."""
    t = 0.01 * (np.arange(horizon) + k + 1)
    angle = 0.6 * np.sin(2.0 * t)
    return np.column_stack([1.8 * np.cos(angle), 1.8 * np.sin(angle)])


def run_steps(controller, arm, steps, reference):
    x = np.zeros(arm.nx)
    controller.reset(x, np.zeros(2))
    inputs = []
    for k in range(steps):
        u = controller.step(x, reference(k, controller.settings.horizon))
        inputs.append(u)
        x = arm.step(x, u, 0.01)
    return x, np.array(inputs)


def test_osqp_minimizer_matches_clarabel_on_the_condensed_qp(arm):
    settings = lbmpc.MpcSettings(horizon=15, eps_abs=1e-8, eps_rel=1e-8, max_iter=100000)
    controller = lbmpc.Controller(nominal=arm, settings=settings)
    active_seen = False
    for steps in (3, 25):
        run_steps(controller, arm, steps, swing_reference)
        P, q, A, lower, upper, osqp_x = controller.last_qp()
        assert controller.info["solved"]
        assert P.shape == (30, 30) and A.shape == (60, 30) and lower.shape == upper.shape == (60,)
        reference_x = solve_with_clarabel(P, q, A, lower, upper)
        np.testing.assert_allclose(osqp_x, reference_x, atol=1e-5)
        rows = A @ reference_x
        active_seen |= bool(np.any(np.isclose(rows, upper, atol=1e-7) | np.isclose(rows, lower, atol=1e-7)))
    assert active_seen, "the test should exercise active bounds"


def test_paper_eq25_rows_force_every_later_increment_to_zero(arm):
    # The paper multiplies U_min - U_prev <= G dU <= U_max - U_prev by G^-1 (eq. 24-25). G^-1 is the differencing
    # matrix (identities on the diagonal, -identities below it), which has negative entries, so this is not an
    # equivalent transformation; applied to the stacked constant bounds it gives 0 <= du_l <= 0 for every l >= 1.
    settings = lbmpc.MpcSettings(horizon=10)
    controller = lbmpc.Controller(nominal=arm, settings=settings)
    run_steps(controller, arm, 3, swing_reference)
    P, q, A, lower, upper, _ = controller.last_qp()
    n = P.shape[0]
    G = A[n:]
    G_inverse = np.linalg.inv(G)
    np.testing.assert_allclose(G_inverse[2:4, 0:2], -np.eye(2), atol=1e-15)
    paper_lower = G_inverse @ lower[n:]
    paper_upper = G_inverse @ upper[n:]
    np.testing.assert_allclose(paper_lower[2:], 0.0, atol=1e-12)
    np.testing.assert_allclose(paper_upper[2:], 0.0, atol=1e-12)
    # The feasible set of the paper's rows (with the du box) admits only du_0; the exact rows do not.
    paper_x = solve_with_clarabel(
        P, q, np.eye(n), np.maximum(lower[:n], paper_lower), np.minimum(upper[:n], paper_upper)
    )
    np.testing.assert_allclose(paper_x[2:], 0.0, atol=1e-7)
    exact_x = solve_with_clarabel(P, q, A, lower, upper)
    assert np.abs(exact_x[2:]).max() > 0.1


def test_saturating_closed_loop_keeps_applied_and_planned_inputs_within_bounds(arm):
    settings = lbmpc.MpcSettings(u_max=[20.0, 6.0], du_max=[1.0, 0.3])
    controller = lbmpc.Controller(nominal=arm, settings=settings)
    x = np.zeros(arm.nx)
    u_prev = np.zeros(2)
    controller.reset(x, u_prev)
    u_max, du_max = np.array([20.0, 6.0]), np.array([1.0, 0.3])
    tolerance = settings.eps_abs + settings.eps_rel * 2 * u_max.max()
    hit_u = hit_du = False
    for k in range(300):
        u = controller.step(x, swing_reference(k, settings.horizon))
        assert np.all(np.abs(u) <= u_max + 1e-9)
        assert np.all(np.abs(u - u_prev) <= du_max + 1e-9)
        hit_u |= bool(np.any(np.abs(u) >= u_max - 1e-6))
        hit_du |= bool(np.any(np.abs(u - u_prev) >= du_max - 1e-6))
        info = controller.info
        if info["solved"]:
            plan = info["planned_u"]
            assert plan.shape == (settings.horizon, 2)
            assert np.all(np.abs(plan) <= u_max + tolerance)
            assert np.all(np.abs(np.diff(np.vstack([u_prev, plan]), axis=0)) <= du_max + tolerance)
        u_prev = u
        x = arm.step(x, u, 0.01)
    assert hit_u and hit_du


def track_default_circle(arm, feasible=None):
    # Nominal MPC (H = 20, terminal LQR) on the nominal plant without noise, the default 20 s circle.
    reference = circle_reference()
    settings = lbmpc.MpcSettings()
    controller = lbmpc.Controller(nominal=arm, settings=settings)
    x = np.zeros(arm.nx)
    controller.reset(x, np.zeros(2))
    errors = []
    for k in range(len(reference) - 1):
        tips = horizon_window(reference, k, settings.horizon)
        if feasible is None:
            u = controller.step(x, tips)
        else:
            u = controller.step(x, tips, *feasible.window(k, settings.horizon))
        x = arm.step(x, u, 0.01)
        errors.append(arm.tip_position(x) - reference[k + 1])
        predicted = controller.info["predicted_tip"]
        assert predicted.shape == (settings.horizon, 2) and np.all(np.isfinite(predicted))
    return np.array(errors)


def test_nominal_mpc_tracks_the_default_circle_within_5_mm_with_the_feasible_reference(arm):
    # The project's target: tip RMSE <= 5 mm. The state and input reference from feasible_reference (a motion of the
    # nominal model, computed offline) tells the 0.2 s horizon how the link must bend; measured 0.03 mm.
    errors = track_default_circle(arm, feasible_reference(arm, circle_reference()))
    rmse = np.sqrt(np.mean(np.sum(errors**2, axis=1)))
    assert rmse <= 0.005
    assert rmse < 1e-3


def test_nominal_mpc_with_only_the_rigid_reference_tracks_the_circle_far_worse(arm):
    # Documents why the feasible reference exists: the rigid inverse kinematics (modes at rest) is not a motion of
    # this arm (first mode 0.56 rad/s); measured 56 mm, still stable and at rest near the end.
    errors = track_default_circle(arm)
    rmse = np.sqrt(np.mean(np.sum(errors**2, axis=1)))
    assert 0.02 < rmse < 0.065
    assert np.abs(errors[-100:]).max() < 0.05


def test_forced_solver_failure_applies_the_shifted_plan_and_says_so(arm):
    settings = lbmpc.MpcSettings(max_iter=1, check_termination=1)
    controller = lbmpc.Controller(nominal=arm, settings=settings)
    x = np.zeros(arm.nx)
    u_prev = np.array([19.9, -19.5])
    controller.reset(x, u_prev)
    for k in range(10):
        u = controller.step(x, swing_reference(k, settings.horizon))
        info = controller.info
        assert info["fallback"] and not info["solved"]
        assert info["status"] == "fallback: maximum iterations reached"
        assert np.all(np.abs(u) <= 20.0 + 1e-9) and np.all(np.abs(u - u_prev) <= 1.0 + 1e-9)
        u_prev = u
        x = arm.step(x, u, 0.01)


def test_info_reports_timings_and_costs(arm):
    controller = lbmpc.Controller(nominal=arm, settings=lbmpc.MpcSettings(horizon=8))
    run_steps(controller, arm, 5, swing_reference)
    info = controller.info
    assert info["status"] == "solved"
    assert info["qp_iterations"] >= 1 and info["riccati_iterations"] >= 1 and info["terminal_lqr_converged"]
    times = ("time_lstm_us", "time_condense_us", "time_qp_us", "time_prepare_us", "time_feedback_us", "time_total_us")
    for key in times:
        assert info[key] >= 0.0
    assert info["time_total_us"] >= info["time_condense_us"] + info["time_qp_us"]
    assert info["time_total_us"] == pytest.approx(info["time_prepare_us"] + info["time_feedback_us"])
    assert not info["fallback"] and not info["braking"] and info["failed_samples"] == 0
    assert not info["residual_rejected"]
    P, q, _, _, _, x = controller.last_qp()
    assert info["cost"] >= 0.0 and np.isfinite(0.5 * x @ P @ x + q @ x)


def test_settings_keywords_and_validation():
    s = lbmpc.MpcSettings(horizon=7, u_max=15.0, du_max=[0.5, 0.7], eps_abs=1e-5, polish=False)
    assert s.horizon == 7
    np.testing.assert_array_equal(s.u_max, [15.0, 15.0])
    np.testing.assert_array_equal(s.du_max, [0.5, 0.7])
    assert s.eps_abs == 1e-5
    with pytest.raises(TypeError, match="horizn"):
        lbmpc.MpcSettings(horizn=5)
    with pytest.raises(ValueError, match="horizon"):
        lbmpc.MpcSettings(horizon=0)
    with pytest.raises(ValueError, match="u_max"):
        lbmpc.MpcSettings(u_max=0.0)
    with pytest.raises(ValueError, match="du_max"):
        lbmpc.MpcSettings(du_max=[1.0, -1.0])
    with pytest.raises(ValueError, match="du_max"):
        lbmpc.MpcSettings(du_max=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="max_iter"):
        lbmpc.MpcSettings(max_iter=0)


def test_controller_rejects_bad_input(arm):
    settings = lbmpc.MpcSettings(horizon=6)
    controller = lbmpc.Controller(nominal=arm, settings=settings)
    controller.settings.horizon = 50  # a copy: the controller keeps its own settings
    assert controller.settings.horizon == 6
    x = np.zeros(arm.nx)
    with pytest.raises(ValueError, match="u_prev"):
        controller.reset(x, np.array([0.0, 25.0]))
    with pytest.raises(ValueError, match="x0"):
        controller.reset(np.zeros(3), np.zeros(2))
    controller.reset(x, np.zeros(2))
    ref = np.tile([2.0, 0.0], (6, 1))
    with pytest.raises(ValueError, match=r"ref: expected shape \(6, 2\)"):
        controller.step(x, ref[:5])
    bad_ref = ref.copy()
    bad_ref[2, 1] = np.nan
    with pytest.raises(ValueError, match="ref"):
        controller.step(x, bad_ref)
    bad_x = x.copy()
    bad_x[0] = np.inf
    with pytest.raises(ValueError, match="x"):
        controller.step(bad_x, ref)
    u = controller.step(x, ref)
    assert u.shape == (2,) and np.all(np.isfinite(u))
    states, inputs = np.zeros((6, arm.nx)), np.zeros((6, 2))
    assert np.all(np.isfinite(controller.step(x, ref, states, inputs)))
    with pytest.raises(ValueError, match=rf"state_ref: expected shape \(6, {arm.nx}\)"):
        controller.step(x, ref, states[:, :-1], inputs)
    with pytest.raises(ValueError, match=r"input_ref: expected shape \(6, 2\)"):
        controller.step(x, ref, states, inputs[:4])
    with pytest.raises(ValueError, match="together"):
        controller.step(x, ref, states)
    bad_states = states.copy()
    bad_states[1, 1] = np.nan
    with pytest.raises(ValueError, match="state_ref"):
        controller.step(x, ref, bad_states, inputs)


def test_reference_circle_starts_and_ends_at_rest_on_the_outer_edge():
    reference = circle_reference()
    assert reference.shape == (2001, 2)
    np.testing.assert_allclose(reference[0], [2.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(reference[-1], [2.0, 0.0], atol=1e-12)
    radius = np.linalg.norm(reference, axis=1)
    assert radius.max() <= 2.0 + 1e-12 and radius.min() >= 1.6 - 1e-12
    np.testing.assert_allclose(np.linalg.norm(reference - [1.8, 0.0], axis=1), 0.2, atol=1e-12)
    speed = np.linalg.norm(np.diff(reference, axis=0), axis=1) / 0.01
    assert speed[0] < 1e-5 and speed[-1] < 1e-5
    # Quintic scaling: peak speed 15/8 of the mean speed 2 pi R / 20 s.
    np.testing.assert_allclose(speed.max(), 15 / 8 * 2 * np.pi * 0.2 / 20.0, rtol=1e-3)


def test_horizon_window_pads_with_the_last_sample():
    reference = np.arange(20.0).reshape(10, 2)
    np.testing.assert_array_equal(horizon_window(reference, 0, 3), reference[1:4])
    np.testing.assert_array_equal(horizon_window(reference, 7, 4), reference[[8, 9, 9, 9]])
    with pytest.raises(ValueError, match="horizon"):
        horizon_window(reference, 0, 0)


def random_lstm(arm, **overrides):
    arguments = dict(feature_set="paper", nx=arm.nx, window=5, hidden=16, layers=1, dt=0.01, seed=1)
    arguments.update(overrides)
    return lbmpc.Lstm.random(**arguments)


def test_lbmpc_runs_with_an_lstm_and_reports_its_time(arm):
    fingerprint = lbmpc.ArmParams().fingerprint()
    for features in ("paper", "state"):
        lstm = random_lstm(arm, feature_set=features, nominal_fingerprint=fingerprint)
        assert lstm.n_in == (2 * arm.nx + 2 if features == "state" else arm.nx + 2)
        controller = lbmpc.Controller(nominal=arm, settings=lbmpc.MpcSettings(horizon=10), residual=lstm)
        _, inputs = run_steps(controller, arm, 5, swing_reference)
        assert np.all(np.isfinite(inputs)) and controller.info["time_lstm_us"] > 0.0
        # The residual enters the prediction: the same first step without the LSTM predicts another tip path.
        nominal = lbmpc.Controller(nominal=arm, settings=lbmpc.MpcSettings(horizon=10))
        run_steps(controller, arm, 1, swing_reference)
        run_steps(nominal, arm, 1, swing_reference)
        assert np.abs(controller.info["predicted_tip"] - nominal.info["predicted_tip"]).max() > 1e-6


def test_controller_rejects_an_lstm_that_does_not_fit(arm):
    fingerprint = lbmpc.ArmParams().fingerprint()
    settings = lbmpc.MpcSettings(horizon=5)
    with pytest.raises(ValueError, match="n_out"):
        lbmpc.Controller(
            nominal=arm, settings=settings, residual=random_lstm(arm, nx=6, nominal_fingerprint=fingerprint)
        )
    with pytest.raises(ValueError, match="dt"):
        lbmpc.Controller(
            nominal=arm, settings=settings, residual=random_lstm(arm, dt=0.02, nominal_fingerprint=fingerprint)
        )
    other = lbmpc.ArmParams(m_L2=30.0).fingerprint()
    with pytest.raises(ValueError, match="fingerprint"):
        lbmpc.Controller(nominal=arm, settings=settings, residual=random_lstm(arm, nominal_fingerprint=other))
    lbmpc.Controller(
        nominal=arm,
        settings=lbmpc.MpcSettings(horizon=5, allow_fingerprint_mismatch=True),
        residual=random_lstm(arm, nominal_fingerprint=other),
    )
    with pytest.raises(ValueError, match="n_out"):  # the override never admits a size mismatch
        lbmpc.Controller(
            nominal=arm,
            settings=lbmpc.MpcSettings(horizon=5, allow_fingerprint_mismatch=True),
            residual=random_lstm(arm, nx=6, nominal_fingerprint=other),
        )
    with pytest.raises(TypeError, match="Lstm"):
        lbmpc.Controller(nominal=arm, settings=settings, residual="model.safetensors")
