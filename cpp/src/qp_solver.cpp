#include "lbmpc/qp_solver.hpp"

#include <stdexcept>

#include "lbmpc/active_set_qp.hpp"
#include "lbmpc/osqp_qp.hpp"

namespace lbmpc {

const char* qp_solver_name(QpSolverKind kind) {
  switch (kind) {
    case QpSolverKind::osqp:
      return "osqp";
    case QpSolverKind::active_set:
      return "active_set";
  }
  return "unknown";
}

QpSolverKind parse_qp_solver(const std::string& name, const char* field) {
  for (const QpSolverKind kind : {QpSolverKind::osqp, QpSolverKind::active_set}) {
    if (name == qp_solver_name(kind)) return kind;
  }
  throw std::invalid_argument(std::string(field) + ": expected \"osqp\" or \"active_set\", got \"" + name + "\"");
}

std::unique_ptr<QpSolver> make_qp_solver(QpSolverKind kind, const Eigen::Ref<const Eigen::MatrixXd>& constraint_matrix,
                                         const OsqpSettings& osqp) {
  if (kind == QpSolverKind::active_set) return std::make_unique<ActiveSetQp>(constraint_matrix, osqp.max_iter);
  return std::make_unique<OsqpQp>(constraint_matrix, osqp);
}

}  // namespace lbmpc
