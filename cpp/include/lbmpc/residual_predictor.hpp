#pragma once
#include "lbmpc/eigen_abi.hpp"
#include <Eigen/Core>
#include <memory>
#include <string>

#include "lbmpc/lstm.hpp"

namespace lbmpc {

/// Description of a learned one-step residual model (the fields of the exported LSTM metadata it needs).
struct ResidualModelInfo {
  std::string feature_set;          ///< "paper": rows [dx, u]; "state": rows [x, dx, u]
  int window = 0;                   ///< p, rows per prediction
  int n_in = 0;                     ///< feature columns
  int n_out = 0;                    ///< outputs (= nx: the residual dx)
  double dt = 0.0;                  ///< sampling time it was trained at [s]
  std::string nominal_fingerprint;  ///< ArmParams::fingerprint() of the nominal model it corrects
};

/// A learned residual model: a window of raw feature rows (p x n_in, oldest first) -> the raw residual dx
/// of the next sample (n_out). predict_into must not allocate.
class ResidualModel {
 public:
  virtual ~ResidualModel() = default;
  virtual const ResidualModelInfo& info() const = 0;
  virtual void predict_into(const Eigen::Ref<const Eigen::MatrixXd>& window, Eigen::Ref<Eigen::VectorXd> out) = 0;
  /// Stage `stage` (0 .. count+p-2, called in order) of `count` autoregressive windows over `rows` (window l =
  /// rows l .. l+p-1; rows 0 .. stage are final): returns the window that finished, stage - p + 1, with its output
  /// in outputs.col of it (n_out x count), or -1. The default predicts that window with predict_into; a model may
  /// instead advance every window that reads row `stage` at once (the LSTM's wavefront). Must not allocate.
  virtual int predict_horizon_stage(int stage, int count, const Eigen::Ref<const Eigen::MatrixXd>& rows,
                                    Eigen::Ref<Eigen::MatrixXd> outputs);
};

/// The residual LSTM (lbmpc::Lstm, its own copy of the weights and buffers) as a ResidualModel.
class LstmResidualModel : public ResidualModel {
 public:
  explicit LstmResidualModel(const Lstm& lstm);
  const ResidualModelInfo& info() const override { return info_; }
  void predict_into(const Eigen::Ref<const Eigen::MatrixXd>& window, Eigen::Ref<Eigen::VectorXd> out) override {
    lstm_.predict_into(window, out);
  }
  /// The Lstm's own stages (a wavefront over the windows for a model too large for the cache).
  int predict_horizon_stage(int stage, int count, const Eigen::Ref<const Eigen::MatrixXd>& rows,
                            Eigen::Ref<Eigen::MatrixXd> outputs) override {
    return lstm_.predict_horizon_stage(stage, count, rows, outputs);
  }

 private:
  Lstm lstm_;
  ResidualModelInfo info_;
};

/// Autoregressive residual prediction over the horizon (paper eq. 17-18, Remark 1). Keeps one feature matrix
/// of p - 1 + H rows: rows 0..p-2 hold the measured history (samples k-p+1 .. k-1), row p-1+l the sample k+l
/// of the prediction. Windows are passed to the model as row blocks of that matrix (no copies, no allocation).
class ResidualPredictor {
 public:
  /// Checks that the model fits: n_out == nx, known feature set with n_in == nx + nu ("paper") or 2 nx + nu
  /// ("state"), window >= 1, dt equal to `dt` (1e-12 relative), fingerprint equal to `nominal_fingerprint`
  /// unless allow_fingerprint_mismatch. Throws std::invalid_argument naming what does not fit.
  ResidualPredictor(std::unique_ptr<ResidualModel> model, int nx, int nu, double dt, int horizon,
                    const std::string& nominal_fingerprint, bool allow_fingerprint_mismatch);

  int window() const { return window_; }
  bool uses_state() const { return uses_state_; }
  const ResidualModelInfo& model_info() const { return model_->info(); }

  /// Fills the history with the rest rows [x0, 0, u_prev] (no measured residual yet).
  void reset(const Eigen::Ref<const Eigen::VectorXd>& x0, const Eigen::Ref<const Eigen::VectorXd>& u_prev);
  /// Starts sample k with the measured state x_k and residual dx_k = x_k - f_nom(x_{k-1}, u_{k-1}):
  /// the row of sample k-1 (completed by commit) moves into the history.
  void begin_sample(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& dx,
                    bool shift_history);
  /// Predicts dx_{k+l+1} (nx) from the window ending at sample k+l, whose row gets the predicted state x_{k+l}
  /// (used by the "state" features; l = 0 keeps the measured x_k) and the guessed input u_{k+l}. For l >= 1 the
  /// row's dx is the prediction of stage l-1. Call for l = 0, 1, .., H-1 in order.
  void predict_stage(int l, const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& u,
                     Eigen::Ref<Eigen::VectorXd> dx_next);
  /// All H stages at once, for the "paper" features only (their windows do not depend on the predicted states):
  /// the same calls as predict_stage for l = 0 .. H-1 with the guessed inputs u_guess (nu x H), results in
  /// horizon_residuals() (nx x H, column l = dx_{k+l+1}), through the model's predict_horizon_stage (the LSTM
  /// batches the windows when it is large). Running the H windows back to back, before the linearization,
  /// keeps a large model's weights from evicting the controller's data H times per step.
  /// Throws std::logic_error for the "state" features.
  void predict_horizon(const Eigen::Ref<const Eigen::MatrixXd>& u_guess);
  /// The horizon stage by stage, for either feature set: begin_horizon puts the guessed inputs u_guess (nu x H) into
  /// their rows; advance_horizon(s) for s = 0 .. H+p-2 runs stage s of the model and returns the stage l whose
  /// residual dx_{k+l+1} it finished (in horizon_residuals().col(l), and passed on to the next row) or -1; before
  /// the stage that reads row p-1+l (l >= 1), set_predicted_state(l, x_{k+l}) must have filled its state ("state"
  /// features; ignored for "paper"). set_predicted_state(l + 1, ..) may be called right after stage l finished.
  void begin_horizon(const Eigen::Ref<const Eigen::MatrixXd>& u_guess);
  int advance_horizon(int stage);
  void set_predicted_state(int l, const Eigen::Ref<const Eigen::VectorXd>& x);
  int horizon_stages() const { return horizon_ + window_ - 1; }  ///< H + p - 1
  const Eigen::MatrixXd& horizon_residuals() const { return horizon_residuals_; }  ///< nx x H
  /// Records the input applied at sample k in its row (it enters the history at the next begin_sample).
  void commit(const Eigen::Ref<const Eigen::VectorXd>& u_applied);

  const Eigen::MatrixXd& features() const { return features_; }  ///< (p - 1 + H) x n_in

 private:
  /// The part of predict_stage after the state columns: input u_{k+l} into its row, predict, pass dx on.
  void predict_window(int l, const Eigen::Ref<const Eigen::VectorXd>& u, Eigen::Ref<Eigen::VectorXd> dx_next);

  std::unique_ptr<ResidualModel> model_;
  int nx_, nu_, horizon_, window_;
  bool uses_state_;
  int dx_column_, u_column_;
  Eigen::MatrixXd features_;
  Eigen::MatrixXd horizon_residuals_;
};

}  // namespace lbmpc
