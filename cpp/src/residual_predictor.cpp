#include "lbmpc/residual_predictor.hpp"

#include <chrono>
#include <cmath>
#include <stdexcept>
#include <string>

namespace lbmpc {

namespace {
[[noreturn]] void reject(const std::string& what) { throw std::invalid_argument("lstm: " + what); }

using Clock = std::chrono::steady_clock;
}  // namespace

ResidualPredictor::ResidualPredictor(std::unique_ptr<ResidualModel> model, int nx, int nu, double dt, int horizon,
                                     const std::string& nominal_fingerprint, bool allow_fingerprint_mismatch)
    : model_(std::move(model)), nx_(nx), nu_(nu), horizon_(horizon) {
  if (!model_) reject("no model given");
  const ResidualModelInfo& info = model_->info();
  if (info.n_out != nx) {
    reject("n_out must equal the nominal model's nx = " + std::to_string(nx) + ", got " + std::to_string(info.n_out));
  }
  try {
    layout_ = FeatureLayout::of(info.feature_set, nx, nu);
  } catch (const std::invalid_argument& error) {
    reject(error.what());
  }
  uses_state_ = layout_.has_state();
  if (info.n_in != layout_.width) {
    reject("n_in must be " + std::to_string(layout_.width) + " for feature_set \"" + info.feature_set +
           "\" with nx = " + std::to_string(nx) + ", got " + std::to_string(info.n_in));
  }
  if (info.window < 1) reject("window must be >= 1, got " + std::to_string(info.window));
  if (!(std::abs(info.dt - dt) <= 1e-12 * std::abs(dt))) {
    reject("dt must equal the controller's dt = " + std::to_string(dt) + " s, got " + std::to_string(info.dt));
  }
  if (info.nominal_fingerprint != nominal_fingerprint && !allow_fingerprint_mismatch) {
    reject("nominal_fingerprint \"" + info.nominal_fingerprint + "\" differs from the nominal model's \"" +
           nominal_fingerprint + "\" (trained for other arm parameters; allow_fingerprint_mismatch=True overrides)");
  }
  window_ = info.window;
  features_ = Eigen::MatrixXd::Zero(window_ + horizon, info.n_in);
  residuals_ = Eigen::MatrixXd::Zero(nx, horizon + 1);
}

void ResidualPredictor::reset(const Eigen::Ref<const Eigen::VectorXd>& x0, const Eigen::Ref<const Eigen::VectorXd>& u_prev) {
  for (int r = 0; r < features_.rows(); ++r) {
    if (uses_state_) features_.row(r).segment(layout_.x_column, nx_) = x0.transpose();
    features_.row(r).segment(layout_.dx_column, nx_).setZero();
    features_.row(r).segment(layout_.u_column, nu_) = u_prev.transpose();
  }
  residuals_.setZero();
  current_known_ = true;
}

void ResidualPredictor::set_current(const Eigen::Ref<const Eigen::VectorXd>& x,
                                    const Eigen::Ref<const Eigen::VectorXd>& dx) {
  if (uses_state_) features_.row(window_).segment(layout_.x_column, nx_) = x.transpose();
  features_.row(window_).segment(layout_.dx_column, nx_) = dx.transpose();
  current_known_ = true;
}

void ResidualPredictor::begin_horizon(const Eigen::Ref<const Eigen::MatrixXd>& u_guess) {
  for (int l = 0; l < horizon_; ++l) features_.row(window_ + l).segment(layout_.u_column, nu_) = u_guess.col(l).transpose();
}

int ResidualPredictor::advance_horizon(int stage) {
  // The windows first .. H as `count` windows of the model over the rows from `first` on.
  const int first = first_window(), count = horizon_ + 1 - first;
  const auto start = Clock::now();
  // Rows 0 .. p-1 are finished samples: the history, of which the windows from `first` on read p - first.
  const int finished = model_->predict_horizon_stage(stage, count, features_.bottomRows(features_.rows() - first),
                                                     residuals_.rightCols(count), window_ - first);
  model_seconds_ += std::chrono::duration<double>(Clock::now() - start).count();
  if (finished < 0) return -1;
  const int j = finished + first;
  if (j < horizon_) features_.row(window_ + j).segment(layout_.dx_column, nx_) = residuals_.col(j).transpose();
  return j;
}

void ResidualPredictor::set_predicted_state(int j, const Eigen::Ref<const Eigen::VectorXd>& x) {
  if (uses_state_ && j >= 0 && j < horizon_) features_.row(window_ + j).segment(layout_.x_column, nx_) = x.transpose();
}

void ResidualPredictor::predict_horizon(const Eigen::Ref<const Eigen::MatrixXd>& u_guess) {
  if (uses_state_) throw std::logic_error("ResidualPredictor.predict_horizon: needs the \"paper\" features");
  begin_horizon(u_guess);
  for (int stage = 0; stage < horizon_stages(); ++stage) advance_horizon(stage);
}

void ResidualPredictor::row_jacobian(int j, Eigen::Ref<Eigen::MatrixXd> d_x, Eigen::Ref<Eigen::MatrixXd> d_u) {
  const auto start = Clock::now();
  model_->row_jacobian_into(features_.middleRows(j, window_), d_x, d_u);
  model_seconds_ += std::chrono::duration<double>(Clock::now() - start).count();
}

void ResidualPredictor::commit(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& dx,
                               const Eigen::Ref<const Eigen::VectorXd>& u) {
  set_current(x, dx);
  features_.row(window_).segment(layout_.u_column, nu_) = u.transpose();
  for (int r = 0; r < window_; ++r) features_.row(r) = features_.row(r + 1);
  current_known_ = false;
}

}  // namespace lbmpc
