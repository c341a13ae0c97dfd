#include "lbmpc/arm.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>
#include <unsupported/Eigen/AutoDiff>

#include "lbmpc/rk4.hpp"

namespace lbmpc {

namespace {

constexpr int kMaxQ = FlexibleArm::kMaxPositions;
constexpr int kMaxX = FlexibleArm::kMaxStates;

using Derivatives = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxX, 1>;
using Dual = Eigen::AutoDiffScalar<Derivatives>;  // forward mode, derivatives with respect to x = [q, qd]

// A constant with the derivative size of `like`: forward-mode operands must agree in size.
inline double constant_like(double value, double /*like*/) { return value; }
inline Dual constant_like(double value, const Dual& like) {
  return Dual(value, Derivatives::Zero(like.derivatives().size()));
}

// M(q) from the kinetic energy (docs/model.md). Only theta2 and the modal coordinates enter.
template <class Scalar, class Positions, class Mass>
void assemble_mass_matrix(const ArmParams& p, const BeamModalIntegrals& beam, const Positions& q, Mass& M) {
  using std::cos;
  using std::sin;
  const int m = p.n_modes;
  const Scalar c = cos(q[1]), s = sin(q[1]);
  Scalar a_d = constant_like(0.0, q[0]);
  Scalar d_Mphi_d = a_d;
  for (int i = 0; i < m; ++i) {
    a_d += beam.mass_shape[i] * q[2 + i];
    for (int j = 0; j < m; ++j) d_Mphi_d += beam.modal_mass(i, j) * q[2 + i] * q[2 + j];
  }
  const double link1_rotation = p.J_L1 + (p.M_j + beam.mass) * p.L1 * p.L1;
  const Scalar link1_link2 = p.L1 * (beam.first_moment * c - s * a_d);
  const Scalar link2_rotation = p.I_h + p.I_j + beam.second_moment + d_Mphi_d;
  M(0, 0) = link1_rotation + 2.0 * link1_link2 + link2_rotation;
  M(0, 1) = link1_link2 + link2_rotation;
  M(1, 0) = M(0, 1);
  M(1, 1) = link2_rotation;
  for (int i = 0; i < m; ++i) {
    M(0, 2 + i) = p.L1 * beam.mass_shape[i] * c + beam.moment_shape[i];
    M(2 + i, 0) = M(0, 2 + i);
    M(1, 2 + i) = constant_like(beam.moment_shape[i], q[0]);
    M(2 + i, 1) = M(1, 2 + i);
    for (int j = 0; j < m; ++j) M(2 + i, 2 + j) = constant_like(beam.modal_mass(i, j), q[0]);
  }
}

// h = Mdot qd - 1/2 d/dq (qd' M qd), written out with dM/dtheta2 and dM/ddelta_j (docs/model.md).
template <class Scalar, class Positions, class Velocities, class Bias>
void assemble_bias(const ArmParams& p, const BeamModalIntegrals& beam, const Positions& q, const Velocities& qd,
                   Bias& h) {
  using std::cos;
  using std::sin;
  const int m = p.n_modes;
  const Scalar c = cos(q[1]), s = sin(q[1]);
  const Scalar w1 = qd[0];
  const Scalar w2 = qd[1];
  const Scalar w_link2 = w1 + w2;  // absolute angular velocity of link 2
  Scalar a_d = constant_like(0.0, q[0]);
  Scalar a_dd = a_d;
  Scalar P_dd = a_d;
  for (int i = 0; i < m; ++i) {
    a_d += beam.mass_shape[i] * q[2 + i];
    a_dd += beam.mass_shape[i] * qd[2 + i];
  }
  const Scalar dcoupling_dtheta2 = -p.L1 * (beam.first_moment * s + c * a_d);  // d M(0,1) / d theta2
  const Scalar E = -p.L1 * s * a_dd;
  for (int j = 0; j < m; ++j) {
    Scalar P_j = constant_like(0.0, q[0]);  // (Mphi d)_j
    for (int k = 0; k < m; ++k) P_j += beam.modal_mass(j, k) * q[2 + k];
    P_dd += P_j * qd[2 + j];
    h[2 + j] = p.L1 * beam.mass_shape[j] * s * w1 * w1 - P_j * w_link2 * w_link2;
  }
  const Scalar F = 2.0 * P_dd;
  h[0] = dcoupling_dtheta2 * w2 * (2.0 * w1 + w2) + (2.0 * E + F) * w_link2;
  h[1] = -dcoupling_dtheta2 * w1 * w1 + F * w_link2;
}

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

}  // namespace

struct ArmWorkspace::Buffers {
  using PositionVector = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxQ, 1>;
  using PositionMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxQ, kMaxQ>;
  using RowsByState = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxQ, kMaxX>;

  Rk4Scratch<kMaxX, 2> rk4;
  PositionMatrix mass;
  Eigen::LLT<PositionMatrix> mass_factor;
  PositionVector bias, force, acceleration;
  Eigen::Matrix<Dual, Eigen::Dynamic, 1, 0, kMaxQ, 1> q_dual, qd_dual, bias_dual;
  Eigen::Matrix<Dual, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxQ, kMaxQ> mass_dual;
  RowsByState acceleration_x;   // d qdd / d x
  PositionMatrix input_gain;    // M^-1 (first two columns used: d qdd / d u)

  explicit Buffers(const FlexibleArm& arm) : mass_factor(arm.nq()) {
    const int nq = arm.nq();
    rk4.resize(arm.nx(), arm.nu());
    mass.setZero(nq, nq);
    bias.setZero(nq);
    force.setZero(nq);
    acceleration.setZero(nq);
    q_dual.resize(nq);
    qd_dual.resize(nq);
    bias_dual.resize(nq);
    mass_dual.resize(nq, nq);
    for (int i = 0; i < nq; ++i) {
      q_dual[i] = Dual(0.0, arm.nx(), i);
      qd_dual[i] = Dual(0.0, arm.nx(), nq + i);
    }
    acceleration_x.setZero(nq, arm.nx());
    input_gain.setZero(nq, nq);
  }
};

ArmWorkspace::ArmWorkspace(const FlexibleArm& arm) : buffers_(new Buffers(arm)) {}
ArmWorkspace::~ArmWorkspace() { delete buffers_; }
void ArmWorkspace::add_memory_to(CacheWarmer& warmer) const { warmer.add(buffers_, sizeof(Buffers)); }
ArmWorkspace::ArmWorkspace(ArmWorkspace&& other) noexcept : buffers_(other.buffers_) { other.buffers_ = nullptr; }
ArmWorkspace& ArmWorkspace::operator=(ArmWorkspace&& other) noexcept {
  if (this != &other) {
    delete buffers_;
    buffers_ = other.buffers_;
    other.buffers_ = nullptr;
  }
  return *this;
}

FlexibleArm::FlexibleArm(const ArmParams& params) : params_(params) {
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
  Eigen::MatrixXd M(nq(), nq());
  assemble_mass_matrix<double>(params_, beam_, q, M);
  return M;
}

Eigen::VectorXd FlexibleArm::bias(const Eigen::Ref<const Eigen::VectorXd>& q,
                                  const Eigen::Ref<const Eigen::VectorXd>& qd) const {
  require_size(q, "q", nq());
  require_size(qd, "qd", nq());
  Eigen::VectorXd h(nq());
  assemble_bias<double>(params_, beam_, q, qd, h);
  return h;
}

Eigen::VectorXd FlexibleArm::natural_frequencies() const { return natural_frequencies_; }

void FlexibleArm::evaluate_dynamics(const Eigen::Ref<const Eigen::VectorXd>& x,
                                    const Eigen::Ref<const Eigen::VectorXd>& u, Eigen::Ref<Eigen::VectorXd> xdot,
                                    ArmWorkspace::Buffers& b) const {
  const int n = nq();
  const auto q = x.head(n);
  const auto qd = x.tail(n);
  assemble_mass_matrix<double>(params_, beam_, q, b.mass);
  assemble_bias<double>(params_, beam_, q, qd, b.bias);
  b.force = -b.bias;
  b.force.head<2>() += u;
  b.force.noalias() -= stiffness_ * q;
  b.force.noalias() -= damping_ * qd;
  b.mass_factor.compute(b.mass);
  b.acceleration = b.mass_factor.solve(b.force);
  xdot.head(n) = qd;
  xdot.tail(n) = b.acceleration;
}

// With qdd solving M qdd = r(x, u), d qdd / dx = M^-1 d(r - M qdd)/dx at fixed qdd: one forward-mode sweep.
void FlexibleArm::evaluate_dynamics_linearized(const Eigen::Ref<const Eigen::VectorXd>& x,
                                               const Eigen::Ref<const Eigen::VectorXd>& u,
                                               Eigen::Ref<Eigen::VectorXd> xdot, Eigen::Ref<Eigen::MatrixXd> f_x,
                                               Eigen::Ref<Eigen::MatrixXd> f_u, ArmWorkspace::Buffers& b) const {
  const int n = nq();
  evaluate_dynamics(x, u, xdot, b);
  for (int i = 0; i < n; ++i) {
    b.q_dual[i].value() = x[i];
    b.qd_dual[i].value() = x[n + i];
  }
  assemble_mass_matrix<Dual>(params_, beam_, b.q_dual, b.mass_dual);
  assemble_bias<Dual>(params_, beam_, b.q_dual, b.qd_dual, b.bias_dual);
  for (int i = 0; i < n; ++i) {
    Dual inertial_force = b.bias_dual[i];
    for (int j = 0; j < n; ++j) inertial_force += b.mass_dual(i, j) * b.acceleration[j];
    b.acceleration_x.row(i) = -inertial_force.derivatives().transpose();
  }
  b.acceleration_x.leftCols(n) -= stiffness_;
  b.acceleration_x.rightCols(n) -= damping_;
  b.mass_factor.solveInPlace(b.acceleration_x);
  b.input_gain.setIdentity(n, n);
  b.mass_factor.solveInPlace(b.input_gain);

  f_x.setZero();
  f_x.topRightCorner(n, n).setIdentity();
  f_x.bottomRows(n) = b.acceleration_x;
  f_u.setZero();
  f_u.bottomRows(n) = b.input_gain.leftCols(2);
}

Eigen::VectorXd FlexibleArm::dynamics(const Eigen::Ref<const Eigen::VectorXd>& x,
                                      const Eigen::Ref<const Eigen::VectorXd>& u) const {
  require_size(x, "x", nx());
  require_size(u, "u", nu());
  ArmWorkspace ws(*this);
  Eigen::VectorXd xdot(nx());
  evaluate_dynamics(x, u, xdot, ws.buffers());
  return xdot;
}

void FlexibleArm::step_into(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& u,
                            double dt, int substeps, Eigen::Ref<Eigen::VectorXd> x_next, ArmWorkspace& ws) const {
  ArmWorkspace::Buffers& b = ws.buffers();
  const auto rhs = [this, &b](const auto& state, const auto& input, auto& state_rate) {
    evaluate_dynamics(state, input, state_rate, b);
  };
  rk4_integrate(rhs, x, u, dt, substeps, x_next, b.rk4);
}

void FlexibleArm::linearize_into(const Eigen::Ref<const Eigen::VectorXd>& x,
                                 const Eigen::Ref<const Eigen::VectorXd>& u, double dt, int substeps,
                                 Eigen::Ref<Eigen::VectorXd> x_next, Eigen::Ref<Eigen::MatrixXd> A,
                                 Eigen::Ref<Eigen::MatrixXd> B, ArmWorkspace& ws) const {
  ArmWorkspace::Buffers& b = ws.buffers();
  const auto rhs_linearized = [this, &b](const auto& state, const auto& input, auto& state_rate, auto& rate_x,
                                         auto& rate_u) {
    evaluate_dynamics_linearized(state, input, state_rate, rate_x, rate_u, b);
  };
  rk4_integrate_linearized(rhs_linearized, x, u, dt, substeps, x_next, A, B, b.rk4);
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
  const auto qd = x.tail(nq());
  const Eigen::MatrixXd M = mass_matrix(q);
  return 0.5 * qd.dot(M * qd) + 0.5 * q.dot(stiffness_ * q);
}

}  // namespace lbmpc
