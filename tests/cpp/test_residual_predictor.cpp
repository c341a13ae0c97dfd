// The autoregressive residual predictor: which rows each window holds, and the fit checks of the model.
#include <gtest/gtest.h>

#include <initializer_list>
#include <memory>
#include <stdexcept>
#include <vector>

#include "lbmpc/lstm.hpp"
#include "lbmpc/lstm_residual_model.hpp"
#include "lbmpc/residual_predictor.hpp"

namespace {

using lbmpc::ResidualModel;
using lbmpc::ResidualModelInfo;
using lbmpc::ResidualPredictor;

/// Records every window it sees; predicts dx = (sum of the window's last row) * ones.
class RecordingModel : public ResidualModel {
 public:
  explicit RecordingModel(ResidualModelInfo info, std::vector<Eigen::MatrixXd>* seen) : info_(std::move(info)), seen_(seen) {}
  const ResidualModelInfo& info() const override { return info_; }
  void predict_into(const Eigen::Ref<const Eigen::MatrixXd>& window, Eigen::Ref<Eigen::VectorXd> out) override {
    seen_->push_back(window);
    out.setConstant(window.row(window.rows() - 1).sum());
  }

 private:
  ResidualModelInfo info_;
  std::vector<Eigen::MatrixXd>* seen_;
};

Eigen::VectorXd values(std::initializer_list<double> v) {
  Eigen::VectorXd out(static_cast<Eigen::Index>(v.size()));
  Eigen::Index i = 0;
  for (double value : v) out(i++) = value;
  return out;
}

ResidualModelInfo info_for(const std::string& features, int nx, int nu, int window) {
  ResidualModelInfo info;
  info.feature_set = features;
  info.window = window;
  info.n_in = (features == "state" ? 2 * nx : nx) + nu;
  info.n_out = nx;
  info.dt = 0.01;
  info.nominal_fingerprint = "abc";
  return info;
}

TEST(ResidualPredictor, WindowsHoldHistoryThenPredictions) {
  const int nx = 3, nu = 2, H = 4, p = 3;
  std::vector<Eigen::MatrixXd> seen;
  ResidualPredictor predictor(std::make_unique<RecordingModel>(info_for("state", nx, nu, p), &seen), nx, nu, 0.01, H,
                              "abc", false);
  const Eigen::VectorXd x0 = values({1.0, 2.0, 3.0});
  const Eigen::Vector2d u_prev(0.5, -0.5);
  predictor.reset(x0, u_prev);

  // Sample 0: measured x, dx; stages predict autoregressively.
  const Eigen::VectorXd x = values({1.1, 2.1, 3.1}), dx = values({0.01, 0.02, 0.03});
  predictor.begin_sample(x, dx, false);
  Eigen::VectorXd out(nx);
  std::vector<Eigen::VectorXd> predictions;
  for (int l = 0; l < H; ++l) {
    const Eigen::VectorXd x_l = x + Eigen::VectorXd::Constant(nx, l);
    const Eigen::Vector2d u_l(l, -l);
    predictor.predict_stage(l, x_l, u_l, out);
    predictions.push_back(out);
  }
  ASSERT_EQ(seen.size(), static_cast<std::size_t>(H));
  // Window 0: two rest rows [x0, 0, u_prev], then [x, dx, u_0].
  Eigen::RowVectorXd rest(2 * nx + nu), now(2 * nx + nu);
  rest << x0.transpose(), Eigen::RowVectorXd::Zero(nx), u_prev.transpose();
  now << x.transpose(), dx.transpose(), 0.0, 0.0;
  EXPECT_EQ(seen[0].row(0), rest);
  EXPECT_EQ(seen[0].row(1), rest);
  EXPECT_EQ(seen[0].row(2), now);
  // Window 2 ends with the row of stage 2: predicted x, the prediction of stage 1 as dx, u_2.
  Eigen::RowVectorXd stage2(2 * nx + nu);
  stage2 << (x + Eigen::VectorXd::Constant(nx, 2.0)).transpose(), predictions[1].transpose(), 2.0, -2.0;
  EXPECT_EQ(seen[2].row(2), stage2);
  EXPECT_EQ(seen[2].row(1).segment(nx, nx), predictions[0].transpose());

  // Commit the applied input; the next sample's history ends with the completed row of sample 0.
  const Eigen::Vector2d applied(0.7, -0.2);
  predictor.commit(applied);
  const Eigen::VectorXd x1 = values({1.2, 2.2, 3.2}), dx1 = values({-0.01, 0.0, 0.01});
  predictor.begin_sample(x1, dx1, true);
  predictor.predict_stage(0, x1, Eigen::Vector2d(0.0, 0.0), out);
  Eigen::RowVectorXd completed(2 * nx + nu);
  completed << x.transpose(), dx.transpose(), applied.transpose();
  EXPECT_EQ(seen.back().row(0), rest);
  EXPECT_EQ(seen.back().row(1), completed);
  EXPECT_EQ(seen.back().row(2).head(2 * nx), (Eigen::RowVectorXd(2 * nx) << x1.transpose(), dx1.transpose()).finished());
}

TEST(ResidualPredictor, PaperFeaturesAreResidualAndInput) {
  const int nx = 2, nu = 2, H = 2, p = 1;
  std::vector<Eigen::MatrixXd> seen;
  ResidualPredictor predictor(std::make_unique<RecordingModel>(info_for("paper", nx, nu, p), &seen), nx, nu, 0.01, H,
                              "abc", false);
  predictor.reset(Eigen::Vector2d(5.0, 5.0), Eigen::Vector2d(1.0, 2.0));
  predictor.begin_sample(Eigen::Vector2d(9.0, 9.0), Eigen::Vector2d(0.1, 0.2), false);
  Eigen::VectorXd out(nx);
  predictor.predict_stage(0, Eigen::Vector2d(9.0, 9.0), Eigen::Vector2d(3.0, 4.0), out);
  EXPECT_EQ(seen[0], (Eigen::MatrixXd(1, 4) << 0.1, 0.2, 3.0, 4.0).finished());
  EXPECT_DOUBLE_EQ(out(0), 7.3);
}

TEST(ResidualPredictor, RejectsModelsThatDoNotFit) {
  const int nx = 8, nu = 2, H = 5;
  std::vector<Eigen::MatrixXd> seen;
  auto make = [&](ResidualModelInfo info) { return std::make_unique<RecordingModel>(std::move(info), &seen); };
  auto good = info_for("paper", nx, nu, 5);
  auto expect_message = [&](ResidualModelInfo info, bool allow, const std::string& fragment) {
    try {
      ResidualPredictor(make(std::move(info)), nx, nu, 0.01, H, "abc", allow);
      ADD_FAILURE() << "expected std::invalid_argument containing " << fragment;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
    }
  };
  auto bad = good;
  bad.n_out = 6;
  expect_message(bad, true, "n_out");
  bad = good;
  bad.feature_set = "other";
  expect_message(bad, true, "feature_set");
  bad = good;
  bad.n_in = 18;
  expect_message(bad, true, "n_in");
  bad = good;
  bad.dt = 0.02;
  expect_message(bad, true, "dt");
  bad = good;
  bad.nominal_fingerprint = "def";
  expect_message(bad, false, "fingerprint");
  EXPECT_NO_THROW(ResidualPredictor(make(bad), nx, nu, 0.01, H, "abc", true));
}

}  // namespace

TEST(ResidualPredictor, HorizonAtOnceEqualsStageByStage) {
  const int nx = 2, nu = 2, H = 5, p = 3;
  std::vector<Eigen::MatrixXd> seen_stages, seen_horizon;
  ResidualPredictor by_stage(std::make_unique<RecordingModel>(info_for("paper", nx, nu, p), &seen_stages), nx, nu,
                             0.01, H, "abc", false);
  ResidualPredictor at_once(std::make_unique<RecordingModel>(info_for("paper", nx, nu, p), &seen_horizon), nx, nu,
                            0.01, H, "abc", false);
  Eigen::MatrixXd u_guess(nu, H);
  for (int l = 0; l < H; ++l) u_guess.col(l) << 0.1 * l, -0.3 + 0.05 * l;
  for (ResidualPredictor* predictor : {&by_stage, &at_once}) {
    predictor->reset(Eigen::Vector2d(1.0, 2.0), Eigen::Vector2d(0.2, -0.1));
    predictor->begin_sample(Eigen::Vector2d(1.5, 2.5), Eigen::Vector2d(0.01, -0.02), false);
  }
  Eigen::VectorXd out(nx);
  Eigen::MatrixXd stage_outputs(nx, H);
  for (int l = 0; l < H; ++l) {
    by_stage.predict_stage(l, Eigen::Vector2d(9.0, 9.0), u_guess.col(l), out);
    stage_outputs.col(l) = out;
  }
  at_once.predict_horizon(u_guess);
  EXPECT_EQ(at_once.horizon_residuals(), stage_outputs);
  ASSERT_EQ(seen_horizon.size(), seen_stages.size());
  for (std::size_t i = 0; i < seen_stages.size(); ++i) EXPECT_EQ(seen_horizon[i], seen_stages[i]) << "window " << i;
  // The predictions feed the next windows: the residual column of window 2's last row is stage 1's output.
  EXPECT_EQ(seen_horizon[2].row(p - 1).head(nx), stage_outputs.col(1).transpose());
}

// The horizon of the "state" features stage by stage (the controller's order: a window's residual, then the next
// predicted state into its row) against predict_stage, with a made-up linear step x_{l+1} = 0.5 x_l + B u_l + dx_l.
// Returns the residuals of both flows (nx x H each).
std::pair<Eigen::MatrixXd, Eigen::MatrixXd> state_feature_horizons(ResidualPredictor& by_stage,
                                                                   ResidualPredictor& by_wave, int nx, int H) {
  const int nu = 2;
  Eigen::MatrixXd u_guess(nu, H), gain = Eigen::MatrixXd::Constant(nx, nu, 0.1);
  for (int l = 0; l < H; ++l) u_guess.col(l) << 0.1 * l, -0.3 + 0.05 * l;
  const Eigen::VectorXd x0 = Eigen::VectorXd::LinSpaced(nx, 0.5, 1.5);
  for (ResidualPredictor* predictor : {&by_stage, &by_wave}) {
    predictor->reset(x0, Eigen::Vector2d(0.2, -0.1));
    predictor->begin_sample(x0 * 1.1, Eigen::VectorXd::Constant(nx, 0.01), true);
  }
  Eigen::MatrixXd stage_outputs(nx, H);
  Eigen::VectorXd x = x0 * 1.1, out(nx);
  for (int l = 0; l < H; ++l) {
    by_stage.predict_stage(l, x, u_guess.col(l), out);
    stage_outputs.col(l) = out;
    x = 0.5 * x + gain * u_guess.col(l) + out;
  }
  by_wave.begin_horizon(u_guess);
  x = x0 * 1.1;
  int finished = 0;
  for (int stage = 0; stage < by_wave.horizon_stages(); ++stage) {
    const int l = by_wave.advance_horizon(stage);
    if (l < 0) continue;
    EXPECT_EQ(l, finished++);
    x = 0.5 * x + gain * u_guess.col(l) + by_wave.horizon_residuals().col(l);
    by_wave.set_predicted_state(l + 1, x);
  }
  EXPECT_EQ(finished, H);
  return {stage_outputs, by_wave.horizon_residuals()};
}

TEST(ResidualPredictor, StateFeatureStagesEqualStageByStage) {
  const int nx = 2, nu = 2, H = 6, p = 3;
  std::vector<Eigen::MatrixXd> seen_stages, seen_wave;
  ResidualPredictor by_stage(std::make_unique<RecordingModel>(info_for("state", nx, nu, p), &seen_stages), nx, nu,
                             0.01, H, "abc", false);
  ResidualPredictor by_wave(std::make_unique<RecordingModel>(info_for("state", nx, nu, p), &seen_wave), nx, nu, 0.01,
                            H, "abc", false);
  const auto [expected, got] = state_feature_horizons(by_stage, by_wave, nx, H);
  EXPECT_EQ(got, expected);
  ASSERT_EQ(seen_wave.size(), seen_stages.size());
  for (std::size_t i = 0; i < seen_stages.size(); ++i) EXPECT_EQ(seen_wave[i], seen_stages[i]) << "window " << i;
}

TEST(ResidualPredictor, StateFeatureWavefrontOfALargeLstmEqualsStageByStage) {
  const int nx = 4, nu = 2, H = 10;
  lbmpc::LstmMetadata meta;
  meta.feature_set = "state";
  meta.nx = nx;
  meta.window = 5;
  meta.hidden = 256;
  meta.layers = 2;
  meta.nominal_fingerprint = "abc";
  const lbmpc::Lstm lstm = lbmpc::Lstm::random(meta, 9, 0.1);
  ASSERT_TRUE(lstm.uses_wavefront());
  ResidualPredictor by_stage(std::make_unique<lbmpc::LstmResidualModel>(lstm), nx, nu, 0.01, H, "abc", false);
  ResidualPredictor by_wave(std::make_unique<lbmpc::LstmResidualModel>(lstm), nx, nu, 0.01, H, "abc", false);
  const auto [expected, got] = state_feature_horizons(by_stage, by_wave, nx, H);
  EXPECT_LE((got - expected).cwiseAbs().maxCoeff(), 2e-5 * expected.cwiseAbs().maxCoeff());
  EXPECT_GT(expected.cwiseAbs().maxCoeff(), 1e-3);
}

TEST(ResidualPredictor, HorizonAtOnceRejectsStateFeatures) {
  const int nx = 2, nu = 2, H = 3, p = 2;
  std::vector<Eigen::MatrixXd> seen;
  ResidualPredictor predictor(std::make_unique<RecordingModel>(info_for("state", nx, nu, p), &seen), nx, nu, 0.01, H,
                              "abc", false);
  predictor.reset(Eigen::Vector2d(1.0, 2.0), Eigen::Vector2d(0.0, 0.0));
  EXPECT_THROW(predictor.predict_horizon(Eigen::MatrixXd::Zero(nu, H)), std::logic_error);
}
