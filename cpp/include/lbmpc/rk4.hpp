#pragma once
// Classical fourth-order Runge-Kutta for xdot = f(x, u) with u held over the step, and the exact Jacobians of
// the discrete map (chain rule through the four stages). Fixed-size Eigen types: everything lives on the stack.
#include "lbmpc/eigen_abi.hpp"
#include <Eigen/Core>

namespace lbmpc {

/// x_next = RK4 over dt [s] in `substeps` equal steps, for N states and M inputs. rhs(x, u, xdot) writes f(x, u).
template <int N, int M, class Rhs>
void rk4_integrate(const Rhs& rhs, const Eigen::Matrix<double, N, 1>& x, const Eigen::Matrix<double, M, 1>& u, double dt,
                   int substeps, Eigen::Matrix<double, N, 1>& x_next) {
  using Vector = Eigen::Matrix<double, N, 1>;
  const double h = dt / substeps;
  Vector state = x, stage, slope, slope_sum;
  for (int step = 0; step < substeps; ++step) {
    rhs(state, u, slope);  // k1
    slope_sum = slope;
    stage = state + (0.5 * h) * slope;
    rhs(stage, u, slope);  // k2
    slope_sum += 2.0 * slope;
    stage = state + (0.5 * h) * slope;
    rhs(stage, u, slope);  // k3
    slope_sum += 2.0 * slope;
    stage = state + h * slope;
    rhs(stage, u, slope);  // k4
    slope_sum += slope;
    state += (h / 6.0) * slope_sum;
  }
  x_next = state;
}

/// As rk4_integrate, with A = d x_next / d x (N x N) and B = d x_next / d u (N x M).
/// rhs_linearized(x, u, xdot, f_x, f_u) writes f and its Jacobians df/dx (N x N), df/du (N x M).
template <int N, int M, class RhsLinearized>
void rk4_integrate_linearized(const RhsLinearized& rhs_linearized, const Eigen::Matrix<double, N, 1>& x,
                              const Eigen::Matrix<double, M, 1>& u, double dt, int substeps,
                              Eigen::Matrix<double, N, 1>& x_next, Eigen::Matrix<double, N, N>& A,
                              Eigen::Matrix<double, N, M>& B) {
  using Vector = Eigen::Matrix<double, N, 1>;
  using StateMatrix = Eigen::Matrix<double, N, N>;
  using InputMatrix = Eigen::Matrix<double, N, M>;
  const double h = dt / substeps;
  Vector state = x, stage, slope, slope_sum;
  StateMatrix f_x, stage_x, slope_x, slope_sum_x, step_x;
  InputMatrix f_u, stage_u, slope_u, slope_sum_u;
  A.setIdentity();
  B.setZero();
  // Stage c: slope k_c = f(x + a_c h k_{c-1}); d k_c = f_x (I + a_c h d k_{c-1}) on x, f_x a_c h d k_{c-1} + f_u on u.
  const double stage_factor[4] = {0.0, 0.5, 0.5, 1.0};
  const double sum_weight[4] = {1.0, 2.0, 2.0, 1.0};
  for (int step = 0; step < substeps; ++step) {
    for (int c = 0; c < 4; ++c) {
      if (c == 0) {
        rhs_linearized(state, u, slope, f_x, f_u);
        slope_x = f_x;
        slope_u = f_u;
        slope_sum = slope;
        slope_sum_x = slope_x;
        slope_sum_u = slope_u;
        continue;
      }
      const double a = stage_factor[c] * h;
      stage = state + a * slope;
      stage_x = a * slope_x;
      stage_x.diagonal().array() += 1.0;
      stage_u = a * slope_u;
      rhs_linearized(stage, u, slope, f_x, f_u);
      // lazyProduct: Eigen would run these small fixed-size products as blocked GEMM.
      slope_x.noalias() = f_x.lazyProduct(stage_x);
      slope_u = f_u;
      slope_u.noalias() += f_x.lazyProduct(stage_u);
      slope_sum += sum_weight[c] * slope;
      slope_sum_x += sum_weight[c] * slope_x;
      slope_sum_u += sum_weight[c] * slope_u;
    }
    state += (h / 6.0) * slope_sum;
    // One step: x+ = x + h/6 sum; its Jacobians compose with those of the earlier substeps.
    step_x = (h / 6.0) * slope_sum_x;
    step_x.diagonal().array() += 1.0;
    slope_x.noalias() = step_x.lazyProduct(A);
    A = slope_x;
    slope_u.noalias() = step_x.lazyProduct(B);
    B = slope_u + (h / 6.0) * slope_sum_u;
  }
  x_next = state;
}

}  // namespace lbmpc
