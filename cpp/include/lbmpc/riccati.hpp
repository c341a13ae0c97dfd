#pragma once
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
  /// The Riccati recursion P <- Q + A'PA - A'PB (R + B'PB)^-1 B'PA started from the current solution() (the last
  /// solve's or refine's, e.g. the previous sample's cost-to-go of a nearby linearization), at most `max_steps`
  /// steps, stopping once the relative max-abs change of a step is <= tolerance. Returns true if it stopped so;
  /// otherwise solution() is the cost-to-go of max_steps more stages ahead of the previous one (still symmetric PSD,
  /// not the stationary solution). Same arguments as solve(); requires a previous solve().
  bool refine(const Eigen::Ref<const Eigen::MatrixXd>& A, const Eigen::Ref<const Eigen::MatrixXd>& B,
              const Eigen::Ref<const Eigen::MatrixXd>& Q, const Eigen::Ref<const Eigen::MatrixXd>& R, int max_steps);
  const Eigen::MatrixXd& solution() const { return H_; }
  int iterations() const { return iterations_; }  ///< doubling iterations of solve() or recursion steps of refine()

 private:
  int nx_, nu_, max_iterations_;
  double tolerance_;
  int iterations_ = 0;
  Eigen::MatrixXd A_, G_, H_, A_next_, G_next_, H_next_, W_, W_inv_A_, W_inv_G_, product_;
  Eigen::MatrixXd R_inv_Bt_;
  Eigen::MatrixXd PB_, gain_rows_, scaled_gain_rows_, S_;  // refine: P B (nx x nu), B'PA and S^-1 B'PA (nu x nx), S
  Eigen::PartialPivLU<Eigen::MatrixXd> lu_;
  Eigen::LLT<Eigen::MatrixXd> r_factor_;
};

}  // namespace lbmpc
