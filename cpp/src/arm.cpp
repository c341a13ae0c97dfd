#include "lbmpc/arm.hpp"

#include <Eigen/Eigenvalues>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>
#include <type_traits>

#include "lbmpc/rk4.hpp"
#include "small_factorizations.hpp"

namespace lbmpc {

namespace {

void require_size(const Eigen::Ref<const Eigen::VectorXd>& v, const char* name, Eigen::Index n) {
  if (v.size() != n) {
    std::ostringstream s;
    s << name << ": expected length " << n << ", got " << v.size();
    throw std::invalid_argument(s.str());
  }
  for (Eigen::Index k = 0; k < n; ++k) {
    if (!std::isfinite(v[k])) {
      std::ostringstream s;
      s << name << ": expected finite values, got " << v[k] << " at index " << k;
      throw std::invalid_argument(s.str());
    }
  }
}

void require_step(double dt, int substeps) {
  if (!(dt > 0.0) || !std::isfinite(dt)) {
    std::ostringstream s;
    s << "dt: expected a finite step > 0 [s], got " << dt;
    throw std::invalid_argument(s.str());
  }
  if (substeps < 1) throw std::invalid_argument("substeps: expected an integer >= 1, got " + std::to_string(substeps));
}

/// f(std::integral_constant<int, nq>) for nq = 2 + n_modes (n_modes 1..kMaxModes, validated by ArmParams).
template <class F>
decltype(auto) with_positions(int n_modes, F&& f) {
  switch (n_modes) {
    case 1:
      return f(std::integral_constant<int, 3>{});
    case 2:
      return f(std::integral_constant<int, 4>{});
    case 3:
      return f(std::integral_constant<int, 5>{});
    default:
      return f(std::integral_constant<int, 6>{});
  }
}

}  // namespace

/// The arm's equations for NQ = 2 + n_modes positions with fixed-size types (docs/model.md): M(q), h(q, qd), the
/// joint friction and gravity, the state derivative, and its exact Jacobians written out by hand (M depends on
/// theta2 and the modal coordinates only; h is quadratic in the rates).
template <int NQ>
class ArmKernel {
 public:
  static constexpr int kModes = NQ - 2;
  static constexpr int NX = 2 * NQ;
  using Positions = Eigen::Matrix<double, NQ, 1>;
  using Modes = Eigen::Matrix<double, kModes, 1>;
  using PositionMatrix = Eigen::Matrix<double, NQ, NQ>;
  using State = Eigen::Matrix<double, NX, 1>;
  using Input = Eigen::Matrix<double, 2, 1>;
  using StateMatrix = Eigen::Matrix<double, NX, NX>;
  using InputMatrix = Eigen::Matrix<double, NX, 2>;

  explicit ArmKernel(const FlexibleArm& arm)
      : p_(arm.params_),
        beam_(arm.beam_),
        mass_shape_(beam_.mass_shape.data()),
        moment_shape_(beam_.moment_shape.data()),
        modal_mass_(beam_.modal_mass.data()),
        stiffness_(arm.stiffness_.data() + 2 * NQ + 2, Eigen::OuterStride<>(NQ)),
        damping_(arm.damping_.data() + 2 * NQ + 2, Eigen::OuterStride<>(NQ)),
        has_friction_(arm.has_friction_),
        has_gravity_(arm.has_gravity_),
        lumped_moment_(p_.m_L1 * p_.c_L1 + (p_.M_j + beam_.mass) * p_.L1) {}

  /// The terms of M and h shared by both (c = cos theta2, s = sin theta2, the modal sums).
  struct Terms {
    double c, s;
    double coupling;         // L1 (S1 c - s a'delta): M(0, 1) - M(1, 1)
    double coupling_angle;   // d coupling / d theta2 = -L1 (S1 s + c a'delta)
    double link2_rotation;   // M(1, 1)
    Modes modal_momentum;    // Mphi delta
  };

  Terms terms(const Positions& q) const {
    Terms t;
    t.c = std::cos(q[1]);
    t.s = std::sin(q[1]);
    const auto delta = q.template tail<kModes>();
    const double a_d = mass_shape_.dot(delta);
    t.modal_momentum.noalias() = modal_mass_ * delta;
    t.coupling = p_.L1 * (beam_.first_moment * t.c - t.s * a_d);
    t.coupling_angle = -p_.L1 * (beam_.first_moment * t.s + t.c * a_d);
    t.link2_rotation = p_.I_h + p_.I_j + beam_.second_moment + delta.dot(t.modal_momentum);
    return t;
  }

  void mass_matrix(const Terms& t, PositionMatrix& M) const {
    const double link1_rotation = p_.J_L1 + (p_.M_j + beam_.mass) * p_.L1 * p_.L1;
    M(0, 0) = link1_rotation + 2.0 * t.coupling + t.link2_rotation;
    M(0, 1) = t.coupling + t.link2_rotation;
    M(1, 0) = M(0, 1);
    M(1, 1) = t.link2_rotation;
    for (int i = 0; i < kModes; ++i) {
      M(0, 2 + i) = p_.L1 * mass_shape_[i] * t.c + moment_shape_[i];
      M(2 + i, 0) = M(0, 2 + i);
      M(1, 2 + i) = moment_shape_[i];
      M(2 + i, 1) = moment_shape_[i];
    }
    M.template bottomRightCorner<kModes, kModes>() = modal_mass_;
  }

  /// h(q, qd) = Mdot qd - 1/2 d/dq (qd' M qd) (Coriolis and centrifugal terms).
  void bias(const Terms& t, const Positions& qd, Positions& h) const {
    const double w1 = qd[0], w2 = qd[1], w = w1 + w2;  // w: absolute angular velocity of link 2
    const auto delta_rate = qd.template tail<kModes>();
    const double E = -p_.L1 * t.s * mass_shape_.dot(delta_rate);
    const double F = 2.0 * t.modal_momentum.dot(delta_rate);
    h[0] = t.coupling_angle * w2 * (2.0 * w1 + w2) + (2.0 * E + F) * w;
    h[1] = -t.coupling_angle * w1 * w1 + F * w;
    h.template tail<kModes>() = (p_.L1 * t.s * w1 * w1) * mass_shape_ - (w * w) * t.modal_momentum;
  }

  /// Friction torque tau_f(w) of one joint at joint rate w [rad/s] and its derivative d tau_f / d w.
  void joint_friction(double w, double viscous, double coulomb, double stribeck, double& tau, double& slope) const {
    const double r = w / p_.stribeck_velocity, breakaway = stribeck * std::exp(-r * r);
    const double sign = std::tanh(w / p_.friction_smoothing), level = coulomb + breakaway;
    tau = viscous * w + level * sign;
    slope = viscous + level * (1.0 - sign * sign) / p_.friction_smoothing -
            (2.0 * r / p_.stribeck_velocity) * breakaway * sign;
  }

  /// tau_f of both joints at the joint rates qd[0], qd[1] and the diagonal of its Jacobian.
  void friction(const Positions& qd, Input& tau, Input& slope) const {
    joint_friction(qd[0], p_.viscous_1, p_.coulomb_1, p_.stribeck_1, tau[0], slope[0]);
    joint_friction(qd[1], p_.viscous_2, p_.coulomb_2, p_.stribeck_2, tau[1], slope[1]);
  }

  /// Gravity: the first moment of all masses is P(q) = lumped e(theta1) + R(phi) [S1, a'delta] (lumped = m_L1 c_L1
  /// + (M_j + m_b) L1, e(t) = [cos t, sin t]) and V = -g . P. With C(t) = g . e(t) and its derivative
  /// D(t) = g . e'(t): V = -(lumped C(theta1) + S1 C(phi) + a'delta D(phi)).
  struct GravityTerms {
    double C1, D1;  // C(theta1), D(theta1)
    double Cp, Dp;  // C(phi), D(phi)
    double deflection_moment;  // a'delta
  };

  GravityTerms gravity_terms(const Positions& q) const {
    const double c1 = std::cos(q[0]), s1 = std::sin(q[0]), phi = q[0] + q[1];
    const double cp = std::cos(phi), sp = std::sin(phi), gx = p_.gravity_x, gy = p_.gravity_y;
    return {gx * c1 + gy * s1, gy * c1 - gx * s1, gx * cp + gy * sp, gy * cp - gx * sp,
            mass_shape_.dot(q.template tail<kModes>())};
  }

  double gravity_potential(const GravityTerms& g) const {
    return -(lumped_moment_ * g.C1 + beam_.first_moment * g.Cp + g.deflection_moment * g.Dp);
  }

  /// dV/dq.
  void gravity_gradient(const GravityTerms& g, Positions& gradient) const {
    const double link2 = g.deflection_moment * g.Cp - beam_.first_moment * g.Dp;
    gradient[0] = link2 - lumped_moment_ * g.D1;
    gradient[1] = link2;
    gradient.template tail<kModes>() = -g.Dp * mass_shape_;
  }

  /// G(:, positions) += d^2 V / dq^2 (zero on the modal block).
  template <class Jacobian>
  void add_gravity_hessian(const GravityTerms& g, Jacobian& G) const {
    const double link2 = beam_.first_moment * g.Cp + g.deflection_moment * g.Dp;
    G(0, 0) += lumped_moment_ * g.C1 + link2;
    G(0, 1) += link2;
    G(1, 0) += link2;
    G(1, 1) += link2;
    for (int i = 0; i < kModes; ++i) {
      const double mode = mass_shape_[i] * g.Cp;
      G(0, 2 + i) += mode;
      G(1, 2 + i) += mode;
      G(2 + i, 0) += mode;
      G(2 + i, 1) += mode;
    }
  }

  /// The generalized force B (u - tau_f) - h - K q - D qd - dV/dq.
  void force(const Terms& t, const State& x, const Input& u, Positions& f) const {
    bias(t, x.template tail<NQ>(), f);
    f = -f;
    f.template head<2>() += u;
    f.template tail<kModes>().noalias() -= stiffness_ * x.template segment<kModes>(2);
    f.template tail<kModes>().noalias() -= damping_ * x.template tail<kModes>();
    if (has_friction_) {
      Input tau, slope;
      friction(x.template tail<NQ>(), tau, slope);
      f.template head<2>() -= tau;
    }
    if (has_gravity_) {
      Positions gradient;
      gravity_gradient(gravity_terms(x.template head<NQ>()), gradient);
      f -= gradient;
    }
  }

  void dynamics(const State& x, const Input& u, State& xdot) const {
    const Terms t = terms(x.template head<NQ>());
    PositionMatrix M;
    mass_matrix(t, M);
    Positions f;
    force(t, x, u, f);
    detail::SmallCholesky<NQ>(M).solve_in_place(f);
    xdot.template head<NQ>() = x.template tail<NQ>();
    xdot.template tail<NQ>() = f;
  }

  /// xdot and its Jacobians. With qdd solving M qdd = f(x, u): d qdd / dx = -M^-1 d(M qdd - f)/dx at fixed qdd.
  void dynamics_linearized(const State& x, const Input& u, State& xdot, StateMatrix& f_x, InputMatrix& f_u) const {
    const Positions q = x.template head<NQ>(), qd = x.template tail<NQ>();
    const Terms t = terms(q);
    PositionMatrix M;
    mass_matrix(t, M);
    Positions f;
    force(t, x, u, f);
    const detail::SmallCholesky<NQ> factor(M);
    Positions a = f;
    factor.solve_in_place(a);

    // G = d(M a + h + K q + D qd + B tau_f + dV/dq) / d[q, qd] at fixed a (NQ x NX); without gravity column 0
    // (theta1) is zero.
    Eigen::Matrix<double, NQ, NX> G = Eigen::Matrix<double, NQ, NX>::Zero();
    const double L1 = p_.L1, w1 = qd[0], w2 = qd[1], w = w1 + w2;
    const auto delta_rate = qd.template tail<kModes>();
    const auto a_modes = a.template tail<kModes>();
    const double a_dd = mass_shape_.dot(delta_rate);
    const double E = -L1 * t.s * a_dd;
    const double F = 2.0 * t.modal_momentum.dot(delta_rate);
    const Modes rate_momentum = modal_mass_ * delta_rate;  // Mphi delta_rate: d F / d delta = 2 of it
    const double mode_acceleration = mass_shape_.dot(a_modes);
    // theta2: M a through the coupling (and M(0, 2+i)); h through coupling_angle, E and the modal rows.
    G(0, 1) = t.coupling_angle * (2.0 * a[0] + a[1]) - L1 * t.s * mode_acceleration - t.coupling * w2 * (2.0 * w1 + w2) -
              2.0 * L1 * t.c * a_dd * w;
    G(1, 1) = t.coupling_angle * a[0] + t.coupling * w1 * w1;
    G.template block<kModes, 1>(2, 1) = (-L1 * t.s * a[0] + L1 * t.c * w1 * w1) * mass_shape_;
    // delta_k: coupling and link2_rotation in M a; coupling_angle, Mphi delta and F in h; stiffness.
    for (int k = 0; k < kModes; ++k) {
      const double coupling_k = -L1 * t.s * mass_shape_[k], rotation_k = 2.0 * t.modal_momentum[k];
      const double coupling_angle_k = -L1 * t.c * mass_shape_[k];
      G(0, 2 + k) = (2.0 * coupling_k + rotation_k) * a[0] + (coupling_k + rotation_k) * a[1] +
                    coupling_angle_k * w2 * (2.0 * w1 + w2) + 2.0 * rate_momentum[k] * w;
      G(1, 2 + k) = (coupling_k + rotation_k) * a[0] + rotation_k * a[1] - coupling_angle_k * w1 * w1 +
                    2.0 * rate_momentum[k] * w;
    }
    G.template block<kModes, kModes>(2, 2) = -(w * w) * modal_mass_ + stiffness_;
    // Rates: w1, w2, the modal rates; damping.
    G(0, NQ) = 2.0 * t.coupling_angle * w2 + 2.0 * E + F;
    G(1, NQ) = -2.0 * t.coupling_angle * w1 + F;
    G.template block<kModes, 1>(2, NQ) = (2.0 * L1 * t.s * w1) * mass_shape_ - (2.0 * w) * t.modal_momentum;
    G(0, NQ + 1) = 2.0 * t.coupling_angle * (w1 + w2) + 2.0 * E + F;
    G(1, NQ + 1) = F;
    G.template block<kModes, 1>(2, NQ + 1) = -(2.0 * w) * t.modal_momentum;
    for (int k = 0; k < kModes; ++k) {
      G(0, NQ + 2 + k) = 2.0 * (-L1 * t.s * mass_shape_[k] + t.modal_momentum[k]) * w;
      G(1, NQ + 2 + k) = 2.0 * t.modal_momentum[k] * w;
    }
    G.template block<kModes, kModes>(2, NQ + 2) = damping_;
    if (has_friction_) {
      Input tau, slope;
      friction(qd, tau, slope);
      G(0, NQ) += slope[0];
      G(1, NQ + 1) += slope[1];
    }
    if (has_gravity_) add_gravity_hessian(gravity_terms(q), G);

    xdot.template head<NQ>() = qd;
    xdot.template tail<NQ>() = a;
    f_x.template topLeftCorner<NQ, NQ>().setZero();
    f_x.template topRightCorner<NQ, NQ>().setIdentity();
    factor.solve_in_place(G);
    f_x.template bottomRows<NQ>() = -G;
    Eigen::Matrix<double, NQ, 2> input_gain = PositionMatrix::Identity().template leftCols<2>();
    factor.solve_in_place(input_gain);
    f_u.template topRows<NQ>().setZero();
    f_u.template bottomRows<NQ>() = input_gain;
  }

  void step(const State& x, const Input& u, double dt, int substeps, State& x_next) const {
    const auto rhs = [this](const State& state, const Input& input, State& rate) { dynamics(state, input, rate); };
    rk4_integrate<NX, 2>(rhs, x, u, dt, substeps, x_next);
  }

  void linearize(const State& x, const Input& u, double dt, int substeps, State& x_next, StateMatrix& A,
                 InputMatrix& B) const {
    const auto rhs = [this](const State& state, const Input& input, State& rate, StateMatrix& rate_x,
                            InputMatrix& rate_u) { dynamics_linearized(state, input, rate, rate_x, rate_u); };
    rk4_integrate_linearized<NX, 2>(rhs, x, u, dt, substeps, x_next, A, B);
  }

  /// The actuator states' place in x and the lag's factors over one sample of dt in `substeps` substeps of h:
  /// e^(-h / T), the first substep's mean weight (T / h) (1 - e^(-h / T)) and e^(-dt / T) (all 0 for T = 0).
  struct Actuators {
    bool lag;
    int delay, lag_offset, queue_offset;
    Input step_decay, first_weight, end_decay;
  };

  Actuators actuators(double dt, int substeps) const {
    Actuators a;
    a.lag = p_.has_actuator_lag();
    a.delay = p_.input_delay;
    a.lag_offset = NX;
    a.queue_offset = NX + (a.lag ? 2 : 0);
    const double h = dt / substeps, T[2] = {p_.actuator_lag_1, p_.actuator_lag_2};
    for (int j = 0; j < 2; ++j) {
      const bool on = T[j] > 0.0;
      a.step_decay[j] = on ? std::exp(-h / T[j]) : 0.0;
      a.first_weight[j] = on ? (T[j] / h) * (1.0 - a.step_decay[j]) : 0.0;
      a.end_decay[j] = on ? std::exp(-dt / T[j]) : 0.0;
    }
    return a;
  }

  /// One sample of the arm with actuator states (FlexibleArm's class comment). x_next may alias x.
  template <class In, class Out>
  void actuated_step(const In& x, const Input& u, double dt, int substeps, Out&& x_next) const {
    const Actuators act = actuators(dt, substeps);
    State state = x.template head<NX>(), next;
    const Input applied = act.delay > 0 ? Input(x.template segment<2>(act.queue_offset)) : u;
    const Input lag = act.lag ? Input(x.template segment<2>(act.lag_offset)) : Input::Zero();
    if (act.lag) {
      const double h = dt / substeps;
      const Input offset = lag - applied;
      Input weight = act.first_weight;
      for (int i = 0; i < substeps; ++i) {
        step(state, applied + offset.cwiseProduct(weight), h, 1, next);
        state = next;
        weight = weight.cwiseProduct(act.step_decay);
      }
      x_next.template segment<2>(act.lag_offset) = applied + offset.cwiseProduct(act.end_decay);
    } else {
      step(state, applied, dt, substeps, next);
      state = next;
    }
    x_next.template head<NX>() = state;
    shift_queue(act, x, u, x_next);
  }

  /// actuated_step with its Jacobians A (nx x nx) and B (nx x 2): the per-substep RK4 Jacobians chained, the lag
  /// linear in its state and the applied command, the queue a shift.
  template <class In, class Out, class StateJacobian, class InputJacobian>
  void actuated_linearize(const In& x, const Input& u, double dt, int substeps, Out&& x_next, StateJacobian& A,
                          InputJacobian& B) const {
    const Actuators act = actuators(dt, substeps);
    State state = x.template head<NX>(), next;
    const Input applied = act.delay > 0 ? Input(x.template segment<2>(act.queue_offset)) : u;
    // d [q, qdot]' / d [q, qdot, tau_lag, applied command]
    Eigen::Matrix<double, NX, NX + 4> J;
    StateMatrix step_x;
    InputMatrix step_u;
    Input lag_gain = Input::Zero();  // d tau_lag' / d applied (diagonal)
    if (act.lag) {
      const double h = dt / substeps;
      const Input offset = Input(x.template segment<2>(act.lag_offset)) - applied;
      Input weight = act.first_weight;
      Eigen::Matrix<double, NX, NX + 4> chained;
      J.setZero();
      J.template leftCols<NX>().setIdentity();
      for (int i = 0; i < substeps; ++i) {
        linearize(state, applied + offset.cwiseProduct(weight), h, 1, next, step_x, step_u);
        state = next;
        chained.noalias() = step_x.lazyProduct(J);
        J = chained;
        J.template middleCols<2>(NX) += step_u * weight.asDiagonal();
        J.template rightCols<2>() += step_u * (Input::Ones() - weight).asDiagonal();
        weight = weight.cwiseProduct(act.step_decay);
      }
      lag_gain = Input::Ones() - act.end_decay;
      x_next.template segment<2>(act.lag_offset) = applied + offset.cwiseProduct(act.end_decay);
    } else {
      linearize(state, applied, dt, substeps, next, step_x, step_u);
      state = next;
      J.template leftCols<NX>() = step_x;
      J.template rightCols<2>() = step_u;
    }
    A.setZero();
    B.setZero();
    A.template topLeftCorner<NX, NX>() = J.template leftCols<NX>();
    if (act.lag) {
      A.template block<NX, 2>(0, act.lag_offset) = J.template middleCols<2>(NX);
      A.template block<2, 2>(act.lag_offset, act.lag_offset) = act.end_decay.asDiagonal();
    }
    if (act.delay > 0) {
      A.template block<NX, 2>(0, act.queue_offset) = J.template rightCols<2>();
      if (act.lag) A.template block<2, 2>(act.lag_offset, act.queue_offset) = lag_gain.asDiagonal();
      for (int k = 0; k + 1 < act.delay; ++k)
        A.template block<2, 2>(act.queue_offset + 2 * k, act.queue_offset + 2 * k + 2).setIdentity();
      B.template block<2, 2>(act.queue_offset + 2 * (act.delay - 1), 0).setIdentity();
    } else {
      B.template topRows<NX>() = J.template rightCols<2>();
      if (act.lag) B.template block<2, 2>(act.lag_offset, 0) = lag_gain.asDiagonal();
    }
    x_next.template head<NX>() = state;
    shift_queue(act, x, u, x_next);
  }

 private:
  /// queue' = [queue[1:], u], oldest first; forward, so that x_next may alias x.
  template <class In, class Out>
  static void shift_queue(const Actuators& act, const In& x, const Input& u, Out& x_next) {
    if (act.delay == 0) return;
    for (int k = 0; k + 1 < act.delay; ++k)
      x_next.template segment<2>(act.queue_offset + 2 * k) = x.template segment<2>(act.queue_offset + 2 * k + 2);
    x_next.template segment<2>(act.queue_offset + 2 * (act.delay - 1)) = u;
  }

  const ArmParams& p_;
  const BeamModalIntegrals& beam_;
  Eigen::Map<const Modes> mass_shape_, moment_shape_;
  Eigen::Map<const Eigen::Matrix<double, kModes, kModes>> modal_mass_;
  // The modal blocks of K and D (their joint rows and columns are zero).
  Eigen::Map<const Eigen::Matrix<double, kModes, kModes>, 0, Eigen::OuterStride<>> stiffness_, damping_;
  bool has_friction_, has_gravity_;
  double lumped_moment_;  // m_L1 c_L1 + (M_j + m_b) L1 [kg m]: first moment of the masses on the theta1 axis
};

FlexibleArm::FlexibleArm(const ArmParams& params)
    : params_(params),
      has_friction_(params.has_friction()),
      has_gravity_(params.has_gravity()),
      n_actuator_states_(params.n_actuator_states()) {
  params_.validate();
  const int m = params_.n_modes;
  const CantileverModes modes(params_.L2, params_.m_L2 / (params_.rhoA * params_.L2), m);
  beam_ = beam_modal_integrals(modes, params_.rhoA, params_.EI, params_.m_L2);

  // Locked-joint modes: K v = omega^2 Mphi v with v' Mphi v = 1; D = Mphi V diag(2 zeta omega) V' Mphi.
  const Eigen::GeneralizedSelfAdjointEigenSolver<Eigen::MatrixXd> eigen(beam_.modal_stiffness, beam_.modal_mass);
  natural_frequencies_ = eigen.eigenvalues().cwiseMax(0.0).cwiseSqrt();
  const Eigen::MatrixXd mass_times_vectors = beam_.modal_mass * eigen.eigenvectors();
  const Eigen::MatrixXd modal_damping =
      mass_times_vectors * (2.0 * params_.damping_ratio * natural_frequencies_).asDiagonal() *
      mass_times_vectors.transpose();

  stiffness_.setZero(nq(), nq());
  damping_.setZero(nq(), nq());
  stiffness_.bottomRightCorner(m, m) = 0.5 * (beam_.modal_stiffness + beam_.modal_stiffness.transpose());
  damping_.bottomRightCorner(m, m) = 0.5 * (modal_damping + modal_damping.transpose());
}

Eigen::MatrixXd FlexibleArm::mass_matrix(const Eigen::Ref<const Eigen::VectorXd>& q) const {
  require_size(q, "q", nq());
  return with_positions(params_.n_modes, [&](auto positions) -> Eigen::MatrixXd {
    using Kernel = ArmKernel<decltype(positions)::value>;
    const Kernel kernel(*this);
    typename Kernel::PositionMatrix M;
    kernel.mass_matrix(kernel.terms(q), M);
    return M;
  });
}

Eigen::VectorXd FlexibleArm::bias(const Eigen::Ref<const Eigen::VectorXd>& q,
                                  const Eigen::Ref<const Eigen::VectorXd>& qd) const {
  require_size(q, "q", nq());
  require_size(qd, "qd", nq());
  return with_positions(params_.n_modes, [&](auto positions) -> Eigen::VectorXd {
    using Kernel = ArmKernel<decltype(positions)::value>;
    const Kernel kernel(*this);
    typename Kernel::Positions h;
    kernel.bias(kernel.terms(q), qd, h);
    return h;
  });
}

Eigen::VectorXd FlexibleArm::natural_frequencies() const { return natural_frequencies_; }

Eigen::VectorXd FlexibleArm::dynamics(const Eigen::Ref<const Eigen::VectorXd>& x,
                                      const Eigen::Ref<const Eigen::VectorXd>& u) const {
  require_size(x, "x", nx());
  require_size(u, "u", nu());
  if (n_actuator_states_ > 0) {
    throw std::logic_error(
        "dynamics: not defined for the arm with actuator states (n_actuator_states = " +
        std::to_string(n_actuator_states_) + "), a sampled model (input delay, lag over the sample): use step()");
  }
  return with_positions(params_.n_modes, [&](auto positions) -> Eigen::VectorXd {
    using Kernel = ArmKernel<decltype(positions)::value>;
    typename Kernel::State xdot;
    Kernel(*this).dynamics(x, u, xdot);
    return xdot;
  });
}

void FlexibleArm::step_into(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& u,
                            double dt, int substeps, Eigen::Ref<Eigen::VectorXd> x_next, ArmWorkspace& /*ws*/) const {
  with_positions(params_.n_modes, [&](auto positions) {
    using Kernel = ArmKernel<decltype(positions)::value>;
    if (n_actuator_states_ > 0) {
      Kernel(*this).actuated_step(x, u, dt, substeps, x_next);
      return;
    }
    typename Kernel::State next;
    Kernel(*this).step(x, u, dt, substeps, next);
    x_next = next;
  });
}

void FlexibleArm::linearize_into(const Eigen::Ref<const Eigen::VectorXd>& x,
                                 const Eigen::Ref<const Eigen::VectorXd>& u, double dt, int substeps,
                                 Eigen::Ref<Eigen::VectorXd> x_next, Eigen::Ref<Eigen::MatrixXd> A,
                                 Eigen::Ref<Eigen::MatrixXd> B, ArmWorkspace& /*ws*/) const {
  with_positions(params_.n_modes, [&](auto positions) {
    using Kernel = ArmKernel<decltype(positions)::value>;
    if (n_actuator_states_ > 0) {
      Kernel(*this).actuated_linearize(x, u, dt, substeps, x_next, A, B);
      return;
    }
    typename Kernel::State next;
    typename Kernel::StateMatrix state_jacobian;
    typename Kernel::InputMatrix input_jacobian;
    Kernel(*this).linearize(x, u, dt, substeps, next, state_jacobian, input_jacobian);
    x_next = next;
    A = state_jacobian;
    B = input_jacobian;
  });
}

void FlexibleArm::step_batch_into(const Eigen::Ref<const RowMatrix>& X, const Eigen::Ref<const RowMatrix>& U,
                                  double dt, int substeps, Eigen::Ref<RowMatrix> X_next) const {
  with_positions(params_.n_modes, [&](auto positions) {
    using Kernel = ArmKernel<decltype(positions)::value>;
    const Kernel kernel(*this);
    if (n_actuator_states_ > 0) {
      for (Eigen::Index row = 0; row < X.rows(); ++row)
        kernel.actuated_step(X.row(row).transpose(), U.row(row).transpose(), dt, substeps,
                             X_next.row(row).transpose());
      return;
    }
    typename Kernel::State x, next;
    typename Kernel::Input u;
    for (Eigen::Index row = 0; row < X.rows(); ++row) {
      x = X.row(row).transpose();
      u = U.row(row).transpose();
      kernel.step(x, u, dt, substeps, next);
      X_next.row(row) = next.transpose();
    }
  });
}

FlexibleArm::RowMatrix FlexibleArm::step_batch(const Eigen::Ref<const RowMatrix>& X,
                                               const Eigen::Ref<const RowMatrix>& U, double dt, int substeps) const {
  if (X.cols() != nx() || U.cols() != nu() || U.rows() != X.rows()) {
    std::ostringstream s;
    s << "step_batch: expected X (n, " << nx() << ") and U (n, " << nu() << ") with the same n, got X (" << X.rows()
      << ", " << X.cols() << ") and U (" << U.rows() << ", " << U.cols() << ")";
    throw std::invalid_argument(s.str());
  }
  if (!X.allFinite()) throw std::invalid_argument("step_batch: X: expected finite values");
  if (!U.allFinite()) throw std::invalid_argument("step_batch: U: expected finite values");
  require_step(dt, substeps);
  RowMatrix X_next(X.rows(), nx());
  step_batch_into(X, U, dt, substeps, X_next);
  return X_next;
}

Eigen::VectorXd FlexibleArm::step(const Eigen::Ref<const Eigen::VectorXd>& x,
                                  const Eigen::Ref<const Eigen::VectorXd>& u, double dt, int substeps) const {
  require_size(x, "x", nx());
  require_size(u, "u", nu());
  require_step(dt, substeps);
  ArmWorkspace ws(*this);
  Eigen::VectorXd x_next(nx());
  step_into(x, u, dt, substeps, x_next, ws);
  return x_next;
}

void FlexibleArm::linearize(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& u,
                            double dt, int substeps, Eigen::MatrixXd& A, Eigen::MatrixXd& B) const {
  require_size(x, "x", nx());
  require_size(u, "u", nu());
  require_step(dt, substeps);
  ArmWorkspace ws(*this);
  Eigen::VectorXd x_next(nx());
  A.resize(nx(), nx());
  B.resize(nx(), nu());
  linearize_into(x, u, dt, substeps, x_next, A, B, ws);
}

void FlexibleArm::tip_position_into(const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::Ref<Eigen::Vector2d> p) const {
  const double phi = x[0] + x[1];
  const double tip_deflection = x.segment(2, params_.n_modes).sum();
  const double c = std::cos(phi), s = std::sin(phi);
  p[0] = params_.L1 * std::cos(x[0]) + c * params_.L2 - s * tip_deflection;
  p[1] = params_.L1 * std::sin(x[0]) + s * params_.L2 + c * tip_deflection;
}

void FlexibleArm::tip_jacobian_into(const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::Ref<Eigen::MatrixXd> J) const {
  const double phi = x[0] + x[1];
  const double tip_deflection = x.segment(2, params_.n_modes).sum();
  const double c = std::cos(phi), s = std::sin(phi);
  J.setZero();
  // d/dphi R(phi) [L2; w] = R(phi) [-w; L2]
  J(0, 1) = -c * tip_deflection - s * params_.L2;
  J(1, 1) = -s * tip_deflection + c * params_.L2;
  J(0, 0) = J(0, 1) - params_.L1 * std::sin(x[0]);
  J(1, 0) = J(1, 1) + params_.L1 * std::cos(x[0]);
  for (int i = 0; i < params_.n_modes; ++i) {
    J(0, 2 + i) = -s;
    J(1, 2 + i) = c;
  }
}

Eigen::Vector2d FlexibleArm::tip_position(const Eigen::Ref<const Eigen::VectorXd>& x) const {
  require_size(x, "x", nx());
  Eigen::Vector2d p;
  tip_position_into(x, p);
  return p;
}

Eigen::MatrixXd FlexibleArm::tip_jacobian(const Eigen::Ref<const Eigen::VectorXd>& x) const {
  require_size(x, "x", nx());
  Eigen::MatrixXd J(2, nx());
  tip_jacobian_into(x, J);
  return J;
}

double FlexibleArm::energy(const Eigen::Ref<const Eigen::VectorXd>& x) const {
  require_size(x, "x", nx());
  const auto q = x.head(nq());
  const auto qd = x.segment(nq(), nq());
  const Eigen::MatrixXd M = mass_matrix(q);
  const double mechanical = 0.5 * qd.dot(M * qd) + 0.5 * q.dot(stiffness_ * q);
  if (!has_gravity_) return mechanical;
  return mechanical + with_positions(params_.n_modes, [&](auto positions) {
           using Kernel = ArmKernel<decltype(positions)::value>;
           const Kernel kernel(*this);
           return kernel.gravity_potential(kernel.gravity_terms(q));
         });
}

}  // namespace lbmpc
