#pragma once
#include "lbmpc/eigen_abi.hpp"
#include <Eigen/Core>
#include <string>
#include <vector>

#include "lbmpc/cache_warmer.hpp"

namespace lbmpc {

/// Settings of the OSQP ADMM solver (OSQP 0.6 names). Tolerances are absolute/relative residual bounds.
struct OsqpSettings {
  double eps_abs = 1e-5;           ///< absolute tolerance, > 0
  double eps_rel = 1e-5;           ///< relative tolerance, >= 0
  int max_iter = 4000;             ///< ADMM iteration limit, >= 1
  bool polish = false;             ///< solution polishing (allocates inside OSQP: off in the control loop)
  bool warm_start = true;          ///< start from the given / previous primal-dual point
  double rho = 0.1;                ///< initial ADMM step, > 0
  int adaptive_rho_interval = 100;  ///< fixed (deterministic) interval of rho updates, >= 0 (0: no adaptation)
  int check_termination = 5;       ///< check the residuals every this many iterations, >= 1

  /// Throws std::invalid_argument naming the first bad field, its allowed range and its value.
  void validate() const;
};

/// One persistent OSQP workspace for a dense QP  min 1/2 x'Px + q'x  s.t.  l <= A x <= u  (n variables,
/// m rows) whose A is constant and whose P is dense (upper triangle stored). Set up once in the constructor;
/// solve() updates the values of P, q, l, u, (optionally) warm starts and solves without allocating.
class OsqpQp {
 public:
  /// constraint_matrix: A, m x n (its nonzero pattern is kept, values constant).
  OsqpQp(const Eigen::Ref<const Eigen::MatrixXd>& constraint_matrix, const OsqpSettings& settings);
  ~OsqpQp();
  OsqpQp(const OsqpQp&) = delete;
  OsqpQp& operator=(const OsqpQp&) = delete;
  OsqpQp(OsqpQp&& other) noexcept;
  OsqpQp& operator=(OsqpQp&& other) noexcept;

  int n_variables() const { return n_; }
  int n_constraints() const { return m_; }

  /// Primal (n) and dual (m) starting point for the next solve (used when settings.warm_start); applied after
  /// the data update of solve(), since OSQP rescales its iterates when P changes.
  void warm_start(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& y);
  /// Updates P (n x n symmetric, upper triangle read), q (n), l, u (m, l <= u) and solves.
  /// Returns true if OSQP reports "solved" and the solution is finite.
  bool solve(const Eigen::Ref<const Eigen::MatrixXd>& P, const Eigen::Ref<const Eigen::VectorXd>& q,
             const Eigen::Ref<const Eigen::VectorXd>& l, const Eigen::Ref<const Eigen::VectorXd>& u);

  /// Registers the OSQP workspace's arrays (problem data, iterates, scaling, KKT factorization) with `warmer`.
  void add_memory_to(CacheWarmer& warmer) const;

  bool solved() const { return solved_; }
  int status() const;              ///< OSQP status_val (1 solved, -2 max iterations, ...)
  const char* status_text() const;  ///< OSQP status string, e.g. "solved", "maximum iterations reached"
  int iterations() const;          ///< ADMM iterations of the last solve
  double objective() const;        ///< 1/2 x'Px + q'x at the solution
  Eigen::Map<const Eigen::VectorXd> solution() const;  ///< x, n
  Eigen::Map<const Eigen::VectorXd> dual() const;      ///< y, m

 private:
  void release();
  int n_ = 0, m_ = 0;
  struct Workspace;  // holds the OSQP C workspace (osqp.h)
  Workspace* work_ = nullptr;
  bool solved_ = false;
  int update_error_ = 0;
  std::vector<double> P_values_;  // CSC values of the upper triangle, column by column
  Eigen::VectorXd warm_x_, warm_y_;
  bool has_warm_start_ = false;
};

}  // namespace lbmpc
