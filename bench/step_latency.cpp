// Per-step latency of the controller in a closed-loop tracking task, pure C++, one thread.
// The nominal arm is both the prediction model and the plant (no noise); the reference is the default 20 s
// circle of the tip (lbmpc.reference.circle_reference), padded with its end point past 20 s.
// Controllers: nominal MPC; nominal_l2_flushed, nominal MPC with 12.7 MB streamed through the cache before
// every step (untimed), as the hidden-512 weights do, the fair reference for that controller's non-LSTM part;
// LB-MPC with a residual LSTM of hidden 64 and of hidden 512 (2 layers, p = 5, random
// weights, or the weights of --model FILE instead of both random ones), at H = 10, 20, 50. A random LSTM's
// outputs are scaled by 1e-6 (Lstm::random's output_scale: its random normalization would otherwise add residuals
// of order one per sample and derail the task); the LSTM work per step is unchanged.
// After the runs, "rest_comparison": the largest LB-MPC's non-LSTM part against nominal MPC, interleaved in one run.
// Usage: step_latency [N steps, default 2000] [--model FILE] [--horizon H] [--only NAME]: --horizon runs one
// horizon instead of all three, --only one controller (nominal, nominal_l2_flushed, lbmpc_hidden_64, lbmpc_hidden_512, lbmpc_model).
// The LSTM's options (every LB-MPC controller): --lstm-threads N (MpcSettings.lstm_threads; N > 1 also pins this
// thread to the CPU it runs on, as a real-time loop would be), --lstm-precision float32|bfloat16 (default: Lstm::load's).
// Prints JSON: p50, p99, max per part.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <sched.h>

#include "lbmpc/arm.hpp"
#include "lbmpc/controller.hpp"
#include "lbmpc/lstm.hpp"

namespace {

// ---- the residual LSTM's options (issue 11) ----------------------------------------------------------------------
struct LstmOptions {
  int threads = 1;                                              ///< MpcSettings.lstm_threads
  lbmpc::LstmPrecision precision = lbmpc::kDefaultLstmPrecision;  ///< precision of the LB-MPC models
};
LstmOptions g_lstm;

/// Consumes --lstm-threads N or --lstm-precision P at argv[i] (true), or leaves argv[i] alone (false).
bool parse_lstm_option(int& i, int argc, char** argv) {
  const std::string arg = argv[i];
  if (arg != "--lstm-threads" && arg != "--lstm-precision") return false;
  if (i + 1 >= argc) throw std::invalid_argument(arg + " needs a value");
  const std::string value = argv[++i];
  if (arg == "--lstm-precision") g_lstm.precision = lbmpc::parse_precision(value, "--lstm-precision");
  if (arg == "--lstm-threads") {
    g_lstm.threads = std::atoi(value.c_str());
    if (g_lstm.threads < 1) throw std::invalid_argument("--lstm-threads: expected an integer >= 1, got " + value);
    cpu_set_t here;  // keep the control loop on its CPU: the LSTM's workers take the others
    CPU_ZERO(&here);
    CPU_SET(sched_getcpu(), &here);
    if (g_lstm.threads > 1) sched_setaffinity(0, sizeof(here), &here);
  }
  return true;
}
// ---- end of the LSTM's options -------------------------------------------------------------------------------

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

/// A controller tracking the default circle on the nominal arm (its own plant state), one timed step at a time.
class ClosedLoop {
 public:
  ClosedLoop(lbmpc::Controller& controller, int samples)
      : controller_(controller),
        arm_(controller.nominal()),
        horizon_(controller.settings().horizon),
        circle_(default_circle(samples + horizon_ + 1, controller.settings().dt)),
        plant_ws_(arm_),
        x_(Eigen::VectorXd::Zero(arm_.nx())),
        x_next_(x_),
        window_(horizon_, 2) {
    controller_.reset(x_, Eigen::Vector2d::Zero());
  }
  /// One step (streaming `flush` through the cache first, untimed, if given); appends its times to `r`.
  void step(RunResult& r, const std::vector<float>* flush = nullptr) {
    window_ = circle_.middleRows(k_ + 1, horizon_);
    if (flush) flush_sink = stream_through(*flush);
    const auto start = std::chrono::steady_clock::now();
    const Eigen::Vector2d u = controller_.step(x_, window_);
    const double elapsed = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - start).count();
    const lbmpc::StepInfo& info = controller_.info();
    r.total.push_back(elapsed);
    r.lstm.push_back(info.time_lstm_us);
    r.condense.push_back(info.time_condense_us);
    r.qp.push_back(info.time_qp_us);
    r.iterations.push_back(info.qp_iterations);
    r.fallbacks += info.fallback;
    arm_.step_into(x_, u, controller_.settings().dt, 1, x_next_, plant_ws_);
    x_.swap(x_next_);
    arm_.tip_position_into(x_, tip_);
    squared_error_ += (tip_ - circle_.row(k_ + 1).transpose()).squaredNorm();
    ++k_;
    r.rmse = std::sqrt(squared_error_ / k_);
  }
  /// Samples left before the end of the reference.
  int remaining() const { return static_cast<int>(circle_.rows()) - horizon_ - 1 - k_; }

 private:
  lbmpc::Controller& controller_;
  const lbmpc::FlexibleArm& arm_;
  int horizon_;
  Eigen::MatrixXd circle_;
  lbmpc::ArmWorkspace plant_ws_;
  Eigen::VectorXd x_, x_next_;
  Eigen::Vector2d tip_;
  Eigen::MatrixXd window_;
  int k_ = 0;
  double squared_error_ = 0.0;
};

/// Closed loop of `steps` samples; if `flush` is given it is streamed through the cache before every step,
/// outside the timed region.
RunResult run(lbmpc::Controller& controller, int steps, const std::vector<float>* flush = nullptr) {
  ClosedLoop loop(controller, steps);
  RunResult r;
  for (int k = 0; k < steps; ++k) loop.step(r, flush);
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

double rest_p50(const RunResult& r) {
  std::vector<double> rest(r.total.size());
  for (std::size_t i = 0; i < rest.size(); ++i) rest[i] = r.total[i] - r.lstm[i];
  return percentiles(rest).p50;
}

/// The non-LSTM part ("rest" = total - LSTM) of LB-MPC against nominal MPC, measured in one run: the controllers
/// take turns in blocks (12 steps of each nominal variant, of which the first 2 only refill the caches the LB-MPC
/// blocks evicted and are not counted; 3 steps of each LB-MPC variant), so drifts in the machine's speed hit all
/// of them alike. Variants: nominal MPC, nominal MPC with `flush` streamed through the cache before each step,
/// LB-MPC with `lstm`, and LB-MPC without prefetching its working set after the LSTM. Prints a JSON object.
void compare_rest(const lbmpc::FlexibleArm& arm, const lbmpc::Lstm& lstm, int horizon, int rounds,
                  const std::vector<float>& flush) {
  constexpr int kNominalBlock = 12, kRefillSteps = 2, kLstmBlock = 3;
  lbmpc::MpcSettings settings;
  settings.horizon = horizon;
  settings.allow_fingerprint_mismatch = true;
  settings.lstm_threads = g_lstm.threads;
  lbmpc::MpcSettings no_prefetch = settings;
  no_prefetch.prefetch_working_set = false;
  lbmpc::Controller nominal(arm, settings), flushed(arm, settings), lbmpc(arm, settings, lstm),
      lbmpc_no_prefetch(arm, no_prefetch, lstm);
  ClosedLoop nominal_loop(nominal, rounds * kNominalBlock), flushed_loop(flushed, rounds * kNominalBlock),
      lbmpc_loop(lbmpc, rounds * kLstmBlock), no_prefetch_loop(lbmpc_no_prefetch, rounds * kLstmBlock);
  RunResult nominal_r, flushed_r, lbmpc_r, no_prefetch_r, refill;
  for (int round = 0; round < rounds; ++round) {
    for (int k = 0; k < kNominalBlock; ++k) nominal_loop.step(k < kRefillSteps ? refill : nominal_r);
    for (int k = 0; k < kNominalBlock; ++k) flushed_loop.step(flushed_r, &flush);
    for (int k = 0; k < kLstmBlock; ++k) lbmpc_loop.step(lbmpc_r);
    for (int k = 0; k < kLstmBlock; ++k) no_prefetch_loop.step(no_prefetch_r);
  }
  const double nominal_us = percentiles(nominal_r.total).p50, flushed_us = percentiles(flushed_r.total).p50;
  const double rest_us = rest_p50(lbmpc_r), no_prefetch_us = rest_p50(no_prefetch_r);
  std::printf("  \"rest_comparison\": {\"horizon\": %d, \"rounds\": %d, \"lstm_hidden\": %d,\n", horizon, rounds,
              lstm.hidden());
  std::printf("    \"nominal_total_p50_us\": %.1f, \"nominal_l2_flushed_total_p50_us\": %.1f,\n", nominal_us, flushed_us);
  std::printf("    \"lbmpc_rest_p50_us\": %.1f, \"lbmpc_no_prefetch_rest_p50_us\": %.1f, \"lbmpc_lstm_p50_us\": %.1f,\n",
              rest_us, no_prefetch_us, percentiles(lbmpc_r.lstm).p50);
  std::printf("    \"rest_over_nominal\": %.3f, \"rest_over_nominal_l2_flushed\": %.3f, "
              "\"no_prefetch_rest_over_nominal\": %.3f, \"nominal_l2_flushed_over_nominal\": %.3f}\n",
              rest_us / nominal_us, rest_us / flushed_us, no_prefetch_us / nominal_us, flushed_us / nominal_us);
}

int main(int argc, char** argv) {
  int steps = 2000;
  std::string model_path, only;
  std::vector<int> horizons{10, 20, 50};
  for (int i = 1; i < argc; ++i) {
    try {
      if (parse_lstm_option(i, argc, argv)) continue;
    } catch (const std::exception& e) {
      std::fprintf(stderr, "step_latency: %s\n", e.what());
      return 2;
    }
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
    bool flush_before_step;
  };
  std::vector<Variant> variants;
  variants.push_back({"nominal", nullptr, false});
  // Nominal MPC starting every step with the L2 cache cleared the way LB-MPC hidden 512's weights clear it:
  // the floor for "the rest" of that controller.
  variants.push_back({"nominal_l2_flushed", nullptr, true});
  try {
    if (!model_path.empty()) {
      variants.push_back({"lbmpc_model", std::make_unique<lbmpc::Lstm>(lbmpc::Lstm::load(model_path, g_lstm.precision)), false});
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
                            std::make_unique<lbmpc::Lstm>(lbmpc::Lstm::random(meta, 42, 1e-6, g_lstm.precision)), false});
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
  std::printf("{\n  \"steps\": %d,\n  \"task\": \"default 20 s circle on the nominal arm, no noise\",\n", steps);
  std::printf("  \"lstm_threads\": %d, \"lstm_precision\": \"%s\",\n  \"runs\": [\n", g_lstm.threads,
              lbmpc::precision_name(g_lstm.precision));
  for (std::size_t v = 0; v < variants.size(); ++v) {
    const double window_us = variants[v].lstm ? window_prediction_us(*variants[v].lstm) : 0.0;
    for (std::size_t h = 0; h < horizons.size(); ++h) {
      lbmpc::MpcSettings settings;
      settings.horizon = horizons[h];
      settings.allow_fingerprint_mismatch = true;  // a --model may come from another nominal arm
      settings.lstm_threads = g_lstm.threads;
      auto controller = variants[v].lstm ? std::make_unique<lbmpc::Controller>(arm, settings, *variants[v].lstm)
                                         : std::make_unique<lbmpc::Controller>(arm, settings);
      const std::vector<float>* flush = variants[v].flush_before_step ? &flush_buffer : nullptr;
      run(*controller, 20, flush);  // warm-up (caches, branch predictors)
      const RunResult r = run(*controller, steps, flush);
      print_result(variants[v].name, horizons[h], r, window_us, v + 1 == variants.size() && h + 1 == horizons.size());
      std::fflush(stdout);
    }
  }
  // The rest of the largest LB-MPC against nominal MPC, interleaved, at H = 20 (or the one --horizon).
  const lbmpc::Lstm* largest = nullptr;
  for (const Variant& v : variants) {
    if (v.lstm && (!largest || v.lstm->weight_bytes() > largest->weight_bytes())) largest = v.lstm.get();
  }
  if (largest) {
    const int horizon = std::find(horizons.begin(), horizons.end(), 20) != horizons.end() ? 20 : horizons.front();
    std::printf("  ],\n");
    compare_rest(arm, *largest, horizon, std::clamp(steps / 25, 10, 40), flush_buffer);
    std::printf("}\n");
  } else {
    std::printf("  ]\n}\n");
  }
  return 0;
}
