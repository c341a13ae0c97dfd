#include <pybind11/eigen.h>
#include <pybind11/stl.h>

#include <string>

#include "lbmpc/controller.hpp"
#include "lbmpc/lstm.hpp"
#include "module.hpp"
#include "numpy_arrays.hpp"
#include "python_residual_model.hpp"

namespace lbmpc::bindings {

namespace {

/// A per-joint pair from a number (both joints) or a length-2 array.
Eigen::Vector2d joint_pair(const py::handle& value, const char* name) {
  if (py::isinstance<py::float_>(value) || py::isinstance<py::int_>(value)) {
    return Eigen::Vector2d::Constant(value.cast<double>());
  }
  return to_vector(value, name, 2);
}

template <class Class>
void def_joint_pair(Class& c, const char* name, Eigen::Vector2d MpcSettings::*field, const char* doc) {
  c.def_property(
      name, [field](const MpcSettings& s) { return Eigen::Vector2d(s.*field); },
      [field, name](MpcSettings& s, const py::object& value) { s.*field = joint_pair(value, name); }, doc);
}

MpcSettings settings_from_kwargs(const py::kwargs& kwargs) {
  MpcSettings settings;
  py::object handle = py::cast(&settings, py::return_value_policy::reference);
  const py::object type = py::type::of(handle);
  for (const auto& item : kwargs) {
    const std::string key = py::str(item.first);
    if (key.rfind("_", 0) == 0 || !py::hasattr(type, key.c_str()) ||
        !py::isinstance(type.attr(key.c_str()), py::module_::import("builtins").attr("property"))) {
      throw py::type_error("MpcSettings: unknown keyword argument '" + key + "'");
    }
    handle.attr(key.c_str()) = item.second;
  }
  settings.validate();
  return settings;
}

py::dict info_dict(const StepInfo& info) {
  py::dict d;
  d["status"] = info.fallback ? std::string("fallback: ") + info.solver_status_text : std::string("solved");
  d["solved"] = info.solved;
  d["fallback"] = info.fallback;
  d["solver_status"] = std::string(info.solver_status_text);
  d["qp_iterations"] = info.qp_iterations;
  d["riccati_iterations"] = info.riccati_iterations;
  d["terminal_lqr_converged"] = info.terminal_lqr_converged;
  d["cost"] = info.cost;
  d["time_lstm_us"] = info.time_lstm_us;
  d["time_condense_us"] = info.time_condense_us;
  d["time_qp_us"] = info.time_qp_us;
  d["time_total_us"] = info.time_total_us;
  d["planned_u"] = Eigen::MatrixXd(info.planned_u);
  d["predicted_tip"] = Eigen::MatrixXd(info.predicted_tip);
  return d;
}

}  // namespace

void bind_controller(py::module_& m) {
  auto settings = py::class_<MpcSettings>(
      m, "MpcSettings",
      "MPC settings. Keyword arguments set any field; an unknown keyword raises TypeError, a bad value ValueError. "
      "Per-joint fields take a number (both joints) or two values.");
  settings.def(py::init(&settings_from_kwargs))
      .def_readwrite("horizon", &MpcSettings::horizon, "H, samples, >= 1")
      .def_readwrite("dt", &MpcSettings::dt, "sampling time [s], > 0")
      .def_readwrite("substeps", &MpcSettings::substeps, "RK4 substeps per sample of the prediction model, >= 1")
      .def_readwrite("modal_weight", &MpcSettings::modal_weight, "weight on the modal amplitudes [1/m^2], >= 0")
      .def_readwrite("modal_rate_weight", &MpcSettings::modal_rate_weight, "weight on the modal rates, >= 0")
      .def_readwrite("terminal_lqr", &MpcSettings::terminal_lqr,
                     "terminal weight = LQR cost-to-go about the reference state (True) or the stage weight (False)")
      .def_readwrite("sqp_iterations", &MpcSettings::sqp_iterations, "linearize-condense-solve passes per step, >= 1")
      .def_readwrite("lstm_threads", &MpcSettings::lstm_threads, "threads of the residual LSTM (1 + pinned workers), 1..64")
      .def_readwrite("allow_fingerprint_mismatch", &MpcSettings::allow_fingerprint_mismatch,
                     "accept an Lstm trained for other nominal parameters")
      .def_readwrite("prefetch_working_set", &MpcSettings::prefetch_working_set,
                     "after a residual model with the paper features ran, prefetch the controller's data into L2")
      .def("validate", &MpcSettings::validate, "ValueError naming the first bad field.");
  def_joint_pair(settings, "u_max", &MpcSettings::u_max, "|u| bound per joint [N m], > 0");
  def_joint_pair(settings, "du_max", &MpcSettings::du_max, "|du| bound per joint per sample [N m], > 0");
  def_joint_pair(settings, "tip_weight", &MpcSettings::tip_weight, "Q on the tip error (x, y) [1/m^2], >= 0");
  def_joint_pair(settings, "du_weight", &MpcSettings::du_weight, "R on the increments, > 0");
  def_joint_pair(settings, "joint_angle_weight", &MpcSettings::joint_angle_weight, "weight on theta - theta_ref, >= 0");
  def_joint_pair(settings, "joint_rate_weight", &MpcSettings::joint_rate_weight, "weight on rate errors, >= 0");
  def_joint_pair(settings, "terminal_input_weight", &MpcSettings::terminal_input_weight,
                 "input weight of the terminal LQR, > 0");
  settings
      .def_property(
          "eps_abs", [](const MpcSettings& s) { return s.osqp.eps_abs; },
          [](MpcSettings& s, double v) { s.osqp.eps_abs = v; }, "OSQP absolute tolerance, > 0")
      .def_property(
          "eps_rel", [](const MpcSettings& s) { return s.osqp.eps_rel; },
          [](MpcSettings& s, double v) { s.osqp.eps_rel = v; }, "OSQP relative tolerance, >= 0")
      .def_property(
          "max_iter", [](const MpcSettings& s) { return s.osqp.max_iter; },
          [](MpcSettings& s, int v) { s.osqp.max_iter = v; }, "OSQP iteration limit, >= 1")
      .def_property(
          "polish", [](const MpcSettings& s) { return s.osqp.polish; },
          [](MpcSettings& s, bool v) { s.osqp.polish = v; }, "OSQP polishing (allocates; off by default)")
      .def_property(
          "warm_start", [](const MpcSettings& s) { return s.osqp.warm_start; },
          [](MpcSettings& s, bool v) { s.osqp.warm_start = v; }, "warm start OSQP from the shifted plan")
      .def_property(
          "rho", [](const MpcSettings& s) { return s.osqp.rho; }, [](MpcSettings& s, double v) { s.osqp.rho = v; },
          "OSQP initial ADMM step, > 0")
      .def_property(
          "adaptive_rho_interval", [](const MpcSettings& s) { return s.osqp.adaptive_rho_interval; },
          [](MpcSettings& s, int v) { s.osqp.adaptive_rho_interval = v; }, "OSQP rho update interval (0: fixed rho)")
      .def_property(
          "check_termination", [](const MpcSettings& s) { return s.osqp.check_termination; },
          [](MpcSettings& s, int v) { s.osqp.check_termination = v; }, "OSQP residual check interval, >= 1");

  py::class_<Controller>(m, "Controller",
                         "Learning-based MPC of the flexible arm (nominal MPC when residual is None): condensed du-QP, "
                         "real-time iteration, one persistent OSQP workspace.")
      .def(py::init([](const FlexibleArm& nominal, const MpcSettings& settings, const py::object& residual) {
             if (residual.is_none()) return std::make_unique<Controller>(nominal, settings);
             if (py::isinstance<Lstm>(residual)) {  // the LSTM's threads come from settings.lstm_threads
               return std::make_unique<Controller>(nominal, settings, residual.cast<const Lstm&>());
             }
             return std::make_unique<Controller>(nominal, settings,
                                                 residual_model_from_python(residual, nominal.nu(), "Controller: residual"));
           }),
           py::kw_only(), py::arg("nominal"), py::arg("settings") = MpcSettings{}, py::arg("residual") = py::none(),
           "residual: None (nominal MPC), an lbmpc.Lstm, or a Python object with feature_set, window, nx, dt, "
           "nominal_fingerprint and predict(window (p, n_in)) -> (nx,) (and optionally row_jacobian(window) -> "
           "(d_x, d_u)); a Python model takes the GIL at every prediction (experiments and tests, not real time).")
      .def_property_readonly(
          "settings", [](const Controller& c) { return MpcSettings(c.settings()); }, "a copy of the settings")
      .def_property_readonly(
          "nominal", [](const Controller& c) { return FlexibleArm(c.nominal()); }, "a copy of the nominal model")
      .def(
          "reset",
          [](Controller& c, const py::object& x0, const py::object& u_prev) {
            c.reset(to_vector(x0, "x0", c.nominal().nx()), to_vector(u_prev, "u_prev", 2));
          },
          py::arg("x0"), py::arg("u_prev"), "Start a run at state x0 (nx,) with previous input u_prev (2,).")
      .def(
          "step",
          [](Controller& c, const py::object& x, const py::object& ref, const py::object& state_ref,
             const py::object& input_ref) {
            const int horizon = c.settings().horizon, nx = c.nominal().nx();
            const Eigen::VectorXd xv = to_vector(x, "x", nx);
            const Eigen::MatrixXd refm = to_matrix(ref, "ref", horizon, 2);
            if (state_ref.is_none() != input_ref.is_none()) {
              throw py::value_error("Controller.step: give state_ref and input_ref together (both or neither), got " +
                                    std::string(state_ref.is_none() ? "only input_ref" : "only state_ref"));
            }
            Eigen::Vector2d u;
            if (state_ref.is_none()) {
              py::gil_scoped_release release;
              u = c.step(xv, refm);
            } else {
              const Eigen::MatrixXd states = to_matrix(state_ref, "state_ref", horizon, nx);
              const Eigen::MatrixXd inputs = to_matrix(input_ref, "input_ref", horizon, 2);
              py::gil_scoped_release release;
              u = c.step(xv, refm, states, inputs);
            }
            return u;
          },
          py::arg("x"), py::arg("ref"), py::arg("state_ref") = py::none(), py::arg("input_ref") = py::none(),
          "Input (2,) [N m] for the measured state x (nx,); ref (H, 2): tip targets of samples k+1 .. k+H [m]; "
          "optionally a consistent reference: state_ref (H, nx), states of samples k+1 .. k+H, and input_ref (H, 2), "
          "inputs u_k .. u_{k+H-1} [N m] (see lbmpc.feasible_reference.feasible_reference).")
      .def_property_readonly(
          "info", [](const Controller& c) { return info_dict(c.info()); },
          "dict: status, solved, fallback, solver_status, qp_iterations, riccati_iterations, cost, time_*_us "
          "(lstm, condense, qp, total), planned_u (H, 2), predicted_tip (H, 2)")
      .def(
          "last_qp",
          [](const Controller& c) {
            const QpSnapshot s = c.last_qp();
            return py::make_tuple(s.P, s.q, s.A, s.l, s.u, s.solution);
          },
          "(P, q, A, l, u, solution) of the last QP: min 1/2 x'Px + q'x s.t. l <= A x <= u (dense numpy arrays).");
}

}  // namespace lbmpc::bindings
