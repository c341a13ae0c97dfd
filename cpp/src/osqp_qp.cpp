#include "lbmpc/osqp_qp.hpp"

#include <cmath>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>

extern "C" {
#include <osqp.h>
}

namespace lbmpc {

namespace {
template <class T>
void require(bool ok, const char* name, const char* range, T value) {
  if (!ok) throw std::invalid_argument(std::string("OsqpSettings.") + name + ": expected " + range + ", got " + std::to_string(value));
}

/// An OSQP csc view of compressed-column arrays (OSQP's c_int is long long in this build: see cmake/osqp.cmake).
csc csc_view(std::vector<double>& values, std::vector<long long>& row_index, std::vector<long long>& column_start,
             c_int rows, c_int cols) {
  static_assert(std::is_same_v<c_int, long long>, "OSQP built with DLONG (long long indices) expected");
  csc view{};
  view.nzmax = static_cast<c_int>(values.size());
  view.m = rows;
  view.n = cols;
  view.p = column_start.data();
  view.i = row_index.data();
  view.x = values.data();
  view.nz = -1;
  return view;
}
}  // namespace

struct OsqpQp::Workspace {
  OSQPWorkspace* osqp = nullptr;
};

void OsqpSettings::validate() const {
  require(eps_abs > 0.0 && std::isfinite(eps_abs), "eps_abs", "a finite value > 0", eps_abs);
  require(eps_rel >= 0.0 && std::isfinite(eps_rel), "eps_rel", "a finite value >= 0", eps_rel);
  require(max_iter >= 1, "max_iter", ">= 1", max_iter);
  require(rho > 0.0 && std::isfinite(rho), "rho", "a finite value > 0", rho);
  require(adaptive_rho_interval >= 0, "adaptive_rho_interval", ">= 0", adaptive_rho_interval);
  require(check_termination >= 1, "check_termination", ">= 1", check_termination);
  require(scaling >= 0, "scaling", ">= 0", scaling);
}

OsqpQp::OsqpQp(const Eigen::Ref<const Eigen::MatrixXd>& constraint_matrix, const OsqpSettings& settings)
    : n_(static_cast<int>(constraint_matrix.cols())), m_(static_cast<int>(constraint_matrix.rows())), settings_(settings) {
  settings_.validate();
  if (n_ < 1 || m_ < 1) throw std::invalid_argument("OsqpQp: constraint_matrix must have at least one row and column");
  // P: the dense upper triangle, column by column; A: its nonzeros.
  P_column_start_.push_back(0);
  for (int j = 0; j < n_; ++j) {
    for (int i = 0; i <= j; ++i) P_row_index_.push_back(i);
    P_column_start_.push_back(static_cast<long long>(P_row_index_.size()));
  }
  P_values_.assign(P_row_index_.size(), 0.0);
  A_column_start_.push_back(0);
  for (int j = 0; j < n_; ++j) {
    for (int i = 0; i < m_; ++i) {
      if (constraint_matrix(i, j) != 0.0) {
        A_row_index_.push_back(i);
        A_values_.push_back(constraint_matrix(i, j));
      }
    }
    A_column_start_.push_back(static_cast<long long>(A_values_.size()));
  }
  warm_x_ = Eigen::VectorXd::Zero(n_);
  warm_y_ = Eigen::VectorXd::Zero(m_);
  setup();
}

void OsqpQp::setup() {
  // Set-up values: P = I (replaced by every set_hessian), no bounds.
  std::vector<double> identity(P_values_.size(), 0.0);
  for (int j = 0; j < n_; ++j) identity[static_cast<std::size_t>(P_column_start_[j + 1] - 1)] = 1.0;
  csc P = csc_view(identity, P_row_index_, P_column_start_, n_, n_);
  csc A = csc_view(A_values_, A_row_index_, A_column_start_, m_, n_);
  std::vector<c_float> q(n_, 0.0), l(m_, -OSQP_INFTY), u(m_, OSQP_INFTY);
  OSQPData data{};
  data.n = n_;
  data.m = m_;
  data.P = &P;
  data.A = &A;
  data.q = q.data();
  data.l = l.data();
  data.u = u.data();

  OSQPSettings s{};
  osqp_set_default_settings(&s);
  s.verbose = 0;
  s.eps_abs = settings_.eps_abs;
  s.eps_rel = settings_.eps_rel;
  s.max_iter = settings_.max_iter;
  s.polish = settings_.polish ? 1 : 0;
  s.warm_start = settings_.warm_start ? 1 : 0;
  s.rho = settings_.rho;
  s.adaptive_rho = settings_.adaptive_rho_interval > 0 ? 1 : 0;
  s.adaptive_rho_interval = settings_.adaptive_rho_interval;
  s.check_termination = settings_.check_termination;
  s.scaling = settings_.scaling;
  work_ = new Workspace;
  const c_int flag = osqp_setup(&work_->osqp, &data, &s);
  if (flag != 0 || work_->osqp == nullptr) {
    release();
    throw std::runtime_error("OsqpQp: osqp_setup failed with error code " + std::to_string(flag));
  }
  solved_ = hessian_rejected_ = bounds_rejected_ = has_warm_start_ = false;
  update_error_ = 0;
}

void OsqpQp::restart() {
  release();
  setup();
}

OsqpQp::~OsqpQp() { release(); }

void OsqpQp::release() {
  if (work_ != nullptr && work_->osqp != nullptr) osqp_cleanup(work_->osqp);
  delete work_;
  work_ = nullptr;
}

OsqpQp::OsqpQp(OsqpQp&& other) noexcept
    : n_(other.n_), m_(other.m_), settings_(other.settings_), work_(std::exchange(other.work_, nullptr)),
      solved_(other.solved_), hessian_rejected_(other.hessian_rejected_), bounds_rejected_(other.bounds_rejected_),
      update_error_(other.update_error_), P_values_(std::move(other.P_values_)), A_values_(std::move(other.A_values_)),
      P_row_index_(std::move(other.P_row_index_)), P_column_start_(std::move(other.P_column_start_)),
      A_row_index_(std::move(other.A_row_index_)), A_column_start_(std::move(other.A_column_start_)),
      warm_x_(std::move(other.warm_x_)), warm_y_(std::move(other.warm_y_)), has_warm_start_(other.has_warm_start_) {}

OsqpQp& OsqpQp::operator=(OsqpQp&& other) noexcept {
  if (this != &other) {
    release();
    n_ = other.n_;
    m_ = other.m_;
    settings_ = other.settings_;
    work_ = std::exchange(other.work_, nullptr);
    solved_ = other.solved_;
    hessian_rejected_ = other.hessian_rejected_;
    bounds_rejected_ = other.bounds_rejected_;
    update_error_ = other.update_error_;
    P_values_ = std::move(other.P_values_);
    A_values_ = std::move(other.A_values_);
    P_row_index_ = std::move(other.P_row_index_);
    P_column_start_ = std::move(other.P_column_start_);
    A_row_index_ = std::move(other.A_row_index_);
    A_column_start_ = std::move(other.A_column_start_);
    warm_x_ = std::move(other.warm_x_);
    warm_y_ = std::move(other.warm_y_);
    has_warm_start_ = other.has_warm_start_;
  }
  return *this;
}

void OsqpQp::warm_start(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& y) {
  if (x.size() != n_ || y.size() != m_) {
    throw std::invalid_argument("OsqpQp.warm_start: expected x of size " + std::to_string(n_) + " and y of size " +
                                std::to_string(m_) + ", got " + std::to_string(x.size()) + " and " +
                                std::to_string(y.size()));
  }
  warm_x_ = x;
  warm_y_ = y;
  has_warm_start_ = true;
}

bool OsqpQp::set_hessian(const Eigen::Ref<const Eigen::MatrixXd>& P) {
  std::size_t k = 0;
  for (int j = 0; j < n_; ++j) {
    for (int i = 0; i <= j; ++i) P_values_[k++] = P(i, j);
  }
  hessian_rejected_ =
      osqp_update_P_A(work_->osqp, P_values_.data(), OSQP_NULL, 0, A_values_.data(), OSQP_NULL, 0) != 0;
  return !hessian_rejected_;
}

bool OsqpQp::set_bounds(const Eigen::Ref<const Eigen::VectorXd>& l, const Eigen::Ref<const Eigen::VectorXd>& u) {
  bounds_rejected_ = osqp_update_bounds(work_->osqp, l.data(), u.data()) != 0;
  return !bounds_rejected_;
}

bool OsqpQp::solve(const Eigen::Ref<const Eigen::MatrixXd>& P, const Eigen::Ref<const Eigen::VectorXd>& q,
                   const Eigen::Ref<const Eigen::VectorXd>& l, const Eigen::Ref<const Eigen::VectorXd>& u) {
  set_hessian(P);
  set_bounds(l, u);
  return solve(q);
}

bool OsqpQp::solve(const Eigen::Ref<const Eigen::VectorXd>& q) {
  update_error_ = hessian_rejected_ || bounds_rejected_ || osqp_update_lin_cost(work_->osqp, q.data()) != 0;
  if (update_error_ != 0) {
    solved_ = false;
    return false;
  }
  if (has_warm_start_) osqp_warm_start(work_->osqp, warm_x_.data(), warm_y_.data());
  has_warm_start_ = false;
  osqp_solve(work_->osqp);
  solved_ = work_->osqp->info->status_val == OSQP_SOLVED && solution().allFinite();
  return solved_;
}

void OsqpQp::set_max_iterations(int max_iter) {
  require(max_iter >= 1, "max_iter", ">= 1", max_iter);
  osqp_update_max_iter(work_->osqp, max_iter);
}

int OsqpQp::status() const {
  if (update_error_ != 0) return OSQP_NON_CVX;
  return static_cast<int>(work_->osqp->info->status_val);
}

const char* OsqpQp::status_text() const {
  if (update_error_ != 0) return "update rejected (bounds or non-convex P)";
  return work_->osqp->info->status;
}

int OsqpQp::iterations() const { return static_cast<int>(work_->osqp->info->iter); }

double OsqpQp::objective() const { return work_->osqp->info->obj_val; }

Eigen::Map<const Eigen::VectorXd> OsqpQp::solution() const {
  return Eigen::Map<const Eigen::VectorXd>(work_->osqp->solution->x, n_);
}

Eigen::Map<const Eigen::VectorXd> OsqpQp::dual() const {
  return Eigen::Map<const Eigen::VectorXd>(work_->osqp->solution->y, m_);
}

}  // namespace lbmpc
