// The controller on the nominal arm: first-order agreement of the condensed model with the nonlinear rollout,
// exact bounds in a saturating closed loop, the fallback and the brake on solver failure, prepare + feedback
// against step, a residual model returning NaN, bad input.
#include <gtest/gtest.h>

#include <cmath>

#include "lbmpc/arm.hpp"
#include "lbmpc/condenser.hpp"
#include "lbmpc/controller.hpp"
#include "arm_lstm_metadata.hpp"
#include "lbmpc/lstm.hpp"

namespace {

using lbmpc::ArmParams;
using lbmpc::ArmWorkspace;
using lbmpc::Controller;
using lbmpc::FlexibleArm;
using lbmpc::MpcSettings;

// Linearized prediction along the inputs `u_guess` (nu x H) from x0.
void linearize_along(const FlexibleArm& arm, const Eigen::VectorXd& x0, const Eigen::MatrixXd& u_guess, double dt,
                     lbmpc::LinearizedPrediction& lin) {
  ArmWorkspace ws(arm);
  lin.states.col(0) = x0;
  lin.u_guess = u_guess;
  lin.u_prev = u_guess.col(0);
  for (int l = 0; l < lin.horizon; ++l) {
    arm.linearize_into(lin.states.col(l), u_guess.col(l), dt, 1, lin.states.col(l + 1), lin.A_block(l), lin.B_block(l),
                       ws);
    arm.tip_position_into(lin.states.col(l + 1), lin.tip.col(l));
    arm.tip_jacobian_into(lin.states.col(l + 1), lin.tip_jacobian_block(l));
  }
}

TEST(ControllerModel, CondensedPredictionAgreesWithNonlinearRolloutToFirstOrder) {
  const FlexibleArm arm{ArmParams{}};
  const int H = 15, nu = 2;
  const double dt = 0.01;
  Eigen::VectorXd x0 = Eigen::VectorXd::Zero(arm.nx());
  x0(0) = 0.3;
  x0(1) = 0.4;
  x0(2) = 0.02;
  x0(arm.nq()) = 0.5;
  x0(arm.nq() + 1) = -0.8;
  Eigen::MatrixXd u_guess(nu, H);
  for (int l = 0; l < H; ++l) u_guess.col(l) << 5.0 + 0.3 * l, -3.0 + 0.2 * l;
  lbmpc::LinearizedPrediction lin(arm.nx(), nu, H);
  linearize_along(arm, x0, u_guess, dt, lin);
  lbmpc::Condenser condenser(arm.nx(), nu, H);
  condenser.condense(lin, lbmpc::CondenserCost(arm.nx(), nu, H));

  // dU = increments of u_guess from u_prev, plus eps * direction.
  Eigen::VectorXd base(nu * H), direction(nu * H);
  base.head(nu) = u_guess.col(0) - lin.u_prev;
  for (int l = 1; l < H; ++l) base.segment(l * nu, nu) = u_guess.col(l) - u_guess.col(l - 1);
  for (int i = 0; i < nu * H; ++i) direction(i) = std::sin(1.7 * i + 0.3);
  double previous_error = 0.0;
  for (double eps : {4.0, 2.0, 1.0, 0.5}) {
    const Eigen::VectorXd dU = base + eps * direction;
    Eigen::MatrixXd states(arm.nx(), H), tips(2, H), u(nu, H);
    condenser.predict(lin, dU, Eigen::VectorXd::Zero(arm.nx()), states, tips);
    condenser.inputs(lin.u_prev, dU, u);
    Eigen::VectorXd x = x0;
    double error = 0.0;
    for (int l = 0; l < H; ++l) {
      x = arm.step(x, u.col(l), dt);
      error = std::max(error, (arm.tip_position(x) - tips.col(l)).norm());
    }
    if (previous_error > 0.0) {
      const double ratio = error / previous_error;
      EXPECT_GT(ratio, 0.15) << "eps " << eps;
      EXPECT_LT(ratio, 0.35) << "eps " << eps << ": second-order error must shrink about 4x per halving";
    }
    previous_error = error;
  }
  EXPECT_GT(previous_error, 0.0);
}

// A reference far faster than the arm can follow: the tip told to jump 0.3 m and swing back.
Eigen::MatrixXd aggressive_window(int k, int H) {
  Eigen::MatrixXd ref(H, 2);
  for (int l = 0; l < H; ++l) {
    const double t = 0.01 * (k + l + 1);
    const double angle = 0.6 * std::sin(2.0 * t);
    ref.row(l) << 1.8 * std::cos(angle), 1.8 * std::sin(angle);
  }
  return ref;
}

TEST(Controller, SaturatingClosedLoopKeepsEveryInputWithinTheExactBounds) {
  const FlexibleArm arm{ArmParams{}};
  MpcSettings settings;
  settings.u_max << 20.0, 8.0;
  settings.du_max << 1.0, 0.4;
  Controller controller(arm, settings);
  Eigen::VectorXd x = Eigen::VectorXd::Zero(arm.nx());
  Eigen::Vector2d u_prev(0.0, 0.0);
  controller.reset(x, u_prev);
  int saturated_u = 0, saturated_du = 0;
  // OSQP's primal tolerance: eps_abs + eps_rel * max |A x|, and |A x| <= 2 u_max on the cumulative rows.
  const double tolerance = settings.osqp.eps_abs + settings.osqp.eps_rel * 2.0 * settings.u_max.maxCoeff();
  for (int k = 0; k < 400; ++k) {
    const Eigen::Vector2d u = controller.step(x, aggressive_window(k, settings.horizon));
    for (int j = 0; j < 2; ++j) {
      EXPECT_LE(std::abs(u(j)), settings.u_max(j) + 1e-9) << "k " << k;
      EXPECT_LE(std::abs(u(j) - u_prev(j)), settings.du_max(j) + 1e-9) << "k " << k;
      saturated_u += std::abs(u(j)) > settings.u_max(j) - 1e-6;
      saturated_du += std::abs(u(j) - u_prev(j)) > settings.du_max(j) - 1e-6;
    }
    const Eigen::MatrixXd& plan = controller.info().planned_u;
    if (controller.info().solved) {
      Eigen::Vector2d previous = u_prev;
      for (int l = 0; l < settings.horizon; ++l) {
        for (int j = 0; j < 2; ++j) {
          EXPECT_LE(std::abs(plan(l, j)), settings.u_max(j) + tolerance);
          EXPECT_LE(std::abs(plan(l, j) - previous(j)), settings.du_max(j) + tolerance);
        }
        previous = plan.row(l).transpose();
      }
    }
    u_prev = u;
    x = arm.step(x, u, settings.dt);
  }
  EXPECT_GT(saturated_u, 0) << "the reference must drive the inputs into the u bound";
  EXPECT_GT(saturated_du, 0) << "the reference must drive the increments into the du bound";
}

TEST(Controller, SolverFailureAppliesTheShiftedPlanThenTheBrakeWithinBounds) {
  const FlexibleArm arm{ArmParams{}};
  MpcSettings settings;
  settings.osqp.max_iter = 1;
  settings.osqp.check_termination = 1;
  Controller controller(arm, settings);
  Eigen::VectorXd x = Eigen::VectorXd::Zero(arm.nx());
  Eigen::Vector2d u_prev(19.8, -19.9);
  controller.reset(x, u_prev);
  const int H = settings.horizon, nq = arm.nq();
  for (int k = 0; k < 3 * H; ++k) {
    const Eigen::Vector2d u = controller.step(x, aggressive_window(k, H));
    EXPECT_TRUE(controller.info().fallback);
    EXPECT_FALSE(controller.info().solved);
    EXPECT_EQ(controller.info().failed_samples, k + 1);
    EXPECT_STREQ(controller.info().solver_status_text, "maximum iterations reached");
    EXPECT_LE((u - u_prev).cwiseAbs().maxCoeff(), 1.0 + 1e-9);
    EXPECT_LE(u.cwiseAbs().maxCoeff(), 20.0 + 1e-9);
    if (k < H) {
      // The shifted plan of "hold u_prev" holds u_prev for its H entries.
      EXPECT_FALSE(controller.info().braking);
      EXPECT_LE((u - u_prev).cwiseAbs().maxCoeff(), 1e-12);
    } else {
      // Then the brake -D thetadot, within the du bound.
      EXPECT_TRUE(controller.info().braking);
      const Eigen::Vector2d target = -settings.brake_damping.cwiseProduct(x.segment(nq, 2));
      const Eigen::Vector2d expected = (u_prev + (target - u_prev).cwiseMax(-settings.du_max).cwiseMin(settings.du_max))
                                           .cwiseMax(-settings.u_max)
                                           .cwiseMin(settings.u_max);
      EXPECT_LE((u - expected).cwiseAbs().maxCoeff(), 1e-12) << "k " << k;
    }
    u_prev = u;
    x = arm.step(x, u, settings.dt);
  }
}

TEST(Controller, ResetStartsARunLikeANewController) {
  // The saturating reference makes some QPs long enough for OSQP to adapt rho; reset must undo that and everything
  // else a run leaves behind (plan, duals, residual history), so a second run repeats a new controller's inputs.
  const FlexibleArm arm{ArmParams{}};
  MpcSettings settings;
  settings.horizon = 10;
  settings.osqp.adaptive_rho_interval = 25;
  const auto run = [&](Controller& c) {
    Eigen::VectorXd x = Eigen::VectorXd::Zero(arm.nx());
    c.reset(x, Eigen::Vector2d::Zero());
    Eigen::MatrixXd inputs(2, 80);
    int iterations = 0;
    for (int k = 0; k < 80; ++k) {
      c.prepare(aggressive_window(k, settings.horizon));
      inputs.col(k) = c.feedback(x);
      iterations = std::max(iterations, c.info().qp_iterations);
      x = arm.step(x, inputs.col(k), settings.dt);
    }
    EXPECT_GT(iterations, 25);  // rho was adapted at least once
    return inputs;
  };
  Controller used(arm, settings), fresh(arm, settings);
  run(used);
  const Eigen::MatrixXd second_run = run(used);
  EXPECT_EQ(second_run, run(fresh));
}

// The feasible motion of ReproducesAFeasibleReferenceOnTheNominalPlant: inputs (steps + H) x 2, states and tips.
struct Motion {
  Eigen::MatrixXd inputs, states, tips;
};

Motion smooth_motion(const FlexibleArm& arm, int samples, double dt) {
  Motion m{Eigen::MatrixXd(samples, 2), Eigen::MatrixXd(samples + 1, arm.nx()), Eigen::MatrixXd(samples + 1, 2)};
  m.states.row(0).setZero();
  for (int k = 0; k < samples; ++k) {
    const double t = k * dt, ramp = 1.0 - std::cos(2.0 * t);
    m.inputs.row(k) << 3.0 * ramp * std::sin(1.3 * t), -2.0 * ramp * std::cos(0.7 * t);
    m.states.row(k + 1) = arm.step(m.states.row(k).transpose(), m.inputs.row(k).transpose(), dt).transpose();
  }
  for (int k = 0; k <= samples; ++k) m.tips.row(k) = arm.tip_position(m.states.row(k).transpose()).transpose();
  return m;
}

TEST(Controller, PrepareAndFeedbackEqualStepWhenThePredictionIsExact) {
  // On the nominal plant the predicted state is the measured one to the last bit: the first-order correction must
  // vanish and prepare + feedback reproduce step exactly.
  const FlexibleArm arm{ArmParams{}};
  MpcSettings settings;
  settings.horizon = 12;
  const int H = settings.horizon, steps = 150;
  const Motion m = smooth_motion(arm, steps + H, settings.dt);
  Controller by_step(arm, settings), by_phases(arm, settings);
  Eigen::VectorXd x = Eigen::VectorXd::Zero(arm.nx()), x_phases = x;
  by_step.reset(x, Eigen::Vector2d::Zero());
  by_phases.reset(x, Eigen::Vector2d::Zero());
  for (int k = 0; k < steps; ++k) {
    const Eigen::MatrixXd ref = m.tips.middleRows(k + 1, H), states = m.states.middleRows(k + 1, H);
    const Eigen::MatrixXd inputs = m.inputs.middleRows(k, H);
    const Eigen::Vector2d u = by_step.step(x, ref, states, inputs);
    by_phases.prepare(ref, states, inputs);
    EXPECT_TRUE(by_phases.prepared());
    const Eigen::Vector2d u_phases = by_phases.feedback(x_phases);
    ASSERT_EQ(u_phases, u) << "sample " << k;
    ASSERT_EQ(by_phases.info().planned_u, by_step.info().planned_u) << "sample " << k;
    EXPECT_GT(by_phases.info().time_prepare_us, 0.0);
    EXPECT_GT(by_phases.info().time_feedback_us, 0.0);
    x = arm.step(x, u, settings.dt);
    x_phases = arm.step(x_phases, u_phases, settings.dt);
  }
  EXPECT_GT(x.head(2).norm(), 1e-2);
}

/// A residual model returning NaN (every prediction).
class NanModel : public lbmpc::ResidualModel {
 public:
  explicit NanModel(const char* features) {
    info_.feature_set = features;
    info_.window = 3;
    info_.n_in = lbmpc::FeatureLayout::of(features, 8, 2).width;
    info_.n_out = 8;
    info_.dt = 0.01;
    info_.nominal_fingerprint = ArmParams{}.fingerprint();
  }
  const lbmpc::ResidualModelInfo& info() const override { return info_; }
  void predict_into(const Eigen::Ref<const Eigen::MatrixXd>&, Eigen::Ref<Eigen::VectorXd> out) override {
    out.setConstant(NAN);
  }

 private:
  lbmpc::ResidualModelInfo info_;
};

TEST(Controller, AResidualModelReturningNanIsNeverApplied) {
  // Every prediction NaN: every sample falls back to the nominal prediction, the inputs are nominal MPC's.
  const FlexibleArm arm{ArmParams{}};
  MpcSettings settings;
  settings.horizon = 8;
  for (const char* features : {"paper", "state"}) {
    Controller with_model(arm, settings, std::make_unique<NanModel>(features)), nominal(arm, settings);
    Eigen::VectorXd x = Eigen::VectorXd::Zero(arm.nx());
    with_model.reset(x, Eigen::Vector2d::Zero());
    nominal.reset(x, Eigen::Vector2d::Zero());
    for (int k = 0; k < 30; ++k) {
      const Eigen::MatrixXd ref = aggressive_window(k, settings.horizon);
      Eigen::Vector2d u;
      if (k % 2) {
        u = with_model.step(x, ref);
      } else {
        with_model.prepare(ref);
        u = with_model.feedback(x);
      }
      EXPECT_TRUE(with_model.info().residual_rejected);
      ASSERT_EQ(u, nominal.step(x, ref)) << features << " sample " << k;
      EXPECT_FALSE(nominal.info().residual_rejected);
      x = arm.step(x, u, settings.dt);
    }
  }
}

// A motion of the nominal model (smooth inputs from rest) and its tip path: with that motion as state and input
// reference the plan of zero cost is the motion itself, so on the nominal plant the controller must reproduce it.
TEST(Controller, ReproducesAFeasibleReferenceOnTheNominalPlant) {
  const FlexibleArm arm{ArmParams{}};
  MpcSettings settings;
  settings.modal_weight = 1e3;
  const int H = settings.horizon, steps = 300, nx = arm.nx();
  const double dt = settings.dt;
  Eigen::MatrixXd inputs(steps + H, 2), states(steps + H + 1, nx), tips(steps + H + 1, 2);
  states.row(0).setZero();
  for (int k = 0; k < steps + H; ++k) {
    const double t = k * dt, ramp = 1.0 - std::cos(2.0 * t);
    inputs.row(k) << 3.0 * ramp * std::sin(1.3 * t), -2.0 * ramp * std::cos(0.7 * t);
    states.row(k + 1) = arm.step(states.row(k).transpose(), inputs.row(k).transpose(), dt).transpose();
  }
  for (int k = 0; k <= steps + H; ++k) tips.row(k) = arm.tip_position(states.row(k).transpose()).transpose();

  Controller controller(arm, settings);
  Controller rigid(arm, settings);
  Eigen::VectorXd x = Eigen::VectorXd::Zero(nx), x_rigid = x;
  controller.reset(x, Eigen::Vector2d::Zero());
  rigid.reset(x, Eigen::Vector2d::Zero());
  double input_error = 0.0, tip_error = 0.0, rigid_tip_error = 0.0;
  for (int k = 0; k < steps; ++k) {
    const Eigen::MatrixXd ref = tips.middleRows(k + 1, H);
    const Eigen::Vector2d u = controller.step(x, ref, states.middleRows(k + 1, H), inputs.middleRows(k, H));
    input_error = std::max(input_error, (u - inputs.row(k).transpose()).cwiseAbs().maxCoeff());
    x = arm.step(x, u, dt);
    tip_error = std::max(tip_error, (arm.tip_position(x) - tips.row(k + 1).transpose()).norm());
    x_rigid = arm.step(x_rigid, rigid.step(x_rigid, ref), dt);
    rigid_tip_error = std::max(rigid_tip_error, (arm.tip_position(x_rigid) - tips.row(k + 1).transpose()).norm());
  }
  EXPECT_LE(input_error, 2e-3);  // OSQP solves to its tolerance (measured 4e-4 N m)
  EXPECT_LE(tip_error, 1e-6);
  // The same tip path with the rigid inverse kinematics as state reference is followed far less closely.
  EXPECT_GE(rigid_tip_error, 100.0 * std::max(tip_error, 1e-6));
}


TEST(Controller, RejectsBadInput) {
  const FlexibleArm arm{ArmParams{}};
  MpcSettings bad;
  bad.horizon = 0;
  EXPECT_THROW(Controller(arm, bad), std::invalid_argument);
  bad = MpcSettings{};
  bad.u_max(1) = 0.0;
  EXPECT_THROW(Controller(arm, bad), std::invalid_argument);
  bad = MpcSettings{};
  bad.du_max(0) = -1.0;
  EXPECT_THROW(Controller(arm, bad), std::invalid_argument);

  MpcSettings settings;
  Controller controller(arm, settings);
  const Eigen::VectorXd x = Eigen::VectorXd::Zero(arm.nx());
  EXPECT_THROW(controller.step(x, Eigen::MatrixXd::Zero(settings.horizon, 2)), std::logic_error);
  EXPECT_THROW(controller.reset(x, Eigen::Vector2d(20.5, 0.0)), std::invalid_argument);
  EXPECT_THROW(controller.reset(Eigen::VectorXd::Zero(3), Eigen::Vector2d::Zero()), std::invalid_argument);
  controller.reset(x, Eigen::Vector2d::Zero());
  Eigen::MatrixXd ref = Eigen::MatrixXd::Constant(settings.horizon, 2, 1.0);
  EXPECT_THROW(controller.step(x, Eigen::MatrixXd::Zero(settings.horizon - 1, 2)), std::invalid_argument);
  ref(3, 1) = NAN;
  EXPECT_THROW(controller.step(x, ref), std::invalid_argument);
  Eigen::VectorXd x_bad = x;
  x_bad(2) = INFINITY;
  EXPECT_THROW(controller.step(x_bad, Eigen::MatrixXd::Constant(settings.horizon, 2, 1.0)), std::invalid_argument);

  const Eigen::MatrixXd good_ref = Eigen::MatrixXd::Constant(settings.horizon, 2, 1.0);
  const Eigen::MatrixXd states = Eigen::MatrixXd::Zero(settings.horizon, arm.nx());
  const Eigen::MatrixXd inputs = Eigen::MatrixXd::Zero(settings.horizon, 2);
  EXPECT_NO_THROW(controller.step(x, good_ref, states, inputs));
  EXPECT_THROW(controller.step(x, good_ref, states.leftCols(arm.nx() - 1), inputs), std::invalid_argument);
  EXPECT_THROW(controller.step(x, good_ref, states, inputs.topRows(settings.horizon - 1)), std::invalid_argument);
  Eigen::MatrixXd bad_states = states;
  bad_states(2, 3) = NAN;
  EXPECT_THROW(controller.step(x, good_ref, bad_states, inputs), std::invalid_argument);
  Eigen::MatrixXd bad_inputs = inputs;
  bad_inputs(0, 1) = -INFINITY;
  EXPECT_THROW(controller.step(x, good_ref, states, bad_inputs), std::invalid_argument);

  // The two phases: feedback needs a preparation; a bad measurement keeps it.
  EXPECT_THROW(controller.feedback(x), std::logic_error);
  controller.prepare(good_ref);
  EXPECT_THROW(controller.feedback(x_bad), std::invalid_argument);
  EXPECT_THROW(controller.feedback(Eigen::VectorXd::Zero(3)), std::invalid_argument);
  EXPECT_TRUE(controller.prepared());
  EXPECT_NO_THROW(controller.feedback(x));
  EXPECT_FALSE(controller.prepared());
  EXPECT_THROW(controller.prepare(Eigen::MatrixXd::Zero(settings.horizon + 1, 2)), std::invalid_argument);
  EXPECT_THROW(controller.set_qp_iteration_limit(0), std::invalid_argument);
  Controller not_reset(arm, settings);
  EXPECT_THROW(not_reset.prepare(good_ref), std::logic_error);
  EXPECT_THROW(not_reset.feedback(x), std::logic_error);
}

TEST(MpcSettings, BadValuesRaiseNamingTheField) {
  const auto expect_named = [](const MpcSettings& s, const std::string& field) {
    try {
      s.validate();
      ADD_FAILURE() << "expected std::invalid_argument naming " << field;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  };
  MpcSettings s;
  s.brake_damping(1) = -1.0;
  expect_named(s, "brake_damping[1]");
  s = MpcSettings{};
  s.sqp_iterations = 0;
  expect_named(s, "sqp_iterations");
  s = MpcSettings{};
  s.modal_rate_weight = NAN;
  expect_named(s, "modal_rate_weight");
  s = MpcSettings{};
  s.terminal_input_weight(0) = 0.0;
  expect_named(s, "terminal_input_weight[0]");
  s = MpcSettings{};
  s.substeps = 0;
  expect_named(s, "substeps");
  s = MpcSettings{};
  s.osqp.scaling = -1;
  expect_named(s, "scaling");
  s = MpcSettings{};
  s.osqp.rho = 0.0;
  expect_named(s, "rho");
}

}  // namespace
