#pragma once
#include "lbmpc/eigen_abi.hpp"
#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <vector>

#include "lbmpc/qp_solver.hpp"

namespace lbmpc {

/// Goldfarb-Idnani dual active-set method (D. Goldfarb, A. Idnani, Math. Programming 27:1-33, 1983) for a small
/// dense strictly convex QP  min 1/2 x'Px + q'x  s.t.  l <= A x <= u  (P positive definite, A constant).
/// set_hessian factorizes P = L L' and forms J = L^-T (the preparation phase). solve(q) starts from the
/// unconstrained minimum -P^-1 q and adds the most violated bound at a time, dropping bounds whose multipliers would
/// turn negative; J and the triangle R of the active normals are updated by Givens rotations, O(n^2) per change, so
/// a solve with no active bound costs two triangular products. The result is exact to rounding: the bounds hold to
/// feasibility_tolerance and the KKT conditions to rounding (no iteration tolerance as in ADMM). Rows with both
/// bounds are two one-sided constraints, of which at most one is active. Nothing allocates after the constructor.
class ActiveSetQp final : public QpSolver {
 public:
  /// A violated bound is one exceeded by more than this (absolute, in the units of A x).
  static constexpr double feasibility_tolerance = 1e-9;

  /// constraint_matrix: A, m x n (n, m >= 1); max_iter: active-set changes per solve, >= 1.
  ActiveSetQp(const Eigen::Ref<const Eigen::MatrixXd>& constraint_matrix, int max_iter);

  int n_variables() const override { return n_; }
  int n_constraints() const override { return m_; }
  void restart() override;
  /// Ignored: every solve starts from the unconstrained minimum.
  void warm_start(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& y) override;
  /// Cholesky factorization of P and J = L^-T; false if P is not positive definite or not finite.
  bool set_hessian(const Eigen::Ref<const Eigen::MatrixXd>& P) override;
  /// false if a bound is NaN, l > u, or l = +inf or u = -inf.
  bool set_bounds(const Eigen::Ref<const Eigen::VectorXd>& l, const Eigen::Ref<const Eigen::VectorXd>& u) override;
  bool solve(const Eigen::Ref<const Eigen::VectorXd>& q) override;
  void set_max_iterations(int max_iter) override;

  bool solved() const override { return status_ == qp_status::solved; }
  int status() const override { return status_; }
  const char* status_text() const override;
  int iterations() const override { return iterations_; }  ///< active-set changes (additions and drops)
  double objective() const override { return objective_; }
  Eigen::Map<const Eigen::VectorXd> solution() const override { return {x_.data(), n_}; }
  Eigen::Map<const Eigen::VectorXd> dual() const override { return {y_.data(), m_}; }
  int n_active() const { return n_active_; }  ///< bounds active at the last solution

 private:
  /// Constraint c = 2 i + side of row i: side 0 is a_i'x >= l_i (normal a_i), side 1 is -a_i'x >= -u_i.
  double slack(int c) const;            ///< normal'x - b at x_ (Ax_ current)
  void load_normal(int c);              ///< normal_ = the normal of c
  void add_constraint(int c, double multiplier);  ///< with d_ = J_' normal_ of c
  void drop_constraint(int k);          ///< the k-th active constraint
  void finish(int status);

  int n_, m_, max_iter_;
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> A_;  // m x n
  Eigen::VectorXd lower_, upper_;       // m
  Eigen::MatrixXd P_;                   // n x n, both triangles
  Eigen::LLT<Eigen::MatrixXd> llt_;
  Eigen::MatrixXd J0_;                  // L^-T, n x n upper triangular (from set_hessian)
  Eigen::MatrixXd J_;                   // J0 Q: the first n_active_ columns span the active normals' image
  Eigen::MatrixXd R_;                   // n x n, the leading n_active_ x n_active_ upper triangle: J_1' N
  Eigen::VectorXd x_, Ax_, y_, normal_, d_, z_, r_, multipliers_, scratch_;
  std::vector<int> active_;             // n: the active constraints, in the column order of R_
  std::vector<char> is_active_;         // 2 m
  int n_active_ = 0;
  bool hessian_ok_ = false, bounds_ok_ = false;
  int status_ = qp_status::unsolved;
  int iterations_ = 0;
  double objective_ = 0.0;
};

}  // namespace lbmpc
