#include "lbmpc/controller.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>

#include "lbmpc/inverse_kinematics.hpp"

namespace lbmpc {

namespace {
using Clock = std::chrono::steady_clock;

/// Microseconds since construction.
class Stopwatch {
 public:
  double microseconds() const { return std::chrono::duration<double, std::micro>(Clock::now() - start_).count(); }

 private:
  Clock::time_point start_ = Clock::now();
};

template <class T>
void require(bool ok, const std::string& name, const char* range, const T& value) {
  if (!ok) {
    std::ostringstream s;
    s << "MpcSettings." << name << ": expected " << range << ", got " << value;
    throw std::invalid_argument(s.str());
  }
}

void require_vector(const Eigen::Vector2d& v, const char* name, bool strictly_positive) {
  for (int j = 0; j < 2; ++j) {
    const bool ok = std::isfinite(v(j)) && (strictly_positive ? v(j) > 0.0 : v(j) >= 0.0);
    require(ok, std::string(name) + "[" + std::to_string(j) + "]", strictly_positive ? "a finite value > 0" : "a finite value >= 0", v(j));
  }
}

// A non-finite entry of m, named with its position, or nothing.
template <class Derived>
void require_finite(const Eigen::MatrixBase<Derived>& m, const char* caller, const char* name) {
  for (Eigen::Index j = 0; j < m.cols(); ++j) {
    for (Eigen::Index i = 0; i < m.rows(); ++i) {
      if (!std::isfinite(m(i, j))) {
        std::ostringstream s;
        s << "Controller." << caller << ": " << name << " contains NaN or inf (" << m(i, j) << " at ";
        if (m.cols() == 1) {
          s << "index " << i << ")";
        } else {
          s << "row " << i << ", column " << j << ")";
        }
        throw std::invalid_argument(s.str());
      }
    }
  }
}

// An argument of shape (rows, cols) with finite entries.
void require_matrix(const Eigen::Ref<const Eigen::MatrixXd>& m, const char* caller, const char* name, int rows, int cols) {
  if (m.rows() != rows || m.cols() != cols) {
    throw std::invalid_argument(std::string("Controller.") + caller + ": " + name + " must have shape (" +
                                std::to_string(rows) + ", " + std::to_string(cols) + "), got (" +
                                std::to_string(m.rows()) + ", " + std::to_string(m.cols()) + ")");
  }
  require_finite(m, caller, name);
}
}  // namespace

void MpcSettings::validate() const {
  require(horizon >= 1, "horizon", ">= 1", horizon);
  require(std::isfinite(dt) && dt > 0.0, "dt", "a finite value > 0 [s]", dt);
  require(substeps >= 1, "substeps", ">= 1", substeps);
  require_vector(u_max, "u_max", true);
  require_vector(du_max, "du_max", true);
  require_vector(tip_weight, "tip_weight", false);
  require_vector(du_weight, "du_weight", true);
  require_vector(joint_angle_weight, "joint_angle_weight", false);
  require_vector(joint_rate_weight, "joint_rate_weight", false);
  require(std::isfinite(modal_weight) && modal_weight >= 0.0, "modal_weight", "a finite value >= 0", modal_weight);
  require(std::isfinite(modal_rate_weight) && modal_rate_weight >= 0.0, "modal_rate_weight", "a finite value >= 0",
          modal_rate_weight);
  require_vector(terminal_input_weight, "terminal_input_weight", true);
  require(sqp_iterations >= 1, "sqp_iterations", ">= 1", sqp_iterations);
  require_vector(brake_damping, "brake_damping", false);
  const std::string threads = std::to_string(LstmLimits::min_threads) + ".." + std::to_string(LstmLimits::max_threads);
  require(lstm_threads >= LstmLimits::min_threads && lstm_threads <= LstmLimits::max_threads, "lstm_threads",
          threads.c_str(), lstm_threads);
  require(qp_solver == QpSolverKind::osqp || qp_solver == QpSolverKind::active_set, "qp_solver",
          "osqp or active_set", static_cast<int>(qp_solver));
  osqp.validate();
}

Controller::Controller(const FlexibleArm& nominal, const MpcSettings& settings,
                       std::unique_ptr<ResidualModel> residual_model)
    : arm_(nominal),
      ws_(arm_),
      settings_((settings.validate(), settings)),
      nx_(nominal.nx()),
      nu_(nominal.nu()),
      horizon_(settings.horizon),
      n_(nominal.nu() * settings.horizon),
      lin_(nx_, nu_, horizon_),
      cost_(nx_, nu_, horizon_),
      condenser_(nx_, nu_, horizon_),
      qp_(make_qp_solver(settings.qp_solver, condenser_.constraint_matrix(), settings.osqp)),
      riccati_(nx_, nu_) {
  if (residual_model) {
    predictor_ = std::make_unique<ResidualPredictor>(std::move(residual_model), nx_, nu_, settings_.dt, horizon_,
                                                     arm_.params().fingerprint(),
                                                     settings_.allow_fingerprint_mismatch);
    use_residual_jacobians_ = settings_.residual_jacobians && predictor_->has_row_jacobian();
  }
  const int nq = arm_.nq(), n_modes = nq - 2;
  stage_state_weight_ = Eigen::VectorXd::Zero(nx_);
  stage_state_weight_.head(2) = settings_.joint_angle_weight;
  stage_state_weight_.segment(2, n_modes).setConstant(settings_.modal_weight);
  stage_state_weight_.segment(nq, 2) = settings_.joint_rate_weight;
  stage_state_weight_.segment(nq + 2, n_modes).setConstant(settings_.modal_rate_weight);
  cost_.tip_weight = settings_.tip_weight.asDiagonal();
  cost_.state_weight = stage_state_weight_;
  cost_.du_weight = settings_.du_weight;
  cost_.terminal_weight = stage_state_weight_.asDiagonal();

  plan_u_ = Eigen::MatrixXd::Zero(nu_, horizon_);
  plan_du_ = Eigen::VectorXd::Zero(n_);
  warm_dual_ = Eigen::VectorXd::Zero(condenser_.n_constraints());
  qp_gradient_ = Eigen::VectorXd::Zero(n_);
  qp_solution_ = Eigen::VectorXd::Zero(n_);
  cost_scratch_ = Eigen::VectorXd::Zero(n_);
  u_prev_.setZero();
  u_applied_.setZero();
  brake_target_.setZero();
  nominal_next_ = Eigen::VectorXd::Zero(nx_);
  linearization_nominal_ = Eigen::VectorXd::Zero(nx_);
  measured_residual_ = Eigen::VectorXd::Zero(nx_);
  deviation_ = Eigen::VectorXd::Zero(nx_);
  residual_dx_ = Eigen::MatrixXd::Zero(nx_, nx_);
  residual_du_ = Eigen::MatrixXd::Zero(nx_, nu_);
  predicted_states_ = Eigen::MatrixXd::Zero(nx_, horizon_);
  predicted_tips_ = Eigen::MatrixXd::Zero(2, horizon_);
  reference_angles_ = Eigen::MatrixXd::Zero(2, horizon_);
  lqr_A_ = Eigen::MatrixXd::Zero(nx_, nx_);
  lqr_B_ = Eigen::MatrixXd::Zero(nx_, nu_);
  lqr_Q_ = Eigen::MatrixXd::Zero(nx_, nx_);
  lqr_R_ = Eigen::MatrixXd(settings_.terminal_input_weight.asDiagonal());
  lqr_tip_jacobian_ = Eigen::MatrixXd::Zero(2, nx_);
  lqr_weighted_jacobian_ = Eigen::MatrixXd::Zero(2, nx_);
  lqr_state_ = Eigen::VectorXd::Zero(nx_);
  lqr_next_ = Eigen::VectorXd::Zero(nx_);
  lqr_input_.setZero();
  info_.planned_u = Eigen::MatrixXd::Zero(horizon_, nu_);
  info_.predicted_tip = Eigen::MatrixXd::Zero(horizon_, 2);
}

Controller::Controller(const FlexibleArm& nominal, const MpcSettings& settings, const Lstm& lstm)
    : Controller(nominal, settings,
                 std::make_unique<LstmResidualModel>(lstm, settings.lstm_threads, "MpcSettings.lstm_threads")) {}

void Controller::reset(const Eigen::Ref<const Eigen::VectorXd>& x0, const Eigen::Ref<const Eigen::VectorXd>& u_prev) {
  if (x0.size() != nx_) {
    throw std::invalid_argument("Controller.reset: x0 must have " + std::to_string(nx_) + " entries, got " +
                                std::to_string(x0.size()));
  }
  if (u_prev.size() != nu_) {
    throw std::invalid_argument("Controller.reset: u_prev must have 2 entries, got " + std::to_string(u_prev.size()));
  }
  require_finite(x0, "reset", "x0");
  require_finite(u_prev, "reset", "u_prev");
  for (int j = 0; j < nu_; ++j) {
    if (std::abs(u_prev(j)) > settings_.u_max(j)) {
      std::ostringstream s;
      s << "Controller.reset: u_prev[" << j << "] must be within [-" << settings_.u_max(j) << ", "
        << settings_.u_max(j) << "] (u_max), got " << u_prev(j);
      throw std::invalid_argument(s.str());
    }
  }
  u_prev_ = u_prev;
  u_applied_ = u_prev;
  plan_u_.colwise() = u_prev_;
  plan_entries_ = horizon_;
  failed_samples_ = 0;
  warm_dual_.setZero();
  qp_->restart();  // a new run starts like a new controller (rho, OSQP's scaled data)
  nominal_next_ = x0;
  has_previous_ = false;
  is_reset_ = true;
  prepared_ = false;
  if (predictor_) predictor_->reset(x0, u_prev);
  info_ = StepInfo{};
  info_.planned_u = Eigen::MatrixXd::Zero(horizon_, nu_);
  info_.predicted_tip = Eigen::MatrixXd::Zero(horizon_, 2);
}

// ---- argument checks (before anything changes) ----------------------------------------------------------------

void Controller::check_reset(const char* caller) const {
  if (!is_reset_) throw std::logic_error(std::string("Controller.") + caller + ": call reset(x0, u_prev) first");
}

void Controller::check_references(const char* caller, const References& refs) const {
  require_matrix(refs.tips, caller, "ref", horizon_, 2);
  if (refs.states) require_matrix(*refs.states, caller, "state_ref", horizon_, nx_);
  if (refs.inputs) require_matrix(*refs.inputs, caller, "input_ref", horizon_, nu_);
}

void Controller::check_state(const char* caller, const Eigen::Ref<const Eigen::VectorXd>& x) const {
  if (x.size() != nx_) {
    throw std::invalid_argument(std::string("Controller.") + caller + ": x must have " + std::to_string(nx_) +
                                " entries, got " + std::to_string(x.size()));
  }
  require_finite(x, caller, "x");
}

// ---- public phases ----------------------------------------------------------------------------------------

void Controller::prepare(const Eigen::Ref<const Eigen::MatrixXd>& ref) {
  const References refs{ref, nullptr, nullptr};
  check_reset("prepare");
  check_references("prepare", refs);
  prepare_about(nullptr, refs);
}

void Controller::prepare(const Eigen::Ref<const Eigen::MatrixXd>& ref, const Eigen::Ref<const Eigen::MatrixXd>& state_ref,
                         const Eigen::Ref<const Eigen::MatrixXd>& input_ref) {
  const References refs{ref, &state_ref, &input_ref};
  check_reset("prepare");
  check_references("prepare", refs);
  prepare_about(nullptr, refs);
}

const Eigen::Vector2d& Controller::step(const Eigen::Ref<const Eigen::VectorXd>& x,
                                        const Eigen::Ref<const Eigen::MatrixXd>& ref) {
  const References refs{ref, nullptr, nullptr};
  check_reset("step");
  check_state("step", x);
  check_references("step", refs);
  prepare_about(&x, refs);
  return feedback(x);
}

const Eigen::Vector2d& Controller::step(const Eigen::Ref<const Eigen::VectorXd>& x,
                                        const Eigen::Ref<const Eigen::MatrixXd>& ref,
                                        const Eigen::Ref<const Eigen::MatrixXd>& state_ref,
                                        const Eigen::Ref<const Eigen::MatrixXd>& input_ref) {
  const References refs{ref, &state_ref, &input_ref};
  check_reset("step");
  check_state("step", x);
  check_references("step", refs);
  prepare_about(&x, refs);
  return feedback(x);
}

void Controller::prepare_about(const Eigen::Ref<const Eigen::VectorXd>* measured, const References& refs) {
  const Stopwatch total;
  prepared_ = false;  // until the preparation is complete (a Python residual model may throw)
  info_.solved = info_.fallback = info_.braking = info_.residual_rejected = false;
  info_.qp_iterations = 0;
  info_.time_feedback_us = 0.0;

  // The linearization point: the measured x_k, or its prediction from the last sample (reset's x0 after reset).
  if (measured) {
    linearization_nominal_ = *measured;
  } else {
    linearization_nominal_ = nominal_next_;
  }
  lin_.states.col(0) = linearization_nominal_;
  if (predictor_) {
    predictor_->clear_model_seconds();
    if (measured) {
      if (has_previous_) {
        measured_residual_ = *measured - nominal_next_;
      } else {
        measured_residual_.setZero();
      }
      predictor_->set_current(*measured, measured_residual_);
    } else if (has_previous_) {
      predictor_->predict_current();  // window 0 adds r^_k to lin_.states.col(0)
    }
  }

  const Stopwatch condense;
  build_reference(lin_.states.col(0).head<2>(), refs);
  // Needs only the reference and the plan: before the residual model, whose weights may evict the caches.
  update_terminal_cost();
  linearize_horizon();
  condenser_.condense(lin_, cost_);
  condenser_.set_bounds(u_prev_, settings_.u_max, settings_.du_max);
  const double model_us = predictor_ ? 1e6 * predictor_->model_seconds() : 0.0;
  info_.time_condense_us = condense.microseconds() - model_us;
  info_.time_lstm_us = model_us;

  const Stopwatch qp;
  qp_->set_hessian(condenser_.hessian());
  qp_->set_bounds(condenser_.lower(), condenser_.upper());
  info_.time_qp_us = qp.microseconds();
  prepared_ = true;
  info_.time_prepare_us = total.microseconds();
  info_.time_total_us = info_.time_prepare_us;
}

const Eigen::Vector2d& Controller::feedback(const Eigen::Ref<const Eigen::VectorXd>& x) {
  const Stopwatch total;
  if (!prepared_) {
    check_reset("feedback");
    throw std::logic_error("Controller.feedback: call prepare(ref, ..) first (once per sample, after reset or the "
                           "previous feedback)");
  }
  check_state("feedback", x);
  prepared_ = false;
  if (has_previous_) {
    measured_residual_ = x - nominal_next_;
  } else {
    measured_residual_.setZero();
  }

  // First QP: the prepared one, corrected to first order for the measured initial state.
  deviation_ = x - lin_.states.col(0);
  Stopwatch qp;
  const bool first_solved = solve_qp(deviation_);
  info_.time_qp_us += qp.microseconds();
  info_.solved = first_solved;
  // Further Gauss-Newton iterations at the measured state, along the new plan.
  for (int pass = 1; first_solved && pass < settings_.sqp_iterations; ++pass) {
    const Stopwatch condense;
    if (predictor_) {
      predictor_->clear_model_seconds();
      predictor_->set_current(x, measured_residual_);
    }
    linearization_nominal_ = x;
    lin_.states.col(0) = x;
    linearize_horizon();
    condenser_.condense(lin_, cost_);
    const double model_us = predictor_ ? 1e6 * predictor_->model_seconds() : 0.0;
    info_.time_condense_us += condense.microseconds() - model_us;
    info_.time_lstm_us += model_us;
    deviation_.setZero();
    qp = Stopwatch();
    qp_->set_hessian(condenser_.hessian());
    const bool solved = solve_qp(deviation_);
    info_.time_qp_us += qp.microseconds();
    if (!solved) {
      info_.solved = false;  // the previous pass's plan stands
      break;
    }
  }

  if (first_solved) {
    failed_samples_ = 0;
    plan_entries_ = horizon_;
  } else {
    ++failed_samples_;
    info_.fallback = true;
  }
  if (plan_entries_ > 0) {
    // This sample's plan, or the shifted plan of the last solved sample (after reset: hold u_prev), which was
    // feasible when it was planned.
    project(plan_u_.col(0));
    --plan_entries_;
  } else {
    brake(x);
  }
  report(deviation_);
  finish_sample(x);
  info_.failed_samples = failed_samples_;
  info_.time_feedback_us = total.microseconds();
  info_.time_total_us = info_.time_prepare_us + info_.time_feedback_us;
  return u_applied_;
}

// ---- preparation ---------------------------------------------------------------------------------------------

void Controller::build_reference(const Eigen::Vector2d& near_angles, const References& refs) {
  cost_.tip_ref = refs.tips.transpose();
  has_input_ref_ = refs.inputs != nullptr;
  if (refs.inputs) {
    const Eigen::Ref<const Eigen::MatrixXd>& inputs = *refs.inputs;
    cost_.du_ref.col(0) = inputs.row(0).transpose() - u_prev_;
    for (int l = 1; l < horizon_; ++l) cost_.du_ref.col(l) = (inputs.row(l) - inputs.row(l - 1)).transpose();
    lqr_input_ = inputs.row(horizon_ - 1).transpose();
  } else {
    cost_.du_ref.setZero();
  }
  if (refs.states) {
    cost_.state_ref = refs.states->transpose();
    return;
  }
  const double L1 = arm_.params().L1, L2 = arm_.params().L2, dt = settings_.dt;
  const int nq = arm_.nq();
  Eigen::Vector2d near = near_angles;
  for (int l = 0; l < horizon_; ++l) {
    const Eigen::Vector2d tip(refs.tips(l, 0), refs.tips(l, 1));
    near = rigid_inverse_kinematics(L1, L2, tip, near);
    reference_angles_(0, l) = near(0);  // element-wise: GCC 12 -Warray-bounds false positive on a vector copy
    reference_angles_(1, l) = near(1);
  }
  cost_.state_ref.setZero();
  for (int l = 0; l < horizon_; ++l) {
    cost_.state_ref.col(l).head(2) = reference_angles_.col(l);
    if (horizon_ > 1) {
      const int from = l > 0 ? l - 1 : 0, to = l > 0 ? l : 1;
      cost_.state_ref.col(l).segment(nq, 2) = (reference_angles_.col(to) - reference_angles_.col(from)) / dt;
    }
  }
}

void Controller::update_terminal_cost() {
  if (!settings_.terminal_lqr) {
    info_.riccati_iterations = 0;
    info_.terminal_lqr_converged = false;
    return;
  }
  // LQR of the nominal model linearized about the reference state at the end of the horizon, with the stage
  // weights (tip error through the tip Jacobian there, plus W) and the terminal input weight.
  lqr_state_ = cost_.state_ref.col(horizon_ - 1);
  if (!has_input_ref_) lqr_input_ = plan_u_.col(horizon_ - 1);
  arm_.linearize_into(lqr_state_, lqr_input_, settings_.dt, settings_.substeps, lqr_next_, lqr_A_, lqr_B_, ws_);
  arm_.tip_jacobian_into(lqr_state_, lqr_tip_jacobian_);
  lqr_weighted_jacobian_.noalias() = cost_.tip_weight * lqr_tip_jacobian_;
  lqr_Q_.noalias() = lqr_tip_jacobian_.transpose() * lqr_weighted_jacobian_;
  lqr_Q_.diagonal() += stage_state_weight_;
  info_.terminal_lqr_converged = riccati_.solve(lqr_A_, lqr_B_, lqr_Q_, lqr_R_);
  info_.riccati_iterations = riccati_.iterations();
  if (info_.terminal_lqr_converged) {
    cost_.terminal_weight = riccati_.solution();
  } else {
    cost_.terminal_weight.setZero();
    cost_.terminal_weight.diagonal() = stage_state_weight_;
  }
}

void Controller::linearize_horizon() {
  lin_.u_prev = u_prev_;
  lin_.u_guess = plan_u_;
  if (predictor_ && !predictor_->uses_state()) {
    // The "paper" features do not depend on the predicted states: all windows first, so a large model's weights
    // evict the linearization's data once per sample instead of once per stage.
    predictor_->predict_horizon(lin_.u_guess);
    if (!predictor_->current_known()) lin_.states.col(0) += predictor_->residuals().col(0);
    for (int l = 0; l < horizon_; ++l) {
      linearize_stage(l);
      add_residual(l);
      linearize_tip(l);
    }
  } else if (predictor_) {
    // The row of sample k+j needs the predicted state x_{k+j}, so the model's stages and the linearization
    // alternate: once window j's residual is out, x_{k+j} follows and goes into its row before that row is read.
    predictor_->begin_horizon(lin_.u_guess);
    for (int stage = 0; stage < predictor_->horizon_stages(); ++stage) {
      const int j = predictor_->advance_horizon(stage);
      if (j < 0) continue;
      if (j > 0) {
        linearize_stage(j - 1);
        add_residual(j - 1);
        linearize_tip(j - 1);
      } else {
        lin_.states.col(0) += predictor_->residuals().col(0);
      }
      predictor_->set_predicted_state(j, lin_.states.col(j));
    }
  } else {
    for (int l = 0; l < horizon_; ++l) {
      linearize_stage(l);
      linearize_tip(l);
    }
    return;
  }
  if (predictor_->residuals_finite() && lin_.A.allFinite() && lin_.B.allFinite()) return;
  // Never predict with a non-finite residual: the nominal model alone for this linearization.
  info_.residual_rejected = true;
  lin_.states.col(0) = linearization_nominal_;
  for (int l = 0; l < horizon_; ++l) {
    linearize_stage(l);
    linearize_tip(l);
  }
}

void Controller::linearize_stage(int l) {
  arm_.linearize_into(lin_.states.col(l), lin_.u_guess.col(l), settings_.dt, settings_.substeps,
                      lin_.states.col(l + 1), lin_.A_block(l), lin_.B_block(l), ws_);
}

void Controller::add_residual(int l) {
  lin_.states.col(l + 1) += predictor_->residuals().col(l + 1);
  if (!use_residual_jacobians_) return;
  predictor_->row_jacobian(l + 1, residual_dx_, residual_du_);
  lin_.A_block(l) += residual_dx_;
  lin_.B_block(l) += residual_du_;
}

void Controller::linearize_tip(int l) {
  arm_.tip_position_into(lin_.states.col(l + 1), lin_.tip.col(l));
  arm_.tip_jacobian_into(lin_.states.col(l + 1), lin_.tip_jacobian_block(l));
}

// ---- feedback ------------------------------------------------------------------------------------------------

bool Controller::solve_qp(const Eigen::Ref<const Eigen::VectorXd>& deviation) {
  condenser_.gradient_at(deviation, qp_gradient_);
  // Warm start: the guess as increments from u_prev, and the previous duals shifted by one stage.
  plan_du_.head(nu_) = plan_u_.col(0) - u_prev_;
  for (int l = 1; l < horizon_; ++l) plan_du_.segment(l * nu_, nu_) = plan_u_.col(l) - plan_u_.col(l - 1);
  if (settings_.osqp.warm_start) qp_->warm_start(plan_du_, warm_dual_);
  const bool solved = qp_->solve(qp_gradient_);
  info_.qp_iterations += qp_->iterations();
  info_.solver_status = qp_->status();
  info_.solver_status_text = qp_->status_text();
  qp_solution_ = qp_->solution();
  if (solved) {
    condenser_.inputs(u_prev_, qp_solution_, plan_u_);
    warm_dual_ = qp_->dual();
    plan_du_ = qp_solution_;
  } else {
    warm_dual_.setZero();
  }
  return solved;
}

void Controller::brake(const Eigen::Ref<const Eigen::VectorXd>& x) {
  // u = -D thetadot, as far as the du bound allows this sample. Collocated joint damping only takes energy out of
  // the arm; the plan becomes "hold it" (the next QP's guess).
  info_.braking = true;
  const int nq = arm_.nq();
  brake_target_ = -settings_.brake_damping.cwiseProduct(x.segment(nq, 2));
  project(brake_target_);
  plan_u_.colwise() = u_applied_;
}

void Controller::project(const Eigen::Ref<const Eigen::Vector2d>& target) {
  // |u_prev + du| <= u_max and |du| <= du_max per joint: the intersection of two intervals containing 0
  // (since |u_prev| <= u_max), so never empty.
  for (int j = 0; j < nu_; ++j) {
    const double low = std::max(-settings_.du_max(j), -settings_.u_max(j) - u_prev_(j));
    const double high = std::min(settings_.du_max(j), settings_.u_max(j) - u_prev_(j));
    const double du = std::clamp(target(j) - u_prev_(j), low, high);
    u_applied_(j) = std::clamp(u_prev_(j) + du, -settings_.u_max(j), settings_.u_max(j));
  }
}

void Controller::report(const Eigen::Ref<const Eigen::VectorXd>& deviation) {
  // Predicted tip path and cost of the plan in the last linearization.
  if (info_.braking) {  // the plan: the brake move, then hold it
    plan_du_.setZero();
    plan_du_.head(nu_) = u_applied_ - u_prev_;
  }
  condenser_.predict(lin_, plan_du_, deviation, predicted_states_, predicted_tips_);
  cost_scratch_.noalias() = condenser_.hessian() * plan_du_;
  info_.cost = 0.5 * plan_du_.dot(cost_scratch_) + qp_gradient_.dot(plan_du_) + condenser_.constant_at(deviation);
  info_.planned_u = plan_u_.transpose();
  info_.predicted_tip = predicted_tips_.transpose();
}

void Controller::finish_sample(const Eigen::Ref<const Eigen::VectorXd>& x) {
  if (predictor_) predictor_->commit(x, measured_residual_, u_applied_);
  arm_.step_into(x, u_applied_, settings_.dt, settings_.substeps, nominal_next_, ws_);
  // Shift the plan for the next sample: it starts from the applied input.
  for (int l = 0; l + 1 < horizon_; ++l) plan_u_.col(l) = plan_u_.col(l + 1);
  const int m = condenser_.n_constraints() / 2;
  for (int block = 0; block < 2; ++block) {
    auto dual = warm_dual_.segment(block * m, m);
    for (int l = 0; l + 1 < horizon_; ++l) dual.segment(l * nu_, nu_) = dual.segment((l + 1) * nu_, nu_);
    dual.tail(nu_).setZero();
  }
  u_prev_ = u_applied_;
  has_previous_ = true;
}

void Controller::set_qp_iteration_limit(int max_iter) {
  if (max_iter < 1) {
    throw std::invalid_argument("Controller.set_qp_iteration_limit: max_iter: expected >= 1, got " +
                                std::to_string(max_iter));
  }
  qp_->set_max_iterations(max_iter);
}

QpSnapshot Controller::last_qp() const {
  QpSnapshot s;
  s.P = condenser_.hessian();
  s.q = qp_gradient_;
  s.A = condenser_.constraint_matrix();
  s.l = condenser_.lower();
  s.u = condenser_.upper();
  s.solution = qp_solution_;
  return s;
}

}  // namespace lbmpc
