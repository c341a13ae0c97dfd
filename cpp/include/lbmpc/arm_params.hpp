#pragma once
#include <cstdint>
#include <string>

namespace lbmpc {

/// Physical parameters of the planar rigid-flexible two-link arm, SI units. Defaults: the paper's nominal values.
struct ArmParams {
  double L1 = 0.3;              ///< length of rigid link 1 [m]
  double m_L1 = 26.07;          ///< mass of link 1 [kg]; enters only through J_L1 (link 1 turns about a fixed axis)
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

  /// Throws std::invalid_argument naming the first bad parameter, its allowed range and its value.
  void validate() const;
  /// Copy with every inertial and stiffness parameter (m_L1, J_L1, I_h, rhoA, EI, M_j, I_j, m_L2) scaled by
  /// (1 + level * s_i), s_i in {-1, +1} drawn from `seed` (std::mt19937_64). Lengths are not perturbed.
  /// level in [0, 1).
  ArmParams perturbed(double level, std::uint64_t seed) const;
  /// 16 hex digits (FNV-1a 64 over the parameter values and n_modes) identifying these parameters.
  std::string fingerprint() const;
};

}  // namespace lbmpc
