// The Goldfarb-Idnani active-set QP solver: closed forms, KKT conditions and OSQP (a second solver) on random QPs
// with the controller's constraint structure, degenerate (duplicate) rows, failure reporting, bad arguments.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <limits>
#include <random>

#include "lbmpc/active_set_qp.hpp"
#include "lbmpc/condenser.hpp"
#include "lbmpc/osqp_qp.hpp"

namespace {

using lbmpc::ActiveSetQp;

Eigen::MatrixXd increment_rows(int nu, int H) { return lbmpc::Condenser(1, nu, H).constraint_matrix(); }

Eigen::MatrixXd random_spd(int n, std::mt19937& rng, double ridge) {
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::MatrixXd F(n, n);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) F(i, j) = normal(rng);
  return F * F.transpose() + ridge * Eigen::MatrixXd::Identity(n, n);
}

/// The KKT conditions of min 1/2 x'Px + q'x s.t. l <= Ax <= u at (x, y), checked from the data alone.
void expect_kkt(const Eigen::MatrixXd& P, const Eigen::VectorXd& q, const Eigen::MatrixXd& A, const Eigen::VectorXd& l,
                const Eigen::VectorXd& u, const Eigen::VectorXd& x, const Eigen::VectorXd& y, double tol) {
  const Eigen::VectorXd Ax = A * x;
  const double scale = 1.0 + q.cwiseAbs().maxCoeff();
  EXPECT_LE((P * x + q + A.transpose() * y).cwiseAbs().maxCoeff(), tol * scale) << "stationarity";
  for (int i = 0; i < A.rows(); ++i) {
    EXPECT_GE(Ax(i), l(i) - ActiveSetQp::feasibility_tolerance) << "row " << i;
    EXPECT_LE(Ax(i), u(i) + ActiveSetQp::feasibility_tolerance) << "row " << i;
    if (y(i) > 0.0) {
      EXPECT_NEAR(Ax(i), u(i), 1e-8) << "upper multiplier on an inactive row " << i;
    }
    if (y(i) < 0.0) {
      EXPECT_NEAR(Ax(i), l(i), 1e-8) << "lower multiplier on an inactive row " << i;
    }
  }
}

TEST(ActiveSetQp, BoxProjectionHasClosedFormSolution) {
  const int nu = 2, H = 4, n = nu * H;
  ActiveSetQp qp(increment_rows(nu, H), 100);
  // min 1/2 |x - c|^2 with |x_i| <= 1 and loose cumulative rows: x = clamp(c, -1, 1).
  Eigen::VectorXd c(n);
  c << 0.3, -2.0, 1.5, 0.0, -0.7, 4.0, -1.2, 0.99;
  Eigen::VectorXd l(2 * n), u(2 * n);
  l << Eigen::VectorXd::Constant(n, -1.0), Eigen::VectorXd::Constant(n, -100.0);
  u << Eigen::VectorXd::Constant(n, 1.0), Eigen::VectorXd::Constant(n, 100.0);
  ASSERT_TRUE(qp.set_hessian(Eigen::MatrixXd::Identity(n, n)));
  ASSERT_TRUE(qp.set_bounds(l, u));
  ASSERT_TRUE(qp.solve(-c)) << qp.status_text();
  const Eigen::VectorXd expected = c.cwiseMax(-1.0).cwiseMin(1.0);
  EXPECT_LE((qp.solution() - expected).cwiseAbs().maxCoeff(), 1e-14);
  EXPECT_EQ(qp.n_active(), 4);  // -2.0, 1.5, 4.0 and -1.2 are clamped
  EXPECT_STREQ(qp.status_text(), "solved");
  EXPECT_NEAR(qp.objective(), 0.5 * expected.squaredNorm() - c.dot(expected), 1e-12);
}

TEST(ActiveSetQp, WithoutActiveBoundsItIsTheNewtonStep) {
  const int nu = 2, H = 5, n = nu * H;
  std::mt19937 rng(3);
  const Eigen::MatrixXd P = random_spd(n, rng, 0.5);
  const Eigen::VectorXd q = Eigen::VectorXd::LinSpaced(n, -1.0, 1.0);
  ActiveSetQp qp(increment_rows(nu, H), 100);
  ASSERT_TRUE(qp.set_hessian(P));
  const double inf = std::numeric_limits<double>::infinity();
  ASSERT_TRUE(qp.set_bounds(Eigen::VectorXd::Constant(2 * n, -inf), Eigen::VectorXd::Constant(2 * n, inf)));
  ASSERT_TRUE(qp.solve(q));
  const Eigen::VectorXd newton = P.ldlt().solve(-q);
  EXPECT_LE((qp.solution() - newton).cwiseAbs().maxCoeff(), 1e-10 * (1.0 + newton.cwiseAbs().maxCoeff()));
  EXPECT_EQ(qp.iterations(), 0);
  EXPECT_EQ(qp.dual().cwiseAbs().maxCoeff(), 0.0);
}

// Random QPs with the controller's rows [I; G] (increments and cumulative sums) and bounds tight enough that many
// rows are active: the KKT conditions hold, and OSQP at a tight tolerance finds the same point.
TEST(ActiveSetQp, RandomQpsMatchOsqpAndSatisfyKkt) {
  std::mt19937 rng(11);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> uniform(-0.5, 0.5);
  lbmpc::OsqpSettings tight;
  tight.eps_abs = tight.eps_rel = 1e-11;
  tight.max_iter = 200000;
  for (const int H : {3, 10, 20}) {
    const int nu = 2, n = nu * H, m = 2 * n;
    const Eigen::MatrixXd A = increment_rows(nu, H);
    ActiveSetQp qp(A, 10000);
    lbmpc::OsqpQp reference(A, tight);
    int most_active = 0;
    for (int trial = 0; trial < 6; ++trial) {
      const Eigen::MatrixXd P = random_spd(n, rng, 0.05);
      Eigen::VectorXd q(n);
      for (int i = 0; i < n; ++i) q(i) = 10.0 * normal(rng);
      // du within +-0.3; u = u_prev + sum du within +-1 (u_prev inside the box: the QP is feasible).
      Eigen::VectorXd l(m), u(m);
      l.head(n).setConstant(-0.3);
      u.head(n).setConstant(0.3);
      for (int i = 0; i < n; ++i) {
        const double u_prev = uniform(rng);
        l(n + i) = -1.0 - u_prev;
        u(n + i) = 1.0 - u_prev;
      }
      ASSERT_TRUE(qp.set_hessian(P));
      ASSERT_TRUE(qp.set_bounds(l, u));
      ASSERT_TRUE(qp.solve(q)) << qp.status_text();
      expect_kkt(P, q, A, l, u, qp.solution(), qp.dual(), 1e-9);
      ASSERT_TRUE(reference.solve(P, q, l, u)) << reference.status_text();
      EXPECT_LE((qp.solution() - reference.solution()).cwiseAbs().maxCoeff(), 1e-6) << "H " << H << " trial " << trial;
      EXPECT_LE(qp.objective(), reference.objective() + 1e-7 * (1.0 + std::abs(reference.objective())));
      most_active = std::max(most_active, qp.n_active());
    }
    EXPECT_GE(most_active, n / 4) << "the trials should exercise many active bounds";
  }
}

// Rows 0..nu-1 of [I; G] are the same as rows n..n+nu-1 (du_0 and u_0 - u_prev): with u_prev = 0 and u_max = du_max
// both bind at once, and so do all the later cumulative rows (a degenerate, linearly dependent set).
TEST(ActiveSetQp, DuplicateRowsBindingTogether) {
  const int nu = 2, H = 4, n = nu * H, m = 2 * n;
  const Eigen::MatrixXd A = increment_rows(nu, H);
  ActiveSetQp qp(A, 1000);
  const Eigen::VectorXd l = Eigen::VectorXd::Constant(m, -1.0), u = Eigen::VectorXd::Constant(m, 1.0);
  const Eigen::MatrixXd P = Eigen::MatrixXd::Identity(n, n);
  Eigen::VectorXd q = Eigen::VectorXd::Zero(n);
  q.head(nu).setConstant(-5.0);  // pulls du_0 of both joints up to 5
  ASSERT_TRUE(qp.set_hessian(P));
  ASSERT_TRUE(qp.set_bounds(l, u));
  ASSERT_TRUE(qp.solve(q)) << qp.status_text();
  expect_kkt(P, q, A, l, u, qp.solution(), qp.dual(), 1e-10);
  Eigen::VectorXd expected = Eigen::VectorXd::Zero(n);
  expected.head(nu).setOnes();
  EXPECT_LE((qp.solution() - expected).cwiseAbs().maxCoeff(), 1e-12);
}

// A violated bound whose normal is a combination of the active ones (c = (a + b) / 2 with a and b at their bounds):
// no primal step exists, the multipliers move until one of a, b drops (the dual step), then c is added.
// min 1/2 |x - (5, 1.5)|^2  s.t.  x0 <= 1, x1 <= 1, (x0 + x1) / 2 <= 0.9: a, then b, are the most violated; at
// (1, 1) c is violated by 0.1 and depends on them; the solution (1, 0.8) has a and c active (multipliers 3.3, 1.4).
TEST(ActiveSetQp, DependentBoundTakesADualStep) {
  Eigen::MatrixXd A(3, 2);
  A << 1.0, 0.0, 0.0, 1.0, 0.5, 0.5;
  ActiveSetQp qp(A, 100);
  const double inf = std::numeric_limits<double>::infinity();
  const Eigen::Vector3d l = Eigen::Vector3d::Constant(-inf), u(1.0, 1.0, 0.9);
  ASSERT_TRUE(qp.set_hessian(Eigen::Matrix2d::Identity()));
  ASSERT_TRUE(qp.set_bounds(l, u));
  ASSERT_TRUE(qp.solve(Eigen::Vector2d(-5.0, -1.5))) << qp.status_text();
  EXPECT_LE((qp.solution() - Eigen::Vector2d(1.0, 0.8)).cwiseAbs().maxCoeff(), 1e-14);
  EXPECT_LE((qp.dual() - Eigen::Vector3d(3.3, 0.0, 1.4)).cwiseAbs().maxCoeff(), 1e-13);
  EXPECT_EQ(qp.n_active(), 2);
  EXPECT_EQ(qp.iterations(), 4);  // add a, add b, drop b (no primal step), add c
}

TEST(ActiveSetQp, ReportsRejectedDataAndTheIterationLimit) {
  const int nu = 2, H = 3, n = nu * H, m = 2 * n;
  ActiveSetQp qp(increment_rows(nu, H), 1);
  Eigen::MatrixXd indefinite = Eigen::MatrixXd::Identity(n, n);
  indefinite(2, 2) = -1.0;
  EXPECT_FALSE(qp.set_hessian(indefinite));
  const Eigen::VectorXd l = Eigen::VectorXd::Constant(m, -0.1), u = Eigen::VectorXd::Constant(m, 0.1);
  ASSERT_TRUE(qp.set_bounds(l, u));
  EXPECT_FALSE(qp.solve(Eigen::VectorXd::Ones(n)));
  EXPECT_EQ(qp.status(), lbmpc::qp_status::rejected);

  ASSERT_TRUE(qp.set_hessian(Eigen::MatrixXd::Identity(n, n)));
  EXPECT_FALSE(qp.solve(Eigen::VectorXd::Ones(n)));  // needs several active bounds, 1 change allowed
  EXPECT_EQ(qp.status(), lbmpc::qp_status::max_iterations);
  EXPECT_STREQ(qp.status_text(), "maximum iterations reached");
  qp.set_max_iterations(100);
  EXPECT_TRUE(qp.solve(Eigen::VectorXd::Ones(n)));

  Eigen::VectorXd crossed = u;
  crossed(4) = -1.0;  // below l(4)
  EXPECT_FALSE(qp.set_bounds(l, crossed));
  EXPECT_FALSE(qp.solve(Eigen::VectorXd::Ones(n)));
  EXPECT_EQ(qp.status(), lbmpc::qp_status::rejected);
}

TEST(ActiveSetQp, BadArgumentsAreNamed) {
  const int n = 6;
  auto expect_message = [](auto&& call, const char* text) {
    try {
      call();
      ADD_FAILURE() << "no exception, expected one naming " << text;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(text), std::string::npos) << e.what();
    }
  };
  const Eigen::MatrixXd A = increment_rows(2, 3);
  expect_message([&] { ActiveSetQp(A, 0); }, "max_iter");
  ActiveSetQp qp(A, 10);
  expect_message([&] { qp.set_hessian(Eigen::MatrixXd::Identity(n + 1, n + 1)); }, "P must be 6 x 6");
  expect_message([&] { qp.set_bounds(Eigen::VectorXd::Zero(3), Eigen::VectorXd::Zero(12)); }, "l and u must have 12");
  expect_message([&] { qp.solve(Eigen::VectorXd::Zero(2)); }, "q must have 6");
  expect_message([&] { qp.set_max_iterations(0); }, "max_iter");
}

}  // namespace
