#pragma once
#include "lbmpc/eigen_abi.hpp"
#include <Eigen/Core>
#include <string>
#include <vector>

#include "lbmpc/qp_solver.hpp"

namespace lbmpc {

/// Settings of the OSQP ADMM solver (OSQP 0.6 names). Tolerances are absolute/relative residual bounds.
struct OsqpSettings {
  double eps_abs = 1e-5;           ///< absolute tolerance, > 0
  double eps_rel = 1e-5;           ///< relative tolerance, >= 0
  int max_iter = 4000;             ///< ADMM iteration limit, >= 1
  bool polish = false;             ///< solution polishing (allocates inside OSQP: off in the control loop)
  bool warm_start = true;          ///< start from the given / previous primal-dual point
  double rho = 0.05;               ///< initial ADMM step, > 0 (0.05: fewest iterations on the circle at H = 20)
  int adaptive_rho_interval = 100;  ///< fixed (deterministic) interval of rho updates, >= 0 (0: no adaptation)
  int check_termination = 5;       ///< check the residuals every this many iterations, >= 1
  /// Ruiz equilibration passes, >= 0, repeated at every P update. 2: after a 0.5 rad kick of the arm no QP fails
  /// (22 of 400 samples fail without), for about 20 us more per update at H = 20 than 0 and 70 us less than 10.
  int scaling = 2;

  /// Throws std::invalid_argument naming the first bad field, its allowed range and its value.
  void validate() const;
};

/// One persistent OSQP workspace for a dense QP  min 1/2 x'Px + q'x  s.t.  l <= A x <= u  (n variables,
/// m rows) whose A is constant and whose P is dense (upper triangle stored). Set up in the constructor; the data
/// are updated in two parts so that the expensive one can run before q is known: set_hessian (re-equilibration and
/// KKT refactorization) and set_bounds, then solve(q) (only the linear cost changes: ADMM iterations on the existing
/// factorization). Nothing allocates after the constructor except restart().
class OsqpQp final : public QpSolver {
 public:
  /// constraint_matrix: A, m x n (its nonzero pattern and values are kept).
  OsqpQp(const Eigen::Ref<const Eigen::MatrixXd>& constraint_matrix, const OsqpSettings& settings);
  ~OsqpQp() override;
  OsqpQp(const OsqpQp&) = delete;
  OsqpQp& operator=(const OsqpQp&) = delete;
  OsqpQp(OsqpQp&& other) noexcept;
  OsqpQp& operator=(OsqpQp&& other) noexcept;

  int n_variables() const override { return n_; }
  int n_constraints() const override { return m_; }

  /// A new workspace as after construction: rho (which adaptive rho changes during long solves, for the next solves
  /// too), the iteration limit, the stored data and their scaling start over, so the next solves repeat those of a
  /// new OsqpQp bit for bit. Allocates (a new run, not the loop).
  void restart() override;
  /// Primal (n) and dual (m) starting point for the next solve (used when settings.warm_start); applied by solve(),
  /// after the data updates (OSQP rescales its iterates when P changes).
  void warm_start(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& y) override;
  /// New P (n x n symmetric, upper triangle read), with A's values given again (so that repeated re-equilibration
  /// cannot drift them): re-equilibration (settings.scaling) and KKT refactorization. Returns false if OSQP rejects
  /// it (the next solve() then fails).
  bool set_hessian(const Eigen::Ref<const Eigen::MatrixXd>& P) override;
  /// New bounds l, u (m, l <= u). Returns false if OSQP rejects them (the next solve() then fails).
  bool set_bounds(const Eigen::Ref<const Eigen::VectorXd>& l, const Eigen::Ref<const Eigen::VectorXd>& u) override;
  /// Updates q (n) and solves with the current P, bounds and warm start. Returns true if OSQP reports "solved" and
  /// the solution is finite.
  bool solve(const Eigen::Ref<const Eigen::VectorXd>& q) override;
  /// set_hessian, set_bounds and solve(q) in one call.
  bool solve(const Eigen::Ref<const Eigen::MatrixXd>& P, const Eigen::Ref<const Eigen::VectorXd>& q,
             const Eigen::Ref<const Eigen::VectorXd>& l, const Eigen::Ref<const Eigen::VectorXd>& u);
  /// The ADMM iteration limit of the next solves (>= 1; std::invalid_argument otherwise).
  void set_max_iterations(int max_iter) override;

  bool solved() const override { return solved_; }
  int status() const override;              ///< OSQP status_val (1 solved, -2 max iterations, ...)
  const char* status_text() const override;  ///< OSQP status string, e.g. "solved", "maximum iterations reached"
  int iterations() const override;          ///< ADMM iterations of the last solve
  double objective() const override;        ///< 1/2 x'Px + q'x at the solution
  Eigen::Map<const Eigen::VectorXd> solution() const override;  ///< x, n
  Eigen::Map<const Eigen::VectorXd> dual() const override;      ///< y, m

 private:
  void setup();  ///< a workspace from the stored structure (P = I, q = 0, no bounds)
  void release();
  int n_ = 0, m_ = 0;
  OsqpSettings settings_;
  struct Workspace;  // holds the OSQP C workspace (osqp.h)
  Workspace* work_ = nullptr;
  bool solved_ = false;
  bool hessian_rejected_ = false, bounds_rejected_ = false;
  int update_error_ = 0;  // of the last solve: 1 data rejected (P, bounds or q)
  // Compressed-column storage of P's dense upper triangle and of A (OSQP copies them at setup).
  std::vector<double> P_values_, A_values_;
  std::vector<long long> P_row_index_, P_column_start_, A_row_index_, A_column_start_;
  Eigen::VectorXd warm_x_, warm_y_;
  bool has_warm_start_ = false;
};

}  // namespace lbmpc
