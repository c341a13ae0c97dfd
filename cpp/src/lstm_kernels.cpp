#include "lbmpc/lstm_kernels.hpp"

#include <cmath>
#include <cstdlib>
#include <new>
#include <sstream>
#include <stdexcept>

namespace lbmpc {

const char* precision_name(LstmPrecision precision) {
  return precision == LstmPrecision::bfloat16 ? "bfloat16" : "float32";
}

LstmPrecision parse_precision(const std::string& name, const char* field) {
  for (const LstmPrecision p : {LstmPrecision::float32, LstmPrecision::bfloat16}) {
    if (name == precision_name(p)) return p;
  }
  throw std::invalid_argument(std::string(field) + ": expected \"float32\" or \"bfloat16\", got \"" + name + "\"");
}

namespace lstm_kernels {

namespace {

using Eigen::Index;
using namespace Eigen::internal;

// One panel column's 2P weights as two float packets (rows 0..P-1 and P..2P-1).
inline void load_pair(const float* p, Packet& low, Packet& high) {
  low = ploadu<Packet>(p);
  high = ploadu<Packet>(p + kGroupUnits);
}
inline void load_pair(const std::uint16_t* p, Packet& low, Packet& high) { load_bfloat16_pair(p, low, high); }

// out_r(:, c) += W_r x_c for Panels consecutive panels r (panel r at panels + r * panel_values, its 2P output rows
// at out + r * 2P) and Columns columns c (column stride out_stride). Each row's sum runs over k in order whatever
// Panels and Columns; several panels at once give one or two columns enough independent accumulators to keep the
// FMA units busy (their latency is several cycles).
template <typename Weight, int Columns, int Panels>
void accumulate_columns(const Weight* panels, Index panel_values, Index depth, const float* const* x, float* out,
                        Index out_stride) {
  Packet acc[Panels][Columns][2];
  for (int r = 0; r < Panels; ++r) {
    for (int c = 0; c < Columns; ++c) {
      acc[r][c][0] = ploadu<Packet>(out + r * kPanelRows + c * out_stride);
      acc[r][c][1] = ploadu<Packet>(out + r * kPanelRows + c * out_stride + kGroupUnits);
    }
  }
  for (Index k = 0; k < depth; ++k) {
    if constexpr (Panels == 1) {  // each broadcast used at once: 2 Columns accumulators + 4 registers
      Packet low, high;
      load_pair(panels + k * kPanelRows, low, high);
      for (int c = 0; c < Columns; ++c) {
        const Packet xk = pset1<Packet>(x[c][k]);
        acc[0][c][0] = pmadd(low, xk, acc[0][c][0]);
        acc[0][c][1] = pmadd(high, xk, acc[0][c][1]);
      }
    } else {  // the broadcasts shared by the panels
      Packet xk[Columns];
      for (int c = 0; c < Columns; ++c) xk[c] = pset1<Packet>(x[c][k]);
      for (int r = 0; r < Panels; ++r) {
        Packet low, high;
        load_pair(panels + r * panel_values + k * kPanelRows, low, high);
        for (int c = 0; c < Columns; ++c) {
          acc[r][c][0] = pmadd(low, xk[c], acc[r][c][0]);
          acc[r][c][1] = pmadd(high, xk[c], acc[r][c][1]);
        }
      }
    }
  }
  for (int r = 0; r < Panels; ++r) {
    for (int c = 0; c < Columns; ++c) {
      pstoreu(out + r * kPanelRows + c * out_stride, acc[r][c][0]);
      pstoreu(out + r * kPanelRows + c * out_stride + kGroupUnits, acc[r][c][1]);
    }
  }
}

#if defined(__AVX2__) && defined(EIGEN_VECTORIZE_AVX) && !defined(EIGEN_VECTORIZE_AVX512)
// Three or four columns on AVX2. One panel gives them 6 or 8 accumulators, too few to cover the FMA latency, and two
// panels need more than the 16 registers; so these take three half panels (8 of a panel column's 16 values, one
// packet) at once: 9 or 12 accumulators, 3 weight packets and one broadcast. Measured on a 2048 x 512 matrix (Zen 2,
// bfloat16, lstm_latency's gate_kernel_peak_fraction): 0.92-0.94 of the FMA peak for four columns against 0.75 with
// one panel, 0.73 against 0.58 for three.

// Half `half` (0, 1) of a panel column as one packet, and where its lanes live among the panel's 2P output rows:
// float32 keeps rows in order (lanes = rows 8 half .. 8 half + 7); bfloat16 is stored for the unpack of
// load_bfloat16_pair (storage_row), so its lanes 0-3 are rows 4 half .. 4 half + 3, lanes 4-7 rows 8 + 4 half ...
inline Packet load_half(const float* p) { return ploadu<Packet>(p); }
inline Packet load_half(const std::uint16_t* p) {
  const __m256i wide = _mm256_cvtepu16_epi32(_mm_loadu_si128(reinterpret_cast<const __m128i*>(p)));
  return _mm256_castsi256_ps(_mm256_slli_epi32(wide, 16));
}
inline Packet load_rows(const float* panel_rows, int half, const float*) {
  return ploadu<Packet>(panel_rows + 8 * half);
}
inline Packet load_rows(const float* panel_rows, int half, const std::uint16_t*) {
  const __m128 low = _mm_loadu_ps(panel_rows + 4 * half), high = _mm_loadu_ps(panel_rows + 8 + 4 * half);
  return _mm256_insertf128_ps(_mm256_castps128_ps256(low), high, 1);
}
inline void store_rows(float* panel_rows, int half, const float*, Packet value) {
  pstoreu(panel_rows + 8 * half, value);
}
inline void store_rows(float* panel_rows, int half, const std::uint16_t*, Packet value) {
  _mm_storeu_ps(panel_rows + 4 * half, _mm256_castps256_ps128(value));
  _mm_storeu_ps(panel_rows + 8 + 4 * half, _mm256_extractf128_ps(value, 1));
}

// out += W x for the Halves half panels first_half .. first_half + Halves - 1 (half q: panel q / 2, half q % 2) and
// Columns columns; each row's sum over k in order, as in accumulate_columns.
template <typename Weight, int Columns, int Halves>
void accumulate_halves(const Weight* panels, Index panel_values, int first_half, Index depth, const float* const* x,
                       float* out, Index out_stride) {
  const Weight* source[Halves];
  float* rows[Halves];
  int half[Halves];
  Packet acc[Halves][Columns];
#pragma GCC unroll 8
  for (int r = 0; r < Halves; ++r) {
    const int q = first_half + r;
    half[r] = q % 2;
    source[r] = panels + (q / 2) * panel_values + half[r] * kGroupUnits;
    rows[r] = out + (q / 2) * kPanelRows;
#pragma GCC unroll 8
    for (int c = 0; c < Columns; ++c) acc[r][c] = load_rows(rows[r] + c * out_stride, half[r], panels);
  }
  for (Index k = 0; k < depth; ++k) {
    Packet w[Halves];
#pragma GCC unroll 8
    for (int r = 0; r < Halves; ++r) w[r] = load_half(source[r] + k * kPanelRows);
#pragma GCC unroll 8
    for (int c = 0; c < Columns; ++c) {
      const Packet xk = pset1<Packet>(x[c][k]);
#pragma GCC unroll 8
      for (int r = 0; r < Halves; ++r) acc[r][c] = pmadd(w[r], xk, acc[r][c]);
    }
  }
#pragma GCC unroll 8
  for (int r = 0; r < Halves; ++r) {
#pragma GCC unroll 8
    for (int c = 0; c < Columns; ++c) store_rows(rows[r] + c * out_stride, half[r], panels, acc[r][c]);
  }
}

// The 2 count half panels of `count` panels, three at a time.
template <typename Weight, int Columns>
void accumulate_in_halves(const Weight* panels, Index panel_values, int count, Index depth, const float* const* x,
                          float* out, Index out_stride) {
  int q = 0;
  for (; q + 3 <= 2 * count; q += 3) {
    accumulate_halves<Weight, Columns, 3>(panels, panel_values, q, depth, x, out, out_stride);
  }
  for (; q < 2 * count; ++q) accumulate_halves<Weight, Columns, 1>(panels, panel_values, q, depth, x, out, out_stride);
}

// Three or four columns in half panels; false (nothing done) for other column counts.
template <typename Weight>
bool accumulate_three_or_four(const Weight* panels, Index panel_values, int count, Index depth, const float* const* x,
                              int columns, float* out, Index out_stride) {
  if (columns == 3) accumulate_in_halves<Weight, 3>(panels, panel_values, count, depth, x, out, out_stride);
  if (columns == 4) accumulate_in_halves<Weight, 4>(panels, panel_values, count, depth, x, out, out_stride);
  return columns == 3 || columns == 4;
}
#else
template <typename Weight>
bool accumulate_three_or_four(const Weight*, Index, int, Index, const float* const*, int, float*, Index) {
  return false;  // one panel at a time (accumulate_dispatch)
}
#endif

// accumulate_columns for one panel with Columns = columns (1 .. MaxColumns), chosen at run time.
template <typename Weight, int MaxColumns>
void accumulate_dispatch(const Weight* panel, Index panel_values, Index depth, const float* const* x, int columns,
                         float* out, Index out_stride) {
  if (columns == MaxColumns) {
    accumulate_columns<Weight, MaxColumns, 1>(panel, panel_values, depth, x, out, out_stride);
  } else if constexpr (MaxColumns > 1) {
    accumulate_dispatch<Weight, MaxColumns - 1>(panel, panel_values, depth, x, columns, out, out_stride);
  }
}

// `count` consecutive panels and any number of columns, kMaxColumns at a time; one column runs four panels at
// once, two columns two.
template <typename Weight>
void accumulate_panels(const void* first_panel, Index panel_values, int count, Index depth, const float* const* x,
                       int columns, float* out, Index out_stride) {
  const Weight* w = static_cast<const Weight*>(first_panel);
  for (int c0 = 0; c0 < columns; c0 += kMaxColumns) {
    const int n = std::min(kMaxColumns, columns - c0);
    const float* const* xc = x + c0;
    float* o = out + c0 * out_stride;
    int r = 0;
    if (accumulate_three_or_four(w, panel_values, count, depth, xc, n, o, out_stride)) continue;
    if (n == 1) {
      for (; r + 4 <= count; r += 4) {
        accumulate_columns<Weight, 1, 4>(w + r * panel_values, panel_values, depth, xc, o + r * kPanelRows, out_stride);
      }
      for (; r + 2 <= count; r += 2) {
        accumulate_columns<Weight, 1, 2>(w + r * panel_values, panel_values, depth, xc, o + r * kPanelRows, out_stride);
      }
    } else if (n == 2) {
      for (; r + 2 <= count; r += 2) {
        accumulate_columns<Weight, 2, 2>(w + r * panel_values, panel_values, depth, xc, o + r * kPanelRows, out_stride);
      }
    }
    for (; r < count; ++r) {
      accumulate_dispatch<Weight, kMaxColumns>(w + r * panel_values, panel_values, depth, xc, n, o + r * kPanelRows,
                                               out_stride);
    }
  }
}

}  // namespace

std::uint16_t to_bfloat16(float value) {
  std::uint32_t word;
  std::memcpy(&word, &value, sizeof(word));
  word += 0x7FFFu + ((word >> 16) & 1u);  // round to nearest, ties to even
  const auto bits = static_cast<std::uint16_t>(word >> 16);
  if (!std::isfinite(from_bfloat16(bits))) {
    std::ostringstream s;
    s << "to_bfloat16: " << value << " is not finite in bfloat16";
    throw std::invalid_argument(s.str());
  }
  return bits;
}

void AlignedFree::operator()(void* p) const { std::free(p); }

void* allocate_aligned(std::size_t bytes) {
  constexpr std::size_t line = 64;
  void* p = std::aligned_alloc(line, (bytes + line - 1) / line * line + line);
  if (!p) throw std::bad_alloc();
  return p;
}

GatePanels::GatePanels(const Eigen::MatrixXf& matrix, int hidden, int padded_hidden, LstmPrecision precision)
    : precision_(precision),
      depth_(matrix.cols()),
      groups_(padded_hidden / kGroupUnits),
      value_bytes_(precision == LstmPrecision::float32 ? sizeof(float) : sizeof(std::uint16_t)) {
  if (matrix.rows() != 4 * hidden || padded_hidden < hidden || padded_hidden % kGroupUnits != 0) {
    throw std::invalid_argument("GatePanels: expected 4 hidden rows and a padded hidden of whole groups");
  }
  const std::size_t panel_values = static_cast<std::size_t>(depth_) * kPanelRows;
  const std::size_t count = static_cast<std::size_t>(groups_) * 2 * panel_values;
  // One spare panel of zeros after the last: GCC 12 -O2 auto-vectorizes the scalar kernel (Eigen without SIMD)
  // into a loop that reads up to a panel past the matrix (seen: SIGSEGV at the page after it); never used.
  values_.reset(static_cast<unsigned char*>(allocate_aligned((count + panel_values) * value_bytes_)));
  std::memset(values_.get() + count * value_bytes_, 0, panel_values * value_bytes_);
  // Value of panel `panel` (0: gates i, f; 1: g, o) of group j, column k, storage position i.
  const auto value = [&](int j, int panel, Index k, int i) -> float {
    const int row = storage_row(precision, i);
    const int gate = 2 * panel + row / kGroupUnits, unit = j * kGroupUnits + row % kGroupUnits;
    return unit < hidden ? matrix(gate * hidden + unit, k) : 0.0f;
  };
  std::size_t n = 0;
  float* f32 = reinterpret_cast<float*>(values_.get());
  std::uint16_t* bf16 = reinterpret_cast<std::uint16_t*>(values_.get());
  for (int j = 0; j < groups_; ++j) {
    for (int panel = 0; panel < 2; ++panel) {
      for (Index k = 0; k < depth_; ++k) {
        for (int i = 0; i < kPanelRows; ++i, ++n) {
          if (precision == LstmPrecision::float32) {
            f32[n] = value(j, panel, k, i);
          } else {
            bf16[n] = to_bfloat16(value(j, panel, k, i));
          }
        }
      }
    }
  }
  accumulate_ = precision == LstmPrecision::float32 ? &accumulate_panels<float> : &accumulate_panels<std::uint16_t>;
}

std::int64_t GatePanels::bytes() const {
  return static_cast<std::int64_t>(groups_) * 2 * depth_ * kPanelRows * static_cast<std::int64_t>(value_bytes_);
}

Eigen::MatrixXf GatePanels::unpack(int hidden) const {
  Eigen::MatrixXf matrix(4 * hidden, depth_);
  std::size_t n = 0;
  const float* f32 = reinterpret_cast<const float*>(values_.get());
  const std::uint16_t* bf16 = reinterpret_cast<const std::uint16_t*>(values_.get());
  for (int j = 0; j < groups_; ++j) {
    for (int panel = 0; panel < 2; ++panel) {
      for (Index k = 0; k < depth_; ++k) {
        for (int i = 0; i < kPanelRows; ++i, ++n) {
          const int row = storage_row(precision_, i);
          const int gate = 2 * panel + row / kGroupUnits, unit = j * kGroupUnits + row % kGroupUnits;
          if (unit < hidden) {
            matrix(gate * hidden + unit, k) = precision_ == LstmPrecision::float32 ? f32[n] : from_bfloat16(bf16[n]);
          }
        }
      }
    }
  }
  return matrix;
}

void GatePanels::accumulate(int first_group, int groups, const float* const* x, int columns, float* gates,
                            Eigen::Index gate_stride) const {
  const Eigen::Index panel_values = depth_ * kPanelRows;
  const unsigned char* first = values_.get() + static_cast<std::size_t>(2 * first_group * panel_values) * value_bytes_;
  accumulate_(first, panel_values, 2 * groups, depth_, x, columns, gates, gate_stride);
}

void update_cell(const float* gates, bool zero_state, float* cell, float* hidden) {
  const scalar_logistic_op<float> logistic;
  const Packet input = logistic.packetOp(ploadu<Packet>(gates));
  const Packet forget = logistic.packetOp(ploadu<Packet>(gates + kGroupUnits));
  const Packet candidate = ptanh(ploadu<Packet>(gates + 2 * kGroupUnits));
  const Packet output = logistic.packetOp(ploadu<Packet>(gates + 3 * kGroupUnits));
  const Packet ig = pmul(input, candidate);
  const Packet c = zero_state ? ig : pmadd(forget, ploadu<Packet>(cell), ig);
  pstoreu(cell, c);
  pstoreu(hidden, pmul(output, ptanh(c)));
}

}  // namespace lstm_kernels
}  // namespace lbmpc
