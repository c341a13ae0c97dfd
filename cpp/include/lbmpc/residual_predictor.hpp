#pragma once
#include "lbmpc/eigen_abi.hpp"
#include <Eigen/Core>
#include <memory>
#include <string>

#include "lbmpc/residual_model.hpp"

namespace lbmpc {

/// Autoregressive residual prediction over the horizon (paper eq. 17-18, Remark 1) for the sample k being planned.
/// Keeps one feature matrix of p + H rows (FeatureLayout): rows 0..p-1 the finished samples k-p .. k-1 (measured
/// state and residual, applied input), row p+l the sample k+l (guessed input, predicted residual and state).
/// Window j = rows j .. j+p-1 ends at sample k+j-1 and predicts dx_{k+j}, j = 0..H: window 0 predicts the residual of
/// sample k itself from the finished history (needed when the plan is prepared before x_k is measured), windows
/// 1..H those of the H stages. Windows are passed to the model as row blocks of that matrix (no copies, no
/// allocation). The model's time is accumulated in model_seconds().
class ResidualPredictor {
 public:
  /// Checks that the model fits: n_out == nx, known feature set with n_in == nx + nu ("paper") or 2 nx + nu
  /// ("state"), window >= 1, dt equal to `dt` (1e-12 relative), fingerprint equal to `nominal_fingerprint`
  /// unless allow_fingerprint_mismatch. Throws std::invalid_argument naming what does not fit.
  ResidualPredictor(std::unique_ptr<ResidualModel> model, int nx, int nu, double dt, int horizon,
                    const std::string& nominal_fingerprint, bool allow_fingerprint_mismatch);

  int window() const { return window_; }
  int horizon() const { return horizon_; }
  bool uses_state() const { return uses_state_; }
  bool has_row_jacobian() const { return model_->has_row_jacobian(); }
  const ResidualModelInfo& model_info() const { return model_->info(); }

  /// Every row becomes the rest row [x0, 0, u_prev]; sample 0's residual is known (zero).
  void reset(const Eigen::Ref<const Eigen::VectorXd>& x0, const Eigen::Ref<const Eigen::VectorXd>& u_prev);
  /// Sample k's state x_k and residual dx_k are measured (its row holds them): the horizon runs windows 1..H.
  void set_current(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& dx);
  /// Sample k is not measured yet: the horizon runs windows 0..H, window 0's output is dx_k's prediction.
  void predict_current() { current_known_ = false; }
  bool current_known() const { return current_known_; }
  /// The first window the horizon runs: 1 if sample k is measured, else 0.
  int first_window() const { return current_known_ ? 1 : 0; }

  /// The horizon stage by stage, for either feature set: begin_horizon puts the guessed inputs u_guess (nu x H) into
  /// the rows of samples k .. k+H-1; advance_horizon(s) for s = 0 .. horizon_stages()-1 runs stage s of the model and
  /// returns the window j that finished (its output dx_{k+j} in residuals().col(j), and in the residual columns of
  /// row p+j) or -1. The "state" features need each row's state before the stage that reads it: call
  /// set_predicted_state(j, x_{k+j}) right after window j finished (for j = 0 only when sample k is predicted;
  /// ignored for "paper").
  void begin_horizon(const Eigen::Ref<const Eigen::MatrixXd>& u_guess);
  int horizon_stages() const { return horizon_ + 1 - first_window() + window_ - 1; }
  int advance_horizon(int stage);
  void set_predicted_state(int j, const Eigen::Ref<const Eigen::VectorXd>& x);
  /// All stages at once, for the "paper" features only (their windows do not depend on the predicted states):
  /// running the windows back to back keeps a large model's weights from evicting the caller's data per stage.
  /// Throws std::logic_error for the "state" features.
  void predict_horizon(const Eigen::Ref<const Eigen::MatrixXd>& u_guess);
  /// nx x (H + 1): column j = dx_{k+j} (column 0 only when sample k is predicted).
  const Eigen::MatrixXd& residuals() const { return residuals_; }
  /// Whether every residual of the last horizon is finite.
  bool residuals_finite() const { return residuals_.rightCols(horizon_ + 1 - first_window()).allFinite(); }
  /// d dx_{k+j} / d x_{k+j-1} (nx x nx) and d dx_{k+j} / d u_{k+j-1} (nx x nu) of window j (1..H) at its rows
  /// (ResidualModel::row_jacobian_into; requires has_row_jacobian()). Call once window j's rows are final.
  void row_jacobian(int j, Eigen::Ref<Eigen::MatrixXd> d_x, Eigen::Ref<Eigen::MatrixXd> d_u);

  /// Finishes sample k: its row [x_k, dx_k, u_k] (measured state and residual, applied input) joins the history and
  /// the oldest row leaves; sample k+1 becomes the current one, not yet measured.
  void commit(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& dx,
              const Eigen::Ref<const Eigen::VectorXd>& u);

  const Eigen::MatrixXd& features() const { return features_; }  ///< (p + H) x n_in
  double model_seconds() const { return model_seconds_; }  ///< time inside the model since the last clear [s]
  void clear_model_seconds() { model_seconds_ = 0.0; }

 private:
  std::unique_ptr<ResidualModel> model_;
  int nx_, nu_, horizon_, window_;
  bool uses_state_;
  bool current_known_ = true;
  FeatureLayout layout_;
  Eigen::MatrixXd features_;
  Eigen::MatrixXd residuals_;
  double model_seconds_ = 0.0;
};

}  // namespace lbmpc
