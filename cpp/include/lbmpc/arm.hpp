#pragma once
#include "lbmpc/eigen_abi.hpp"
#include <Eigen/Core>

#include "lbmpc/arm_params.hpp"
#include "lbmpc/cantilever_modes.hpp"

namespace lbmpc {

class FlexibleArm;
template <int NQ>
class ArmKernel;

/// The mutable half of the allocation-free FlexibleArm calls. Their arithmetic uses fixed-size temporaries on the
/// stack (sizes dispatched on n_modes), so it holds nothing today; kept so that callers own a workspace per thread
/// as with any model (Pinocchio style) and a future model may keep scratch memory here.
class ArmWorkspace {
 public:
  explicit ArmWorkspace(const FlexibleArm& /*arm*/) {}
};

/// Planar rigid-flexible two-link arm: q = [theta1, theta2, delta_1..delta_m] (rad, rad, m of modal tip
/// deflection), u = the two joint torque commands [N m].
/// M(q) qdd + h(q,qd) + K q + D qd = B (tau - tau_f(qd_joints)) - dV_g/dq, with the joint friction tau_f and the
/// gravity potential V_g of ArmParams (both zero by default). Constant model: all modal integrals are computed in
/// the constructor.
///
/// Without actuator fields (the default) x = [q, qdot] (nx = 2 nq) and the joint torque is tau = u. With the
/// ArmParams actuator fields the arm carries its actuators' states, x = [q, qdot, tau_lag (2, with a lag), queue
/// (2 d, with an input delay of d samples, oldest first)], nx = 2 nq + n_actuator_states(), and one step() is one
/// sample: the applied command is a = queue[0] (u without delay), the queue becomes [queue[1:], u]; the torque lag
/// tau' = (a - tau) / T_j is integrated exactly over each RK4 substep of length h and the substep's mean torque
/// a + (tau - a) e^(-i h / T) (T / h) (1 - e^(-h / T)) (substep i) is held over it (a itself for T_j = 0); the
/// sample ends at tau_lag' = a + (tau_lag - a) e^(-dt / T) (a for T_j = 0). dynamics() is not defined then.
class FlexibleArm {
 public:
  static constexpr int kMaxModes = 4;                ///< largest supported n_modes
  static constexpr int kMaxPositions = 2 + kMaxModes;  ///< largest nq
  static constexpr int kMaxPhysicalStates = 2 * kMaxPositions;  ///< largest physical_nx
  static constexpr int kMaxActuatorStates = 2 + 2 * ArmParams::kMaxInputDelay;  ///< largest n_actuator_states
  static constexpr int kMaxStates = kMaxPhysicalStates + kMaxActuatorStates;  ///< largest nx
  using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

  explicit FlexibleArm(const ArmParams& params);  ///< validates params (std::invalid_argument)

  const ArmParams& params() const { return params_; }
  int nq() const { return 2 + params_.n_modes; }
  int physical_nx() const { return 2 * nq(); }  ///< length of [q, qdot]
  int n_actuator_states() const { return n_actuator_states_; }  ///< lag torques and queued commands
  int nx() const { return physical_nx() + n_actuator_states_; }
  int nu() const { return 2; }

  /// M(q), nq x nq, symmetric positive definite.
  Eigen::MatrixXd mass_matrix(const Eigen::Ref<const Eigen::VectorXd>& q) const;
  /// h(q, qd) = Mdot qd - 1/2 d/dq (qd' M qd): Coriolis and centrifugal terms only, nq.
  Eigen::VectorXd bias(const Eigen::Ref<const Eigen::VectorXd>& q, const Eigen::Ref<const Eigen::VectorXd>& qd) const;
  /// K, nq x nq: EI int phi_i'' phi_j'' [N/m] on the modal block, zero on the joints.
  const Eigen::MatrixXd& stiffness_matrix() const { return stiffness_; }
  /// D, nq x nq: modal damping 2 zeta omega_i on the modal block, zero on the joints.
  const Eigen::MatrixXd& damping_matrix() const { return damping_; }
  /// Locked-joint natural frequencies of the modal subsystem [rad/s], n_modes, ascending.
  Eigen::VectorXd natural_frequencies() const;

  /// xdot = f(x, u), nx. std::logic_error for the arm with actuator states (a sampled model: use step()).
  Eigen::VectorXd dynamics(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& u) const;
  /// One RK4 step of length dt [s] (split into `substeps` equal RK4 steps), input held constant; with actuator
  /// states one sample as described above.
  Eigen::VectorXd step(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& u,
                       double dt, int substeps = 1) const;
  /// step() of every row: X (n x nx), U (n x 2) -> (n x nx). Checks sizes and finite values as step() does.
  RowMatrix step_batch(const Eigen::Ref<const RowMatrix>& X, const Eigen::Ref<const RowMatrix>& U, double dt,
                       int substeps = 1) const;
  /// Exact Jacobians of step(): A = d x_next / d x (nx x nx), B = d x_next / d u (nx x 2).
  void linearize(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& u, double dt,
                 int substeps, Eigen::MatrixXd& A, Eigen::MatrixXd& B) const;
  /// Tip of the flexible link in the base frame [m], 2.
  Eigen::Vector2d tip_position(const Eigen::Ref<const Eigen::VectorXd>& x) const;
  /// d tip_position / d x, 2 x nx (zero on the velocity and actuator columns).
  Eigen::MatrixXd tip_jacobian(const Eigen::Ref<const Eigen::VectorXd>& x) const;
  /// Of the arm alone (not its actuators): T + V = 1/2 qd' M qd + 1/2 q' K q + V_g(q) [J]; V_g = -(g . first
  /// moment of mass), zero without gravity. Not a potential for the friction, which only dissipates.
  double energy(const Eigen::Ref<const Eigen::VectorXd>& x) const;

  // ---- allocation-free versions for the control loop (no checks beyond debug asserts; sizes as above) ----
  void step_into(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& u, double dt,
                 int substeps, Eigen::Ref<Eigen::VectorXd> x_next, ArmWorkspace& ws) const;
  /// x_next = step(x, u) together with its Jacobians A (nx x nx) and B (nx x 2).
  void linearize_into(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& u, double dt,
                      int substeps, Eigen::Ref<Eigen::VectorXd> x_next, Eigen::Ref<Eigen::MatrixXd> A,
                      Eigen::Ref<Eigen::MatrixXd> B, ArmWorkspace& ws) const;
  void tip_position_into(const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::Ref<Eigen::Vector2d> p) const;
  void tip_jacobian_into(const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::Ref<Eigen::MatrixXd> J) const;
  /// step_batch without checks into X_next (n x nx), which must not alias X.
  void step_batch_into(const Eigen::Ref<const RowMatrix>& X, const Eigen::Ref<const RowMatrix>& U, double dt,
                       int substeps, Eigen::Ref<RowMatrix> X_next) const;

 private:
  template <int NQ>
  friend class ArmKernel;

  ArmParams params_;
  Eigen::MatrixXd stiffness_;
  Eigen::MatrixXd damping_;
  BeamModalIntegrals beam_;                // modal integrals of link 2 (beam plus payload)
  Eigen::VectorXd natural_frequencies_;    // locked-joint frequencies [rad/s], n_modes
  bool has_friction_ = false;              // params_.has_friction(): the friction terms are evaluated
  bool has_gravity_ = false;               // params_.has_gravity(): the gravity terms are evaluated
  int n_actuator_states_ = 0;              // params_.n_actuator_states(): step and linearize run the actuators
};

}  // namespace lbmpc
