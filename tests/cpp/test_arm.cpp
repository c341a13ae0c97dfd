// FlexibleArm against independent truths: finite differences of its own outputs, energy balance, the beam's
// boundary conditions, the holding torques of point masses under gravity; plus input validation and the
// allocation-free control-loop calls.
#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "lbmpc/arm.hpp"
#include "lbmpc/cantilever_modes.hpp"

// ---- heap allocation counter (glibc, not under AddressSanitizer, which owns malloc itself) ---------------
#if defined(__GLIBC__) && !defined(__SANITIZE_ADDRESS__)
#define LBMPC_COUNT_MALLOC 1
extern "C" void* __libc_malloc(std::size_t size);
namespace {
std::atomic<bool> counting_mallocs{false};
std::atomic<long> malloc_count{0};
}  // namespace
extern "C" void* malloc(std::size_t size) {
  if (counting_mallocs.load(std::memory_order_relaxed)) malloc_count.fetch_add(1, std::memory_order_relaxed);
  return __libc_malloc(size);
}
#endif

namespace {

using lbmpc::ArmParams;
using lbmpc::ArmWorkspace;
using lbmpc::FlexibleArm;
using Eigen::MatrixXd;
using Eigen::VectorXd;

ArmParams params_with(int n_modes, double damping_ratio = 0.01) {
  ArmParams p;
  p.n_modes = n_modes;
  p.damping_ratio = damping_ratio;
  return p;
}

/// Angles of order `angle` rad, modal tip deflections of order `deflection` m, rates of order `rate`; actuator
/// states (lag torques, queued commands) of order 10 N m.
VectorXd random_state(const FlexibleArm& arm, std::mt19937_64& rng, double angle = 1.5, double deflection = 0.05,
                      double rate = 1.0) {
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  const int nq = arm.nq();
  VectorXd x(arm.nx());
  for (int i = 0; i < nq; ++i) {
    const bool joint = i < 2;
    x[i] = unit(rng) * (joint ? angle : deflection);
    x[nq + i] = unit(rng) * rate * (joint ? 1.0 : deflection);
  }
  for (int i = arm.physical_nx(); i < arm.nx(); ++i) x[i] = 10.0 * unit(rng);
  return x;
}

double max_abs(const MatrixXd& a) { return a.cwiseAbs().maxCoeff(); }

/// Central differences of step(): A_fd = d x_next / d x (step state_eps), B_fd = d x_next / d u (step input_eps).
void central_differences(const FlexibleArm& arm, const VectorXd& x, const VectorXd& u, double dt, int substeps,
                         double state_eps, double input_eps, MatrixXd& A_fd, MatrixXd& B_fd) {
  A_fd.resize(arm.nx(), arm.nx());
  B_fd.resize(arm.nx(), 2);
  for (int k = 0; k < arm.nx(); ++k) {
    VectorXd e = VectorXd::Zero(arm.nx());
    e[k] = state_eps;
    A_fd.col(k) = (arm.step(x + e, u, dt, substeps) - arm.step(x - e, u, dt, substeps)) / (2 * state_eps);
  }
  for (int k = 0; k < 2; ++k) {
    VectorXd e = VectorXd::Zero(2);
    e[k] = input_eps;
    B_fd.col(k) = (arm.step(x, u + e, dt, substeps) - arm.step(x, u - e, dt, substeps)) / (2 * input_eps);
  }
}

class ArmModes : public ::testing::TestWithParam<int> {};
INSTANTIATE_TEST_SUITE_P(NModes, ArmModes, ::testing::Values(1, 2, 3, 4));

TEST_P(ArmModes, MassMatrixSymmetricPositiveDefinite) {
  const FlexibleArm arm(params_with(GetParam()));
  std::mt19937_64 rng(1);
  for (int trial = 0; trial < 20; ++trial) {
    const VectorXd q = random_state(arm, rng, 3.14, 0.3).head(arm.nq());
    const MatrixXd M = arm.mass_matrix(q);
    EXPECT_LE(max_abs(M - M.transpose()), 1e-12 * max_abs(M));
    const Eigen::LLT<MatrixXd> llt(M);
    EXPECT_EQ(llt.info(), Eigen::Success);
  }
}

TEST_P(ArmModes, BiasEqualsChristoffelTermsOfMassMatrix) {
  const FlexibleArm arm(params_with(GetParam()));
  const int nq = arm.nq();
  std::mt19937_64 rng(2);
  for (int trial = 0; trial < 5; ++trial) {
    const VectorXd x = random_state(arm, rng, 1.5, 0.2, 2.0);
    const VectorXd q = x.head(nq), qd = x.tail(nq);
    MatrixXd m_dot = MatrixXd::Zero(nq, nq);
    VectorXd half_gradient(nq);  // 1/2 d/dq_i (qd' M qd)
    const double eps = 1e-6;
    for (int k = 0; k < nq; ++k) {
      VectorXd e = VectorXd::Zero(nq);
      e[k] = eps;
      const MatrixXd dM = (arm.mass_matrix(q + e) - arm.mass_matrix(q - e)) / (2 * eps);
      m_dot += dM * qd[k];
      half_gradient[k] = 0.5 * qd.dot(dM * qd);
    }
    const VectorXd expected = m_dot * qd - half_gradient;
    EXPECT_LE(max_abs(arm.bias(q, qd) - expected), 1e-6 * max_abs(expected));
  }
}

TEST_P(ArmModes, EnergyConservedWithoutInputAndDamping) {
  const FlexibleArm arm(params_with(GetParam(), 0.0));
  std::mt19937_64 rng(3);
  VectorXd x = random_state(arm, rng);
  const double e0 = arm.energy(x);
  ArmWorkspace ws(arm);
  VectorXd next(arm.nx());
  const VectorXd u = VectorXd::Zero(2);
  for (int k = 0; k < 20000; ++k) {  // 20 s at dt = 1e-3
    arm.step_into(x, u, 1e-3, 1, next, ws);
    x = next;
  }
  EXPECT_LT(std::abs(arm.energy(x) - e0), 1e-6 * e0);
}

TEST_P(ArmModes, EnergyChangeEqualsWorkOfJointTorques) {
  const FlexibleArm arm(params_with(GetParam(), 0.0));
  std::mt19937_64 rng(4);
  VectorXd x = random_state(arm, rng, 1.5, 0.02, 0.3);
  const VectorXd u = (VectorXd(2) << 15.0, -8.0).finished();
  const double dt = 1e-3;
  const int n = 2000;  // even: composite Simpson's rule over the power samples
  const int nq = arm.nq();
  const double e0 = arm.energy(x);
  double work = u.dot(x.segment(nq, 2));
  for (int k = 1; k <= n; ++k) {
    x = arm.step(x, u, dt);
    const double power = u.dot(x.segment(nq, 2));
    work += (k == n ? 1.0 : (k % 2 ? 4.0 : 2.0)) * power;
  }
  work *= dt / 3.0;
  EXPECT_GT(std::abs(work), 1.0);
  EXPECT_LT(std::abs(arm.energy(x) - e0 - work), 1e-6 * std::abs(work));
}

TEST_P(ArmModes, LinearizeMatchesCentralDifferencesOfStep) {
  const FlexibleArm arm(params_with(GetParam()));
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> torque(-20.0, 20.0);
  const double dt = 0.01, eps = 1e-6;
  for (int substeps : {1, 3}) {
    const VectorXd x = random_state(arm, rng, 1.5, 0.1, 1.5);
    const VectorXd u = (VectorXd(2) << torque(rng), torque(rng)).finished();
    MatrixXd A, B;
    arm.linearize(x, u, dt, substeps, A, B);
    MatrixXd A_fd, B_fd;
    central_differences(arm, x, u, dt, substeps, eps, eps, A_fd, B_fd);
    EXPECT_LE(max_abs(A - A_fd), 1e-6 * max_abs(A_fd)) << "substeps " << substeps;
    EXPECT_LE(max_abs(B - B_fd), 1e-6 * max_abs(B_fd)) << "substeps " << substeps;
  }
}

TEST_P(ArmModes, LinearizeIntoAgreesWithStepInto) {
  const FlexibleArm arm(params_with(GetParam()));
  std::mt19937_64 rng(6);
  const VectorXd x = random_state(arm, rng);
  const VectorXd u = (VectorXd(2) << 2.0, -3.0).finished();
  ArmWorkspace ws(arm);
  VectorXd from_step(arm.nx()), from_linearize(arm.nx());
  MatrixXd A(arm.nx(), arm.nx()), B(arm.nx(), 2);
  arm.step_into(x, u, 0.01, 2, from_step, ws);
  arm.linearize_into(x, u, 0.01, 2, from_linearize, A, B, ws);
  EXPECT_LE(max_abs(from_step - from_linearize), 1e-14);
}

TEST_P(ArmModes, TipPositionAtZeroDeflectionIsRigidKinematics) {
  const FlexibleArm arm(params_with(GetParam()));
  const ArmParams& p = arm.params();
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> angle(-3.14, 3.14);
  for (int trial = 0; trial < 10; ++trial) {
    VectorXd x = VectorXd::Zero(arm.nx());
    x[0] = angle(rng);
    x[1] = angle(rng);
    x.tail(arm.nq()).setConstant(0.7);  // velocities do not move the tip
    const Eigen::Vector2d tip = arm.tip_position(x);
    EXPECT_NEAR(tip[0], p.L1 * std::cos(x[0]) + p.L2 * std::cos(x[0] + x[1]), 1e-14);
    EXPECT_NEAR(tip[1], p.L1 * std::sin(x[0]) + p.L2 * std::sin(x[0] + x[1]), 1e-14);
  }
}

TEST_P(ArmModes, TipJacobianMatchesFiniteDifferences) {
  const FlexibleArm arm(params_with(GetParam()));
  std::mt19937_64 rng(8);
  const double eps = 1e-6;
  for (int trial = 0; trial < 5; ++trial) {
    const VectorXd x = random_state(arm, rng, 1.5, 0.2);
    const MatrixXd J = arm.tip_jacobian(x);
    for (int k = 0; k < arm.nx(); ++k) {
      VectorXd e = VectorXd::Zero(arm.nx());
      e[k] = eps;
      const Eigen::Vector2d column = (arm.tip_position(x + e) - arm.tip_position(x - e)) / (2 * eps);
      EXPECT_LE((J.col(k) - column).cwiseAbs().maxCoeff(), 1e-8) << "column " << k;
    }
  }
}

// The frequency-equation roots must make the mode shapes satisfy all four boundary conditions of the
// clamped beam with a tip mass: phi(0) = phi'(0) = 0, phi''(L) = 0 (no moment) and the shear balance
// EI phi'''(L) = -omega^2 m_tip phi(L) with omega^2 = EI b^4 / rhoA. Derivatives by differences of the
// shape and curvature functions.
TEST(CantileverModes, ShapesSatisfyTipMassBoundaryConditions) {
  const double L = 1.7, rhoA = 54.98, tip_mass = 10.0;
  const lbmpc::CantileverModes modes(L, tip_mass / (rhoA * L), 4);
  const double h = 1e-5;
  for (int i = 0; i < modes.size(); ++i) {
    const double b = modes.beta()[i] / L;
    EXPECT_NEAR(modes.shape(i, L), 1.0, 1e-13);
    EXPECT_NEAR(modes.shape(i, 0.0), 0.0, 1e-13);
    EXPECT_NEAR((modes.shape(i, h) - modes.shape(i, -h)) / (2 * h), 0.0, 1e-8);
    EXPECT_NEAR(modes.curvature(i, L) / (b * b), 0.0, 1e-12);
    const double third_derivative = (modes.curvature(i, L + h) - modes.curvature(i, L - h)) / (2 * h);
    const double shear_balance = third_derivative + tip_mass / rhoA * std::pow(b, 4) * modes.shape(i, L);
    EXPECT_NEAR(shear_balance / std::pow(b, 3), 0.0, 1e-6) << "mode " << i;
    // phi'''' = b^4 phi inside the beam
    const double s = 0.37 * L;
    const double d = 1e-4;
    const double fourth = (modes.curvature(i, s + d) - 2 * modes.curvature(i, s) + modes.curvature(i, s - d)) / (d * d);
    EXPECT_NEAR(fourth / std::pow(b, 4), modes.shape(i, s), 1e-5) << "mode " << i;
  }
}

TEST(FlexibleArm, LockedJointFrequenciesMatchKAndMassBlock) {
  const FlexibleArm arm(params_with(4));
  const int m = 4;
  const MatrixXd M = arm.mass_matrix(VectorXd::Zero(arm.nq())).bottomRightCorner(m, m);
  const MatrixXd K = arm.stiffness_matrix().bottomRightCorner(m, m);
  const Eigen::GeneralizedSelfAdjointEigenSolver<MatrixXd> eigen(K, M);
  const VectorXd omega = arm.natural_frequencies();
  for (int i = 0; i < m; ++i) EXPECT_NEAR(omega[i], std::sqrt(eigen.eigenvalues()[i]), 1e-12 * omega[i]);
  EXPECT_NEAR(omega[0], 0.5567, 1e-3);
}

// ---- joint friction and gravity ------------------------------------------------------------------------

/// params_with(n_modes, damping_ratio) plus joint friction with a Stribeck term on both joints and/or gravity.
ArmParams params_with_effects(int n_modes, double damping_ratio, bool friction, bool gravity) {
  ArmParams p = params_with(n_modes, damping_ratio);
  if (friction) {
    p.viscous_1 = 3.0;
    p.viscous_2 = 1.5;
    p.coulomb_1 = 4.0;
    p.coulomb_2 = 2.5;
    p.stribeck_1 = 3.0;
    p.stribeck_2 = 2.0;
  }
  if (gravity) {
    p.gravity_x = 2.5;
    p.gravity_y = -6.0;
  }
  return p;
}

/// The friction torque of the documented model, written out independently of the arm.
double friction_torque(double w, double viscous, double coulomb, double stribeck, double v_s, double eps) {
  return viscous * w + (coulomb + stribeck * std::exp(-(w / v_s) * (w / v_s))) * std::tanh(w / eps);
}

/// Cross product of planar vectors.
double cross(const Eigen::Vector2d& a, const Eigen::Vector2d& b) { return a[0] * b[1] - a[1] * b[0]; }

Eigen::Vector2d direction(double angle) { return {std::cos(angle), std::sin(angle)}; }

TEST_P(ArmModes, LinearizeWithFrictionAndGravityMatchesCentralDifferences) {
  const FlexibleArm arm(params_with_effects(GetParam(), 0.01, true, true));
  const double smoothing = arm.params().friction_smoothing;
  const int nq = arm.nq();
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> torque(-20.0, 20.0);
  const double dt = 0.01, eps = 1e-7;
  // Joint rates inside the smoothing width, at its edge, and far outside it (where the Stribeck term dominates).
  const double joint_rates[][2] = {{0.3 * smoothing, -0.5 * smoothing},
                                   {-1.5 * smoothing, 2.0 * smoothing},
                                   {0.04, -0.07},
                                   {-0.8, 1.3}};
  for (const auto& rates : joint_rates) {
    for (int substeps : {1, 3}) {
      VectorXd x = random_state(arm, rng, 1.5, 0.1, 1.5);
      x[nq] = rates[0];
      x[nq + 1] = rates[1];
      const VectorXd u = (VectorXd(2) << torque(rng), torque(rng)).finished();
      MatrixXd A, B;
      arm.linearize(x, u, dt, substeps, A, B);
      MatrixXd A_fd, B_fd;  // B is of order dt^2 / M: a larger input step keeps the rounding error small
      central_differences(arm, x, u, dt, substeps, eps, 1e-4, A_fd, B_fd);
      // Column by column: the friction and gravity columns must not hide behind the identity of A.
      for (int k = 0; k < arm.nx(); ++k) {
        EXPECT_LE((A.col(k) - A_fd.col(k)).cwiseAbs().maxCoeff(), 1e-6 * A_fd.col(k).cwiseAbs().maxCoeff())
            << "column " << k << ", rates " << rates[0] << ", " << rates[1] << ", substeps " << substeps;
      }
      EXPECT_LE(max_abs(B - B_fd), 1e-6 * max_abs(B_fd));
    }
  }
}

// Without damping, friction and input, T + V with the gravity potential is conserved: the gravity force is the
// exact gradient of V.
TEST_P(ArmModes, EnergyWithGravityConservedWithoutInputDampingAndFriction) {
  const FlexibleArm arm(params_with_effects(GetParam(), 0.0, false, true));
  std::mt19937_64 rng(12);
  VectorXd x = random_state(arm, rng);
  const double e0 = arm.energy(x);
  const double kinetic = 0.5 * x.tail(arm.nq()).dot(arm.mass_matrix(x.head(arm.nq())) * x.tail(arm.nq()));
  ArmWorkspace ws(arm);
  VectorXd next(arm.nx());
  const VectorXd u = VectorXd::Zero(2);
  double e_min = e0, e_max = e0, drift = 0.0;
  for (int k = 0; k < 4000; ++k) {  // 4 s at dt = 1e-3
    arm.step_into(x, u, 1e-3, 1, next, ws);
    x = next;
    const double e = arm.energy(x);
    e_min = std::min(e_min, e);
    e_max = std::max(e_max, e);
    drift = std::max(drift, std::abs(e - e0));
  }
  // The energy exchanged between T and V is the scale the drift is measured against.
  const double scale = kinetic + (e_max - e_min);
  EXPECT_GT(scale, 10.0);
  EXPECT_LT(drift, 1e-9 * scale) << "drift " << drift << " of " << scale;
}

// Friction only dissipates: unforced and undamped, the energy never increases and its loss is the work of the
// friction torques of the documented formula (Simpson quadrature of tau_f . qd_joints).
TEST_P(ArmModes, FrictionOnlyDissipatesItsWork) {
  const FlexibleArm arm(params_with_effects(GetParam(), 0.0, true, false));
  const ArmParams& p = arm.params();
  const int nq = arm.nq();
  std::mt19937_64 rng(13);
  VectorXd x = random_state(arm, rng, 1.5, 0.02, 0.5);
  const VectorXd u = VectorXd::Zero(2);
  const double dt = 1e-4;
  const int n = 20000;  // 2 s; even, for Simpson's rule
  const auto friction_power = [&](const VectorXd& state) {
    const double w1 = state[nq], w2 = state[nq + 1];
    return friction_torque(w1, p.viscous_1, p.coulomb_1, p.stribeck_1, p.stribeck_velocity, p.friction_smoothing) *
               w1 +
           friction_torque(w2, p.viscous_2, p.coulomb_2, p.stribeck_2, p.stribeck_velocity, p.friction_smoothing) *
               w2;
  };
  const double e0 = arm.energy(x);
  double e_previous = e0, dissipated = friction_power(x);
  for (int k = 1; k <= n; ++k) {
    x = arm.step(x, u, dt);
    const double e = arm.energy(x);
    ASSERT_LE(e, e_previous + 1e-12 * e0) << "step " << k;
    e_previous = e;
    dissipated += (k == n ? 1.0 : (k % 2 ? 4.0 : 2.0)) * friction_power(x);
  }
  dissipated *= dt / 3.0;
  EXPECT_GT(dissipated, 0.05 * e0);
  EXPECT_LT(std::abs(e0 - arm.energy(x) - dissipated), 1e-6 * dissipated);
}

// At rest under gravity the holding torques are those of the point masses (link 1 at c_L1, the elbow, the beam at
// half its length, the payload at its tip) for zero deflection; with the beam deflected to its static equilibrium
// K delta = a (g . n(phi)) the whole state derivative vanishes.
TEST_P(ArmModes, StaticEquilibriumUnderGravityHeldByPointMassTorques) {
  const int m = GetParam();
  const FlexibleArm arm(params_with_effects(m, 0.01, true, true));
  const ArmParams& p = arm.params();
  const int nq = arm.nq();
  const Eigen::Vector2d g(p.gravity_x, p.gravity_y);
  const lbmpc::BeamModalIntegrals beam = lbmpc::beam_modal_integrals(
      lbmpc::CantileverModes(p.L2, p.m_L2 / (p.rhoA * p.L2), m), p.rhoA, p.EI, p.m_L2);
  std::mt19937_64 rng(14);
  std::uniform_real_distribution<double> angle(-3.14, 3.14);
  for (int trial = 0; trial < 5; ++trial) {
    VectorXd x = VectorXd::Zero(arm.nx());
    x[0] = angle(rng);
    x[1] = angle(rng);
    const double phi = x[0] + x[1];
    const Eigen::Vector2d elbow = p.L1 * direction(x[0]), along = direction(phi), normal = direction(phi + M_PI / 2);
    // Holding torque = -(sum of r x m g) about the joint; link 2's first moment about the elbow is
    // rhoA L2 (L2 / 2) along + m_L2 L2 along + (a' delta) normal.
    const auto holding = [&](double deflection_moment) {
      const Eigen::Vector2d link2 = (p.rhoA * p.L2 * p.L2 / 2 + p.m_L2 * p.L2) * along + deflection_moment * normal;
      const double link2_mass = p.rhoA * p.L2 + p.m_L2;
      const double u2 = -cross(link2, g);
      const double u1 = u2 - cross(p.m_L1 * p.c_L1 * direction(x[0]) + (p.M_j + link2_mass) * elbow, g);
      return Eigen::Vector2d(u1, u2);
    };
    const double scale = 9.81 * (p.rhoA * p.L2 + p.m_L2) * (p.L1 + p.L2);

    // Zero deflection: the joint rows of M qdd vanish; the modal rows are the virtual work a_i (g . normal).
    const Eigen::Vector2d u0 = holding(0.0);
    const VectorXd generalized = arm.mass_matrix(x.head(nq)) * arm.dynamics(x, u0).tail(nq);
    EXPECT_LE(generalized.head(2).cwiseAbs().maxCoeff(), 1e-12 * scale);
    EXPECT_LE((generalized.tail(m) - beam.mass_shape * g.dot(normal)).cwiseAbs().maxCoeff(), 1e-12 * scale);
    EXPECT_GT(u0.cwiseAbs().maxCoeff(), 0.01 * scale);

    // Deflected to the static equilibrium: no acceleration at all.
    const VectorXd delta =
        arm.stiffness_matrix().bottomRightCorner(m, m).ldlt().solve(beam.mass_shape * g.dot(normal));
    x.segment(2, m) = delta;
    const VectorXd at_equilibrium = arm.mass_matrix(x.head(nq)) *
                                    arm.dynamics(x, holding(beam.mass_shape.dot(delta))).tail(nq);
    EXPECT_LE(at_equilibrium.cwiseAbs().maxCoeff(), 1e-12 * scale) << "trial " << trial;
    EXPECT_GT(delta.cwiseAbs().maxCoeff(), 1e-3);
  }
}

// The effects cost nothing when off: parameters whose friction and gravity coefficients are zero (explicitly, even
// -0.0, with the shape parameters v_s, eps and c_L1 changed) give bit-identical results to the default arm.
TEST_P(ArmModes, ZeroEffectsBitIdenticalToDefault) {
  const FlexibleArm plain(params_with(GetParam()));
  ArmParams p = params_with(GetParam());
  p.viscous_1 = p.coulomb_2 = p.stribeck_1 = 0.0;
  p.gravity_x = -0.0;
  p.stribeck_velocity = 0.3;
  p.friction_smoothing = 0.2;
  p.c_L1 = 0.1;
  p.actuator_lag_2 = -0.0;
  const FlexibleArm zero(p);
  ASSERT_EQ(zero.nx(), 2 * zero.nq());
  ASSERT_EQ(zero.n_actuator_states(), 0);
  std::mt19937_64 rng(15);
  const VectorXd x = random_state(plain, rng);
  const VectorXd u = (VectorXd(2) << 7.0, -4.0).finished();
  MatrixXd A_plain, B_plain, A_zero, B_zero;
  plain.linearize(x, u, 0.01, 2, A_plain, B_plain);
  zero.linearize(x, u, 0.01, 2, A_zero, B_zero);
  EXPECT_TRUE((plain.step(x, u, 0.01, 3).array() == zero.step(x, u, 0.01, 3).array()).all());
  EXPECT_TRUE((plain.dynamics(x, u).array() == zero.dynamics(x, u).array()).all());
  EXPECT_TRUE((A_plain.array() == A_zero.array()).all());
  EXPECT_TRUE((B_plain.array() == B_zero.array()).all());
  EXPECT_EQ(plain.energy(x), zero.energy(x));
  // And an effect does change them.
  p.coulomb_1 = 1.0;
  EXPECT_FALSE((plain.step(x, u, 0.01).array() == FlexibleArm(p).step(x, u, 0.01).array()).all());
}

TEST_P(ArmModes, StepBatchEqualsStepOfEveryRow) {
  const FlexibleArm arm(params_with_effects(GetParam(), 0.01, true, true));
  std::mt19937_64 rng(16);
  const int n = 7;
  FlexibleArm::RowMatrix X(n, arm.nx()), U(n, 2);
  std::uniform_real_distribution<double> torque(-20.0, 20.0);
  for (int i = 0; i < n; ++i) {
    X.row(i) = random_state(arm, rng).transpose();
    U.row(i) << torque(rng), torque(rng);
  }
  const FlexibleArm::RowMatrix next = arm.step_batch(X, U, 0.01, 2);
  ASSERT_EQ(next.rows(), n);
  ASSERT_EQ(next.cols(), arm.nx());
  for (int i = 0; i < n; ++i) {
    const VectorXd expected = arm.step(X.row(i).transpose(), U.row(i).transpose(), 0.01, 2);
    EXPECT_TRUE((next.row(i).transpose().array() == expected.array()).all()) << "row " << i;
  }
  EXPECT_EQ(arm.step_batch(X.topRows(0), U.topRows(0), 0.01).rows(), 0);
  EXPECT_THROW(arm.step_batch(X, U.topRows(n - 1), 0.01), std::invalid_argument);
  EXPECT_THROW(arm.step_batch(X.leftCols(arm.nx() - 1), U, 0.01), std::invalid_argument);
  EXPECT_THROW(arm.step_batch(X, X, 0.01), std::invalid_argument);
  EXPECT_THROW(arm.step_batch(X, U, 0.0), std::invalid_argument);
  FlexibleArm::RowMatrix bad = X;
  bad(3, 1) = std::nan("");
  EXPECT_THROW(arm.step_batch(bad, U, 0.01), std::invalid_argument);
}

// ---- ArmParams -----------------------------------------------------------------------------------------

TEST(ArmParams, PerturbedScalesInertiaAndStiffnessByExactlyOnePlusMinusLevel) {
  const ArmParams p;
  const double level = 0.2;
  const ArmParams a = p.perturbed(level, 42);
  EXPECT_EQ(a.L1, p.L1);
  EXPECT_EQ(a.L2, p.L2);
  EXPECT_EQ(a.n_modes, p.n_modes);
  const double original[] = {p.m_L1, p.J_L1, p.I_h, p.rhoA, p.EI, p.M_j, p.I_j, p.m_L2};
  const double scaled[] = {a.m_L1, a.J_L1, a.I_h, a.rhoA, a.EI, a.M_j, a.I_j, a.m_L2};
  for (int i = 0; i < 8; ++i) {
    const bool up = scaled[i] == original[i] * (1 + level);
    const bool down = scaled[i] == original[i] * (1 - level);
    EXPECT_TRUE(up || down) << "parameter " << i;
  }
  EXPECT_EQ(a.fingerprint(), p.perturbed(level, 42).fingerprint());
  int differing_seeds = 0;
  for (std::uint64_t seed = 0; seed < 10; ++seed)
    differing_seeds += p.perturbed(level, seed).fingerprint() != p.perturbed(level, seed + 1).fingerprint();
  EXPECT_GE(differing_seeds, 8);
  EXPECT_THROW(p.perturbed(1.0, 0), std::invalid_argument);
  EXPECT_THROW(p.perturbed(-0.1, 0), std::invalid_argument);
}

TEST(ArmParams, ValidateNamesTheBadParameter) {
  ArmParams p;
  p.EI = -1.0;
  try {
    p.validate();
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("EI"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("-1"), std::string::npos);
  }
  p = ArmParams();
  p.n_modes = 5;
  EXPECT_THROW(FlexibleArm{p}, std::invalid_argument);
  p = ArmParams();
  p.damping_ratio = -0.1;
  EXPECT_THROW(FlexibleArm{p}, std::invalid_argument);
  p = ArmParams();
  p.m_L2 = std::nan("");
  EXPECT_THROW(FlexibleArm{p}, std::invalid_argument);
  const auto message = [](const ArmParams& bad) {
    try {
      bad.validate();
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no exception");
  };
  for (double ArmParams::*field : {&ArmParams::viscous_1, &ArmParams::viscous_2, &ArmParams::coulomb_1,
                                   &ArmParams::coulomb_2, &ArmParams::stribeck_1, &ArmParams::stribeck_2,
                                   &ArmParams::c_L1, &ArmParams::actuator_lag_1, &ArmParams::actuator_lag_2}) {
    p = ArmParams();
    p.*field = -0.5;
    EXPECT_NE(message(p).find(">= 0, got -0.5"), std::string::npos) << message(p);
    p.*field = 0.0;
    EXPECT_EQ(message(p), "no exception");
  }
  p = ArmParams();
  p.stribeck_velocity = 0.0;
  EXPECT_NE(message(p).find("ArmParams.stribeck_velocity: expected a finite value > 0"), std::string::npos);
  p = ArmParams();
  p.friction_smoothing = -1e-3;
  EXPECT_NE(message(p).find("ArmParams.friction_smoothing: expected a finite value > 0"), std::string::npos);
  p = ArmParams();
  p.gravity_y = std::numeric_limits<double>::infinity();
  EXPECT_NE(message(p).find("ArmParams.gravity_y: expected a finite value"), std::string::npos);
  p.gravity_y = -9.81;
  EXPECT_EQ(message(p), "no exception");
  p = ArmParams();
  p.viscous_2 = -1.0;
  EXPECT_NE(message(p).find("viscous_2"), std::string::npos);
  p = ArmParams();
  p.actuator_lag_1 = std::nan("");
  EXPECT_NE(message(p).find("ArmParams.actuator_lag_1: expected a finite value >= 0"), std::string::npos);
  for (int delay : {-1, 9}) {
    p = ArmParams();
    p.input_delay = delay;
    EXPECT_EQ(message(p), "ArmParams.input_delay: expected an integer in 0..8 [samples], got " + std::to_string(delay));
  }
  p.input_delay = 8;
  EXPECT_EQ(message(p), "no exception");
}

// Parameter sets without the effect fields keep the fingerprints they had before the fields existed (saved models
// carry them): literal values printed by the code of that time.
TEST(ArmParams, FingerprintOfParametersWithoutEffectsUnchanged) {
  EXPECT_EQ(ArmParams().fingerprint(), "5a89afec2e81ea79");
  EXPECT_EQ(params_with(3, 0.0).fingerprint(), "c6ec20794968ebfe");
  ArmParams p;
  for (double ArmParams::*field : {&ArmParams::viscous_1, &ArmParams::viscous_2, &ArmParams::coulomb_1,
                                   &ArmParams::coulomb_2, &ArmParams::stribeck_1, &ArmParams::stribeck_2,
                                   &ArmParams::stribeck_velocity, &ArmParams::friction_smoothing,
                                   &ArmParams::gravity_x, &ArmParams::gravity_y, &ArmParams::c_L1,
                                   &ArmParams::actuator_lag_1, &ArmParams::actuator_lag_2}) {
    const double original = p.*field;
    p.*field = original + 0.25;
    EXPECT_NE(p.fingerprint(), "5a89afec2e81ea79");
    EXPECT_EQ(p.fingerprint(), ArmParams(p).fingerprint());
    p.*field = original;
    EXPECT_EQ(p.fingerprint(), "5a89afec2e81ea79");
  }
  p.input_delay = 1;
  EXPECT_NE(p.fingerprint(), "5a89afec2e81ea79");
  p.input_delay = 0;
  EXPECT_EQ(p.fingerprint(), "5a89afec2e81ea79");
  p.gravity_x = 1.0;
  ArmParams q = p;
  q.gravity_x = 2.0;
  EXPECT_NE(p.fingerprint(), q.fingerprint());
  // perturbed() keeps the effect fields as they are.
  p.coulomb_2 = 3.0;
  p.actuator_lag_2 = 0.04;
  p.input_delay = 3;
  const ArmParams perturbed = p.perturbed(0.3, 5);
  EXPECT_EQ(perturbed.gravity_x, 1.0);
  EXPECT_EQ(perturbed.coulomb_2, 3.0);
  EXPECT_EQ(perturbed.c_L1, p.c_L1);
  EXPECT_EQ(perturbed.stribeck_velocity, p.stribeck_velocity);
  EXPECT_EQ(perturbed.actuator_lag_2, 0.04);
  EXPECT_EQ(perturbed.input_delay, 3);
}

TEST(FlexibleArm, RejectsBadInput) {
  const FlexibleArm arm(params_with(2));
  const VectorXd x = VectorXd::Zero(arm.nx()), u = VectorXd::Zero(2);
  VectorXd nan_x = x;
  nan_x[3] = std::nan("");
  MatrixXd A, B;
  EXPECT_THROW(arm.step(VectorXd::Zero(3), u, 0.01), std::invalid_argument);
  EXPECT_THROW(arm.step(nan_x, u, 0.01), std::invalid_argument);
  EXPECT_THROW(arm.step(x, VectorXd::Zero(3), 0.01), std::invalid_argument);
  EXPECT_THROW(arm.step(x, u, 0.0), std::invalid_argument);
  EXPECT_THROW(arm.step(x, u, 0.01, 0), std::invalid_argument);
  EXPECT_THROW(arm.linearize(x, u, -0.01, 1, A, B), std::invalid_argument);
  EXPECT_THROW(arm.dynamics(nan_x, u), std::invalid_argument);
  EXPECT_THROW(arm.mass_matrix(VectorXd::Zero(2)), std::invalid_argument);
  EXPECT_THROW(arm.bias(VectorXd::Zero(4), VectorXd::Zero(5)), std::invalid_argument);
  EXPECT_THROW(arm.tip_position(nan_x), std::invalid_argument);
  EXPECT_THROW(arm.tip_jacobian(VectorXd::Zero(9)), std::invalid_argument);
  EXPECT_THROW(arm.energy(nan_x), std::invalid_argument);
}

// ---- the arm with its actuators ---------------------------------------------------------------------------

ArmParams with_actuators(int n_modes, double lag_1, double lag_2, int delay) {
  ArmParams p = params_with(n_modes);
  p.actuator_lag_1 = lag_1;
  p.actuator_lag_2 = lag_2;
  p.input_delay = delay;
  return p;
}

TEST_P(ArmModes, ActuatorStateLayout) {
  const int nq = 2 + GetParam();
  const FlexibleArm lagged(with_actuators(GetParam(), 0.0, 0.03, 0));
  EXPECT_EQ(lagged.physical_nx(), 2 * nq);
  EXPECT_EQ(lagged.n_actuator_states(), 2);
  EXPECT_EQ(lagged.nx(), 2 * nq + 2);
  const FlexibleArm both(with_actuators(GetParam(), 0.05, 0.03, 3));
  EXPECT_EQ(both.n_actuator_states(), 8);
  EXPECT_EQ(both.nx(), 2 * nq + 8);
  const FlexibleArm delayed(with_actuators(GetParam(), 0.0, 0.0, 2));
  EXPECT_EQ(delayed.nx(), 2 * nq + 4);
  EXPECT_LE(FlexibleArm(with_actuators(4, 0.1, 0.1, ArmParams::kMaxInputDelay)).nx(), FlexibleArm::kMaxStates);
  // The arm's kinematics, energy and inertia stay on [q, qdot]: zero tip Jacobian on the actuator columns, the
  // plain arm's energy.
  const FlexibleArm plain(params_with(GetParam()));
  std::mt19937_64 rng(21);
  const VectorXd x = random_state(both, rng);
  const VectorXd arm_state = x.head(2 * nq);
  EXPECT_EQ(both.energy(x), plain.energy(arm_state));
  EXPECT_TRUE((both.tip_position(x).array() == plain.tip_position(arm_state).array()).all());
  const MatrixXd J = both.tip_jacobian(x);
  EXPECT_TRUE((J.leftCols(2 * nq).array() == plain.tip_jacobian(arm_state).array()).all());
  EXPECT_EQ(max_abs(J.rightCols(8)), 0.0);
  EXPECT_THROW(both.dynamics(x, VectorXd::Zero(2)), std::logic_error);
  EXPECT_THROW(both.step(arm_state, VectorXd::Zero(2), 0.01), std::invalid_argument);
}

// Lag on both joints or one, delays 0, 1 and 3 (and a delay alone), one and ten substeps: the exact Jacobians of
// step() against central differences of it.
TEST_P(ArmModes, ActuatedLinearizeMatchesCentralDifferencesOfStep) {
  std::mt19937_64 rng(22);
  std::uniform_real_distribution<double> torque(-20.0, 20.0);
  const double dt = 0.01, eps = 1e-6;
  struct Case {
    double lag_1, lag_2;
    int delay;
  };
  for (const Case c : {Case{0.05, 0.03, 0}, Case{0.0, 0.04, 1}, Case{0.03, 0.0, 3}, Case{0.05, 0.07, 3},
                       Case{0.0, 0.0, 1}, Case{0.0, 0.0, 3}}) {
    const FlexibleArm arm(with_actuators(GetParam(), c.lag_1, c.lag_2, c.delay));
    for (int substeps : {1, 10}) {
      const VectorXd x = random_state(arm, rng, 1.5, 0.1, 1.5);
      const VectorXd u = (VectorXd(2) << torque(rng), torque(rng)).finished();
      MatrixXd A, B;
      arm.linearize(x, u, dt, substeps, A, B);
      MatrixXd A_fd, B_fd;
      central_differences(arm, x, u, dt, substeps, eps, eps, A_fd, B_fd);
      const std::string label = "lag " + std::to_string(c.lag_1) + ", " + std::to_string(c.lag_2) + " delay " +
                                std::to_string(c.delay) + " substeps " + std::to_string(substeps);
      EXPECT_LE(max_abs(A - A_fd), 1e-6 * max_abs(A_fd)) << label;
      EXPECT_LE(max_abs(B - B_fd), 1e-6 * max_abs(B_fd)) << label;
      ArmWorkspace ws(arm);
      VectorXd from_step(arm.nx()), from_linearize(arm.nx());
      arm.step_into(x, u, dt, substeps, from_step, ws);
      arm.linearize_into(x, u, dt, substeps, from_linearize, A, B, ws);
      EXPECT_LE(max_abs(from_step - from_linearize), 1e-14) << label;
    }
  }
}

// A delay of d samples: the arm with delay d under u_0, u_1, ... is the plain arm under 0 (d times), u_0, ...,
// bit for bit, and its queue holds the last d commands, oldest first.
TEST_P(ArmModes, InputDelayShiftsTheResponseByExactlyDSamples) {
  const FlexibleArm plain(params_with(GetParam()));
  std::mt19937_64 rng(23);
  std::uniform_real_distribution<double> torque(-20.0, 20.0);
  for (int delay : {1, 3}) {
    const FlexibleArm delayed(with_actuators(GetParam(), 0.0, 0.0, delay));
    const int n = 40, nx = plain.nx();
    std::vector<VectorXd> inputs;
    for (int k = 0; k < n; ++k) inputs.push_back((VectorXd(2) << torque(rng), torque(rng)).finished());
    VectorXd x = VectorXd::Zero(nx), z = VectorXd::Zero(delayed.nx());
    for (int k = 0; k < n; ++k) {
      x = plain.step(x, k >= delay ? inputs[k - delay] : VectorXd::Zero(2), 0.01, 3);
      z = delayed.step(z, inputs[k], 0.01, 3);
      ASSERT_TRUE((z.head(nx).array() == x.array()).all()) << "delay " << delay << " sample " << k;
      for (int j = 0; j < delay; ++j) {
        const VectorXd queued = k - delay + 1 + j >= 0 ? inputs[k - delay + 1 + j] : VectorXd::Zero(2);
        EXPECT_TRUE((z.segment(nx + 2 * j, 2).array() == queued.array()).all()) << "queue " << j;
      }
    }
    EXPECT_GT(x.head(2).cwiseAbs().maxCoeff(), 1e-3);
  }
}

// The lag's step response from zero: tau after n samples = u (1 - e^(-n dt / T)) (63 % at n dt = T), and the
// joint-1 angular momentum p = (M qdot)_0 -- theta1 is cyclic without gravity, and neither K nor D acts on the
// joints, so dp/dt is the joint-1 torque -- equals its integral u (t - T (1 - e^(-t / T))).
TEST_P(ArmModes, LagStepResponseIsFirstOrder) {
  const double T1 = 0.05, T2 = 0.03, dt = 0.01;
  const FlexibleArm arm(with_actuators(GetParam(), T1, T2, 0));
  const int nq = arm.nq(), nx = arm.physical_nx();
  const Eigen::Vector2d u(6.0, -4.0);
  VectorXd x = VectorXd::Zero(arm.nx());
  for (int n = 1; n <= 30; ++n) {
    x = arm.step(x, u, dt, 10);
    const double t = n * dt;
    EXPECT_NEAR(x[nx], u[0] * (1.0 - std::exp(-t / T1)), 1e-12 * std::abs(u[0])) << "sample " << n;
    EXPECT_NEAR(x[nx + 1], u[1] * (1.0 - std::exp(-t / T2)), 1e-12 * std::abs(u[1])) << "sample " << n;
    const double momentum = arm.mass_matrix(x.head(nq)).row(0).dot(x.segment(nq, nq));
    const double impulse = u[0] * (t - T1 * (1.0 - std::exp(-t / T1)));
    EXPECT_NEAR(momentum, impulse, 1e-6 * std::abs(impulse)) << "sample " << n;
  }
  VectorXd y = VectorXd::Zero(arm.nx());
  for (int n = 0; n < 5; ++n) y = arm.step(y, u, dt, 10);  // 5 dt = T1
  EXPECT_NEAR(y[nx] / u[0], 1.0 - std::exp(-1.0), 1e-12);
}

TEST_P(ArmModes, ActuatedStepBatchEqualsStepOfEveryRow) {
  const FlexibleArm arm(with_actuators(GetParam(), 0.05, 0.0, 2));
  std::mt19937_64 rng(24);
  const int n = 5;
  FlexibleArm::RowMatrix X(n, arm.nx()), U(n, 2);
  std::uniform_real_distribution<double> torque(-20.0, 20.0);
  for (int i = 0; i < n; ++i) {
    X.row(i) = random_state(arm, rng).transpose();
    U.row(i) << torque(rng), torque(rng);
  }
  const FlexibleArm::RowMatrix next = arm.step_batch(X, U, 0.01, 4);
  for (int i = 0; i < n; ++i) {
    const VectorXd expected = arm.step(X.row(i).transpose(), U.row(i).transpose(), 0.01, 4);
    EXPECT_TRUE((next.row(i).transpose().array() == expected.array()).all()) << "row " << i;
  }
}

#ifdef LBMPC_COUNT_MALLOC
TEST_P(ArmModes, ControlLoopCallsDoNotAllocate) {
  for (const int effects : {0, 1, 2}) {  // none, friction and gravity, those plus the actuators (the largest nx)
    ArmParams p = effects > 0 ? params_with_effects(GetParam(), 0.01, true, true) : params_with(GetParam());
    if (effects == 2) {
      p.actuator_lag_1 = 0.05;
      p.input_delay = ArmParams::kMaxInputDelay;
    }
    const FlexibleArm arm(p);
    ArmWorkspace ws(arm);
    std::mt19937_64 rng(9);
    const VectorXd x = random_state(arm, rng);
    const VectorXd u = (VectorXd(2) << 1.0, 2.0).finished();
    VectorXd next(arm.nx());
    MatrixXd A(arm.nx(), arm.nx()), B(arm.nx(), 2), J(2, arm.nx());
    Eigen::Vector2d tip;
    malloc_count = 0;
    counting_mallocs = true;
    for (int k = 0; k < 3; ++k) {
      arm.step_into(x, u, 0.01, 2, next, ws);
      arm.linearize_into(x, u, 0.01, 2, next, A, B, ws);
      arm.tip_position_into(x, tip);
      arm.tip_jacobian_into(x, J);
    }
    counting_mallocs = false;
    EXPECT_EQ(malloc_count.load(), 0);
    counting_mallocs = true;  // the counter does see the allocating public call
    const VectorXd allocated = arm.step(x, u, 0.01);
    counting_mallocs = false;
    EXPECT_GT(malloc_count.load(), 0);
    EXPECT_TRUE(next.allFinite() && A.allFinite() && B.allFinite() && J.allFinite() && tip.allFinite())
        << "effects " << effects;
  }
}
#endif

}  // namespace
