#include "lbmpc/residual_model.hpp"

#include <stdexcept>
#include <string>

namespace lbmpc {

FeatureLayout FeatureLayout::of(const std::string& feature_set, int nx, int nu) {
  if (nx < 1 || nx > 64) throw std::invalid_argument("FeatureLayout: nx: expected 1..64, got " + std::to_string(nx));
  if (nu < 1 || nu > 64) throw std::invalid_argument("FeatureLayout: nu: expected 1..64, got " + std::to_string(nu));
  FeatureLayout layout;
  layout.feature_set = feature_set;
  layout.nx = nx;
  layout.nu = nu;
  if (feature_set == "paper") {
    layout.x_column = -1;
    layout.dx_column = 0;
  } else if (feature_set == "state") {
    layout.x_column = 0;
    layout.dx_column = nx;
  } else {
    throw std::invalid_argument("FeatureLayout: feature_set: expected \"paper\" or \"state\", got \"" + feature_set +
                                "\"");
  }
  layout.u_column = layout.dx_column + nx;
  layout.width = layout.u_column + nu;
  return layout;
}

int ResidualModel::predict_horizon_stage(int stage, int count, const Eigen::Ref<const Eigen::MatrixXd>& rows,
                                         Eigen::Ref<Eigen::MatrixXd> outputs, int /*history_rows*/) {
  const int p = info().window, finished = stage - p + 1;
  if (finished < 0 || finished >= count) return -1;
  predict_into(rows.middleRows(finished, p), outputs.col(finished));
  return finished;
}

void ResidualModel::row_jacobian_into(const Eigen::Ref<const Eigen::MatrixXd>&, Eigen::Ref<Eigen::MatrixXd>,
                                      Eigen::Ref<Eigen::MatrixXd>) {
  throw std::logic_error("ResidualModel.row_jacobian_into: this model has no exact derivatives (has_row_jacobian())");
}

}  // namespace lbmpc
