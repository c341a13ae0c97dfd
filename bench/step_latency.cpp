// Per-sample latency of the controller in a closed-loop tracking task, pure C++, one thread.
// The task: the default 20 s circle of the tip (lbmpc.reference.circle_reference) with its feasible reference
// (lbmpc.feasible_reference: a motion of the nominal model along it, as state and input reference), read from the CSV
// that bench/make_circle_reference.py writes (make bench writes build/release/bench/circle_reference.csv once), the
// last sample repeated past 20 s. The nominal arm is both the prediction model and the plant (no noise).
// Controllers: nominal MPC; nominal_osqp, nominal MPC with OSQP as the QP solver (the others use --qp's);
// nominal_l2_flushed, nominal MPC with 12.7 MB streamed through the cache before
// every sample (untimed), as the hidden-512 weights do, the fair reference for that controller's non-LSTM part;
// LB-MPC with a residual LSTM of hidden 64 and of hidden 512 (2 layers, p = 5, random
// weights, or the weights of --model FILE instead of both random ones), at H = 10, 20, 50. A random LSTM's
// outputs are scaled by 1e-6 (Lstm::random's output_scale: its random normalization would otherwise add residuals
// of order one per sample and derail the task); the LSTM work per sample is unchanged.
// Modes: "rti", the real-time iteration as deployed: prepare() for sample k (timed as prepare_us), then feedback(x_k)
// (feedback_us); total_us = prepare_us + feedback_us. "step": step(x_k) (total_us; prepare_us and feedback_us its
// two halves).
// After the runs, "rest_comparison": the largest LB-MPC's non-LSTM part against nominal MPC, interleaved in one run.
// Usage: step_latency [N samples, default 2000] [--model FILE] [--horizon H] [--only NAME] [--mode rti|step|both]
// [--reference FILE]: --horizon runs one horizon instead of all three, --only one controller (nominal, nominal_osqp,
// nominal_l2_flushed, lbmpc_hidden_64, lbmpc_hidden_512, lbmpc_model), --mode one mode (default both).
// The LSTM's options (every LB-MPC controller): --lstm-threads N (MpcSettings.lstm_threads; N > 1 also pins this
// thread to the CPU it runs on, as a real-time loop would be), --lstm-precision float32|bfloat16 (default: Lstm::load's).
// --qp active_set|osqp: MpcSettings.qp_solver of every controller but nominal_osqp (default: MpcSettings's).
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
lbmpc::QpSolverKind g_qp = lbmpc::MpcSettings{}.qp_solver;  ///< --qp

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

/// The bench's task: per sample k = 0 .. N the tip target, the feasible state and input (bench/make_circle_reference.py).
struct Task {
  Eigen::MatrixXd tips, states, inputs;  // (N+1) x 2, (N+1) x nx, (N+1) x 2
};

Task load_task(const std::string& path, int nx) {
  std::FILE* file = std::fopen(path.c_str(), "r");
  if (!file) throw std::runtime_error("cannot open " + path + " (make bench writes it with bench/make_circle_reference.py)");
  std::vector<double> values;
  char line[8192];
  int rows = 0;
  const int cols = 2 + nx + 2;
  bool header = true;
  while (std::fgets(line, sizeof line, file)) {
    if (header) {
      header = false;
      continue;
    }
    char* cursor = line;
    for (int c = 0; c < cols; ++c) {
      char* end = nullptr;
      values.push_back(std::strtod(cursor, &end));
      if (end == cursor) {
        std::fclose(file);
        throw std::runtime_error(path + ": row " + std::to_string(rows + 1) + " has fewer than " + std::to_string(cols) +
                                 " numbers");
      }
      cursor = end + (*end == ',' ? 1 : 0);
    }
    ++rows;
  }
  std::fclose(file);
  if (rows < 2) throw std::runtime_error(path + ": expected at least 2 samples");
  const Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> table(values.data(), rows,
                                                                                                        cols);
  return {table.leftCols(2), table.middleCols(2, nx), table.rightCols(2)};
}

/// `m` with its last row repeated up to `rows` rows (the reference past its end).
Eigen::MatrixXd padded(const Eigen::MatrixXd& m, int rows) {
  Eigen::MatrixXd out(std::max<int>(rows, static_cast<int>(m.rows())), m.cols());
  out.topRows(m.rows()) = m;
  for (Eigen::Index r = m.rows(); r < out.rows(); ++r) out.row(r) = m.row(m.rows() - 1);
  return out;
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
  std::vector<double> total, prepare, feedback, lstm, condense, qp, iterations;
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
  ClosedLoop(lbmpc::Controller& controller, const Task& task, int samples, bool real_time_iteration)
      : controller_(controller),
        real_time_iteration_(real_time_iteration),
        arm_(controller.nominal()),
        horizon_(controller.settings().horizon),
        circle_(padded(task.tips, samples + horizon_ + 1)),
        states_(padded(task.states, samples + horizon_ + 1)),
        inputs_(padded(task.inputs, samples + horizon_ + 1)),
        plant_ws_(arm_),
        x_(Eigen::VectorXd::Zero(arm_.nx())),
        x_next_(x_),
        window_(horizon_, 2),
        state_window_(horizon_, arm_.nx()),
        input_window_(horizon_, 2) {
    controller_.reset(x_, Eigen::Vector2d::Zero());
  }
  /// One sample (streaming `flush` through the cache first, untimed, if given); appends its times to `r`.
  void step(RunResult& r, const std::vector<float>* flush = nullptr) {
    using Clock = std::chrono::steady_clock;
    const auto microseconds = [](Clock::time_point from, Clock::time_point to) {
      return std::chrono::duration<double, std::micro>(to - from).count();
    };
    window_ = circle_.middleRows(k_ + 1, horizon_);
    state_window_ = states_.middleRows(k_ + 1, horizon_);
    input_window_ = inputs_.middleRows(k_, horizon_);
    if (flush) flush_sink = stream_through(*flush);
    Eigen::Vector2d u;
    const auto start = Clock::now();
    if (real_time_iteration_) {
      controller_.prepare(window_, state_window_, input_window_);
      const auto measured = Clock::now();
      u = controller_.feedback(x_);
      const auto end = Clock::now();
      r.prepare.push_back(microseconds(start, measured));
      r.feedback.push_back(microseconds(measured, end));
      r.total.push_back(microseconds(start, end));
    } else {
      u = controller_.step(x_, window_, state_window_, input_window_);
      r.total.push_back(microseconds(start, Clock::now()));
      r.prepare.push_back(controller_.info().time_prepare_us);
      r.feedback.push_back(controller_.info().time_feedback_us);
    }
    const lbmpc::StepInfo& info = controller_.info();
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
  bool real_time_iteration_;
  const lbmpc::FlexibleArm& arm_;
  int horizon_;
  Eigen::MatrixXd circle_, states_, inputs_;
  lbmpc::ArmWorkspace plant_ws_;
  Eigen::VectorXd x_, x_next_;
  Eigen::Vector2d tip_;
  Eigen::MatrixXd window_, state_window_, input_window_;
  int k_ = 0;
  double squared_error_ = 0.0;
};

/// Closed loop of `steps` samples; if `flush` is given it is streamed through the cache before every step,
/// outside the timed region.
RunResult run(lbmpc::Controller& controller, const Task& task, int steps, bool real_time_iteration,
              const std::vector<float>* flush = nullptr) {
  ClosedLoop loop(controller, task, steps, real_time_iteration);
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

void print_result(const std::string& name, const char* mode, int horizon, const RunResult& r, double window_us,
                  bool last) {
  std::printf("    {\"controller\": \"%s\", \"mode\": \"%s\", \"horizon\": %d, \"tip_rmse_mm\": %.3f, \"fallbacks\": %d,\n",
              name.c_str(), mode, horizon, 1e3 * r.rmse, r.fallbacks);
  if (window_us > 0.0) {
    std::printf("      \"lstm_window_us\": %.2f, \"lstm_p50_over_H_windows\": %.3f,\n", window_us,
                percentiles(r.lstm).p50 / (horizon * window_us));
  }
  print_part("total_us", r.total, false);
  print_part("prepare_us", r.prepare, false);
  print_part("feedback_us", r.feedback, false);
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

/// The non-LSTM part ("rest" = total - LSTM) of LB-MPC against nominal MPC (real-time iteration), measured in one run: the controllers
/// take turns in blocks (12 steps of each nominal variant, of which the first 2 only refill the caches the LB-MPC
/// blocks evicted and are not counted; 3 steps of LB-MPC), so drifts in the machine's speed hit all of them alike.
/// Variants: nominal MPC, nominal MPC with `flush` streamed through the cache before each step, LB-MPC with `lstm`.
/// Prints a JSON object.
void compare_rest(const lbmpc::FlexibleArm& arm, const Task& task, const lbmpc::Lstm& lstm, int horizon, int rounds,
                  const std::vector<float>& flush) {
  constexpr int kNominalBlock = 12, kRefillSteps = 2, kLstmBlock = 3;
  lbmpc::MpcSettings settings;
  settings.horizon = horizon;
  settings.allow_fingerprint_mismatch = true;
  settings.lstm_threads = g_lstm.threads;
  settings.qp_solver = g_qp;
  lbmpc::Controller nominal(arm, settings), flushed(arm, settings), lbmpc(arm, settings, lstm);
  ClosedLoop nominal_loop(nominal, task, rounds * kNominalBlock, true),
      flushed_loop(flushed, task, rounds * kNominalBlock, true), lbmpc_loop(lbmpc, task, rounds * kLstmBlock, true);
  RunResult nominal_r, flushed_r, lbmpc_r, refill;
  for (int round = 0; round < rounds; ++round) {
    for (int k = 0; k < kNominalBlock; ++k) nominal_loop.step(k < kRefillSteps ? refill : nominal_r);
    for (int k = 0; k < kNominalBlock; ++k) flushed_loop.step(flushed_r, &flush);
    for (int k = 0; k < kLstmBlock; ++k) lbmpc_loop.step(lbmpc_r);
  }
  const double nominal_us = percentiles(nominal_r.total).p50, flushed_us = percentiles(flushed_r.total).p50;
  const double rest_us = rest_p50(lbmpc_r);
  std::printf("  \"rest_comparison\": {\"horizon\": %d, \"rounds\": %d, \"lstm_hidden\": %d,\n", horizon, rounds,
              lstm.hidden());
  std::printf("    \"nominal_total_p50_us\": %.1f, \"nominal_l2_flushed_total_p50_us\": %.1f,\n", nominal_us, flushed_us);
  std::printf("    \"lbmpc_rest_p50_us\": %.1f, \"lbmpc_lstm_p50_us\": %.1f,\n", rest_us,
              percentiles(lbmpc_r.lstm).p50);
  std::printf("    \"rest_over_nominal\": %.3f, \"rest_over_nominal_l2_flushed\": %.3f, "
              "\"nominal_l2_flushed_over_nominal\": %.3f}\n",
              rest_us / nominal_us, rest_us / flushed_us, flushed_us / nominal_us);
}

int main(int argc, char** argv) {
  int steps = 2000;
  std::string model_path, only, mode = "both", reference_path = "build/release/bench/circle_reference.csv";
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
      std::printf("usage: step_latency [N samples, default 2000] [--model FILE] [--horizon H] [--only NAME] "
                  "[--mode rti|step|both] [--reference FILE] [--qp active_set|osqp] [--lstm-threads N] "
                  "[--lstm-precision float32|bfloat16]\n");
      return 0;
    }
    if (arg == "--model" || arg == "--horizon" || arg == "--only" || arg == "--reference" || arg == "--mode" ||
        arg == "--qp") {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "step_latency: %s needs a value\n", arg.c_str());
        return 2;
      }
      const std::string value = argv[++i];
      if (arg == "--model") model_path = value;
      if (arg == "--only") only = value;
      if (arg == "--reference") reference_path = value;
      if (arg == "--qp") {
        try {
          g_qp = lbmpc::parse_qp_solver(value, "--qp");
        } catch (const std::exception& e) {
          std::fprintf(stderr, "step_latency: %s\n", e.what());
          return 2;
        }
      }
      if (arg == "--mode") {
        if (value != "rti" && value != "step" && value != "both") {
          std::fprintf(stderr, "step_latency: --mode must be rti, step or both, got '%s'\n", value.c_str());
          return 2;
        }
        mode = value;
      }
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
  Task task;
  try {
    task = load_task(reference_path, arm.nx());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "step_latency: %s\n", e.what());
    return 2;
  }
  struct Variant {
    std::string name;
    std::unique_ptr<lbmpc::Lstm> lstm;
    bool flush_before_step;
    lbmpc::QpSolverKind qp = g_qp;
  };
  std::vector<Variant> variants;
  variants.push_back({"nominal", nullptr, false});
  variants.push_back({"nominal_osqp", nullptr, false, lbmpc::QpSolverKind::osqp});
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
  std::vector<bool> modes;  // real_time_iteration per mode
  if (mode != "step") modes.push_back(true);
  if (mode != "rti") modes.push_back(false);
  std::printf("{\n  \"steps\": %d,\n  \"task\": \"default 20 s circle with its feasible reference (%s), nominal arm as "
              "plant, no noise\",\n",
              steps, reference_path.c_str());
  std::printf("  \"lstm_threads\": %d, \"lstm_precision\": \"%s\", \"qp_solver\": \"%s\",\n  \"runs\": [\n",
              g_lstm.threads, lbmpc::precision_name(g_lstm.precision), lbmpc::qp_solver_name(g_qp));
  for (std::size_t v = 0; v < variants.size(); ++v) {
    const double window_us = variants[v].lstm ? window_prediction_us(*variants[v].lstm) : 0.0;
    for (std::size_t h = 0; h < horizons.size(); ++h) {
      for (std::size_t m = 0; m < modes.size(); ++m) {
        lbmpc::MpcSettings settings;
        settings.horizon = horizons[h];
        settings.allow_fingerprint_mismatch = true;  // a --model may come from another nominal arm
        settings.lstm_threads = g_lstm.threads;
        settings.qp_solver = variants[v].qp;
        auto controller = variants[v].lstm ? std::make_unique<lbmpc::Controller>(arm, settings, *variants[v].lstm)
                                           : std::make_unique<lbmpc::Controller>(arm, settings);
        const std::vector<float>* flush = variants[v].flush_before_step ? &flush_buffer : nullptr;
        run(*controller, task, 20, modes[m], flush);  // warm-up (caches, branch predictors)
        const RunResult r = run(*controller, task, steps, modes[m], flush);
        const bool last = v + 1 == variants.size() && h + 1 == horizons.size() && m + 1 == modes.size();
        print_result(variants[v].name, modes[m] ? "rti" : "step", horizons[h], r, window_us, last);
        std::fflush(stdout);
      }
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
    compare_rest(arm, task, *largest, horizon, std::clamp(steps / 25, 10, 40), flush_buffer);
    std::printf("}\n");
  } else {
    std::printf("  ]\n}\n");
  }
  return 0;
}
