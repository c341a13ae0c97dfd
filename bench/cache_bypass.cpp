// Can a core stream a large model's weights without evicting the controller's working set from its L2?
// Streams 12.7 MB (the float32 weights of the 2-layer hidden-512 LSTM) once per repetition, with plain loads, with
// non-temporal prefetches (prefetchnta) ahead of the loads, or with each line demoted to L3 (cldemote) after use;
// then times a dependent walk over a 512 KiB "working set" (every line once, random order) that was warm before the
// stream. Prints JSON: stream bandwidth and working-set walk time per method (medians), and the walk time with
// no stream in between (warm).
// Usage: cache_bypass [repetitions, default 15]
#include <immintrin.h>

#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <numeric>
#include <random>
#include <string>
#include <vector>

namespace {

constexpr std::size_t kLine = 64, kFloatsPerLine = kLine / sizeof(float);
constexpr std::size_t kStreamBytes = 12700000 / kLine * kLine;
constexpr std::size_t kWorkingSetBytes = 512 * 1024;

volatile float float_sink = 0.0f;
volatile std::size_t index_sink = 0;

enum class Method { plain, nta_prefetch_2k, nta_prefetch_8k, demote_after_use, none };

const char* name(Method m) {
  switch (m) {
    case Method::plain: return "plain_loads";
    case Method::nta_prefetch_2k: return "prefetchnta_2KiB_ahead";
    case Method::nta_prefetch_8k: return "prefetchnta_8KiB_ahead";
    case Method::demote_after_use: return "cldemote_after_use";
    case Method::none: return "no_stream";
  }
  return "";
}

using LineOfFloats = Eigen::Array<float, kFloatsPerLine, 1>;

// Sum of the stream, one cache line (one vector add) per iteration; `ahead` > 0: prefetchnta that many bytes ahead.
float stream(const float* data, std::size_t floats, std::size_t ahead) {
  LineOfFloats sum = LineOfFloats::Zero();
  for (std::size_t i = 0; i < floats; i += kFloatsPerLine) {
    if (ahead > 0) _mm_prefetch(reinterpret_cast<const char*>(data + i) + ahead, _MM_HINT_NTA);
    sum += Eigen::Map<const LineOfFloats>(data + i);
  }
  return sum.sum();
}

// The same, demoting each line to the shared L3 once read (16 lines behind the loads, so the load has completed).
__attribute__((target("cldemote"))) float stream_demoting(float* data, std::size_t floats) {
  constexpr std::size_t lag = 16 * kFloatsPerLine;
  LineOfFloats sum = LineOfFloats::Zero();
  for (std::size_t i = 0; i < floats; i += kFloatsPerLine) {
    sum += Eigen::Map<const LineOfFloats>(data + i);
    if (i >= lag) _cldemote(data + i - lag);
  }
  return sum.sum();
}

// Follows the cycle through every line of the working set (the next index is stored in the line).
std::size_t walk(const std::vector<std::size_t>& next) {
  std::size_t at = 0;
  for (std::size_t n = 0; n < next.size() / (kLine / sizeof(std::size_t)); ++n) at = next[at];
  return at;
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  const int repetitions = argc > 1 ? std::atoi(argv[1]) : 15;
  if (repetitions < 1) {
    std::fprintf(stderr, "cache_bypass: repetitions must be an integer >= 1, got '%s'\n", argv[1]);
    return 2;
  }
  const std::size_t floats = kStreamBytes / sizeof(float);
  float* weights = static_cast<float*>(std::aligned_alloc(kLine, kStreamBytes + 16 * 1024));
  std::fill(weights, weights + floats + 16 * 1024 / sizeof(float), 1e-3f);
  // One random cycle through the working set's lines (seeded).
  const std::size_t lines = kWorkingSetBytes / kLine, per_line = kLine / sizeof(std::size_t);
  std::vector<std::size_t> order(lines);
  std::iota(order.begin(), order.end(), std::size_t{0});
  std::shuffle(order.begin(), order.end(), std::mt19937_64(7));
  std::vector<std::size_t> next(kWorkingSetBytes / sizeof(std::size_t), 0);
  for (std::size_t i = 0; i < lines; ++i) next[order[i] * per_line] = order[(i + 1) % lines] * per_line;

  std::printf("{\n  \"stream_bytes\": %zu, \"working_set_bytes\": %zu, \"repetitions\": %d,\n  \"methods\": [\n",
              kStreamBytes, kWorkingSetBytes, repetitions);
  const Method methods[] = {Method::none, Method::plain, Method::nta_prefetch_2k, Method::nta_prefetch_8k,
                            Method::demote_after_use};
  for (std::size_t m = 0; m < std::size(methods); ++m) {
    std::vector<double> stream_us, walk_us;
    for (int r = 0; r < repetitions; ++r) {
      index_sink = walk(next);  // warm the working set
      const auto t0 = std::chrono::steady_clock::now();
      switch (methods[m]) {
        case Method::plain: float_sink = stream(weights, floats, 0); break;
        case Method::nta_prefetch_2k: float_sink = stream(weights, floats, 2048); break;
        case Method::nta_prefetch_8k: float_sink = stream(weights, floats, 8192); break;
        case Method::demote_after_use: float_sink = stream_demoting(weights, floats); break;
        case Method::none: break;
      }
      const auto t1 = std::chrono::steady_clock::now();
      index_sink = walk(next);
      const auto t2 = std::chrono::steady_clock::now();
      stream_us.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count());
      walk_us.push_back(std::chrono::duration<double, std::micro>(t2 - t1).count());
    }
    const double s = median(stream_us);
    std::printf("    {\"method\": \"%s\", \"stream_us\": %.1f, \"stream_GB_per_s\": %.1f, \"working_set_walk_us\": %.1f}%s\n",
                name(methods[m]), s, methods[m] == Method::none ? 0.0 : kStreamBytes / s / 1e3, median(walk_us),
                m + 1 == std::size(methods) ? "" : ",");
  }
  std::printf("  ]\n}\n");
  std::free(weights);
  return 0;
}
