// The autoregressive residual predictor: which rows each window holds (against windows built by hand), the
// measured and the predicted current sample, the history after commit, and the fit checks of the model.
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

/// The horizon of one sample built by hand, independently of the predictor: `rows` (p + H rows, the history and the
/// current row filled in, the current row's residual too when `known`), the guessed inputs (nu x H) and, for the
/// "state" features, the made-up step x_{j+1} = 0.5 x_j + gain u_j + dx_{j+1} from x_k (the current row's state
/// when known). Calls predict(window) for the windows first .. H in order; returns the outputs (nx x (H + 1)).
template <class Predict>
Eigen::MatrixXd horizon_by_hand(Eigen::MatrixXd rows, const lbmpc::FeatureLayout& layout, int p, bool known,
                                const Eigen::MatrixXd& u_guess, const Eigen::VectorXd& x_nominal, Predict predict) {
  const int nx = layout.nx, H = static_cast<int>(u_guess.cols());
  Eigen::MatrixXd outputs = Eigen::MatrixXd::Zero(nx, H + 1);
  for (int l = 0; l < H; ++l) rows.row(p + l).segment(layout.u_column, layout.nu) = u_guess.col(l).transpose();
  Eigen::VectorXd x = x_nominal;
  for (int j = known ? 1 : 0; j <= H; ++j) {
    outputs.col(j) = predict(Eigen::MatrixXd(rows.middleRows(j, p)));
    if (j == 0) x += outputs.col(0);  // the predicted current state
    if (j > 0) x = 0.5 * x + Eigen::MatrixXd::Constant(nx, layout.nu, 0.1) * u_guess.col(j - 1) + outputs.col(j);
    if (j < H) {
      rows.row(p + j).segment(layout.dx_column, nx) = outputs.col(j).transpose();
      if (layout.has_state()) rows.row(p + j).segment(layout.x_column, nx) = x.transpose();
    }
  }
  return outputs;
}

/// The predictor's horizon in the controller's order, with the same made-up step (state features: each finished
/// window's state into its row before it is read). Returns residuals() (nx x (H + 1)).
Eigen::MatrixXd horizon_by_predictor(ResidualPredictor& predictor, const Eigen::MatrixXd& u_guess,
                                     const Eigen::VectorXd& x_nominal) {
  const int nx = static_cast<int>(x_nominal.size());
  Eigen::VectorXd x = x_nominal;
  predictor.begin_horizon(u_guess);
  int expected = predictor.first_window();
  for (int stage = 0; stage < predictor.horizon_stages(); ++stage) {
    const int j = predictor.advance_horizon(stage);
    if (j < 0) continue;
    EXPECT_EQ(j, expected++);
    if (j == 0) x += predictor.residuals().col(0);
    if (j > 0) x = 0.5 * x + Eigen::MatrixXd::Constant(nx, u_guess.rows(), 0.1) * u_guess.col(j - 1) + predictor.residuals().col(j);
    predictor.set_predicted_state(j, x);
  }
  EXPECT_EQ(expected, static_cast<int>(u_guess.cols()) + 1);
  return predictor.residuals();
}

Eigen::MatrixXd guessed_inputs(int nu, int H) {
  Eigen::MatrixXd u_guess(nu, H);
  for (int l = 0; l < H; ++l) u_guess.col(l) << 0.1 * l, -0.3 + 0.05 * l;
  return u_guess;
}

TEST(ResidualPredictor, MeasuredThenPredictedSampleWindowsMatchWindowsBuiltByHand) {
  const int nx = 3, nu = 2, H = 4, p = 3;
  const lbmpc::FeatureLayout layout = lbmpc::FeatureLayout::of("state", nx, nu);
  std::vector<Eigen::MatrixXd> seen;
  ResidualPredictor predictor(std::make_unique<RecordingModel>(info_for("state", nx, nu, p), &seen), nx, nu, 0.01, H,
                              "abc", false);
  const Eigen::VectorXd x0 = values({1.0, 2.0, 3.0});
  const Eigen::Vector2d u_prev(0.5, -0.5);
  predictor.reset(x0, u_prev);
  const auto sum_of_last_row = [](const Eigen::MatrixXd& w) {
    return Eigen::VectorXd::Constant(3, w.row(w.rows() - 1).sum()).eval();
  };
  Eigen::RowVectorXd rest(layout.width);
  rest << x0.transpose(), Eigen::RowVectorXd::Zero(nx), u_prev.transpose();

  // Sample 0, measured: windows 1..H over [rest x p, [x, dx, u_0], ...].
  const Eigen::VectorXd x = values({1.1, 2.1, 3.1}), dx = values({0.01, 0.02, 0.03});
  predictor.set_current(x, dx);
  ASSERT_TRUE(predictor.current_known());
  Eigen::MatrixXd rows = rest.replicate(p + H, 1);
  rows.row(p).head(2 * nx) << x.transpose(), dx.transpose();
  const Eigen::MatrixXd u_guess = guessed_inputs(nu, H);
  const Eigen::MatrixXd expected = horizon_by_hand(rows, layout, p, true, u_guess, x, sum_of_last_row);
  const std::size_t before = seen.size();
  const Eigen::MatrixXd got = horizon_by_predictor(predictor, u_guess, x);
  ASSERT_EQ(seen.size() - before, static_cast<std::size_t>(H));
  EXPECT_EQ(got.rightCols(H), expected.rightCols(H));
  Eigen::RowVectorXd now(layout.width);
  now << x.transpose(), dx.transpose(), u_guess.col(0).transpose();
  EXPECT_EQ(seen[before].row(0), rest);
  EXPECT_EQ(seen[before].row(p - 1), now);
  EXPECT_TRUE(predictor.residuals_finite());

  // Finish sample 0 with the applied input: sample 1 is predicted, window 0 reads the finished history only.
  const Eigen::Vector2d applied(0.7, -0.2);
  predictor.commit(x, dx, applied);
  EXPECT_FALSE(predictor.current_known());
  predictor.predict_current();
  Eigen::RowVectorXd completed(layout.width);
  completed << x.transpose(), dx.transpose(), applied.transpose();
  rows = rest.replicate(p + H, 1);
  rows.row(p - 1) = completed;
  const Eigen::VectorXd x1_nominal = values({1.2, 2.2, 3.2});
  const Eigen::MatrixXd expected1 = horizon_by_hand(rows, layout, p, false, u_guess, x1_nominal, sum_of_last_row);
  seen.clear();
  const Eigen::MatrixXd got1 = horizon_by_predictor(predictor, u_guess, x1_nominal);
  ASSERT_EQ(seen.size(), static_cast<std::size_t>(H + 1));
  EXPECT_EQ(got1, expected1);
  EXPECT_EQ(seen[0].row(p - 1), completed);  // window 0 ends at sample 0
  // Window 1 ends at sample 1: the predicted state x^_1 = nominal + window 0's residual, and that residual.
  Eigen::RowVectorXd predicted1(layout.width);
  predicted1 << (x1_nominal + expected1.col(0)).transpose(), expected1.col(0).transpose(), u_guess.col(0).transpose();
  EXPECT_EQ(seen[1].row(p - 1), predicted1);
  EXPECT_EQ(seen[1].row(p - 2), completed);
}

TEST(ResidualPredictor, PaperFeaturesAreResidualAndInput) {
  const int nx = 2, nu = 2, H = 2, p = 1;
  std::vector<Eigen::MatrixXd> seen;
  ResidualPredictor predictor(std::make_unique<RecordingModel>(info_for("paper", nx, nu, p), &seen), nx, nu, 0.01, H,
                              "abc", false);
  predictor.reset(Eigen::Vector2d(5.0, 5.0), Eigen::Vector2d(1.0, 2.0));
  predictor.set_current(Eigen::Vector2d(9.0, 9.0), Eigen::Vector2d(0.1, 0.2));
  predictor.predict_horizon((Eigen::MatrixXd(2, 2) << 3.0, 0.0, 4.0, 0.0).finished());
  EXPECT_EQ(seen[0], (Eigen::MatrixXd(1, 4) << 0.1, 0.2, 3.0, 4.0).finished());
  EXPECT_DOUBLE_EQ(predictor.residuals()(0, 1), 7.3);
  // Window 2 reads window 1's output as its residual.
  EXPECT_EQ(seen[1], (Eigen::MatrixXd(1, 4) << 7.3, 7.3, 0.0, 0.0).finished());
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

TEST(ResidualPredictor, PaperHorizonAtOnceMatchesWindowsBuiltByHand) {
  const int nx = 2, nu = 2, H = 5, p = 3;
  const lbmpc::FeatureLayout layout = lbmpc::FeatureLayout::of("paper", nx, nu);
  std::vector<Eigen::MatrixXd> seen;
  ResidualPredictor predictor(std::make_unique<RecordingModel>(info_for("paper", nx, nu, p), &seen), nx, nu, 0.01, H,
                              "abc", false);
  const auto model = [](const Eigen::MatrixXd& w) { return Eigen::VectorXd::Constant(2, w.row(w.rows() - 1).sum()).eval(); };
  const Eigen::MatrixXd u_guess = guessed_inputs(nu, H);
  predictor.reset(Eigen::Vector2d(1.0, 2.0), Eigen::Vector2d(0.2, -0.1));
  for (const bool known : {true, false}) {
    Eigen::MatrixXd rows = predictor.features();
    if (known) {
      predictor.set_current(Eigen::Vector2d(1.5, 2.5), Eigen::Vector2d(0.01, -0.02));
      rows = predictor.features();
    } else {
      predictor.commit(Eigen::Vector2d(1.5, 2.5), Eigen::Vector2d(0.01, -0.02), Eigen::Vector2d(0.3, 0.4));
      predictor.predict_current();
      rows = predictor.features();
    }
    const Eigen::MatrixXd expected = horizon_by_hand(rows, layout, p, known, u_guess, Eigen::Vector2d::Zero(), model);
    predictor.predict_horizon(u_guess);
    const int first = known ? 1 : 0;
    EXPECT_EQ(predictor.residuals().rightCols(H + 1 - first), expected.rightCols(H + 1 - first)) << "known " << known;
  }
}

TEST(ResidualPredictor, StateFeatureWavefrontOfALargeLstmMatchesWindowsBuiltByHand) {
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
  const lbmpc::FeatureLayout layout = lbmpc::FeatureLayout::of("state", nx, nu);
  ResidualPredictor predictor(std::make_unique<lbmpc::LstmResidualModel>(lstm), nx, nu, 0.01, H, "abc", false);
  lbmpc::Lstm reference = lstm;  // window by window through predict()
  const auto model = [&](const Eigen::MatrixXd& w) { return reference.predict(w); };
  const Eigen::VectorXd x0 = Eigen::VectorXd::LinSpaced(nx, 0.5, 1.5);
  const Eigen::MatrixXd u_guess = guessed_inputs(nu, H);
  predictor.reset(x0, Eigen::Vector2d(0.2, -0.1));
  predictor.commit(x0 * 1.1, Eigen::VectorXd::Constant(nx, 0.01), Eigen::Vector2d(0.3, -0.2));
  predictor.predict_current();
  const Eigen::MatrixXd expected =
      horizon_by_hand(predictor.features(), layout, meta.window, false, u_guess, x0 * 1.2, model);
  const Eigen::MatrixXd got = horizon_by_predictor(predictor, u_guess, x0 * 1.2);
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

}  // namespace
