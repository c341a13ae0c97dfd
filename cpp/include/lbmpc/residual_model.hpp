#pragma once
// The contract between a learned one-step residual model and its users (the controller, the reference planner, the
// training code in Python): the feature layout of a model's input rows, defined here once (Python reads it through
// lbmpc._core.FeatureLayout), and the ResidualModel interface.
#include "lbmpc/eigen_abi.hpp"
#include <Eigen/Core>
#include <array>
#include <string>

namespace lbmpc {

/// The known feature sets of a residual model's input rows.
inline constexpr std::array<const char*, 2> kFeatureSets = {"paper", "state"};

/// Where a feature row keeps its parts. Row k of a trajectory describes sample k: the state x_k (only in the "state"
/// set), the measured residual dx_k = x_k - f_nom(x_{k-1}, u_{k-1}) and the input u_k applied at sample k [N m].
/// A window is p consecutive rows (oldest first); its target is dx_{k+1} of its last row's sample k.
///   "paper": [dx_k, u_k]        (the paper's eq. 14, without the predicted u)
///   "state": [x_k, dx_k, u_k]
struct FeatureLayout {
  std::string feature_set;  ///< "paper" or "state"
  int nx = 0;               ///< state dimension
  int nu = 0;               ///< input dimension
  int x_column = -1;        ///< first of the nx columns of x_k; -1: the set has no state
  int dx_column = 0;        ///< first of the nx columns of dx_k
  int u_column = 0;         ///< first of the nu columns of u_k
  int width = 0;            ///< columns per row (a model's n_in)

  bool has_state() const { return x_column >= 0; }
  /// The layout of `feature_set` for nx states and nu inputs. Throws std::invalid_argument naming the bad argument
  /// (feature_set not in kFeatureSets, nx or nu outside 1..64).
  static FeatureLayout of(const std::string& feature_set, int nx, int nu = 2);
};

/// Description of a learned one-step residual model.
struct ResidualModelInfo {
  std::string feature_set;          ///< layout of its rows (FeatureLayout::of(feature_set, n_out, nu))
  int window = 0;                   ///< p, rows per prediction, >= 1
  int n_in = 0;                     ///< feature columns (the layout's width)
  int n_out = 0;                    ///< outputs (= nx: the residual dx)
  double dt = 0.0;                  ///< sampling time it was trained at [s]
  std::string nominal_fingerprint;  ///< ArmParams::fingerprint() of the nominal model it corrects
};

/// A learned residual model: a window of raw feature rows (p x n_in, oldest first) -> the raw residual dx_{k+1}
/// (n_out) of the sample after the window's last row. Implementations used in the control loop must not allocate in
/// predict_into, predict_horizon_stage and row_jacobian_into.
class ResidualModel {
 public:
  virtual ~ResidualModel() = default;
  virtual const ResidualModelInfo& info() const = 0;
  /// window: p x n_in raw rows (may be a row block of a larger column-major matrix); out: n_out.
  virtual void predict_into(const Eigen::Ref<const Eigen::MatrixXd>& window, Eigen::Ref<Eigen::VectorXd> out) = 0;
  /// Stage `stage` (0 .. count+p-2, called in order) of `count` autoregressive windows over `rows` (window l =
  /// rows l .. l+p-1; rows 0 .. stage are final): returns the window that finished, stage - p + 1, with its output
  /// in outputs.col of it (n_out x count), or -1. The default predicts that window with predict_into; a model may
  /// instead advance every window that reads row `stage` at once (the LSTM's wavefront). history_rows (0 .. p):
  /// rows 0 .. history_rows-1 are finished samples, which the controller's next horizon passes again moved up by
  /// one (ResidualPredictor); a model may keep its work on them (the LSTM does) but must give the same outputs.
  virtual int predict_horizon_stage(int stage, int count, const Eigen::Ref<const Eigen::MatrixXd>& rows,
                                    Eigen::Ref<Eigen::MatrixXd> outputs, int history_rows);
  /// Whether row_jacobian_into gives exact derivatives.
  virtual bool has_row_jacobian() const { return false; }
  /// Derivatives of the prediction of `window` with respect to its last row's state and input: d_x = d dx_{k+1} /
  /// d x_k (n_out x nx; zero for a set without state) and d_u = d dx_{k+1} / d u_k (n_out x nu). The default throws
  /// std::logic_error (has_row_jacobian() is false).
  virtual void row_jacobian_into(const Eigen::Ref<const Eigen::MatrixXd>& window, Eigen::Ref<Eigen::MatrixXd> d_x,
                                 Eigen::Ref<Eigen::MatrixXd> d_u);
};

}  // namespace lbmpc
