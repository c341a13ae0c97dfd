#pragma once
#include "lbmpc/eigen_abi.hpp"
#include <Eigen/Core>
#include <memory>
#include <string>

#include "lbmpc/arm.hpp"
#include "lbmpc/cache_warmer.hpp"
#include "lbmpc/condenser.hpp"
#include "lbmpc/osqp_qp.hpp"
#include "lbmpc/residual_predictor.hpp"
#include "lbmpc/riccati.hpp"

namespace lbmpc {

/// Settings of the MPC. Weights are diagonal; the cost is
///   sum_{l=1..H} |tip_l - r_l|^2_Q + sum_{l=1..H-1} |x_l - xr_l|^2_W + |x_H - xr_H|^2_T
///   + sum_{l=0..H-1} |du_l - dr_l|^2_R
/// with xr the rigid inverse kinematics of the tip reference (joint angles and rates, modes at rest) and dr = 0, or
/// a state and input reference given to step(); T the LQR cost-to-go of the nominal model linearized about xr_H
/// (terminal_lqr) or W itself.
struct MpcSettings {
  int horizon = 20;                     ///< H, samples, >= 1
  double dt = 0.01;                     ///< sampling time [s], > 0
  int substeps = 1;                     ///< RK4 substeps per sample of the prediction model, >= 1
  Eigen::Vector2d u_max{20.0, 20.0};    ///< |u_j| <= u_max_j [N m], > 0
  Eigen::Vector2d du_max{1.0, 1.0};     ///< |du_j| <= du_max_j per sample [N m], > 0
  Eigen::Vector2d tip_weight{1e4, 1e4};    ///< Q on the tip error (x, y) [1/m^2], >= 0
  Eigen::Vector2d du_weight{1e-1, 1e-1};   ///< R on the increments [1/(N m)^2], > 0
  Eigen::Vector2d joint_angle_weight{1e3, 1e3};  ///< W on theta - theta_ref [1/rad^2], >= 0
  Eigen::Vector2d joint_rate_weight{1e3, 1e3};   ///< W on thetadot - thetadot_ref [s^2/rad^2], >= 0
  double modal_weight = 0.0;            ///< W on the modal amplitudes [1/m^2], >= 0
  double modal_rate_weight = 0.0;       ///< W on the modal rates [s^2/m^2], >= 0
  bool terminal_lqr = true;             ///< T = LQR cost-to-go (true) or T = W (false)
  Eigen::Vector2d terminal_input_weight{1e-1, 1e-1};  ///< input weight of the terminal LQR [1/(N m)^2], > 0
  int sqp_iterations = 1;               ///< linearize-condense-solve passes per step (1: real-time iteration)
  bool allow_fingerprint_mismatch = false;  ///< accept an Lstm trained for other nominal parameters
  /// After a residual model with the "paper" features ran, prefetch the controller's working set (about 200 KB
  /// at H = 20) into L2 in slices during the linearization (a large model's weights evict it; no effect without one)
  bool prefetch_working_set = true;
  OsqpSettings osqp;                    ///< QP solver settings

  /// Throws std::invalid_argument naming the first bad field, its allowed range and its value.
  void validate() const;
};

/// What the last step did. Times in microseconds (steady clock).
struct StepInfo {
  bool solved = false;          ///< OSQP returned "solved" in every SQP pass
  bool fallback = false;        ///< the shifted previous plan was applied instead of a QP solution
  int solver_status = 0;        ///< OSQP status_val of the last solve
  const char* solver_status_text = "not run";  ///< OSQP status string of the last solve
  int qp_iterations = 0;        ///< ADMM iterations summed over the SQP passes
  int riccati_iterations = 0;   ///< doubling iterations of the terminal LQR (0: not computed)
  bool terminal_lqr_converged = false;
  double cost = 0.0;            ///< cost of the applied plan in the last linearized model
  double time_lstm_us = 0.0;    ///< residual prediction (and the nominal step for the measured residual)
  double time_condense_us = 0.0;  ///< reference states, linearization, terminal LQR, condensing
  double time_qp_us = 0.0;      ///< OSQP update and solve
  double time_total_us = 0.0;   ///< the whole step
  Eigen::MatrixXd planned_u;    ///< H x 2 planned inputs u_k .. u_{k+H-1} [N m] (before the exact projection)
  Eigen::MatrixXd predicted_tip;  ///< H x 2 predicted tip path at samples k+1 .. k+H [m]
};

/// The condensed QP of the last SQP pass, for inspection: min 1/2 x'Px + q'x  s.t.  l <= A x <= u.
struct QpSnapshot {
  Eigen::MatrixXd P, A;
  Eigen::VectorXd q, l, u, solution;
};

/// Learning-based MPC of the flexible arm: nominal RK4 model plus (optionally) a learned residual predicted
/// autoregressively over the horizon; real-time iteration over a condensed dense QP in the increments dU, solved
/// with one persistent OSQP workspace. All memory is laid out in the constructor; step() does not allocate.
class Controller {
 public:
  /// nominal: the prediction model; residual_model: null for nominal MPC. Throws std::invalid_argument if the
  /// settings are invalid or the residual model does not fit the nominal model.
  Controller(const FlexibleArm& nominal, const MpcSettings& settings,
             std::unique_ptr<ResidualModel> residual_model = nullptr);
  /// LB-MPC with the residual LSTM (copied). Throws std::invalid_argument if it does not fit the nominal model
  /// (n_out != nx, unknown feature set or inconsistent n_in, dt, or the fingerprint unless allowed).
  Controller(const FlexibleArm& nominal, const MpcSettings& settings, const Lstm& lstm);

  const MpcSettings& settings() const { return settings_; }
  const FlexibleArm& nominal() const { return arm_; }
  bool has_residual_model() const { return predictor_ != nullptr; }

  /// Starts a run at the state x0 (nx) with the previous input u_prev (2, within +-u_max): the plan becomes
  /// "hold u_prev", the residual history is filled with rest rows.
  void reset(const Eigen::Ref<const Eigen::VectorXd>& x0, const Eigen::Ref<const Eigen::VectorXd>& u_prev);
  /// One control step at the measured state x (nx) with tip reference ref (H x 2, row l: target of the tip at
  /// sample k+l+1 [m]). Returns the input to apply, within the exact u and du bounds. Throws
  /// std::invalid_argument for wrong sizes or non-finite values.
  const Eigen::Vector2d& step(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::MatrixXd>& ref);
  /// The same step with a dynamically consistent reference along the horizon (e.g. from Python's
  /// lbmpc.feasible_reference, a trajectory of the nominal model whose tip follows ref): state_ref (H x nx, row l: the
  /// state at sample k+l+1) replaces the rigid inverse kinematics as xr in the W and terminal terms (the modes
  /// included); input_ref (H x 2, row l: u_{k+l} [N m]) sets the increment reference dr_0 = input_ref_0 - u_prev,
  /// dr_l = input_ref_l - input_ref_{l-1} and the input at which the terminal LQR is linearized.
  const Eigen::Vector2d& step(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::MatrixXd>& ref,
                              const Eigen::Ref<const Eigen::MatrixXd>& state_ref,
                              const Eigen::Ref<const Eigen::MatrixXd>& input_ref);

  const StepInfo& info() const { return info_; }
  /// Copy of the last QP (allocates; not for the loop).
  QpSnapshot last_qp() const;

 private:
  const Eigen::Vector2d& step_with(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::MatrixXd>& ref,
                                   const Eigen::Ref<const Eigen::MatrixXd>* state_ref,
                                   const Eigen::Ref<const Eigen::MatrixXd>* input_ref);
  void build_reference(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::MatrixXd>& ref,
                       const Eigen::Ref<const Eigen::MatrixXd>* state_ref,
                       const Eigen::Ref<const Eigen::MatrixXd>* input_ref);
  void roll_out(const Eigen::Ref<const Eigen::VectorXd>& x, double& lstm_seconds);
  void roll_out_with_state_features(double& lstm_seconds);
  void linearize_stage(int l);  ///< nominal step of stage l along the guess: x_{l+1}, A_l, B_l
  void linearize_tip(int l);    ///< tip position and Jacobian at x_{l+1}
  void compute_terminal_cost();
  void project_first_move();
  void register_working_set();

  FlexibleArm arm_;
  ArmWorkspace ws_;
  MpcSettings settings_;
  int nx_, nu_, horizon_, n_;
  std::unique_ptr<ResidualPredictor> predictor_;
  LinearizedPrediction lin_;
  CondenserCost cost_;
  Condenser condenser_;
  OsqpQp qp_;
  RiccatiSolver riccati_;
  // The data the linearization, condensing and QP read after a residual model ran ("paper" features only):
  // prefetched in slices while the stages are linearized (see roll_out).
  CacheWarmer warmer_;

  Eigen::VectorXd stage_state_weight_;  // diag(W), nx
  Eigen::MatrixXd plan_u_;              // nu x H, absolute planned inputs
  Eigen::VectorXd plan_du_;             // n, increments of plan_u_ from u_prev_
  Eigen::VectorXd warm_dual_;           // m
  Eigen::VectorXd qp_solution_;         // n, last OSQP solution
  Eigen::VectorXd cost_scratch_;        // n
  Eigen::Vector2d u_prev_, u_applied_;
  Eigen::VectorXd x_nominal_next_;      // f_nom(x_k, u_k), for the measured residual at k+1
  Eigen::VectorXd residual_;            // nx
  Eigen::MatrixXd predicted_states_;    // nx x H
  Eigen::MatrixXd predicted_tips_;      // 2 x H
  Eigen::MatrixXd reference_angles_;    // 2 x H
  Eigen::MatrixXd lqr_A_, lqr_B_, lqr_Q_, lqr_R_, lqr_tip_jacobian_, lqr_weighted_jacobian_;
  Eigen::VectorXd lqr_state_, lqr_next_;
  Eigen::Vector2d lqr_input_;           // input at which the terminal LQR is linearized [N m]
  bool has_input_ref_ = false;          // this step has an input reference
  bool has_previous_ = false;
  bool is_reset_ = false;
  StepInfo info_;
};

}  // namespace lbmpc
