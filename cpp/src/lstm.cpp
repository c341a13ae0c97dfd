// GCC 12 reports a false -W(maybe-)uninitialized inside its own AVX-512 min/max intrinsics (_mm512_undefined_ps)
// when Eigen's vectorized tanh/logistic/minCoeff are inlined (GCC bug 105593, fixed in GCC 13).
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ == 12
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#endif
#include "lbmpc/lstm.hpp"

#include <algorithm>
#include <cmath>
#include <random>
#include <set>
#include <sstream>
#include <stdexcept>

#include "lbmpc/residual_model.hpp"
#include "lbmpc/safetensors.hpp"

namespace lbmpc {

namespace {

constexpr Eigen::Index kStreamRowBlock = 4096;
// A layer whose weights fit in L2 runs register-blocked kernels (faster when the weights come from cache): with H a
// multiple of the SIMD width, packed unit-group kernels with the cell update fused (prepare_layers,
// run_grouped_layer), otherwise multiply_add. A larger layer streams its input matrix in memory order and uses
// Eigen's GEMV for the recurrent step (faster from L3/DRAM).
constexpr std::size_t kCacheResidentLayerBytes = std::size_t{1} << 20;

void require_range(const char* name, int value, int lo, int hi) {
  if (value < lo || value > hi) {
    throw std::invalid_argument(std::string("LstmMetadata.") + name + ": expected " + std::to_string(lo) + ".." +
                                std::to_string(hi) + ", got " + std::to_string(value));
  }
}

std::string layer_name(const char* kind, int layer) {
  return std::string("lstm.") + kind + "_l" + std::to_string(layer);
}

// PyTorch stores the gate rows as [i, f, g, o]; we keep [i, f, o, g] so the three sigmoids are one contiguous block.
// `source_block` of destination block b.
constexpr int kTorchBlockOf[4] = {0, 1, 3, 2};

Eigen::MatrixXf reorder_gates_from_torch(const Eigen::MatrixXf& torch_rows, int hidden) {
  Eigen::MatrixXf out(torch_rows.rows(), torch_rows.cols());
  for (int b = 0; b < 4; ++b) {
    out.middleRows(b * hidden, hidden) = torch_rows.middleRows(kTorchBlockOf[b] * hidden, hidden);
  }
  return out;
}

Eigen::MatrixXf reorder_gates_to_torch(const Eigen::MatrixXf& our_rows, int hidden) {
  Eigen::MatrixXf out(our_rows.rows(), our_rows.cols());
  for (int b = 0; b < 4; ++b) {
    out.middleRows(kTorchBlockOf[b] * hidden, hidden) = our_rows.middleRows(b * hidden, hidden);
  }
  return out;
}

using RowMajorXd = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

Eigen::MatrixXf matrix_from_file(const SafetensorsFile& file, const std::string& name, Eigen::Index rows,
                                 Eigen::Index cols) {
  const std::vector<double> v = file.real_tensor(name, {rows, cols}, "F32");
  return Eigen::Map<const RowMajorXd>(v.data(), rows, cols).cast<float>();
}

Eigen::VectorXd vector_from_file(const SafetensorsFile& file, const std::string& name, Eigen::Index n,
                                 const std::string& dtype) {
  const std::vector<double> v = file.real_tensor(name, {n}, dtype);
  return Eigen::Map<const Eigen::VectorXd>(v.data(), n);
}

SafetensorsTensor tensor_from_matrix(const Eigen::MatrixXf& m) {
  const RowMajorXd rows = m.cast<double>();
  return make_real_tensor({m.rows(), m.cols()}, std::vector<double>(rows.data(), rows.data() + rows.size()), "F32");
}

SafetensorsTensor tensor_from_vector(const Eigen::VectorXd& v, const std::string& dtype) {
  return make_real_tensor({v.size()}, std::vector<double>(v.data(), v.data() + v.size()), dtype);
}

// A metadata value parsed completely by `parse` (std::stol / std::stod style), or FileFormatError naming it.
template <typename Parse>
auto parse_metadata(const SafetensorsFile& file, const std::string& key, Parse parse, const char* expected) {
  const std::string& text = file.metadata_value(key);
  std::size_t used = 0;
  decltype(parse(text, &used)) value{};
  try {
    value = parse(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used == 0 || used != text.size() || !std::isfinite(static_cast<double>(value))) {
    throw FileFormatError("invalid safetensors file '" + file.path() + "': metadata '" + key + "' is not " +
                          expected + ": '" + text + "'");
  }
  return value;
}

int parse_int(const SafetensorsFile& file, const std::string& key) {
  const long value = parse_metadata(
      file, key, [](const std::string& t, std::size_t* used) { return std::stol(t, used); }, "an integer");
  if (value < -1000000 || value > 1000000) {
    throw FileFormatError("invalid safetensors file '" + file.path() + "': metadata '" + key + "' = " +
                          std::to_string(value) + " is out of range");
  }
  return static_cast<int>(value);
}

double parse_double(const SafetensorsFile& file, const std::string& key) {
  return parse_metadata(
      file, key, [](const std::string& t, std::size_t* used) { return std::stod(t, used); }, "a finite number");
}

// proj(:, t) += sum_k w(:, k) x(k, t) for all t, walking w column after column in memory order (prefetch-friendly
// streaming of a large matrix, each weight read once); proj stays in L1/L2.
void accumulate_projection(const Eigen::MatrixXf& w, const Eigen::MatrixXf& x, Eigen::MatrixXf& proj) {
  const Eigen::Index rows = w.rows(), depth = w.cols(), steps = x.cols();
  for (Eigen::Index r0 = 0; r0 < rows; r0 += kStreamRowBlock) {
    const Eigen::Index nr = std::min(kStreamRowBlock, rows - r0);
    Eigen::Index k = 0;
    for (; k + 4 <= depth; k += 4) {
      const auto w0 = w.col(k).segment(r0, nr), w1 = w.col(k + 1).segment(r0, nr);
      const auto w2 = w.col(k + 2).segment(r0, nr), w3 = w.col(k + 3).segment(r0, nr);
      for (Eigen::Index t = 0; t < steps; ++t) {
        proj.col(t).segment(r0, nr) += w0 * x(k, t) + w1 * x(k + 1, t) + w2 * x(k + 2, t) + w3 * x(k + 3, t);
      }
    }
    for (; k < depth; ++k) {
      for (Eigen::Index t = 0; t < steps; ++t) proj.col(t).segment(r0, nr) += w.col(k).segment(r0, nr) * x(k, t);
    }
  }
}

// out(:, t) = add(:, t) + w x(:, t) for t < steps (add may alias out). Rows go in blocks of kBlockPackets SIMD
// packets held in registers over the whole depth; for each block every t is done before the next block, so the
// block of w (block rows x depth) is read from memory once and reused from cache for the other steps.
using Packet = Eigen::internal::packet_traits<float>::type;
constexpr Eigen::Index kPacket = sizeof(Packet) / sizeof(float);
constexpr Eigen::Index kBlockPackets = 8;

template <int Packets>
void multiply_add_block(const float* w, Eigen::Index ld, Eigen::Index depth, const float* x, const float* add,
                        float* out) {
  using namespace Eigen::internal;
  Packet acc[Packets];
  for (int i = 0; i < Packets; ++i) acc[i] = ploadu<Packet>(add + i * kPacket);
  for (Eigen::Index k = 0; k < depth; ++k) {
    const Packet xk = pset1<Packet>(x[k]);
    const float* column = w + k * ld;
    for (int i = 0; i < Packets; ++i) acc[i] = pmadd(ploadu<Packet>(column + i * kPacket), xk, acc[i]);
  }
  for (int i = 0; i < Packets; ++i) pstoreu(out + i * kPacket, acc[i]);
}

// Columns are `steps` consecutive columns of column-major storage: x (depth rows), add and out (w.rows() rows).
void multiply_add(const Eigen::MatrixXf& w, const float* x, const float* add, float* out, Eigen::Index steps) {
  const Eigen::Index rows = w.rows(), depth = w.cols(), block = kBlockPackets * kPacket;
  Eigen::Index r = 0;
  for (; r + block <= rows; r += block) {
    for (Eigen::Index t = 0; t < steps; ++t) {
      multiply_add_block<kBlockPackets>(w.data() + r, rows, depth, x + t * depth, add + t * rows + r,
                                        out + t * rows + r);
    }
  }
  for (; r + kPacket <= rows; r += kPacket) {
    for (Eigen::Index t = 0; t < steps; ++t) {
      multiply_add_block<1>(w.data() + r, rows, depth, x + t * depth, add + t * rows + r, out + t * rows + r);
    }
  }
  for (; r < rows; ++r) {
    for (Eigen::Index t = 0; t < steps; ++t) {
      float sum = add[t * rows + r];
      for (Eigen::Index k = 0; k < depth; ++k) sum += w(r, k) * x[t * depth + k];
      out[t * rows + r] = sum;
    }
  }
}

// Row-panel layout of a large layer's matrix for the wavefront: panel b = rows b R .. b R + R - 1 (R =
// kPanelPackets packets), column after column, so that one panel is one contiguous stream and its R x depth
// weights meet all the wavefront's columns while in registers. Rows must be a multiple of R.
constexpr int kPanelPackets = kPacket >= 16 ? 4 : 2;
constexpr int kMaxPanelColumns = kPacket >= 16 ? 6 : 4;  // accumulators: kPanelPackets x columns registers
constexpr Eigen::Index kPanelRows = kPanelPackets * kPacket;

Eigen::VectorXf pack_row_panels(const Eigen::MatrixXf& w) {
  const Eigen::Index rows = w.rows(), depth = w.cols();
  Eigen::VectorXf panels(w.size());
  for (Eigen::Index r0 = 0; r0 < rows; r0 += kPanelRows) {
    for (Eigen::Index k = 0; k < depth; ++k) {
      panels.segment(r0 * depth + k * kPanelRows, kPanelRows) = w.col(k).segment(r0, kPanelRows);
    }
  }
  return panels;
}

// out(:, j) += w x(:, j) for the Columns columns j (column-major, leading dimensions x_ld and out_ld).
template <int Columns>
void panel_multiply_add_columns(const float* panels, Eigen::Index rows, Eigen::Index depth, const float* x,
                                Eigen::Index x_ld, float* out, Eigen::Index out_ld) {
  using namespace Eigen::internal;
  for (Eigen::Index r0 = 0; r0 < rows; r0 += kPanelRows) {
    const float* w = panels + r0 * depth;
    Packet acc[Columns][kPanelPackets];
    for (int j = 0; j < Columns; ++j) {
      for (int i = 0; i < kPanelPackets; ++i) acc[j][i] = ploadu<Packet>(out + j * out_ld + r0 + i * kPacket);
    }
    for (Eigen::Index k = 0; k < depth; ++k, w += kPanelRows) {
      Packet wk[kPanelPackets];
      for (int i = 0; i < kPanelPackets; ++i) wk[i] = ploadu<Packet>(w + i * kPacket);
      for (int j = 0; j < Columns; ++j) {
        const Packet xk = pset1<Packet>(x[j * x_ld + k]);
        for (int i = 0; i < kPanelPackets; ++i) acc[j][i] = pmadd(wk[i], xk, acc[j][i]);
      }
    }
    for (int j = 0; j < Columns; ++j) {
      for (int i = 0; i < kPanelPackets; ++i) pstoreu(out + j * out_ld + r0 + i * kPacket, acc[j][i]);
    }
  }
}

// panel_multiply_add_columns with Columns = columns (1 <= columns <= MaxColumns), chosen at run time.
template <int MaxColumns>
void panel_multiply_add_dispatch(Eigen::Index columns, const float* panels, Eigen::Index rows, Eigen::Index depth,
                                 const float* x, float* out) {
  if (columns == MaxColumns) {
    panel_multiply_add_columns<MaxColumns>(panels, rows, depth, x, depth, out, rows);
  } else if constexpr (MaxColumns > 1) {
    panel_multiply_add_dispatch<MaxColumns - 1>(columns, panels, rows, depth, x, out);
  }
}

// out += w x for x (depth x columns) and out (rows x columns), w as row panels; kMaxPanelColumns columns per pass.
void panel_multiply_add(const Eigen::VectorXf& panels, Eigen::Index rows, const Eigen::MatrixXf& x,
                        Eigen::MatrixXf& out) {
  const Eigen::Index depth = x.rows();
  for (Eigen::Index j0 = 0; j0 < x.cols(); j0 += kMaxPanelColumns) {
    const Eigen::Index columns = std::min<Eigen::Index>(kMaxPanelColumns, x.cols() - j0);
    panel_multiply_add_dispatch<kMaxPanelColumns>(columns, panels.data(), rows, depth, x.data() + j0 * depth,
                                                  out.data() + j0 * rows);
  }
}

// One LSTM cell step: gates (4H pre-activations [i, f, o, g]) become their activations, cell (H) is updated in
// place and hidden (H) written: c = f c + i g, h = o tanh(c).
void update_cell_state(Eigen::Ref<Eigen::VectorXf> gates, Eigen::Ref<Eigen::VectorXf> cell,
                       Eigen::Ref<Eigen::VectorXf> hidden) {
  const Eigen::Index h = cell.size();
  gates.head(3 * h) = gates.head(3 * h).array().logistic();
  gates.tail(h) = gates.tail(h).array().tanh();
  cell.array() = gates.segment(h, h).array() * cell.array() + gates.head(h).array() * gates.tail(h).array();
  hidden.array() = gates.segment(2 * h, h).array() * cell.array().tanh();
}

// Unit-group layout: canonical row b H + u (gate block b of [i, f, o, g], unit u) goes to row
// (u / kPacket) 4 kPacket + b kPacket + u % kPacket, so the four gates of kPacket consecutive units are 4 packets.
Eigen::Index grouped_row(Eigen::Index row, Eigen::Index hidden) {
  const Eigen::Index block = row / hidden, unit = row % hidden;
  return (unit / kPacket) * 4 * kPacket + block * kPacket + unit % kPacket;
}

// acc[0..3] += (the group's 4 kPacket x depth weights, packed column after column) h. Two partial sums per packet
// (even and odd k) keep 8 FMA chains in flight. Backward walks the packed block from its end, so that a step
// following a forward step first reads the weights it has just read (still in L1) instead of the evicted ones.
template <bool Backward>
void accumulate_group(const float* packed, const float* h, Eigen::Index depth, Packet acc[4]) {
  using namespace Eigen::internal;
  Packet odd[4];
  for (int i = 0; i < 4; ++i) odd[i] = pset1<Packet>(0.0f);
  for (Eigen::Index n = 0; n < depth; n += 2) {
    const Eigen::Index k = Backward ? depth - 2 - n : n;
    const Packet h_even = pset1<Packet>(h[k]), h_odd = pset1<Packet>(h[k + 1]);
    const float* column = packed + k * 4 * kPacket;
    for (int i = 0; i < 4; ++i) {
      acc[i] = pmadd(ploadu<Packet>(column + i * kPacket), h_even, acc[i]);
      odd[i] = pmadd(ploadu<Packet>(column + (4 + i) * kPacket), h_odd, odd[i]);
    }
  }
  for (int i = 0; i < 4; ++i) acc[i] = padd(acc[i], odd[i]);
}

// out(:, t) = bias + w x(:, t) for the group's 4 kPacket rows and Steps consecutive columns t of x (x_stride floats
// apart; out_stride apart in out). Each packed weight column is loaded once and used for every step.
template <int Steps>
void project_group(const float* packed, Eigen::Index depth, const float* x, Eigen::Index x_stride, const float* bias,
                   float* out, Eigen::Index out_stride) {
  using namespace Eigen::internal;
  Packet acc[Steps][4];
  for (int t = 0; t < Steps; ++t) {
    for (int i = 0; i < 4; ++i) acc[t][i] = ploadu<Packet>(bias + i * kPacket);
  }
  for (Eigen::Index k = 0; k < depth; ++k) {
    const float* column = packed + k * 4 * kPacket;
    Packet w[4];
    for (int i = 0; i < 4; ++i) w[i] = ploadu<Packet>(column + i * kPacket);
    for (int t = 0; t < Steps; ++t) {
      const Packet xk = pset1<Packet>(x[t * x_stride + k]);
      for (int i = 0; i < 4; ++i) acc[t][i] = pmadd(w[i], xk, acc[t][i]);
    }
  }
  for (int t = 0; t < Steps; ++t) {
    for (int i = 0; i < 4; ++i) pstoreu(out + t * out_stride + i * kPacket, acc[t][i]);
  }
}

// project_group over `steps` columns, at most kMaxProjectionSteps (registers) at a time.
constexpr Eigen::Index kMaxProjectionSteps = 5;
void project_group_steps(const float* packed, Eigen::Index depth, const float* x, Eigen::Index steps,
                         const float* bias, float* out, Eigen::Index out_stride) {
  for (Eigen::Index t = 0; t < steps; t += kMaxProjectionSteps) {
    const float* xt = x + t * depth;
    float* outt = out + t * out_stride;
    switch (std::min(kMaxProjectionSteps, steps - t)) {
      case 1: project_group<1>(packed, depth, xt, depth, bias, outt, out_stride); break;
      case 2: project_group<2>(packed, depth, xt, depth, bias, outt, out_stride); break;
      case 3: project_group<3>(packed, depth, xt, depth, bias, outt, out_stride); break;
      case 4: project_group<4>(packed, depth, xt, depth, bias, outt, out_stride); break;
      default: project_group<5>(packed, depth, xt, depth, bias, outt, out_stride); break;
    }
  }
}

// LSTM cell of kPacket units from their gate pre-activations [i, f, o, g]: c = f c + i g, h = o tanh(c).
void update_cell(const Packet pre[4], float* cell, float* h) {
  using namespace Eigen::internal;
  const scalar_logistic_op<float> logistic;
  const Packet input = logistic.packetOp(pre[0]), forget = logistic.packetOp(pre[1]);
  const Packet output = logistic.packetOp(pre[2]), candidate = ptanh(pre[3]);
  const Packet c = pmadd(forget, ploadu<Packet>(cell), pmul(input, candidate));
  pstoreu(cell, c);
  pstoreu(h, pmul(output, ptanh(c)));
}

}  // namespace

void LstmMetadata::validate() const {
  using L = LstmLimits;
  require_range("nx", nx, L::min_nx, L::max_nx);
  FeatureLayout layout;
  try {
    layout = FeatureLayout::of(feature_set, nx);
  } catch (const std::invalid_argument& error) {
    throw std::invalid_argument(std::string("LstmMetadata: ") + error.what());
  }
  require_range("window", window, L::min_window, L::max_window);
  require_range("hidden", hidden, L::min_hidden, L::max_hidden);
  require_range("layers", layers, L::min_layers, L::max_layers);
  if (n_in != layout.width) {
    throw std::invalid_argument("LstmMetadata.n_in: feature set '" + feature_set + "' with nx = " +
                                std::to_string(nx) + " needs " + std::to_string(layout.width) + ", got " +
                                std::to_string(n_in));
  }
  if (n_out != nx) {
    throw std::invalid_argument("LstmMetadata.n_out: must equal nx = " + std::to_string(nx) + ", got " +
                                std::to_string(n_out));
  }
  if (!(std::isfinite(dt) && dt > 0.0 && dt <= 10.0)) {
    std::ostringstream s;
    s << "LstmMetadata.dt: expected a sampling time in (0, 10] s, got " << dt;
    throw std::invalid_argument(s.str());
  }
}

Lstm Lstm::load(const std::string& path) {
  const SafetensorsFile file = SafetensorsFile::read(path);
  const auto bad = [&](const std::string& problem) {
    return FileFormatError("invalid LSTM file '" + path + "': " + problem);
  };
  if (!file.metadata().count("format") || file.metadata_value("format") != kLstmFormatName) {
    throw bad(std::string("__metadata__ 'format' must be '") + kLstmFormatName +
              "' (written by lbmpc.learning.export)");
  }
  if (file.metadata_value("format_version") != kLstmFormatVersion) {
    throw bad("unsupported format_version '" + file.metadata_value("format_version") + "', expected " +
              kLstmFormatVersion);
  }
  Lstm model;
  LstmMetadata& m = model.meta_;
  m.feature_set = file.metadata_value("feature_set");
  m.window = parse_int(file, "window");
  m.n_in = parse_int(file, "n_in");
  m.n_out = parse_int(file, "n_out");
  m.hidden = parse_int(file, "hidden");
  m.layers = parse_int(file, "layers");
  m.nx = parse_int(file, "nx");
  m.dt = parse_double(file, "dt");
  m.nominal_fingerprint = file.metadata_value("nominal_fingerprint");
  try {
    m.validate();
  } catch (const std::invalid_argument& e) {
    throw bad(std::string("metadata: ") + e.what());
  }

  std::set<std::string> expected = {"head.weight", "head.bias", "norm.x_mean", "norm.x_std", "norm.y_mean",
                                    "norm.y_std"};
  for (int l = 0; l < m.layers; ++l) {
    for (const char* kind : {"weight_ih", "weight_hh", "bias_ih", "bias_hh"}) expected.insert(layer_name(kind, l));
  }
  for (const std::string& name : expected) {
    if (!file.has_tensor(name)) throw bad("missing tensor '" + name + "'");
  }
  for (const auto& entry : file.tensors()) {
    if (!expected.count(entry.first)) {
      throw bad("unexpected tensor '" + entry.first + "' (the metadata says " + std::to_string(m.layers) +
                " layers)");
    }
  }

  const int h4 = 4 * m.hidden;
  for (int l = 0; l < m.layers; ++l) {
    const int in = l == 0 ? m.n_in : m.hidden;
    Layer layer;
    layer.w_input = reorder_gates_from_torch(matrix_from_file(file, layer_name("weight_ih", l), h4, in), m.hidden);
    layer.w_recurrent =
        reorder_gates_from_torch(matrix_from_file(file, layer_name("weight_hh", l), h4, m.hidden), m.hidden);
    const Eigen::VectorXf bias_ih = vector_from_file(file, layer_name("bias_ih", l), h4, "F32").cast<float>();
    const Eigen::VectorXf bias_hh = vector_from_file(file, layer_name("bias_hh", l), h4, "F32").cast<float>();
    layer.bias = reorder_gates_from_torch(bias_ih + bias_hh, m.hidden);
    model.layers_.push_back(std::move(layer));
  }
  model.head_weight_ = matrix_from_file(file, "head.weight", m.n_out, m.hidden);
  model.head_bias_ = vector_from_file(file, "head.bias", m.n_out, "F32").cast<float>();
  model.x_mean_ = vector_from_file(file, "norm.x_mean", m.n_in, "F64");
  model.x_std_ = vector_from_file(file, "norm.x_std", m.n_in, "F64");
  model.y_mean_ = vector_from_file(file, "norm.y_mean", m.n_out, "F64");
  model.y_std_ = vector_from_file(file, "norm.y_std", m.n_out, "F64");
  for (const auto& [name, stds] : {std::pair<const char*, const Eigen::VectorXd*>{"norm.x_std", &model.x_std_},
                                   std::pair<const char*, const Eigen::VectorXd*>{"norm.y_std", &model.y_std_}}) {
    if (stds->minCoeff() <= 0.0) {
      std::ostringstream s;
      s << "tensor '" << name << "' must be > 0 everywhere, got minimum " << stds->minCoeff();
      throw bad(s.str());
    }
  }
  model.prepare_layers();
  model.allocate_buffers();
  return model;
}

Lstm Lstm::random(const LstmMetadata& meta, std::uint64_t seed, double output_scale) {
  if (!std::isfinite(output_scale) || output_scale <= 0.0) {
    throw std::invalid_argument("Lstm.random: output_scale: expected a finite value > 0, got " +
                                std::to_string(output_scale));
  }
  Lstm model;
  model.meta_ = meta;
  if (model.meta_.n_in == 0) model.meta_.n_in = FeatureLayout::of(meta.feature_set, meta.nx).width;
  if (model.meta_.n_out == 0) model.meta_.n_out = meta.nx;
  model.meta_.validate();
  const LstmMetadata& m = model.meta_;
  std::mt19937_64 rng(seed);
  const float bound = 1.0f / std::sqrt(static_cast<float>(m.hidden));
  std::uniform_real_distribution<float> weight(-bound, bound);
  const auto draw = [&](Eigen::Index rows, Eigen::Index cols) {
    Eigen::MatrixXf w(rows, cols);
    for (Eigen::Index k = 0; k < w.size(); ++k) w.data()[k] = weight(rng);
    return w;
  };
  for (int l = 0; l < m.layers; ++l) {
    Layer layer;
    layer.w_input = draw(4 * m.hidden, l == 0 ? m.n_in : m.hidden);
    layer.w_recurrent = draw(4 * m.hidden, m.hidden);
    layer.bias = draw(4 * m.hidden, 1);
    model.layers_.push_back(std::move(layer));
  }
  model.head_weight_ = draw(m.n_out, m.hidden);
  model.head_bias_ = draw(m.n_out, 1);
  std::normal_distribution<double> mean(0.0, 1.0);
  std::uniform_real_distribution<double> scale(0.5, 2.0);
  const auto stats = [&](int n, bool spread) {
    Eigen::VectorXd v(n);
    for (int k = 0; k < n; ++k) v(k) = spread ? scale(rng) : mean(rng);
    return v;
  };
  model.x_mean_ = stats(m.n_in, false);
  model.x_std_ = stats(m.n_in, true);
  model.y_mean_ = output_scale * stats(m.n_out, false);
  model.y_std_ = output_scale * stats(m.n_out, true);
  model.prepare_layers();
  model.allocate_buffers();
  return model;
}

void Lstm::save(const std::string& path) const {
  const LstmMetadata& m = meta_;
  std::map<std::string, SafetensorsTensor> tensors;
  for (int l = 0; l < m.layers; ++l) {
    const Layer& layer = layers_[static_cast<std::size_t>(l)];
    tensors[layer_name("weight_ih", l)] = tensor_from_matrix(reorder_gates_to_torch(layer.w_input, m.hidden));
    tensors[layer_name("weight_hh", l)] = tensor_from_matrix(reorder_gates_to_torch(layer.w_recurrent, m.hidden));
    const Eigen::VectorXf bias = reorder_gates_to_torch(layer.bias, m.hidden);
    tensors[layer_name("bias_ih", l)] = tensor_from_vector(bias.cast<double>(), "F32");
    tensors[layer_name("bias_hh", l)] = tensor_from_vector(Eigen::VectorXd::Zero(bias.size()), "F32");
  }
  tensors["head.weight"] = tensor_from_matrix(head_weight_);
  tensors["head.bias"] = tensor_from_vector(head_bias_.cast<double>(), "F32");
  tensors["norm.x_mean"] = tensor_from_vector(x_mean_, "F64");
  tensors["norm.x_std"] = tensor_from_vector(x_std_, "F64");
  tensors["norm.y_mean"] = tensor_from_vector(y_mean_, "F64");
  tensors["norm.y_std"] = tensor_from_vector(y_std_, "F64");
  std::ostringstream dt;
  dt.precision(17);
  dt << m.dt;
  const std::map<std::string, std::string> metadata = {
      {"format", kLstmFormatName},       {"format_version", kLstmFormatVersion},
      {"feature_set", m.feature_set},    {"window", std::to_string(m.window)},
      {"n_in", std::to_string(m.n_in)},  {"n_out", std::to_string(m.n_out)},
      {"hidden", std::to_string(m.hidden)}, {"layers", std::to_string(m.layers)},
      {"nx", std::to_string(m.nx)},      {"dt", dt.str()},
      {"nominal_fingerprint", m.nominal_fingerprint}};
  write_safetensors(path, tensors, metadata);
}

std::int64_t Lstm::weight_bytes() const {
  std::int64_t floats = head_weight_.size() + head_bias_.size();
  for (const Layer& layer : layers_) floats += layer.w_input.size() + layer.w_recurrent.size() + layer.bias.size();
  return floats * static_cast<std::int64_t>(sizeof(float));
}

void Lstm::prepare_layers() {
  const Eigen::Index h = meta_.hidden, h4 = 4 * h;
  const auto pack = [h](const Eigen::MatrixXf& w) {
    Eigen::VectorXf packed(w.size());
    for (Eigen::Index r = 0; r < w.rows(); ++r) {
      const Eigen::Index g = grouped_row(r, h), group = g / (4 * kPacket), lane = g % (4 * kPacket);
      for (Eigen::Index k = 0; k < w.cols(); ++k) packed((group * w.cols() + k) * 4 * kPacket + lane) = w(r, k);
    }
    return packed;
  };
  uses_wavefront_ = false;
  for (Layer& layer : layers_) {
    const bool resident =
        (layer.w_input.size() + layer.w_recurrent.size()) * sizeof(float) <= kCacheResidentLayerBytes;
    uses_wavefront_ = uses_wavefront_ || !resident;
    if (!resident && h4 % kPanelRows == 0) {
      if (&layer != &layers_.front()) layer.w_input_panels = pack_row_panels(layer.w_input);
      layer.w_recurrent_panels = pack_row_panels(layer.w_recurrent);
    }
    if (!resident || h % kPacket != 0) continue;
    layer.w_input_packed = pack(layer.w_input);
    layer.w_recurrent_packed = pack(layer.w_recurrent);
    layer.bias_grouped.resize(h4);
    for (Eigen::Index r = 0; r < h4; ++r) layer.bias_grouped(grouped_row(r, h)) = layer.bias(r);
  }
}

void Lstm::allocate_buffers() {
  const int p = meta_.window, h = meta_.hidden;
  input_.setZero(meta_.n_in, p);
  projection_.setZero(4 * h, p);
  sequence_.setZero(h, p);
  gates_.setZero(4 * h);
  cell_.setZero(h);
  output_.setZero(meta_.n_out);
  slot_hidden_.assign(layers_.size(), Eigen::MatrixXf::Zero(h, p));
  slot_cell_.assign(layers_.size(), Eigen::MatrixXf::Zero(h, p));
  slot_gates_.setZero(4 * h, p);
  row_projection_.setZero(4 * h);
}

Eigen::VectorXd Lstm::predict(const Eigen::Ref<const Eigen::MatrixXd>& window) {
  if (window.rows() != meta_.window || window.cols() != meta_.n_in) {
    throw std::invalid_argument("Lstm.predict: window: expected shape (" + std::to_string(meta_.window) + ", " +
                                std::to_string(meta_.n_in) + "), got (" + std::to_string(window.rows()) + ", " +
                                std::to_string(window.cols()) + ")");
  }
  for (Eigen::Index c = 0; c < window.cols(); ++c) {
    for (Eigen::Index r = 0; r < window.rows(); ++r) {
      if (!std::isfinite(window(r, c))) {
        std::ostringstream s;
        s << "Lstm.predict: window: expected finite values, got " << window(r, c) << " at (" << r << ", " << c << ")";
        throw std::invalid_argument(s.str());
      }
    }
  }
  Eigen::VectorXd out(meta_.n_out);
  predict_into(window, out);
  return out;
}

void Lstm::run_grouped_layer(const Layer& layer, const Eigen::MatrixXf& layer_input) {
  const Eigen::Index p = meta_.window, h = meta_.hidden, groups = h / kPacket, group_rows = 4 * kPacket;
  const Eigen::Index depth = layer_input.rows();
  for (Eigen::Index j = 0; j < groups; ++j) {
    project_group_steps(layer.w_input_packed.data() + j * depth * group_rows, depth, layer_input.data(), p,
                        layer.bias_grouped.data() + j * group_rows, projection_.data() + j * group_rows, 4 * h);
  }
  cell_.setZero();
  Packet pre[4];
  for (Eigen::Index t = 0; t < p; ++t) {
    const float* projection = projection_.col(t).data();
    const float* h_previous = t > 0 ? sequence_.col(t - 1).data() : nullptr;
    float* h_next = sequence_.col(t).data();
    const bool backward = t % 2 == 0;  // alternate the direction: forward at t = 1, 3, ...
    for (Eigen::Index n = 0; n < groups; ++n) {
      const Eigen::Index j = backward ? groups - 1 - n : n;
      for (int i = 0; i < 4; ++i) pre[i] = Eigen::internal::ploadu<Packet>(projection + j * group_rows + i * kPacket);
      const float* packed = layer.w_recurrent_packed.data() + j * h * group_rows;
      if (t > 0 && backward) accumulate_group<true>(packed, h_previous, h, pre);
      if (t > 0 && !backward) accumulate_group<false>(packed, h_previous, h, pre);
      update_cell(pre, cell_.data() + j * kPacket, h_next + j * kPacket);
    }
  }
}

void Lstm::predict_into(const Eigen::Ref<const Eigen::MatrixXd>& window, Eigen::Ref<Eigen::VectorXd> out) {
  const Eigen::Index p = meta_.window, h = meta_.hidden;
  input_ = ((window.rowwise() - x_mean_.transpose()).array().rowwise() / x_std_.transpose().array())
               .matrix()
               .transpose()
               .cast<float>();
  for (std::size_t l = 0; l < layers_.size(); ++l) {
    const Layer& layer = layers_[l];
    const Eigen::MatrixXf& layer_input = l == 0 ? input_ : sequence_;
    if (layer.w_recurrent_packed.size() > 0) {
      run_grouped_layer(layer, layer_input);
      continue;
    }
    const bool resident =
        (layer.w_input.size() + layer.w_recurrent.size()) * sizeof(float) <= kCacheResidentLayerBytes;
    projection_.colwise() = layer.bias;
    if (resident) {
      multiply_add(layer.w_input, layer_input.data(), projection_.data(), projection_.data(), p);
    } else {
      accumulate_projection(layer.w_input, layer_input, projection_);
    }
    cell_.setZero();
    for (Eigen::Index t = 0; t < p; ++t) {
      if (t == 0) {
        gates_ = projection_.col(0);
      } else {
        if (resident) {
          multiply_add(layer.w_recurrent, sequence_.col(t - 1).data(), projection_.col(t).data(), gates_.data(), 1);
        } else {
          gates_.noalias() = layer.w_recurrent * sequence_.col(t - 1);
          gates_ += projection_.col(t);
        }
      }
      update_cell_state(gates_, cell_, sequence_.col(t));
    }
  }
  head_into(sequence_.col(p - 1), out);
}

void Lstm::head_into(const Eigen::Ref<const Eigen::VectorXf>& last_hidden, Eigen::Ref<Eigen::VectorXd> out) {
  output_.noalias() = head_weight_ * last_hidden;
  output_ += head_bias_;
  out = (output_.cast<double>().array() * y_std_.array() + y_mean_.array()).matrix();
}

void Lstm::predict_autoregressive_into(Eigen::Ref<Eigen::MatrixXd> rows, int count, int feedback_column,
                                       Eigen::Ref<Eigen::MatrixXd> outputs) {
  const int p = meta_.window, n_in = meta_.n_in, n_out = meta_.n_out;
  const auto fail = [](const std::string& what) {
    throw std::invalid_argument("Lstm.predict_autoregressive: " + what);
  };
  if (count < 1) fail("count: expected >= 1, got " + std::to_string(count));
  if (rows.cols() != n_in || rows.rows() < count + p - 1) {
    fail("rows: expected shape (>= count + window - 1 = " + std::to_string(count + p - 1) + ", " +
         std::to_string(n_in) + "), got (" + std::to_string(rows.rows()) + ", " + std::to_string(rows.cols()) + ")");
  }
  if (feedback_column < 0 || feedback_column > n_in - n_out) {
    fail("feedback_column: expected 0.." + std::to_string(n_in - n_out) + " (n_in - n_out), got " +
         std::to_string(feedback_column));
  }
  if (outputs.rows() != n_out || outputs.cols() != count) {
    fail("outputs: expected shape (" + std::to_string(n_out) + ", " + std::to_string(count) + "), got (" +
         std::to_string(outputs.rows()) + ", " + std::to_string(outputs.cols()) + ")");
  }
  if (!rows.allFinite()) fail("rows: expected finite values");
  for (int stage = 0; stage < count + p - 1; ++stage) {
    const int finished = predict_horizon_stage(stage, count, rows, outputs);
    if (finished >= 0 && finished + p < rows.rows()) {
      rows.row(finished + p).segment(feedback_column, n_out) = outputs.col(finished).transpose();
    }
  }
}

int Lstm::predict_horizon_stage(int stage, int count, const Eigen::Ref<const Eigen::MatrixXd>& rows,
                                Eigen::Ref<Eigen::MatrixXd> outputs) {
  const int p = meta_.window, finished = stage - p + 1;
  const bool finishes = finished >= 0 && finished < count;
  if (!uses_wavefront_) {
    if (finishes) predict_into(rows.middleRows(finished, p), outputs.col(finished));
    return finishes ? finished : -1;
  }
  // Stage s: windows max(0, s-p+1) .. min(count-1, s) read row s (window l at its time step s - l).
  if (stage < count) {  // window `stage` starts in its slot from zero state
    for (std::size_t layer = 0; layer < layers_.size(); ++layer) {
      slot_hidden_[layer].col(stage % p).setZero();
      slot_cell_[layer].col(stage % p).setZero();
    }
  }
  input_.col(0) = ((rows.row(stage).transpose() - x_mean_).array() / x_std_.array()).matrix().cast<float>();
  run_wavefront_stage(std::max(0, stage - p + 1), std::min(count - 1, stage));
  if (!finishes) return -1;
  head_into(slot_hidden_.back().col(finished % p), outputs.col(finished));
  return finished;
}

void Lstm::run_wavefront_stage(int first_window, int last_window) {
  const Eigen::Index p = meta_.window, h = meta_.hidden;
  for (std::size_t l = 0; l < layers_.size(); ++l) {
    const Layer& layer = layers_[l];
    Eigen::MatrixXf& hidden = slot_hidden_[l];
    // Pre-activations of all p slots (inactive ones are computed and ignored): each weight matrix read once.
    slot_gates_.setZero();
    if (l == 0) {
      row_projection_.noalias() = layer.w_input * input_.col(0);
      row_projection_ += layer.bias;
    } else if (layer.w_input_panels.size() > 0) {
      panel_multiply_add(layer.w_input_panels, 4 * h, slot_hidden_[l - 1], slot_gates_);
    } else {
      accumulate_projection(layer.w_input, slot_hidden_[l - 1], slot_gates_);
    }
    if (layer.w_recurrent_panels.size() > 0) {
      panel_multiply_add(layer.w_recurrent_panels, 4 * h, hidden, slot_gates_);
    } else {
      accumulate_projection(layer.w_recurrent, hidden, slot_gates_);
    }
    for (int window = first_window; window <= last_window; ++window) {
      const Eigen::Index slot = window % p;
      slot_gates_.col(slot) += l == 0 ? row_projection_ : layer.bias;
      update_cell_state(slot_gates_.col(slot), slot_cell_[l].col(slot), hidden.col(slot));
    }
  }
}

}  // namespace lbmpc
