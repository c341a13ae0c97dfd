#pragma once
#include "lbmpc/eigen_abi.hpp"
#include <Eigen/Core>

namespace lbmpc {

/// Left side of the Euler-Bernoulli frequency equation of a clamped-free beam with a tip point mass (no rotary
/// inertia), divided by cosh(beta): sech(beta) + cos(beta) + r beta (cos(beta) tanh(beta) - sin(beta)).
/// beta = wave number times length [-], r = tip mass / beam mass [-]. Zero at the eigenvalues.
double tip_mass_frequency_function(double beta, double mass_ratio);

/// The first n roots beta_1 < ... < beta_n > 0 of the frequency equation above, to machine precision.
Eigen::VectorXd tip_mass_frequency_roots(double mass_ratio, int n);

/// Clamped-free beam modes with a tip mass, the exact eigenfunctions of the beam equation:
/// phi_i(s) = c_i [cosh(b_i s) - cos(b_i s) - sigma_i (sinh(b_i s) - sin(b_i s))], b_i = beta_i / L,
/// sigma_i from phi_i''(L) = 0, and c_i so that phi_i(L) = 1 (the modal coordinate is the tip deflection).
class CantileverModes {
 public:
  /// length [m] > 0, mass_ratio = tip mass / (rhoA length) >= 0, n_modes >= 1.
  CantileverModes(double length, double mass_ratio, int n_modes);

  int size() const { return static_cast<int>(beta_.size()); }
  double length() const { return length_; }
  /// Dimensionless roots beta_i = b_i L, n_modes.
  const Eigen::VectorXd& beta() const { return beta_; }
  /// phi_i(s) [-], s in [0, L].
  double shape(int i, double s) const;
  /// phi_i''(s) [1/m^2].
  double curvature(int i, double s) const;

 private:
  double length_;
  Eigen::VectorXd beta_;
  Eigen::VectorXd sigma_;
  Eigen::VectorXd one_minus_sigma_;  // kept separately: sigma -> 1 for large beta, cosh - sigma sinh cancels
  Eigen::VectorXd scale_;
};

/// Integrals of the flexible link over its mass distribution mu = rhoA ds on [0, L] plus the tip mass at L.
struct BeamModalIntegrals {
  double mass = 0.0;             ///< m_b = rhoA L + m_tip [kg]
  double first_moment = 0.0;     ///< S1 = int mu s [kg m]
  double second_moment = 0.0;    ///< I2 = int mu s^2 [kg m^2]
  Eigen::VectorXd mass_shape;    ///< a_i = int mu phi_i [kg], n_modes
  Eigen::VectorXd moment_shape;  ///< b_i = int mu s phi_i [kg m], n_modes
  Eigen::MatrixXd modal_mass;    ///< Mphi_ij = int mu phi_i phi_j [kg], n_modes x n_modes
  Eigen::MatrixXd modal_stiffness;  ///< K_ij = EI int phi_i'' phi_j'' ds [N/m], n_modes x n_modes
};

/// The integrals above by composite Gauss-Legendre quadrature (accurate to ~1e-13 relative for 4 modes).
BeamModalIntegrals beam_modal_integrals(const CantileverModes& modes, double rhoA, double EI, double tip_mass);

}  // namespace lbmpc
