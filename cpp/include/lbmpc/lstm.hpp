#pragma once
// Forward pass of the residual LSTM exported by lbmpc.learning.export (PyTorch nn.LSTM + Linear head), float32.
#include "lbmpc/eigen_abi.hpp"
#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

namespace lbmpc {

/// What a weight file says about the model (all checked at load).
struct LstmMetadata {
  std::string feature_set;          ///< "paper": row = [dx (nx), u (2)]; "state": row = [x (nx), dx (nx), u (2)]
  int window = 5;                   ///< p, rows per window (oldest first), 1..64
  int n_in = 0, n_out = 0, hidden = 0, layers = 0;  ///< n_in from feature_set and nx; hidden 8..1024; layers 1..3
  int nx = 0;                       ///< state dimension of the arm the residual belongs to (n_out == nx)
  double dt = 0.01;                 ///< sampling time the model was trained at [s]
  std::string nominal_fingerprint;  ///< ArmParams::fingerprint() of the nominal model

  /// Feature width of a feature set for state dimension nx: paper nx + 2, state 2 nx + 2; 0 if unknown.
  static int feature_width(const std::string& feature_set, int nx);
  /// Throws std::invalid_argument naming the first bad field, its allowed range and its value.
  void validate() const;
};

/// File format identifiers written to and required in the safetensors __metadata__.
constexpr const char* kLstmFormatName = "lbmpc.residual_lstm";
constexpr const char* kLstmFormatVersion = "1";

/// Residual LSTM: window (p x n_in raw features) -> z-score -> stacked LSTM -> last hidden state -> Linear ->
/// inverse z-score -> raw residual dx (n_out). Weights are constant after load; the buffers are per instance, so
/// predict is not thread-safe on one instance (copy it per thread). Copyable and movable.
class Lstm {
 public:
  /// Reads and validates a file written by lbmpc.learning.export (or save()). Throws FileOpenError (unreadable)
  /// or FileFormatError (any invalid content, naming the file and the problem).
  static Lstm load(const std::string& path);
  /// Random weights U(-1/sqrt(hidden), 1/sqrt(hidden)) and a random normalization (benchmarks, tests). n_in and
  /// n_out may be 0 (derived from feature_set and nx) or must match them. std::invalid_argument if meta is bad.
  /// output_scale multiplies the drawn output normalization (mean and spread), i.e. every output.
  static Lstm random(const LstmMetadata& meta, std::uint64_t seed, double output_scale = 1.0);
  /// Writes the model in the format load() reads (biases summed into bias_ih, bias_hh zero).
  void save(const std::string& path) const;

  const LstmMetadata& metadata() const { return meta_; }
  int window() const { return meta_.window; }
  int n_in() const { return meta_.n_in; }
  int n_out() const { return meta_.n_out; }
  int hidden() const { return meta_.hidden; }
  int layers() const { return meta_.layers; }
  /// Float32 values stored per window prediction (all weight matrices and biases) [bytes].
  std::int64_t weight_bytes() const;

  /// raw features (window x n_in, oldest row first) -> raw residual dx (n_out). Checks shape and finiteness
  /// (std::invalid_argument).
  Eigen::VectorXd predict(const Eigen::Ref<const Eigen::MatrixXd>& window);
  /// Same without checks or allocation; `window` may be a row block of a larger column-major matrix.
  void predict_into(const Eigen::Ref<const Eigen::MatrixXd>& window, Eigen::Ref<Eigen::VectorXd> out);

  /// `count` autoregressive windows over one matrix of raw feature rows (at least count + p - 1 rows, n_in
  /// columns): window l = rows l .. l+p-1; its output (n_out) goes to outputs.col(l) (n_out x count) and, if row
  /// l+p exists, into that row's columns feedback_column .. feedback_column+n_out-1 before the row is read.
  /// Equal, to float rounding, to `count` predict_into calls with that feedback. If a layer is too large for the
  /// cache the windows run as a wavefront: stage s advances each of the (up to p) windows that read row s by one
  /// time step, so every weight matrix is read once per stage (count + p - 1 times) instead of about p times per
  /// window. Checks shapes, ranges and finiteness (std::invalid_argument); allocates nothing after the checks.
  void predict_autoregressive_into(Eigen::Ref<Eigen::MatrixXd> rows, int count, int feedback_column,
                                   Eigen::Ref<Eigen::MatrixXd> outputs);
  /// Stage `stage` (0 .. count+p-2, called in order; 0 starts a horizon) of the same pass, for rows that are
  /// completed one at a time (the "state" features need the predicted state of each row): rows 0 .. stage must be
  /// final. Returns the window that finished (stage - p + 1, its output in outputs.col of it) or -1. No checks.
  int predict_horizon_stage(int stage, int count, const Eigen::Ref<const Eigen::MatrixXd>& rows,
                            Eigen::Ref<Eigen::MatrixXd> outputs);
  /// Whether predict_autoregressive_into runs the wavefront (some layer does not fit in the cache).
  bool uses_wavefront() const { return uses_wavefront_; }

 private:
  struct Layer {
    Eigen::MatrixXf w_input;      ///< 4H x n_in(layer), gate rows reordered to [i, f, o, g]
    Eigen::MatrixXf w_recurrent;  ///< 4H x H, same row order
    Eigen::VectorXf bias;         ///< 4H, bias_ih + bias_hh, same row order
    // Fused form of a layer small enough for L2 with H a multiple of the SIMD width U (empty otherwise): rows in
    // unit-group order, group j = [i, f, o, g] of units jU..jU+U-1, so one group's gates are 4 SIMD packets.
    Eigen::VectorXf w_input_packed;      ///< 4H * n_in(layer): per group, per input k, its 4U weights of column k
    Eigen::VectorXf w_recurrent_packed;  ///< 4H * H, same packing
    Eigen::VectorXf bias_grouped;        ///< 4H, unit-group row order
    // Row panels of a layer too large for the cache (empty otherwise), for the wavefront: panel b = rows b R ..
    // b R + R - 1 column after column (R = 64 rows with AVX-512), each panel one contiguous stream.
    Eigen::VectorXf w_input_panels;      ///< 4H * n_in(layer), layers after the first only
    Eigen::VectorXf w_recurrent_panels;  ///< 4H * H
  };
  Lstm() = default;
  void prepare_layers();  ///< fills the fused form of the layers that qualify (after the weights are set)
  void allocate_buffers();
  /// One layer in the fused form: layer_input (n_in(layer) x p) -> sequence_ (H x p).
  void run_grouped_layer(const Layer& layer, const Eigen::MatrixXf& layer_input);
  /// One wavefront stage on the normalized row input_.col(0): the windows first..last (slots window % p) advance
  /// one time step through every layer.
  void run_wavefront_stage(int first_window, int last_window);
  /// Linear head and inverse z-score of the last layer's hidden state (H) -> raw output (n_out).
  void head_into(const Eigen::Ref<const Eigen::VectorXf>& last_hidden, Eigen::Ref<Eigen::VectorXd> out);

  LstmMetadata meta_;
  std::vector<Layer> layers_;
  Eigen::MatrixXf head_weight_;  ///< n_out x H
  Eigen::VectorXf head_bias_;    ///< n_out
  Eigen::VectorXd x_mean_, x_std_, y_mean_, y_std_;

  // Workspace, sized at load.
  Eigen::MatrixXf input_;        ///< n_in x p, normalized features, one column per time step
  Eigen::MatrixXf projection_;   ///< 4H x p, input projection plus bias of the current layer
  Eigen::MatrixXf sequence_;     ///< H x p, hidden states of the current layer
  Eigen::VectorXf gates_;        ///< 4H
  Eigen::VectorXf cell_;         ///< H
  Eigen::VectorXf output_;       ///< n_out, normalized prediction
  bool uses_wavefront_ = false;
  // Wavefront state: window l lives in slot l % p; per layer, hidden and cell state of each slot.
  std::vector<Eigen::MatrixXf> slot_hidden_, slot_cell_;  ///< per layer, H x p
  Eigen::MatrixXf slot_gates_;                            ///< 4H x p
  Eigen::VectorXf row_projection_;                        ///< 4H, first layer's input projection of the row
};

}  // namespace lbmpc
