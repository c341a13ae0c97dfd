#include "lbmpc/condenser.hpp"

#include <stdexcept>
#include <type_traits>
#include <string>

namespace lbmpc {

namespace {

/// f(std::integral_constant<int, nx>) for the arm's state sizes (6, 8, 10, 12), else with Eigen::Dynamic.
template <class F>
void with_state_size(int nx, F&& f) {
  switch (nx) {
    case 6:
      return f(std::integral_constant<int, 6>{});
    case 8:
      return f(std::integral_constant<int, 8>{});
    case 10:
      return f(std::integral_constant<int, 10>{});
    case 12:
      return f(std::integral_constant<int, 12>{});
    default:
      return f(std::integral_constant<int, Eigen::Dynamic>{});
  }
}

/// An nx x cols column block of a column-major matrix with `stride` rows, nx known at compile time or Dynamic.
template <int NX>
using Panel = Eigen::Map<Eigen::Matrix<double, NX, Eigen::Dynamic>, 0, Eigen::OuterStride<>>;
template <int NX>
using ConstPanel = Eigen::Map<const Eigen::Matrix<double, NX, Eigen::Dynamic>, 0, Eigen::OuterStride<>>;
template <int NX>
Panel<NX> panel(double* data, int nx, int cols, Eigen::Index stride) {
  return Panel<NX>(data, nx, cols, Eigen::OuterStride<>(stride));
}
template <int NX>
ConstPanel<NX> panel(const double* data, int nx, int cols, Eigen::Index stride) {
  return ConstPanel<NX>(data, nx, cols, Eigen::OuterStride<>(stride));
}
/// An nx x nx block (a stage Jacobian or Hessian) of a matrix with nx rows.
template <int NX>
Eigen::Map<const Eigen::Matrix<double, NX, NX>> square(const double* data, int nx) {
  return Eigen::Map<const Eigen::Matrix<double, NX, NX>>(data, nx, nx);
}

/// dst (+)= a b for a small nx x nx `a`: with nx fixed a coefficient-based product (inner loop unrolled, no
/// packing), else Eigen's blocked product. Measured at nx = 8, H = 20: condense() 453k -> 240k instructions.
template <int NX, class Dst, class A, class B>
void multiply(Dst&& dst, const A& a, const B& b, bool add) {
  if constexpr (NX == Eigen::Dynamic) {
    if (add) {
      dst.noalias() += a * b;
    } else {
      dst.noalias() = a * b;
    }
  } else {
    if (add) {
      dst.noalias() += a.lazyProduct(b);
    } else {
      dst.noalias() = a.lazyProduct(b);
    }
  }
}

void require_sizes(int nx, int nu, int horizon) {
  if (nx < 1 || nu < 1 || horizon < 1) {
    throw std::invalid_argument("Condenser: nx, nu and horizon must be >= 1, got nx=" + std::to_string(nx) +
                                ", nu=" + std::to_string(nu) + ", horizon=" + std::to_string(horizon));
  }
}
}  // namespace

LinearizedPrediction::LinearizedPrediction(int nx_, int nu_, int horizon_)
    : nx(nx_),
      nu(nu_),
      horizon(horizon_),
      A(Eigen::MatrixXd::Zero(nx_, nx_ * horizon_)),
      B(Eigen::MatrixXd::Zero(nx_, nu_ * horizon_)),
      states(Eigen::MatrixXd::Zero(nx_, horizon_ + 1)),
      tip(Eigen::MatrixXd::Zero(2, horizon_)),
      tip_jacobian(Eigen::MatrixXd::Zero(2, nx_ * horizon_)),
      u_guess(Eigen::MatrixXd::Zero(nu_, horizon_)),
      u_prev(Eigen::VectorXd::Zero(nu_)) {
  require_sizes(nx_, nu_, horizon_);
}

CondenserCost::CondenserCost(int nx, int nu, int horizon)
    : tip_ref(Eigen::MatrixXd::Zero(2, horizon)),
      state_ref(Eigen::MatrixXd::Zero(nx, horizon)),
      tip_weight(Eigen::Matrix2d::Identity()),
      state_weight(Eigen::VectorXd::Zero(nx)),
      terminal_weight(Eigen::MatrixXd::Zero(nx, nx)),
      du_weight(Eigen::VectorXd::Ones(nu)),
      du_ref(Eigen::MatrixXd::Zero(nu, horizon)) {
  require_sizes(nx, nu, horizon);
}

Condenser::Condenser(int nx, int nu, int horizon) : nx_(nx), nu_(nu), horizon_(horizon) {
  require_sizes(nx, nu, horizon);
  const int n = nu * horizon;
  sensitivity_ = Eigen::MatrixXd::Zero(nx * horizon, nx + n);
  stage_hessian_ = Eigen::MatrixXd::Zero(nx, nx * horizon);
  stage_gradient_ = Eigen::MatrixXd::Zero(nx, horizon);
  costate_ = Eigen::MatrixXd::Zero(nx, horizon);
  for (Eigen::MatrixXd& rows : hessian_rows_) rows = Eigen::MatrixXd::Zero(nx, nx + n);
  input_hessian_ = Eigen::MatrixXd::Zero(n, nx + n);
  input_gradient_ = Eigen::VectorXd::Zero(n);
  input_offset_ = Eigen::VectorXd::Zero(n);
  input_scratch_ = Eigen::VectorXd::Zero(n);
  state_scratch_ = Eigen::VectorXd::Zero(nx * horizon);
  state_error_ = Eigen::VectorXd::Zero(nx);
  weighted_state_error_ = Eigen::VectorXd::Zero(nx);
  weighted_jacobian_ = Eigen::MatrixXd::Zero(2, nx);
  P_ = Eigen::MatrixXd::Zero(n, n);
  q_ = Eigen::VectorXd::Zero(n);
  q_state_gain_ = Eigen::MatrixXd::Zero(n, nx);
  constant_state_gradient_ = Eigen::VectorXd::Zero(nx);
  constant_state_hessian_ = Eigen::MatrixXd::Zero(nx, nx);
  constraints_ = Eigen::MatrixXd::Zero(2 * n, n);
  constraints_.topRows(n).setIdentity();
  for (int i = 0; i < horizon; ++i) {
    for (int j = 0; j <= i; ++j) constraints_.block(n + i * nu, j * nu, nu, nu).setIdentity();
  }
  lower_ = Eigen::VectorXd::Zero(2 * n);
  upper_ = Eigen::VectorXd::Zero(2 * n);
}

void Condenser::condense(const LinearizedPrediction& lin, const CondenserCost& cost) {
  const int nx = nx_, nu = nu_, H = horizon_, n = nu * H;

  with_state_size(nx, [&](auto size) { propagate_sensitivities<decltype(size)::value>(lin); });

  // Stage Hessians and gradients of J in the state x_{l+1}, and J at the guess.
  double cost_at_guess = 0.0;
  for (int l = 0; l < H; ++l) {
    const auto C = lin.tip_jacobian.middleCols(l * nx, nx);
    auto Hx = stage_hessian_.middleCols(l * nx, nx);
    auto g = stage_gradient_.col(l);
    const Eigen::Vector2d tip_error = lin.tip.col(l) - cost.tip_ref.col(l);
    const Eigen::Vector2d weighted_tip_error = cost.tip_weight * tip_error;
    weighted_jacobian_.noalias() = cost.tip_weight * C;
    Hx.noalias() = C.transpose() * weighted_jacobian_;
    g.noalias() = C.transpose() * weighted_tip_error;
    cost_at_guess += tip_error.dot(weighted_tip_error);
    state_error_ = lin.states.col(l + 1) - cost.state_ref.col(l);
    if (l + 1 < H) {
      weighted_state_error_ = cost.state_weight.cwiseProduct(state_error_);
      Hx.diagonal() += cost.state_weight;
    } else {
      weighted_state_error_.noalias() = cost.terminal_weight * state_error_;
      Hx += cost.terminal_weight;
    }
    g += weighted_state_error_;
    cost_at_guess += state_error_.dot(weighted_state_error_);
  }

  // Gradient in the inputs: gu_j = B_j' lambda_j, lambda_l = g_l + A_{l+1}' lambda_{l+1}.
  costate_.col(H - 1) = stage_gradient_.col(H - 1);
  for (int l = H - 2; l >= 0; --l) {
    costate_.col(l) = stage_gradient_.col(l);
    costate_.col(l).noalias() += lin.A.middleCols((l + 1) * nx, nx).transpose() * costate_.col(l + 1);
  }
  for (int j = 0; j < H; ++j) {
    input_gradient_.segment(j * nu, nu).noalias() = lin.B.middleCols(j * nu, nu).transpose() * costate_.col(j);
  }

  with_state_size(nx, [&](auto size) { accumulate_hessian_rows<decltype(size)::value>(lin); });
  auto input_hessian = input_hessian_.rightCols(n);
  for (int j = 0; j < H; ++j) {
    for (int i = 0; i < j; ++i) {
      input_hessian.block(i * nu, j * nu, nu, nu) = input_hessian.block(j * nu, i * nu, nu, nu).transpose();
    }
  }
  const auto input_state_gain = input_hessian_.leftCols(nx);  // K = S_u' Hx S_x: d gu / d x_0

  // Offset of the inputs: u = u_guess + (G dU + d0), d0 = u_prev stacked - u_guess.
  for (int l = 0; l < H; ++l) input_offset_.segment(l * nu, nu) = lin.u_prev - lin.u_guess.col(l);
  input_scratch_.noalias() = input_hessian * input_offset_;
  constant_ = cost_at_guess + 2.0 * input_gradient_.dot(input_offset_) + input_offset_.dot(input_scratch_);
  input_scratch_ += input_gradient_;
  // The initial state: J(d) = J + 2 (S_x' g + K' d0)' d + d' S_x' Hx S_x d at dU = 0.
  constant_state_gradient_.noalias() = 2.0 * lin.A.leftCols(nx).transpose() * costate_.col(0);
  constant_state_gradient_.noalias() += 2.0 * input_state_gain.transpose() * input_offset_;
  constant_state_hessian_.noalias() = lin.A.leftCols(nx).transpose() * hessian_rows_[0].leftCols(nx);

  // q = 2 G' (gu + Hu d0) and Q_x = 2 G' K: suffix sums of the blocks.
  q_ = 2.0 * input_scratch_;
  q_state_gain_ = 2.0 * input_state_gain;
  for (int a = H - 2; a >= 0; --a) {
    q_.segment(a * nu, nu) += q_.segment((a + 1) * nu, nu);
    q_state_gain_.middleRows(a * nu, nu) += q_state_gain_.middleRows((a + 1) * nu, nu);
  }

  // P = 2 (G' Hu G + R): suffix sums over block rows, then block columns.
  P_ = 2.0 * input_hessian;
  for (int a = H - 2; a >= 0; --a) P_.middleRows(a * nu, nu) += P_.middleRows((a + 1) * nu, nu);
  for (int b = H - 2; b >= 0; --b) P_.middleCols(b * nu, nu) += P_.middleCols((b + 1) * nu, nu);
  for (int l = 0; l < H; ++l) P_.diagonal().segment(l * nu, nu) += 2.0 * cost.du_weight;

  // |du_l - dr_l|^2_R = |du_l|^2_R - 2 dr_l' R du_l + |dr_l|^2_R.
  for (int l = 0; l < H; ++l) {
    q_.segment(l * nu, nu) -= 2.0 * cost.du_weight.cwiseProduct(cost.du_ref.col(l));
    constant_ += cost.du_ref.col(l).dot(cost.du_weight.cwiseProduct(cost.du_ref.col(l)));
  }
}

template <int NX>
void Condenser::propagate_sensitivities(const LinearizedPrediction& lin) {
  // Sensitivities of x_{l+1}: [S_x(l), S(l, 0..l)] with S_x(l) = A_l S_x(l-1) (S_x(0) = A_0), S(l, l) = B_l and
  // S(l, j) = A_l S(l-1, j) for j < l: one product per stage over the state columns and the input columns j < l.
  const int nx = nx_, nu = nu_, H = horizon_;
  const Eigen::Index stride = sensitivity_.rows();
  for (int l = 0; l < H; ++l) {
    auto row = sensitivity_.middleRows(l * nx, nx);
    if (l == 0) {
      row.leftCols(nx) = lin.A.leftCols(nx);
    } else {
      const auto A = square<NX>(lin.A.data() + l * nx * nx, nx);
      const auto previous = panel<NX>(sensitivity_.data() + (l - 1) * nx, nx, nx + l * nu, stride);
      multiply<NX>(panel<NX>(sensitivity_.data() + l * nx, nx, nx + l * nu, stride), A, previous, false);
    }
    row.middleCols(nx + l * nu, nu) = lin.B.middleCols(l * nu, nu);
  }
}

template <int NX>
void Condenser::accumulate_hessian_rows(const LinearizedPrediction& lin) {
  // Hessian in [x_0, u], block row i, the state columns and all input column blocks j <= i at once:
  // [K_i, Hu(i, j)] = B_i' M_i, M_i = Hx_i [S_x(i), S(i, .)] + A_{i+1}' M_{i+1}, from i = H-1 down to 0, M_i in
  // hessian_rows_[i % 2]. M_0's state columns are Lambda_0 = sum_l (A_1 .. A_l)' Hx_l S_x(l).
  const int nx = nx_, nu = nu_, H = horizon_;
  const Eigen::Index stride = sensitivity_.rows();
  for (int i = H - 1; i >= 0; --i) {
    const int cols = nx + (i + 1) * nu;
    auto M = panel<NX>(hessian_rows_[i % 2].data(), nx, cols, nx);
    const auto Hx = square<NX>(stage_hessian_.data() + i * nx * nx, nx);
    multiply<NX>(M, Hx, panel<NX>(sensitivity_.data() + i * nx, nx, cols, stride), false);
    if (i + 1 < H) {
      const auto A_next = square<NX>(lin.A.data() + (i + 1) * nx * nx, nx);
      multiply<NX>(M, A_next.transpose(), panel<NX>(hessian_rows_[(i + 1) % 2].data(), nx, cols, nx), true);
    }
    const auto B = panel<NX>(lin.B.data() + i * nx * nu, nx, nu, nx);
    multiply<NX>(input_hessian_.block(i * nu, 0, nu, cols), B.transpose(), M, false);
  }
}

void Condenser::gradient_at(const Eigen::Ref<const Eigen::VectorXd>& deviation, Eigen::Ref<Eigen::VectorXd> out) const {
  out = q_;
  out.noalias() += q_state_gain_ * deviation;
}

double Condenser::constant_at(const Eigen::Ref<const Eigen::VectorXd>& deviation) const {
  // lazyProduct: evaluated inside the dot product, without a temporary.
  return constant_ + constant_state_gradient_.dot(deviation) +
         deviation.dot(constant_state_hessian_.lazyProduct(deviation));
}

void Condenser::set_bounds(const Eigen::Ref<const Eigen::VectorXd>& u_prev,
                           const Eigen::Ref<const Eigen::VectorXd>& u_max,
                           const Eigen::Ref<const Eigen::VectorXd>& du_max) {
  const int n = nu_ * horizon_;
  for (int l = 0; l < horizon_; ++l) {
    lower_.segment(l * nu_, nu_) = -du_max;
    upper_.segment(l * nu_, nu_) = du_max;
    lower_.segment(n + l * nu_, nu_) = -u_max - u_prev;
    upper_.segment(n + l * nu_, nu_) = u_max - u_prev;
  }
}

void Condenser::predict(const LinearizedPrediction& lin, const Eigen::Ref<const Eigen::VectorXd>& dU,
                        const Eigen::Ref<const Eigen::VectorXd>& deviation, Eigen::Ref<Eigen::MatrixXd> states,
                        Eigen::Ref<Eigen::MatrixXd> tips) {
  const int nx = nx_, nu = nu_, H = horizon_;
  // input_scratch_ = G dU + d0, the change of the inputs from the guess.
  input_scratch_.segment(0, nu) = dU.segment(0, nu);
  for (int l = 1; l < H; ++l) input_scratch_.segment(l * nu, nu) = input_scratch_.segment((l - 1) * nu, nu) + dU.segment(l * nu, nu);
  for (int l = 0; l < H; ++l) input_scratch_.segment(l * nu, nu) += lin.u_prev - lin.u_guess.col(l);
  state_scratch_.noalias() = input_sensitivity() * input_scratch_;
  state_scratch_.noalias() += state_sensitivity() * deviation;
  for (int l = 0; l < H; ++l) {
    states.col(l) = lin.states.col(l + 1) + state_scratch_.segment(l * nx, nx);
    tips.col(l) = lin.tip.col(l);
    tips.col(l).noalias() += lin.tip_jacobian.middleCols(l * nx, nx) * state_scratch_.segment(l * nx, nx);
  }
}

void Condenser::inputs(const Eigen::Ref<const Eigen::VectorXd>& u_prev, const Eigen::Ref<const Eigen::VectorXd>& dU,
                       Eigen::Ref<Eigen::MatrixXd> u) const {
  u.col(0) = u_prev + dU.segment(0, nu_);
  for (int l = 1; l < horizon_; ++l) u.col(l) = u.col(l - 1) + dU.segment(l * nu_, nu_);
}

}  // namespace lbmpc
