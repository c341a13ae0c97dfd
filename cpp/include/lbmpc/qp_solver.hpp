#pragma once
#include "lbmpc/eigen_abi.hpp"
#include <Eigen/Core>
#include <memory>
#include <string>

namespace lbmpc {

/// The solvers of the controller's condensed QP (MpcSettings::qp_solver).
enum class QpSolverKind {
  osqp,        ///< OSQP's ADMM (OsqpQp): tolerance eps_abs / eps_rel; KKT refactorization at every Hessian update
  active_set,  ///< Goldfarb-Idnani dual active set (ActiveSetQp): exact to rounding, for small dense QPs
};

/// "osqp" or "active_set".
const char* qp_solver_name(QpSolverKind kind);
/// The kind named `name`; std::invalid_argument naming `field`, the allowed names and `name` otherwise.
QpSolverKind parse_qp_solver(const std::string& name, const char* field);

/// Status codes of QpSolver::status(), in OSQP's numbering (status_val) for both solvers.
namespace qp_status {
constexpr int solved = 1;
constexpr int max_iterations = -2;     ///< the iteration limit was reached
constexpr int primal_infeasible = -3;  ///< no point satisfies the bounds
constexpr int rejected = -7;           ///< P not positive definite (OSQP: non-convex) or bad bounds
constexpr int unsolved = -10;          ///< no solve yet
}  // namespace qp_status

/// A dense QP  min 1/2 x'Px + q'x  s.t.  l <= A x <= u  (n variables, m rows) with a constant A, solved once or more
/// per sample. The data are updated in the order of a real-time iteration: set_hessian (the expensive part, in the
/// preparation) and set_bounds, then solve(q) once the measurement has fixed q. Nothing allocates after the
/// constructor except restart().
class QpSolver {
 public:
  virtual ~QpSolver() = default;

  virtual int n_variables() const = 0;
  virtual int n_constraints() const = 0;
  /// A workspace as after construction (the next solves repeat those of a new solver bit for bit). Allocates.
  virtual void restart() = 0;
  /// Primal (n) and dual (m) starting point of the next solve (solvers that need no start ignore it).
  virtual void warm_start(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& y) = 0;
  /// New P (n x n symmetric, upper triangle read). Returns false if the solver rejects it (the next solve fails).
  virtual bool set_hessian(const Eigen::Ref<const Eigen::MatrixXd>& P) = 0;
  /// New bounds l, u (m, l <= u, +-inf allowed). Returns false if rejected (the next solve fails).
  virtual bool set_bounds(const Eigen::Ref<const Eigen::VectorXd>& l, const Eigen::Ref<const Eigen::VectorXd>& u) = 0;
  /// Solves with the linear cost q (n) and the current P and bounds. True if solved with a finite solution.
  virtual bool solve(const Eigen::Ref<const Eigen::VectorXd>& q) = 0;
  /// The iteration limit of the next solves (>= 1; std::invalid_argument otherwise).
  virtual void set_max_iterations(int max_iter) = 0;

  virtual bool solved() const = 0;
  virtual int status() const = 0;              ///< qp_status code of the last solve
  virtual const char* status_text() const = 0;  ///< e.g. "solved", "maximum iterations reached"
  virtual int iterations() const = 0;          ///< iterations of the last solve (ADMM / active-set changes)
  virtual double objective() const = 0;        ///< 1/2 x'Px + q'x at the solution
  virtual Eigen::Map<const Eigen::VectorXd> solution() const = 0;  ///< x, n
  /// y, m: the multipliers of the rows (Px + q + A'y = 0; y_i >= 0 where row i is at its upper bound, <= 0 at its
  /// lower bound, 0 where inactive).
  virtual Eigen::Map<const Eigen::VectorXd> dual() const = 0;
};

struct OsqpSettings;
/// The solver of `kind` for the constraint matrix A (m x n); OSQP with `osqp`, the active-set solver with at most
/// `osqp.max_iter` active-set changes per solve.
std::unique_ptr<QpSolver> make_qp_solver(QpSolverKind kind, const Eigen::Ref<const Eigen::MatrixXd>& constraint_matrix,
                                         const OsqpSettings& osqp);

}  // namespace lbmpc
