// Latency of one window prediction of lbmpc::Lstm (predict_into, one thread), against the weight-streaming bound:
// the bytes that must be read per window divided by the read bandwidth this machine measures on buffers far
// beyond L2 (the fastest of 4, 16 and 64 MiB buffers; 512 MiB, DRAM, is printed too). Times and bandwidths are the
// best of many short blocks (the machine is shared); medians are printed beside them. Prints one JSON object.
//
//   lstm_latency                          random models: hidden 64 and 512, 2 layers, p = 5, n_in = 10
//   lstm_latency MODEL.safetensors ...    the given model files instead (bench/lstm_vs_torch.py uses this)
// GCC 12 false positive in its AVX-512 intrinsics under Eigen's vectorized reductions (GCC bug 105593).
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ == 12
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#endif
#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <string>
#include <vector>

#include "lbmpc/lstm.hpp"

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

struct Timing {
  double best = 0;    // fastest block [s per call]: the machine without interference (shared, 2 vCPUs)
  double median = 0;  // median block [s per call]
};

// Mean time per call of `calls` consecutive calls, over `blocks` blocks.
template <typename Call>
Timing time_per_call(Call&& call, int blocks, int calls) {
  std::vector<double> per_call;
  for (int b = 0; b < blocks; ++b) {
    const auto start = Clock::now();
    for (int c = 0; c < calls; ++c) call();
    per_call.push_back(seconds_since(start) / calls);
  }
  std::sort(per_call.begin(), per_call.end());
  return {per_call.front(), per_call[per_call.size() / 2]};
}

// Read bandwidth of a float buffer of `bytes`, read again and again (vectorized sum), best block [bytes/s].
double read_bandwidth(std::size_t bytes) {
  const Eigen::Index n = static_cast<Eigen::Index>(bytes / sizeof(float));
  Eigen::ArrayXf buffer = Eigen::ArrayXf::LinSpaced(n, 0.0f, 1.0f);
  volatile float sink = 0.0f;
  const int passes = std::max(1, static_cast<int>((std::size_t{16} << 20) / bytes));
  const Timing t = time_per_call([&] { sink = sink + buffer.sum(); }, 41, passes);
  return static_cast<double>(n) * sizeof(float) / t.best;
}

// Bytes that must come from beyond L2 per window: each layer's input matrix once (one matrix product over the
// window), its recurrent matrix once per step after the first (h_0 = 0), the head once. A recurrent matrix that
// fits in L2 next to the rest of its layer would be read once; reported separately.
struct Traffic {
  double streamed_bytes = 0;  // recurrent matrices re-read per step
  double once_bytes = 0;      // every weight read once per window
};

Traffic window_traffic(const lbmpc::Lstm& lstm) {
  const double h = lstm.hidden(), p = lstm.window(), f = sizeof(float);
  Traffic t;
  for (int l = 0; l < lstm.layers(); ++l) {
    const double in = l == 0 ? lstm.n_in() : h;
    const double input = 4 * h * in * f + 4 * h * f, recurrent = 4 * h * h * f;
    t.streamed_bytes += input + (p - 1) * recurrent;
    t.once_bytes += input + recurrent;
  }
  const double head = (lstm.n_out() * h + lstm.n_out()) * f;
  t.streamed_bytes += head;
  t.once_bytes += head;
  return t;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<lbmpc::Lstm> models;
  std::vector<std::string> names;
  if (argc > 1) {
    for (int k = 1; k < argc; ++k) {
      models.push_back(lbmpc::Lstm::load(argv[k]));
      names.push_back(argv[k]);
    }
  } else {
    for (int hidden : {64, 512}) {
      lbmpc::LstmMetadata meta;
      meta.feature_set = "paper";
      meta.nx = 8;  // n_in = 10
      meta.window = 5;
      meta.hidden = hidden;
      meta.layers = 2;
      models.push_back(lbmpc::Lstm::random(meta, 1));
      names.push_back("random");
    }
  }

  const std::vector<std::size_t> sizes = {std::size_t{4} << 20, std::size_t{16} << 20, std::size_t{64} << 20,
                                          std::size_t{512} << 20};
  std::vector<double> bandwidth;
  for (std::size_t s : sizes) bandwidth.push_back(read_bandwidth(s));
  // The bound uses the fastest read rate seen beyond L2 (4, 16, 64 MiB; 512 MiB is DRAM): the most demanding choice.
  const double bw_bound = *std::max_element(bandwidth.begin(), bandwidth.begin() + 3);

  std::printf("{\n  \"read_bandwidth_GBps\": {");
  for (std::size_t k = 0; k < sizes.size(); ++k) {
    std::printf("%s\"%zu MiB\": %.2f", k ? ", " : "", sizes[k] >> 20, bandwidth[k] / 1e9);
  }
  std::printf("},\n  \"bound_bandwidth_GBps\": %.2f,\n  \"models\": [\n", bw_bound / 1e9);
  for (std::size_t m = 0; m < models.size(); ++m) {
    lbmpc::Lstm& lstm = models[m];
    const Eigen::MatrixXd window = Eigen::MatrixXd::Random(lstm.window(), lstm.n_in());
    Eigen::VectorXd out(lstm.n_out());
    const auto call = [&] { lstm.predict_into(window, out); };
    for (int k = 0; k < 20; ++k) call();  // warm caches
    // Blocks of about 1 ms (short enough to fit between preemptions), about 0.5 s in all.
    const double first = time_per_call(call, 3, 5).median;
    const int calls = std::max(1, static_cast<int>(1e-3 / first));
    const int blocks = std::max(31, static_cast<int>(0.5 / (first * calls)));
    const Timing timing = time_per_call(call, blocks, calls);
    const double t = timing.best;
    const Traffic traffic = window_traffic(lstm);
    const double bound = traffic.streamed_bytes / bw_bound;
    std::printf("    {\"model\": \"%s\", \"hidden\": %d, \"layers\": %d, \"window\": %d, \"n_in\": %d,\n", names[m].c_str(),
                lstm.hidden(), lstm.layers(), lstm.window(), lstm.n_in());
    std::printf("     \"predict_us\": %.3f, \"predict_median_us\": %.3f, \"weight_bytes\": %lld,\n", t * 1e6,
                timing.median * 1e6, static_cast<long long>(lstm.weight_bytes()));
    std::printf("     \"streamed_bytes_per_window\": %.0f,\n", traffic.streamed_bytes);
    std::printf("     \"streaming_bound_us\": %.3f, \"ratio_to_bound\": %.3f, \"weights_once_bound_us\": %.3f,\n",
                bound * 1e6, t / bound, traffic.once_bytes / bw_bound * 1e6);
    std::printf("     \"effective_GBps\": %.2f, \"checksum\": %.6g}%s\n", traffic.streamed_bytes / t / 1e9, out.sum(),
                m + 1 < models.size() ? "," : "");
  }
  std::printf("  ]\n}\n");
  return 0;
}
