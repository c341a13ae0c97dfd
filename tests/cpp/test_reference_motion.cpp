// The reference-motion planner: its gradient against finite differences, stationarity (unconstrained) and the
// KKT conditions (box-constrained) of its solutions, exact bounds on paths too fast for the arm, equality with the
// unconstrained solution where no bound binds, known motions recovered, the LSTM fixed point a motion of the model.
#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <random>
#include <string>

#include "arm_lstm_metadata.hpp"
#include "lbmpc/arm.hpp"
#include "lbmpc/lstm.hpp"
#include "lbmpc/reference_motion.hpp"

namespace {

using lbmpc::ArmParams;
using lbmpc::FlexibleArm;
using lbmpc::ReferenceMotion;
using lbmpc::ReferenceMotionPlanner;
using lbmpc::ReferenceMotionSettings;

constexpr double kDt = 0.01;

/// The default task (lbmpc.reference.circle_reference): radius 0.2 m tangent to the outer edge at (2, 0), once
/// around with a quintic time scaling; samples at t = 0, dt, .., duration, as rows.
Eigen::MatrixXd circle(double duration) {
  const int steps = static_cast<int>(std::lround(duration / kDt));
  Eigen::MatrixXd path(steps + 1, 2);
  for (int k = 0; k <= steps; ++k) {
    const double tau = k * kDt / duration, s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
    const double angle = 2.0 * M_PI * s;
    path.row(k) << 1.8 + 0.2 * std::cos(angle), 0.2 * std::sin(angle);
  }
  return path;
}

/// Smooth inputs (rows u_0 .. u_{N-1}) from rest: three sines per joint, |u| <= 3.7 amplitude [N m].
Eigen::MatrixXd smooth_inputs(int n, unsigned seed, double amplitude = 2.0) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  Eigen::MatrixXd u = Eigen::MatrixXd::Zero(n, 2);
  for (int j = 0; j < 2; ++j) {
    for (int harmonic = 1; harmonic <= 3; ++harmonic) {
      const double a = amplitude * unit(rng) / harmonic, phase = M_PI * unit(rng);
      for (int k = 0; k < n; ++k) u(k, j) += a * (std::sin(2.0 * harmonic * k * kDt + phase) - std::sin(phase));
    }
  }
  return u;
}

/// Increments du_k = u_k - u_{k-1} (u_{-1} = u_prev) of inputs given as rows.
Eigen::MatrixXd increments_of(const Eigen::MatrixXd& inputs, const Eigen::Vector2d& u_prev) {
  Eigen::MatrixXd du(inputs.rows(), 2);
  for (int k = 0; k < inputs.rows(); ++k) {
    du.row(k) = inputs.row(k) - (k > 0 ? Eigen::RowVector2d(inputs.row(k - 1)) : Eigen::RowVector2d(u_prev));
  }
  return du;
}

/// A window-1 "state" model with exact row Jacobians: r_i = c sin(a_i . x + b_i . u) (independent of dx).
class SineStateModel : public lbmpc::ResidualModel {
 public:
  SineStateModel(const FlexibleArm& arm, double scale, unsigned seed) : nx_(arm.nx()), scale_(scale) {
    info_.feature_set = "state";
    info_.window = 1;
    info_.n_out = nx_;
    info_.n_in = 2 * nx_ + 2;
    info_.dt = kDt;
    info_.nominal_fingerprint = arm.params().fingerprint();
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> unit(-1.0, 1.0);
    a_ = Eigen::MatrixXd::NullaryExpr(nx_, nx_, [&]() { return unit(rng); });
    b_ = Eigen::MatrixXd::NullaryExpr(nx_, 2, [&]() { return 0.1 * unit(rng); });
  }
  const lbmpc::ResidualModelInfo& info() const override { return info_; }
  void predict_into(const Eigen::Ref<const Eigen::MatrixXd>& window, Eigen::Ref<Eigen::VectorXd> out) override {
    out = scale_ * phase(window).array().sin().matrix();
  }
  bool has_row_jacobian() const override { return true; }
  void row_jacobian_into(const Eigen::Ref<const Eigen::MatrixXd>& window, Eigen::Ref<Eigen::MatrixXd> d_x,
                         Eigen::Ref<Eigen::MatrixXd> d_u) override {
    const Eigen::VectorXd slope = scale_ * phase(window).array().cos().matrix();
    d_x = slope.asDiagonal() * a_;
    d_u = slope.asDiagonal() * b_;
  }

 private:
  Eigen::VectorXd phase(const Eigen::Ref<const Eigen::MatrixXd>& window) const {
    const Eigen::VectorXd x = window.row(0).head(nx_).transpose(), u = window.row(0).tail(2).transpose();
    return a_ * x + b_ * u;
  }
  int nx_;
  double scale_;
  Eigen::MatrixXd a_, b_;
  lbmpc::ResidualModelInfo info_;
};

/// The states of `inputs` (rows) simulated from x0 with the residuals r_k added (rows; empty: none).
Eigen::MatrixXd simulate(const FlexibleArm& arm, const Eigen::VectorXd& x0, const Eigen::MatrixXd& inputs, int n,
                         const Eigen::MatrixXd& residuals = Eigen::MatrixXd()) {
  Eigen::MatrixXd x(n + 1, arm.nx());
  x.row(0) = x0.transpose();
  for (int k = 0; k < n; ++k) {
    Eigen::VectorXd next = arm.step(x.row(k).transpose(), inputs.row(k).transpose(), kDt);
    if (residuals.size() > 0) next += residuals.row(k).transpose();
    x.row(k + 1) = next.transpose();
  }
  return x;
}

void expect_within_bounds(const ReferenceMotion& m, const ReferenceMotionSettings& s, const Eigen::Vector2d& u_prev) {
  const int n = static_cast<int>(m.inputs.rows()) - 1;
  for (int k = 0; k < n; ++k) {
    for (int j = 0; j < 2; ++j) {
      const double before = k > 0 ? m.inputs(k - 1, j) : u_prev(j);
      ASSERT_LE(std::abs(m.inputs(k, j)), s.u_max(j)) << "sample " << k << " joint " << j;
      ASSERT_LE(std::abs(m.inputs(k, j) - before), s.du_max(j)) << "sample " << k << " joint " << j;
    }
  }
}

TEST(ReferenceMotionSettings, ValidateNamesTheBadField) {
  ReferenceMotionSettings s;
  EXPECT_NO_THROW(s.validate());
  s.du_weight = 0.0;
  EXPECT_THROW(
      {
        try {
          s.validate();
        } catch (const std::invalid_argument& e) {
          EXPECT_NE(std::string(e.what()).find("ReferenceMotionSettings.du_weight"), std::string::npos) << e.what();
          throw;
        }
      },
      std::invalid_argument);
  s = ReferenceMotionSettings{};
  s.u_max(1) = std::numeric_limits<double>::infinity();
  try {
    s.validate();
    FAIL() << "an infinite u_max passed";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("u_max[1]"), std::string::npos) << e.what();
  }
  s = ReferenceMotionSettings{};
  s.max_iterations = 0;
  EXPECT_THROW(s.validate(), std::invalid_argument);
}

/// The message of the std::invalid_argument `call` throws (empty if none).
template <class Call>
std::string error_of(Call call) {
  try {
    call();
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

TEST(ReferenceMotionPlanner, RejectsBadArgumentsNamingThem) {
  const FlexibleArm arm{ArmParams{}};
  const ReferenceMotionSettings s;
  EXPECT_NE(error_of([&] { ReferenceMotionPlanner(arm, s, 1); }).find("samples"), std::string::npos);
  ReferenceMotionSettings bad;
  bad.dt = -1.0;
  EXPECT_NE(error_of([&] { ReferenceMotionPlanner(arm, bad, 10); }).find("ReferenceMotionSettings.dt"),
            std::string::npos);
  lbmpc::LstmMetadata meta = arm_lstm_metadata(arm, "paper", 8);
  meta.dt = 0.02;
  const lbmpc::Lstm other_dt = lbmpc::Lstm::random(meta, 1);
  EXPECT_NE(error_of([&] { ReferenceMotionPlanner(arm, s, 10, other_dt); }).find("dt"), std::string::npos);

  ReferenceMotionPlanner planner(arm, s, 10);
  const Eigen::MatrixXd path = circle(20.0).topRows(10);
  const Eigen::VectorXd x0 = Eigen::VectorXd::Zero(arm.nx());
  const Eigen::Vector2d u0 = Eigen::Vector2d::Zero();
  EXPECT_NE(error_of([&] { planner.solve(path.topRows(9), x0, u0); }).find("tip_path: expected shape (10, 2)"),
            std::string::npos);
  Eigen::MatrixXd nan_path = path;
  nan_path(4, 1) = std::nan("");
  EXPECT_NE(error_of([&] { planner.solve(nan_path, x0, u0); }).find("tip_path: contains NaN"), std::string::npos);
  EXPECT_NE(error_of([&] { planner.solve(path, Eigen::VectorXd::Zero(3), u0); }).find("x0"), std::string::npos);
  EXPECT_NE(error_of([&] { planner.solve(path, x0, Eigen::Vector2d(0.0, 25.0)); }).find("u_prev[1]"),
            std::string::npos);
  EXPECT_NE(error_of([&] { planner.solve(path, x0, u0, Eigen::MatrixXd::Zero(5, 2)); }).find("initial_inputs"),
            std::string::npos);
}

// dJ/d du from the planner's adjoint against central differences of the rolled-out cost, for the nominal model
// and for a model with exact row Jacobians (which the linearization adds to A and B).
TEST(ReferenceMotionPlanner, GradientMatchesFiniteDifferences) {
  const FlexibleArm arm{ArmParams{}};
  const int n = 40;
  const Eigen::MatrixXd path = circle(4.0).topRows(n + 1);
  const Eigen::VectorXd x0 = Eigen::VectorXd::Zero(arm.nx());
  const Eigen::Vector2d u_prev(0.5, -0.3);
  const Eigen::MatrixXd du = increments_of(smooth_inputs(n, 7), u_prev);
  for (const bool with_model : {false, true}) {
    SCOPED_TRACE(with_model ? "model with row Jacobians" : "nominal");
    ReferenceMotionSettings s;
    s.rest_weight = 3.0;
    ReferenceMotionPlanner planner(arm, s, n + 1,
                                   with_model ? std::make_unique<SineStateModel>(arm, 2e-3, 3) : nullptr);
    Eigen::MatrixXd gradient;
    planner.evaluate(path, x0, u_prev, du, &gradient);
    ASSERT_EQ(gradient.rows(), n);
    double worst = 0.0;
    const double h = 1e-6;
    for (int k = 0; k < n; ++k) {
      for (int j = 0; j < 2; ++j) {
        Eigen::MatrixXd plus = du, minus = du;
        plus(k, j) += h;
        minus(k, j) -= h;
        const double fd = (planner.evaluate(path, x0, u_prev, plus) - planner.evaluate(path, x0, u_prev, minus)) /
                          (2.0 * h);
        worst = std::max(worst, std::abs(fd - gradient(k, j)));
      }
    }
    EXPECT_LT(worst, 1e-6 * gradient.cwiseAbs().maxCoeff()) << "largest |gradient| " << gradient.cwiseAbs().maxCoeff();
  }
}

// Simulate smooth inputs, take the tip path, plan along it from a guess 20 % off: the tip path is recovered (the
// weights on du and the rates made negligible, so that the exact motion is the optimum).
TEST(ReferenceMotionPlanner, RecoversTheTipPathOfAKnownMotion) {
  const FlexibleArm arm{ArmParams{}};
  const int n = 300;
  const Eigen::VectorXd x0 = Eigen::VectorXd::Zero(arm.nx());
  const Eigen::Vector2d u_prev = Eigen::Vector2d::Zero();
  for (const bool with_model : {false, true}) {
    SCOPED_TRACE(with_model ? "model with row Jacobians" : "nominal");
    SineStateModel truth_model(arm, 2e-3, 5);
    const Eigen::MatrixXd inputs = smooth_inputs(n, 11, 0.5);
    Eigen::MatrixXd states(n + 1, arm.nx());
    states.row(0) = x0.transpose();
    Eigen::VectorXd r(arm.nx());
    Eigen::MatrixXd row(1, 2 * arm.nx() + 2);
    for (int k = 0; k < n; ++k) {
      Eigen::VectorXd next = arm.step(states.row(k).transpose(), inputs.row(k).transpose(), kDt);
      if (with_model) {
        row << states.row(k), Eigen::RowVectorXd::Zero(arm.nx()), inputs.row(k);
        truth_model.predict_into(row, r);
        next += r;
      }
      states.row(k + 1) = next.transpose();
    }
    Eigen::MatrixXd path(n + 1, 2);
    for (int k = 0; k <= n; ++k) path.row(k) = arm.tip_position(states.row(k).transpose()).transpose();
    ReferenceMotionSettings s;
    s.du_weight = 1e-8;
    s.rest_weight = 0.0;
    s.tolerance = 1e-14;
    s.max_iterations = 100;
    ReferenceMotionPlanner planner(arm, s, n + 1, with_model ? std::make_unique<SineStateModel>(arm, 2e-3, 5) : nullptr);
    const Eigen::MatrixXd guess = 0.8 * inputs;
    const ReferenceMotion& m = planner.solve(path, x0, u_prev, guess);
    EXPECT_LT(m.max_tip_error, 1e-6) << "iterations " << m.iterations;
    EXPECT_EQ(m.bound_active_samples, 0);
    const ReferenceMotion& start = planner.solve(path, x0, u_prev, guess.topRows(n));  // the start was off
    EXPECT_EQ(start.iterations, m.iterations);
    EXPECT_GT(planner.evaluate(path, x0, u_prev, increments_of(guess, u_prev)), 1e6 * m.cost);
  }
}

// The motion's states are its inputs simulated on the prediction model; the reported errors are those of its tip.
void expect_consistent(const FlexibleArm& arm, const ReferenceMotion& m, const Eigen::MatrixXd& path) {
  const int n = static_cast<int>(path.rows()) - 1;
  const Eigen::MatrixXd x = simulate(arm, m.states.row(0).transpose(), m.inputs, n, m.residuals);
  EXPECT_LT((x - m.states).cwiseAbs().maxCoeff(), 1e-12);
  double largest = 0.0, squared = 0.0;
  for (int k = 1; k <= n; ++k) {
    const double e = (arm.tip_position(m.states.row(k).transpose()) - path.row(k).transpose()).norm();
    largest = std::max(largest, e);
    squared += e * e;
  }
  EXPECT_NEAR(m.max_tip_error, largest, 1e-15);
  EXPECT_NEAR(m.tip_rmse, std::sqrt(squared / n), 1e-15);
}

TEST(ReferenceMotionPlanner, FollowsTheDefaultCircleWithinTheBounds) {
  const FlexibleArm arm{ArmParams{}};
  const Eigen::MatrixXd path = circle(20.0);
  const ReferenceMotionSettings s;
  ReferenceMotionPlanner planner(arm, s, static_cast<int>(path.rows()));
  const ReferenceMotion& m = planner.solve(path, Eigen::VectorXd::Zero(arm.nx()), Eigen::Vector2d::Zero());
  EXPECT_TRUE(m.converged);
  EXPECT_LT(m.tip_rmse, 5e-5);
  EXPECT_EQ(m.bound_active_samples, 0);
  expect_within_bounds(m, s, Eigen::Vector2d::Zero());
  expect_consistent(arm, m, path);
  // Rest at the end, and the link bent on the way.
  EXPECT_LT(m.states.row(path.rows() - 1).tail(arm.nq()).cwiseAbs().maxCoeff(), 0.05);
  EXPECT_GT(m.states.middleCols(2, arm.nq() - 2).cwiseAbs().maxCoeff(), 1e-3);
}

// The unconstrained optimum is stationary: the (finite-difference-checked) gradient vanishes relative to where the
// iterations started.
TEST(ReferenceMotionPlanner, UnconstrainedSolutionIsStationary) {
  const FlexibleArm arm{ArmParams{}};
  const Eigen::MatrixXd path = circle(20.0).topRows(301);
  ReferenceMotionSettings s;
  s.tolerance = 1e-13;
  s.rest_weight = 0.0;  // the path stops mid-way
  ReferenceMotionPlanner planner(arm, s, 301);
  const Eigen::VectorXd x0 = Eigen::VectorXd::Zero(arm.nx());
  const Eigen::Vector2d u_prev = Eigen::Vector2d::Zero();
  const ReferenceMotion m = planner.solve(path, x0, u_prev);
  ASSERT_EQ(m.bound_active_samples, 0);
  Eigen::MatrixXd at_solution, at_start;
  planner.evaluate(path, x0, u_prev, increments_of(m.inputs.topRows(300), u_prev), &at_solution);
  planner.evaluate(path, x0, u_prev, Eigen::MatrixXd::Zero(300, 2), &at_start);
  EXPECT_LT(at_solution.cwiseAbs().maxCoeff(), 1e-6 * at_start.cwiseAbs().maxCoeff())
      << at_solution.cwiseAbs().maxCoeff() << " vs " << at_start.cwiseAbs().maxCoeff();
}

TEST(ReferenceMotionPlanner, EqualsTheUnconstrainedSolutionWhereTheBoundsDoNotBind) {
  const FlexibleArm arm{ArmParams{}};
  const Eigen::MatrixXd path = circle(20.0);
  const int samples = static_cast<int>(path.rows());
  const Eigen::VectorXd x0 = Eigen::VectorXd::Zero(arm.nx());
  const Eigen::Vector2d u_prev = Eigen::Vector2d::Zero();
  ReferenceMotionSettings bounded, loose;
  loose.u_max.setConstant(1e4);
  loose.du_max.setConstant(1e4);
  ReferenceMotionPlanner with_bounds(arm, bounded, samples), without(arm, loose, samples);
  // From the closed loop of the MPC (which sees the bounds, and whose first iterates meet them): the same optimum.
  const ReferenceMotion first = with_bounds.solve(path, x0, u_prev);
  const ReferenceMotion reference = without.solve(path, x0, u_prev);
  ASSERT_EQ(first.bound_active_samples, 0);
  EXPECT_NEAR(first.cost, reference.cost, 1e-9 * reference.cost);
  EXPECT_LT((first.states - reference.states).cwiseAbs().maxCoeff(), 1e-6);
  // From a start whose iterates stay inside the bounds: the same iterates, to the last bit.
  const Eigen::MatrixXd start = 0.999 * first.inputs;
  const ReferenceMotion a = with_bounds.solve(path, x0, u_prev, start);
  const ReferenceMotion b = without.solve(path, x0, u_prev, start);
  ASSERT_EQ(a.bound_active_samples, 0);
  EXPECT_GE(a.iterations, 2);
  EXPECT_EQ(a.iterations, b.iterations);
  EXPECT_EQ(a.states, b.states);
  EXPECT_EQ(a.inputs, b.inputs);
  EXPECT_EQ(a.cost, b.cost);
}

// A circle in 4 s needs more than the bounds (the unconstrained motion exceeds |du| <= 1 N m), and so does the
// default circle for an arm with 3x the inertia: the motions stay within the bounds and say how far the tip is off.
TEST(ReferenceMotionPlanner, NeverExceedsTheBoundsOnPathsTooFastForTheArm) {
  ArmParams heavy;
  for (double* p : {&heavy.J_L1, &heavy.I_h, &heavy.rhoA, &heavy.M_j, &heavy.I_j, &heavy.m_L2}) *p *= 3.0;
  struct Case {
    const char* name;
    ArmParams params;
    Eigen::MatrixXd path;
  };
  for (const Case& c : {Case{"circle in 4 s", ArmParams{}, circle(4.0)}, Case{"3x inertia", heavy, circle(6.0)}}) {
    SCOPED_TRACE(c.name);
    const FlexibleArm arm{c.params};
    ReferenceMotionSettings s;
    s.max_iterations = 20;
    ReferenceMotionPlanner planner(arm, s, static_cast<int>(c.path.rows()));
    const Eigen::Vector2d u_prev(0.3, -0.2);
    const ReferenceMotion& m = planner.solve(c.path, Eigen::VectorXd::Zero(arm.nx()), u_prev);
    expect_within_bounds(m, s, u_prev);
    expect_consistent(arm, m, c.path);
    EXPECT_GT(m.bound_active_samples, 0);
    EXPECT_GT(m.max_tip_error, 1e-3);
    // Warm-started from a motion far outside the bounds: projected, and again within them.
    const ReferenceMotion& warm = planner.solve(c.path, Eigen::VectorXd::Zero(arm.nx()), u_prev,
                                                Eigen::MatrixXd(5.0 * m.inputs));
    expect_within_bounds(warm, s, u_prev);
  }
}

// With only the du bound binding (u_max out of reach) the feasible set is a box in du: at the solution the
// gradient vanishes on the free increments and points out of the box on the clamped ones.
TEST(ReferenceMotionPlanner, BoxConstrainedSolutionSatisfiesTheKktConditions) {
  const FlexibleArm arm{ArmParams{}};
  const int n = 300;
  const Eigen::MatrixXd path = circle(20.0).topRows(n + 1);
  ReferenceMotionSettings s;
  s.u_max.setConstant(1e4);
  s.du_max.setConstant(0.05);
  s.rest_weight = 0.0;
  s.tolerance = 1e-13;
  s.max_iterations = 100;
  ReferenceMotionPlanner planner(arm, s, n + 1);
  const Eigen::VectorXd x0 = Eigen::VectorXd::Zero(arm.nx());
  const Eigen::Vector2d u_prev = Eigen::Vector2d::Zero();
  const ReferenceMotion m = planner.solve(path, x0, u_prev);
  EXPECT_TRUE(m.converged);
  expect_within_bounds(m, s, u_prev);
  const Eigen::MatrixXd du = increments_of(m.inputs.topRows(n), u_prev);
  Eigen::MatrixXd gradient, at_start;
  planner.evaluate(path, x0, u_prev, du, &gradient);
  planner.evaluate(path, x0, u_prev, Eigen::MatrixXd::Zero(n, 2), &at_start);
  const double scale = at_start.cwiseAbs().maxCoeff();
  int clamped = 0, free = 0;
  double worst_free = 0.0, worst_wrong_sign = 0.0;
  for (int k = 0; k < n; ++k) {
    for (int j = 0; j < 2; ++j) {
      const double g = gradient(k, j);
      if (std::abs(du(k, j)) >= s.du_max(j) * (1.0 - 1e-12)) {
        ++clamped;
        // At +du_max the cost must not decrease inward (g <= 0), at -du_max g >= 0.
        worst_wrong_sign = std::max(worst_wrong_sign, du(k, j) > 0.0 ? g : -g);
      } else {
        ++free;
        worst_free = std::max(worst_free, std::abs(g));
      }
    }
  }
  EXPECT_GT(clamped, 100);
  EXPECT_GT(free, 50);
  EXPECT_LT(worst_free, 1e-6 * scale) << "scale " << scale;
  EXPECT_LE(worst_wrong_sign, 1e-9 * scale) << "scale " << scale;
}

// A model without Jacobians (the LSTM): the residuals enter as offsets and are re-evaluated autoregressively in
// every forward pass; the result is a motion of the model: its residuals are the model's predictions from the
// feature rows of the motion itself (rebuilt here window by window), and its states the nominal steps plus them.
TEST(ReferenceMotionPlanner, LstmMotionIsAMotionOfTheModel) {
  const FlexibleArm arm{ArmParams{}};
  const Eigen::MatrixXd path = circle(20.0).topRows(801);
  const int n = 800, nx = arm.nx();
  for (const char* features : {"paper", "state"}) {
    SCOPED_TRACE(features);
    lbmpc::Lstm lstm = lbmpc::Lstm::random(arm_lstm_metadata(arm, features, 16), 2, 1e-5);
    ReferenceMotionSettings s;
    s.rest_weight = 0.0;  // the path stops mid-way
    s.max_iterations = 100;  // shared by the residual updates: the "state" model took 63 (5 passes)
    ReferenceMotionPlanner planner(arm, s, n + 1, lstm);
    const Eigen::VectorXd x0 = Eigen::VectorXd::Zero(nx);
    const Eigen::Vector2d u_prev(0.1, 0.2);
    const ReferenceMotion& m = planner.solve(path, x0, u_prev);
    EXPECT_TRUE(m.converged);
    EXPECT_LT(m.tip_rmse, 1e-3);
    EXPECT_GT(m.residuals.cwiseAbs().maxCoeff(), 5e-6);  // the model matters
    EXPECT_LE(m.model_passes, 12);
    expect_consistent(arm, m, path);
    const lbmpc::FeatureLayout layout = lbmpc::FeatureLayout::of(features, nx);
    const int p = lstm.window();
    Eigen::MatrixXd rows(p - 1 + n, layout.width);
    for (int i = 0; i < rows.rows(); ++i) {
      const int k = i - (p - 1);  // sample of the row; before 0: rest rows
      if (layout.has_state()) {
        rows.row(i).segment(layout.x_column, nx) = k >= 0 ? Eigen::RowVectorXd(m.states.row(k)) : x0.transpose();
      }
      rows.row(i).segment(layout.dx_column, nx) =
          k >= 1 ? Eigen::RowVectorXd(m.residuals.row(k - 1)) : Eigen::RowVectorXd::Zero(nx);
      rows.row(i).segment(layout.u_column, 2) = k >= 0 ? Eigen::RowVector2d(m.inputs.row(k)) : u_prev.transpose();
    }
    double worst = 0.0;
    for (int k = 0; k < n; ++k) {
      const Eigen::VectorXd r = lstm.predict(rows.middleRows(k, p));
      worst = std::max(worst, (r - m.residuals.row(k).transpose()).cwiseAbs().maxCoeff());
    }
    EXPECT_LT(worst, 1e-12);
  }
}

TEST(ReferenceMotionPlanner, WarmStartFromItsSolutionStaysThere) {
  const FlexibleArm arm{ArmParams{}};
  const Eigen::MatrixXd path = circle(20.0).topRows(501);
  ReferenceMotionPlanner planner(arm, ReferenceMotionSettings{}, 501);
  const Eigen::VectorXd x0 = Eigen::VectorXd::Zero(arm.nx());
  const ReferenceMotion first = planner.solve(path, x0, Eigen::Vector2d::Zero());
  const ReferenceMotion& again = planner.solve(path, x0, Eigen::Vector2d::Zero(), first.inputs);
  EXPECT_LE(again.iterations, 2);
  EXPECT_LE(again.cost, first.cost);
  EXPECT_NEAR(again.tip_rmse, first.tip_rmse, 1e-3 * first.tip_rmse);
}

}  // namespace
