// The OSQP workspace wrapper: closed-form solutions, KKT conditions of random QPs, failure reporting.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <random>

#include "lbmpc/condenser.hpp"
#include "lbmpc/osqp_qp.hpp"

namespace {

using lbmpc::OsqpQp;
using lbmpc::OsqpSettings;

OsqpSettings tight() {
  OsqpSettings s;
  s.eps_abs = 1e-10;
  s.eps_rel = 1e-10;
  s.max_iter = 100000;
  return s;
}

Eigen::MatrixXd increment_rows(int nu, int H) { return lbmpc::Condenser(1, nu, H).constraint_matrix(); }

TEST(OsqpQp, BoxProjectionHasClosedFormSolution) {
  const int nu = 2, H = 4, n = nu * H;
  OsqpQp qp(increment_rows(nu, H), tight());
  // min 1/2 |x - c|^2 with |x_i| <= 1 and loose cumulative rows: x = clamp(c, -1, 1).
  Eigen::VectorXd c(n);
  c << 0.3, -2.0, 1.5, 0.0, -0.7, 4.0, -1.2, 0.99;
  Eigen::VectorXd l(2 * n), u(2 * n);
  l << Eigen::VectorXd::Constant(n, -1.0), Eigen::VectorXd::Constant(n, -100.0);
  u << Eigen::VectorXd::Constant(n, 1.0), Eigen::VectorXd::Constant(n, 100.0);
  ASSERT_TRUE(qp.solve(Eigen::MatrixXd::Identity(n, n), -c, l, u)) << qp.status_text();
  const Eigen::VectorXd expected = c.cwiseMax(-1.0).cwiseMin(1.0);
  EXPECT_LE((qp.solution() - expected).cwiseAbs().maxCoeff(), 1e-7);
  EXPECT_STREQ(qp.status_text(), "solved");
}

TEST(OsqpQp, RandomQpsSatisfyKktConditions) {
  const int nu = 2, H = 6, n = nu * H, m = 2 * n;
  const Eigen::MatrixXd A = increment_rows(nu, H);
  OsqpQp qp(A, tight());
  std::mt19937 rng(7);
  std::normal_distribution<double> normal(0.0, 1.0);
  for (int trial = 0; trial < 4; ++trial) {
    Eigen::MatrixXd F(n, n);
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < n; ++j) F(i, j) = normal(rng);
    const Eigen::MatrixXd P = F * F.transpose() + 0.1 * Eigen::MatrixXd::Identity(n, n);
    Eigen::VectorXd q(n);
    for (int i = 0; i < n; ++i) q(i) = 5.0 * normal(rng);
    Eigen::VectorXd l = Eigen::VectorXd::Constant(m, -0.5), u = Eigen::VectorXd::Constant(m, 0.5);
    l.tail(n).setConstant(-1.0);
    u.tail(n).setConstant(0.8);
    ASSERT_TRUE(qp.solve(P, q, l, u)) << qp.status_text();
    const Eigen::VectorXd x = qp.solution(), y = qp.dual();
    const Eigen::VectorXd Ax = A * x;
    // Stationarity, primal feasibility, and y_i > 0 only on upper-active rows, y_i < 0 only on lower-active ones.
    EXPECT_LE((P * x + q + A.transpose() * y).cwiseAbs().maxCoeff(), 1e-6);
    EXPECT_LE((Ax - u).maxCoeff(), 1e-7);
    EXPECT_LE((l - Ax).maxCoeff(), 1e-7);
    int active = 0;
    for (int i = 0; i < m; ++i) {
      if (y(i) > 1e-6) {
        EXPECT_NEAR(Ax(i), u(i), 1e-6);
      }
      if (y(i) < -1e-6) {
        EXPECT_NEAR(Ax(i), l(i), 1e-6);
      }
      active += std::abs(y(i)) > 1e-6;
    }
    EXPECT_GT(active, 0) << "the test QP should have active constraints";
  }
}

TEST(OsqpQp, IterationLimitIsReportedAsNotSolved) {
  const int nu = 2, H = 5, n = nu * H;
  OsqpSettings s = tight();
  s.max_iter = 1;
  s.warm_start = false;
  OsqpQp qp(increment_rows(nu, H), s);
  Eigen::MatrixXd P = Eigen::MatrixXd::Identity(n, n);
  P(0, 1) = P(1, 0) = 0.9;
  const Eigen::VectorXd q = Eigen::VectorXd::LinSpaced(n, -3.0, 3.0);
  EXPECT_FALSE(qp.solve(P, q, Eigen::VectorXd::Constant(2 * n, -0.1), Eigen::VectorXd::Constant(2 * n, 0.1)));
  EXPECT_FALSE(qp.solved());
  EXPECT_EQ(qp.iterations(), 1);
  EXPECT_STREQ(qp.status_text(), "maximum iterations reached");
}

TEST(OsqpQp, WarmStartAtTheSolutionConvergesFaster) {
  const int nu = 2, H = 8, n = nu * H;
  OsqpSettings s;
  s.eps_abs = 1e-7;
  s.eps_rel = 1e-7;
  s.check_termination = 1;
  OsqpQp qp(increment_rows(nu, H), s);
  Eigen::MatrixXd P = Eigen::MatrixXd::Identity(n, n) * 2.0;
  P.diagonal(1).setConstant(0.5);
  P.diagonal(-1).setConstant(0.5);
  const Eigen::VectorXd q = Eigen::VectorXd::LinSpaced(n, -4.0, 2.0);
  const Eigen::VectorXd l = Eigen::VectorXd::Constant(2 * n, -0.6), u = Eigen::VectorXd::Constant(2 * n, 0.6);
  qp.warm_start(Eigen::VectorXd::Zero(n), Eigen::VectorXd::Zero(2 * n));
  ASSERT_TRUE(qp.solve(P, q, l, u));
  const int cold = qp.iterations();
  const Eigen::VectorXd x = qp.solution(), y = qp.dual();
  qp.warm_start(x, y);
  ASSERT_TRUE(qp.solve(P, q, l, u));
  EXPECT_LT(qp.iterations(), cold);
}

TEST(OsqpQp, NewGradientOnThePreparedHessianEqualsAFullUpdateAndRestartRepeatsANewWorkspace) {
  const int nu = 2, H = 6, n = nu * H, m = 2 * n;
  const Eigen::MatrixXd A = increment_rows(nu, H);
  std::mt19937 rng(3);
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::MatrixXd F(n, n);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) F(i, j) = normal(rng);
  const Eigen::MatrixXd P = F * F.transpose() + Eigen::MatrixXd::Identity(n, n);
  Eigen::VectorXd q1(n), q2(n);
  for (int i = 0; i < n; ++i) {
    q1(i) = 3.0 * normal(rng);
    q2(i) = 3.0 * normal(rng);
  }
  const Eigen::VectorXd l = Eigen::VectorXd::Constant(m, -0.4), u = Eigen::VectorXd::Constant(m, 0.4);
  OsqpSettings s = tight();
  s.adaptive_rho_interval = 10;  // rho changes during the solves
  OsqpQp prepared(A, s), fresh(A, s);
  // Prepared once, solved for two gradients: the second solve equals a full update on a new workspace.
  ASSERT_TRUE(prepared.set_hessian(P));
  ASSERT_TRUE(prepared.set_bounds(l, u));
  ASSERT_TRUE(prepared.solve(q1));
  ASSERT_TRUE(prepared.solve(q2));
  ASSERT_TRUE(fresh.solve(P, q2, l, u));
  EXPECT_LE((prepared.solution() - fresh.solution()).cwiseAbs().maxCoeff(), 1e-7);
  // After restart the same calls give the same iterates to the bit.
  prepared.restart();
  ASSERT_TRUE(prepared.solve(P, q2, l, u));
  EXPECT_EQ(Eigen::VectorXd(prepared.solution()), Eigen::VectorXd(fresh.solution()));
  EXPECT_EQ(prepared.iterations(), fresh.iterations());
}

TEST(OsqpSettings, RejectsBadValues) {
  OsqpSettings s;
  s.eps_abs = 0.0;
  EXPECT_THROW(s.validate(), std::invalid_argument);
  s = OsqpSettings{};
  s.max_iter = 0;
  EXPECT_THROW(s.validate(), std::invalid_argument);
  s = OsqpSettings{};
  s.rho = -1.0;
  EXPECT_THROW(s.validate(), std::invalid_argument);
  s = OsqpSettings{};
  s.scaling = -1;
  EXPECT_THROW(s.validate(), std::invalid_argument);
}

}  // namespace
