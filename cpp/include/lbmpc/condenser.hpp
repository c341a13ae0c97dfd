#pragma once
#include "lbmpc/eigen_abi.hpp"
#include <Eigen/Core>

#include "lbmpc/cache_warmer.hpp"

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
///   minimize 1/2 dU' P dU + q' dU   subject to   lower <= [I; G] dU <= upper,
/// with u_l = u_prev + sum_{j<=l} du_j (u = u_prev + G dU, G lower block-triangular of identities).
/// P is the Gauss-Newton Hessian of J; 1/2 dU' P dU + q' dU + constant() equals J of the linearized model.
/// All memory is laid out in the constructor; condense() does not allocate. O(H^2 nx^2 nu) per condense().
class Condenser {
 public:
  Condenser(int nx, int nu, int horizon);

  int nx() const { return nx_; }
  int nu() const { return nu_; }
  int horizon() const { return horizon_; }
  int n_variables() const { return nu_ * horizon_; }
  int n_constraints() const { return 2 * nu_ * horizon_; }

  /// Builds P, q, constant() and the sensitivities from the linearization and the cost.
  void condense(const LinearizedPrediction& lin, const CondenserCost& cost);
  /// Bounds of the rows [I; G]: |du_l| <= du_max and |u_prev + sum du| <= u_max, per joint (nu each, > 0).
  void set_bounds(const Eigen::Ref<const Eigen::VectorXd>& u_prev, const Eigen::Ref<const Eigen::VectorXd>& u_max,
                  const Eigen::Ref<const Eigen::VectorXd>& du_max);

  const Eigen::MatrixXd& hessian() const { return P_; }  ///< P, n x n, symmetric (both triangles filled)
  const Eigen::VectorXd& gradient() const { return q_; }  ///< q, n
  double constant() const { return constant_; }           ///< J of the linearized model at dU = 0
  const Eigen::MatrixXd& constraint_matrix() const { return constraints_; }  ///< [I; G], 2n x n, constant
  const Eigen::VectorXd& lower() const { return lower_; }  ///< 2n
  const Eigen::VectorXd& upper() const { return upper_; }  ///< 2n
  /// d x_{l} / d u_j of the linearized model, (nx H) x (nu H): row block l-1 = x_l, column block j = u_j.
  const Eigen::MatrixXd& sensitivity() const { return sensitivity_; }

  /// Predicted states x_1..x_H (nx x H) and tips (2 x H) of the linearized model for the increments dU.
  void predict(const LinearizedPrediction& lin, const Eigen::Ref<const Eigen::VectorXd>& dU,
               Eigen::Ref<Eigen::MatrixXd> states, Eigen::Ref<Eigen::MatrixXd> tips);
  /// Registers all of its buffers with `warmer` (in the order condense() first reads them).
  void add_memory_to(CacheWarmer& warmer) const;
  /// Inputs u = u_prev + G dU as nu x H.
  void inputs(const Eigen::Ref<const Eigen::VectorXd>& u_prev, const Eigen::Ref<const Eigen::VectorXd>& dU,
              Eigen::Ref<Eigen::MatrixXd> u) const;

 private:
  int nx_, nu_, horizon_;
  Eigen::MatrixXd sensitivity_;   // S
  Eigen::MatrixXd stage_hessian_;  // nx x (nx H): Hx_l for x_l, l = 1..H
  Eigen::MatrixXd stage_gradient_;  // nx x H: g_l
  Eigen::MatrixXd costate_;        // nx x H: backward sums for the gradient
  Eigen::MatrixXd hessian_rows_, hessian_rows_next_;  // nx x n: backward sums M_i for one block row
  Eigen::MatrixXd input_hessian_;  // S' Hx S in the inputs u, n x n
  Eigen::VectorXd input_gradient_;  // S' g in the inputs u, n
  Eigen::VectorXd input_offset_;   // u_prev stacked - u_guess, n
  Eigen::VectorXd input_scratch_;  // n
  Eigen::VectorXd state_scratch_;  // nx H
  Eigen::VectorXd state_error_, weighted_state_error_;  // nx
  Eigen::MatrixXd weighted_jacobian_;  // 2 x nx: Q C
  Eigen::MatrixXd P_;
  Eigen::VectorXd q_;
  double constant_ = 0.0;
  Eigen::MatrixXd constraints_;
  Eigen::VectorXd lower_, upper_;
};

}  // namespace lbmpc
