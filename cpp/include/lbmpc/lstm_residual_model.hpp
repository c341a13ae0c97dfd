#pragma once
#include "lbmpc/lstm.hpp"
#include "lbmpc/residual_model.hpp"

namespace lbmpc {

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

}  // namespace lbmpc
