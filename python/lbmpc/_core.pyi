"""Type stubs of lbmpc._core (generated from the bindings by pybind11-stubgen, then simplified; see
scripts/make_stub.py). Array arguments accept anything numpy converts to float64 of the documented shape."""

from __future__ import annotations

import typing

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__: list[str] = [
    "FEATURE_SETS",
    "LSTM_LIMITS",
    "ArmParams",
    "Controller",
    "FeatureLayout",
    "FlexibleArm",
    "Lstm",
    "MpcSettings",
    "ReferenceMotion",
    "ReferenceMotionPlanner",
    "ReferenceMotionSettings",
    "rigid_inverse_kinematics",
]

class ArmParams:
    """
    Physical parameters of the rigid-flexible two-link arm (SI units); defaults are the paper's nominal values.
    """

    __hash__: typing.ClassVar[None] = None
    def __eq__(self, arg0: ArmParams) -> bool: ...
    def __getstate__(self) -> tuple: ...
    def __init__(
        self,
        *,
        L1: float = 0.3,
        m_L1: float = 26.07,
        J_L1: float = 20.86,
        I_h: float = 30.0,
        rhoA: float = 54.98,
        EI: float = 16.485,
        M_j: float = 5.0,
        I_j: float = 15.0,
        L2: float = 1.7,
        m_L2: float = 10.0,
        n_modes: int = 2,
        damping_ratio: float = 0.01,
        viscous_1: float = 0.0,
        viscous_2: float = 0.0,
        coulomb_1: float = 0.0,
        coulomb_2: float = 0.0,
        stribeck_1: float = 0.0,
        stribeck_2: float = 0.0,
        stribeck_velocity: float = 0.05,
        friction_smoothing: float = 0.01,
        gravity_x: float = 0.0,
        gravity_y: float = 0.0,
        c_L1: float = 0.15,
        actuator_lag_1: float = 0.0,
        actuator_lag_2: float = 0.0,
        input_delay: int = 0,
    ) -> None:
        """
        Validated parameters (ValueError when out of range). Joint friction of joint j at the joint rate w: viscous_j w + (coulomb_j + stribeck_j exp(-(w / stribeck_velocity)^2)) tanh(w / friction_smoothing); gravity (gravity_x, gravity_y) in the base frame; a first-order torque lag of time constant actuator_lag_j [s] per joint and an input delay of input_delay samples, which add the actuators' states to FlexibleArm's state. The defaults are without friction, gravity and actuator dynamics.
        """
    def __ne__(self, arg0: ArmParams) -> bool: ...
    def __repr__(self) -> str: ...
    def __setstate__(self, arg0: tuple) -> None: ...
    def fingerprint(self) -> str:
        """
        16 hex digits identifying these parameters.
        """
    def has_actuator_lag(self) -> bool:
        """
        any actuator lag time constant nonzero
        """
    def has_friction(self) -> bool:
        """
        any joint friction coefficient nonzero
        """
    def has_gravity(self) -> bool:
        """
        any gravity component nonzero
        """
    def n_actuator_states(self) -> int:
        """
        the states the actuators add to FlexibleArm's: 2 lag torques (with a lag) + 2 input_delay commands
        """
    def perturbed(self, level: float, seed: int) -> ArmParams:
        """
        Copy with every inertial and stiffness parameter scaled by (1 +- level), signs drawn from seed.
        """
    def validate(self) -> None:
        """
        ValueError naming the first parameter out of range.
        """
    @property
    def EI(self) -> float:
        """
        flexural rigidity of the flexible link [N m^2]
        """
    @EI.setter
    def EI(self, arg0: float) -> None: ...
    @property
    def I_h(self) -> float:
        """
        hub inertia of link 2 about joint 2 [kg m^2]
        """
    @I_h.setter
    def I_h(self, arg0: float) -> None: ...
    @property
    def I_j(self) -> float:
        """
        rotor inertia of joint 2 [kg m^2]
        """
    @I_j.setter
    def I_j(self, arg0: float) -> None: ...
    @property
    def J_L1(self) -> float:
        """
        inertia of link 1 about joint 1 [kg m^2]
        """
    @J_L1.setter
    def J_L1(self, arg0: float) -> None: ...
    @property
    def L1(self) -> float:
        """
        length of rigid link 1 [m]
        """
    @L1.setter
    def L1(self, arg0: float) -> None: ...
    @property
    def L2(self) -> float:
        """
        length of the flexible link [m]
        """
    @L2.setter
    def L2(self, arg0: float) -> None: ...
    @property
    def M_j(self) -> float:
        """
        elbow point mass at the end of link 1 [kg]
        """
    @M_j.setter
    def M_j(self, arg0: float) -> None: ...
    @property
    def actuator_lag_1(self) -> float:
        """
        time constant of joint 1's first-order torque lag [s], >= 0; 0 = none
        """
    @actuator_lag_1.setter
    def actuator_lag_1(self, arg0: float) -> None: ...
    @property
    def actuator_lag_2(self) -> float:
        """
        time constant of joint 2's first-order torque lag [s], >= 0; 0 = none
        """
    @actuator_lag_2.setter
    def actuator_lag_2(self, arg0: float) -> None: ...
    @property
    def c_L1(self) -> float:
        """
        distance of link 1's centre of mass from joint 1 [m], >= 0 (gravity only)
        """
    @c_L1.setter
    def c_L1(self, arg0: float) -> None: ...
    @property
    def coulomb_1(self) -> float:
        """
        Coulomb friction torque of joint 1 [N m], >= 0
        """
    @coulomb_1.setter
    def coulomb_1(self, arg0: float) -> None: ...
    @property
    def coulomb_2(self) -> float:
        """
        Coulomb friction torque of joint 2 [N m], >= 0
        """
    @coulomb_2.setter
    def coulomb_2(self, arg0: float) -> None: ...
    @property
    def damping_ratio(self) -> float:
        """
        modal damping ratio [-], >= 0
        """
    @damping_ratio.setter
    def damping_ratio(self, arg0: float) -> None: ...
    @property
    def friction_smoothing(self) -> float:
        """
        width eps of the smooth sign tanh(w / eps) [rad/s], > 0
        """
    @friction_smoothing.setter
    def friction_smoothing(self, arg0: float) -> None: ...
    @property
    def gravity_x(self) -> float:
        """
        in-plane gravity along the base x axis (link 1 at theta1 = 0) [m/s^2]
        """
    @gravity_x.setter
    def gravity_x(self, arg0: float) -> None: ...
    @property
    def gravity_y(self) -> float:
        """
        in-plane gravity along the base y axis [m/s^2]
        """
    @gravity_y.setter
    def gravity_y(self, arg0: float) -> None: ...
    @property
    def input_delay(self) -> int:
        """
        delay of the torque command [whole samples], 0..8
        """
    @input_delay.setter
    def input_delay(self, arg0: int) -> None: ...
    @property
    def m_L1(self) -> float:
        """
        mass of link 1 [kg] (enters the inertia only through J_L1)
        """
    @m_L1.setter
    def m_L1(self, arg0: float) -> None: ...
    @property
    def m_L2(self) -> float:
        """
        payload point mass at the tip [kg]
        """
    @m_L2.setter
    def m_L2(self, arg0: float) -> None: ...
    @property
    def n_modes(self) -> int:
        """
        assumed modes of the flexible link, 1..4
        """
    @n_modes.setter
    def n_modes(self, arg0: int) -> None: ...
    @property
    def rhoA(self) -> float:
        """
        mass per length of the flexible link [kg/m]
        """
    @rhoA.setter
    def rhoA(self, arg0: float) -> None: ...
    @property
    def stribeck_1(self) -> float:
        """
        breakaway friction of joint 1 in excess of Coulomb at zero speed [N m], >= 0
        """
    @stribeck_1.setter
    def stribeck_1(self, arg0: float) -> None: ...
    @property
    def stribeck_2(self) -> float:
        """
        breakaway friction of joint 2 in excess of Coulomb at zero speed [N m], >= 0
        """
    @stribeck_2.setter
    def stribeck_2(self, arg0: float) -> None: ...
    @property
    def stribeck_velocity(self) -> float:
        """
        Stribeck velocity v_s [rad/s], > 0
        """
    @stribeck_velocity.setter
    def stribeck_velocity(self, arg0: float) -> None: ...
    @property
    def viscous_1(self) -> float:
        """
        viscous friction coefficient of joint 1 [N m s/rad], >= 0
        """
    @viscous_1.setter
    def viscous_1(self, arg0: float) -> None: ...
    @property
    def viscous_2(self) -> float:
        """
        viscous friction coefficient of joint 2 [N m s/rad], >= 0
        """
    @viscous_2.setter
    def viscous_2(self, arg0: float) -> None: ...

class FlexibleArm:
    """
    Planar rigid-flexible two-link arm: q = [theta1, theta2, delta_1..delta_m], x = [q, qd], u = joint torques [N m]. With ArmParams actuator fields x = [q, qd, tau_lag (2, with a lag), queued commands (2 input_delay, oldest first)] and step() is one sample of the arm with its actuators (docs/model.md).
    """
    def __init__(self, params: ArmParams = ...) -> None: ...
    def __repr__(self) -> str: ...
    def bias(self, q: ArrayLike, qd: ArrayLike) -> NDArray[np.float64]:
        """
        Coriolis and centrifugal terms h(q, qd), (nq,)
        """
    def damping_matrix(self) -> NDArray[np.float64]:
        """
        D, (nq, nq)
        """
    def dynamics(self, x: ArrayLike, u: ArrayLike) -> NDArray[np.float64]:
        """
        xdot = f(x, u), (nx,); RuntimeError for the arm with actuator states (a sampled model: use step())
        """
    def energy(self, x: ArrayLike) -> float:
        """
        T + V [J]: kinetic, elastic and (with gravity) gravitational energy of the arm
        """
    def linearize(
        self, x: ArrayLike, u: ArrayLike, dt: float, substeps: int = 1
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """
        exact Jacobians (A (nx, nx), B (nx, 2)) of step()
        """
    def mass_matrix(self, q: ArrayLike) -> NDArray[np.float64]:
        """
        M(q), (nq, nq)
        """
    def natural_frequencies(self) -> NDArray[np.float64]:
        """
        locked-joint frequencies [rad/s], (n_modes,)
        """
    def step(self, x: ArrayLike, u: ArrayLike, dt: float, substeps: int = 1) -> NDArray[np.float64]:
        """
        RK4 step of length dt [s], (nx,); with actuator states one sample (the delay counts steps)
        """
    def step_batch(self, X: ArrayLike, U: ArrayLike, dt: float, substeps: int = 1) -> NDArray[np.float64]:
        """
        step() of every row: X (n, nx) states, U (n, 2) inputs -> (n, nx) next states; the GIL is released
        """
    def stiffness_matrix(self) -> NDArray[np.float64]:
        """
        K, (nq, nq)
        """
    def tip_jacobian(self, x: ArrayLike) -> NDArray[np.float64]:
        """
        d tip_position / dx, (2, nx) (zero on the rate and actuator columns)
        """
    def tip_position(self, x: ArrayLike) -> NDArray[np.float64]:
        """
        tip position in the base frame [m], (2,)
        """
    @property
    def n_actuator_states(self) -> int:
        """
        lag torques (2, with a lag) and queued commands (2 input_delay) at the end of x
        """
    @property
    def n_modes(self) -> int: ...
    @property
    def nq(self) -> int: ...
    @property
    def nu(self) -> int: ...
    @property
    def nx(self) -> int:
        """
        state length: physical_nx + n_actuator_states
        """
    @property
    def params(self) -> ArmParams:
        """
        a copy of the parameters
        """
    @property
    def physical_nx(self) -> int:
        """
        length of [q, qd]: 2 nq
        """

class FeatureLayout:
    """
    Where a residual model's feature row keeps x_k, dx_k and u_k: the one definition (C++ residual_model.hpp) that the controller and the training code share. Row k: sample k; a window of p rows predicts dx_{k+1}.
    """
    @staticmethod
    def of(feature_set: str, nx: int, nu: int = 2) -> FeatureLayout:
        """
        The layout of a feature set ("paper": [dx, u]; "state": [x, dx, u]); ValueError if unknown.
        """
    def __repr__(self) -> str: ...
    @property
    def dx_column(self) -> int:
        """
        first column of dx_k
        """
    @property
    def feature_set(self) -> str: ...
    @property
    def has_state(self) -> bool: ...
    @property
    def nu(self) -> int: ...
    @property
    def nx(self) -> int: ...
    @property
    def u_column(self) -> int:
        """
        first column of u_k
        """
    @property
    def width(self) -> int:
        """
        columns per row (n_in)
        """
    @property
    def x_column(self) -> int:
        """
        first column of x_k; -1 if the set has no state
        """

class Lstm:
    """
    Residual LSTM forward pass: raw feature window (window, n_in) -> raw residual (n_out,). The gate weights are float32 or bfloat16 (precision, chosen at load; products and sums in float32).
    """
    @staticmethod
    def load(path: ArrayLike, precision: str = "bfloat16") -> Lstm:
        """
        Load and validate a .safetensors file written by lbmpc.learning.export (OSError / ValueError); precision: "float32" (the file's weights) or "bfloat16" (rounded to nearest, half the bytes, the default: within 0.04 % of float32 on the paper's model).
        """
    @staticmethod
    def random(
        *,
        feature_set: str = "paper",
        nx: int = 8,
        window: int = 5,
        hidden: int = 64,
        layers: int = 2,
        dt: float = 0.01,
        nominal_fingerprint: str = "",
        seed: int = 0,
        output_scale: float = 1.0,
        precision: str = "float32",
    ) -> Lstm:
        """
        Random weights and normalization (benchmarks, tests); output_scale (> 0) multiplies every output.
        """
    def __repr__(self) -> str: ...
    def predict(self, window: ArrayLike) -> NDArray[np.float64]:
        """
        Raw features (window, n_in), oldest row first -> raw residual dx (n_out,).
        """
    def predict_autoregressive(
        self, rows: ArrayLike, count: int, feedback_column: int
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """
        count windows over rows (>= count + window - 1, n_in): window l = rows l..l+window-1; its output is fed back into row l+window, columns feedback_column.. (if it exists). Returns (outputs (count, n_out), rows with the feedback).
        """
    def save(self, path: ArrayLike) -> None:
        """
        Write the model in the format load() reads (float32 models only: RuntimeError otherwise).
        """
    def with_precision(self, precision: str) -> Lstm:
        """
        The same float32 weights in another precision (RuntimeError from a reduced one).
        """
    @property
    def dt(self) -> float: ...
    @property
    def feature_set(self) -> str: ...
    @property
    def hidden(self) -> int: ...
    @property
    def layers(self) -> int: ...
    @property
    def n_in(self) -> int: ...
    @property
    def n_out(self) -> int: ...
    @property
    def nominal_fingerprint(self) -> str: ...
    @property
    def nx(self) -> int: ...
    @property
    def precision(self) -> str:
        """
        storage of the gate weights: "float32" or "bfloat16"
        """
    @property
    def weight_bytes(self) -> int:
        """
        weight storage (gate matrices in the precision, the rest float32) [bytes]
        """
    @property
    def window(self) -> int: ...

class MpcSettings:
    """
    MPC settings. Keyword arguments set any field; an unknown keyword raises TypeError, a bad value ValueError. Per-joint fields take a number (both joints) or two values.
    """
    def __init__(self, **kwargs) -> None: ...
    def validate(self) -> None:
        """
        ValueError naming the first bad field.
        """
    @property
    def adaptive_rho_interval(self) -> int:
        """
        OSQP rho update interval (0: fixed rho)
        """
    @adaptive_rho_interval.setter
    def adaptive_rho_interval(self, arg1: int) -> None: ...
    @property
    def allow_fingerprint_mismatch(self) -> bool:
        """
        accept an Lstm trained for other nominal parameters
        """
    @allow_fingerprint_mismatch.setter
    def allow_fingerprint_mismatch(self, arg0: bool) -> None: ...
    @property
    def brake_damping(self) -> NDArray[np.float64]:
        """
        D of the brake u = -D thetadot [N m s/rad], >= 0, applied once the shifted plan has run out
        """
    @brake_damping.setter
    def brake_damping(self, arg1: ArrayLike) -> None: ...
    @property
    def check_termination(self) -> int:
        """
        OSQP residual check interval, >= 1
        """
    @check_termination.setter
    def check_termination(self, arg1: int) -> None: ...
    @property
    def dt(self) -> float:
        """
        sampling time [s], > 0
        """
    @dt.setter
    def dt(self, arg0: float) -> None: ...
    @property
    def du_max(self) -> NDArray[np.float64]:
        """
        |du| bound per joint per sample [N m], > 0
        """
    @du_max.setter
    def du_max(self, arg1: ArrayLike) -> None: ...
    @property
    def du_weight(self) -> NDArray[np.float64]:
        """
        R on the increments, > 0
        """
    @du_weight.setter
    def du_weight(self, arg1: ArrayLike) -> None: ...
    @property
    def eps_abs(self) -> float:
        """
        OSQP absolute tolerance, > 0
        """
    @eps_abs.setter
    def eps_abs(self, arg1: float) -> None: ...
    @property
    def eps_rel(self) -> float:
        """
        OSQP relative tolerance, >= 0
        """
    @eps_rel.setter
    def eps_rel(self, arg1: float) -> None: ...
    @property
    def horizon(self) -> int:
        """
        H, samples, >= 1
        """
    @horizon.setter
    def horizon(self, arg0: int) -> None: ...
    @property
    def joint_angle_weight(self) -> NDArray[np.float64]:
        """
        weight on theta - theta_ref, >= 0
        """
    @joint_angle_weight.setter
    def joint_angle_weight(self, arg1: ArrayLike) -> None: ...
    @property
    def joint_rate_weight(self) -> NDArray[np.float64]:
        """
        weight on rate errors, >= 0
        """
    @joint_rate_weight.setter
    def joint_rate_weight(self, arg1: ArrayLike) -> None: ...
    @property
    def lstm_threads(self) -> int:
        """
        threads of the residual LSTM (1 + pinned workers), 1..64
        """
    @lstm_threads.setter
    def lstm_threads(self, arg0: int) -> None: ...
    @property
    def max_iter(self) -> int:
        """
        OSQP iteration limit, >= 1
        """
    @max_iter.setter
    def max_iter(self, arg1: int) -> None: ...
    @property
    def modal_rate_weight(self) -> float:
        """
        weight on the modal rates, >= 0
        """
    @modal_rate_weight.setter
    def modal_rate_weight(self, arg0: float) -> None: ...
    @property
    def modal_weight(self) -> float:
        """
        weight on the modal amplitudes [1/m^2], >= 0
        """
    @modal_weight.setter
    def modal_weight(self, arg0: float) -> None: ...
    @property
    def polish(self) -> bool:
        """
        OSQP polishing (allocates; off by default)
        """
    @polish.setter
    def polish(self, arg1: bool) -> None: ...
    @property
    def qp_solver(self) -> str:
        """
        the condensed QP's solver: "active_set" (Goldfarb-Idnani, exact to rounding, the default; max_iter limits its active-set changes) or "osqp" (ADMM to eps_abs / eps_rel)
        """
    @qp_solver.setter
    def qp_solver(self, arg1: str) -> None: ...
    @property
    def residual_jacobians(self) -> bool:
        """
        add the residual model's row Jacobians (when it has row_jacobian) to the prediction's A_l, B_l
        """
    @residual_jacobians.setter
    def residual_jacobians(self, arg0: bool) -> None: ...
    @property
    def rho(self) -> float:
        """
        OSQP initial ADMM step, > 0
        """
    @rho.setter
    def rho(self, arg1: float) -> None: ...
    @property
    def scaling(self) -> int:
        """
        OSQP Ruiz equilibration passes, >= 0
        """
    @scaling.setter
    def scaling(self, arg1: int) -> None: ...
    @property
    def sqp_iterations(self) -> int:
        """
        QP solves per sample, >= 1 (1: real-time iteration; more: Gauss-Newton iterations at the measured state inside feedback)
        """
    @sqp_iterations.setter
    def sqp_iterations(self, arg0: int) -> None: ...
    @property
    def substeps(self) -> int:
        """
        RK4 substeps per sample of the prediction model, >= 1
        """
    @substeps.setter
    def substeps(self, arg0: int) -> None: ...
    @property
    def terminal_input_weight(self) -> NDArray[np.float64]:
        """
        input weight of the terminal LQR, > 0
        """
    @terminal_input_weight.setter
    def terminal_input_weight(self, arg1: ArrayLike) -> None: ...
    @property
    def terminal_lqr(self) -> bool:
        """
        terminal weight = LQR cost-to-go about the reference state (True) or the stage weight (False)
        """
    @terminal_lqr.setter
    def terminal_lqr(self, arg0: bool) -> None: ...
    @property
    def tip_weight(self) -> NDArray[np.float64]:
        """
        Q on the tip error (x, y) [1/m^2], >= 0
        """
    @tip_weight.setter
    def tip_weight(self, arg1: ArrayLike) -> None: ...
    @property
    def u_max(self) -> NDArray[np.float64]:
        """
        |u| bound per joint [N m], > 0
        """
    @u_max.setter
    def u_max(self, arg1: ArrayLike) -> None: ...
    @property
    def warm_start(self) -> bool:
        """
        warm start OSQP from the shifted plan
        """
    @warm_start.setter
    def warm_start(self, arg1: bool) -> None: ...

class Controller:
    """
    Learning-based MPC of the flexible arm (nominal MPC when residual is None): condensed du-QP, real-time iteration, one persistent QP solver (settings.qp_solver).
    """
    def __init__(self, *, nominal: FlexibleArm, settings: MpcSettings = ..., residual: ArrayLike = None) -> None:
        """
        residual: None (nominal MPC), an lbmpc.Lstm, or a Python object with feature_set, window, nx, dt, nominal_fingerprint and predict(window (p, n_in)) -> (nx,) (and optionally row_jacobian(window) -> (d_x, d_u)); a Python model takes the GIL at every prediction (experiments and tests, not real time).
        """
    def feedback(self, x: ArrayLike) -> NDArray[np.float64]:
        """
        Input (2,) [N m] for the measured state x (nx,) of the prepared sample: the prepared QP corrected to first order for x - x^_k (its gradient through the state sensitivities), solved, projected onto the exact bounds. RuntimeError if nothing is prepared; ValueError for a bad x (the preparation is kept).
        """
    def last_qp(
        self,
    ) -> tuple[
        NDArray[np.float64],
        NDArray[np.float64],
        NDArray[np.float64],
        NDArray[np.float64],
        NDArray[np.float64],
        NDArray[np.float64],
    ]:
        """
        (P, q, A, l, u, solution) of the last QP: min 1/2 x'Px + q'x s.t. l <= A x <= u (dense numpy arrays).
        """
    def prepare(self, ref: ArrayLike, state_ref: ArrayLike = None, input_ref: ArrayLike = None) -> None:
        """
        Preparation of the coming sample k before its state is measured (the real-time iteration's first phase): linearizes along the previous plan about the predicted state x^_k = f_nom(x_{k-1}, u_{k-1}) + r^_k (r^_k: the residual model's prediction of dx_k; after reset: x0), condenses and factorizes the QP. Same reference arguments as step. Then feedback(x) with the measured x_k.
        """
    def reset(self, x0: ArrayLike, u_prev: ArrayLike) -> None:
        """
        Start a run at state x0 (nx,) with previous input u_prev (2,).
        """
    def set_qp_iteration_limit(self, max_iter: int) -> None:
        """
        The QP's ADMM iteration limit (settings.max_iter at construction) from the next solve on, >= 1.
        """
    def step(
        self, x: ArrayLike, ref: ArrayLike, state_ref: ArrayLike = None, input_ref: ArrayLike = None
    ) -> NDArray[np.float64]:
        """
        Input (2,) [N m] for the measured state x (nx,): prepare linearized at x itself, then feedback(x). ref (H, 2): tip targets of samples k+1 .. k+H [m]; optionally a consistent reference: state_ref (H, nx), states of samples k+1 .. k+H, and input_ref (H, 2), inputs u_k .. u_{k+H-1} [N m] (see lbmpc.feasible_reference.feasible_reference).
        """
    @property
    def info(self) -> dict:
        """
        dict of the last sample: status ('solved', 'fallback: ..' the shifted plan, 'brake: ..' the plan had run out, 'not solved: ..' a later SQP iteration failed), solved, fallback, braking, failed_samples (in a row), residual_rejected (a non-finite residual was replaced by the nominal prediction), solver_status, qp_iterations, riccati_iterations, terminal_lqr_converged, cost, time_*_us (prepare, feedback, total = prepare + feedback; lstm = the residual model only, condense, qp), planned_u (H, 2), predicted_tip (H, 2)
        """
    @property
    def nominal(self) -> FlexibleArm:
        """
        a copy of the nominal model
        """
    @property
    def prepared(self) -> bool:
        """
        whether prepare() ran since the last feedback or reset
        """
    @property
    def settings(self) -> MpcSettings:
        """
        a copy of the settings
        """

class ReferenceMotionSettings:
    """
    Settings of ReferenceMotionPlanner: J = tip_weight sum |tip_k - ref_k|^2 + du_weight sum |du_k|^2 + rest_weight |rates(x_N)|^2 subject to |u| <= u_max, |du| <= du_max. u_max and du_max take a number (both joints) or two values. ValueError naming a bad field.
    """
    def __init__(
        self,
        *,
        dt: float = 0.01,
        substeps: int = 1,
        tip_weight: float = 10000.0,
        du_weight: float = 0.01,
        rest_weight: float = 100.0,
        u_max: ArrayLike = 20.0,
        du_max: ArrayLike = 1.0,
        max_iterations: int = 50,
        tolerance: float = 1e-09,
        max_residual_updates: int = 20,
        initial_horizon: int = 10,
        allow_fingerprint_mismatch: bool = False,
    ) -> None: ...
    @property
    def allow_fingerprint_mismatch(self) -> bool:
        """
        accept a residual model trained for other nominal parameters
        """
    @property
    def dt(self) -> float:
        """
        sampling time [s]
        """
    @property
    def du_max(self) -> NDArray[np.float64]:
        """
        [N m] per sample, per joint
        """
    @property
    def du_weight(self) -> float:
        """
        on the increments [1/(N m)^2]
        """
    @property
    def initial_horizon(self) -> int:
        """
        horizon of the MPC whose closed loop is the default start
        """
    @property
    def max_iterations(self) -> int:
        """
        Gauss-Newton iterations per solve
        """
    @property
    def max_residual_updates(self) -> int:
        """
        updates of the frozen residuals of a model without Jacobians
        """
    @property
    def rest_weight(self) -> float:
        """
        on the rates at the end
        """
    @property
    def substeps(self) -> int:
        """
        RK4 substeps per sample
        """
    @property
    def tip_weight(self) -> float:
        """
        on the tip error [1/m^2]
        """
    @property
    def tolerance(self) -> float:
        """
        relative cost decrease to stop at
        """
    @property
    def u_max(self) -> NDArray[np.float64]:
        """
        [N m], per joint
        """

class ReferenceMotion:
    """
    A reference motion (ReferenceMotionPlanner.solve); rows are samples.
    """
    @property
    def bound_active_samples(self) -> int:
        """
        samples with |u| or |du| at its bound
        """
    @property
    def converged(self) -> bool:
        """
        relative cost decrease below the tolerance
        """
    @property
    def cost(self) -> float:
        """
        J
        """
    @property
    def inputs(self) -> NDArray[np.float64]:
        """
        (N+1, 2): u_0 .. u_{N-1}, the last repeated [N m]
        """
    @property
    def iterations(self) -> int:
        """
        Gauss-Newton iterations
        """
    @property
    def max_tip_error(self) -> float:
        """
        largest tip error over samples 1 .. N [m]
        """
    @property
    def model_passes(self) -> int:
        """
        evaluations of the residual model along the path
        """
    @property
    def residuals(self) -> NDArray[np.float64]:
        """
        (N, nx): r_k = x_{k+1} - f_nom(x_k, u_k), the residual model's (zero without one)
        """
    @property
    def seconds(self) -> float:
        """
        wall time of the solve [s]
        """
    @property
    def states(self) -> NDArray[np.float64]:
        """
        (N+1, nx): x_0 .. x_N
        """
    @property
    def tip(self) -> NDArray[np.float64]:
        """
        (N+1, 2): tip of the states [m]
        """
    @property
    def tip_rmse(self) -> float:
        """
        RMS tip error over samples 1 .. N [m]
        """

class ReferenceMotionPlanner:
    """
    Reference motions of a prediction model (nominal, or nominal + residual) along tip paths of `samples` rows: box-constrained iterative LQR within the input bounds. residual: None, an lbmpc.Lstm, or a Python residual model as accepted by Controller (that one keeps the GIL).
    """
    def __init__(
        self, *, nominal: FlexibleArm, settings: ReferenceMotionSettings = ..., samples: int, residual: ArrayLike = None
    ) -> None: ...
    def evaluate(
        self, tip_path: ArrayLike, x0: ArrayLike, u_prev: ArrayLike, increments: ArrayLike
    ) -> tuple[float, NDArray[np.float64]]:
        """
        (J, dJ/d du (N, 2)) of the increments du_0 .. du_{N-1} (N, 2) rolled out on the prediction model (no bounds), the gradient through the planner's linearization.
        """
    def solve(
        self, tip_path: ArrayLike, x0: ArrayLike, u_prev: ArrayLike, initial_inputs: ArrayLike = None
    ) -> ReferenceMotion:
        """
        The motion along tip_path (samples, 2) [m] from x0 (nx,) with the previous input u_prev (2,), started from the rigid-reference MPC's closed loop or from initial_inputs (N or N+1, 2) [N m] (a warm start).
        """
    @property
    def has_residual_model(self) -> bool: ...
    @property
    def samples(self) -> int:
        """
        rows of the tip paths (N + 1)
        """
    @property
    def settings(self) -> ReferenceMotionSettings:
        """
        a copy of the settings
        """

def rigid_inverse_kinematics(L1: float, L2: float, tip: ArrayLike, near: ArrayLike) -> NDArray[np.float64]:
    """
    Joint angles (theta1, theta2) [rad] of the rigid arm whose tip is at `tip` [m]: the elbow branch nearest to `near` [rad] (theta1 shifted by the multiple of 2 pi nearest to near[0]); a tip outside the annulus |L1 - L2| <= |p| <= L1 + L2 is mapped to the nearest reachable radius in the same direction.
    """

FEATURE_SETS: tuple = ("paper", "state")
LSTM_LIMITS: dict = {"hidden": (8, 1024), "layers": (1, 3), "window": (1, 64), "nx": (1, 64)}
