// Per-step latency of the controller in a closed-loop tracking task, pure C++, one thread.
// The nominal arm is both the prediction model and the plant (no noise); the reference is the default 20 s
// circle of the tip (lbmpc.reference.circle_reference), padded with its end point past 20 s.
// Usage: step_latency [N steps, default 2000]. Prints JSON: p50, p99, max per part, per controller and horizon.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <string>
#include <vector>

#include "lbmpc/arm.hpp"
#include "lbmpc/controller.hpp"

namespace {

Eigen::MatrixXd default_circle(int samples, double dt) {
  const double duration = 20.0, radius = 0.2, pi = 3.141592653589793;
  Eigen::MatrixXd ref(samples, 2);
  for (int k = 0; k < samples; ++k) {
    const double tau = std::min(1.0, k * dt / duration);
    const double angle = 2.0 * pi * tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
    ref(k, 0) = 2.0 - radius + radius * std::cos(angle);
    ref(k, 1) = radius * std::sin(angle);
  }
  return ref;
}

struct Percentiles {
  double p50, p99, max;
};

Percentiles percentiles(std::vector<double> values) {
  std::sort(values.begin(), values.end());
  const auto at = [&](double q) { return values[static_cast<std::size_t>(std::floor(q * (values.size() - 1)))]; };
  return {at(0.5), at(0.99), values.back()};
}

struct RunResult {
  std::vector<double> total, lstm, condense, qp, iterations;
  int fallbacks = 0;
  double rmse = 0.0;
};

RunResult run(lbmpc::Controller& controller, int steps) {
  const lbmpc::FlexibleArm& arm = controller.nominal();
  const int H = controller.settings().horizon;
  const double dt = controller.settings().dt;
  const Eigen::MatrixXd circle = default_circle(steps + H + 1, dt);
  lbmpc::ArmWorkspace plant_ws(arm);
  Eigen::VectorXd x = Eigen::VectorXd::Zero(arm.nx()), x_next = x;
  Eigen::Vector2d tip;
  Eigen::MatrixXd window(H, 2);
  controller.reset(x, Eigen::Vector2d::Zero());
  RunResult r;
  double squared_error = 0.0;
  for (int k = 0; k < steps; ++k) {
    window = circle.middleRows(k + 1, H);
    const auto start = std::chrono::steady_clock::now();
    const Eigen::Vector2d u = controller.step(x, window);
    const double elapsed = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - start).count();
    const lbmpc::StepInfo& info = controller.info();
    r.total.push_back(elapsed);
    r.lstm.push_back(info.time_lstm_us);
    r.condense.push_back(info.time_condense_us);
    r.qp.push_back(info.time_qp_us);
    r.iterations.push_back(info.qp_iterations);
    r.fallbacks += info.fallback;
    arm.step_into(x, u, dt, 1, x_next, plant_ws);
    x.swap(x_next);
    arm.tip_position_into(x, tip);
    squared_error += (tip - circle.row(k + 1).transpose()).squaredNorm();
  }
  r.rmse = std::sqrt(squared_error / steps);
  return r;
}

void print_part(const char* name, const std::vector<double>& values, bool last) {
  const Percentiles p = percentiles(values);
  std::printf("      \"%s\": {\"p50\": %.1f, \"p99\": %.1f, \"max\": %.1f}%s\n", name, p.p50, p.p99, p.max, last ? "" : ",");
}

void print_result(const std::string& name, int horizon, const RunResult& r, bool last) {
  std::printf("    {\"controller\": \"%s\", \"horizon\": %d, \"tip_rmse_mm\": %.2f, \"fallbacks\": %d,\n", name.c_str(),
              horizon, 1e3 * r.rmse, r.fallbacks);
  print_part("total_us", r.total, false);
  print_part("lstm_us", r.lstm, false);
  print_part("condense_us", r.condense, false);
  print_part("qp_us", r.qp, false);
  print_part("qp_iterations", r.iterations, true);
  std::printf("    }%s\n", last ? "" : ",");
}

}  // namespace

int main(int argc, char** argv) {
  int steps = 2000;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--help" || arg == "-h") {
      std::printf("usage: step_latency [N steps, default 2000]\n");
      return 0;
    }
    steps = std::atoi(argv[i]);
    if (steps < 10) {
      std::fprintf(stderr, "step_latency: N must be an integer >= 10, got '%s'\n", argv[i]);
      return 2;
    }
  }
  const lbmpc::FlexibleArm arm{lbmpc::ArmParams{}};
  const std::vector<int> horizons{10, 20, 50};
  std::printf("{\n  \"steps\": %d,\n  \"task\": \"default 20 s circle on the nominal arm, no noise\",\n  \"runs\": [\n", steps);
  for (std::size_t h = 0; h < horizons.size(); ++h) {
    lbmpc::MpcSettings settings;
    settings.horizon = horizons[h];
    lbmpc::Controller controller(arm, settings);
    run(controller, 20);  // warm-up (caches, branch predictors)
    const RunResult r = run(controller, steps);
    print_result("nominal", horizons[h], r, h + 1 == horizons.size());
  }
  std::printf("  ]\n}\n");
  return 0;
}
