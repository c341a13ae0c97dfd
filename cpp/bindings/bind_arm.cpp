#include <pybind11/eigen.h>
#include <pybind11/stl.h>

#include <iterator>
#include <sstream>
#include <string>

#include "lbmpc/arm.hpp"
#include "lbmpc/inverse_kinematics.hpp"
#include "module.hpp"
#include "numpy_arrays.hpp"

namespace lbmpc::bindings {

namespace {

/// The friction, gravity and c_L1 fields in declaration order: keyword, member, documentation.
struct EffectField {
  const char* name;
  double ArmParams::*member;
  const char* doc;
};

const EffectField kEffectFields[] = {
    {"viscous_1", &ArmParams::viscous_1, "viscous friction coefficient of joint 1 [N m s/rad], >= 0"},
    {"viscous_2", &ArmParams::viscous_2, "viscous friction coefficient of joint 2 [N m s/rad], >= 0"},
    {"coulomb_1", &ArmParams::coulomb_1, "Coulomb friction torque of joint 1 [N m], >= 0"},
    {"coulomb_2", &ArmParams::coulomb_2, "Coulomb friction torque of joint 2 [N m], >= 0"},
    {"stribeck_1", &ArmParams::stribeck_1,
     "breakaway friction of joint 1 in excess of Coulomb at zero speed [N m], >= 0"},
    {"stribeck_2", &ArmParams::stribeck_2,
     "breakaway friction of joint 2 in excess of Coulomb at zero speed [N m], >= 0"},
    {"stribeck_velocity", &ArmParams::stribeck_velocity, "Stribeck velocity v_s [rad/s], > 0"},
    {"friction_smoothing", &ArmParams::friction_smoothing, "width eps of the smooth sign tanh(w / eps) [rad/s], > 0"},
    {"gravity_x", &ArmParams::gravity_x, "in-plane gravity along the base x axis (link 1 at theta1 = 0) [m/s^2]"},
    {"gravity_y", &ArmParams::gravity_y, "in-plane gravity along the base y axis [m/s^2]"},
    {"c_L1", &ArmParams::c_L1, "distance of link 1's centre of mass from joint 1 [m], >= 0 (gravity only)"},
};
/// The actuator fields after them: actuator_lag_1, actuator_lag_2 and input_delay.
constexpr std::size_t kBaseStateSize = 12;
constexpr std::size_t kEffectStateSize = kBaseStateSize + std::size(kEffectFields);
constexpr std::size_t kStateSize = kEffectStateSize + 3;

bool effects_at_defaults(const ArmParams& p) {
  const ArmParams defaults;
  for (const EffectField& field : kEffectFields)
    if (p.*field.member != defaults.*field.member) return false;
  return true;
}

bool actuators_at_defaults(const ArmParams& p) {
  const ArmParams defaults;
  return p.actuator_lag_1 == defaults.actuator_lag_1 && p.actuator_lag_2 == defaults.actuator_lag_2 &&
         p.input_delay == defaults.input_delay;
}

/// The keyword form; the friction, gravity and c_L1 fields, and the actuator fields, only when one of the group
/// differs from its default.
std::string params_repr(const ArmParams& p) {
  std::ostringstream s;
  s.precision(17);
  s << "ArmParams(L1=" << p.L1 << ", m_L1=" << p.m_L1 << ", J_L1=" << p.J_L1 << ", I_h=" << p.I_h
    << ", rhoA=" << p.rhoA << ", EI=" << p.EI << ", M_j=" << p.M_j << ", I_j=" << p.I_j << ", L2=" << p.L2
    << ", m_L2=" << p.m_L2 << ", n_modes=" << p.n_modes << ", damping_ratio=" << p.damping_ratio;
  if (!effects_at_defaults(p))
    for (const EffectField& field : kEffectFields) s << ", " << field.name << "=" << p.*field.member;
  if (!actuators_at_defaults(p)) {
    s << ", actuator_lag_1=" << p.actuator_lag_1 << ", actuator_lag_2=" << p.actuator_lag_2
      << ", input_delay=" << p.input_delay;
  }
  s << ")";
  return s.str();
}

/// The 12 base values in constructor order, then the effect fields, then the actuator fields.
py::tuple params_state(const ArmParams& p) {
  py::tuple t(kStateSize);
  const py::tuple base = py::make_tuple(p.L1, p.m_L1, p.J_L1, p.I_h, p.rhoA, p.EI, p.M_j, p.I_j, p.L2, p.m_L2,
                                        p.n_modes, p.damping_ratio);
  for (std::size_t k = 0; k < kBaseStateSize; ++k) t[k] = base[k];
  for (std::size_t k = 0; k < std::size(kEffectFields); ++k) t[kBaseStateSize + k] = p.*kEffectFields[k].member;
  t[kEffectStateSize] = p.actuator_lag_1;
  t[kEffectStateSize + 1] = p.actuator_lag_2;
  t[kEffectStateSize + 2] = p.input_delay;
  return t;
}

/// From params_state(), or from the 12- or 23-value state of parameters pickled before the effect or the actuator
/// fields existed.
ArmParams params_from_state(const py::tuple& t) {
  if (t.size() != kBaseStateSize && t.size() != kEffectStateSize && t.size() != kStateSize) {
    throw py::value_error("ArmParams pickle: expected a tuple of " + std::to_string(kStateSize) + " (or " +
                          std::to_string(kEffectStateSize) + " or " + std::to_string(kBaseStateSize) +
                          ") values, got " + std::to_string(t.size()));
  }
  ArmParams p;
  double* const base[] = {&p.L1, &p.m_L1, &p.J_L1, &p.I_h, &p.rhoA, &p.EI, &p.M_j, &p.I_j, &p.L2, &p.m_L2};
  for (std::size_t k = 0; k < std::size(base); ++k) *base[k] = t[k].cast<double>();
  p.n_modes = t[10].cast<int>();
  p.damping_ratio = t[11].cast<double>();
  if (t.size() >= kEffectStateSize)
    for (std::size_t k = 0; k < std::size(kEffectFields); ++k)
      p.*kEffectFields[k].member = t[kBaseStateSize + k].cast<double>();
  if (t.size() == kStateSize) {
    p.actuator_lag_1 = t[kEffectStateSize].cast<double>();
    p.actuator_lag_2 = t[kEffectStateSize + 1].cast<double>();
    p.input_delay = t[kEffectStateSize + 2].cast<int>();
  }
  p.validate();
  return p;
}

bool params_equal(const ArmParams& a, const ArmParams& b) {
  bool equal = a.L1 == b.L1 && a.m_L1 == b.m_L1 && a.J_L1 == b.J_L1 && a.I_h == b.I_h && a.rhoA == b.rhoA &&
               a.EI == b.EI && a.M_j == b.M_j && a.I_j == b.I_j && a.L2 == b.L2 && a.m_L2 == b.m_L2 &&
               a.n_modes == b.n_modes && a.damping_ratio == b.damping_ratio;
  for (const EffectField& field : kEffectFields) equal = equal && a.*field.member == b.*field.member;
  return equal && a.actuator_lag_1 == b.actuator_lag_1 && a.actuator_lag_2 == b.actuator_lag_2 &&
         a.input_delay == b.input_delay;
}

ArmParams make_params(double L1, double m_L1, double J_L1, double I_h, double rhoA, double EI, double M_j, double I_j,
                      double L2, double m_L2, int n_modes, double damping_ratio, double viscous_1, double viscous_2,
                      double coulomb_1, double coulomb_2, double stribeck_1, double stribeck_2,
                      double stribeck_velocity, double friction_smoothing, double gravity_x, double gravity_y,
                      double c_L1, double actuator_lag_1, double actuator_lag_2, int input_delay) {
  ArmParams p;
  p.L1 = L1;
  p.m_L1 = m_L1;
  p.J_L1 = J_L1;
  p.I_h = I_h;
  p.rhoA = rhoA;
  p.EI = EI;
  p.M_j = M_j;
  p.I_j = I_j;
  p.L2 = L2;
  p.m_L2 = m_L2;
  p.n_modes = n_modes;
  p.damping_ratio = damping_ratio;
  p.viscous_1 = viscous_1;
  p.viscous_2 = viscous_2;
  p.coulomb_1 = coulomb_1;
  p.coulomb_2 = coulomb_2;
  p.stribeck_1 = stribeck_1;
  p.stribeck_2 = stribeck_2;
  p.stribeck_velocity = stribeck_velocity;
  p.friction_smoothing = friction_smoothing;
  p.gravity_x = gravity_x;
  p.gravity_y = gravity_y;
  p.c_L1 = c_L1;
  p.actuator_lag_1 = actuator_lag_1;
  p.actuator_lag_2 = actuator_lag_2;
  p.input_delay = input_delay;
  p.validate();
  return p;
}

/// A C-contiguous (rows, cols) float64 array with finite values; rows < 0: any number of rows (also 0).
DoubleArray batch_array(const py::handle& obj, const char* name, py::ssize_t rows, py::ssize_t cols,
                        const char* rows_name) {
  DoubleArray a = to_double_array(obj, name);
  if (a.ndim() != 2 || (rows >= 0 && a.shape(0) != rows) || a.shape(1) != cols) {
    std::ostringstream s;
    s << name << ": expected shape (" << (rows >= 0 ? std::to_string(rows) + " = " + rows_name : std::string("n"))
      << ", " << cols << "), got " << shape_string(a);
    throw py::value_error(s.str());
  }
  require_finite(a.data(), a.size(), name);
  return a;
}

}  // namespace

void bind_arm(py::module_& m) {
  const ArmParams nominal;
  py::class_<ArmParams>(m, "ArmParams",
                        "Physical parameters of the rigid-flexible two-link arm (SI units); defaults are the "
                        "paper's nominal values.")
      .def(py::init(&make_params), py::kw_only(), py::arg("L1") = nominal.L1, py::arg("m_L1") = nominal.m_L1,
           py::arg("J_L1") = nominal.J_L1, py::arg("I_h") = nominal.I_h, py::arg("rhoA") = nominal.rhoA,
           py::arg("EI") = nominal.EI, py::arg("M_j") = nominal.M_j, py::arg("I_j") = nominal.I_j,
           py::arg("L2") = nominal.L2, py::arg("m_L2") = nominal.m_L2, py::arg("n_modes") = nominal.n_modes,
           py::arg("damping_ratio") = nominal.damping_ratio, py::arg("viscous_1") = nominal.viscous_1,
           py::arg("viscous_2") = nominal.viscous_2, py::arg("coulomb_1") = nominal.coulomb_1,
           py::arg("coulomb_2") = nominal.coulomb_2, py::arg("stribeck_1") = nominal.stribeck_1,
           py::arg("stribeck_2") = nominal.stribeck_2, py::arg("stribeck_velocity") = nominal.stribeck_velocity,
           py::arg("friction_smoothing") = nominal.friction_smoothing, py::arg("gravity_x") = nominal.gravity_x,
           py::arg("gravity_y") = nominal.gravity_y, py::arg("c_L1") = nominal.c_L1,
           py::arg("actuator_lag_1") = nominal.actuator_lag_1, py::arg("actuator_lag_2") = nominal.actuator_lag_2,
           py::arg("input_delay") = nominal.input_delay,
           "Validated parameters (ValueError when out of range). Joint friction of joint j at the joint rate w: "
           "viscous_j w + (coulomb_j + stribeck_j exp(-(w / stribeck_velocity)^2)) tanh(w / friction_smoothing); "
           "gravity (gravity_x, gravity_y) in the base frame; a first-order torque lag of time constant "
           "actuator_lag_j [s] per joint and an input delay of input_delay samples, which add the actuators' states "
           "to FlexibleArm's state. The defaults are without friction, gravity and actuator dynamics.")
      .def_readwrite("L1", &ArmParams::L1, "length of rigid link 1 [m]")
      .def_readwrite("m_L1", &ArmParams::m_L1, "mass of link 1 [kg] (enters the inertia only through J_L1)")
      .def_readwrite("J_L1", &ArmParams::J_L1, "inertia of link 1 about joint 1 [kg m^2]")
      .def_readwrite("I_h", &ArmParams::I_h, "hub inertia of link 2 about joint 2 [kg m^2]")
      .def_readwrite("rhoA", &ArmParams::rhoA, "mass per length of the flexible link [kg/m]")
      .def_readwrite("EI", &ArmParams::EI, "flexural rigidity of the flexible link [N m^2]")
      .def_readwrite("M_j", &ArmParams::M_j, "elbow point mass at the end of link 1 [kg]")
      .def_readwrite("I_j", &ArmParams::I_j, "rotor inertia of joint 2 [kg m^2]")
      .def_readwrite("L2", &ArmParams::L2, "length of the flexible link [m]")
      .def_readwrite("m_L2", &ArmParams::m_L2, "payload point mass at the tip [kg]")
      .def_readwrite("n_modes", &ArmParams::n_modes, "assumed modes of the flexible link, 1..4")
      .def_readwrite("damping_ratio", &ArmParams::damping_ratio, "modal damping ratio [-], >= 0")
      .def_readwrite("viscous_1", &ArmParams::viscous_1, kEffectFields[0].doc)
      .def_readwrite("viscous_2", &ArmParams::viscous_2, kEffectFields[1].doc)
      .def_readwrite("coulomb_1", &ArmParams::coulomb_1, kEffectFields[2].doc)
      .def_readwrite("coulomb_2", &ArmParams::coulomb_2, kEffectFields[3].doc)
      .def_readwrite("stribeck_1", &ArmParams::stribeck_1, kEffectFields[4].doc)
      .def_readwrite("stribeck_2", &ArmParams::stribeck_2, kEffectFields[5].doc)
      .def_readwrite("stribeck_velocity", &ArmParams::stribeck_velocity, kEffectFields[6].doc)
      .def_readwrite("friction_smoothing", &ArmParams::friction_smoothing, kEffectFields[7].doc)
      .def_readwrite("gravity_x", &ArmParams::gravity_x, kEffectFields[8].doc)
      .def_readwrite("gravity_y", &ArmParams::gravity_y, kEffectFields[9].doc)
      .def_readwrite("c_L1", &ArmParams::c_L1, kEffectFields[10].doc)
      .def_readwrite("actuator_lag_1", &ArmParams::actuator_lag_1,
                     "time constant of joint 1's first-order torque lag [s], >= 0; 0 = none")
      .def_readwrite("actuator_lag_2", &ArmParams::actuator_lag_2,
                     "time constant of joint 2's first-order torque lag [s], >= 0; 0 = none")
      .def_readwrite("input_delay", &ArmParams::input_delay, "delay of the torque command [whole samples], 0..8")
      .def("has_friction", &ArmParams::has_friction, "any joint friction coefficient nonzero")
      .def("has_gravity", &ArmParams::has_gravity, "any gravity component nonzero")
      .def("has_actuator_lag", &ArmParams::has_actuator_lag, "any actuator lag time constant nonzero")
      .def("n_actuator_states", &ArmParams::n_actuator_states,
           "the states the actuators add to FlexibleArm's: 2 lag torques (with a lag) + 2 input_delay commands")
      .def("validate", &ArmParams::validate, "ValueError naming the first parameter out of range.")
      .def("perturbed", &ArmParams::perturbed, py::arg("level"), py::arg("seed"),
           "Copy with every inertial and stiffness parameter scaled by (1 +- level), signs drawn from seed.")
      .def("fingerprint", &ArmParams::fingerprint, "16 hex digits identifying these parameters.")
      .def("__repr__", &params_repr)
      .def("__eq__", [](const ArmParams& a, const ArmParams& b) { return params_equal(a, b); }, py::is_operator())
      .def("__ne__", [](const ArmParams& a, const ArmParams& b) { return !params_equal(a, b); }, py::is_operator())
      .def(py::pickle(&params_state, &params_from_state));

  py::class_<FlexibleArm>(m, "FlexibleArm",
                          "Planar rigid-flexible two-link arm: q = [theta1, theta2, delta_1..delta_m], x = [q, qd], "
                          "u = joint torques [N m]. With ArmParams actuator fields x = [q, qd, tau_lag (2, with a "
                          "lag), queued commands (2 input_delay, oldest first)] and step() is one sample of the arm "
                          "with its actuators (docs/model.md).")
      .def(py::init<const ArmParams&>(), py::arg("params") = ArmParams())
      .def_property_readonly("nq", &FlexibleArm::nq)
      .def_property_readonly("nx", &FlexibleArm::nx, "state length: physical_nx + n_actuator_states")
      .def_property_readonly("physical_nx", &FlexibleArm::physical_nx, "length of [q, qd]: 2 nq")
      .def_property_readonly("n_actuator_states", &FlexibleArm::n_actuator_states,
                             "lag torques (2, with a lag) and queued commands (2 input_delay) at the end of x")
      .def_property_readonly("nu", &FlexibleArm::nu)
      .def_property_readonly("n_modes", [](const FlexibleArm& a) { return a.params().n_modes; })
      .def_property_readonly("params", [](const FlexibleArm& a) { return a.params(); }, "a copy of the parameters")
      .def(
          "mass_matrix",
          [](const FlexibleArm& a, const py::object& q) { return a.mass_matrix(to_vector(q, "q", a.nq())); },
          py::arg("q"), "M(q), (nq, nq)")
      .def(
          "bias",
          [](const FlexibleArm& a, const py::object& q, const py::object& qd) {
            return a.bias(to_vector(q, "q", a.nq()), to_vector(qd, "qd", a.nq()));
          },
          py::arg("q"), py::arg("qd"), "Coriolis and centrifugal terms h(q, qd), (nq,)")
      .def("stiffness_matrix", &FlexibleArm::stiffness_matrix, "K, (nq, nq)")
      .def("damping_matrix", &FlexibleArm::damping_matrix, "D, (nq, nq)")
      .def("natural_frequencies", &FlexibleArm::natural_frequencies, "locked-joint frequencies [rad/s], (n_modes,)")
      .def(
          "dynamics",
          [](const FlexibleArm& a, const py::object& x, const py::object& u) {
            return a.dynamics(to_vector(x, "x", a.nx()), to_vector(u, "u", a.nu()));
          },
          py::arg("x"), py::arg("u"),
          "xdot = f(x, u), (nx,); RuntimeError for the arm with actuator states (a sampled model: use step())")
      .def(
          "step",
          [](const FlexibleArm& a, const py::object& x, const py::object& u, double dt, int substeps) {
            return a.step(to_vector(x, "x", a.nx()), to_vector(u, "u", a.nu()), dt, substeps);
          },
          py::arg("x"), py::arg("u"), py::arg("dt"), py::arg("substeps") = 1,
          "RK4 step of length dt [s], (nx,); with actuator states one sample (the delay counts steps)")
      .def(
          "step_batch",
          [](const FlexibleArm& a, const py::object& X, const py::object& U, double dt, int substeps) {
            const DoubleArray states = batch_array(X, "X", -1, a.nx(), "");
            const DoubleArray inputs = batch_array(U, "U", states.shape(0), a.nu(), "the rows of X");
            const Eigen::Map<const FlexibleArm::RowMatrix> x(states.data(), states.shape(0), a.nx());
            const Eigen::Map<const FlexibleArm::RowMatrix> u(inputs.data(), inputs.shape(0), a.nu());
            FlexibleArm::RowMatrix next;
            {
              py::gil_scoped_release release;
              next = a.step_batch(x, u, dt, substeps);
            }
            return next;
          },
          py::arg("X"), py::arg("U"), py::arg("dt"), py::arg("substeps") = 1,
          "step() of every row: X (n, nx) states, U (n, 2) inputs -> (n, nx) next states; the GIL is released")
      .def(
          "linearize",
          [](const FlexibleArm& a, const py::object& x, const py::object& u, double dt, int substeps) {
            Eigen::MatrixXd A, B;
            a.linearize(to_vector(x, "x", a.nx()), to_vector(u, "u", a.nu()), dt, substeps, A, B);
            return py::make_tuple(A, B);
          },
          py::arg("x"), py::arg("u"), py::arg("dt"), py::arg("substeps") = 1,
          "exact Jacobians (A (nx, nx), B (nx, 2)) of step()")
      .def(
          "tip_position",
          [](const FlexibleArm& a, const py::object& x) { return a.tip_position(to_vector(x, "x", a.nx())); },
          py::arg("x"), "tip position in the base frame [m], (2,)")
      .def(
          "tip_jacobian",
          [](const FlexibleArm& a, const py::object& x) { return a.tip_jacobian(to_vector(x, "x", a.nx())); },
          py::arg("x"), "d tip_position / dx, (2, nx) (zero on the rate and actuator columns)")
      .def(
          "energy", [](const FlexibleArm& a, const py::object& x) { return a.energy(to_vector(x, "x", a.nx())); },
          py::arg("x"), "T + V [J]: kinetic, elastic and (with gravity) gravitational energy of the arm")
      .def("__repr__", [](const FlexibleArm& a) { return "FlexibleArm(" + params_repr(a.params()) + ")"; });

  m.def(
      "rigid_inverse_kinematics",
      [](double L1, double L2, const py::object& tip, const py::object& near) {
        if (!(std::isfinite(L1) && L1 > 0.0 && std::isfinite(L2) && L2 > 0.0)) {
          std::ostringstream s;
          s << "L1, L2: expected finite lengths > 0 [m], got " << L1 << ", " << L2;
          throw py::value_error(s.str());
        }
        const Eigen::Vector2d angles =
            rigid_inverse_kinematics(L1, L2, to_vector(tip, "tip", 2), to_vector(near, "near", 2));
        return angles;
      },
      py::arg("L1"), py::arg("L2"), py::arg("tip"), py::arg("near"),
      "Joint angles (theta1, theta2) [rad] of the rigid arm whose tip is at `tip` [m]: the elbow branch nearest to "
      "`near` [rad] (theta1 shifted by the multiple of 2 pi nearest to near[0]); a tip outside the annulus "
      "|L1 - L2| <= |p| <= L1 + L2 is mapped to the nearest reachable radius in the same direction.");
}

}  // namespace lbmpc::bindings
