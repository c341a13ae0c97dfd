"""The paper's baseline "decoupled feedback control": nominal feedforward along the reference plus an LQR.

Feedforward: the rigid inverse kinematics of the tip reference (``lbmpc.kinematics``, the controller's, chained
along the path from the zero state) gives joint angles, rates and accelerations; the nominal model's joint rows with
the modes at rest give the torque tau_ff = M_jj(q_ref) qdd_ref + h_j(q_ref, qd_ref).
Feedback: an LQR on the nominal discrete model linearized about (x_ref_k, tau_ff_k), recomputed every
``schedule_every`` samples (gain scheduling along the path). It is posed in increments, like the MPC: state
z = [x - x_ref; u_prev - tau_ff], input du, so its weights see the slew of the torque; the state weight penalizes
the linearized tip error C (x - x_ref) (C the tip Jacobian, modal columns included), the joint angles lightly (for
detectability) and the velocities. The result is saturated to the same u and du bounds as the MPC:
u = clip(u_prev + clip(du, -du_max, du_max), -u_max, u_max), which satisfies both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lbmpc._core import FlexibleArm
from lbmpc.kinematics import joint_trajectory
from lbmpc.lqr import lqr_gain

__all__ = ["FeedbackController", "FeedbackSettings", "rigid_feedforward", "saturate"]


@dataclass
class FeedbackSettings:
    """LQR weights and bounds: tip error [1/m^2], joint angles [1/rad^2], all velocities, torque offset from the
    feedforward [1/(N m)^2] and torque increment [1/(N m)^2]. Defaults tuned on the nominal plant, default circle."""

    dt: float = 0.01
    u_max: float = 20.0
    du_max: float = 1.0
    q_tip: float = 1e4
    q_angle: float = 1.0
    q_rate: float = 10.0
    r_torque: float = 1e-2
    r_increment: float = 1e-2
    schedule_every: int = 20

    def validate(self) -> None:
        for name in ("dt", "u_max", "du_max", "r_increment"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0.0:
                raise ValueError(f"{name}: expected a finite value > 0, got {value!r}")
        for name in ("q_tip", "q_angle", "q_rate", "r_torque"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0.0:
                raise ValueError(f"{name}: expected a finite value >= 0, got {value!r}")
        if self.schedule_every < 1:
            raise ValueError(f"schedule_every: expected an integer >= 1, got {self.schedule_every!r}")


def saturate(u_desired: np.ndarray, u_prev: np.ndarray, u_max: float, du_max: float) -> np.ndarray:
    """The input closest to ``u_desired`` per joint with |u| <= u_max and |u - u_prev| <= du_max (|u_prev| <= u_max)."""
    step = np.clip(np.asarray(u_desired, dtype=float) - u_prev, -du_max, du_max)
    return np.clip(u_prev + step, -u_max, u_max)


def rigid_feedforward(
    arm: FlexibleArm, tip_reference: np.ndarray, dt: float, start: np.ndarray = (0.0, 0.0)
) -> tuple[np.ndarray, np.ndarray]:
    """Reference states (n, nx) (modes at rest) and feedforward torques (n, 2) along a sampled tip path; the
    joint angles are ``lbmpc.kinematics.joint_angles`` from the joint angles ``start`` [rad]."""
    p = arm.params
    theta, theta_dot, theta_ddot = joint_trajectory(tip_reference, dt, p.L1, p.L2, start)
    n, nq = theta.shape[0], arm.nq
    states = np.zeros((n, arm.nx))
    states[:, :2] = theta
    states[:, nq : nq + 2] = theta_dot
    torques = np.empty((n, 2))
    for k in range(n):
        q, qd = states[k, :nq], states[k, nq:]
        qdd = np.zeros(nq)
        qdd[:2] = theta_ddot[k]
        torques[k] = (arm.mass_matrix(q) @ qdd + arm.bias(q, qd))[:2]
    return states, torques


class FeedbackController:
    """Feedforward + gain-scheduled LQR, saturated to the u and du bounds. ``step(x, k)`` returns u_k.

    The feedforward and reference states are the rigid ones (``rigid_feedforward``, the paper's decoupled design),
    or, given ``feasible`` (an ``lbmpc.feasible_reference.FeasibleReference`` of the same path), its inputs and
    states (modes included)."""

    def __init__(
        self,
        nominal: FlexibleArm,
        tip_reference: np.ndarray,
        settings: FeedbackSettings | None = None,
        feasible=None,
    ):
        self.arm = nominal
        self.settings = settings or FeedbackSettings()
        self.settings.validate()
        s = self.settings
        if feasible is None:
            self.reference_states, self.feedforward = rigid_feedforward(nominal, tip_reference, s.dt)
        else:
            if len(feasible.states) != len(tip_reference):
                raise ValueError(
                    f"feasible: expected {len(tip_reference)} samples (the tip reference), got {len(feasible.states)}"
                )
            self.reference_states, self.feedforward = feasible.states, feasible.inputs
        self._gain = np.zeros((2, nominal.nx + 2))
        self.reset(np.zeros(2))

    def reset(self, u_prev: np.ndarray) -> None:
        u_prev = np.asarray(u_prev, dtype=float)
        if u_prev.shape != (2,) or np.any(np.abs(u_prev) > self.settings.u_max):
            raise ValueError(f"u_prev: expected shape (2,) within +-{self.settings.u_max}, got {u_prev!r}")
        self._u_prev = u_prev.copy()

    def gain_at(self, k: int) -> np.ndarray:
        """Increment-form LQR gain (2, nx + 2) about the reference state and feedforward torque of sample k:
        du = -K [x - x_ref; u_prev - tau_ff]."""
        s, nx, nq = self.settings, self.arm.nx, self.arm.nq
        A, B = self.arm.linearize(self.reference_states[k], self.feedforward[k], s.dt)
        C = self.arm.tip_jacobian(self.reference_states[k])
        A_aug = np.block([[A, B], [np.zeros((2, nx)), np.eye(2)]])
        B_aug = np.vstack([B, np.eye(2)])
        Q = np.zeros((nx + 2, nx + 2))
        Q[:nx, :nx] = s.q_tip * C.T @ C
        Q[:2, :2] += s.q_angle * np.eye(2)
        Q[nq:nx, nq:nx] += s.q_rate * np.eye(nq)
        Q[nx:, nx:] = s.r_torque * np.eye(2)
        gain, _ = lqr_gain(A_aug, B_aug, Q, s.r_increment * np.eye(2))
        return gain

    def step(self, x: np.ndarray, k: int) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape != (self.arm.nx,) or not np.all(np.isfinite(x)):
            raise ValueError(f"x: expected a finite array of shape ({self.arm.nx},), got {x.shape}")
        k = min(max(int(k), 0), len(self.feedforward) - 1)
        if k % self.settings.schedule_every == 0 or not np.any(self._gain):
            self._gain = self.gain_at(k)
        deviation = np.concatenate([x - self.reference_states[k], self._u_prev - self.feedforward[k]])
        u_desired = self._u_prev - self._gain @ deviation
        self._u_prev = saturate(u_desired, self._u_prev, self.settings.u_max, self.settings.du_max)
        return self._u_prev.copy()
