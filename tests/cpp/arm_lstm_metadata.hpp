#pragma once
// Metadata of a residual LSTM that fits an arm (p = 5, 2 layers, dt = 0.01 s), for Lstm::random in tests.
#include "lbmpc/arm.hpp"
#include "lbmpc/lstm.hpp"

inline lbmpc::LstmMetadata arm_lstm_metadata(const lbmpc::FlexibleArm& arm, const char* feature_set, int hidden) {
  lbmpc::LstmMetadata meta;
  meta.feature_set = feature_set;
  meta.nx = arm.nx();
  meta.window = 5;
  meta.hidden = hidden;
  meta.layers = 2;
  meta.dt = 0.01;
  meta.nominal_fingerprint = arm.params().fingerprint();
  return meta;
}
