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

/// "solved", "fallback: <QP status>" (the shifted plan), "brake: <QP status>" (the plan had run out), or
/// "not solved: <QP status>" (a later SQP iteration failed; the sample's first solution was applied).
std::string status_text(const StepInfo& info) {
  if (info.braking) return std::string("brake: ") + info.solver_status_text;
  if (info.fallback) return std::string("fallback: ") + info.solver_status_text;
  if (!info.solved) return std::string("not solved: ") + info.solver_status_text;
  return "solved";
}

/// The reference arguments of prepare and step, converted and checked (state_ref and input_ref together or neither).
struct References {
  Eigen::MatrixXd tips, states, inputs;
  bool has_state_ref = false;
};

References references(const Controller& c, const std::string& caller, const py::object& ref,
                      const py::object& state_ref, const py::object& input_ref) {
  const int horizon = c.settings().horizon, nx = c.nominal().nx();
  if (state_ref.is_none() != input_ref.is_none()) {
    throw py::value_error(caller + ": give state_ref and input_ref together (both or neither), got " +
                          std::string(state_ref.is_none() ? "only input_ref" : "only state_ref"));
  }
  References refs;
  refs.tips = to_matrix(ref, "ref", horizon, 2);
  refs.has_state_ref = !state_ref.is_none();
  if (refs.has_state_ref) {
    refs.states = to_matrix(state_ref, "state_ref", horizon, nx);
    refs.inputs = to_matrix(input_ref, "input_ref", horizon, 2);
  }
  return refs;
}

py::dict info_dict(const StepInfo& info) {
  py::dict d;
  d["status"] = status_text(info);
  d["solved"] = info.solved;
  d["fallback"] = info.fallback;
  d["braking"] = info.braking;
  d["failed_samples"] = info.failed_samples;
  d["residual_rejected"] = info.residual_rejected;
  d["solver_status"] = std::string(info.solver_status_text);
  d["qp_iterations"] = info.qp_iterations;
  d["riccati_iterations"] = info.riccati_iterations;
  d["terminal_lqr_converged"] = info.terminal_lqr_converged;
  d["cost"] = info.cost;
  d["time_prepare_us"] = info.time_prepare_us;
  d["time_feedback_us"] = info.time_feedback_us;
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
      .def_readwrite("sqp_iterations", &MpcSettings::sqp_iterations,
                     "QP solves per sample, >= 1 (1: real-time iteration; more: Gauss-Newton iterations at the "
                     "measured state inside feedback)")
      .def_readwrite("lstm_threads", &MpcSettings::lstm_threads, "threads of the residual LSTM (1 + pinned workers), 1..64")
      .def_readwrite("allow_fingerprint_mismatch", &MpcSettings::allow_fingerprint_mismatch,
                     "accept an Lstm trained for other nominal parameters")
      .def_readwrite("residual_jacobians", &MpcSettings::residual_jacobians,
                     "add the residual model's row Jacobians (when it has row_jacobian) to the prediction's A_l, B_l")
      .def("validate", &MpcSettings::validate, "ValueError naming the first bad field.");
  def_joint_pair(settings, "u_max", &MpcSettings::u_max, "|u| bound per joint [N m], > 0");
  def_joint_pair(settings, "du_max", &MpcSettings::du_max, "|du| bound per joint per sample [N m], > 0");
  def_joint_pair(settings, "tip_weight", &MpcSettings::tip_weight, "Q on the tip error (x, y) [1/m^2], >= 0");
  def_joint_pair(settings, "du_weight", &MpcSettings::du_weight, "R on the increments, > 0");
  def_joint_pair(settings, "joint_angle_weight", &MpcSettings::joint_angle_weight, "weight on theta - theta_ref, >= 0");
  def_joint_pair(settings, "joint_rate_weight", &MpcSettings::joint_rate_weight, "weight on rate errors, >= 0");
  def_joint_pair(settings, "terminal_input_weight", &MpcSettings::terminal_input_weight,
                 "input weight of the terminal LQR, > 0");
  def_joint_pair(settings, "brake_damping", &MpcSettings::brake_damping,
                 "D of the brake u = -D thetadot [N m s/rad], >= 0, applied once the shifted plan has run out");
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
          [](MpcSettings& s, int v) { s.osqp.check_termination = v; }, "OSQP residual check interval, >= 1")
      .def_property(
          "scaling", [](const MpcSettings& s) { return s.osqp.scaling; },
          [](MpcSettings& s, int v) { s.osqp.scaling = v; }, "OSQP Ruiz equilibration passes, >= 0")
      .def_property(
          "qp_solver", [](const MpcSettings& s) { return std::string(qp_solver_name(s.qp_solver)); },
          [](MpcSettings& s, const std::string& v) { s.qp_solver = parse_qp_solver(v, "MpcSettings.qp_solver"); },
          "the condensed QP's solver: \"active_set\" (Goldfarb-Idnani, exact to rounding, the default; max_iter "
          "limits its active-set changes) or \"osqp\" (ADMM to eps_abs / eps_rel)");

  py::class_<Controller>(m, "Controller",
                         "Learning-based MPC of the flexible arm (nominal MPC when residual is None): condensed du-QP, "
                         "real-time iteration, one persistent QP solver (settings.qp_solver).")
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
          "prepare",
          [](Controller& c, const py::object& ref, const py::object& state_ref, const py::object& input_ref) {
            const References refs = references(c, "Controller.prepare", ref, state_ref, input_ref);
            py::gil_scoped_release release;
            if (refs.has_state_ref) {
              c.prepare(refs.tips, refs.states, refs.inputs);
            } else {
              c.prepare(refs.tips);
            }
          },
          py::arg("ref"), py::arg("state_ref") = py::none(), py::arg("input_ref") = py::none(),
          "Preparation of the coming sample k before its state is measured (the real-time iteration's first phase): "
          "linearizes along the previous plan about the predicted state x^_k = f_nom(x_{k-1}, u_{k-1}) + r^_k (r^_k: "
          "the residual model's prediction of dx_k; after reset: x0), condenses and factorizes the QP. Same reference "
          "arguments as step. Then feedback(x) with the measured x_k.")
      .def(
          "feedback",
          [](Controller& c, const py::object& x) {
            const Eigen::VectorXd xv = to_vector(x, "x", c.nominal().nx());
            Eigen::Vector2d u;
            {
              py::gil_scoped_release release;
              u = c.feedback(xv);
            }
            return u;
          },
          py::arg("x"),
          "Input (2,) [N m] for the measured state x (nx,) of the prepared sample: the prepared QP corrected to first "
          "order for x - x^_k (its gradient through the state sensitivities), solved, projected onto the exact bounds. "
          "RuntimeError if nothing is prepared; ValueError for a bad x (the preparation is kept).")
      .def_property_readonly("prepared", &Controller::prepared, "whether prepare() ran since the last feedback or reset")
      .def("set_qp_iteration_limit", &Controller::set_qp_iteration_limit, py::arg("max_iter"),
           "The QP's ADMM iteration limit (settings.max_iter at construction) from the next solve on, >= 1.")
      .def(
          "step",
          [](Controller& c, const py::object& x, const py::object& ref, const py::object& state_ref,
             const py::object& input_ref) {
            const Eigen::VectorXd xv = to_vector(x, "x", c.nominal().nx());
            const References refs = references(c, "Controller.step", ref, state_ref, input_ref);
            Eigen::Vector2d u;
            {
              py::gil_scoped_release release;
              u = refs.has_state_ref ? c.step(xv, refs.tips, refs.states, refs.inputs) : c.step(xv, refs.tips);
            }
            return u;
          },
          py::arg("x"), py::arg("ref"), py::arg("state_ref") = py::none(), py::arg("input_ref") = py::none(),
          "Input (2,) [N m] for the measured state x (nx,): prepare linearized at x itself, then feedback(x). ref "
          "(H, 2): tip targets of samples k+1 .. k+H [m]; optionally a consistent reference: state_ref (H, nx), states "
          "of samples k+1 .. k+H, and input_ref (H, 2), inputs u_k .. u_{k+H-1} [N m] (see "
          "lbmpc.feasible_reference.feasible_reference).")
      .def_property_readonly(
          "info", [](const Controller& c) { return info_dict(c.info()); },
          "dict of the last sample: status ('solved', 'fallback: ..' the shifted plan, 'brake: ..' the plan had run "
          "out, 'not solved: ..' a later SQP iteration failed), solved, fallback, braking, failed_samples (in a row), "
          "residual_rejected (a non-finite residual was replaced by the nominal prediction), solver_status, "
          "qp_iterations, riccati_iterations, terminal_lqr_converged, cost, time_*_us (prepare, feedback, total = "
          "prepare + feedback; lstm = the residual model only, condense, qp), planned_u (H, 2), predicted_tip (H, 2)")
      .def(
          "last_qp",
          [](const Controller& c) {
            const QpSnapshot s = c.last_qp();
            return py::make_tuple(s.P, s.q, s.A, s.l, s.u, s.solution);
          },
          "(P, q, A, l, u, solution) of the last QP: min 1/2 x'Px + q'x s.t. l <= A x <= u (dense numpy arrays).");
}

}  // namespace lbmpc::bindings
