// Latency of the residual LSTM per precision and thread count, against the two bounds of this machine:
//   bytes: every weight a pass must read / the read bandwidth measured on a buffer of the model's size with as many
//          threads (each reading its share), and
//   multiply-adds: the pass's multiply-adds / (threads x the float32 FMA rate per core measured with as many cores
//          running it at once).
// Passes: one window (predict_into, layer by layer); one horizon of H windows from scratch (predict_horizon_stage for
// every stage, the outputs fed back as the "paper" features do); and one controller sample ("sample_us"): the same
// horizon whose finished rows are the last sample's moved up by one, as ResidualPredictor passes them in step mode
// (history_rows = p - 1: one stage of p columns for the new row, then the stages from the first horizon row on).
// Times are the best and the median of many repetitions (the machine is shared). Prints one JSON object.
//
// With the sample, two replays of it on as many threads, each its share of the units, all stages back to back with
// no barrier (best times): its gate products alone ("gate_products_alone": the sample can take no less with these
// kernels) and its phases without their barriers ("without_barriers": bias copies, gate products and cell updates).
// Before the passes, the gate kernel alone on one matrix, per column count (gate_kernel_peak_fraction).
//
//   lstm_latency [--horizon H] [--threads LIST] [--precision LIST] [MODEL.safetensors ...]
//     default: random models (hidden 64 and 512, 2 layers, p = 5, n_in = 10), H = 20, threads 1,2, both precisions
#include <Eigen/Core>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "lbmpc/lstm.hpp"
#include "lbmpc/lstm_kernels.hpp"
#include "lbmpc/worker_team.hpp"

#if defined(__AVX2__)
#include <immintrin.h>
#endif

namespace {

using Clock = std::chrono::steady_clock;
using Packet = Eigen::internal::packet_traits<float>::type;
constexpr int kPacket = static_cast<int>(sizeof(Packet) / sizeof(float));

double seconds_since(Clock::time_point start) { return std::chrono::duration<double>(Clock::now() - start).count(); }

struct Timing {
  double best = 0, median = 0, p90 = 0;  // [s per call]
};

template <typename Call>
Timing time_calls(Call&& call, int repetitions) {
  std::vector<double> t;
  for (int r = 0; r < repetitions; ++r) {
    const auto start = Clock::now();
    call();
    t.push_back(seconds_since(start));
  }
  std::sort(t.begin(), t.end());
  return {t.front(), t[t.size() / 2], t[t.size() * 9 / 10]};
}

// Runs `work(part)` on `threads` threads at once (part 0 on the caller, the others on a WorkerTeam) and returns the
// best wall time of `repetitions` [s].
double best_parallel_seconds(lbmpc::WorkerTeam& team, void (*work)(void*, int), void* context, int repetitions) {
  double best = 1e30;
  for (int r = 0; r < repetitions; ++r) {
    const auto start = Clock::now();
    team.run(work, context, team.threads());
    best = std::min(best, seconds_since(start));
  }
  return best;
}

// ---- the machine ----------------------------------------------------------------------------------------------

// Clock rate from a chain of dependent integer additions (one per cycle) [Hz].
double clock_hz() {
  double best = 1e30;
  const long n = 20'000'000;
  for (int r = 0; r < 15; ++r) {
    long x = 0;
    const auto start = Clock::now();
    for (long i = 0; i < n; ++i) {
#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
      asm volatile("add $1, %0" : "+r"(x));
#else
      x = x + 1;
#endif
    }
    best = std::min(best, seconds_since(start));
  }
  return n / best;
}

// Float32 multiply-adds per second of one thread: 12 independent FMA chains of packets.
struct FmaWork {
  long iterations = 0;
  std::atomic<float> sink{0.0f};
};
void fma_work(void* context, int) {
  using namespace Eigen::internal;
  FmaWork& w = *static_cast<FmaWork*>(context);
  Packet acc[12];
  for (int i = 0; i < 12; ++i) acc[i] = pset1<Packet>(0.001f * static_cast<float>(i));
  const Packet a = pset1<Packet>(0.999f), b = pset1<Packet>(1e-4f);
  for (long n = 0; n < w.iterations; ++n) {
    for (int i = 0; i < 12; ++i) acc[i] = pmadd(acc[i], a, b);
  }
  Packet sum = acc[0];
  for (int i = 1; i < 12; ++i) sum = padd(sum, acc[i]);
  w.sink.store(predux(sum), std::memory_order_relaxed);
}

#if defined(__AVX2__)
// Integer multiply-adds per second of one thread with AVX2 int8 dot products (no VNNI): u8 x s8 -> pairs summed in
// int16 (vpmaddubsw), widened to int32 by a multiply-add with ones (vpmaddwd), accumulated (vpaddd); 6 chains, each
// with its own operand (re-read from a register every iteration, so the products stay in the loop).
struct Int8Work {
  long iterations = 0;
  std::atomic<int> sink{0};
};
void int8_work(void* context, int) {
  Int8Work& w = *static_cast<Int8Work*>(context);
  constexpr int kChains = 6;
  __m256i acc[kChains], a[kChains];
  for (int i = 0; i < kChains; ++i) {
    acc[i] = _mm256_set1_epi32(i);
    a[i] = _mm256_set1_epi8(static_cast<char>(3 + i));
  }
  const __m256i b = _mm256_set1_epi8(-2), ones = _mm256_set1_epi16(1);
  for (long n = 0; n < w.iterations; ++n) {
    for (int i = 0; i < kChains; ++i) {
      asm volatile("" : "+x"(a[i]));
      acc[i] = _mm256_add_epi32(acc[i], _mm256_madd_epi16(_mm256_maddubs_epi16(a[i], b), ones));
    }
  }
  __m256i sum = acc[0];
  for (int i = 1; i < kChains; ++i) sum = _mm256_add_epi32(sum, acc[i]);
  w.sink.store(_mm256_extract_epi32(sum, 0), std::memory_order_relaxed);
}
#endif

// Bytes per second of reading `bytes`, split between the team's threads (each its share, again and again).
struct ReadWork {
  const float* data = nullptr;
  Eigen::Index floats = 0;
  int parts = 1, passes = 1;
  std::atomic<float> sink{0.0f};
};
void read_work(void* context, int part) {
  ReadWork& w = *static_cast<ReadWork*>(context);
  const Eigen::Index begin = w.floats * part / w.parts, end = w.floats * (part + 1) / w.parts;
  float sum = 0.0f;
  for (int pass = 0; pass < w.passes; ++pass) {
    sum += Eigen::Map<const Eigen::ArrayXf>(w.data + begin, end - begin).sum();
  }
  w.sink.store(sum, std::memory_order_relaxed);
}

double read_bandwidth(lbmpc::WorkerTeam& team, std::size_t bytes) {
  const Eigen::ArrayXf buffer = Eigen::ArrayXf::Constant(static_cast<Eigen::Index>(bytes / sizeof(float)), 1e-3f);
  ReadWork w;
  w.data = buffer.data();
  w.floats = buffer.size();
  w.parts = team.threads();
  w.passes = std::max(1, static_cast<int>((std::size_t{32} << 20) / bytes));
  return static_cast<double>(bytes) * w.passes / best_parallel_seconds(team, &read_work, &w, 25);
}

// ---- the LSTM ---------------------------------------------------------------------------------------------------

struct Case {
  std::string name;
  std::shared_ptr<const lbmpc::LstmModel> model;
};

std::vector<std::string> split(const std::string& list) {
  std::vector<std::string> items;
  std::stringstream s(list);
  for (std::string item; std::getline(s, item, ',');) items.push_back(item);
  return items;
}

// One pass's phases replayed without their synchronization: every stage's work of every layer (horizon_stages:
// layer 0 projects the stage's row once, a later layer each window's input; the recurrent products) with the
// model's weights in `precision`, on `team`'s threads, each its share of the unit groups as LstmWorkspace splits
// them, all stages back to back with no barrier between them. `with_cells`: also the bias copies and cell updates of
// LstmWorkspace's phases, the steps of LstmWorkspace::run_phase (keep the two alike), so that only the barriers,
// the heads and the row normalization are missing; otherwise the gate products alone. Best wall time of
// `repetitions` [s].
struct Replay {
  std::vector<lbmpc::lstm_kernels::GatePanels> input, recurrent;
  std::vector<lbmpc::LstmModel::HorizonStage> stages;
  bool with_cells = false;
  Eigen::MatrixXf x;
  std::vector<const float*> columns;
  Eigen::VectorXf bias;
  std::vector<Eigen::MatrixXf> gates, cell, hidden;  // one each per thread
  int groups = 0, share = 0;                         // unit groups, groups per thread
};
void replay_work(void* context, int part) {
  using lbmpc::lstm_kernels::update_cell;
  Replay& g = *static_cast<Replay*>(context);
  const int first = part * g.share, count = std::min(g.groups, first + g.share) - first;
  if (count <= 0) return;
  const auto t = static_cast<std::size_t>(part);
  Eigen::MatrixXf& gates = g.gates[t];
  constexpr int group_rows = 4 * kPacket;
  const int rows = count * group_rows;
  float* out = gates.data() + static_cast<Eigen::Index>(first) * group_rows;
  for (const lbmpc::LstmModel::HorizonStage& s : g.stages) {
    for (std::size_t l = 0; l < g.input.size(); ++l) {
      const int projected = l == 0 ? 1 : s.columns;
      if (g.with_cells) {
        for (int c = 0; c < projected; ++c) {
          std::copy_n(g.bias.data() + first * group_rows, rows, out + c * gates.rows());
        }
      }
      g.input[l].accumulate(first, count, g.columns.data(), projected, out, gates.rows());
      if (g.with_cells) {
        for (int c = projected; c < s.columns; ++c) std::copy_n(out, rows, out + c * gates.rows());
      }
      if (s.recurrent > 0) g.recurrent[l].accumulate(first, count, g.columns.data(), s.recurrent, out, gates.rows());
      if (!g.with_cells) continue;
      for (int c = 0; c < s.columns; ++c) {
        for (int j = first; j < first + count; ++j) {
          update_cell(gates.col(c).data() + j * group_rows, c >= s.recurrent, g.cell[t].col(c).data() + j * kPacket,
                      g.hidden[t].col(c).data() + j * kPacket);
        }
      }
    }
  }
}
double replay_seconds(lbmpc::WorkerTeam& team, const lbmpc::LstmParameters& parameters, lbmpc::LstmPrecision precision,
                      std::vector<lbmpc::LstmModel::HorizonStage> stages, bool with_cells, int repetitions) {
  Replay g;
  const int hidden = parameters.meta.hidden, padded = (hidden + kPacket - 1) / kPacket * kPacket;
  for (std::size_t l = 0; l < parameters.weight_ih.size(); ++l) {
    g.input.emplace_back(parameters.weight_ih[l], hidden, padded, precision);
    g.recurrent.emplace_back(parameters.weight_hh[l], hidden, padded, precision);
  }
  g.stages = std::move(stages);
  g.with_cells = with_cells;
  const int window = parameters.meta.window;  // at most p windows per stage
  g.x = Eigen::MatrixXf::Random(std::max(hidden, parameters.meta.n_in), window) * 1e-3f;
  for (int c = 0; c < window; ++c) g.columns.push_back(g.x.col(c).data());
  g.bias = Eigen::VectorXf::Random(4 * padded) * 1e-3f;
  const auto threads = static_cast<std::size_t>(team.threads());
  g.gates.assign(threads, Eigen::MatrixXf::Zero(4 * padded, window));
  g.cell.assign(threads, Eigen::MatrixXf::Zero(padded, window));
  g.hidden.assign(threads, Eigen::MatrixXf::Zero(padded, window));
  g.groups = padded / kPacket;
  g.share = (g.groups + team.threads() - 1) / team.threads();
  for (int k = 0; k < 3; ++k) team.run(&replay_work, &g, team.threads());
  const double seconds = best_parallel_seconds(team, &replay_work, &g, repetitions);
  for (std::size_t t = 0; t < threads; ++t) {
    if (!g.gates[t].allFinite() || !g.hidden[t].allFinite()) {
      throw std::runtime_error("lstm_latency: the replayed pass is not finite");
    }
  }
  return seconds;
}

}  // namespace

int main(int argc, char** argv) {
  int horizon = 20;
  std::vector<int> thread_counts = {1, 2};
  std::vector<lbmpc::LstmPrecision> precisions = {lbmpc::LstmPrecision::float32, lbmpc::LstmPrecision::bfloat16};
  std::vector<std::string> files;
  try {
    for (int i = 1; i < argc; ++i) {
      const std::string arg = argv[i];
      if ((arg == "--horizon" || arg == "--threads" || arg == "--precision") && i + 1 < argc) {
        const std::string value = argv[++i];
        if (arg == "--horizon") horizon = std::stoi(value);
        if (arg == "--threads") {
          thread_counts.clear();
          for (const std::string& t : split(value)) thread_counts.push_back(std::stoi(t));
        }
        if (arg == "--precision") {
          precisions.clear();
          for (const std::string& p : split(value)) precisions.push_back(lbmpc::parse_precision(p, "--precision"));
        }
      } else if (arg.rfind("--", 0) == 0) {
        std::fprintf(stderr, "usage: lstm_latency [--horizon H] [--threads 1,2] [--precision float32,bfloat16] "
                             "[MODEL.safetensors ...]\n");
        return 2;
      } else {
        files.push_back(arg);
      }
    }
    if (horizon < 1) throw std::invalid_argument("--horizon: expected >= 1");
  } catch (const std::exception& e) {
    std::fprintf(stderr, "lstm_latency: %s\n", e.what());
    return 2;
  }
  std::vector<lbmpc::LstmParameters> parameters;
  std::vector<std::string> names;
  if (!files.empty()) {
    for (const std::string& f : files) {
      parameters.push_back(lbmpc::LstmParameters::read(f));
      names.push_back(f);
    }
  } else {
    for (int hidden : {64, 512}) {
      lbmpc::LstmMetadata meta;
      meta.feature_set = "paper";
      meta.nx = 8;  // n_in = 10
      meta.window = 5;
      meta.hidden = hidden;
      meta.layers = 2;
      parameters.push_back(lbmpc::LstmParameters::random(meta, 1, 1e-3));
      names.push_back("random");
    }
  }
  const int max_threads = *std::max_element(thread_counts.begin(), thread_counts.end());

  // The machine: clock, FMA rate per core, read bandwidths per thread count.
  const double hz = clock_hz();
  FmaWork fma;
  fma.iterations = 2'000'000;
  // Per core, with 1 .. max_threads cores running it at once (two busy cores run at a lower clock than one): the
  // MAC bound of a pass on T threads uses the rate with T busy. The best of three rounds over T, so that another
  // process that holds a core for a while cannot halve a rate (and double a bound).
  std::vector<double> fma_rate_busy(static_cast<std::size_t>(max_threads) + 1, 0.0);
  for (int round = 0; round < 3; ++round) {
    for (int t = 1; t <= max_threads; ++t) {
      lbmpc::WorkerTeam team(t);
      double& rate = fma_rate_busy[static_cast<std::size_t>(t)];
      rate = std::max(rate, 12.0 * kPacket * fma.iterations / best_parallel_seconds(team, &fma_work, &fma, 15));
    }
  }
  const double fma_rate = fma_rate_busy[1];
  double int8_rate = 0.0;
#if defined(__AVX2__)
  {
    lbmpc::WorkerTeam one(1);
    Int8Work int8;
    int8.iterations = 2'000'000;
    int8_rate = 6.0 * 32 * int8.iterations / best_parallel_seconds(one, &int8_work, &int8, 15);
  }
#endif
  std::printf("{\n  \"machine\": {\"clock_GHz\": %.2f, \"simd_floats\": %d, \"fma_GMACps_per_core\": %.1f, "
              "\"fma_per_cycle\": %.2f, \"int8_dot_GMACps_per_core\": %.1f,\n",
              hz / 1e9, kPacket, fma_rate / 1e9, fma_rate / hz / kPacket, int8_rate / 1e9);
  std::printf("    \"fma_GMACps_per_core_all_busy\": {");
  for (int t = 1; t <= max_threads; ++t) {
    std::printf("%s\"%d threads\": %.1f", t > 1 ? ", " : "", t, fma_rate_busy[static_cast<std::size_t>(t)] / 1e9);
  }
  std::printf("},\n");
  std::printf("    \"read_GBps\": {");
  const std::vector<std::size_t> sizes = {std::size_t{256} << 10, std::size_t{2} << 20, std::size_t{6} << 20,
                                          std::size_t{64} << 20};
  for (int t = 1; t <= max_threads; ++t) {
    lbmpc::WorkerTeam team(t);
    std::printf("%s\"%d threads\": {", t > 1 ? ", " : "", t);
    for (std::size_t s = 0; s < sizes.size(); ++s) {
      std::printf("%s\"%zu KiB\": %.1f", s ? ", " : "", sizes[s] >> 10, read_bandwidth(team, sizes[s]) / 1e9);
    }
    std::printf("}");
  }
  std::printf("}},\n");
  // The gate kernel alone (one thread): W x for 1 .. 5 columns over one 2048 x 512 gate matrix (a 512-unit layer's
  // W_hh), as a fraction of the FMA peak of one core.
  std::printf("  \"gate_kernel_peak_fraction\": {\"matrix\": \"2048 x 512\"");
  for (const lbmpc::LstmPrecision precision : precisions) {
    const int units = 512, depth = 512;
    const Eigen::MatrixXf w = Eigen::MatrixXf::Random(4 * units, depth);
    const lbmpc::lstm_kernels::GatePanels panels(w, units, units, precision);
    const Eigen::MatrixXf x = Eigen::MatrixXf::Random(depth, 5);
    Eigen::MatrixXf gates = Eigen::MatrixXf::Zero(4 * units, 5);
    const float* columns[5];
    for (int c = 0; c < 5; ++c) columns[c] = x.col(c).data();
    std::printf(", \"%s\": [", lbmpc::precision_name(precision));
    for (int n = 1; n <= 5; ++n) {
      const auto product = [&] { panels.accumulate(0, units / kPacket, columns, n, gates.data(), gates.rows()); };
      for (int k = 0; k < 20; ++k) product();
      const double seconds = time_calls(product, 301).median;
      std::printf("%s%.2f", n > 1 ? ", " : "", 4.0 * units * depth * n / seconds / fma_rate);
    }
    std::printf("]");
    if (!gates.allFinite()) return 1;
  }
  std::printf("},\n  \"horizon\": %d,\n  \"runs\": [\n", horizon);

  bool first_run = true;
  for (std::size_t m = 0; m < parameters.size(); ++m) {
    for (const lbmpc::LstmPrecision precision : precisions) {
      const auto model = std::make_shared<const lbmpc::LstmModel>(parameters[m], precision);
      const double bytes = static_cast<double>(model->weight_bytes());
      for (const int threads : thread_counts) {
        lbmpc::LstmWorkspace ws(model, threads);
        lbmpc::WorkerTeam bandwidth_team(threads);
        const double bandwidth = read_bandwidth(bandwidth_team, static_cast<std::size_t>(bytes));
        const int p = model->window(), n_in = model->n_in(), n_out = model->n_out();
        // One window.
        const Eigen::MatrixXd window = Eigen::MatrixXd::Random(p, n_in);
        Eigen::VectorXd out(n_out);
        for (int k = 0; k < 10; ++k) ws.predict_into(window, out);
        const double per_window = time_calls([&] { ws.predict_into(window, out); }, 3).median;
        const int window_repetitions = std::clamp(static_cast<int>(0.5 / per_window), 31, 5000);
        const Timing w = time_calls([&] { ws.predict_into(window, out); }, window_repetitions);
        // One horizon (count = H windows, p + H - 1 stages), outputs fed back into the next row.
        Eigen::MatrixXd rows = Eigen::MatrixXd::Random(p - 1 + horizon, n_in);
        Eigen::MatrixXd outputs(n_out, horizon);
        const auto pass = [&] {
          for (int stage = 0; stage < p - 1 + horizon; ++stage) {
            const int l = ws.predict_horizon_stage(stage, horizon, rows, outputs, 0);
            if (l >= 0 && l + p < rows.rows()) rows.row(l + p).head(n_out) = outputs.col(l).transpose();
          }
        };
        for (int k = 0; k < 3; ++k) pass();
        const int horizon_repetitions = std::clamp(static_cast<int>(1.0 / (horizon * w.median)), 21, 2000);
        const Timing h = time_calls(pass, horizon_repetitions);
        // One sample: a trajectory of finished rows that moves up by one per sample, new horizon rows after them.
        const int history = p - 1, sample_rows = history + horizon;
        Eigen::MatrixXd trajectory = Eigen::MatrixXd::Random(history + 2 * horizon_repetitions + 8, n_in);
        Eigen::MatrixXd sample_in(sample_rows, n_in);
        int shift = 0;
        const auto sample = [&] {
          sample_in.topRows(history) = trajectory.middleRows(shift++ % (trajectory.rows() - history), history);
          sample_in.bottomRows(horizon) = rows.bottomRows(horizon);
          for (int stage = 0; stage < sample_rows; ++stage) {
            const int l = ws.predict_horizon_stage(stage, horizon, sample_in, outputs, history);
            if (l >= 0 && l + p < sample_in.rows()) sample_in.row(l + p).head(n_out) = outputs.col(l).transpose();
          }
        };
        for (int k = 0; k < 3; ++k) sample();
        const long reuses_before = ws.history_reuses();
        const Timing sa = time_calls(sample, horizon_repetitions);
        if (history > 0 && ws.history_reuses() == reuses_before) {
          std::fprintf(stderr, "lstm_latency: the sample pass did not reuse the kept history\n");
          return 1;
        }
        // Bounds: a window reads each W_ih once and each W_hh p - 1 times (zero first state), a horizon stage every
        // weight once; multiply-adds at the FMA rate of every thread.
        const double recurrent_bytes = static_cast<double>(model->recurrent_weight_bytes());
        const double window_bytes_bound = (bytes + (p - 2) * recurrent_bytes) / bandwidth;
        const double horizon_bytes_bound = (p - 1 + horizon) * bytes / bandwidth;
        const double core_rate = threads * fma_rate_busy[static_cast<std::size_t>(threads)];
        const double window_mac_bound = static_cast<double>(model->horizon_multiply_adds(1)) / core_rate;
        const double horizon_mac_bound =
            static_cast<double>(model->horizon_multiply_adds(horizon)) / core_rate;
        const double sample_bytes_bound = (1 + horizon + p - 1 - history) * bytes / bandwidth;  // push + stages
        const double sample_mac_bound =
            static_cast<double>(model->horizon_multiply_adds(horizon, history)) / core_rate;
        lbmpc::WorkerTeam replay_team(threads);
        const auto stages = model->horizon_stages(horizon, history);
        const double sample_gate_products =
            replay_seconds(replay_team, parameters[m], precision, stages, false, horizon_repetitions);
        const double sample_without_barriers =
            replay_seconds(replay_team, parameters[m], precision, stages, true, horizon_repetitions);
        std::printf("%s    {\"model\": \"%s\", \"hidden\": %d, \"layers\": %d, \"window\": %d, \"n_in\": %d, "
                    "\"precision\": \"%s\", \"threads\": %d, \"weight_bytes\": %.0f, \"bandwidth_GBps\": %.1f,\n",
                    first_run ? "" : ",\n", names[m].c_str(), model->hidden(), model->layers(), p, n_in,
                    lbmpc::precision_name(precision), threads, bytes, bandwidth / 1e9);
        std::printf("     \"window_us\": {\"best\": %.1f, \"median\": %.1f, \"bytes_bound\": %.1f, \"mac_bound\": %.1f},\n",
                    w.best * 1e6, w.median * 1e6, window_bytes_bound * 1e6, window_mac_bound * 1e6);
        std::printf("     \"horizon_us\": {\"best\": %.0f, \"median\": %.0f, \"p90\": %.0f, \"bytes_bound\": %.0f, "
                    "\"mac_bound\": %.0f, \"median_over_mac_bound\": %.2f, \"checksum\": %.6g},\n",
                    h.best * 1e6, h.median * 1e6, h.p90 * 1e6, horizon_bytes_bound * 1e6, horizon_mac_bound * 1e6,
                    h.median / horizon_mac_bound, outputs.sum() + out.sum());
        std::printf("     \"sample_us\": {\"best\": %.0f, \"median\": %.0f, \"p90\": %.0f, \"bytes_bound\": %.0f, "
                    "\"mac_bound\": %.0f, \"median_over_mac_bound\": %.2f, \"gate_products_alone\": %.0f, "
                    "\"without_barriers\": %.0f, \"gate_products_alone_over_mac_bound\": %.2f}}",
                    sa.best * 1e6, sa.median * 1e6, sa.p90 * 1e6, sample_bytes_bound * 1e6, sample_mac_bound * 1e6,
                    sa.median / sample_mac_bound, sample_gate_products * 1e6, sample_without_barriers * 1e6,
                    sample_gate_products / sample_mac_bound);
        std::fflush(stdout);
        first_run = false;
      }
    }
  }
  std::printf("\n  ]\n}\n");
  return 0;
}
