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

double seconds_since(Clock::time_point start) { return std::chrono::duration<double>(Clock::now() - start).count(); }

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

template <class Derived>
void require_finite(const Eigen::MatrixBase<Derived>& m, const char* name) {
  if (!m.allFinite()) throw std::invalid_argument(std::string("Controller.step: ") + name + " contains NaN or inf");
}

// A step argument of shape (rows, cols) with finite entries.
void require_step_matrix(const Eigen::Ref<const Eigen::MatrixXd>& m, const char* name, int rows, int cols) {
  if (m.rows() != rows || m.cols() != cols) {
    throw std::invalid_argument(std::string("Controller.step: ") + name + " must have shape (" + std::to_string(rows) +
                                ", " + std::to_string(cols) + "), got (" + std::to_string(m.rows()) + ", " +
                                std::to_string(m.cols()) + ")");
  }
  require_finite(m, name);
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
  const std::string threads = std::to_string(LstmLimits::min_threads) + ".." + std::to_string(LstmLimits::max_threads);
  require(lstm_threads >= LstmLimits::min_threads && lstm_threads <= LstmLimits::max_threads, "lstm_threads",
          threads.c_str(), lstm_threads);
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
      qp_(condenser_.constraint_matrix(), settings.osqp),
      riccati_(nx_, nu_) {
  if (residual_model) {
    predictor_ = std::make_unique<ResidualPredictor>(std::move(residual_model), nx_, nu_, settings_.dt, horizon_,
                                                     arm_.params().fingerprint(),
                                                     settings_.allow_fingerprint_mismatch);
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
  qp_solution_ = Eigen::VectorXd::Zero(n_);
  cost_scratch_ = Eigen::VectorXd::Zero(n_);
  u_prev_.setZero();
  u_applied_.setZero();
  x_nominal_next_ = Eigen::VectorXd::Zero(nx_);
  residual_ = Eigen::VectorXd::Zero(nx_);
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
  if (predictor_ && !predictor_->uses_state()) register_working_set();
}

void Controller::register_working_set() {
  // In the order of first use after the residual model: linearization, condensing, QP, the step's end.
  ws_.add_memory_to(warmer_);
  warmer_.add(this, sizeof(*this));
  for (const Eigen::MatrixXd* m : {&lin_.states, &lin_.A, &lin_.B, &lin_.tip, &lin_.tip_jacobian, &lin_.u_guess}) {
    warmer_.add(*m);
  }
  warmer_.add(predictor_->horizon_residuals());
  for (const Eigen::MatrixXd* m : {&cost_.tip_ref, &cost_.state_ref, &cost_.terminal_weight, &cost_.du_ref}) {
    warmer_.add(*m);
  }
  warmer_.add(cost_.state_weight);
  warmer_.add(cost_.du_weight);
  condenser_.add_memory_to(warmer_);
  qp_.add_memory_to(warmer_);
  for (const Eigen::VectorXd* v : {&plan_du_, &warm_dual_, &qp_solution_, &cost_scratch_}) warmer_.add(*v);
  for (const Eigen::MatrixXd* m : {&plan_u_, &predicted_states_, &predicted_tips_, &info_.planned_u,
                                   &info_.predicted_tip}) {
    warmer_.add(*m);
  }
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
  if (!x0.allFinite()) throw std::invalid_argument("Controller.reset: x0 contains NaN or inf");
  if (!u_prev.allFinite()) throw std::invalid_argument("Controller.reset: u_prev contains NaN or inf");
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
  warm_dual_.setZero();
  has_previous_ = false;
  is_reset_ = true;
  if (predictor_) predictor_->reset(x0, u_prev);
  info_ = StepInfo{};
  info_.planned_u = Eigen::MatrixXd::Zero(horizon_, nu_);
  info_.predicted_tip = Eigen::MatrixXd::Zero(horizon_, 2);
}

void Controller::build_reference(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::MatrixXd>& ref,
                                 const Eigen::Ref<const Eigen::MatrixXd>* state_ref,
                                 const Eigen::Ref<const Eigen::MatrixXd>* input_ref) {
  cost_.tip_ref = ref.transpose();
  has_input_ref_ = input_ref != nullptr;
  if (input_ref) {
    cost_.du_ref.col(0) = input_ref->row(0).transpose() - u_prev_;
    for (int l = 1; l < horizon_; ++l) cost_.du_ref.col(l) = (input_ref->row(l) - input_ref->row(l - 1)).transpose();
    lqr_input_ = input_ref->row(horizon_ - 1).transpose();
  } else {
    cost_.du_ref.setZero();
  }
  if (state_ref) {
    cost_.state_ref = state_ref->transpose();
    return;
  }
  const double L1 = arm_.params().L1, L2 = arm_.params().L2, dt = settings_.dt;
  const int nq = arm_.nq();
  Eigen::Vector2d near = x.head(2);
  for (int l = 0; l < horizon_; ++l) {
    const Eigen::Vector2d tip(ref(l, 0), ref(l, 1));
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

void Controller::roll_out(const Eigen::Ref<const Eigen::VectorXd>& x, double& lstm_seconds) {
  lin_.states.col(0) = x;
  lin_.u_prev = u_prev_;
  lin_.u_guess = plan_u_;
  if (predictor_ && predictor_->uses_state()) {
    roll_out_with_state_features(lstm_seconds);
    return;
  }
  // The "paper" features do not depend on the predicted states: all H windows first, so a large model's
  // weights evict the linearization's data once per step instead of once per stage.
  const bool residuals_first = predictor_ != nullptr;
  const bool warm = residuals_first && settings_.prefetch_working_set;
  if (residuals_first) {
    const auto start = Clock::now();
    predictor_->predict_horizon(lin_.u_guess);
    lstm_seconds += seconds_since(start);
    warmer_.restart();
  }
  // A slice of the working set per stage (two before the first), so the refill overlaps the arithmetic.
  const std::size_t slice = warm ? warmer_.lines() / (horizon_ + 1) + 1 : 0;
  if (warm) warmer_.prefetch_lines(2 * slice);
  for (int l = 0; l < horizon_; ++l) {
    if (warm && l > 0) warmer_.prefetch_lines(slice);
    linearize_stage(l);
    if (residuals_first) lin_.states.col(l + 1) += predictor_->horizon_residuals().col(l);
    linearize_tip(l);
  }
}

void Controller::roll_out_with_state_features(double& lstm_seconds) {
  // The row of sample k+l needs the predicted state x_{k+l}, so the model's stages and the linearization
  // alternate: once stage l's residual is out, x_{k+l+1} follows and goes into its row before that row is read.
  auto start = Clock::now();
  predictor_->begin_horizon(lin_.u_guess);
  for (int stage = 0; stage < predictor_->horizon_stages(); ++stage) {
    const int l = predictor_->advance_horizon(stage);
    if (l < 0) continue;
    lstm_seconds += seconds_since(start);
    linearize_stage(l);
    lin_.states.col(l + 1) += predictor_->horizon_residuals().col(l);
    linearize_tip(l);
    start = Clock::now();
    predictor_->set_predicted_state(l + 1, lin_.states.col(l + 1));
  }
  lstm_seconds += seconds_since(start);
}

void Controller::linearize_stage(int l) {
  arm_.linearize_into(lin_.states.col(l), lin_.u_guess.col(l), settings_.dt, settings_.substeps,
                      lin_.states.col(l + 1), lin_.A_block(l), lin_.B_block(l), ws_);
}

void Controller::linearize_tip(int l) {
  arm_.tip_position_into(lin_.states.col(l + 1), lin_.tip.col(l));
  arm_.tip_jacobian_into(lin_.states.col(l + 1), lin_.tip_jacobian_block(l));
}

void Controller::compute_terminal_cost() {
  if (!settings_.terminal_lqr) {
    info_.riccati_iterations = 0;
    info_.terminal_lqr_converged = false;
    return;
  }
  // LQR of the nominal model linearized about the reference state at the end of the horizon, with the stage
  // weights (tip error through the tip Jacobian there, plus W) and the terminal input weight.
  lqr_state_ = cost_.state_ref.col(horizon_ - 1);
  if (!has_input_ref_) lqr_input_ = plan_u_.col(horizon_ - 1);
  arm_.linearize_into(lqr_state_, lqr_input_, settings_.dt, settings_.substeps, lqr_next_, lqr_A_,
                      lqr_B_, ws_);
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

void Controller::project_first_move() {
  // |u_prev + du| <= u_max and |du| <= du_max per joint: the intersection of two intervals containing 0
  // (since |u_prev| <= u_max), so never empty.
  for (int j = 0; j < nu_; ++j) {
    const double low = std::max(-settings_.du_max(j), -settings_.u_max(j) - u_prev_(j));
    const double high = std::min(settings_.du_max(j), settings_.u_max(j) - u_prev_(j));
    const double du = std::clamp(plan_u_(j, 0) - u_prev_(j), low, high);
    u_applied_(j) = std::clamp(u_prev_(j) + du, -settings_.u_max(j), settings_.u_max(j));
  }
}

const Eigen::Vector2d& Controller::step(const Eigen::Ref<const Eigen::VectorXd>& x,
                                        const Eigen::Ref<const Eigen::MatrixXd>& ref) {
  return step_with(x, ref, nullptr, nullptr);
}

const Eigen::Vector2d& Controller::step(const Eigen::Ref<const Eigen::VectorXd>& x,
                                        const Eigen::Ref<const Eigen::MatrixXd>& ref,
                                        const Eigen::Ref<const Eigen::MatrixXd>& state_ref,
                                        const Eigen::Ref<const Eigen::MatrixXd>& input_ref) {
  return step_with(x, ref, &state_ref, &input_ref);
}

const Eigen::Vector2d& Controller::step_with(const Eigen::Ref<const Eigen::VectorXd>& x,
                                             const Eigen::Ref<const Eigen::MatrixXd>& ref,
                                             const Eigen::Ref<const Eigen::MatrixXd>* state_ref,
                                             const Eigen::Ref<const Eigen::MatrixXd>* input_ref) {
  const auto step_start = Clock::now();
  if (!is_reset_) throw std::logic_error("Controller.step: call reset(x0, u_prev) first");
  if (x.size() != nx_) {
    throw std::invalid_argument("Controller.step: x must have " + std::to_string(nx_) + " entries, got " +
                                std::to_string(x.size()));
  }
  require_finite(x, "x");
  require_step_matrix(ref, "ref", horizon_, 2);
  if (state_ref) require_step_matrix(*state_ref, "state_ref", horizon_, nx_);
  if (input_ref) require_step_matrix(*input_ref, "input_ref", horizon_, nu_);

  double lstm_seconds = 0.0, condense_seconds = 0.0, qp_seconds = 0.0;
  if (predictor_) {
    const auto start = Clock::now();
    if (has_previous_) {
      residual_ = x - x_nominal_next_;
    } else {
      residual_.setZero();
    }
    predictor_->begin_sample(x, residual_, has_previous_);
    lstm_seconds += seconds_since(start);
  }

  info_.solved = true;
  info_.fallback = false;
  info_.qp_iterations = 0;
  for (int pass = 0; pass < settings_.sqp_iterations; ++pass) {
    const auto condense_start = Clock::now();
    double pass_lstm_seconds = 0.0;
    if (pass == 0) {
      build_reference(x, ref, state_ref, input_ref);
      // Needs only the reference and the plan: before the residual model, whose weights may evict the caches.
      compute_terminal_cost();
    }
    roll_out(x, pass_lstm_seconds);
    condenser_.condense(lin_, cost_);
    condenser_.set_bounds(u_prev_, settings_.u_max, settings_.du_max);
    lstm_seconds += pass_lstm_seconds;
    condense_seconds += seconds_since(condense_start) - pass_lstm_seconds;

    const auto qp_start = Clock::now();
    // Warm start: the guess as increments from u_prev, and the previous duals shifted by one stage.
    plan_du_.head(nu_) = plan_u_.col(0) - u_prev_;
    for (int l = 1; l < horizon_; ++l) plan_du_.segment(l * nu_, nu_) = plan_u_.col(l) - plan_u_.col(l - 1);
    if (settings_.osqp.warm_start) qp_.warm_start(plan_du_, warm_dual_);
    const bool solved = qp_.solve(condenser_.hessian(), condenser_.gradient(), condenser_.lower(), condenser_.upper());
    info_.qp_iterations += qp_.iterations();
    info_.solver_status = qp_.status();
    info_.solver_status_text = qp_.status_text();
    qp_solution_ = qp_.solution();
    if (solved) {
      condenser_.inputs(u_prev_, qp_solution_, plan_u_);
      warm_dual_ = qp_.dual();
      plan_du_ = qp_solution_;
    }
    qp_seconds += seconds_since(qp_start);
    if (!solved) {
      // Keep the guess (the shifted previous plan, or the previous pass's solution): feasible by construction.
      info_.solved = false;
      info_.fallback = true;
      warm_dual_.setZero();
      break;
    }
  }

  project_first_move();

  // Predicted tip path and cost of the plan in the last linearization.
  condenser_.predict(lin_, plan_du_, predicted_states_, predicted_tips_);
  cost_scratch_.noalias() = condenser_.hessian() * plan_du_;
  info_.cost = 0.5 * plan_du_.dot(cost_scratch_) + condenser_.gradient().dot(plan_du_) + condenser_.constant();
  info_.planned_u = plan_u_.transpose();
  info_.predicted_tip = predicted_tips_.transpose();

  if (predictor_) {
    const auto start = Clock::now();
    predictor_->commit(u_applied_);
    arm_.step_into(x, u_applied_, settings_.dt, settings_.substeps, x_nominal_next_, ws_);
    lstm_seconds += seconds_since(start);
  }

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

  info_.time_lstm_us = 1e6 * lstm_seconds;
  info_.time_condense_us = 1e6 * condense_seconds;
  info_.time_qp_us = 1e6 * qp_seconds;
  info_.time_total_us = 1e6 * seconds_since(step_start);
  return u_applied_;
}

QpSnapshot Controller::last_qp() const {
  QpSnapshot s;
  s.P = condenser_.hessian();
  s.q = condenser_.gradient();
  s.A = condenser_.constraint_matrix();
  s.l = condenser_.lower();
  s.u = condenser_.upper();
  s.solution = qp_solution_;
  return s;
}

}  // namespace lbmpc
