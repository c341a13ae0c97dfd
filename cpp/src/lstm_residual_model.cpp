#include "lbmpc/lstm_residual_model.hpp"

namespace lbmpc {

LstmResidualModel::LstmResidualModel(const Lstm& lstm) : lstm_(lstm) {
  const LstmMetadata& meta = lstm_.metadata();
  info_.feature_set = meta.feature_set;
  info_.window = meta.window;
  info_.n_in = lstm_.n_in();
  info_.n_out = lstm_.n_out();
  info_.dt = meta.dt;
  info_.nominal_fingerprint = meta.nominal_fingerprint;
}

}  // namespace lbmpc
