"""FlexibleArm against independent truths: finite differences, energy, the cantilever frequency equation."""

import math
import pickle

import numpy as np
import pytest
from scipy.integrate import simpson
from scipy.linalg import eigh
from scipy.optimize import brentq

import lbmpc

MODES = [1, 2, 3, 4]
PHYSICAL = ["L1", "m_L1", "J_L1", "I_h", "rhoA", "EI", "M_j", "I_j", "L2", "m_L2"]
PERTURBED = ["m_L1", "J_L1", "I_h", "rhoA", "EI", "M_j", "I_j", "m_L2"]


def random_state(arm, rng, angle=1.5, deflection=0.05, rate=1.0):
    """A state with angles of order `angle` rad, modal tip deflections of order `deflection` m."""
    nq, m = arm.nq, arm.n_modes
    q = np.concatenate([rng.uniform(-angle, angle, 2), rng.uniform(-deflection, deflection, m)])
    qd = np.concatenate([rng.uniform(-rate, rate, 2), rng.uniform(-rate, rate, m) * deflection])
    assert q.shape == qd.shape == (nq,)
    return np.concatenate([q, qd])


def mass_derivative(arm, q, k, eps=1e-6):
    """dM/dq_k by central differences of mass_matrix."""
    e = np.zeros_like(q)
    e[k] = eps
    return (arm.mass_matrix(q + e) - arm.mass_matrix(q - e)) / (2 * eps)


def exact_tip_mass_roots(r, n):
    """First n roots of 1 + cos b cosh b + r b (cos b sinh b - sin b cosh b) = 0 (divided by cosh b)."""

    def g(b):
        return 1 / math.cosh(b) + math.cos(b) + r * b * (math.cos(b) * math.tanh(b) - math.sin(b))

    grid = np.arange(1e-6, 4.0 * (n + 1), 1e-3)
    values = np.array([g(b) for b in grid])
    brackets = np.flatnonzero(np.sign(values[:-1]) != np.sign(values[1:]))[:n]
    return np.array([brentq(g, grid[i], grid[i + 1], xtol=1e-15, rtol=1e-15) for i in brackets])


@pytest.fixture(params=MODES, ids=lambda m: f"modes{m}")
def arm(request):
    return lbmpc.FlexibleArm(lbmpc.ArmParams(n_modes=request.param))


def test_mass_matrix_symmetric_positive_definite(arm):
    rng = np.random.default_rng(11)
    for _ in range(20):
        q = random_state(arm, rng, angle=math.pi, deflection=0.3)[: arm.nq]
        M = arm.mass_matrix(q)
        assert M.shape == (arm.nq, arm.nq)
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-12 * np.abs(M).max())
        assert np.linalg.eigvalsh(M).min() > 0


def test_bias_equals_christoffel_terms_of_mass_matrix(arm):
    rng = np.random.default_rng(12)
    for _ in range(5):
        x = random_state(arm, rng, deflection=0.2, rate=2.0)
        q, qd = x[: arm.nq], x[arm.nq :]
        dM = [mass_derivative(arm, q, k) for k in range(arm.nq)]
        m_dot = sum(dM[k] * qd[k] for k in range(arm.nq))
        expected = m_dot @ qd - 0.5 * np.array([qd @ dM[i] @ qd for i in range(arm.nq)])
        got = arm.bias(q, qd)
        assert np.abs(got - expected).max() <= 1e-6 * np.abs(expected).max()


def test_energy_conserved_without_input_and_damping(arm):
    free = lbmpc.FlexibleArm(lbmpc.ArmParams(n_modes=arm.n_modes, damping_ratio=0.0))
    x = random_state(free, np.random.default_rng(13), deflection=0.05)
    e0 = free.energy(x)
    for _ in range(20000):  # 20 s at dt = 1e-3
        x = free.step(x, np.zeros(2), 1e-3)
    assert abs(free.energy(x) - e0) < 1e-6 * e0


def test_energy_change_equals_work_of_joint_torques(arm):
    free = lbmpc.FlexibleArm(lbmpc.ArmParams(n_modes=arm.n_modes, damping_ratio=0.0))
    x = random_state(free, np.random.default_rng(14), deflection=0.02, rate=0.3)
    u = np.array([15.0, -8.0])
    dt, n = 1e-3, 2000  # 2 s, n even for Simpson's rule
    power = [u @ x[free.nq : free.nq + 2]]  # u . joint rates
    e0 = free.energy(x)
    for _ in range(n):
        x = free.step(x, u, dt)
        power.append(u @ x[free.nq : free.nq + 2])
    work = simpson(np.array(power), dx=dt)
    change = free.energy(x) - e0
    assert abs(work) > 1.0  # the torques do real work
    assert abs(change - work) < 1e-6 * abs(work)


def test_damping_dissipates_energy():
    arm = lbmpc.FlexibleArm(lbmpc.ArmParams(damping_ratio=0.05))
    x = random_state(arm, np.random.default_rng(15))
    energies = [arm.energy(x)]
    for _ in range(50):
        x = arm.step(x, np.zeros(2), 0.01)
        energies.append(arm.energy(x))
    assert np.all(np.diff(energies) < 0)


@pytest.mark.parametrize("substeps", [1, 3])
def test_linearize_matches_central_differences_of_step(arm, substeps):
    rng = np.random.default_rng(16)
    dt, eps = 0.01, 1e-6
    for _ in range(3):
        x = random_state(arm, rng, deflection=0.1, rate=1.5)
        u = rng.uniform(-20, 20, 2)
        A, B = arm.linearize(x, u, dt, substeps)
        assert A.shape == (arm.nx, arm.nx) and B.shape == (arm.nx, 2)
        A_fd = np.column_stack(
            [
                (arm.step(x + eps * e, u, dt, substeps) - arm.step(x - eps * e, u, dt, substeps)) / (2 * eps)
                for e in np.eye(arm.nx)
            ]
        )
        B_fd = np.column_stack(
            [
                (arm.step(x, u + eps * e, dt, substeps) - arm.step(x, u - eps * e, dt, substeps)) / (2 * eps)
                for e in np.eye(2)
            ]
        )
        assert np.abs(A - A_fd).max() <= 1e-6 * np.abs(A_fd).max()
        assert np.abs(B - B_fd).max() <= 1e-6 * np.abs(B_fd).max()


def test_step_substeps_converge_to_fine_integration():
    arm = lbmpc.FlexibleArm(lbmpc.ArmParams())
    x = random_state(arm, np.random.default_rng(17))
    u = np.array([3.0, -1.0])
    fine = x.copy()
    for _ in range(100):
        fine = arm.step(fine, u, 1e-4)
    coarse_error = np.abs(arm.step(x, u, 0.01, 1) - fine).max()
    sub_error = np.abs(arm.step(x, u, 0.01, 4) - fine).max()
    assert sub_error < coarse_error / 50  # fourth order: 4 substeps cut the error by about 256


def test_dynamics_solves_equations_of_motion(arm):
    rng = np.random.default_rng(18)
    x = random_state(arm, rng)
    u = rng.uniform(-10, 10, 2)
    q, qd = x[: arm.nq], x[arm.nq :]
    xdot = arm.dynamics(x, u)
    np.testing.assert_array_equal(xdot[: arm.nq], qd)
    generalized_force = np.concatenate([u, np.zeros(arm.n_modes)])
    lhs = arm.mass_matrix(q) @ xdot[arm.nq :] + arm.bias(q, qd) + arm.stiffness_matrix() @ q + arm.damping_matrix() @ qd
    np.testing.assert_allclose(lhs, generalized_force, rtol=0, atol=1e-10 * max(1.0, np.abs(u).max()))


def test_tip_position_at_zero_deflection_is_rigid_two_link_kinematics(arm):
    rng = np.random.default_rng(19)
    p = arm.params
    for _ in range(10):
        x = np.zeros(arm.nx)
        x[:2] = rng.uniform(-math.pi, math.pi, 2)
        x[arm.nq :] = rng.normal(size=arm.nq)  # velocities do not move the tip
        t1, t2 = x[0], x[1]
        expected = [
            p.L1 * math.cos(t1) + p.L2 * math.cos(t1 + t2),
            p.L1 * math.sin(t1) + p.L2 * math.sin(t1 + t2),
        ]
        np.testing.assert_allclose(arm.tip_position(x), expected, rtol=0, atol=1e-14)


def test_tip_deflection_is_sum_of_modal_coordinates(arm):
    x = np.zeros(arm.nx)
    x[2 : arm.nq] = np.linspace(0.01, 0.04, arm.n_modes)  # link 2 along the x axis: deflection along y
    np.testing.assert_allclose(arm.tip_position(x), [0.3 + 1.7, x[2 : arm.nq].sum()], rtol=0, atol=1e-14)


def test_tip_jacobian_matches_finite_differences(arm):
    rng = np.random.default_rng(20)
    eps = 1e-6
    for _ in range(5):
        x = random_state(arm, rng, deflection=0.2)
        J = arm.tip_jacobian(x)
        J_fd = np.column_stack(
            [(arm.tip_position(x + eps * e) - arm.tip_position(x - eps * e)) / (2 * eps) for e in np.eye(arm.nx)]
        )
        assert J.shape == (2, arm.nx)
        np.testing.assert_allclose(J, J_fd, rtol=0, atol=1e-8)
        assert not J[:, arm.nq :].any()


# Locked joints: the modal block Mphi dd + K d = 0 with the exact clamped-tip-mass eigenfunctions as
# assumed modes. Rayleigh-Ritz over the exact eigenfunctions reproduces the exact eigenvalues, so the only
# error left is the quadrature of the modal integrals (composite 8 x 16-point Gauss-Legendre, converged to
# ~1e-14 for these smooth integrands; measured 3e-15) and rounding in the eigen solver. Relative tolerance
# 1e-11 keeps a margin and still catches any modelling error (a wrong boundary condition or a dropped
# tip-mass term moves the frequencies by percent). Rayleigh-Ritz frequencies are upper bounds, so they may
# never fall below the exact values by more than the quadrature allowance (1e-12 relative).
@pytest.mark.parametrize("m_L2", [0.5, 10.0, 100.0, 500.0])
def test_locked_joint_frequencies_match_tip_mass_cantilever(arm, m_L2):
    params = arm.params
    params.m_L2 = m_L2
    arm = lbmpc.FlexibleArm(params)
    r = params.m_L2 / (params.rhoA * params.L2)
    beta = exact_tip_mass_roots(r, arm.n_modes)
    exact = beta**2 * math.sqrt(params.EI / (params.rhoA * params.L2**4))
    modal = slice(2, arm.nq)
    M_phi = arm.mass_matrix(np.zeros(arm.nq))[modal, modal]
    K = arm.stiffness_matrix()[modal, modal]
    from_matrices = np.sqrt(eigh(K, M_phi, eigvals_only=True))
    for omega in (from_matrices, arm.natural_frequencies()):
        np.testing.assert_allclose(omega, exact, rtol=1e-11, atol=0)
        assert np.all(omega >= exact * (1 - 1e-12))


def test_nominal_first_frequency():
    # docs/model.md quotes 0.557 rad/s; the frequency equation gives it independently above.
    assert lbmpc.FlexibleArm(lbmpc.ArmParams()).natural_frequencies()[0] == pytest.approx(0.5567, abs=1e-3)


def test_damping_matrix_is_modal(arm):
    params = arm.params
    params.damping_ratio = 0.03
    arm = lbmpc.FlexibleArm(params)
    modal = slice(2, arm.nq)
    M_phi = arm.mass_matrix(np.zeros(arm.nq))[modal, modal]
    K, D = arm.stiffness_matrix(), arm.damping_matrix()
    assert not K[:2].any() and not K[:, :2].any() and not D[:2].any() and not D[:, :2].any()
    omega2, V = eigh(K[modal, modal], M_phi)
    np.testing.assert_allclose(V.T @ D[modal, modal] @ V, np.diag(2 * 0.03 * np.sqrt(omega2)), rtol=0, atol=1e-9)


def test_energy_definition(arm):
    x = random_state(arm, np.random.default_rng(21))
    q, qd = x[: arm.nq], x[arm.nq :]
    expected = 0.5 * qd @ arm.mass_matrix(q) @ qd + 0.5 * q @ arm.stiffness_matrix() @ q
    assert arm.energy(x) == pytest.approx(expected, rel=1e-13)


# ---- ArmParams ------------------------------------------------------------------------------------------


def test_params_defaults_are_paper_values():
    p = lbmpc.ArmParams()
    nominal = dict(
        L1=0.3, m_L1=26.07, J_L1=20.86, I_h=30.0, rhoA=54.98, EI=16.485, M_j=5.0, I_j=15.0, L2=1.7, m_L2=10.0
    )
    for name, value in nominal.items():
        assert getattr(p, name) == value
    assert p.n_modes == 2 and p.damping_ratio == 0.01


def test_params_keywords_attributes_equality_repr_pickle():
    p = lbmpc.ArmParams(EI=20.0, n_modes=3)
    assert p.EI == 20.0 and p.n_modes == 3 and p.L1 == 0.3
    q = lbmpc.ArmParams(EI=20.0, n_modes=3)
    assert p == q and p != lbmpc.ArmParams()
    q.rhoA = 50.0
    assert q.rhoA == 50.0 and p != q
    assert "EI=20" in repr(p) and "n_modes=3" in repr(p)
    assert pickle.loads(pickle.dumps(p)) == p
    with pytest.raises(TypeError):
        lbmpc.ArmParams(0.3)  # keywords only


def test_fingerprint_identifies_parameters():
    p = lbmpc.ArmParams()
    f = p.fingerprint()
    assert len(f) == 16 and int(f, 16) >= 0
    assert lbmpc.ArmParams().fingerprint() == f
    assert lbmpc.ArmParams(m_L2=10.000001).fingerprint() != f
    assert lbmpc.ArmParams(n_modes=3).fingerprint() != f


@pytest.mark.parametrize("level", [0.0, 0.2, 0.4])
def test_perturbed_scales_inertia_and_stiffness_only(level):
    p = lbmpc.ArmParams()
    a = p.perturbed(level, 7)
    assert a.L1 == p.L1 and a.L2 == p.L2 and a.n_modes == p.n_modes and a.damping_ratio == p.damping_ratio
    for name in PERTURBED:
        factor = getattr(a, name) / getattr(p, name)
        assert min(abs(factor - (1 + level)), abs(factor - (1 - level))) < 1e-15
    assert a == p.perturbed(level, 7)  # reproducible by seed


def test_perturbed_seeds_differ():
    p = lbmpc.ArmParams()
    draws = {tuple(getattr(p.perturbed(0.2, seed), n) for n in PERTURBED) for seed in range(10)}
    assert len(draws) > 5
    signs = np.array([[getattr(p.perturbed(0.2, seed), n) > getattr(p, n) for n in PERTURBED] for seed in range(200)])
    assert 0.35 < signs.mean() < 0.65  # both signs drawn, about equally often


@pytest.mark.parametrize("level", [-0.1, 1.0, 1.5, math.nan])
def test_perturbed_rejects_level(level):
    with pytest.raises(ValueError, match=r"level.*\[0, 1\)"):
        lbmpc.ArmParams().perturbed(level, 0)


@pytest.mark.parametrize("name", PHYSICAL)
@pytest.mark.parametrize("value", [0.0, -1.0, math.inf, math.nan])
def test_params_reject_non_positive(name, value):
    with pytest.raises(ValueError, match=rf"{name}.*> 0"):
        lbmpc.ArmParams(**{name: value})
    p = lbmpc.ArmParams()
    setattr(p, name, value)
    with pytest.raises(ValueError, match=name):
        p.validate()
    with pytest.raises(ValueError, match=name):
        lbmpc.FlexibleArm(p)


@pytest.mark.parametrize("n_modes", [0, 5, -1])
def test_params_reject_n_modes(n_modes):
    with pytest.raises(ValueError, match=rf"n_modes.*1\.\.4.*{n_modes}"):
        lbmpc.ArmParams(n_modes=n_modes)


@pytest.mark.parametrize("zeta", [-0.01, math.nan])
def test_params_reject_damping_ratio(zeta):
    with pytest.raises(ValueError, match=r"damping_ratio.*>= 0"):
        lbmpc.ArmParams(damping_ratio=zeta)


# ---- FlexibleArm bindings and bad input -----------------------------------------------------------------


def test_arm_bindings_shapes_and_types(arm):
    x = random_state(arm, np.random.default_rng(22))
    u = np.array([1.0, -2.0])
    q, qd = x[: arm.nq], x[arm.nq :]
    assert (arm.nq, arm.nx, arm.nu) == (2 + arm.n_modes, 2 * (2 + arm.n_modes), 2)
    assert arm.params == lbmpc.ArmParams(n_modes=arm.n_modes)
    results = {
        "mass_matrix": (arm.mass_matrix(q), (arm.nq, arm.nq)),
        "bias": (arm.bias(q, qd), (arm.nq,)),
        "stiffness_matrix": (arm.stiffness_matrix(), (arm.nq, arm.nq)),
        "damping_matrix": (arm.damping_matrix(), (arm.nq, arm.nq)),
        "natural_frequencies": (arm.natural_frequencies(), (arm.n_modes,)),
        "dynamics": (arm.dynamics(x, u), (arm.nx,)),
        "step": (arm.step(x, u, 0.01), (arm.nx,)),
        "step_substeps": (arm.step(x, u, dt=0.01, substeps=2), (arm.nx,)),
        "A": (arm.linearize(x, u, 0.01)[0], (arm.nx, arm.nx)),
        "B": (arm.linearize(x, u, dt=0.01, substeps=2)[1], (arm.nx, 2)),
        "tip_position": (arm.tip_position(x), (2,)),
        "tip_jacobian": (arm.tip_jacobian(x), (2, arm.nx)),
    }
    for name, (value, shape) in results.items():
        assert isinstance(value, np.ndarray) and value.dtype == np.float64 and value.shape == shape, name
        assert np.all(np.isfinite(value)), name
    assert isinstance(arm.energy(x), float)
    assert np.all(np.diff(arm.natural_frequencies()) > 0)
    assert arm.step(list(x), list(u), 0.01).tolist() == arm.step(x, u, 0.01).tolist()  # array-likes accepted


def test_arm_rejects_bad_arrays():
    arm = lbmpc.FlexibleArm(lbmpc.ArmParams())
    x, u, q = np.zeros(arm.nx), np.zeros(2), np.zeros(arm.nq)
    bad_x = [np.zeros(arm.nx + 1), np.zeros((arm.nx, 1)), np.full(arm.nx, np.nan), np.full(arm.nx, np.inf)]
    calls = [
        lambda v: arm.dynamics(v, u),
        lambda v: arm.step(v, u, 0.01),
        lambda v: arm.linearize(v, u, 0.01),
        arm.tip_position,
        arm.tip_jacobian,
        arm.energy,
    ]
    for call in calls:
        for v in bad_x:
            with pytest.raises(ValueError, match=r"^x: "):
                call(v)
    for v in [np.zeros(3), np.array([0.0, math.nan])]:
        with pytest.raises(ValueError, match=r"^u: "):
            arm.step(x, v, 0.01)
        with pytest.raises(ValueError, match=r"^u: "):
            arm.linearize(x, v, 0.01)
    with pytest.raises(ValueError, match=r"^q: expected shape \(4,\), got \(3,\)"):
        arm.mass_matrix(np.zeros(3))
    with pytest.raises(ValueError, match=r"^qd: "):
        arm.bias(q, np.full(arm.nq, np.nan))
    with pytest.raises(ValueError, match="x: expected an array of floats"):
        arm.step("abc", u, 0.01)


@pytest.mark.parametrize("dt", [0.0, -0.01, math.nan, math.inf])
def test_arm_rejects_bad_dt(dt):
    arm = lbmpc.FlexibleArm(lbmpc.ArmParams())
    with pytest.raises(ValueError, match=r"dt: expected a finite step > 0"):
        arm.step(np.zeros(arm.nx), np.zeros(2), dt)
    with pytest.raises(ValueError, match=r"dt: expected a finite step > 0"):
        arm.linearize(np.zeros(arm.nx), np.zeros(2), dt)


@pytest.mark.parametrize("substeps", [0, -3])
def test_arm_rejects_bad_substeps(substeps):
    arm = lbmpc.FlexibleArm(lbmpc.ArmParams())
    with pytest.raises(ValueError, match=rf"substeps: expected an integer >= 1, got {substeps}"):
        arm.step(np.zeros(arm.nx), np.zeros(2), 0.01, substeps)
    with pytest.raises(ValueError, match=rf"substeps: expected an integer >= 1, got {substeps}"):
        arm.linearize(np.zeros(arm.nx), np.zeros(2), 0.01, substeps)
