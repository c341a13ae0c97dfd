#pragma once
// The residual LSTM exported by lbmpc.learning.export (PyTorch nn.LSTM + Linear head): a constant, shareable model
// (LstmModel: metadata, normalization, weights in the kernels' layout and precision), a per-user workspace
// (LstmWorkspace: buffers, optional worker threads) and Lstm, one of each (the Python lbmpc.Lstm).
#include "lbmpc/eigen_abi.hpp"
#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "lbmpc/lstm_kernels.hpp"

namespace lbmpc {

class WorkerTeam;

/// The sizes a residual LSTM may have (checked at load and by Python's ResidualLSTM, which reads them from here).
struct LstmLimits {
  static constexpr int min_hidden = 8, max_hidden = 1024;  ///< units per layer
  static constexpr int min_layers = 1, max_layers = 3;     ///< stacked LSTM layers
  static constexpr int min_window = 1, max_window = 64;    ///< p, rows per window
  static constexpr int min_nx = 1, max_nx = 64;            ///< state dimension (n_out)
  static constexpr int min_threads = 1, max_threads = 64;  ///< threads of one workspace (the caller included)
};

/// What a weight file says about the model (all checked at load).
struct LstmMetadata {
  std::string feature_set;          ///< row layout: FeatureLayout::of(feature_set, nx) (residual_model.hpp)
  int window = 5;                   ///< p, rows per window (oldest first), LstmLimits
  int n_in = 0, n_out = 0, hidden = 0, layers = 0;  ///< n_in: the layout's width; n_out = nx; hidden, layers: LstmLimits
  int nx = 0;                       ///< state dimension of the arm the residual belongs to (n_out == nx)
  double dt = 0.01;                 ///< sampling time the model was trained at [s]
  std::string nominal_fingerprint;  ///< ArmParams::fingerprint() of the nominal model

  /// Throws std::invalid_argument naming the first bad field, its allowed range and its value.
  void validate() const;
};

/// File format identifiers written to and required in the safetensors __metadata__.
constexpr const char* kLstmFormatName = "lbmpc.residual_lstm";
constexpr const char* kLstmFormatVersion = "1";

/// The weights as exported, float32 in PyTorch's layout (gate rows [i, f, g, o]; lstm_file.cpp reads and writes them).
struct LstmParameters {
  LstmMetadata meta;
  std::vector<Eigen::MatrixXf> weight_ih;  ///< per layer, 4H x n_in(layer) (n_in, then H)
  std::vector<Eigen::MatrixXf> weight_hh;  ///< per layer, 4H x H
  std::vector<Eigen::VectorXf> bias_ih, bias_hh;  ///< per layer, 4H
  Eigen::MatrixXf head_weight;                    ///< n_out x H
  Eigen::VectorXf head_bias;                      ///< n_out
  Eigen::VectorXd x_mean, x_std;                  ///< n_in, feature z-score (std > 0)
  Eigen::VectorXd y_mean, y_std;                  ///< n_out, target z-score (std > 0)

  /// Reads and validates a file written by lbmpc.learning.export (or write()). Throws FileOpenError (unreadable)
  /// or FileFormatError (any invalid content, naming the file and the problem).
  static LstmParameters read(const std::string& path);
  /// Writes the format read() reads (biases summed into bias_ih, bias_hh zero).
  void write(const std::string& path) const;
  /// Random weights U(-1/sqrt(hidden), 1/sqrt(hidden)) and a random normalization (benchmarks, tests). n_in and
  /// n_out may be 0 (derived from feature_set and nx) or must match them. std::invalid_argument if meta is bad.
  /// output_scale (> 0) multiplies the drawn output normalization (mean and spread), i.e. every output.
  static LstmParameters random(const LstmMetadata& meta, std::uint64_t seed, double output_scale = 1.0);
  /// Throws std::invalid_argument naming the first tensor whose shape does not fit the (valid) metadata.
  void validate_shapes() const;
};

/// Residual LSTM, constant: window (p x n_in raw features) -> z-score -> stacked LSTM -> last hidden state ->
/// Linear -> inverse z-score -> raw residual dx (n_out). Holds each weight once, in the layout of the gate kernel
/// (lstm_kernels.hpp) and in the precision chosen at construction; immutable, so one instance (behind a
/// shared_ptr) serves any number of workspaces and threads.
class LstmModel {
 public:
  /// Validates `parameters` (std::invalid_argument) and converts the gate weights to `precision`.
  LstmModel(const LstmParameters& parameters, LstmPrecision precision);

  const LstmMetadata& metadata() const { return meta_; }
  LstmPrecision precision() const { return precision_; }
  int window() const { return meta_.window; }
  int n_in() const { return meta_.n_in; }
  int n_out() const { return meta_.n_out; }
  int hidden() const { return meta_.hidden; }
  int layers() const { return meta_.layers; }
  /// Bytes of all weights as stored (gate matrices in the precision, biases and head in float32) [bytes]: what one
  /// pass over the model reads.
  std::int64_t weight_bytes() const;
  /// Bytes of the recurrent matrices W_hh alone [bytes].
  std::int64_t recurrent_weight_bytes() const;
  /// One wavefront stage: `columns` windows read the stage's row, `recurrent` of them past their first step (the
  /// newest starts at zero state, so its recurrent product is skipped).
  struct HorizonStage {
    int columns = 0, recurrent = 0;
  };
  /// The stages that do work for `count` autoregressive windows (LstmWorkspace::predict_horizon_stage), from scratch,
  /// or with `history_rows` > 0 from the kept history moved up by one: one stage of p columns for the new row, then
  /// the stages from history_rows on.
  std::vector<HorizonStage> horizon_stages(int count, int history_rows = 0) const;
  /// Multiply-adds of horizon_stages(count, history_rows) and the head of every window.
  std::int64_t horizon_multiply_adds(int count, int history_rows = 0) const;
  /// The weights in PyTorch's layout, exact for float32; std::logic_error for a reduced precision (its rounded
  /// weights are not the file's).
  LstmParameters parameters() const;

 private:
  friend class LstmWorkspace;
  struct Layer {
    int input_depth = 0;       ///< n_in(layer): n_in, then H
    lstm_kernels::GatePanels input;  ///< W_ih in unit-group panels
    lstm_kernels::GatePanels recurrent;  ///< W_hh in unit-group panels
    Eigen::VectorXf bias;      ///< 4 padded_hidden, bias_ih + bias_hh in unit-group row order
  };
  LstmMetadata meta_;
  LstmPrecision precision_;
  int padded_hidden_ = 0;      ///< H rounded up to whole unit groups (the padding units stay exactly zero)
  std::vector<Layer> layers_;
  Eigen::MatrixXf head_weight_;  ///< n_out x H
  Eigen::VectorXf head_bias_;    ///< n_out
  Eigen::VectorXd x_mean_, x_std_, y_mean_, y_std_;
};

/// What one user of a model owns: the buffers of a prediction and, with threads > 1, a team of threads - 1 pinned
/// worker threads that share every layer's unit groups with the caller (created here, stopped and joined by the
/// destructor; idle workers sleep). Results are bit-identical for any number of threads, and identical between
/// predict_into and the horizon stages. Not copyable; one caller at a time.
class LstmWorkspace {
 public:
  /// threads: LstmLimits (std::invalid_argument naming `threads_field`, e.g. "MpcSettings.lstm_threads").
  explicit LstmWorkspace(std::shared_ptr<const LstmModel> model, int threads = 1,
                         const char* threads_field = "threads");
  ~LstmWorkspace();
  LstmWorkspace(const LstmWorkspace&) = delete;
  LstmWorkspace& operator=(const LstmWorkspace&) = delete;

  const LstmModel& model() const { return *model_; }
  const std::shared_ptr<const LstmModel>& shared_model() const { return model_; }
  int threads() const;

  /// raw features (window x n_in, oldest row first; may be a row block of a larger column-major matrix) -> raw
  /// residual dx (n_out). No checks, no allocation.
  void predict_into(const Eigen::Ref<const Eigen::MatrixXd>& window, Eigen::Ref<Eigen::VectorXd> out);
  /// Stage `stage` (0 .. count+p-2, called in order; 0 starts a horizon) of `count` autoregressive windows over
  /// `rows` (window l = rows l .. l+p-1; rows 0 .. stage must be final): every window that reads row `stage`
  /// advances one time step through every layer (a wavefront: each weight matrix is read once per stage). Returns
  /// the window that finished (stage - p + 1, its output in outputs.col of it, n_out x count) or -1. count <= the
  /// horizon it was sized for is not required; no checks, no allocation.
  /// history_rows (0 .. p): rows 0 .. history_rows-1 are finished samples (ResidualModel::predict_horizon_stage).
  /// The workspace keeps every window's state over the last p of them: if they are the rows of the previous
  /// horizon's history, or those moved up by one, stages 0 .. history_rows-1 reuse that state (after one stage of
  /// p columns for the new row) instead of recomputing it; otherwise they run as usual and the state is kept.
  /// Bit-identical either way (every column's arithmetic is the same); the rows are compared, not trusted.
  int predict_horizon_stage(int stage, int count, const Eigen::Ref<const Eigen::MatrixXd>& rows,
                            Eigen::Ref<Eigen::MatrixXd> outputs, int history_rows);
  /// Horizons whose history stages were served from the kept state, since construction.
  long history_reuses() const { return history_reuses_; }

 private:
  struct Phase;
  static void run_phase_chunk(void* phase, int chunk);
  void run_phase(Phase& phase);
  /// The z-scored row `row` of `rows` as floats into input_.
  void normalize_row(const Eigen::Ref<const Eigen::MatrixXd>& rows, int row);
  void head_into(const float* last_hidden, Eigen::Ref<Eigen::VectorXd> out);
  /// Stage 0 of a horizon with h history rows: whether the kept history serves them (after pushing one new row).
  bool take_history(const Eigen::Ref<const Eigen::MatrixXd>& rows, int h);
  /// The kept windows advanced by one finished row (`rows` row `row`), the oldest dropped, a new one started.
  void push_history(const Eigen::Ref<const Eigen::MatrixXd>& rows, int row);
  /// Between the horizon slots of stage h - 1 and the kept history: to_slots copies kept -> slots, else back.
  void copy_history(int h, int count, bool to_slots);

  std::shared_ptr<const LstmModel> model_;
  std::unique_ptr<WorkerTeam> team_;  ///< null with one thread
  int chunk_groups_ = 1;              ///< unit groups per chunk of work
  // Buffers, sized for the model.
  Eigen::VectorXf input_;        ///< n_in, the normalized feature row of the stage
  Eigen::MatrixXf window_inputs_;  ///< n_in x p, the normalized rows of predict_into's window
  Eigen::MatrixXf gates_;        ///< 4 padded_hidden x p, gate pre-activations of a phase, unit-group row order
  // The horizon's windows: window l in slot (column) l % p; per layer, hidden states of stage s in [s % 2].
  std::vector<Eigen::MatrixXf> horizon_hidden_[2];  ///< per layer, padded_hidden x p
  std::vector<Eigen::MatrixXf> horizon_cell_;       ///< per layer, padded_hidden x p
  // The kept history: its p rows (history_rows_, raw, oldest first; entries below history_valid_from_ unknown) and
  // per layer the state of the window that starts at each of them after the newest one. Entry e (starting at row e)
  // lives in column (history_base_ + e) % p; hidden states in buffer history_buffer_ (the other one is written by a
  // push).
  Eigen::MatrixXd history_rows_;                     ///< p x n_in
  int history_valid_from_ = 0, history_base_ = 0, history_buffer_ = 0;
  std::vector<Eigen::MatrixXf> history_hidden_[2];  ///< per layer, padded_hidden x p
  std::vector<Eigen::MatrixXf> history_cell_;       ///< per layer, padded_hidden x p
  bool history_taken_ = false;                      ///< this horizon's history stages come from the kept state
  long history_reuses_ = 0;
  // predict_into's window (its own buffers, so it may run between the stages of a horizon).
  std::vector<Eigen::MatrixXf> window_hidden_;  ///< per layer, padded_hidden x p: the hidden state of each step
  Eigen::VectorXf window_cell_;                 ///< padded_hidden, the cell state of the current layer
  Eigen::VectorXf head_output_;  ///< n_out
  std::unique_ptr<Phase> phase_;
};

/// One model and one single-thread workspace: the Python lbmpc.Lstm, tests and benchmarks. A copy shares the model
/// and gets its own workspace.
class Lstm {
 public:
  /// LstmParameters::read, then the gate weights in `precision` (FileOpenError, FileFormatError).
  static Lstm load(const std::string& path, LstmPrecision precision = kDefaultLstmPrecision);
  /// LstmParameters::random in `precision` (float32 unless told: tests compare it with references).
  static Lstm random(const LstmMetadata& meta, std::uint64_t seed, double output_scale = 1.0,
                     LstmPrecision precision = LstmPrecision::float32);
  explicit Lstm(std::shared_ptr<const LstmModel> model);
  Lstm(const Lstm& other);
  Lstm& operator=(const Lstm& other);
  Lstm(Lstm&&) noexcept = default;
  Lstm& operator=(Lstm&&) noexcept = default;
  ~Lstm();

  /// The same weights in another precision (from this model's float32 weights: std::logic_error otherwise).
  Lstm with_precision(LstmPrecision precision) const;
  /// Writes the model in the format load() reads; std::logic_error unless the precision is float32.
  void save(const std::string& path) const;

  const std::shared_ptr<const LstmModel>& model() const { return model_; }
  const LstmMetadata& metadata() const { return model_->metadata(); }
  LstmPrecision precision() const { return model_->precision(); }
  int window() const { return model_->window(); }
  int n_in() const { return model_->n_in(); }
  int n_out() const { return model_->n_out(); }
  int hidden() const { return model_->hidden(); }
  int layers() const { return model_->layers(); }
  std::int64_t weight_bytes() const { return model_->weight_bytes(); }  ///< LstmModel::weight_bytes [bytes]

  /// raw features (window x n_in, oldest row first) -> raw residual dx (n_out). Checks shape and finiteness
  /// (std::invalid_argument).
  Eigen::VectorXd predict(const Eigen::Ref<const Eigen::MatrixXd>& window);
  /// LstmWorkspace::predict_into (no checks, no allocation).
  void predict_into(const Eigen::Ref<const Eigen::MatrixXd>& window, Eigen::Ref<Eigen::VectorXd> out);
  /// `count` autoregressive windows over one matrix of raw feature rows (at least count + p - 1 rows, n_in
  /// columns): window l = rows l .. l+p-1; its output (n_out) goes to outputs.col(l) (n_out x count) and, if row
  /// l+p exists, into that row's columns feedback_column .. feedback_column+n_out-1 before the row is read.
  /// Identical to `count` predict_into calls with that feedback. Checks shapes, ranges and finiteness
  /// (std::invalid_argument); allocates nothing after the checks.
  void predict_autoregressive_into(Eigen::Ref<Eigen::MatrixXd> rows, int count, int feedback_column,
                                   Eigen::Ref<Eigen::MatrixXd> outputs);
  /// LstmWorkspace::predict_horizon_stage.
  int predict_horizon_stage(int stage, int count, const Eigen::Ref<const Eigen::MatrixXd>& rows,
                            Eigen::Ref<Eigen::MatrixXd> outputs);
  /// Always true: the horizon runs as a wavefront for every size (kept for existing callers).
  bool uses_wavefront() const { return true; }

 private:
  std::shared_ptr<const LstmModel> model_;
  std::unique_ptr<LstmWorkspace> workspace_;
};

}  // namespace lbmpc
