#pragma once
// The reference motion of a prediction model along a tip path, computed offline: a trajectory (x_k, u_k) of
// x_{k+1} = f_nom(x_k, u_k) + r_k (r_k the learned residual along the trajectory, or 0) whose tip follows the path
// within the input bounds. The MPC tracks the path with it as its state and increment reference.
#include "lbmpc/eigen_abi.hpp"
#include <Eigen/Core>
#include <memory>

#include "lbmpc/arm.hpp"
#include "lbmpc/controller.hpp"
#include "lbmpc/lstm.hpp"
#include "lbmpc/residual_model.hpp"

namespace lbmpc {

/// Settings of ReferenceMotionPlanner. The cost over a path of N + 1 samples (row 0 the start) is
///   J = tip_weight sum_{k=1..N} |tip(x_k) - ref_k|^2 + du_weight sum_{k=0..N-1} |u_k - u_{k-1}|^2
///     + rest_weight |v(x_N)|^2                                  (v: the joint and modal rates)
/// subject to |u_k| <= u_max and |u_k - u_{k-1}| <= du_max per joint, u_{-1} = u_prev.
struct ReferenceMotionSettings {
  double dt = 0.01;                   ///< sampling time [s], > 0
  int substeps = 1;                   ///< RK4 substeps per sample of the nominal model, >= 1
  double tip_weight = 1e4;            ///< on the tip error [1/m^2], > 0
  double du_weight = 1e-2;            ///< on the increments [1/(N m)^2], > 0
  double rest_weight = 1e2;           ///< on the rates at the end (brings the arm to rest), >= 0
  Eigen::Vector2d u_max{20.0, 20.0};  ///< |u_j| <= u_max_j [N m], finite > 0
  Eigen::Vector2d du_max{1.0, 1.0};   ///< |du_j| <= du_max_j per sample [N m], finite > 0
  int max_iterations = 50;            ///< Gauss-Newton iterations (backward passes) per solve, >= 1
  int max_residual_updates = 20;      ///< updates of the frozen residuals (a model without Jacobians), >= 1
  double tolerance = 1e-9;            ///< stop when the relative cost decrease of an iteration falls below, >= 0
  int initial_horizon = 10;           ///< horizon of the MPC whose closed loop is the default start, >= 1
  bool allow_fingerprint_mismatch = false;  ///< accept a residual model trained for other nominal parameters

  /// Throws std::invalid_argument naming the first bad field, its allowed range and its value.
  void validate() const;
};

/// A computed reference motion. Rows are samples.
struct ReferenceMotion {
  Eigen::MatrixXd states;     ///< (N+1) x nx: x_0 .. x_N
  Eigen::MatrixXd inputs;     ///< (N+1) x 2: u_0 .. u_{N-1} and u_{N-1} again (row k: applied at sample k) [N m]
  Eigen::MatrixXd tip;        ///< (N+1) x 2: the tip of states [m]
  Eigen::MatrixXd residuals;  ///< N x nx: r_k = x_{k+1} - f_nom(x_k, u_k), the model's residual (0 without one)
  double cost = 0.0;          ///< J of the motion
  double tip_rmse = 0.0;      ///< RMS tip error over samples 1 .. N [m]
  double max_tip_error = 0.0;  ///< largest tip error over samples 1 .. N [m]
  int iterations = 0;         ///< Gauss-Newton iterations run (backward passes)
  int model_passes = 0;       ///< evaluations of the residual model along the whole path
  bool converged = false;     ///< the relative cost decrease fell below the tolerance (or no descent was left)
  int bound_active_samples = 0;  ///< samples k with |u_k| or |u_k - u_{k-1}| at its bound (1e-9 relative)
  double seconds = 0.0;       ///< wall time of the solve [s]
};

/// Computes reference motions: box-constrained iterative LQR (Gauss-Newton on J with a Riccati backward pass) over
/// the augmented state s_k = [x_k, u_{k-1}] with the increment du_k as the control.
///  - Each stage minimizes its quadratic model over the box of du that keeps |du| <= du_max and |u_{k-1} + du| <=
///    u_max (an exact 2-variable QP: the free minimum, else the best of the four edges); a component at a bound
///    gets the feedback that holds it (du at +-du_max: zero gain; u at +-u_max: du = -delta u_{k-1}), the other
///    the exact response. The boxes are those at the deviations the policy itself causes in the linear model:
///    the backward pass is repeated about its own linear rollout until that rollout meets only the bounds the
///    stage QPs assumed (one pass when no bound is active: then this is the unconstrained method, iterate for
///    iterate). A policy that does not settle, or a step that the line search rejects, is made gentler
///    (Levenberg-Marquardt on the increments' Hessian), about the same linearization.
///  - The forward pass (line search on the nonlinear J over step lengths 1 .. 1/32) clamps every input to its box,
///    so no iterate leaves the bounds.
///
/// With a residual model the prediction model is x_{k+1} = f_nom(x_k, u_k) + r_k, r_k = the model's prediction from
/// its window of feature rows (FeatureLayout: row k = [x_k, dx_k, u_k], dx_0 = 0 and dx_k = r_{k-1}; the p - 1
/// rows before sample 0 are rest rows [x0, 0, u_prev], as the controller's ResidualPredictor::reset fills them),
/// evaluated autoregressively along the whole path through the model's predict_horizon_stage (count = N: a large
/// LSTM advances its p windows per row at once).
///  - A model with exact row Jacobians (has_row_jacobian): the linearization adds d r_k / d(x_k, u_k) to f_nom's
///    (derivatives through the dx columns and older rows neglected), every forward pass runs the model.
///  - A model without (an LSTM): the residuals along the current motion are frozen as offsets (the iterations are
///    then exact Gauss-Newton for that fixed-offset model), then re-evaluated along the result by one rollout of
///    its policy through the model, until they settle (max_residual_updates). One model pass per update instead of
///    one per line-search trial: on the circle with the hidden-512 LSTM 4 passes and 19 s instead of 73 passes and
///    306 s (CPU, same motion); a model pass is sequential (dx_k = r_{k-1}), about 4 s for hidden 512.
/// Either way the result is a motion of the model; its optimality is that of the linearization (exact for the
/// nominal model).
///
/// Memory is laid out in the constructor for one path length; solve() can be called any number of times.
class ReferenceMotionPlanner {
 public:
  /// samples: N + 1, rows of the tip paths it will plan for, >= 2. residual_model: null for the nominal model.
  /// Throws std::invalid_argument for bad settings, samples < 2, or a residual model that does not fit the
  /// nominal model (checked as by the controller: n_out, feature set, n_in, window, dt, fingerprint).
  ReferenceMotionPlanner(const FlexibleArm& nominal, const ReferenceMotionSettings& settings, int samples,
                         std::unique_ptr<ResidualModel> residual_model = nullptr);
  /// With the residual LSTM (copied).
  ReferenceMotionPlanner(const FlexibleArm& nominal, const ReferenceMotionSettings& settings, int samples,
                         const Lstm& lstm);

  const ReferenceMotionSettings& settings() const { return settings_; }
  int samples() const { return n_ + 1; }  ///< N + 1
  int nx() const { return nx_; }
  bool has_residual_model() const { return model_ != nullptr; }

  /// The motion along tip_path (samples x 2, row k the target of the tip at t = k dt [m]) from the state x0 (nx)
  /// with the previous input u_prev (2, within +-u_max), started from the closed loop of the rigid-reference MPC
  /// (lbmpc::Controller on the nominal model, default MpcSettings with this dt, substeps, bounds and
  /// initial_horizon) run on the prediction model. Throws std::invalid_argument for wrong shapes, non-finite values or |u_prev| > u_max.
  const ReferenceMotion& solve(const Eigen::Ref<const Eigen::MatrixXd>& tip_path,
                               const Eigen::Ref<const Eigen::VectorXd>& x0,
                               const Eigen::Ref<const Eigen::VectorXd>& u_prev);
  /// The same, started from the inputs initial_inputs (N x 2, or N + 1 x 2 as in ReferenceMotion::inputs, the last
  /// row then unused) projected onto the bounds and rolled out on the prediction model (a warm start).
  /// Allocates nothing after construction.
  const ReferenceMotion& solve(const Eigen::Ref<const Eigen::MatrixXd>& tip_path,
                               const Eigen::Ref<const Eigen::VectorXd>& x0,
                               const Eigen::Ref<const Eigen::VectorXd>& u_prev,
                               const Eigen::Ref<const Eigen::MatrixXd>& initial_inputs);
  const ReferenceMotion& result() const { return result_; }

  /// J of the increments (N x 2, du_0 .. du_{N-1} [N m], no bounds applied) rolled out on the prediction model
  /// from (x0, u_prev) along tip_path, and, if gradient is given (resized to N x 2), dJ/d du through the
  /// linearization the iterations use: exact for the nominal model and for a model with exact row Jacobians that
  /// ignores its dx columns and older rows. For tests and diagnostics (allocates).
  double evaluate(const Eigen::Ref<const Eigen::MatrixXd>& tip_path, const Eigen::Ref<const Eigen::VectorXd>& x0,
                  const Eigen::Ref<const Eigen::VectorXd>& u_prev, const Eigen::Ref<const Eigen::MatrixXd>& increments,
                  Eigen::MatrixXd* gradient = nullptr);

 private:
  struct Trajectory {  // column k = sample k
    Eigen::MatrixXd x;   // nx x (N+1)
    Eigen::MatrixXd u;   // 2 x N
    Eigen::MatrixXd du;  // 2 x N
    Eigen::MatrixXd r;   // nx x N, residuals (zero without a model)
    double cost = 0.0;
    void swap(Trajectory& other);
  };

  void begin(const Eigen::Ref<const Eigen::MatrixXd>& tip_path, const Eigen::Ref<const Eigen::VectorXd>& x0,
             const Eigen::Ref<const Eigen::VectorXd>& u_prev);
  void begin_model_pass();                     // the model stages of the rest rows
  void advance(int k, Trajectory& t);          // x_{k+1}, r_k of t from x_k, u_k
  void write_row(int k, const Trajectory& t);  // feature row of sample k
  void roll_out_closed_loop();                 // initial guess: the rigid-reference MPC
  bool roll_out_policy(double alpha);          // candidate_ from current_ and the policy
  double trajectory_cost(const Trajectory& t);
  void linearize();                            // A, B (+ row Jacobians), tip errors and Jacobians along current_
  void riccati();                              // policy about the predicted deviations
  void solve_stage_qp(int k);                  // d_k, K_k from the stage's quadratic model and box
  bool predict_deviations();                   // linear rollout of the policy; true if it keeps riccati's bounds
  void gradient_pass();                        // open-loop adjoint: gradient_
  void settle_policy();                        // riccati until predict_deviations agrees (gentler if needed)
  bool stiffen();                              // more regularization; false beyond its range
  bool line_search();                          // candidate_ better than current_ along the policy
  void iterate(int budget);                    // at most budget Gauss-Newton iterations
  void optimize();                             // iterate, with the residuals frozen and updated if no Jacobians
  void finish();

  FlexibleArm arm_;
  ArmWorkspace ws_;
  ReferenceMotionSettings settings_;
  int n_, nx_, nu_, ns_;
  std::unique_ptr<ResidualModel> model_;
  FeatureLayout layout_;
  int window_ = 1;
  bool use_row_jacobian_ = false;
  Controller mpc_;                      // the initial guess's controller (nominal)

  Eigen::MatrixXd ref_;                 // 2 x (N+1) tip path
  Eigen::VectorXd x0_;
  Eigen::Vector2d u_prev_;
  Trajectory current_, candidate_, motion_;  // the iterate, the line search's trial, the last motion of the model
  Eigen::MatrixXd rows_;                // (p-1+N) x n_in feature rows
  Eigen::MatrixXd model_out_;           // nx x N
  Eigen::MatrixXd offsets_;             // nx x N: the residuals held fixed (frozen_residuals_)
  bool frozen_residuals_ = false;       // advance() adds offsets_ instead of evaluating the model
  // Linearization along current_ (stage k): A, B in columns k nx.., k nu..; tip Jacobian and error at x_{k+1}.
  Eigen::MatrixXd A_all_, B_all_, C_all_, e_all_;
  Eigen::MatrixXd predicted_;           // ns x (N+1): deviations of s_k in the linear model under the policy
  Eigen::MatrixXi qp_bounds_;           // 2 x N: the stage QP put u at its low (-1) or high (+1) bound, or not (0)
  Eigen::MatrixXd gains_;               // 2 x (ns N): K_k in columns k ns .. k ns + ns-1
  Eigen::MatrixXd feedforward_;         // 2 x N
  Eigen::MatrixXd gradient_;            // 2 x N (evaluate)
  double regularization_ = 0.0;         // Levenberg-Marquardt term on Qww's diagonal, in units of hessian_scale_
  double hessian_scale_ = 0.0;          // largest diagonal entry of Qww along the path (unregularized)
  bool settled_ = false;                // the last policy's linear rollout met only the bounds it assumed
  double expected_decrease_ = 0.0;      // of J by the last policy's full step, in the linear-quadratic model
  // Backward pass scratch.
  Eigen::MatrixXd Vxx_, As_, Bs_, VA_, VB_, Qss_, Qsw_, KQ_, Dx_, Du_;
  Eigen::VectorXd Vx_, Qs_, x_next_, ds_, rates_;
  Eigen::Matrix2d Qww_;
  Eigen::Vector2d Qw_;
  Eigen::MatrixXd mpc_window_;          // H x 2
  ReferenceMotion result_;
};

}  // namespace lbmpc
