// Per-step latency of the controller in a closed-loop tracking task, pure C++, one thread.
// The nominal arm is both the prediction model and the plant (no noise); the reference is the default 20 s
// circle of the tip (lbmpc.reference.circle_reference), padded with its end point past 20 s.
// Controllers: nominal MPC; nominal_l2_flushed, nominal MPC with 12.7 MB streamed through the cache before
// every step (untimed), as the hidden-512 weights do, the fair reference for that controller's non-LSTM part;
// LB-MPC with a residual LSTM of hidden 64 and of hidden 512 (2 layers, p = 5, random
// weights, or the weights of --model FILE instead of both random ones), at H = 10, 20, 50. The outputs of a
// random LSTM are scaled by 1e-6 before they enter the prediction (its random normalization would otherwise
// add residuals of order one per sample and derail the task); the LSTM work per step is unchanged.
// Usage: step_latency [N steps, default 2000] [--model FILE] [--horizon H] [--only NAME]: --horizon runs one
// horizon instead of all three, --only one controller (nominal, nominal_l2_flushed, lbmpc_hidden_64, lbmpc_hidden_512, lbmpc_model).
// Prints JSON: p50, p99, max per part.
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
#include "lbmpc/lstm.hpp"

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

/// An lbmpc::Lstm whose outputs are multiplied by `scale`.
class ScaledLstm : public lbmpc::ResidualModel {
 public:
  ScaledLstm(const lbmpc::Lstm& lstm, double scale) : model_(lstm), scale_(scale) {}
  const lbmpc::ResidualModelInfo& info() const override { return model_.info(); }
  void predict_into(const Eigen::Ref<const Eigen::MatrixXd>& window, Eigen::Ref<Eigen::VectorXd> out) override {
    model_.predict_into(window, out);
    out *= scale_;
  }

 private:
  lbmpc::LstmResidualModel model_;
  double scale_;
};

volatile float flush_sink = 0.0f;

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

/// Reads every byte of `buffer` (to push the controller's data out of L2 like a large model's weights do).
float stream_through(const std::vector<float>& buffer) {
  float sum = 0.0f;
  for (const float value : buffer) sum += value;
  return sum;
}

/// Closed loop of `steps` samples; if `flush` is given it is streamed through the cache before every step,
/// outside the timed region.
RunResult run(lbmpc::Controller& controller, int steps, const std::vector<float>* flush = nullptr) {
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
    if (flush) flush_sink = stream_through(*flush);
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

/// Median time of one window prediction of the LSTM alone [us].
double window_prediction_us(lbmpc::Lstm lstm) {
  Eigen::MatrixXd window = Eigen::MatrixXd::Constant(lstm.window(), lstm.n_in(), 0.1);
  Eigen::VectorXd out(lstm.n_out());
  std::vector<double> times;
  for (int i = 0; i < 2000; ++i) {
    window(0, 0) = 1e-3 * i;
    const auto start = std::chrono::steady_clock::now();
    lstm.predict_into(window, out);
    times.push_back(std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - start).count());
  }
  return percentiles(times).p50;
}

void print_result(const std::string& name, int horizon, const RunResult& r, double window_us, bool last) {
  std::printf("    {\"controller\": \"%s\", \"horizon\": %d, \"tip_rmse_mm\": %.2f, \"fallbacks\": %d,\n", name.c_str(),
              horizon, 1e3 * r.rmse, r.fallbacks);
  if (window_us > 0.0) {
    std::printf("      \"lstm_window_us\": %.2f, \"lstm_p50_over_H_windows\": %.3f,\n", window_us,
                percentiles(r.lstm).p50 / (horizon * window_us));
  }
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
  std::string model_path, only;
  std::vector<int> horizons{10, 20, 50};
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--help" || arg == "-h") {
      std::printf("usage: step_latency [N steps, default 2000] [--model FILE] [--horizon H] [--only NAME]\n");
      return 0;
    }
    if (arg == "--model" || arg == "--horizon" || arg == "--only") {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "step_latency: %s needs a value\n", arg.c_str());
        return 2;
      }
      const std::string value = argv[++i];
      if (arg == "--model") model_path = value;
      if (arg == "--only") only = value;
      if (arg == "--horizon") {
        const int horizon = std::atoi(value.c_str());
        if (horizon < 1) {
          std::fprintf(stderr, "step_latency: --horizon must be an integer >= 1, got '%s'\n", value.c_str());
          return 2;
        }
        horizons = {horizon};
      }
      continue;
    }
    steps = std::atoi(argv[i]);
    if (steps < 10) {
      std::fprintf(stderr, "step_latency: N must be an integer >= 10, got '%s'\n", argv[i]);
      return 2;
    }
  }
  const lbmpc::FlexibleArm arm{lbmpc::ArmParams{}};
  struct Variant {
    std::string name;
    std::unique_ptr<lbmpc::Lstm> lstm;
    double output_scale;
    bool flush_before_step;
  };
  std::vector<Variant> variants;
  variants.push_back({"nominal", nullptr, 1.0, false});
  // Nominal MPC starting every step with the L2 cache cleared the way LB-MPC hidden 512's weights clear it:
  // the floor for "the rest" of that controller.
  variants.push_back({"nominal_l2_flushed", nullptr, 1.0, true});
  try {
    if (!model_path.empty()) {
      variants.push_back({"lbmpc_model", std::make_unique<lbmpc::Lstm>(lbmpc::Lstm::load(model_path)), 1.0, false});
    } else {
      for (int hidden : {64, 512}) {
        lbmpc::LstmMetadata meta;
        meta.feature_set = "paper";
        meta.nx = arm.nx();
        meta.window = 5;
        meta.hidden = hidden;
        meta.layers = 2;
        meta.dt = 0.01;
        meta.nominal_fingerprint = arm.params().fingerprint();
        variants.push_back({"lbmpc_hidden_" + std::to_string(hidden),
                            std::make_unique<lbmpc::Lstm>(lbmpc::Lstm::random(meta, 42)), 1e-6, false});
      }
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "step_latency: %s\n", e.what());
    return 2;
  }
  if (!only.empty()) {
    const auto keep = std::find_if(variants.begin(), variants.end(), [&](const Variant& v) { return v.name == only; });
    if (keep == variants.end()) {
      std::fprintf(stderr, "step_latency: --only: no controller named '%s'\n", only.c_str());
      return 2;
    }
    Variant kept = std::move(*keep);
    variants.clear();
    variants.push_back(std::move(kept));
  }
  // 12.7 MB: the float32 weights of the 2-layer hidden-512 LSTM (about 3.2 M parameters), 6x the 2 MiB L2.
  const std::vector<float> flush_buffer(12700000 / sizeof(float), 1.0f);
  std::printf("{\n  \"steps\": %d,\n  \"task\": \"default 20 s circle on the nominal arm, no noise\",\n  \"runs\": [\n", steps);
  for (std::size_t v = 0; v < variants.size(); ++v) {
    const double window_us = variants[v].lstm ? window_prediction_us(*variants[v].lstm) : 0.0;
    for (std::size_t h = 0; h < horizons.size(); ++h) {
      lbmpc::MpcSettings settings;
      settings.horizon = horizons[h];
      settings.allow_fingerprint_mismatch = true;  // a --model may come from another nominal arm
      std::unique_ptr<lbmpc::ResidualModel> residual;
      if (variants[v].lstm) residual = std::make_unique<ScaledLstm>(*variants[v].lstm, variants[v].output_scale);
      auto controller = std::make_unique<lbmpc::Controller>(arm, settings, std::move(residual));
      const std::vector<float>* flush = variants[v].flush_before_step ? &flush_buffer : nullptr;
      run(*controller, 20, flush);  // warm-up (caches, branch predictors)
      const RunResult r = run(*controller, steps, flush);
      print_result(variants[v].name, horizons[h], r, window_us, v + 1 == variants.size() && h + 1 == horizons.size());
      std::fflush(stdout);
    }
  }
  std::printf("  ]\n}\n");
  return 0;
}
