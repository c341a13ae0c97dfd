#include <pybind11/eigen.h>
#include <pybind11/stl.h>

#include <memory>
#include <string>

#include "lbmpc/reference_motion.hpp"
#include "module.hpp"
#include "numpy_arrays.hpp"
#include "python_residual_model.hpp"

namespace lbmpc::bindings {

namespace {

/// The planner and whether its residual model calls back into Python (then solve keeps the GIL).
struct PythonPlanner {
  ReferenceMotionPlanner planner;
  bool calls_python;
};

std::unique_ptr<PythonPlanner> make_planner(const FlexibleArm& nominal, const ReferenceMotionSettings& settings,
                                            int samples, const py::object& residual) {
  if (residual.is_none()) return std::unique_ptr<PythonPlanner>(new PythonPlanner{{nominal, settings, samples}, false});
  const bool calls_python = !py::isinstance<Lstm>(residual);
  auto model = residual_model_from_python(residual, nominal.nu(), "ReferenceMotionPlanner: residual");
  return std::unique_ptr<PythonPlanner>(
      new PythonPlanner{{nominal, settings, samples, std::move(model)}, calls_python});
}

}  // namespace

void bind_reference(py::module_& m) {
  const ReferenceMotionSettings defaults;
  py::class_<ReferenceMotionSettings>(
      m, "ReferenceMotionSettings",
      "Settings of ReferenceMotionPlanner: J = tip_weight sum |tip_k - ref_k|^2 + du_weight sum |du_k|^2 + "
      "rest_weight |rates(x_N)|^2 subject to |u| <= u_max, |du| <= du_max. u_max and du_max take a number (both "
      "joints) or two values. ValueError naming a bad field.")
      .def(py::init([](double dt, int substeps, double tip_weight, double du_weight, double rest_weight,
                       const py::object& u_max, const py::object& du_max, int max_iterations, double tolerance,
                       int max_residual_updates, int initial_horizon, bool allow_fingerprint_mismatch) {
             ReferenceMotionSettings s;
             s.dt = dt;
             s.substeps = substeps;
             s.tip_weight = tip_weight;
             s.du_weight = du_weight;
             s.rest_weight = rest_weight;
             s.u_max = joint_pair(u_max, "u_max");
             s.du_max = joint_pair(du_max, "du_max");
             s.max_iterations = max_iterations;
             s.tolerance = tolerance;
             s.max_residual_updates = max_residual_updates;
             s.initial_horizon = initial_horizon;
             s.allow_fingerprint_mismatch = allow_fingerprint_mismatch;
             s.validate();
             return s;
           }),
           py::kw_only(), py::arg("dt") = defaults.dt, py::arg("substeps") = defaults.substeps,
           py::arg("tip_weight") = defaults.tip_weight, py::arg("du_weight") = defaults.du_weight,
           py::arg("rest_weight") = defaults.rest_weight, py::arg("u_max") = py::cast(defaults.u_max(0)),
           py::arg("du_max") = py::cast(defaults.du_max(0)), py::arg("max_iterations") = defaults.max_iterations,
           py::arg("tolerance") = defaults.tolerance, py::arg("max_residual_updates") = defaults.max_residual_updates,
           py::arg("initial_horizon") = defaults.initial_horizon,
           py::arg("allow_fingerprint_mismatch") = defaults.allow_fingerprint_mismatch)
      .def_readonly("dt", &ReferenceMotionSettings::dt, "sampling time [s]")
      .def_readonly("substeps", &ReferenceMotionSettings::substeps, "RK4 substeps per sample")
      .def_readonly("tip_weight", &ReferenceMotionSettings::tip_weight, "on the tip error [1/m^2]")
      .def_readonly("du_weight", &ReferenceMotionSettings::du_weight, "on the increments [1/(N m)^2]")
      .def_readonly("rest_weight", &ReferenceMotionSettings::rest_weight, "on the rates at the end")
      .def_property_readonly(
          "u_max", [](const ReferenceMotionSettings& s) { return Eigen::Vector2d(s.u_max); }, "[N m], per joint")
      .def_property_readonly(
          "du_max", [](const ReferenceMotionSettings& s) { return Eigen::Vector2d(s.du_max); },
          "[N m] per sample, per joint")
      .def_readonly("max_iterations", &ReferenceMotionSettings::max_iterations, "Gauss-Newton iterations per solve")
      .def_readonly("tolerance", &ReferenceMotionSettings::tolerance, "relative cost decrease to stop at")
      .def_readonly("max_residual_updates", &ReferenceMotionSettings::max_residual_updates,
                    "updates of the frozen residuals of a model without Jacobians")
      .def_readonly("initial_horizon", &ReferenceMotionSettings::initial_horizon,
                    "horizon of the MPC whose closed loop is the default start")
      .def_readonly("allow_fingerprint_mismatch", &ReferenceMotionSettings::allow_fingerprint_mismatch,
                    "accept a residual model trained for other nominal parameters");

  py::class_<ReferenceMotion>(m, "ReferenceMotion", "A reference motion (ReferenceMotionPlanner.solve); rows are samples.")
      .def_readonly("states", &ReferenceMotion::states, "(N+1, nx): x_0 .. x_N")
      .def_readonly("inputs", &ReferenceMotion::inputs, "(N+1, 2): u_0 .. u_{N-1}, the last repeated [N m]")
      .def_readonly("tip", &ReferenceMotion::tip, "(N+1, 2): tip of the states [m]")
      .def_readonly("residuals", &ReferenceMotion::residuals,
                    "(N, nx): r_k = x_{k+1} - f_nom(x_k, u_k), the residual model's (zero without one)")
      .def_readonly("cost", &ReferenceMotion::cost, "J")
      .def_readonly("tip_rmse", &ReferenceMotion::tip_rmse, "RMS tip error over samples 1 .. N [m]")
      .def_readonly("max_tip_error", &ReferenceMotion::max_tip_error, "largest tip error over samples 1 .. N [m]")
      .def_readonly("iterations", &ReferenceMotion::iterations, "Gauss-Newton iterations")
      .def_readonly("model_passes", &ReferenceMotion::model_passes, "evaluations of the residual model along the path")
      .def_readonly("converged", &ReferenceMotion::converged, "relative cost decrease below the tolerance")
      .def_readonly("bound_active_samples", &ReferenceMotion::bound_active_samples,
                    "samples with |u| or |du| at its bound")
      .def_readonly("seconds", &ReferenceMotion::seconds, "wall time of the solve [s]");

  py::class_<PythonPlanner>(
      m, "ReferenceMotionPlanner",
      "Reference motions of a prediction model (nominal, or nominal + residual) along tip paths of `samples` rows: "
      "box-constrained iterative LQR within the input bounds. residual: None, an lbmpc.Lstm, or a Python residual "
      "model as accepted by Controller (that one keeps the GIL).")
      .def(py::init(&make_planner), py::kw_only(), py::arg("nominal"),
           py::arg("settings") = ReferenceMotionSettings{}, py::arg("samples"), py::arg("residual") = py::none())
      .def_property_readonly(
          "samples", [](const PythonPlanner& p) { return p.planner.samples(); }, "rows of the tip paths (N + 1)")
      .def_property_readonly(
          "settings", [](const PythonPlanner& p) { return p.planner.settings(); }, "a copy of the settings")
      .def_property_readonly(
          "has_residual_model", [](const PythonPlanner& p) { return p.planner.has_residual_model(); })
      .def(
          "solve",
          [](PythonPlanner& p, const py::object& tip_path, const py::object& x0, const py::object& u_prev,
             const py::object& initial_inputs) {
            const int nx = p.planner.nx();
            const Eigen::MatrixXd path = to_matrix(tip_path, "tip_path", p.planner.samples(), 2);
            const Eigen::VectorXd x = to_vector(x0, "x0", nx);
            const Eigen::VectorXd u = to_vector(u_prev, "u_prev", 2);
            Eigen::MatrixXd inputs;
            if (!initial_inputs.is_none()) inputs = to_matrix(initial_inputs, "initial_inputs", -1, 2);
            const auto run = [&]() -> ReferenceMotion {
              return initial_inputs.is_none() ? p.planner.solve(path, x, u) : p.planner.solve(path, x, u, inputs);
            };
            if (p.calls_python) return run();
            py::gil_scoped_release release;
            return run();
          },
          py::arg("tip_path"), py::arg("x0"), py::arg("u_prev"), py::arg("initial_inputs") = py::none(),
          "The motion along tip_path (samples, 2) [m] from x0 (nx,) with the previous input u_prev (2,), started "
          "from the rigid-reference MPC's closed loop or from initial_inputs (N or N+1, 2) [N m] (a warm start).")
      .def(
          "evaluate",
          [](PythonPlanner& p, const py::object& tip_path, const py::object& x0, const py::object& u_prev,
             const py::object& increments) {
            const int nx = p.planner.nx();
            const Eigen::MatrixXd path = to_matrix(tip_path, "tip_path", p.planner.samples(), 2);
            const Eigen::MatrixXd du = to_matrix(increments, "increments", p.planner.samples() - 1, 2);
            Eigen::MatrixXd gradient;
            const double cost = p.planner.evaluate(path, to_vector(x0, "x0", nx), to_vector(u_prev, "u_prev", 2), du,
                                                   &gradient);
            return py::make_tuple(cost, gradient);
          },
          py::arg("tip_path"), py::arg("x0"), py::arg("u_prev"), py::arg("increments"),
          "(J, dJ/d du (N, 2)) of the increments du_0 .. du_{N-1} (N, 2) rolled out on the prediction model "
          "(no bounds), the gradient through the planner's linearization.");
}

}  // namespace lbmpc::bindings
