#include "lbmpc/active_set_qp.hpp"

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace lbmpc {

namespace {
constexpr double kInfinity = std::numeric_limits<double>::infinity();

/// Rotates columns (i, j) of M by the Givens rotation (c, s): M_i <- c M_i + s M_j, M_j <- -s M_i + c M_j.
template <class Matrix>
void rotate_columns(Matrix& M, int i, int j, double c, double s) {
  for (int r = 0; r < M.rows(); ++r) {
    const double a = M(r, i), b = M(r, j);
    M(r, i) = c * a + s * b;
    M(r, j) = c * b - s * a;
  }
}
}  // namespace

ActiveSetQp::ActiveSetQp(const Eigen::Ref<const Eigen::MatrixXd>& constraint_matrix, int max_iter)
    : n_(static_cast<int>(constraint_matrix.cols())), m_(static_cast<int>(constraint_matrix.rows())),
      max_iter_(max_iter), A_(constraint_matrix), llt_(n_) {
  if (n_ < 1 || m_ < 1) throw std::invalid_argument("ActiveSetQp: constraint_matrix must have at least one row and column");
  if (!A_.allFinite()) throw std::invalid_argument("ActiveSetQp: constraint_matrix must be finite");
  set_max_iterations(max_iter);
  lower_ = Eigen::VectorXd::Constant(m_, -kInfinity);
  upper_ = Eigen::VectorXd::Constant(m_, kInfinity);
  P_ = Eigen::MatrixXd::Identity(n_, n_);
  J0_ = J_ = R_ = Eigen::MatrixXd::Zero(n_, n_);
  x_ = normal_ = d_ = z_ = r_ = multipliers_ = scratch_ = Eigen::VectorXd::Zero(n_);
  Ax_ = y_ = Eigen::VectorXd::Zero(m_);
  active_.assign(static_cast<std::size_t>(n_), -1);
  is_active_.assign(static_cast<std::size_t>(2 * m_), 0);
  restart();
}

void ActiveSetQp::restart() {
  hessian_ok_ = bounds_ok_ = false;
  status_ = qp_status::unsolved;
  iterations_ = n_active_ = 0;
  objective_ = 0.0;
  x_.setZero();
  y_.setZero();
}

void ActiveSetQp::warm_start(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& y) {
  if (x.size() != n_ || y.size() != m_) {
    throw std::invalid_argument("ActiveSetQp.warm_start: expected x of size " + std::to_string(n_) +
                                " and y of size " + std::to_string(m_) + ", got " + std::to_string(x.size()) +
                                " and " + std::to_string(y.size()));
  }
}

void ActiveSetQp::set_max_iterations(int max_iter) {
  if (max_iter < 1) {
    throw std::invalid_argument("ActiveSetQp: max_iter: expected >= 1, got " + std::to_string(max_iter));
  }
  max_iter_ = max_iter;
}

bool ActiveSetQp::set_hessian(const Eigen::Ref<const Eigen::MatrixXd>& P) {
  if (P.rows() != n_ || P.cols() != n_) {
    throw std::invalid_argument("ActiveSetQp.set_hessian: P must be " + std::to_string(n_) + " x " +
                                std::to_string(n_) + ", got " + std::to_string(P.rows()) + " x " +
                                std::to_string(P.cols()));
  }
  for (int j = 0; j < n_; ++j) {
    for (int i = 0; i <= j; ++i) P_(i, j) = P_(j, i) = P(i, j);
  }
  hessian_ok_ = false;
  if (!P_.allFinite()) return false;
  llt_.compute(P_);
  if (llt_.info() != Eigen::Success) return false;
  // J0 = L^-T = U^-1 with U = L': J0 J0' = P^-1.
  J0_.setIdentity();
  llt_.matrixU().solveInPlace(J0_);
  hessian_ok_ = J0_.allFinite();
  return hessian_ok_;
}

bool ActiveSetQp::set_bounds(const Eigen::Ref<const Eigen::VectorXd>& l, const Eigen::Ref<const Eigen::VectorXd>& u) {
  if (l.size() != m_ || u.size() != m_) {
    throw std::invalid_argument("ActiveSetQp.set_bounds: l and u must have " + std::to_string(m_) +
                                " entries, got " + std::to_string(l.size()) + " and " + std::to_string(u.size()));
  }
  lower_ = l;
  upper_ = u;
  bounds_ok_ = true;
  for (int i = 0; i < m_; ++i) {
    if (std::isnan(l(i)) || std::isnan(u(i)) || l(i) > u(i) || l(i) == kInfinity || u(i) == -kInfinity) {
      bounds_ok_ = false;
    }
  }
  return bounds_ok_;
}

double ActiveSetQp::slack(int c) const {
  const int i = c / 2;
  return c % 2 == 0 ? Ax_(i) - lower_(i) : upper_(i) - Ax_(i);
}

void ActiveSetQp::load_normal(int c) {
  const int i = c / 2;
  if (c % 2 == 0) {
    normal_ = A_.row(i).transpose();
  } else {
    normal_ = -A_.row(i).transpose();
  }
}

void ActiveSetQp::add_constraint(int c, double multiplier) {
  // Rotate d = J' normal so that its entries below n_active_ vanish; the same rotations on J's columns keep
  // J_1' N = R and give R its new column (d's leading n_active_ + 1 entries).
  for (int j = n_ - 1; j > n_active_; --j) {
    const double a = d_(j - 1), b = d_(j);
    if (b == 0.0) continue;
    const double h = std::hypot(a, b), cs = a / h, sn = b / h;
    d_(j - 1) = h;
    d_(j) = 0.0;
    rotate_columns(J_, j - 1, j, cs, sn);
  }
  R_.col(n_active_).head(n_active_ + 1) = d_.head(n_active_ + 1);
  active_[static_cast<std::size_t>(n_active_)] = c;
  multipliers_(n_active_) = multiplier;
  is_active_[static_cast<std::size_t>(c)] = 1;
  ++n_active_;
}

void ActiveSetQp::drop_constraint(int k) {
  is_active_[static_cast<std::size_t>(active_[static_cast<std::size_t>(k)])] = 0;
  for (int col = k; col + 1 < n_active_; ++col) {
    R_.col(col).head(n_active_) = R_.col(col + 1).head(n_active_);
    active_[static_cast<std::size_t>(col)] = active_[static_cast<std::size_t>(col + 1)];
    multipliers_(col) = multipliers_(col + 1);
  }
  // R (n_active_ x n_active_ - 1) is upper Hessenberg from column k on: rotate rows (col, col + 1) back to a
  // triangle, and J's columns with them.
  for (int col = k; col + 1 < n_active_; ++col) {
    const double a = R_(col, col), b = R_(col + 1, col);
    if (b == 0.0) continue;
    const double h = std::hypot(a, b), cs = a / h, sn = b / h;
    R_(col, col) = h;
    R_(col + 1, col) = 0.0;
    for (int j = col + 1; j + 1 < n_active_; ++j) {
      const double top = R_(col, j), bottom = R_(col + 1, j);
      R_(col, j) = cs * top + sn * bottom;
      R_(col + 1, j) = cs * bottom - sn * top;
    }
    rotate_columns(J_, col, col + 1, cs, sn);
  }
  --n_active_;
}

bool ActiveSetQp::solve(const Eigen::Ref<const Eigen::VectorXd>& q) {
  if (q.size() != n_) {
    throw std::invalid_argument("ActiveSetQp.solve: q must have " + std::to_string(n_) + " entries, got " +
                                std::to_string(q.size()));
  }
  iterations_ = n_active_ = 0;
  std::fill(is_active_.begin(), is_active_.end(), 0);
  if (!hessian_ok_ || !bounds_ok_ || !q.allFinite()) {
    finish(qp_status::rejected);
    return false;
  }
  // The unconstrained minimum x = -P^-1 q = -J0 J0' q.
  J_ = J0_;
  scratch_.noalias() = J0_.triangularView<Eigen::Upper>().transpose() * q;
  x_.noalias() = J0_.triangularView<Eigen::Upper>() * scratch_;
  x_ = -x_;
  Ax_.noalias() = A_ * x_;  // kept current with every step of x

  for (;;) {
    // Step 1: the most violated bound (none: optimal).
    int p = -1;
    double worst = -feasibility_tolerance;
    for (int c = 0; c < 2 * m_; ++c) {
      if (is_active_[static_cast<std::size_t>(c)]) continue;
      const double s = slack(c);
      if (s < worst) {
        worst = s;
        p = c;
      }
    }
    if (p < 0) break;
    double multiplier_p = 0.0;
    load_normal(p);
    // Step 2: move x and the multipliers until p is active (full step) or an active bound must go (partial step).
    for (;;) {
      if (++iterations_ > max_iter_) {
        finish(qp_status::max_iterations);
        return false;
      }
      d_.noalias() = J_.transpose() * normal_;
      const int free_dims = n_ - n_active_;
      z_.noalias() = J_.rightCols(free_dims) * d_.tail(free_dims);  // primal direction
      if (n_active_ > 0) {                                           // r = R^-1 d_1: the multipliers' direction
        auto r = r_.head(n_active_);
        r = d_.head(n_active_);
        R_.topLeftCorner(n_active_, n_active_).triangularView<Eigen::Upper>().solveInPlace(r);
      }
      double partial = kInfinity;
      int drop = -1;
      for (int k = 0; k < n_active_; ++k) {
        if (r_(k) > 0.0 && multipliers_(k) / r_(k) < partial) {
          partial = multipliers_(k) / r_(k);
          drop = k;
        }
      }
      const double curvature = z_.dot(normal_);  // = |d_2|^2
      const bool dependent = curvature <= 1e-14 * d_.squaredNorm();
      const double full = dependent ? kInfinity : -slack(p) / curvature;
      if (drop < 0 && dependent) {
        finish(qp_status::primal_infeasible);
        return false;
      }
      const double t = std::min(partial, full);
      if (!dependent) {
        x_ += t * z_;
        Ax_.noalias() = A_ * x_;
      }
      multipliers_.head(n_active_) -= t * r_.head(n_active_);
      multiplier_p += t;
      if (full <= partial) {
        add_constraint(p, multiplier_p);
        break;
      }
      drop_constraint(drop);
    }
  }
  y_.setZero();
  for (int k = 0; k < n_active_; ++k) {
    const int c = active_[static_cast<std::size_t>(k)];
    y_(c / 2) = c % 2 == 0 ? -multipliers_(k) : multipliers_(k);
  }
  scratch_.noalias() = P_ * x_;
  objective_ = 0.5 * x_.dot(scratch_) + q.dot(x_);
  finish(x_.allFinite() ? qp_status::solved : qp_status::rejected);
  return solved();
}

void ActiveSetQp::finish(int status) {
  status_ = status;
  if (status != qp_status::solved) y_.setZero();
}

const char* ActiveSetQp::status_text() const {
  switch (status_) {
    case qp_status::solved:
      return "solved";
    case qp_status::max_iterations:
      return "maximum iterations reached";
    case qp_status::primal_infeasible:
      return "primal infeasible";
    case qp_status::rejected:
      return "data rejected (P not positive definite, or bad bounds or q)";
    default:
      return "unsolved";
  }
}

}  // namespace lbmpc
