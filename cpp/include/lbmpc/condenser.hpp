#pragma once
#include "lbmpc/eigen_abi.hpp"
#include <Eigen/Core>

namespace lbmpc {

/// Linearization of the prediction along a guess of the inputs, stage by stage, for a horizon of H steps.
/// Filled by the caller before Condenser::condense(); sized once. Stage l = 0..H-1 maps x_l, u_l to x_{l+1}.
struct LinearizedPrediction {
  LinearizedPrediction(int nx, int nu, int horizon);

  int nx, nu, horizon;
  Eigen::MatrixXd A;         ///< nx x (nx H): block l = d x_{l+1} / d x_l
  Eigen::MatrixXd B;         ///< nx x (nu H): block l = d x_{l+1} / d u_l
  Eigen::MatrixXd states;    ///< nx x (H+1): x_0 (measured) .. x_H along the guess (nominal + residual rollout)
  Eigen::MatrixXd tip;       ///< 2 x H: tip position [m] at x_1 .. x_H
  Eigen::MatrixXd tip_jacobian;  ///< 2 x (nx H): block l-1 = d tip / d x at x_l, l = 1..H
  Eigen::MatrixXd u_guess;   ///< nu x H: the guessed inputs u_0 .. u_{H-1} [N m]
  Eigen::VectorXd u_prev;    ///< nu: the input applied at the previous sample [N m]

  auto A_block(int l) { return A.middleCols(l * nx, nx); }
  auto B_block(int l) { return B.middleCols(l * nu, nu); }
  auto tip_jacobian_block(int l) { return tip_jacobian.middleCols(l * nx, nx); }
};

/// Targets and weights of the cost
///   J = sum_{l=1..H} |tip_l - r_l|^2_Q + sum_{l=1..H-1} |x_l - xr_l|^2_W + |x_H - xr_H|^2_T
///       + sum_{l=0..H-1} |du_l - dr_l|^2_R.
struct CondenserCost {
  CondenserCost(int nx, int nu, int horizon);

  Eigen::MatrixXd tip_ref;       ///< 2 x H: tip reference r_1 .. r_H [m]
  Eigen::MatrixXd state_ref;     ///< nx x H: state reference xr_1 .. xr_H
  Eigen::Matrix2d tip_weight;    ///< Q, 2 x 2 symmetric PSD [1/m^2]
  Eigen::VectorXd state_weight;  ///< diag(W), nx, >= 0 (stages 1..H-1)
  Eigen::MatrixXd terminal_weight;  ///< T, nx x nx symmetric PSD (stage H), e.g. an LQR cost-to-go
  Eigen::VectorXd du_weight;     ///< diag(R), nu, > 0 [1/(N m)^2]
  Eigen::MatrixXd du_ref;        ///< nu x H: increment reference dr_0 .. dr_{H-1} [N m] (zero: plain du penalty)
};

/// Condensing of the linearized prediction into a dense QP in dU = [du_0 .. du_{H-1}] (n = nu H variables):
///   minimize 1/2 dU' P dU + q(d)' dU   subject to   lower <= [I; G] dU <= upper,
/// with u_l = u_prev + sum_{j<=l} du_j (u = u_prev + G dU, G lower block-triangular of identities), and d the
/// deviation of the initial state from the linearization's x_0 (lin.states.col(0)): q(d) = q + Q_x d, first order
/// through the state sensitivities x_l = .. + (A_{l-1} .. A_0) d (the real-time iteration's feedback).
/// P is the Gauss-Newton Hessian of J; 1/2 dU' P dU + q(d)' dU + constant(d) equals J of the linearized model.
/// All memory is laid out in the constructor; condense() does not allocate. O(H^2 nx^2 nu) per condense().
class Condenser {
 public:
  Condenser(int nx, int nu, int horizon);

  int nx() const { return nx_; }
  int nu() const { return nu_; }
  int horizon() const { return horizon_; }
  int n_variables() const { return nu_ * horizon_; }
  int n_constraints() const { return 2 * nu_ * horizon_; }

  /// Builds P, q, Q_x, constant() and the sensitivities from the linearization and the cost.
  void condense(const LinearizedPrediction& lin, const CondenserCost& cost);
  /// Bounds of the rows [I; G]: |du_l| <= du_max and |u_prev + sum du| <= u_max, per joint (nu each, > 0).
  void set_bounds(const Eigen::Ref<const Eigen::VectorXd>& u_prev, const Eigen::Ref<const Eigen::VectorXd>& u_max,
                  const Eigen::Ref<const Eigen::VectorXd>& du_max);

  const Eigen::MatrixXd& hessian() const { return P_; }  ///< P, n x n, symmetric (both triangles filled)
  const Eigen::VectorXd& gradient() const { return q_; }  ///< q = q(0), n
  const Eigen::MatrixXd& gradient_state_gain() const { return q_state_gain_; }  ///< Q_x = d q / d x_0, n x nx
  /// q(d) = q + Q_x d into `out` (n), for the deviation d (nx) of the initial state.
  void gradient_at(const Eigen::Ref<const Eigen::VectorXd>& deviation, Eigen::Ref<Eigen::VectorXd> out) const;
  double constant() const { return constant_; }  ///< J of the linearized model at dU = 0 (d = 0)
  /// J of the linearized model at dU = 0 with the initial state deviating by d (nx).
  double constant_at(const Eigen::Ref<const Eigen::VectorXd>& deviation) const;
  const Eigen::MatrixXd& constraint_matrix() const { return constraints_; }  ///< [I; G], 2n x n, constant
  const Eigen::VectorXd& lower() const { return lower_; }  ///< 2n
  const Eigen::VectorXd& upper() const { return upper_; }  ///< 2n
  /// d x_l / d u_j of the linearized model, (nx H) x (nu H): row block l-1 = x_l, column block j = u_j.
  auto input_sensitivity() const { return sensitivity_.rightCols(nu_ * horizon_); }
  /// d x_l / d x_0 = A_{l-1} .. A_0, (nx H) x nx: row block l-1 = x_l.
  auto state_sensitivity() const { return sensitivity_.leftCols(nx_); }

  /// Predicted states x_1..x_H (nx x H) and tips (2 x H) of the linearized model for the increments dU and the
  /// initial-state deviation d (nx).
  void predict(const LinearizedPrediction& lin, const Eigen::Ref<const Eigen::VectorXd>& dU,
               const Eigen::Ref<const Eigen::VectorXd>& deviation, Eigen::Ref<Eigen::MatrixXd> states,
               Eigen::Ref<Eigen::MatrixXd> tips);
  /// Inputs u = u_prev + G dU as nu x H.
  void inputs(const Eigen::Ref<const Eigen::VectorXd>& u_prev, const Eigen::Ref<const Eigen::VectorXd>& dU,
              Eigen::Ref<Eigen::MatrixXd> u) const;

 private:
  template <int NX>
  void propagate_sensitivities(const LinearizedPrediction& lin);  ///< sensitivity_ (NX: nx or Eigen::Dynamic)
  template <int NX>
  void accumulate_hessian_rows(const LinearizedPrediction& lin);  ///< input_hessian_'s lower block triangle

  int nx_, nu_, horizon_;
  // The initial state is treated as nx more "inputs" in front of the nu H real ones: the state columns come out of
  // the same recursions as the input columns.
  Eigen::MatrixXd sensitivity_;    // [d x / d x_0, d x / d u]: (nx H) x (nx + n)
  Eigen::MatrixXd stage_hessian_;  // nx x (nx H): Hx_l for x_l, l = 1..H
  Eigen::MatrixXd stage_gradient_;  // nx x H: g_l
  Eigen::MatrixXd costate_;        // nx x H: backward sums for the gradient
  Eigen::MatrixXd hessian_rows_[2];  // nx x (nx + n): backward sums M_i for one block row (i % 2)
  Eigen::MatrixXd input_hessian_;  // [S_u' Hx S_x, S_u' Hx S_u] in the inputs u, n x (nx + n)
  Eigen::VectorXd input_gradient_;  // S' g in the inputs u, n
  Eigen::VectorXd input_offset_;   // u_prev stacked - u_guess, n
  Eigen::VectorXd input_scratch_;  // n
  Eigen::VectorXd state_scratch_;  // nx H
  Eigen::VectorXd state_error_, weighted_state_error_;  // nx
  Eigen::MatrixXd weighted_jacobian_;  // 2 x nx: Q C
  Eigen::MatrixXd P_;
  Eigen::VectorXd q_;
  Eigen::MatrixXd q_state_gain_;   // n x nx
  double constant_ = 0.0;
  Eigen::VectorXd constant_state_gradient_;  // nx: d constant / d x_0
  Eigen::MatrixXd constant_state_hessian_;   // nx x nx: 1/2 d^2 constant / d x_0^2
  Eigen::MatrixXd constraints_;
  Eigen::VectorXd lower_, upper_;
};

}  // namespace lbmpc
