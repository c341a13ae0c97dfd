#pragma once
#include "lbmpc/eigen_abi.hpp"
#include <Eigen/Core>
#include <memory>

namespace lbmpc {

/// Discrete algebraic Riccati equation P = Q + A'PA - A'PB (R + B'PB)^-1 B'PA, solved by the structure-preserving
/// doubling algorithm (quadratic convergence; about 15-30 iterations for this arm). Sized once for nx states and
/// nu inputs; solve() does not allocate. The arm's sizes (nu = 2, nx = 6, 8, 10, 12) run on fixed-size matrices
/// (about 5x faster than runtime-sized ones at nx = 8), any other size on runtime-sized ones.
/// Requires (A, B) stabilizable and (A, Q) detectable.
class RiccatiSolver {
 public:
  RiccatiSolver(int nx, int nu, int max_iterations = 80, double tolerance = 1e-11);
  ~RiccatiSolver();
  RiccatiSolver(RiccatiSolver&&) noexcept;
  RiccatiSolver& operator=(RiccatiSolver&&) noexcept;

  /// A: nx x nx, B: nx x nu, Q: nx x nx symmetric PSD, R: nu x nu symmetric PD. Returns true on convergence
  /// (relative max-abs change <= tolerance); solution() is the stabilizing P (nx x nx, symmetric).
  bool solve(const Eigen::Ref<const Eigen::MatrixXd>& A, const Eigen::Ref<const Eigen::MatrixXd>& B,
             const Eigen::Ref<const Eigen::MatrixXd>& Q, const Eigen::Ref<const Eigen::MatrixXd>& R);
  const Eigen::MatrixXd& solution() const { return solution_; }
  int iterations() const { return iterations_; }  ///< doubling iterations of the last solve
  /// Whether this solver runs on fixed-size matrices (the arm's sizes).
  bool fixed_size() const;

  class Doubling;  ///< the algorithm for one pair of (compile-time or runtime) sizes

 private:
  int max_iterations_;
  double tolerance_;
  int iterations_ = 0;
  Eigen::MatrixXd solution_;
  std::unique_ptr<Doubling> doubling_;
};

}  // namespace lbmpc
