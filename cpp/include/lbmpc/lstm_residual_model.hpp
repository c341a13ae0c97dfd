#pragma once
#include <memory>

#include "lbmpc/lstm.hpp"
#include "lbmpc/residual_model.hpp"

namespace lbmpc {

/// The residual LSTM as a ResidualModel: the Lstm's constant model (shared, not copied) and a workspace of its own
/// with `threads` threads (the caller and threads - 1 pinned workers, LstmWorkspace).
class LstmResidualModel : public ResidualModel {
 public:
  /// threads: LstmLimits (std::invalid_argument naming `threads_field`).
  explicit LstmResidualModel(const Lstm& lstm, int threads = 1, const char* threads_field = "lstm_threads");
  const ResidualModelInfo& info() const override { return info_; }
  void predict_into(const Eigen::Ref<const Eigen::MatrixXd>& window, Eigen::Ref<Eigen::VectorXd> out) override {
    workspace_.predict_into(window, out);
  }
  /// The LSTM's wavefront: every window that reads row `stage` advances at once.
  int predict_horizon_stage(int stage, int count, const Eigen::Ref<const Eigen::MatrixXd>& rows,
                            Eigen::Ref<Eigen::MatrixXd> outputs, int history_rows) override {
    return workspace_.predict_horizon_stage(stage, count, rows, outputs, history_rows);
  }
  const LstmWorkspace& workspace() const { return workspace_; }

 private:
  LstmWorkspace workspace_;
  ResidualModelInfo info_;
};

}  // namespace lbmpc
