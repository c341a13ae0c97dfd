#include <pybind11/eigen.h>
#include <pybind11/stl.h>

#include <sstream>

#include "lbmpc/arm.hpp"
#include "lbmpc/inverse_kinematics.hpp"
#include "module.hpp"
#include "numpy_arrays.hpp"

namespace lbmpc::bindings {

namespace {

std::string params_repr(const ArmParams& p) {
  std::ostringstream s;
  s.precision(17);
  s << "ArmParams(L1=" << p.L1 << ", m_L1=" << p.m_L1 << ", J_L1=" << p.J_L1 << ", I_h=" << p.I_h
    << ", rhoA=" << p.rhoA << ", EI=" << p.EI << ", M_j=" << p.M_j << ", I_j=" << p.I_j << ", L2=" << p.L2
    << ", m_L2=" << p.m_L2 << ", n_modes=" << p.n_modes << ", damping_ratio=" << p.damping_ratio << ")";
  return s.str();
}

py::tuple params_state(const ArmParams& p) {
  return py::make_tuple(p.L1, p.m_L1, p.J_L1, p.I_h, p.rhoA, p.EI, p.M_j, p.I_j, p.L2, p.m_L2, p.n_modes,
                        p.damping_ratio);
}

bool params_equal(const ArmParams& a, const ArmParams& b) {
  return a.L1 == b.L1 && a.m_L1 == b.m_L1 && a.J_L1 == b.J_L1 && a.I_h == b.I_h && a.rhoA == b.rhoA &&
         a.EI == b.EI && a.M_j == b.M_j && a.I_j == b.I_j && a.L2 == b.L2 && a.m_L2 == b.m_L2 &&
         a.n_modes == b.n_modes && a.damping_ratio == b.damping_ratio;
}

ArmParams make_params(double L1, double m_L1, double J_L1, double I_h, double rhoA, double EI, double M_j, double I_j,
                      double L2, double m_L2, int n_modes, double damping_ratio) {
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
  p.validate();
  return p;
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
           py::arg("damping_ratio") = nominal.damping_ratio, "Validated parameters (ValueError when out of range).")
      .def_readwrite("L1", &ArmParams::L1, "length of rigid link 1 [m]")
      .def_readwrite("m_L1", &ArmParams::m_L1, "mass of link 1 [kg] (enters only through J_L1)")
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
      .def("validate", &ArmParams::validate, "ValueError naming the first parameter out of range.")
      .def("perturbed", &ArmParams::perturbed, py::arg("level"), py::arg("seed"),
           "Copy with every inertial and stiffness parameter scaled by (1 +- level), signs drawn from seed.")
      .def("fingerprint", &ArmParams::fingerprint, "16 hex digits identifying these parameters.")
      .def("__repr__", &params_repr)
      .def("__eq__", [](const ArmParams& a, const ArmParams& b) { return params_equal(a, b); }, py::is_operator())
      .def("__ne__", [](const ArmParams& a, const ArmParams& b) { return !params_equal(a, b); }, py::is_operator())
      .def(py::pickle(&params_state, [](const py::tuple& t) {
        if (t.size() != 12) throw py::value_error("ArmParams pickle: expected a 12-tuple");
        return make_params(t[0].cast<double>(), t[1].cast<double>(), t[2].cast<double>(), t[3].cast<double>(),
                           t[4].cast<double>(), t[5].cast<double>(), t[6].cast<double>(), t[7].cast<double>(),
                           t[8].cast<double>(), t[9].cast<double>(), t[10].cast<int>(), t[11].cast<double>());
      }));

  py::class_<FlexibleArm>(m, "FlexibleArm",
                          "Planar rigid-flexible two-link arm: q = [theta1, theta2, delta_1..delta_m], x = [q, qd], "
                          "u = joint torques [N m].")
      .def(py::init<const ArmParams&>(), py::arg("params") = ArmParams())
      .def_property_readonly("nq", &FlexibleArm::nq)
      .def_property_readonly("nx", &FlexibleArm::nx)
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
          py::arg("x"), py::arg("u"), "xdot = f(x, u), (nx,)")
      .def(
          "step",
          [](const FlexibleArm& a, const py::object& x, const py::object& u, double dt, int substeps) {
            return a.step(to_vector(x, "x", a.nx()), to_vector(u, "u", a.nu()), dt, substeps);
          },
          py::arg("x"), py::arg("u"), py::arg("dt"), py::arg("substeps") = 1, "RK4 step of length dt [s], (nx,)")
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
          py::arg("x"), "d tip_position / dx, (2, nx)")
      .def(
          "energy", [](const FlexibleArm& a, const py::object& x) { return a.energy(to_vector(x, "x", a.nx())); },
          py::arg("x"), "T + V [J]")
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
