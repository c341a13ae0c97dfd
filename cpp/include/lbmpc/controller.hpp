#pragma once
#include "lbmpc/eigen_abi.hpp"
#include <Eigen/Core>
#include <memory>
#include <string>

#include "lbmpc/arm.hpp"
#include "lbmpc/condenser.hpp"
#include "lbmpc/osqp_qp.hpp"
#include "lbmpc/qp_solver.hpp"
#include "lbmpc/lstm_residual_model.hpp"
#include "lbmpc/residual_predictor.hpp"
#include "lbmpc/riccati.hpp"

namespace lbmpc {

/// Settings of the MPC. Weights are diagonal; the cost is
///   sum_{l=1..H} |tip_l - r_l|^2_Q + sum_{l=1..H-1} |x_l - xr_l|^2_W + |x_H - xr_H|^2_T
///   + sum_{l=0..H-1} |du_l - dr_l|^2_R
/// with xr the rigid inverse kinematics of the tip reference (joint angles and rates, modes at rest) and dr = 0, or
/// a state and input reference given to prepare()/step(); T the LQR cost-to-go of the nominal model linearized
/// about xr_H (terminal_lqr) or W itself.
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
  int sqp_iterations = 1;               ///< QP solves per sample, >= 1 (1: real-time iteration; see Controller)
  bool allow_fingerprint_mismatch = false;  ///< accept an Lstm trained for other nominal parameters
  /// Add the residual model's first-order derivatives to the prediction's Jacobians, when it has them
  /// (ResidualModel::has_row_jacobian): A_l += d dx_{l+1} / d x_l, B_l += d dx_{l+1} / d u_l, the dependence
  /// through the window's last row only (not through the older rows or their fed-back residuals).
  bool residual_jacobians = false;
  /// D of the brake u = -D thetadot [N m s/rad], >= 0, applied once the shifted plan has run out (H samples
  /// without a solved QP in a row, see Controller::feedback).
  Eigen::Vector2d brake_damping{50.0, 50.0};
  int lstm_threads = 1;  ///< threads of the residual LSTM (the caller and lstm_threads - 1 pinned workers), 1..64
  /// The condensed QP's solver: active_set (Goldfarb-Idnani: a Cholesky factorization in prepare, exact to
  /// rounding; at H = 20 on the default circle 0.6x OSQP's step time) or osqp (ADMM to eps_abs / eps_rel, a KKT
  /// refactorization in every prepare). Tip RMSE of the two within 0.1 % (docs/results.md).
  QpSolverKind qp_solver = QpSolverKind::active_set;
  OsqpSettings osqp;                    ///< OSQP's settings (max_iter also limits the active-set changes)

  /// Throws std::invalid_argument naming the first bad field, its allowed range and its value.
  void validate() const;
};

/// What the last sample did. Times in microseconds (steady clock).
struct StepInfo {
  bool solved = false;       ///< every QP of this sample returned "solved" (and a finite solution)
  /// The applied input does not come from this sample's QP (its first QP failed): an entry of the last solved plan,
  /// shifted, or the brake.
  bool fallback = false;
  bool braking = false;      ///< fallback with the shifted plan run out: the joint-damping brake was applied
  int failed_samples = 0;    ///< samples in a row, this one included, whose first QP failed (0: it solved)
  bool residual_rejected = false;  ///< the residual model returned a non-finite value: the nominal prediction was used
  int solver_status = 0;     ///< qp_status code (OSQP's status_val numbering) of the last solve
  const char* solver_status_text = "not run";  ///< the QP solver's status text of the last solve
  int qp_iterations = 0;     ///< ADMM iterations (OSQP) or active-set changes summed over the QP solves
  int riccati_iterations = 0;   ///< iterations of the terminal LQR (0: not computed)
  bool terminal_lqr_converged = false;
  double cost = 0.0;         ///< cost of the applied plan in the last linearized model
  double time_prepare_us = 0.0;   ///< prepare() (in step(): its preparation at the measured state)
  double time_feedback_us = 0.0;  ///< feedback()
  double time_total_us = 0.0;     ///< time_prepare_us + time_feedback_us
  double time_lstm_us = 0.0;      ///< inside the residual model (predictions and row Jacobians)
  double time_condense_us = 0.0;  ///< reference states, linearization, terminal LQR, condensing (model excluded)
  double time_qp_us = 0.0;        ///< QP solver: Hessian and bounds update (preparation) and the solves
  Eigen::MatrixXd planned_u;      ///< H x 2 planned inputs u_k .. u_{k+H-1} [N m] (before the exact projection)
  Eigen::MatrixXd predicted_tip;  ///< H x 2 predicted tip path at samples k+1 .. k+H [m]
};

/// The condensed QP of the last solve, for inspection: min 1/2 x'Px + q'x  s.t.  l <= A x <= u.
struct QpSnapshot {
  Eigen::MatrixXd P, A;
  Eigen::VectorXd q, l, u, solution;
};

/// Learning-based MPC of the flexible arm: nominal RK4 model plus (optionally) a learned residual predicted
/// autoregressively over the horizon; real-time iteration (one Gauss-Newton QP per sample, as acados' SQP-RTI) over
/// a condensed dense QP in the increments dU, solved with one persistent QP solver (MpcSettings::qp_solver: OSQP or
/// the Goldfarb-Idnani active-set method). All memory is laid out in
/// the constructor; prepare(), feedback() and step() do not allocate.
///
/// A sample k is split into two phases:
/// - prepare(ref, ..) does everything that does not need the measurement x_k: the reference, the linearization of
///   the prediction along the previous plan shifted by one sample (the guess), the terminal LQR, the condensing, and
///   the QP solver's Hessian and bounds update with its factorization (OSQP's KKT matrix, or the Cholesky factor
///   of the active-set method). It linearizes about the predicted state
///   x^_k = f_nom(x_{k-1}, u_{k-1}) + r^_k from the last measured state and applied input, where r^_k is the
///   residual model's own prediction of the residual dx_k (window 0, from the finished history; zero for nominal
///   MPC). Right after reset() it linearizes about reset's x0, whose residual is zero. The model's H stage windows
///   see r^_k in the row of sample k until the next prepare, which has the measured dx_k.
/// - feedback(x) takes the measured x_k and corrects the prepared QP for the deviation d = x_k - x^_k to first
///   order: q(d) = q + Q_x d through the state sensitivities of the condensed model (the later residuals keep their
///   prepared values), then solves, applies the first move projected onto the exact u and du bounds, and finishes
///   the sample (the measured residual dx_k = x_k - f_nom(x_{k-1}, u_{k-1}) and the applied input enter the
///   model's history, the plan and the duals shift by one sample). With sqp_iterations > 1 the further QPs are
///   full Gauss-Newton iterations at the measured x_k inside feedback.
/// step(x, ref, ..) is prepare linearized at the measured x itself (r_k = the measured residual, d = 0) followed by
/// feedback(x): the controller before the split (on the 20 % plant with noise its inputs are within 2e-3 N m of the
/// unsplit controller's of commit 94f4bcd, OSQP's tolerance with this rho and scaling; tip RMSE within 0.002 %).
/// prepare + feedback equals step exactly when the prediction is exact
/// (nominal MPC on the nominal plant); on the 20 % plant with torque noise over the default circle (H = 20, feasible
/// reference) the inputs stay within 7e-4 N m of step's and the tip RMSE within 0.002 % for nominal MPC, within
/// 0.18 N m and 0.3 % for LB-MPC with a 32-unit LSTM (bench/rti_rmse.py; tests/python/test_rti.py states 0.01 N m
/// and 0.5 % for nominal MPC).
/// If the first QP of a sample fails, the next entry of the last solved plan (shifted, projected) is applied; once
/// that plan is used up (at the H-th failed sample in a row; after reset the "hold u_prev" plan covers H samples),
/// the brake u = -D thetadot (brake_damping) is approached within the du bound, which takes energy out of the arm;
/// the first solved QP ends it. The applied input is always within the exact bounds.
/// A non-finite residual prediction is never used: that sample predicts with the nominal model.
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
  /// "hold u_prev", the residual history is filled with rest rows, the QP solver starts over (a run after reset
  /// gives the same inputs as on a new controller, to the bit), nothing is prepared. Allocates (not for the loop).
  void reset(const Eigen::Ref<const Eigen::VectorXd>& x0, const Eigen::Ref<const Eigen::VectorXd>& u_prev);

  /// Preparation of the coming sample k (see the class comment) for the tip reference ref (H x 2, row l: target of
  /// the tip at sample k+l+1 [m]), with the rigid inverse kinematics of ref as state reference. Throws
  /// std::logic_error before reset(), std::invalid_argument for wrong sizes or non-finite values. Calling it again
  /// before feedback() prepares again (e.g. with a newer reference).
  void prepare(const Eigen::Ref<const Eigen::MatrixXd>& ref);
  /// The same with a dynamically consistent reference along the horizon (e.g. from Python's
  /// lbmpc.feasible_reference, a trajectory of the nominal model whose tip follows ref): state_ref (H x nx, row l: the
  /// state at sample k+l+1) replaces the rigid inverse kinematics as xr in the W and terminal terms (the modes
  /// included); input_ref (H x 2, row l: u_{k+l} [N m]) sets the increment reference dr_0 = input_ref_0 - u_prev,
  /// dr_l = input_ref_l - input_ref_{l-1} and the input at which the terminal LQR is linearized.
  void prepare(const Eigen::Ref<const Eigen::MatrixXd>& ref, const Eigen::Ref<const Eigen::MatrixXd>& state_ref,
               const Eigen::Ref<const Eigen::MatrixXd>& input_ref);
  /// Feedback of the prepared sample at the measured state x (nx, see the class comment). Returns the input to apply,
  /// within the exact u and du bounds. Throws std::logic_error if nothing is prepared, std::invalid_argument if x
  /// has the wrong size or a NaN/inf (the preparation is kept: feedback can be called again with a valid x).
  const Eigen::Vector2d& feedback(const Eigen::Ref<const Eigen::VectorXd>& x);
  /// Whether prepare() ran since the last feedback() or reset().
  bool prepared() const { return prepared_; }

  /// prepare(ref) at the measured x, then feedback(x). Same errors as both.
  const Eigen::Vector2d& step(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::MatrixXd>& ref);
  /// prepare(ref, state_ref, input_ref) at the measured x, then feedback(x).
  const Eigen::Vector2d& step(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::MatrixXd>& ref,
                              const Eigen::Ref<const Eigen::MatrixXd>& state_ref,
                              const Eigen::Ref<const Eigen::MatrixXd>& input_ref);

  /// Changes the QP's iteration limit (ADMM iterations or active-set changes; settings().osqp.max_iter at
  /// construction) from the next solve on, e.g.
  /// to fit a deadline. max_iter >= 1 (std::invalid_argument naming it otherwise).
  void set_qp_iteration_limit(int max_iter);

  const StepInfo& info() const { return info_; }
  /// Copy of the last QP, with the gradient q(d) of its last solve (allocates; not for the loop).
  QpSnapshot last_qp() const;

 private:
  /// The reference arguments of prepare() / step(): state_ref and input_ref both given or both null.
  struct References {
    const Eigen::Ref<const Eigen::MatrixXd>& tips;
    const Eigen::Ref<const Eigen::MatrixXd>* states;
    const Eigen::Ref<const Eigen::MatrixXd>* inputs;
  };
  void check_reset(const char* caller) const;
  void check_references(const char* caller, const References& refs) const;
  void check_state(const char* caller, const Eigen::Ref<const Eigen::VectorXd>& x) const;
  /// prepare() about the measured state (measured != null) or about the predicted one.
  void prepare_about(const Eigen::Ref<const Eigen::VectorXd>* measured, const References& refs);
  void build_reference(const Eigen::Vector2d& near_angles, const References& refs);
  void update_terminal_cost();
  /// Linearization of the prediction along plan_u_ from lin_.states.col(0) (plus the residual of sample k when it
  /// is predicted): lin_ complete; the nominal prediction alone if a residual is not finite.
  void linearize_horizon();
  void linearize_stage(int l);  ///< nominal step of stage l along the guess: x_{l+1}, A_l, B_l
  void add_residual(int l);     ///< stage l's residual dx_{k+l+1} (and its derivatives) onto x_{l+1}, A_l, B_l
  void linearize_tip(int l);    ///< tip position and Jacobian at x_{l+1}
  void condense_and_update_qp();
  /// One QP with the initial-state deviation `deviation`: on success the plan, its increments and the duals become
  /// the solution's. Returns whether it solved.
  bool solve_qp(const Eigen::Ref<const Eigen::VectorXd>& deviation);
  /// The brake, for a sample whose first QP failed after the shifted plan ran out.
  void brake(const Eigen::Ref<const Eigen::VectorXd>& x);
  /// u_applied_ = target projected onto |u| <= u_max, |u - u_prev| <= du_max.
  void project(const Eigen::Ref<const Eigen::Vector2d>& target);
  void report(const Eigen::Ref<const Eigen::VectorXd>& deviation);
  /// The sample's measured residual and applied input into the history; the plan and the duals shift by one sample.
  void finish_sample(const Eigen::Ref<const Eigen::VectorXd>& x);

  FlexibleArm arm_;
  ArmWorkspace ws_;
  MpcSettings settings_;
  int nx_, nu_, horizon_, n_;
  std::unique_ptr<ResidualPredictor> predictor_;
  bool use_residual_jacobians_ = false;
  LinearizedPrediction lin_;
  CondenserCost cost_;
  Condenser condenser_;
  std::unique_ptr<QpSolver> qp_;
  RiccatiSolver riccati_;

  Eigen::VectorXd stage_state_weight_;  // diag(W), nx
  Eigen::MatrixXd plan_u_;              // nu x H, absolute planned inputs (the guess of the next linearization)
  int plan_entries_ = 0;                // entries of plan_u_ still to come from a solved plan (or reset's hold)
  int failed_samples_ = 0;
  Eigen::VectorXd plan_du_;             // n, increments of plan_u_ from u_prev_
  Eigen::VectorXd warm_dual_;           // m
  Eigen::VectorXd qp_gradient_;         // n, q(d) of the last solve
  Eigen::VectorXd qp_solution_;         // n, last QP solution
  Eigen::VectorXd cost_scratch_;        // n
  Eigen::Vector2d u_prev_, u_applied_, brake_target_;
  Eigen::VectorXd nominal_next_;        // f_nom(x_{k-1}, u_{k-1}) (after reset: x0), the nominal prediction of x_k
  Eigen::VectorXd linearization_nominal_;  // lin_.states.col(0) without the predicted residual of sample k
  Eigen::VectorXd measured_residual_;   // nx, dx_k
  Eigen::VectorXd deviation_;           // nx, x_k - lin_.states.col(0)
  Eigen::MatrixXd residual_dx_, residual_du_;  // nx x nx, nx x nu: a window's row Jacobians
  Eigen::MatrixXd predicted_states_;    // nx x H
  Eigen::MatrixXd predicted_tips_;      // 2 x H
  Eigen::MatrixXd reference_angles_;    // 2 x H
  Eigen::MatrixXd lqr_A_, lqr_B_, lqr_Q_, lqr_R_, lqr_tip_jacobian_, lqr_weighted_jacobian_;
  Eigen::VectorXd lqr_state_, lqr_next_;
  Eigen::Vector2d lqr_input_;           // input at which the terminal LQR is linearized [N m]
  bool has_input_ref_ = false;          // this sample has an input reference
  bool has_previous_ = false;           // a sample was finished since reset (nominal_next_ is a prediction)
  bool is_reset_ = false;
  bool prepared_ = false;
  StepInfo info_;
};

}  // namespace lbmpc
