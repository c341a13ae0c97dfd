// The residual LSTM's forward pass: LstmModel (constant), LstmWorkspace (the stages of a horizon, threads), Lstm.
#include "lbmpc/lstm.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include "lbmpc/residual_model.hpp"
#include "lbmpc/worker_team.hpp"

#if defined(__AVX__)
#include <immintrin.h>
#endif

namespace lbmpc {

namespace {

using lstm_kernels::kGroupUnits;

// Stage `stage` of `count` autoregressive windows of p rows (window l = rows l .. l+p-1): windows first ..
// first+columns-1 read row `stage`, `recurrent` of them past their first step (the newest, if it starts now, is
// last and has no previous state).
struct StageWindows {
  int first, columns, recurrent;
};
StageWindows stage_windows(int stage, int count, int p) {
  const int first = std::max(0, stage - p + 1), columns = std::min(count - 1, stage) - first + 1;
  return {first, columns, columns - (stage < count ? 1 : 0)};
}

void require_range(const char* name, int value, int lo, int hi) {
  if (value < lo || value > hi) {
    throw std::invalid_argument(std::string("LstmMetadata.") + name + ": expected " + std::to_string(lo) + ".." +
                                std::to_string(hi) + ", got " + std::to_string(value));
  }
}

// Clears the upper halves of the vector registers once the LSTM's 256/512-bit code is done. Measured here (GCC 12,
// -march=native, glibc 2.36, AMD EPYC under KVM): without it, glibc's SSE-encoded atan2 and round in the
// controller's reference IK that follows a residual prediction took about 2.8 us per call instead of 0.2 us (55 us
// per step at H = 20). Called at the end of every public prediction call of LstmWorkspace.
inline void end_of_wide_vector_code() {
#if defined(__AVX__)
  _mm256_zeroupper();
#endif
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

// ---- LstmModel --------------------------------------------------------------------------------------------------

LstmModel::LstmModel(const LstmParameters& parameters, LstmPrecision precision)
    : meta_(parameters.meta), precision_(precision) {
  parameters.validate_shapes();
  const int h = meta_.hidden;
  padded_hidden_ = (h + kGroupUnits - 1) / kGroupUnits * kGroupUnits;
  const int groups = padded_hidden_ / kGroupUnits;
  for (int l = 0; l < meta_.layers; ++l) {
    const auto index = static_cast<std::size_t>(l);
    Layer layer;
    layer.input_depth = static_cast<int>(parameters.weight_ih[index].cols());
    layer.input = lstm_kernels::GatePanels(parameters.weight_ih[index], h, padded_hidden_, precision);
    layer.recurrent = lstm_kernels::GatePanels(parameters.weight_hh[index], h, padded_hidden_, precision);
    // Unit-group row order: group j holds gates [i, f, g, o] of units j P .. j P + P - 1.
    const Eigen::VectorXf bias = parameters.bias_ih[index] + parameters.bias_hh[index];
    layer.bias = Eigen::VectorXf::Zero(4 * padded_hidden_);
    for (int j = 0; j < groups; ++j) {
      for (int gate = 0; gate < 4; ++gate) {
        for (int u = 0; u < kGroupUnits && j * kGroupUnits + u < h; ++u) {
          layer.bias(j * 4 * kGroupUnits + gate * kGroupUnits + u) = bias(gate * h + j * kGroupUnits + u);
        }
      }
    }
    layers_.push_back(std::move(layer));
  }
  head_weight_ = parameters.head_weight;
  head_bias_ = parameters.head_bias;
  x_mean_ = parameters.x_mean;
  x_std_ = parameters.x_std;
  y_mean_ = parameters.y_mean;
  y_std_ = parameters.y_std;
}

std::int64_t LstmModel::weight_bytes() const {
  std::int64_t bytes = static_cast<std::int64_t>(head_weight_.size() + head_bias_.size()) * 4;
  for (const Layer& layer : layers_) {
    bytes += layer.input.bytes() + layer.recurrent.bytes() + static_cast<std::int64_t>(layer.bias.size()) * 4;
  }
  return bytes;
}

std::int64_t LstmModel::recurrent_weight_bytes() const {
  std::int64_t bytes = 0;
  for (const Layer& layer : layers_) bytes += layer.recurrent.bytes();
  return bytes;
}

std::vector<LstmModel::HorizonStage> LstmModel::horizon_stages(int count, int history_rows) const {
  const int p = meta_.window;
  std::vector<HorizonStage> stages;
  if (history_rows > 0) stages.push_back({p, p - 1});  // the kept windows advanced by the new row
  for (int s = history_rows; s < count + p - 1; ++s) {
    const StageWindows w = stage_windows(s, count, p);
    stages.push_back({w.columns, w.recurrent});
  }
  return stages;
}

std::int64_t LstmModel::horizon_multiply_adds(int count, int history_rows) const {
  const std::int64_t h4 = 4 * static_cast<std::int64_t>(meta_.hidden), layers = meta_.layers;
  // Layer 0 projects the stage's row once, a later layer each window's input; the recurrent products skip the zero
  // first hidden state.
  std::int64_t total = 0;
  for (const HorizonStage& s : horizon_stages(count, history_rows)) {
    total += h4 * meta_.n_in + (layers - 1) * s.columns * h4 * meta_.hidden + layers * s.recurrent * h4 * meta_.hidden;
  }
  return total + count * static_cast<std::int64_t>(meta_.n_out) * meta_.hidden;  // the head of every window
}

LstmParameters LstmModel::parameters() const {
  if (precision_ != LstmPrecision::float32) {
    throw std::logic_error(std::string("Lstm: the weights of a model loaded with precision \"") +
                           precision_name(precision_) + "\" are rounded; load the file with precision \"float32\"");
  }
  LstmParameters p;
  p.meta = meta_;
  const int h = meta_.hidden, groups = padded_hidden_ / kGroupUnits;
  for (const Layer& layer : layers_) {
    p.weight_ih.push_back(layer.input.unpack(h));
    p.weight_hh.push_back(layer.recurrent.unpack(h));
    Eigen::VectorXf bias(4 * h);
    for (int j = 0; j < groups; ++j) {
      for (int gate = 0; gate < 4; ++gate) {
        for (int u = 0; u < kGroupUnits && j * kGroupUnits + u < h; ++u) {
          bias(gate * h + j * kGroupUnits + u) = layer.bias(j * 4 * kGroupUnits + gate * kGroupUnits + u);
        }
      }
    }
    p.bias_ih.push_back(bias);
    p.bias_hh.push_back(Eigen::VectorXf::Zero(4 * h));
  }
  p.head_weight = head_weight_;
  p.head_bias = head_bias_;
  p.x_mean = x_mean_;
  p.x_std = x_std_;
  p.y_mean = y_mean_;
  p.y_std = y_std_;
  return p;
}

// ---- LstmWorkspace ------------------------------------------------------------------------------------------------

// Work on one layer for `columns` columns (a column: one window at one time step), split into chunks of unit
// groups. A wavefront stage does all three parts at once; a single window projects its p inputs in one phase, then
// takes its p recurrent steps one phase each. Column c's gate pre-activations are column c of `gates`.
struct LstmWorkspace::Phase {
  const LstmModel::Layer* layer = nullptr;
  int columns = 0;
  bool project = false;       ///< gates = bias + W_ih input (else the gates already hold that)
  bool shared_input = false;  ///< every column has the same input (the first layer's row in a stage): projected once
  int recurrent_columns = 0;  ///< gates += W_hh hidden_in for the first recurrent_columns (the others start at 0)
  bool update_cells = false;  ///< the cell update: cell (in place) and hidden_out
  const float* input[LstmLimits::max_window] = {};      ///< per column, the layer's input (input_depth floats)
  const float* hidden_in[LstmLimits::max_window] = {};  ///< per column, the previous hidden state
  float* cell[LstmLimits::max_window] = {};             ///< per column, the cell state
  float* hidden_out[LstmLimits::max_window] = {};       ///< per column, the new hidden state
  float* gates = nullptr;                               ///< 4 padded_hidden x columns, column stride gate_stride
  Eigen::Index gate_stride = 0;
  int groups = 0, chunk_groups = 1;
};

void LstmWorkspace::run_phase_chunk(void* context, int chunk) {
  const Phase& ph = *static_cast<const Phase*>(context);
  const LstmModel::Layer& layer = *ph.layer;
  const int first = chunk * ph.chunk_groups, groups = std::min(ph.groups - first, ph.chunk_groups);
  constexpr int group_rows = 4 * kGroupUnits;
  const int rows = groups * group_rows;
  float* gates = ph.gates + first * group_rows;
  if (ph.project) {
    const int projected = ph.shared_input ? 1 : ph.columns;
    for (int c = 0; c < projected; ++c) {
      std::copy_n(layer.bias.data() + first * group_rows, rows, gates + c * ph.gate_stride);
    }
    layer.input.accumulate(first, groups, ph.input, projected, gates, ph.gate_stride);
    for (int c = projected; c < ph.columns; ++c) std::copy_n(gates, rows, gates + c * ph.gate_stride);
  }
  if (ph.recurrent_columns > 0) {
    layer.recurrent.accumulate(first, groups, ph.hidden_in, ph.recurrent_columns, gates, ph.gate_stride);
  }
  if (!ph.update_cells) return;
  for (int c = 0; c < ph.columns; ++c) {
    for (int j = first; j < first + groups; ++j) {
      lstm_kernels::update_cell(ph.gates + j * group_rows + c * ph.gate_stride, c >= ph.recurrent_columns,
                                ph.cell[c] + j * kGroupUnits, ph.hidden_out[c] + j * kGroupUnits);
    }
  }
}

LstmWorkspace::LstmWorkspace(std::shared_ptr<const LstmModel> model, int threads, const char* threads_field)
    : model_(std::move(model)) {
  if (!model_) throw std::invalid_argument("LstmWorkspace: no model given");
  if (threads < LstmLimits::min_threads || threads > LstmLimits::max_threads) {
    throw std::invalid_argument(std::string(threads_field) + ": expected " + std::to_string(LstmLimits::min_threads) +
                                ".." + std::to_string(LstmLimits::max_threads) + ", got " + std::to_string(threads));
  }
  const LstmModel& m = *model_;
  const int p = m.window(), hp = m.padded_hidden_;
  // One contiguous share of the unit groups per thread (a thread that is late leaves its share to the others).
  // Measured against chunks of 32 units claimed one by one (lstm_latency, 2 x 512, bfloat16, 2 threads, Zen 2):
  // 3.85 ms against 4.40 ms per horizon; each core streams one contiguous half of every matrix. Smaller shares do
  // not help when the second core is busy (a preempted worker holds its share whatever its size): there, one
  // thread is faster (step_latency, rti, busy loop on the worker's core: 8.1 ms with two threads, 7.0 ms with one).
  const int groups = hp / kGroupUnits;
  chunk_groups_ = (groups + threads - 1) / threads;
  input_ = Eigen::VectorXf::Zero(m.n_in());
  window_inputs_ = Eigen::MatrixXf::Zero(m.n_in(), p);
  gates_ = Eigen::MatrixXf::Zero(4 * hp, p);
  const auto layers = static_cast<std::size_t>(m.layers());
  for (auto& hidden : horizon_hidden_) hidden.assign(layers, Eigen::MatrixXf::Zero(hp, p));
  horizon_cell_.assign(layers, Eigen::MatrixXf::Zero(hp, p));
  history_rows_ = Eigen::MatrixXd::Zero(p, m.n_in());
  history_valid_from_ = p;  // nothing kept yet
  for (auto& hidden : history_hidden_) hidden.assign(layers, Eigen::MatrixXf::Zero(hp, p));
  history_cell_.assign(layers, Eigen::MatrixXf::Zero(hp, p));
  window_hidden_.assign(layers, Eigen::MatrixXf::Zero(hp, p));
  window_cell_ = Eigen::VectorXf::Zero(hp);
  head_output_ = Eigen::VectorXf::Zero(m.n_out());
  phase_ = std::make_unique<Phase>();
  if (threads > 1) team_ = std::make_unique<WorkerTeam>(threads, threads_field);
}

LstmWorkspace::~LstmWorkspace() = default;

int LstmWorkspace::threads() const { return team_ ? team_->threads() : 1; }

void LstmWorkspace::run_phase(Phase& phase) {
  phase.groups = model_->padded_hidden_ / kGroupUnits;
  phase.chunk_groups = chunk_groups_;
  phase.gate_stride = gates_.rows();
  const int chunks = (phase.groups + chunk_groups_ - 1) / chunk_groups_;
  if (team_) {
    team_->run(&run_phase_chunk, &phase, chunks);
  } else {
    for (int c = 0; c < chunks; ++c) run_phase_chunk(&phase, c);
  }
}

void LstmWorkspace::normalize_row(const Eigen::Ref<const Eigen::MatrixXd>& rows, int row) {
  const LstmModel& m = *model_;
  input_ = ((rows.row(row).transpose() - m.x_mean_).array() / m.x_std_.array()).matrix().cast<float>();
}

void LstmWorkspace::head_into(const float* last_hidden, Eigen::Ref<Eigen::VectorXd> out) {
  const LstmModel& m = *model_;
  head_output_.noalias() = m.head_weight_ * Eigen::Map<const Eigen::VectorXf>(last_hidden, m.hidden());
  head_output_ += m.head_bias_;
  out = (head_output_.cast<double>().array() * m.y_std_.array() + m.y_mean_.array()).matrix();
}

void LstmWorkspace::predict_into(const Eigen::Ref<const Eigen::MatrixXd>& window, Eigen::Ref<Eigen::VectorXd> out) {
  // Layer by layer: all p inputs projected at once (each weight of W_ih read once), then the p recurrent steps.
  // Column for column the same arithmetic as the horizon stages.
  const LstmModel& m = *model_;
  const int p = m.window();
  Eigen::MatrixXf& inputs = window_inputs_;
  for (int t = 0; t < p; ++t) {
    normalize_row(window, t);
    inputs.col(t) = input_;
  }
  Phase& ph = *phase_;
  for (std::size_t l = 0; l < m.layers_.size(); ++l) {
    ph.layer = &m.layers_[l];
    const Eigen::MatrixXf& below = l == 0 ? inputs : window_hidden_[l - 1];
    Eigen::MatrixXf& sequence = window_hidden_[l];
    ph.columns = p;
    ph.project = true;
    ph.shared_input = false;
    ph.recurrent_columns = 0;
    ph.update_cells = false;
    ph.gates = gates_.data();
    for (int t = 0; t < p; ++t) ph.input[t] = below.col(t).data();
    run_phase(ph);
    ph.columns = 1;
    ph.project = false;
    ph.update_cells = true;
    ph.cell[0] = window_cell_.data();
    for (int t = 0; t < p; ++t) {
      ph.recurrent_columns = t > 0 ? 1 : 0;
      ph.gates = gates_.col(t).data();
      ph.hidden_in[0] = t > 0 ? sequence.col(t - 1).data() : nullptr;
      ph.hidden_out[0] = sequence.col(t).data();
      run_phase(ph);
    }
  }
  head_into(window_hidden_.back().col(p - 1).data(), out);
  end_of_wide_vector_code();
}

bool LstmWorkspace::take_history(const Eigen::Ref<const Eigen::MatrixXd>& rows, int h) {
  const int p = model_->window();
  // rows 0 .. h-1 are history rows p-h .. p-1 (kept as they are), or p-h+1 .. p-1 and a new one (pushed).
  const auto kept_as = [&](int first_kept, int n) {
    for (int i = 0; i < n; ++i) {
      if (history_rows_.row(first_kept + i) != rows.row(i)) return false;
    }
    return true;
  };
  if (history_valid_from_ <= p - h && kept_as(p - h, h)) return true;
  if (history_valid_from_ <= p - h + 1 && kept_as(p - h + 1, h - 1)) {
    push_history(rows, h - 1);
    return true;
  }
  return false;
}

void LstmWorkspace::push_history(const Eigen::Ref<const Eigen::MatrixXd>& rows, int row) {
  // One stage of p columns: new entry e < p-1 is old entry e+1 advanced by the row (same column, its cell in
  // place, its hidden state into the other buffer); new entry p-1 starts at the row, in the dropped entry's column.
  const LstmModel& m = *model_;
  const int p = m.window(), read = history_buffer_, write = 1 - read;
  normalize_row(rows, row);
  Phase& ph = *phase_;
  ph.columns = p;
  ph.project = true;
  ph.recurrent_columns = p - 1;
  ph.update_cells = true;
  ph.gates = gates_.data();
  for (std::size_t l = 0; l < m.layers_.size(); ++l) {
    ph.layer = &m.layers_[l];
    ph.shared_input = l == 0;
    for (int c = 0; c < p; ++c) {
      const Eigen::Index column = (history_base_ + 1 + c) % p;
      ph.input[c] = l == 0 ? input_.data() : history_hidden_[write][l - 1].col(column).data();
      ph.hidden_in[c] = history_hidden_[read][l].col(column).data();
      ph.cell[c] = history_cell_[l].col(column).data();
      ph.hidden_out[c] = history_hidden_[write][l].col(column).data();
    }
    run_phase(ph);
  }
  history_base_ = (history_base_ + 1) % p;
  history_buffer_ = write;
  for (int r = 0; r + 1 < p; ++r) history_rows_.row(r) = history_rows_.row(r + 1);
  history_rows_.row(p - 1) = rows.row(row);
  history_valid_from_ = std::max(0, history_valid_from_ - 1);
}

void LstmWorkspace::copy_history(int h, int count, bool to_slots) {
  // The windows of stage h-1: l = max(0, h-p) .. min(count, h)-1, in slot l % p; window l is entry p-h+l.
  const LstmModel& m = *model_;
  const int p = m.window();
  for (std::size_t layer = 0; layer < m.layers_.size(); ++layer) {
    Eigen::MatrixXf& slot_hidden = horizon_hidden_[(h - 1) % 2][layer];
    Eigen::MatrixXf& kept_hidden = history_hidden_[history_buffer_][layer];
    for (int l = std::max(0, h - p); l < std::min(count, h); ++l) {
      const Eigen::Index slot = l % p, kept = (history_base_ + p - h + l) % p;
      if (to_slots) {
        slot_hidden.col(slot) = kept_hidden.col(kept);
        horizon_cell_[layer].col(slot) = history_cell_[layer].col(kept);
      } else {
        kept_hidden.col(kept) = slot_hidden.col(slot);
        history_cell_[layer].col(kept) = horizon_cell_[layer].col(slot);
      }
    }
  }
}

int LstmWorkspace::predict_horizon_stage(int stage, int count, const Eigen::Ref<const Eigen::MatrixXd>& rows,
                                         Eigen::Ref<Eigen::MatrixXd> outputs, int history_rows) {
  const LstmModel& m = *model_;
  const int p = m.window();
  const int h = count >= history_rows ? history_rows : 0;  // every window over the history must exist
  if (stage < h) {
    if (stage == 0) {
      history_taken_ = take_history(rows, h);
      if (history_taken_) ++history_reuses_;
    }
    if (history_taken_) {
      if (stage == h - 1) copy_history(h, count, true);
      const bool finishes = stage == p - 1;  // window 0 (h == p)
      if (finishes) head_into(horizon_hidden_[stage % 2].back().col(0).data(), outputs.col(0));
      end_of_wide_vector_code();
      return finishes ? 0 : -1;
    }
  }
  // Window l reads row `stage` at its time step stage - l and lives in slot l % p.
  const StageWindows windows = stage_windows(stage, count, p);
  const int first = windows.first, finished = stage - p + 1;
  normalize_row(rows, stage);
  Phase& ph = *phase_;
  ph.columns = windows.columns;
  ph.project = true;
  ph.recurrent_columns = windows.recurrent;
  ph.update_cells = true;
  ph.gates = gates_.data();
  for (std::size_t l = 0; l < m.layers_.size(); ++l) {
    ph.layer = &m.layers_[l];
    ph.shared_input = l == 0;
    Eigen::MatrixXf& write = horizon_hidden_[stage % 2][l];
    const Eigen::MatrixXf& read = horizon_hidden_[(stage + 1) % 2][l];
    for (int c = 0; c < ph.columns; ++c) {
      const Eigen::Index slot = (first + c) % p;
      ph.input[c] = l == 0 ? input_.data() : horizon_hidden_[stage % 2][l - 1].col(slot).data();
      ph.hidden_in[c] = read.col(slot).data();
      ph.cell[c] = horizon_cell_[l].col(slot).data();
      ph.hidden_out[c] = write.col(slot).data();
    }
    run_phase(ph);
  }
  if (stage == h - 1) {  // keep what the history stages computed
    copy_history(h, count, false);
    history_rows_.bottomRows(h) = rows.topRows(h);
    history_valid_from_ = p - h;
  }
  const bool finishes = finished >= 0 && finished < count;
  if (finishes) head_into(horizon_hidden_[stage % 2].back().col(finished % p).data(), outputs.col(finished));
  end_of_wide_vector_code();
  return finishes ? finished : -1;
}

// ---- Lstm ---------------------------------------------------------------------------------------------------------

Lstm::Lstm(std::shared_ptr<const LstmModel> model)
    : model_(std::move(model)), workspace_(std::make_unique<LstmWorkspace>(model_)) {}

Lstm::Lstm(const Lstm& other) : Lstm(other.model_) {}

Lstm& Lstm::operator=(const Lstm& other) {
  if (this != &other) *this = Lstm(other);
  return *this;
}

Lstm::~Lstm() = default;

Lstm Lstm::load(const std::string& path, LstmPrecision precision) {
  return Lstm(std::make_shared<const LstmModel>(LstmParameters::read(path), precision));
}

Lstm Lstm::random(const LstmMetadata& meta, std::uint64_t seed, double output_scale, LstmPrecision precision) {
  return Lstm(std::make_shared<const LstmModel>(LstmParameters::random(meta, seed, output_scale), precision));
}

Lstm Lstm::with_precision(LstmPrecision precision) const {
  if (precision == model_->precision()) return *this;
  return Lstm(std::make_shared<const LstmModel>(model_->parameters(), precision));
}

void Lstm::save(const std::string& path) const { model_->parameters().write(path); }

Eigen::VectorXd Lstm::predict(const Eigen::Ref<const Eigen::MatrixXd>& window) {
  if (window.rows() != this->window() || window.cols() != n_in()) {
    throw std::invalid_argument("Lstm.predict: window: expected shape (" + std::to_string(this->window()) + ", " +
                                std::to_string(n_in()) + "), got (" + std::to_string(window.rows()) + ", " +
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
  Eigen::VectorXd out(n_out());
  workspace_->predict_into(window, out);
  return out;
}

void Lstm::predict_into(const Eigen::Ref<const Eigen::MatrixXd>& window, Eigen::Ref<Eigen::VectorXd> out) {
  workspace_->predict_into(window, out);
}

int Lstm::predict_horizon_stage(int stage, int count, const Eigen::Ref<const Eigen::MatrixXd>& rows,
                                Eigen::Ref<Eigen::MatrixXd> outputs) {
  return workspace_->predict_horizon_stage(stage, count, rows, outputs, 0);
}

void Lstm::predict_autoregressive_into(Eigen::Ref<Eigen::MatrixXd> rows, int count, int feedback_column,
                                       Eigen::Ref<Eigen::MatrixXd> outputs) {
  const int p = window(), n_in = this->n_in(), n_out = this->n_out();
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
    const int finished = workspace_->predict_horizon_stage(stage, count, rows, outputs, 0);
    if (finished >= 0 && finished + p < rows.rows()) {
      rows.row(finished + p).segment(feedback_column, n_out) = outputs.col(finished).transpose();
    }
  }
}

}  // namespace lbmpc
