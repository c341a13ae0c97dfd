// Doubling solution of the discrete Riccati equation against its residual and the plain Riccati recursion.
#include <gtest/gtest.h>

#include <Eigen/Dense>

#include "lbmpc/riccati.hpp"

namespace {

// A double integrator and a lightly damped oscillator, dt = 0.01: slow, like the arm.
void oscillator_system(Eigen::MatrixXd& A, Eigen::MatrixXd& B) {
  const double dt = 0.01, w = 0.6, zeta = 0.01;
  A = Eigen::MatrixXd::Identity(4, 4);
  A(0, 1) = dt;
  A(2, 3) = dt;
  A(3, 2) = -w * w * dt;
  A(3, 3) = 1.0 - 2.0 * zeta * w * dt;
  B = Eigen::MatrixXd::Zero(4, 2);
  B(1, 0) = dt;
  B(3, 0) = -0.5 * dt;
  B(3, 1) = dt;
}

Eigen::MatrixXd dare_residual(const Eigen::MatrixXd& P, const Eigen::MatrixXd& A, const Eigen::MatrixXd& B,
                              const Eigen::MatrixXd& Q, const Eigen::MatrixXd& R) {
  const Eigen::MatrixXd S = R + B.transpose() * P * B;
  return Q + A.transpose() * P * A - A.transpose() * P * B * S.ldlt().solve(B.transpose() * P * A) - P;
}

TEST(Riccati, DoublingSolvesTheDiscreteRiccatiEquation) {
  Eigen::MatrixXd A, B;
  oscillator_system(A, B);
  const Eigen::MatrixXd Q = Eigen::Vector4d(100.0, 1.0, 10.0, 0.5).asDiagonal();
  const Eigen::MatrixXd R = Eigen::Vector2d(0.01, 0.02).asDiagonal();
  lbmpc::RiccatiSolver solver(4, 2);
  ASSERT_TRUE(solver.solve(A, B, Q, R));
  const Eigen::MatrixXd& P = solver.solution();
  EXPECT_LE(dare_residual(P, A, B, Q, R).norm(), 1e-8 * P.norm());
  EXPECT_LT(solver.iterations(), 40);

  // The plain recursion P <- Q + A'PA - A'PB (R + B'PB)^-1 B'PA converges to the same P (slowly).
  Eigen::MatrixXd iterate = Q;
  for (int k = 0; k < 200000; ++k) {
    const Eigen::MatrixXd S = R + B.transpose() * iterate * B;
    const Eigen::MatrixXd next =
        Q + A.transpose() * iterate * A - A.transpose() * iterate * B * S.ldlt().solve(B.transpose() * iterate * A);
    const double change = (next - iterate).norm();
    iterate = next;
    if (change < 1e-12 * iterate.norm()) break;
  }
  EXPECT_LE((iterate - P).norm(), 1e-7 * P.norm());

  // The LQR gain stabilizes the system.
  const Eigen::MatrixXd K = (R + B.transpose() * P * B).ldlt().solve(B.transpose() * P * A);
  const Eigen::VectorXcd poles = (A - B * K).eigenvalues();
  EXPECT_LT(poles.cwiseAbs().maxCoeff(), 1.0);
}

TEST(Riccati, FixedSizePathOfTheArmsSizesSolvesTheEquation) {
  // nx = 8, nu = 2 runs on fixed-size matrices: the residual check, and the runtime-sized path's P on the same
  // system with a decoupled ninth state.
  Eigen::MatrixXd A4, B4;
  oscillator_system(A4, B4);
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(8, 8), B = Eigen::MatrixXd::Zero(8, 2);
  A.topLeftCorner(4, 4) = A4;
  A.bottomRightCorner(4, 4) = A4;
  A(5, 0) = 0.01;  // couple the copies
  B.topRows(4) = B4;
  B.bottomRows(4) = 0.5 * B4;
  Eigen::VectorXd q(8);
  q << 100.0, 1.0, 10.0, 0.5, 30.0, 2.0, 5.0, 1.0;
  const Eigen::MatrixXd Q = q.asDiagonal();
  const Eigen::MatrixXd R = Eigen::Vector2d(0.01, 0.02).asDiagonal();
  lbmpc::RiccatiSolver fixed(8, 2), runtime(9, 2);
  ASSERT_TRUE(fixed.fixed_size());
  ASSERT_FALSE(runtime.fixed_size());
  ASSERT_TRUE(fixed.solve(A, B, Q, R));
  const Eigen::MatrixXd& P = fixed.solution();
  EXPECT_LE(dare_residual(P, A, B, Q, R).norm(), 1e-8 * P.norm());
  // The runtime-sized path on the same system with a decoupled ninth state (P's 8 x 8 block must agree).
  Eigen::MatrixXd A9 = Eigen::MatrixXd::Zero(9, 9), B9 = Eigen::MatrixXd::Zero(9, 2), Q9 = Eigen::MatrixXd::Zero(9, 9);
  A9.topLeftCorner(8, 8) = A;
  A9(8, 8) = 0.5;
  B9.topRows(8) = B;
  Q9.topLeftCorner(8, 8) = Q;
  Q9(8, 8) = 1.0;
  ASSERT_TRUE(runtime.solve(A9, B9, Q9, R));
  EXPECT_LE((runtime.solution().topLeftCorner(8, 8) - P).cwiseAbs().maxCoeff(), 1e-8 * P.cwiseAbs().maxCoeff());
}

TEST(Riccati, ReportsNonConvergenceForAnUnstabilizableSystem) {
  // An unstable mode the input cannot reach: no stabilizing solution.
  Eigen::MatrixXd A = Eigen::MatrixXd::Identity(2, 2) * 1.1;
  Eigen::MatrixXd B = Eigen::MatrixXd::Zero(2, 1);
  B(0, 0) = 1.0;
  lbmpc::RiccatiSolver solver(2, 1, 60);
  EXPECT_FALSE(solver.solve(A, B, Eigen::MatrixXd::Identity(2, 2), Eigen::MatrixXd::Identity(1, 1)));
}

}  // namespace
