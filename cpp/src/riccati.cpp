#include "lbmpc/riccati.hpp"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <cmath>
#include <stdexcept>
#include <string>

#include "small_factorizations.hpp"

namespace lbmpc {

namespace {

/// The factorizations of the doubling for compile-time sizes: the fixed-size loops of small_factorizations.hpp.
template <int N, int M>
struct Factorizations {
  Factorizations(int /*nx*/, int /*nu*/) {}
  template <class Matrix>
  void factor_w(const Matrix& W) { lu_ = detail::SmallLu<N>(W); }
  template <class Derived>
  void solve_w(Eigen::MatrixBase<Derived>& B) const { lu_.solve_in_place(B); }
  template <class Matrix, class Derived>
  static void solve_r(const Matrix& R, Eigen::MatrixBase<Derived>& B) { detail::SmallCholesky<M>(R).solve_in_place(B); }

 private:
  detail::SmallLu<N> lu_{Eigen::Matrix<double, N, N>::Identity()};
};

/// The same for runtime sizes: Eigen's factorizations, sized once.
template <>
struct Factorizations<Eigen::Dynamic, Eigen::Dynamic> {
  Factorizations(int nx, int nu) : lu_(nx), r_factor_(nu) {}
  template <class Matrix>
  void factor_w(const Matrix& W) { lu_.compute(W); }
  template <class Derived>
  void solve_w(Eigen::MatrixBase<Derived>& B) const {
    B = lu_.permutationP() * B;
    lu_.matrixLU().template triangularView<Eigen::UnitLower>().solveInPlace(B);
    lu_.matrixLU().template triangularView<Eigen::Upper>().solveInPlace(B);
  }
  template <class Matrix, class Derived>
  void solve_r(const Matrix& R, Eigen::MatrixBase<Derived>& B) {
    r_factor_.compute(R);
    r_factor_.solveInPlace(B);
  }

 private:
  Eigen::PartialPivLU<Eigen::MatrixXd> lu_;
  Eigen::LLT<Eigen::MatrixXd> r_factor_;
};

}  // namespace

class RiccatiSolver::Doubling {
 public:
  virtual ~Doubling() = default;
  /// Writes P into `solution`, the iterations into `iterations`; returns convergence.
  virtual bool solve(const Eigen::Ref<const Eigen::MatrixXd>& A, const Eigen::Ref<const Eigen::MatrixXd>& B,
                     const Eigen::Ref<const Eigen::MatrixXd>& Q, const Eigen::Ref<const Eigen::MatrixXd>& R,
                     int max_iterations, double tolerance, Eigen::MatrixXd& solution, int& iterations) = 0;
  virtual bool fixed_size() const = 0;
};

namespace {

/// Doubling: A_{k+1} = A_k W^-1 A_k, G_{k+1} = G_k + A_k W^-1 G_k A_k', H_{k+1} = H_k + A_k' H_k W^-1 A_k,
/// W = I + G_k H_k, from A_0 = A, G_0 = B R^-1 B', H_0 = Q; H_k converges to P. N, M: compile-time sizes or Dynamic.
template <int N, int M>
class DoublingOf final : public RiccatiSolver::Doubling {
 public:
  using StateMatrix = Eigen::Matrix<double, N, N>;

  DoublingOf(int nx, int nu) : factorizations_(nx, nu) {
    for (StateMatrix* m : {&A_, &G_, &H_, &next_, &W_, &W_inv_A_, &W_inv_G_, &product_}) m->setZero(nx, nx);
    R_inv_Bt_.setZero(nu, nx);
  }

  bool fixed_size() const override { return N != Eigen::Dynamic; }

  bool solve(const Eigen::Ref<const Eigen::MatrixXd>& A, const Eigen::Ref<const Eigen::MatrixXd>& B,
             const Eigen::Ref<const Eigen::MatrixXd>& Q, const Eigen::Ref<const Eigen::MatrixXd>& R, int max_iterations,
             double tolerance, Eigen::MatrixXd& solution, int& iterations) override {
    R_inv_Bt_ = B.transpose();
    factorizations_.solve_r(R, R_inv_Bt_);
    A_ = A;
    G_.noalias() = B * R_inv_Bt_;
    H_ = Q;
    for (iterations = 1; iterations <= max_iterations; ++iterations) {
      W_.setIdentity();
      W_.noalias() += G_.lazyProduct(H_);  // lazyProduct: Eigen would run 8 x 8 products as blocked GEMM
      factorizations_.factor_w(W_);
      W_inv_A_ = A_;
      factorizations_.solve_w(W_inv_A_);
      W_inv_G_ = G_;
      factorizations_.solve_w(W_inv_G_);

      product_.noalias() = W_inv_G_.lazyProduct(A_.transpose());
      next_ = G_;
      next_.noalias() += A_.lazyProduct(product_);
      G_.swap(next_);
      product_.noalias() = H_.lazyProduct(W_inv_A_);
      next_ = H_;
      next_.noalias() += A_.transpose().lazyProduct(product_);
      const double change = (next_ - H_).cwiseAbs().maxCoeff();
      H_.swap(next_);
      next_.noalias() = A_.lazyProduct(W_inv_A_);
      A_.swap(next_);
      if (!std::isfinite(change)) return false;
      if (change <= tolerance * H_.cwiseAbs().maxCoeff()) {
        product_ = H_.transpose();
        solution = 0.5 * (H_ + product_);
        return solution.allFinite();
      }
    }
    return false;
  }

 private:
  StateMatrix A_, G_, H_, next_, W_, W_inv_A_, W_inv_G_, product_;
  Eigen::Matrix<double, M, N> R_inv_Bt_;
  Factorizations<N, M> factorizations_;
};

std::unique_ptr<RiccatiSolver::Doubling> doubling_for(int nx, int nu) {
  if (nu == 2) {
    switch (nx) {
      case 6:
        return std::make_unique<DoublingOf<6, 2>>(nx, nu);
      case 8:
        return std::make_unique<DoublingOf<8, 2>>(nx, nu);
      case 10:
        return std::make_unique<DoublingOf<10, 2>>(nx, nu);
      case 12:
        return std::make_unique<DoublingOf<12, 2>>(nx, nu);
      default:
        break;
    }
  }
  return std::make_unique<DoublingOf<Eigen::Dynamic, Eigen::Dynamic>>(nx, nu);
}

}  // namespace

RiccatiSolver::RiccatiSolver(int nx, int nu, int max_iterations, double tolerance)
    : max_iterations_(max_iterations), tolerance_(tolerance) {
  if (nx < 1 || nu < 1 || max_iterations < 1 || !(tolerance > 0.0)) {
    throw std::invalid_argument("RiccatiSolver: need nx, nu, max_iterations >= 1 and tolerance > 0, got nx=" +
                                std::to_string(nx) + ", nu=" + std::to_string(nu));
  }
  solution_ = Eigen::MatrixXd::Zero(nx, nx);
  doubling_ = doubling_for(nx, nu);
}

RiccatiSolver::~RiccatiSolver() = default;
RiccatiSolver::RiccatiSolver(RiccatiSolver&&) noexcept = default;
RiccatiSolver& RiccatiSolver::operator=(RiccatiSolver&&) noexcept = default;

bool RiccatiSolver::solve(const Eigen::Ref<const Eigen::MatrixXd>& A, const Eigen::Ref<const Eigen::MatrixXd>& B,
                          const Eigen::Ref<const Eigen::MatrixXd>& Q, const Eigen::Ref<const Eigen::MatrixXd>& R) {
  return doubling_->solve(A, B, Q, R, max_iterations_, tolerance_, solution_, iterations_);
}

bool RiccatiSolver::fixed_size() const { return doubling_->fixed_size(); }

}  // namespace lbmpc
