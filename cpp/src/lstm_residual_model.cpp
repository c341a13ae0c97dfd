#include "lbmpc/lstm_residual_model.hpp"

namespace lbmpc {

LstmResidualModel::LstmResidualModel(const Lstm& lstm, int threads, const char* threads_field)
    : workspace_(lstm.model(), threads, threads_field) {
  const LstmMetadata& meta = lstm.metadata();
  info_.feature_set = meta.feature_set;
  info_.window = meta.window;
  info_.n_in = lstm.n_in();
  info_.n_out = lstm.n_out();
  info_.dt = meta.dt;
  info_.nominal_fingerprint = meta.nominal_fingerprint;
}

}  // namespace lbmpc
