#pragma once
#include <cstdint>
#include <string>

namespace lbmpc {

/// Physical parameters of the planar rigid-flexible two-link arm, SI units. Defaults: the paper's nominal values.
struct ArmParams {
  double L1 = 0.3;              ///< length of rigid link 1 [m]
  double m_L1 = 26.07;          ///< mass of link 1 [kg]; enters the inertia only through J_L1, gravity with c_L1
  double J_L1 = 20.86;          ///< inertia of link 1 about joint 1 [kg m^2]
  double I_h = 30.0;            ///< hub inertia of link 2 about joint 2 [kg m^2]
  double rhoA = 54.98;          ///< mass per unit length of the flexible link [kg/m]
  double EI = 16.485;           ///< flexural rigidity of the flexible link [N m^2]
  double M_j = 5.0;             ///< point mass of joint 2 (elbow), at the end of link 1 [kg]
  double I_j = 15.0;            ///< rotor inertia of joint 2, turning with link 2 [kg m^2]
  double L2 = 1.7;              ///< length of the flexible link [m]
  double m_L2 = 10.0;           ///< payload point mass at the tip of link 2 [kg]
  int n_modes = 2;              ///< assumed modes of the flexible link, 1..4
  double damping_ratio = 0.01;  ///< modal damping ratio of every clamped-tip-mass mode [-], >= 0

  // Unmodeled-by-default effects; the defaults mean "no effect". Joint friction of joint j at the joint rate
  // w = qdot_j (theta2 is relative): tau_f(w) = viscous_j w + (coulomb_j + stribeck_j exp(-(w / v_s)^2)) tanh(w / eps),
  // entering as M qdd + h + K q + D qd = B (u - tau_f) - dV/dq.
  double viscous_1 = 0.0;            ///< viscous friction coefficient of joint 1 [N m s/rad], >= 0
  double viscous_2 = 0.0;            ///< viscous friction coefficient of joint 2 [N m s/rad], >= 0
  double coulomb_1 = 0.0;            ///< Coulomb friction torque of joint 1 [N m], >= 0
  double coulomb_2 = 0.0;            ///< Coulomb friction torque of joint 2 [N m], >= 0
  double stribeck_1 = 0.0;           ///< breakaway friction of joint 1 in excess of Coulomb at zero speed [N m], >= 0
  double stribeck_2 = 0.0;           ///< breakaway friction of joint 2 in excess of Coulomb at zero speed [N m], >= 0
  double stribeck_velocity = 0.05;   ///< Stribeck velocity v_s [rad/s], > 0
  double friction_smoothing = 0.01;  ///< width eps of the smooth sign tanh(w / eps) [rad/s], > 0
  /// Gravity's component in the arm's plane in the base frame (x along link 1 at theta1 = 0) [m/s^2]; potential
  /// V(q) = -(g . first moment of all masses). A base tilted by alpha from horizontal gives |g| = 9.81 sin(alpha).
  double gravity_x = 0.0;
  double gravity_y = 0.0;            ///< see gravity_x [m/s^2]
  double c_L1 = 0.15;                ///< distance of link 1's centre of mass from joint 1 [m], >= 0 (gravity only)

  // Actuator dynamics, which give FlexibleArm hidden states (see FlexibleArm): the command u_k is applied
  // input_delay samples late, then passes a first-order torque lag tau' = (u_applied - tau) / T_j per joint.
  double actuator_lag_1 = 0.0;  ///< time constant T_1 of joint 1's torque lag [s], >= 0; 0 = none
  double actuator_lag_2 = 0.0;  ///< time constant T_2 of joint 2's torque lag [s], >= 0; 0 = none
  int input_delay = 0;          ///< delay of the command [whole samples], 0..kMaxInputDelay
  static constexpr int kMaxInputDelay = 8;

  /// Any joint friction coefficient nonzero.
  bool has_friction() const;
  /// Any gravity component nonzero.
  bool has_gravity() const;
  /// Any actuator lag time constant nonzero.
  bool has_actuator_lag() const;
  /// The actuator states these parameters add to FlexibleArm's state: 2 lag torques (with a lag) and 2 commands
  /// per sample of input delay.
  int n_actuator_states() const;

  /// Throws std::invalid_argument naming the first bad parameter, its allowed range and its value.
  void validate() const;
  /// Copy with every inertial and stiffness parameter (m_L1, J_L1, I_h, rhoA, EI, M_j, I_j, m_L2) scaled by
  /// (1 + level * s_i), s_i in {-1, +1} drawn from `seed` (std::mt19937_64). Lengths are not perturbed.
  /// level in [0, 1). The friction, gravity, c_L1 and actuator fields are copied unchanged.
  ArmParams perturbed(double level, std::uint64_t seed) const;
  /// 16 hex digits (FNV-1a 64 over the parameter values and n_modes) identifying these parameters. The friction,
  /// gravity and c_L1 fields, and the actuator fields, are hashed (as two groups) only when one of the group
  /// differs from its default, so that parameters without these effects keep the fingerprint they had before the
  /// fields existed.
  std::string fingerprint() const;
};

}  // namespace lbmpc
