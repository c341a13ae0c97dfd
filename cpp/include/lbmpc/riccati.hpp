#pragma once
#include "lbmpc/eigen_abi.hpp"
#include <Eigen/Core>
#include <Eigen/Cholesky>
#include <Eigen/LU>

namespace lbmpc {

/// Discrete algebraic Riccati equation P = Q + A'PA - A'PB (R + B'PB)^-1 B'PA, solved by the structure-preserving
/// doubling algorithm (quadratic convergence; about 15-30 iterations for this arm). Sized once for nx states and
/// nu inputs; solve() does not allocate. Requires (A, B) stabilizable and (A, Q) detectable.
class RiccatiSolver {
 public:
  RiccatiSolver(int nx, int nu, int max_iterations = 80, double tolerance = 1e-11);

  /// A: nx x nx, B: nx x nu, Q: nx x nx symmetric PSD, R: nu x nu symmetric PD. Returns true on convergence
  /// (relative max-abs change <= tolerance); solution() is the stabilizing P (nx x nx, symmetric).
  bool solve(const Eigen::Ref<const Eigen::MatrixXd>& A, const Eigen::Ref<const Eigen::MatrixXd>& B,
             const Eigen::Ref<const Eigen::MatrixXd>& Q, const Eigen::Ref<const Eigen::MatrixXd>& R);
  const Eigen::MatrixXd& solution() const { return H_; }
  int iterations() const { return iterations_; }

 private:
  int nx_, nu_, max_iterations_;
  double tolerance_;
  int iterations_ = 0;
  Eigen::MatrixXd A_, G_, H_, A_next_, G_next_, H_next_, W_, W_inv_A_, W_inv_G_, product_;
  Eigen::MatrixXd R_inv_Bt_;
  Eigen::PartialPivLU<Eigen::MatrixXd> lu_;
  Eigen::LLT<Eigen::MatrixXd> r_factor_;
};

}  // namespace lbmpc
