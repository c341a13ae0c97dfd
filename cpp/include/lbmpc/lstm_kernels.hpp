#pragma once
// The LSTM's one gate kernel and its weight layout, for every precision and SIMD width.
//
// Layout. The hidden units are taken in groups of P = kGroupUnits (one SIMD packet of floats); H is padded to whole
// groups (padding units have zero weights and bias, so their state stays exactly zero). A group's 4P gate rows are
// two panels of 2P rows, [i, f] and [g, o] (PyTorch's gate order), each stored column after column: for every
// input k, its 2P weights, so that one panel is one contiguous stream and one group's gates are four packets.
//
// Kernel. GatePanels::accumulate adds W x for up to kMaxColumns columns x at once (the windows of a wavefront
// stage): every weight is loaded once and used for all columns, with the accumulators (2 packets per column and
// panel) in registers; one or two columns take several panels at once, three or four columns (on AVX2) three half
// panels, so that every call has enough accumulators to cover the FMA latency. Each row's sum runs over the inputs
// in order whatever the batching, so a column's result does not depend on the other columns or on how the units
// are split between threads.
//
// Precision. float32, or bfloat16 (the top 16 bits of the float, rounded to nearest even at load): half the bytes,
// converted to float32 in registers (two integer unpacks per 2P weights), products and sums in float32.
#include "lbmpc/eigen_abi.hpp"
#include <Eigen/Core>
#include <cstdint>
#include <cstring>
#include <memory>
#include <string>

#if defined(__SSE2__)
#include <immintrin.h>
#endif

namespace lbmpc {

/// Storage of the LSTM gate weight matrices (W_ih, W_hh of every layer), chosen at load. Products and sums are
/// float32 whatever the choice; biases, head and normalization stay float32 / double.
enum class LstmPrecision {
  float32,   ///< the exported weights as they are (PyTorch parity 1e-5)
  bfloat16,  ///< rounded to nearest bfloat16 (8 significant bits): half the bytes, relative weight error <= 2^-9
};

/// The precision Lstm::load (C++ and Python) uses unless told: the fastest that keeps the predictions (issue 11:
/// one-step change <= 1 % of the residual's spread on the test windows, tip RMSE of the reproduction within 2 %).
/// Measured on the paper's 2 x 512 model (level 0.2, seed 0): one-step change <= 0.034 % of the spread
/// (python -m lbmpc.lstm_precision), LB-MPC tip RMSE 3.5567 vs 3.5565 mm (default circle), 3.6435 vs 3.6436 mm
/// (held-out figure eight).
constexpr LstmPrecision kDefaultLstmPrecision = LstmPrecision::bfloat16;

/// "float32" or "bfloat16".
const char* precision_name(LstmPrecision precision);
/// The precision named `name`; std::invalid_argument naming `field`, the known names and `name` otherwise.
LstmPrecision parse_precision(const std::string& name, const char* field = "precision");

namespace lstm_kernels {

using Packet = Eigen::internal::packet_traits<float>::type;
constexpr int kGroupUnits = static_cast<int>(sizeof(Packet) / sizeof(float));  ///< P, units per group
constexpr int kPanelRows = 2 * kGroupUnits;                                        ///< rows of one panel
/// Columns per kernel call: 2 accumulator packets per column, plus 2 weight packets and a broadcast, in registers.
constexpr int kMaxColumns = kGroupUnits >= 16 ? 8 : 5;

/// float32 -> bfloat16 bits, rounded to nearest even (the value must be finite; std::invalid_argument if its
/// rounding overflows).
std::uint16_t to_bfloat16(float value);
/// bfloat16 bits -> float32 (exact).
inline float from_bfloat16(std::uint16_t bits) {
  const std::uint32_t word = static_cast<std::uint32_t>(bits) << 16;
  float value;
  std::memcpy(&value, &word, sizeof(value));
  return value;
}

// bfloat16 -> float32 of one panel column (2P values) into two packets by interleaving zeros below each value:
// with SIMD the integer unpack instructions work within 128-bit lanes, so the values are stored in the order they
// produce (storage_row). Without a suitable instruction set, a scalar conversion in plain row order.
#if defined(__AVX512BW__) && defined(EIGEN_VECTORIZE_AVX512)
constexpr bool kInterleavedBfloat16 = true;
inline void load_bfloat16_pair(const std::uint16_t* p, Packet& low, Packet& high) {
  const __m512i v = _mm512_loadu_si512(p), zero = _mm512_setzero_si512();
  low = _mm512_castsi512_ps(_mm512_unpacklo_epi16(zero, v));
  high = _mm512_castsi512_ps(_mm512_unpackhi_epi16(zero, v));
}
#elif defined(__AVX2__) && defined(EIGEN_VECTORIZE_AVX) && !defined(EIGEN_VECTORIZE_AVX512)
constexpr bool kInterleavedBfloat16 = true;
inline void load_bfloat16_pair(const std::uint16_t* p, Packet& low, Packet& high) {
  const __m256i v = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p)), zero = _mm256_setzero_si256();
  low = _mm256_castsi256_ps(_mm256_unpacklo_epi16(zero, v));
  high = _mm256_castsi256_ps(_mm256_unpackhi_epi16(zero, v));
}
#elif defined(__SSE2__) && defined(EIGEN_VECTORIZE_SSE) && !defined(EIGEN_VECTORIZE_AVX)
constexpr bool kInterleavedBfloat16 = true;
inline void load_bfloat16_pair(const std::uint16_t* p, Packet& low, Packet& high) {
  const __m128i v = _mm_loadu_si128(reinterpret_cast<const __m128i*>(p)), zero = _mm_setzero_si128();
  low = _mm_castsi128_ps(_mm_unpacklo_epi16(zero, v));
  high = _mm_castsi128_ps(_mm_unpackhi_epi16(zero, v));
}
#else
constexpr bool kInterleavedBfloat16 = false;
inline void load_bfloat16_pair(const std::uint16_t* p, Packet& low, Packet& high) {
  alignas(64) float values[kPanelRows];
  for (int i = 0; i < kPanelRows; ++i) values[i] = from_bfloat16(p[i]);
  low = Eigen::internal::pload<Packet>(values);
  high = Eigen::internal::pload<Packet>(values + kGroupUnits);
}
#endif

/// The panel row (0 .. 2P-1) whose weight is stored at position i of a panel column, for `precision`.
inline int storage_row(LstmPrecision precision, int i) {
  if (precision == LstmPrecision::float32 || !kInterleavedBfloat16) return i;
  // Unpacking 128-bit lane `lane` (8 values) gives values 0..3 to the low packet, 4..7 to the high one.
  const int lane = i / 8, half = (i % 8) / 4, j = i % 4;
  return half * kGroupUnits + lane * 4 + j;
}

/// Memory with the alignment of a cache line.
struct AlignedFree {
  void operator()(void* p) const;
};
void* allocate_aligned(std::size_t bytes);

/// One gate matrix (4H x depth, PyTorch row order) in unit-group panels, in one precision.
class GatePanels {
 public:
  GatePanels() = default;
  /// Packs `matrix` (4 hidden rows); `padded_hidden` >= hidden, a multiple of kGroupUnits.
  GatePanels(const Eigen::MatrixXf& matrix, int hidden, int padded_hidden, LstmPrecision precision);
  GatePanels(GatePanels&&) noexcept = default;
  GatePanels& operator=(GatePanels&&) noexcept = default;

  LstmPrecision precision() const { return precision_; }
  Eigen::Index depth() const { return depth_; }
  int groups() const { return groups_; }
  std::int64_t bytes() const;  ///< storage [bytes]
  /// The matrix back in PyTorch row order (hidden rows per gate), the stored values converted to float.
  Eigen::MatrixXf unpack(int hidden) const;

  /// gates (columns of 4P x groups rows, column c at gates + c * gate_stride, unit-group order from first_group on)
  /// += W x_c over the rows of groups first_group .. first_group+groups-1, for the columns x[0 .. columns-1] (depth
  /// floats each).
  void accumulate(int first_group, int groups, const float* const* x, int columns, float* gates,
                  Eigen::Index gate_stride) const;

 private:
  using Accumulate = void (*)(const void* first_panel, Eigen::Index panel_values, int count, Eigen::Index depth,
                              const float* const* x, int columns, float* out, Eigen::Index out_stride);
  LstmPrecision precision_ = LstmPrecision::float32;
  Eigen::Index depth_ = 0;
  int groups_ = 0;
  std::size_t value_bytes_ = 4;
  std::unique_ptr<unsigned char[], AlignedFree> values_;
  Accumulate accumulate_ = nullptr;  ///< the kernel for the precision, chosen at construction
};

/// The LSTM cell for one unit group and one column: gates (4P pre-activations [i, f, g, o] of the group) ->
/// c = f c + i g (cell, P floats, in place; zero_state: c starts at 0), h = o tanh(c) (hidden, P floats).
void update_cell(const float* gates, bool zero_state, float* cell, float* hidden);

}  // namespace lstm_kernels
}  // namespace lbmpc
