// The condensed QP against a stage-by-stage rollout of the linearized model and a direct evaluation of the cost.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <random>

#include "lbmpc/condenser.hpp"

namespace {

using lbmpc::Condenser;
using lbmpc::CondenserCost;
using lbmpc::LinearizedPrediction;

struct RandomProblem {
  int nx = 6, nu = 2, H = 7;
  LinearizedPrediction lin{nx, nu, H};
  CondenserCost cost{nx, nu, H};
  explicit RandomProblem(unsigned seed) {
    std::mt19937 rng(seed);
    std::normal_distribution<double> normal(0.0, 1.0);
    auto fill = [&](auto& m) {
      for (Eigen::Index i = 0; i < m.rows(); ++i)
        for (Eigen::Index j = 0; j < m.cols(); ++j) m(i, j) = normal(rng);
    };
    fill(lin.A);
    lin.A *= 0.4;
    fill(lin.B);
    fill(lin.states);
    fill(lin.tip);
    fill(lin.tip_jacobian);
    fill(lin.u_guess);
    fill(lin.u_prev);
    fill(cost.tip_ref);
    fill(cost.state_ref);
    Eigen::Matrix2d q;
    fill(q);
    cost.tip_weight = q * q.transpose() + Eigen::Matrix2d::Identity();
    for (int i = 0; i < nx; ++i) cost.state_weight(i) = 0.5 + i;
    Eigen::MatrixXd t(nx, nx);
    fill(t);
    cost.terminal_weight = t * t.transpose();
    cost.du_weight << 0.3, 0.7;
    fill(cost.du_ref);
  }

  // Stage-by-stage rollout of the linearized model for the increments dU from x_0 + deviation: states x_1..x_H
  // (nx x H).
  Eigen::MatrixXd rollout(const Eigen::VectorXd& dU, Eigen::MatrixXd& tips, const Eigen::VectorXd& deviation) const {
    Eigen::MatrixXd states(nx, H);
    tips.resize(2, H);
    Eigen::VectorXd dx = deviation;
    Eigen::VectorXd u = lin.u_prev;
    for (int l = 0; l < H; ++l) {
      u += dU.segment(l * nu, nu);
      const Eigen::VectorXd du_from_guess = u - lin.u_guess.col(l);
      dx = lin.A.middleCols(l * nx, nx) * dx + lin.B.middleCols(l * nu, nu) * du_from_guess;
      states.col(l) = lin.states.col(l + 1) + dx;
      tips.col(l) = lin.tip.col(l) + lin.tip_jacobian.middleCols(l * nx, nx) * dx;
    }
    return states;
  }

  double cost_of(const Eigen::VectorXd& dU, const Eigen::VectorXd& deviation) const {
    Eigen::MatrixXd tips;
    const Eigen::MatrixXd states = rollout(dU, tips, deviation);
    double J = 0.0;
    for (int l = 0; l < H; ++l) {
      const Eigen::Vector2d e = tips.col(l) - cost.tip_ref.col(l);
      J += e.dot(cost.tip_weight * e);
      const Eigen::VectorXd s = states.col(l) - cost.state_ref.col(l);
      J += (l + 1 < H) ? s.dot(cost.state_weight.cwiseProduct(s)) : s.dot(cost.terminal_weight * s);
      const Eigen::VectorXd du = dU.segment(l * nu, nu) - cost.du_ref.col(l);
      J += du.dot(cost.du_weight.cwiseProduct(du));
    }
    return J;
  }
};

Eigen::VectorXd random_vector(int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::VectorXd v(n);
  for (int i = 0; i < n; ++i) v(i) = normal(rng);
  return v;
}

TEST(Condenser, CondensedPredictionEqualsStageRollout) {
  RandomProblem p(1);
  Condenser c(p.nx, p.nu, p.H);
  c.condense(p.lin, p.cost);
  for (unsigned trial = 0; trial < 5; ++trial) {
    const Eigen::VectorXd dU = random_vector(p.nu * p.H, 10 + trial);
    // Trial 0 from x_0 itself, the others with the initial state moved.
    const Eigen::VectorXd deviation = trial == 0 ? Eigen::VectorXd::Zero(p.nx) : random_vector(p.nx, 40 + trial);
    Eigen::MatrixXd tips_expected;
    const Eigen::MatrixXd states_expected = p.rollout(dU, tips_expected, deviation);
    Eigen::MatrixXd states(p.nx, p.H), tips(2, p.H);
    c.predict(p.lin, dU, deviation, states, tips);
    EXPECT_LE((states - states_expected).cwiseAbs().maxCoeff(), 1e-10);
    EXPECT_LE((tips - tips_expected).cwiseAbs().maxCoeff(), 1e-10);
  }
}

TEST(Condenser, SensitivityIsTheStageProductOfJacobians) {
  RandomProblem p(2);
  Condenser c(p.nx, p.nu, p.H);
  c.condense(p.lin, p.cost);
  // d x_{l+1} / d u_j = A_l .. A_{j+1} B_j, built by explicit products.
  for (int j = 0; j < p.H; ++j) {
    for (int l = 0; l < p.H; ++l) {
      Eigen::MatrixXd expected = Eigen::MatrixXd::Zero(p.nx, p.nu);
      if (l >= j) {
        expected = p.lin.B.middleCols(j * p.nu, p.nu);
        for (int a = j + 1; a <= l; ++a) expected = p.lin.A.middleCols(a * p.nx, p.nx) * expected;
      }
      EXPECT_LE((c.input_sensitivity().block(l * p.nx, j * p.nu, p.nx, p.nu) - expected).cwiseAbs().maxCoeff(), 1e-12);
    }
  }
  // d x_{l+1} / d x_0 = A_l .. A_0.
  Eigen::MatrixXd expected = Eigen::MatrixXd::Identity(p.nx, p.nx);
  for (int l = 0; l < p.H; ++l) {
    expected = p.lin.A.middleCols(l * p.nx, p.nx) * expected;
    EXPECT_LE((c.state_sensitivity().middleRows(l * p.nx, p.nx) - expected).cwiseAbs().maxCoeff(), 1e-12);
  }
}

TEST(Condenser, QuadraticModelEqualsDirectCostEvaluation) {
  RandomProblem p(3);
  Condenser c(p.nx, p.nu, p.H);
  c.condense(p.lin, p.cost);
  EXPECT_LE((c.hessian() - c.hessian().transpose()).cwiseAbs().maxCoeff(), 1e-10);
  const Eigen::VectorXd zero_deviation = Eigen::VectorXd::Zero(p.nx);
  Eigen::VectorXd q(p.nu * p.H);
  for (unsigned trial = 0; trial < 5; ++trial) {
    const Eigen::VectorXd dU = random_vector(p.nu * p.H, 20 + trial);
    const double model = 0.5 * dU.dot(c.hessian() * dU) + c.gradient().dot(dU) + c.constant();
    const double direct = p.cost_of(dU, zero_deviation);
    EXPECT_NEAR(model, direct, 1e-9 * std::abs(direct));
    // The initial state moved: the gradient and the constant follow exactly (the model is linear in x_0 too).
    const Eigen::VectorXd deviation = random_vector(p.nx, 50 + trial);
    c.gradient_at(deviation, q);
    const double moved = 0.5 * dU.dot(c.hessian() * dU) + q.dot(dU) + c.constant_at(deviation);
    const double moved_direct = p.cost_of(dU, deviation);
    EXPECT_NEAR(moved, moved_direct, 1e-9 * std::abs(moved_direct));
    EXPECT_GT(std::abs(moved_direct - direct), 1e-3 * std::abs(direct));
  }
  EXPECT_NEAR(c.constant(), p.cost_of(Eigen::VectorXd::Zero(p.nu * p.H), zero_deviation), 1e-9 * std::abs(c.constant()));
  EXPECT_EQ(c.gradient_state_gain().rows(), p.nu * p.H);
}

TEST(Condenser, ConstraintRowsAreIncrementsAndCumulativeInputs) {
  RandomProblem p(4);
  Condenser c(p.nx, p.nu, p.H);
  const int n = p.nu * p.H;
  const Eigen::VectorXd dU = random_vector(n, 30);
  Eigen::MatrixXd u(p.nu, p.H);
  c.inputs(p.lin.u_prev, dU, u);
  const Eigen::VectorXd rows = c.constraint_matrix() * dU;
  EXPECT_LE((rows.head(n) - dU).cwiseAbs().maxCoeff(), 1e-15);
  Eigen::VectorXd sum = p.lin.u_prev;
  for (int l = 0; l < p.H; ++l) {
    sum += dU.segment(l * p.nu, p.nu);
    EXPECT_LE((rows.segment(n + l * p.nu, p.nu) + p.lin.u_prev - sum).cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_LE((u.col(l) - sum).cwiseAbs().maxCoeff(), 1e-12);
  }
  const Eigen::Vector2d u_max(20.0, 15.0), du_max(1.0, 0.5);
  const Eigen::Vector2d u_prev(19.5, -3.0);
  c.set_bounds(u_prev, u_max, du_max);
  EXPECT_DOUBLE_EQ(c.upper()(0), 1.0);
  EXPECT_DOUBLE_EQ(c.lower()(1), -0.5);
  EXPECT_DOUBLE_EQ(c.upper()(n), 0.5);     // 20 - 19.5
  EXPECT_DOUBLE_EQ(c.lower()(n), -39.5);   // -20 - 19.5
  EXPECT_DOUBLE_EQ(c.upper()(n + 1), 18.0);
}

TEST(Condenser, RejectsEmptySizes) {
  EXPECT_THROW(Condenser(6, 2, 0), std::invalid_argument);
  EXPECT_THROW(LinearizedPrediction(0, 2, 3), std::invalid_argument);
}

}  // namespace
