#include "lbmpc/residual_predictor.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

namespace lbmpc {

namespace {
[[noreturn]] void reject(const std::string& what) { throw std::invalid_argument("lstm: " + what); }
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
  features_ = Eigen::MatrixXd::Zero(window_ - 1 + horizon, info.n_in);
  horizon_residuals_ = Eigen::MatrixXd::Zero(nx, horizon);
}

void ResidualPredictor::reset(const Eigen::Ref<const Eigen::VectorXd>& x0, const Eigen::Ref<const Eigen::VectorXd>& u_prev) {
  for (int r = 0; r < features_.rows(); ++r) {
    if (uses_state_) features_.row(r).segment(layout_.x_column, nx_) = x0.transpose();
    features_.row(r).segment(layout_.dx_column, nx_).setZero();
    features_.row(r).segment(layout_.u_column, nu_) = u_prev.transpose();
  }
}

void ResidualPredictor::begin_sample(const Eigen::Ref<const Eigen::VectorXd>& x,
                                     const Eigen::Ref<const Eigen::VectorXd>& dx, bool shift_history) {
  const int current = window_ - 1;
  if (shift_history) {
    for (int r = 0; r < current; ++r) features_.row(r) = features_.row(r + 1);
  }
  if (uses_state_) features_.row(current).segment(layout_.x_column, nx_) = x.transpose();
  features_.row(current).segment(layout_.dx_column, nx_) = dx.transpose();
}

void ResidualPredictor::predict_stage(int l, const Eigen::Ref<const Eigen::VectorXd>& x,
                                      const Eigen::Ref<const Eigen::VectorXd>& u, Eigen::Ref<Eigen::VectorXd> dx_next) {
  if (l > 0 && uses_state_) features_.row(window_ - 1 + l).segment(layout_.x_column, nx_) = x.transpose();
  predict_window(l, u, dx_next);
}

void ResidualPredictor::predict_window(int l, const Eigen::Ref<const Eigen::VectorXd>& u,
                                       Eigen::Ref<Eigen::VectorXd> dx_next) {
  const int row = window_ - 1 + l;
  features_.row(row).segment(layout_.u_column, nu_) = u.transpose();
  model_->predict_into(features_.middleRows(l, window_), dx_next);
  if (l + 1 < horizon_) features_.row(row + 1).segment(layout_.dx_column, nx_) = dx_next.transpose();
}

void ResidualPredictor::predict_horizon(const Eigen::Ref<const Eigen::MatrixXd>& u_guess) {
  if (uses_state_) throw std::logic_error("ResidualPredictor.predict_horizon: needs the \"paper\" features");
  begin_horizon(u_guess);
  for (int stage = 0; stage < horizon_stages(); ++stage) advance_horizon(stage);
}

void ResidualPredictor::begin_horizon(const Eigen::Ref<const Eigen::MatrixXd>& u_guess) {
  for (int l = 0; l < horizon_; ++l) features_.row(window_ - 1 + l).segment(layout_.u_column, nu_) = u_guess.col(l).transpose();
}

int ResidualPredictor::advance_horizon(int stage) {
  const int l = model_->predict_horizon_stage(stage, horizon_, features_, horizon_residuals_);
  if (l >= 0 && l + 1 < horizon_) {
    features_.row(window_ + l).segment(layout_.dx_column, nx_) = horizon_residuals_.col(l).transpose();
  }
  return l;
}

void ResidualPredictor::set_predicted_state(int l, const Eigen::Ref<const Eigen::VectorXd>& x) {
  if (uses_state_ && l >= 1 && l < horizon_) features_.row(window_ - 1 + l).segment(layout_.x_column, nx_) = x.transpose();
}

void ResidualPredictor::commit(const Eigen::Ref<const Eigen::VectorXd>& u_applied) {
  features_.row(window_ - 1).segment(layout_.u_column, nu_) = u_applied.transpose();
}

}  // namespace lbmpc
