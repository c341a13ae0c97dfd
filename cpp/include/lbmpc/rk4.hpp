#pragma once
// Classical fourth-order Runge-Kutta for xdot = f(x, u) with u held over the step, and the exact Jacobians of
// the discrete map (chain rule through the four stages). Allocation-free: every buffer has a compile-time
// maximum size.
#include "lbmpc/eigen_abi.hpp"
#include <Eigen/Core>

namespace lbmpc {

/// Scratch memory of rk4_integrate / rk4_integrate_linearized, for up to MaxStates states and MaxInputs inputs.
template <int MaxStates, int MaxInputs>
struct Rk4Scratch {
  using Vector = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, MaxStates, 1>;
  using StateMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, MaxStates, MaxStates>;
  using InputMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, MaxStates, MaxInputs>;

  Vector state, stage, slope, slope_sum;
  StateMatrix f_x, stage_x, slope_x, slope_sum_x, step_x, total_x, product_x;
  InputMatrix f_u, stage_u, slope_u, slope_sum_u, step_u, total_u, product_u;

  /// Sizes every buffer for n states and m inputs (n <= MaxStates, m <= MaxInputs).
  void resize(Eigen::Index n, Eigen::Index m) {
    for (Vector* v : {&state, &stage, &slope, &slope_sum}) v->setZero(n);
    for (StateMatrix* a : {&f_x, &stage_x, &slope_x, &slope_sum_x, &step_x, &total_x, &product_x}) a->setZero(n, n);
    for (InputMatrix* b : {&f_u, &stage_u, &slope_u, &slope_sum_u, &step_u, &total_u, &product_u}) b->setZero(n, m);
  }
};

/// x_next = RK4 over dt [s] in `substeps` equal steps. rhs(x, u, xdot) writes f(x, u) into xdot.
template <class Rhs, int MaxStates, int MaxInputs>
void rk4_integrate(const Rhs& rhs, const Eigen::Ref<const Eigen::VectorXd>& x,
                   const Eigen::Ref<const Eigen::VectorXd>& u, double dt, int substeps,
                   Eigen::Ref<Eigen::VectorXd> x_next, Rk4Scratch<MaxStates, MaxInputs>& s) {
  const double h = dt / substeps;
  s.state = x;
  for (int step = 0; step < substeps; ++step) {
    rhs(s.state, u, s.slope);  // k1
    s.slope_sum = s.slope;
    s.stage = s.state + (0.5 * h) * s.slope;
    rhs(s.stage, u, s.slope);  // k2
    s.slope_sum += 2.0 * s.slope;
    s.stage = s.state + (0.5 * h) * s.slope;
    rhs(s.stage, u, s.slope);  // k3
    s.slope_sum += 2.0 * s.slope;
    s.stage = s.state + h * s.slope;
    rhs(s.stage, u, s.slope);  // k4
    s.slope_sum += s.slope;
    s.state += (h / 6.0) * s.slope_sum;
  }
  x_next = s.state;
}

/// As rk4_integrate, with A = d x_next / d x (n x n) and B = d x_next / d u (n x m).
/// rhs_linearized(x, u, xdot, f_x, f_u) writes f and its Jacobians df/dx (n x n), df/du (n x m).
template <class RhsLinearized, int MaxStates, int MaxInputs>
void rk4_integrate_linearized(const RhsLinearized& rhs_linearized, const Eigen::Ref<const Eigen::VectorXd>& x,
                              const Eigen::Ref<const Eigen::VectorXd>& u, double dt, int substeps,
                              Eigen::Ref<Eigen::VectorXd> x_next, Eigen::Ref<Eigen::MatrixXd> A,
                              Eigen::Ref<Eigen::MatrixXd> B, Rk4Scratch<MaxStates, MaxInputs>& s) {
  const double h = dt / substeps;
  const Eigen::Index n = x.size();
  s.state = x;
  s.total_x.setIdentity(n, n);
  s.total_u.setZero(n, u.size());
  // Stage c: slope k_c = f(x + a_c h k_{c-1}); d k_c = f_x (I + a_c h d k_{c-1}) on x, f_x a_c h d k_{c-1} + f_u on u.
  const double stage_factor[4] = {0.0, 0.5, 0.5, 1.0};
  const double sum_weight[4] = {1.0, 2.0, 2.0, 1.0};
  for (int step = 0; step < substeps; ++step) {
    for (int c = 0; c < 4; ++c) {
      if (c == 0) {
        s.stage = s.state;
        s.stage_x.setIdentity(n, n);
        s.stage_u.setZero();
      } else {
        const double a = stage_factor[c] * h;
        s.stage = s.state + a * s.slope;
        s.stage_x = a * s.slope_x;
        s.stage_x.diagonal().array() += 1.0;
        s.stage_u = a * s.slope_u;
      }
      rhs_linearized(s.stage, u, s.slope, s.f_x, s.f_u);
      s.slope_x.noalias() = s.f_x.lazyProduct(s.stage_x);
      s.slope_u.noalias() = s.f_x.lazyProduct(s.stage_u);
      s.slope_u += s.f_u;
      if (c == 0) {
        s.slope_sum = s.slope;
        s.slope_sum_x = s.slope_x;
        s.slope_sum_u = s.slope_u;
      } else {
        s.slope_sum += sum_weight[c] * s.slope;
        s.slope_sum_x += sum_weight[c] * s.slope_x;
        s.slope_sum_u += sum_weight[c] * s.slope_u;
      }
    }
    s.state += (h / 6.0) * s.slope_sum;
    // One step: x+ = x + h/6 sum; its Jacobians compose with those of the earlier substeps.
    s.step_x = (h / 6.0) * s.slope_sum_x;
    s.step_x.diagonal().array() += 1.0;
    s.step_u = (h / 6.0) * s.slope_sum_u;
    s.product_x.noalias() = s.step_x.lazyProduct(s.total_x);
    s.total_x = s.product_x;
    s.product_u.noalias() = s.step_x.lazyProduct(s.total_u);
    s.total_u = s.product_u + s.step_u;
  }
  x_next = s.state;
  A = s.total_x;
  B = s.total_u;
}

}  // namespace lbmpc
