// LB-MPC of the flexible arm in closed loop, through the installed C++ package (examples/cpp/CMakeLists.txt).
//   arm_lbmpc MODEL.safetensors [--seconds S] [--trace FILE.json]
// MODEL: a residual LSTM written by lbmpc.learning.export (`lbmpc fit`) or lbmpc.Lstm.save, trained for the nominal
// arm ArmParams(). The plant is the arm with every inertial and stiffness parameter off by 20 % (seed 0), no noise;
// the tip follows the first S seconds (default 3) of the default 20 s circle of lbmpc.reference.circle_reference.
// The controller gets the tip targets only (its state reference is then the rigid inverse kinematics; Python's
// lbmpc.feasible_reference gives the much better dynamically consistent one). Prints the tip RMSE and the step
// times; --trace writes the reference samples and the applied inputs (JSON, exact decimal) for
// examples/cpp/compare_with_python.py. Exit status 1 if an input leaves its bounds or the state is not finite.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>
#include <vector>

#include "lbmpc/arm.hpp"
#include "lbmpc/controller.hpp"
#include "lbmpc/lstm.hpp"

namespace {

constexpr double kPi = 3.141592653589793;

/// Tip target [m] of the default circle at time t [s]: centre (L1 + L2 - R, 0), radius R, once around in
/// `duration` seconds with the quintic time scaling s = 10 tau^3 - 15 tau^4 + 6 tau^5 (lbmpc.reference).
Eigen::Vector2d circle_target(double t, double duration = 20.0, double radius = 0.2, double reach = 0.3 + 1.7) {
  const double tau = std::clamp(t / duration, 0.0, 1.0);
  const double s = std::pow(tau, 3.0) * (10.0 - 15.0 * tau + 6.0 * (tau * tau));
  const double angle = 2.0 * kPi * s;
  return {reach - radius + radius * std::cos(angle), radius * std::sin(angle)};
}

int usage(const char* program) {
  std::fprintf(stderr, "usage: %s MODEL.safetensors [--seconds S (> 0, default 3)] [--trace FILE.json]\n", program);
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) return usage(argv[0]);
  const std::string model_path = argv[1];
  double seconds = 3.0;
  std::string trace_path;
  for (int i = 2; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--seconds" && i + 1 < argc) {
      seconds = std::atof(argv[++i]);
    } else if (arg == "--trace" && i + 1 < argc) {
      trace_path = argv[++i];
    } else {
      return usage(argv[0]);
    }
  }
  if (!(seconds > 0.0)) return usage(argv[0]);

  try {
    const lbmpc::ArmParams nominal_params;  // the paper's values
    const lbmpc::FlexibleArm nominal(nominal_params);
    const lbmpc::FlexibleArm plant(nominal_params.perturbed(0.2, 0));
    const lbmpc::Lstm lstm = lbmpc::Lstm::load(model_path);
    const lbmpc::MpcSettings settings;  // H = 20, dt = 0.01 s, |u| <= 20 N m, |du| <= 1 N m
    lbmpc::Controller controller(nominal, settings, lstm);

    const int steps = static_cast<int>(std::lround(seconds / settings.dt));
    const int horizon = settings.horizon;
    Eigen::MatrixXd reference(steps + horizon + 1, 2);  // samples 0 .. steps + H
    for (int k = 0; k < reference.rows(); ++k) reference.row(k) = circle_target(k * settings.dt).transpose();

    Eigen::VectorXd x = Eigen::VectorXd::Zero(nominal.nx());
    Eigen::Vector2d u_prev = Eigen::Vector2d::Zero();
    controller.reset(x, u_prev);
    Eigen::MatrixXd inputs(steps, 2);
    std::vector<double> step_us(steps);
    double squared_error = 0.0;
    int fallbacks = 0;
    bool within_bounds = true;
    for (int k = 0; k < steps; ++k) {
      const auto start = std::chrono::steady_clock::now();
      const Eigen::Vector2d u = controller.step(x, reference.middleRows(k + 1, horizon));
      step_us[k] = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - start).count();
      within_bounds = within_bounds && (u.array().abs() <= settings.u_max.array()).all() &&
                      ((u - u_prev).array().abs() <= settings.du_max.array() * (1.0 + 1e-12)).all();
      fallbacks += controller.info().fallback ? 1 : 0;
      inputs.row(k) = u.transpose();
      u_prev = u;
      x = plant.step(x, u, settings.dt);
      if (!x.allFinite()) {
        std::fprintf(stderr, "error: the state is not finite at step %d\n", k);
        return 1;
      }
      squared_error += (plant.tip_position(x) - reference.row(k + 1).transpose()).squaredNorm();
    }

    std::vector<double> sorted = step_us;
    std::sort(sorted.begin(), sorted.end());
    std::printf("LB-MPC (LSTM %d x %d, window %d) on the arm with parameters off by 20 %%, %.2f s of the circle\n",
                lstm.layers(), lstm.hidden(), lstm.window(), steps * settings.dt);
    std::printf("tip RMSE %.2f mm, step time median %.0f us, max %.0f us, fallbacks %d of %d steps, inputs %s\n",
                1e3 * std::sqrt(squared_error / steps), sorted[steps / 2], sorted.back(), fallbacks, steps,
                within_bounds ? "within |u| <= u_max and |du| <= du_max" : "OUT OF BOUNDS");

    if (!trace_path.empty()) {
      std::FILE* file = std::fopen(trace_path.c_str(), "w");
      if (file == nullptr) {
        std::fprintf(stderr, "error: cannot write --trace %s\n", trace_path.c_str());
        return 2;
      }
      std::fprintf(file, "{\"dt\": %.17g, \"plant_level\": 0.2, \"plant_seed\": 0,\n", settings.dt);
      const auto write_rows = [file](const char* name, const Eigen::MatrixXd& rows, const char* end) {
        std::fprintf(file, " \"%s\": [", name);
        for (int k = 0; k < rows.rows(); ++k) {
          std::fprintf(file, "%s[%.17g, %.17g]", k == 0 ? "" : ", ", rows(k, 0), rows(k, 1));
        }
        std::fprintf(file, "]%s\n", end);
      };
      write_rows("reference", reference, ",");
      write_rows("inputs", inputs, "}");
      std::fclose(file);
    }
    return within_bounds ? 0 : 1;
  } catch (const std::exception& e) {  // FileOpenError / FileFormatError (the model), std::invalid_argument
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
}
