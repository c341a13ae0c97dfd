// The residual-model contract: the feature layout of each set, written out by hand, and its errors.
#include <gtest/gtest.h>

#include <stdexcept>
#include <string>

#include "lbmpc/residual_model.hpp"

namespace {

using lbmpc::FeatureLayout;

TEST(FeatureLayout, PaperRowsAreResidualThenInput) {
  const FeatureLayout l = FeatureLayout::of("paper", 8, 2);
  EXPECT_FALSE(l.has_state());
  EXPECT_EQ(l.x_column, -1);
  EXPECT_EQ(l.dx_column, 0);
  EXPECT_EQ(l.u_column, 8);
  EXPECT_EQ(l.width, 10);
}

TEST(FeatureLayout, StateRowsAreStateResidualInput) {
  const FeatureLayout l = FeatureLayout::of("state", 6, 3);
  EXPECT_TRUE(l.has_state());
  EXPECT_EQ(l.x_column, 0);
  EXPECT_EQ(l.dx_column, 6);
  EXPECT_EQ(l.u_column, 12);
  EXPECT_EQ(l.width, 15);
}

TEST(FeatureLayout, BadArgumentsNameThemselves) {
  const auto message = [](const std::string& set, int nx, int nu) {
    try {
      FeatureLayout::of(set, nx, nu);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message("everything", 8, 2).find("feature_set: expected \"paper\" or \"state\", got \"everything\""),
            std::string::npos);
  EXPECT_NE(message("paper", 0, 2).find("nx: expected 1..64, got 0"), std::string::npos);
  EXPECT_NE(message("state", 8, 65).find("nu: expected 1..64, got 65"), std::string::npos);
}

/// A model without derivatives: the default row_jacobian_into refuses.
class Constant : public lbmpc::ResidualModel {
 public:
  const lbmpc::ResidualModelInfo& info() const override { return info_; }
  void predict_into(const Eigen::Ref<const Eigen::MatrixXd>&, Eigen::Ref<Eigen::VectorXd> out) override {
    out.setOnes();
  }

 private:
  lbmpc::ResidualModelInfo info_;
};

TEST(ResidualModel, WithoutDerivativesRowJacobianThrows) {
  Constant model;
  EXPECT_FALSE(model.has_row_jacobian());
  Eigen::MatrixXd window = Eigen::MatrixXd::Zero(1, 18), d_x(8, 8), d_u(8, 2);
  EXPECT_THROW(model.row_jacobian_into(window, d_x, d_u), std::logic_error);
}

}  // namespace
