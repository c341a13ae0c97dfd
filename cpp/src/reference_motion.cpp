#include "lbmpc/reference_motion.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>

#include "lbmpc/lstm_residual_model.hpp"
#include "lbmpc/residual_predictor.hpp"

namespace lbmpc {

namespace {

using Clock = std::chrono::steady_clock;

constexpr std::array<double, 6> kStepLengths = {1.0, 0.5, 0.25, 0.125, 0.0625, 0.03125};
constexpr double kDivergence = 1e6;  // a forward pass whose |x| or |u| reaches this failed
// Relative change of the residuals in an update at which they have settled, and below which an update that does not
// improve the motion still counts as settled.
constexpr double kResidualTolerance = 1e-5, kResidualSettled = 1e-3;
constexpr int kPolicyPasses = 10;    // Riccati passes per iteration to settle the bounds the policy meets
// Levenberg-Marquardt terms on Qww's diagonal, relative to its largest diagonal entry along the path without them.
// (Measured against Marquardt's per-stage scaling and a regularization of V_xx: fewer iterations and lower costs.)
constexpr double kFirstRegularization = 1e-4, kLastRegularization = 1e6;

template <class T>
void require(bool ok, const std::string& name, const char* range, const T& value) {
  if (!ok) {
    std::ostringstream s;
    s << "ReferenceMotionSettings." << name << ": expected " << range << ", got " << value;
    throw std::invalid_argument(s.str());
  }
}

[[noreturn]] void reject(const std::string& what) {
  throw std::invalid_argument("ReferenceMotionPlanner.solve: " + what);
}

template <class Derived>
void require_shape(const Eigen::MatrixBase<Derived>& m, const char* name, Eigen::Index rows, Eigen::Index cols) {
  if (m.rows() != rows || m.cols() != cols) {
    reject(std::string(name) + ": expected shape (" + std::to_string(rows) + ", " + std::to_string(cols) +
           "), got (" + std::to_string(m.rows()) + ", " + std::to_string(m.cols()) + ")");
  }
  if (!m.allFinite()) reject(std::string(name) + ": contains NaN or inf");
}

/// The inputs u_k allowed after u_{k-1} = u_before: |u_k| <= u_max and |u_k - u_{k-1}| <= du_max, the increment
/// as computed in floating point (so that a re-computed difference never exceeds du_max either). Non-empty for
/// |u_before| <= u_max. *_is_u: the u bound (not the du bound) is the binding one.
struct InputInterval {
  double low, high;
  bool low_is_u, high_is_u;
};

InputInterval input_interval(double u_before, double u_max, double du_max) {
  InputInterval i;
  double low = u_before - du_max, high = u_before + du_max;
  while (u_before - low > du_max) low = std::nextafter(low, u_before);
  while (high - u_before > du_max) high = std::nextafter(high, u_before);
  i.low_is_u = -u_max >= low;
  i.high_is_u = u_max <= high;
  i.low = std::max(low, -u_max);
  i.high = std::min(high, u_max);
  return i;
}

/// Lets the controller's ResidualPredictor check a model the planner keeps (one definition of the checks).
class BorrowedModel : public ResidualModel {
 public:
  explicit BorrowedModel(ResidualModel& model) : model_(model) {}
  const ResidualModelInfo& info() const override { return model_.info(); }
  void predict_into(const Eigen::Ref<const Eigen::MatrixXd>& window, Eigen::Ref<Eigen::VectorXd> out) override {
    model_.predict_into(window, out);
  }

 private:
  ResidualModel& model_;
};

MpcSettings initial_mpc_settings(const ReferenceMotionSettings& s) {
  s.validate();
  MpcSettings m;
  m.dt = s.dt;
  m.substeps = s.substeps;
  m.u_max = s.u_max;
  m.du_max = s.du_max;
  m.horizon = s.initial_horizon;
  return m;
}

}  // namespace

void ReferenceMotionSettings::validate() const {
  require(std::isfinite(dt) && dt > 0.0, "dt", "a finite value > 0 [s]", dt);
  require(substeps >= 1, "substeps", ">= 1", substeps);
  require(std::isfinite(tip_weight) && tip_weight > 0.0, "tip_weight", "a finite value > 0", tip_weight);
  require(std::isfinite(du_weight) && du_weight > 0.0, "du_weight", "a finite value > 0", du_weight);
  require(std::isfinite(rest_weight) && rest_weight >= 0.0, "rest_weight", "a finite value >= 0", rest_weight);
  for (int j = 0; j < 2; ++j) {
    const std::string index = "[" + std::to_string(j) + "]";
    require(std::isfinite(u_max(j)) && u_max(j) > 0.0, "u_max" + index, "a finite value > 0 [N m]", u_max(j));
    require(std::isfinite(du_max(j)) && du_max(j) > 0.0, "du_max" + index, "a finite value > 0 [N m]", du_max(j));
  }
  require(max_iterations >= 1, "max_iterations", ">= 1", max_iterations);
  require(std::isfinite(tolerance) && tolerance >= 0.0, "tolerance", "a finite value >= 0", tolerance);
  require(max_residual_updates >= 1, "max_residual_updates", ">= 1", max_residual_updates);
  require(initial_horizon >= 1, "initial_horizon", ">= 1", initial_horizon);
}

void ReferenceMotionPlanner::Trajectory::swap(Trajectory& other) {
  x.swap(other.x);
  u.swap(other.u);
  du.swap(other.du);
  r.swap(other.r);
  std::swap(cost, other.cost);
}

ReferenceMotionPlanner::ReferenceMotionPlanner(const FlexibleArm& nominal, const ReferenceMotionSettings& settings,
                                               int samples, std::unique_ptr<ResidualModel> residual_model)
    : arm_(nominal),
      ws_(arm_),
      settings_(settings),
      n_(samples - 1),
      nx_(nominal.nx()),
      nu_(nominal.nu()),
      ns_(nominal.nx() + nominal.nu()),
      model_(std::move(residual_model)),
      mpc_(nominal, initial_mpc_settings(settings)) {
  if (samples < 2) {
    throw std::invalid_argument("ReferenceMotionPlanner: samples: expected >= 2 (rows of the tip path), got " +
                                std::to_string(samples));
  }
  if (model_) {
    ResidualPredictor check(std::make_unique<BorrowedModel>(*model_), nx_, nu_, settings_.dt, 1,
                            arm_.params().fingerprint(), settings_.allow_fingerprint_mismatch);
    layout_ = FeatureLayout::of(model_->info().feature_set, nx_, nu_);
    window_ = model_->info().window;
    use_row_jacobian_ = model_->has_row_jacobian();
    rows_ = Eigen::MatrixXd::Zero(window_ - 1 + n_, layout_.width);
    model_out_ = Eigen::MatrixXd::Zero(nx_, n_);
    offsets_ = Eigen::MatrixXd::Zero(nx_, n_);
  }
  for (Trajectory* t : {&current_, &candidate_, &motion_}) {
    t->x = Eigen::MatrixXd::Zero(nx_, n_ + 1);
    t->u = Eigen::MatrixXd::Zero(nu_, n_);
    t->du = Eigen::MatrixXd::Zero(nu_, n_);
    t->r = Eigen::MatrixXd::Zero(nx_, n_);
  }
  ref_ = Eigen::MatrixXd::Zero(2, n_ + 1);
  x0_ = Eigen::VectorXd::Zero(nx_);
  u_prev_.setZero();
  A_all_ = Eigen::MatrixXd::Zero(nx_, nx_ * n_);
  B_all_ = Eigen::MatrixXd::Zero(nx_, nu_ * n_);
  C_all_ = Eigen::MatrixXd::Zero(2, nx_ * n_);
  e_all_ = Eigen::MatrixXd::Zero(2, n_);
  predicted_ = Eigen::MatrixXd::Zero(ns_, n_ + 1);
  qp_bounds_ = Eigen::MatrixXi::Zero(nu_, n_);
  gains_ = Eigen::MatrixXd::Zero(nu_, ns_ * n_);
  feedforward_ = Eigen::MatrixXd::Zero(nu_, n_);
  gradient_ = Eigen::MatrixXd::Zero(nu_, n_);
  Vxx_ = Eigen::MatrixXd::Zero(ns_, ns_);
  As_ = Eigen::MatrixXd::Identity(ns_, ns_);  // [[A, B], [0, I]]
  Bs_ = Eigen::MatrixXd::Zero(ns_, nu_);      // [[B], [I]]
  Bs_.bottomRows(nu_).setIdentity();
  VA_ = Eigen::MatrixXd::Zero(ns_, ns_);
  VB_ = Eigen::MatrixXd::Zero(ns_, nu_);
  Qss_ = Eigen::MatrixXd::Zero(ns_, ns_);
  Qsw_ = Eigen::MatrixXd::Zero(ns_, nu_);
  KQ_ = Eigen::MatrixXd::Zero(ns_, nu_);
  Dx_ = Eigen::MatrixXd::Zero(nx_, nx_);
  Du_ = Eigen::MatrixXd::Zero(nx_, nu_);
  Vx_ = Eigen::VectorXd::Zero(ns_);
  Qs_ = Eigen::VectorXd::Zero(ns_);
  x_next_ = Eigen::VectorXd::Zero(nx_);
  ds_ = Eigen::VectorXd::Zero(ns_);
  rates_ = Eigen::VectorXd::Zero(nx_);
  rates_.segment(arm_.nq(), arm_.nq()).setConstant(settings_.rest_weight);  // the rates of [q, qdot]
  Qww_.setZero();
  Qw_.setZero();
  mpc_window_ = Eigen::MatrixXd::Zero(mpc_.settings().horizon, 2);
  result_.states = Eigen::MatrixXd::Zero(n_ + 1, nx_);
  result_.inputs = Eigen::MatrixXd::Zero(n_ + 1, nu_);
  result_.tip = Eigen::MatrixXd::Zero(n_ + 1, 2);
  result_.residuals = Eigen::MatrixXd::Zero(n_, nx_);
}

ReferenceMotionPlanner::ReferenceMotionPlanner(const FlexibleArm& nominal, const ReferenceMotionSettings& settings,
                                               int samples, const Lstm& lstm)
    : ReferenceMotionPlanner(nominal, settings, samples, std::make_unique<LstmResidualModel>(lstm)) {}

void ReferenceMotionPlanner::begin(const Eigen::Ref<const Eigen::MatrixXd>& tip_path,
                                   const Eigen::Ref<const Eigen::VectorXd>& x0,
                                   const Eigen::Ref<const Eigen::VectorXd>& u_prev) {
  require_shape(tip_path, "tip_path", n_ + 1, 2);
  require_shape(x0, "x0", nx_, 1);
  require_shape(u_prev, "u_prev", nu_, 1);
  for (int j = 0; j < nu_; ++j) {
    if (std::abs(u_prev(j)) > settings_.u_max(j)) {
      std::ostringstream s;
      s << "u_prev[" << j << "]: expected a value within +-u_max = " << settings_.u_max(j) << " N m, got "
        << u_prev(j);
      reject(s.str());
    }
  }
  ref_ = tip_path.transpose();
  result_.model_passes = 0;
  frozen_residuals_ = false;
  x0_ = x0;
  u_prev_ = u_prev;
  if (model_) {
    // The history before sample 0: rest rows, as the controller's ResidualPredictor::reset fills them.
    for (int row = 0; row < window_ - 1; ++row) {
      if (layout_.has_state()) rows_.row(row).segment(layout_.x_column, nx_) = x0_.transpose();
      rows_.row(row).segment(layout_.dx_column, nx_).setZero();
      rows_.row(row).segment(layout_.u_column, nu_) = u_prev_.transpose();
    }
  }
}

void ReferenceMotionPlanner::begin_model_pass() {
  if (!model_ || frozen_residuals_) return;
  ++result_.model_passes;
  for (int stage = 0; stage < window_ - 1; ++stage) model_->predict_horizon_stage(stage, n_, rows_, model_out_, 0);
}

void ReferenceMotionPlanner::write_row(int k, const Trajectory& t) {
  const int row = window_ - 1 + k;
  if (layout_.has_state()) rows_.row(row).segment(layout_.x_column, nx_) = t.x.col(k).transpose();
  if (k > 0) {
    rows_.row(row).segment(layout_.dx_column, nx_) = t.r.col(k - 1).transpose();
  } else {
    rows_.row(row).segment(layout_.dx_column, nx_).setZero();
  }
  rows_.row(row).segment(layout_.u_column, nu_) = t.u.col(k).transpose();
}

void ReferenceMotionPlanner::advance(int k, Trajectory& t) {
  arm_.step_into(t.x.col(k), t.u.col(k), settings_.dt, settings_.substeps, t.x.col(k + 1), ws_);
  if (!model_) return;
  if (frozen_residuals_) {
    t.r.col(k) = offsets_.col(k);
    t.x.col(k + 1) += t.r.col(k);
    return;
  }
  write_row(k, t);
  const int finished = model_->predict_horizon_stage(window_ - 1 + k, n_, rows_, model_out_, 0);
  if (finished != k) {
    throw std::logic_error("ReferenceMotionPlanner: the residual model's predict_horizon_stage(" +
                           std::to_string(window_ - 1 + k) + ") returned window " + std::to_string(finished) +
                           ", expected " + std::to_string(k));
  }
  t.r.col(k) = model_out_.col(k);
  t.x.col(k + 1) += t.r.col(k);
}

void ReferenceMotionPlanner::roll_out_closed_loop() {
  const int horizon = mpc_.settings().horizon;
  mpc_.reset(x0_, u_prev_);
  current_.x.col(0) = x0_;
  begin_model_pass();
  Eigen::Vector2d u_before = u_prev_;
  for (int k = 0; k < n_; ++k) {
    for (int l = 0; l < horizon; ++l) mpc_window_.row(l) = ref_.col(std::min(k + 1 + l, n_)).transpose();
    const Eigen::Vector2d& u = mpc_.step(current_.x.col(k), mpc_window_);
    for (int j = 0; j < nu_; ++j) {
      const InputInterval allowed = input_interval(u_before(j), settings_.u_max(j), settings_.du_max(j));
      current_.u(j, k) = std::clamp(u(j), allowed.low, allowed.high);
      current_.du(j, k) = current_.u(j, k) - u_before(j);
    }
    advance(k, current_);
    u_before = current_.u.col(k);
  }
}

bool ReferenceMotionPlanner::roll_out_policy(double alpha) {
  Trajectory& c = candidate_;
  c.x.col(0) = x0_;
  begin_model_pass();
  Eigen::Vector2d u_before = u_prev_, w;
  for (int k = 0; k < n_; ++k) {
    const auto K = gains_.middleCols(k * ns_, ns_);
    const Eigen::Vector2d u_before_ref = k > 0 ? Eigen::Vector2d(current_.u.col(k - 1)) : u_prev_;
    x_next_ = c.x.col(k) - current_.x.col(k);
    w = current_.du.col(k) + alpha * feedforward_.col(k);
    w.noalias() += K.leftCols(nx_) * x_next_;
    w.noalias() += K.rightCols(nu_) * (u_before - u_before_ref);
    if (!w.allFinite()) return false;
    for (int j = 0; j < nu_; ++j) {
      const InputInterval allowed = input_interval(u_before(j), settings_.u_max(j), settings_.du_max(j));
      c.u(j, k) = std::clamp(u_before(j) + w(j), allowed.low, allowed.high);
      c.du(j, k) = c.u(j, k) - u_before(j);
    }
    advance(k, c);
    if (!c.x.col(k + 1).allFinite() || c.x.col(k + 1).cwiseAbs().maxCoeff() >= kDivergence) return false;
    u_before = c.u.col(k);
  }
  return true;
}

double ReferenceMotionPlanner::trajectory_cost(const Trajectory& t) {
  double tip = 0.0;
  Eigen::Vector2d p;
  for (int k = 1; k <= n_; ++k) {
    arm_.tip_position_into(t.x.col(k), p);
    tip += (p - ref_.col(k)).squaredNorm();
  }
  const double rest = t.x.col(n_).cwiseAbs2().dot(rates_);
  return settings_.tip_weight * tip + settings_.du_weight * t.du.squaredNorm() + rest;
}

void ReferenceMotionPlanner::linearize() {
  const Trajectory& t = current_;
  if (use_row_jacobian_) {
    for (int k = 0; k < n_; ++k) write_row(k, t);
  }
  for (int k = 0; k < n_; ++k) {
    auto A = A_all_.middleCols(k * nx_, nx_);
    auto B = B_all_.middleCols(k * nu_, nu_);
    arm_.linearize_into(t.x.col(k), t.u.col(k), settings_.dt, settings_.substeps, x_next_, A, B, ws_);
    if (use_row_jacobian_) {
      model_->row_jacobian_into(rows_.middleRows(k, window_), Dx_, Du_);
      A += Dx_;
      B += Du_;
    }
    arm_.tip_position_into(t.x.col(k + 1), e_all_.col(k));
    e_all_.col(k) -= ref_.col(k + 1);
    arm_.tip_jacobian_into(t.x.col(k + 1), C_all_.middleCols(k * nx_, nx_));
  }
}

void ReferenceMotionPlanner::riccati() {
  // V: the quadratic model of the cost-to-go (halved) in the deviation of s_{k+1}; Gauss-Newton (first derivatives
  // of the dynamics and the tip only).
  const double q = settings_.tip_weight, r = settings_.du_weight;
  Vxx_.setZero();
  Vxx_.diagonal().head(nx_) = rates_;
  Vx_.setZero();
  Vx_.head(nx_) = rates_.cwiseProduct(current_.x.col(n_));
  if (regularization_ == 0.0) hessian_scale_ = 0.0;
  Eigen::Vector2d scratch;
  for (int k = n_ - 1; k >= 0; --k) {
    const auto C = C_all_.middleCols(k * nx_, nx_);
    Vxx_.topLeftCorner(nx_, nx_).noalias() += q * C.transpose() * C;
    Vx_.head(nx_).noalias() += q * C.transpose() * e_all_.col(k);
    As_.topLeftCorner(nx_, nx_) = A_all_.middleCols(k * nx_, nx_);
    As_.topRightCorner(nx_, nu_) = B_all_.middleCols(k * nu_, nu_);
    Bs_.topRows(nx_) = B_all_.middleCols(k * nu_, nu_);
    VB_.noalias() = Vxx_ * Bs_;
    Qww_.noalias() = Bs_.transpose() * VB_;
    Qsw_.noalias() = As_.transpose() * VB_;
    Qww_.diagonal().array() += r;
    if (regularization_ == 0.0) hessian_scale_ = std::max(hessian_scale_, Qww_.diagonal().maxCoeff());
    Qww_.diagonal().array() += regularization_ * hessian_scale_;
    Qw_.noalias() = Bs_.transpose() * Vx_;
    Qw_ += r * current_.du.col(k);
    Qs_.noalias() = As_.transpose() * Vx_;
    VA_.noalias() = Vxx_ * As_;
    Qss_.noalias() = As_.transpose() * VA_;
    solve_stage_qp(k);
    // V_k for the policy w = w_bar + d + K ds (valid for any d, K, e.g. the clamped ones).
    const auto K = gains_.middleCols(k * ns_, ns_);
    const auto d = feedforward_.col(k);
    scratch.noalias() = Qww_ * d;
    scratch += Qw_;
    Vx_ = Qs_;
    Vx_.noalias() += K.transpose() * scratch;
    Vx_.noalias() += Qsw_ * d;
    KQ_.noalias() = K.transpose() * Qww_;
    Vxx_ = Qss_;
    Vxx_.noalias() += KQ_ * K;
    Vxx_.noalias() += K.transpose() * Qsw_.transpose();
    Vxx_.noalias() += Qsw_ * K;
    for (int i = 0; i < ns_; ++i) {
      for (int j = i + 1; j < ns_; ++j) Vxx_(i, j) = Vxx_(j, i) = 0.5 * (Vxx_(i, j) + Vxx_(j, i));
    }
  }
}

void ReferenceMotionPlanner::solve_stage_qp(int k) {
  // min over dw of Q(ds, dw) at the predicted deviation ds of s_k, over the box that keeps w_bar + dw within the
  // bounds after the predicted u_{k-1}; the policy dw = d + K ds is this minimizer's first-order expansion in ds.
  const Eigen::Matrix2d& H = Qww_;
  auto K = gains_.middleCols(k * ns_, ns_);
  auto d = feedforward_.col(k);
  const auto ds = predicted_.col(k);
  Eigen::Vector2d g = Qw_, low, high;
  g.noalias() += Qsw_.transpose() * ds;
  std::array<bool, 2> low_is_u{}, high_is_u{};
  for (int j = 0; j < nu_; ++j) {
    const double u_before = (k > 0 ? current_.u(j, k - 1) : u_prev_(j)) + ds(nx_ + j);
    const InputInterval allowed = input_interval(u_before, settings_.u_max(j), settings_.du_max(j));
    low(j) = allowed.low - u_before - current_.du(j, k);
    high(j) = allowed.high - u_before - current_.du(j, k);
    low_is_u[j] = allowed.low_is_u;
    high_is_u[j] = allowed.high_is_u;
  }
  Eigen::Matrix2d inverse;
  inverse << H(1, 1), -H(0, 1), -H(1, 0), H(0, 0);
  inverse /= H(0, 0) * H(1, 1) - H(0, 1) * H(1, 0);
  const Eigen::Vector2d free_minimum = -inverse * g;
  const bool inside = (free_minimum.array() >= low.array()).all() && (free_minimum.array() <= high.array()).all();
  if (inside) {
    K.noalias() = -inverse * Qsw_.transpose();
    d.noalias() = -inverse * Qw_;
    qp_bounds_.col(k).setZero();
    return;
  }
  // The minimum lies on an edge of the box: fix one component at a bound, minimize over the other (clamped).
  double best = std::numeric_limits<double>::infinity();
  Eigen::Vector2d minimum = Eigen::Vector2d::Zero();
  Eigen::Vector2i side = Eigen::Vector2i::Zero();
  for (int j = 0; j < nu_; ++j) {
    const int i = 1 - j;
    for (const int at : {-1, 1}) {
      Eigen::Vector2d c;
      c(j) = at > 0 ? high(j) : low(j);
      const double unclamped = -(g(i) + H(i, j) * c(j)) / H(i, i);
      c(i) = std::clamp(unclamped, low(i), high(i));
      const double value = 0.5 * c.dot(H * c) + g.dot(c);
      if (value < best) {
        best = value;
        minimum = c;
        side(j) = at;
        side(i) = unclamped < low(i) ? -1 : (unclamped > high(i) ? 1 : 0);
      }
    }
  }
  qp_bounds_(0, k) = side(0);
  qp_bounds_(1, k) = side(1);
  // A component at a bound keeps it: at +-du_max, du does not move (zero gain); at +-u_max, u_k does not move
  // (du = -delta u_{k-1}). A free component responds to the others.
  for (int j = 0; j < nu_; ++j) {
    if (side(j) == 0) continue;
    K.row(j).setZero();
    if (side(j) > 0 ? high_is_u[j] : low_is_u[j]) K(j, nx_ + j) = -1.0;
  }
  for (int i = 0; i < nu_; ++i) {
    if (side(i) != 0) continue;
    const int j = 1 - i;
    K.row(i) = -(Qsw_.col(i).transpose() + H(i, j) * K.row(j)) / H(i, i);
  }
  Eigen::Vector2d feedback;
  feedback.noalias() = K * ds;
  d(0) = minimum(0) - feedback(0);  // element-wise: GCC 12 -Warray-bounds false positive on a vector copy
  d(1) = minimum(1) - feedback(1);
}

bool ReferenceMotionPlanner::predict_deviations() {
  // The policy in the linear model, with the bounds applied as in the forward pass, and the change of J it predicts.
  const double q = settings_.tip_weight, r = settings_.du_weight;
  bool consistent = true;
  double change = 0.0;
  ds_.setZero();
  predicted_.col(0).setZero();
  Eigen::Vector2d dw, dtip;
  for (int k = 0; k < n_; ++k) {
    dw = feedforward_.col(k);
    dw.noalias() += gains_.middleCols(k * ns_, ns_) * ds_;
    for (int j = 0; j < nu_; ++j) {
      const double u_before = (k > 0 ? current_.u(j, k - 1) : u_prev_(j)) + ds_(nx_ + j);
      const InputInterval allowed = input_interval(u_before, settings_.u_max(j), settings_.du_max(j));
      const double u = u_before + current_.du(j, k) + dw(j);
      if (qp_bounds_(j, k) == 0 && (u < allowed.low || u > allowed.high)) consistent = false;
      dw(j) = std::clamp(u, allowed.low, allowed.high) - u_before - current_.du(j, k);
    }
    auto next = predicted_.col(k + 1);
    for (int j = 0; j < nu_; ++j) next(nx_ + j) = ds_(nx_ + j) + dw(j);  // element-wise: GCC 12 -Warray-bounds
    next.head(nx_).noalias() = A_all_.middleCols(k * nx_, nx_) * ds_.head(nx_);
    next.head(nx_).noalias() += B_all_.middleCols(k * nu_, nu_) * next.tail(nu_);
    ds_ = next;
    dtip.noalias() = C_all_.middleCols(k * nx_, nx_) * ds_.head(nx_);
    change += q * dtip.dot(2.0 * e_all_.col(k) + dtip) + r * dw.dot(2.0 * current_.du.col(k) + dw);
  }
  change += ds_.head(nx_).cwiseProduct(2.0 * current_.x.col(n_) + ds_.head(nx_)).dot(rates_);
  expected_decrease_ = -change;
  return consistent;
}

void ReferenceMotionPlanner::gradient_pass() {
  // The adjoint of the open-loop rollout: dJ/dw_k = 2 (r w_k + Bs' V_x), V_x <- As' V_x (+ the tip term).
  const double q = settings_.tip_weight, r = settings_.du_weight;
  Vx_.setZero();
  Vx_.head(nx_) = rates_.cwiseProduct(current_.x.col(n_));
  for (int k = n_ - 1; k >= 0; --k) {
    Vx_.head(nx_).noalias() += q * C_all_.middleCols(k * nx_, nx_).transpose() * e_all_.col(k);
    As_.topLeftCorner(nx_, nx_) = A_all_.middleCols(k * nx_, nx_);
    As_.topRightCorner(nx_, nu_) = B_all_.middleCols(k * nu_, nu_);
    Bs_.topRows(nx_) = B_all_.middleCols(k * nu_, nu_);
    Qw_.noalias() = Bs_.transpose() * Vx_;
    Qw_ += r * current_.du.col(k);
    gradient_.col(k) = 2.0 * Qw_;
    Qs_.noalias() = As_.transpose() * Vx_;
    Vx_ = Qs_;
  }
}

void ReferenceMotionPlanner::optimize() {
  if (!model_ || use_row_jacobian_) {
    iterate(settings_.max_iterations);
    return;
  }
  // A model without Jacobians: its residuals along the motion enter the iterations as fixed offsets (exact there:
  // they do not move), then are re-evaluated along the result, by a rollout of its policy through the model, until
  // they settle. Each update evaluates the model once; the iterations of all updates share max_iterations.
  int iterations = 0;
  bool converged = false;
  current_.cost = trajectory_cost(current_);
  for (int update = 0; update < settings_.max_residual_updates && iterations < settings_.max_iterations; ++update) {
    motion_ = current_;  // a motion of the model
    offsets_ = current_.r;
    frozen_residuals_ = true;
    iterate(settings_.max_iterations - iterations);
    iterations += result_.iterations;
    linearize();
    settle_policy();
    frozen_residuals_ = false;
    if (!roll_out_policy(0.0)) {
      current_.swap(motion_);
      break;
    }
    candidate_.cost = trajectory_cost(candidate_);
    const double change = (candidate_.r - offsets_).cwiseAbs().maxCoeff() /
                          std::max(offsets_.cwiseAbs().maxCoeff(), std::numeric_limits<double>::min());
    converged = change <= kResidualTolerance ||
                std::abs(motion_.cost - candidate_.cost) <= settings_.tolerance * motion_.cost;
    if (!converged && !(candidate_.cost < motion_.cost)) {
      // No better motion of the model along this update: done (settled, if the residuals hardly moved).
      current_.swap(motion_);
      converged = change <= kResidualSettled;
      break;
    }
    current_.swap(candidate_);
    if (converged) break;
  }
  result_.iterations = iterations;
  result_.converged = converged;
}

bool ReferenceMotionPlanner::stiffen() {
  regularization_ = regularization_ > 0.0 ? 10.0 * regularization_ : kFirstRegularization;
  return regularization_ <= kLastRegularization;
}

void ReferenceMotionPlanner::settle_policy() {
  // The bounds the policy meets depend on the deviations it causes: Riccati passes about the deviations the last one
  // predicted, until its linear rollout meets only the bounds its stage QPs assumed (one pass when none is active).
  // A policy that does not settle is made gentler.
  settled_ = false;
  do {
    predicted_.setZero();
    for (int pass = 0; pass < kPolicyPasses && !settled_; ++pass) {
      riccati();
      settled_ = predict_deviations();
    }
  } while (!settled_ && stiffen());
}

bool ReferenceMotionPlanner::line_search() {
  for (const double alpha : kStepLengths) {
    if (!roll_out_policy(alpha)) continue;
    candidate_.cost = trajectory_cost(candidate_);
    if (candidate_.cost < current_.cost) return true;
  }
  return false;
}

void ReferenceMotionPlanner::iterate(int budget) {
  current_.cost = trajectory_cost(current_);
  result_.iterations = 0;
  result_.converged = false;
  regularization_ = 0.0;
  bool linearized = false;
  while (result_.iterations < budget) {
    ++result_.iterations;
    if (!linearized) linearize();
    linearized = true;
    settle_policy();
    if (settled_ && regularization_ == 0.0 && expected_decrease_ <= settings_.tolerance * current_.cost) {
      result_.converged = true;  // the Gauss-Newton model sees nothing left to gain
      return;
    }
    if (!line_search()) {
      // Shorter, more gradient-like steps (Levenberg-Marquardt) about the same linearization; none left: done.
      if (stiffen()) continue;
      result_.converged = true;  // no descent left along the Gauss-Newton direction
      return;
    }
    regularization_ = regularization_ > kFirstRegularization ? 0.1 * regularization_ : 0.0;
    linearized = false;
    const double decrease = (current_.cost - candidate_.cost) / std::max(current_.cost, 1e-300);
    current_.swap(candidate_);
    if (decrease < settings_.tolerance) {
      result_.converged = true;
      return;
    }
  }
}

void ReferenceMotionPlanner::finish() {
  const Trajectory& t = current_;
  result_.states = t.x.transpose();
  result_.inputs.topRows(n_) = t.u.transpose();
  result_.inputs.row(n_) = t.u.col(n_ - 1).transpose();
  result_.residuals = t.r.transpose();
  result_.cost = t.cost;
  double squared = 0.0, largest = 0.0;
  Eigen::Vector2d p;
  for (int k = 0; k <= n_; ++k) {
    arm_.tip_position_into(t.x.col(k), p);
    result_.tip.row(k) = p.transpose();
    if (k == 0) continue;
    const double error = (p - ref_.col(k)).norm();
    squared += error * error;
    largest = std::max(largest, error);
  }
  result_.tip_rmse = std::sqrt(squared / n_);
  result_.max_tip_error = largest;
  int active = 0;
  for (int k = 0; k < n_; ++k) {
    bool at_bound = false;
    for (int j = 0; j < nu_; ++j) {
      at_bound = at_bound || std::abs(t.u(j, k)) >= settings_.u_max(j) * (1.0 - 1e-9) ||
                 std::abs(t.du(j, k)) >= settings_.du_max(j) * (1.0 - 1e-9);
    }
    active += at_bound ? 1 : 0;
  }
  result_.bound_active_samples = active;
}

const ReferenceMotion& ReferenceMotionPlanner::solve(const Eigen::Ref<const Eigen::MatrixXd>& tip_path,
                                                     const Eigen::Ref<const Eigen::VectorXd>& x0,
                                                     const Eigen::Ref<const Eigen::VectorXd>& u_prev) {
  const auto start = Clock::now();
  begin(tip_path, x0, u_prev);
  roll_out_closed_loop();
  optimize();
  finish();
  result_.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  return result_;
}

const ReferenceMotion& ReferenceMotionPlanner::solve(const Eigen::Ref<const Eigen::MatrixXd>& tip_path,
                                                     const Eigen::Ref<const Eigen::VectorXd>& x0,
                                                     const Eigen::Ref<const Eigen::VectorXd>& u_prev,
                                                     const Eigen::Ref<const Eigen::MatrixXd>& initial_inputs) {
  const auto start = Clock::now();
  begin(tip_path, x0, u_prev);
  if ((initial_inputs.rows() != n_ && initial_inputs.rows() != n_ + 1) || initial_inputs.cols() != 2) {
    reject("initial_inputs: expected shape (" + std::to_string(n_) + ", 2) or (" + std::to_string(n_ + 1) +
           ", 2), got (" + std::to_string(initial_inputs.rows()) + ", " + std::to_string(initial_inputs.cols()) + ")");
  }
  if (!initial_inputs.topRows(n_).allFinite()) reject("initial_inputs: contains NaN or inf");
  current_.x.col(0) = x0_;
  begin_model_pass();
  Eigen::Vector2d u_before = u_prev_;
  for (int k = 0; k < n_; ++k) {
    for (int j = 0; j < nu_; ++j) {
      const InputInterval allowed = input_interval(u_before(j), settings_.u_max(j), settings_.du_max(j));
      current_.u(j, k) = std::clamp(initial_inputs(k, j), allowed.low, allowed.high);
      current_.du(j, k) = current_.u(j, k) - u_before(j);
    }
    advance(k, current_);
    u_before = current_.u.col(k);
  }
  optimize();
  finish();
  result_.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  return result_;
}

double ReferenceMotionPlanner::evaluate(const Eigen::Ref<const Eigen::MatrixXd>& tip_path,
                                        const Eigen::Ref<const Eigen::VectorXd>& x0,
                                        const Eigen::Ref<const Eigen::VectorXd>& u_prev,
                                        const Eigen::Ref<const Eigen::MatrixXd>& increments,
                                        Eigen::MatrixXd* gradient) {
  begin(tip_path, x0, u_prev);
  require_shape(increments, "increments", n_, 2);
  current_.x.col(0) = x0_;
  begin_model_pass();
  for (int k = 0; k < n_; ++k) {
    for (int j = 0; j < nu_; ++j) {
      current_.du(j, k) = increments(k, j);
      current_.u(j, k) = (k > 0 ? current_.u(j, k - 1) : u_prev_(j)) + increments(k, j);
    }
    advance(k, current_);
  }
  current_.cost = trajectory_cost(current_);
  if (gradient) {
    linearize();
    gradient_pass();
    *gradient = gradient_.transpose();
  }
  return current_.cost;
}

}  // namespace lbmpc
