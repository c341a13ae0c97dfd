#include "lbmpc/riccati.hpp"

#include <Eigen/Cholesky>
#include <cmath>
#include <stdexcept>
#include <string>

namespace lbmpc {

RiccatiSolver::RiccatiSolver(int nx, int nu, int max_iterations, double tolerance)
    : nx_(nx), nu_(nu), max_iterations_(max_iterations), tolerance_(tolerance), lu_(nx), r_factor_(nu) {
  if (nx < 1 || nu < 1 || max_iterations < 1 || !(tolerance > 0.0)) {
    throw std::invalid_argument("RiccatiSolver: need nx, nu, max_iterations >= 1 and tolerance > 0, got nx=" +
                                std::to_string(nx) + ", nu=" + std::to_string(nu));
  }
  for (Eigen::MatrixXd* m : {&A_, &G_, &H_, &A_next_, &G_next_, &H_next_, &W_, &W_inv_A_, &W_inv_G_, &product_}) {
    *m = Eigen::MatrixXd::Zero(nx, nx);
  }
  R_inv_Bt_ = Eigen::MatrixXd::Zero(nu, nx);
  PB_ = Eigen::MatrixXd::Zero(nx, nu);
  gain_rows_ = Eigen::MatrixXd::Zero(nu, nx);
  scaled_gain_rows_ = Eigen::MatrixXd::Zero(nu, nx);
  S_ = Eigen::MatrixXd::Zero(nu, nu);
}

bool RiccatiSolver::solve(const Eigen::Ref<const Eigen::MatrixXd>& A, const Eigen::Ref<const Eigen::MatrixXd>& B,
                          const Eigen::Ref<const Eigen::MatrixXd>& Q, const Eigen::Ref<const Eigen::MatrixXd>& R) {
  // Doubling: A_{k+1} = A_k W^-1 A_k, G_{k+1} = G_k + A_k W^-1 G_k A_k', H_{k+1} = H_k + A_k' H_k W^-1 A_k,
  // W = I + G_k H_k, from A_0 = A, G_0 = B R^-1 B', H_0 = Q; H_k converges to P.
  r_factor_.compute(R);
  R_inv_Bt_ = B.transpose();
  r_factor_.solveInPlace(R_inv_Bt_);
  A_ = A;
  G_.noalias() = B * R_inv_Bt_;
  H_ = Q;
  for (iterations_ = 1; iterations_ <= max_iterations_; ++iterations_) {
    W_.setIdentity();
    W_.noalias() += G_.lazyProduct(H_);
    lu_.compute(W_);
    W_inv_A_ = lu_.permutationP() * A_;
    lu_.matrixLU().triangularView<Eigen::UnitLower>().solveInPlace(W_inv_A_);
    lu_.matrixLU().triangularView<Eigen::Upper>().solveInPlace(W_inv_A_);
    W_inv_G_ = lu_.permutationP() * G_;
    lu_.matrixLU().triangularView<Eigen::UnitLower>().solveInPlace(W_inv_G_);
    lu_.matrixLU().triangularView<Eigen::Upper>().solveInPlace(W_inv_G_);

    A_next_.noalias() = A_.lazyProduct(W_inv_A_);
    product_.noalias() = W_inv_G_.lazyProduct(A_.transpose());
    G_next_ = G_;
    G_next_.noalias() += A_.lazyProduct(product_);
    product_.noalias() = H_.lazyProduct(W_inv_A_);
    H_next_ = H_;
    H_next_.noalias() += A_.transpose().lazyProduct(product_);

    const double change = (H_next_ - H_).cwiseAbs().maxCoeff();
    A_.swap(A_next_);
    G_.swap(G_next_);
    H_.swap(H_next_);
    if (!std::isfinite(change)) return false;
    if (change <= tolerance_ * H_.cwiseAbs().maxCoeff()) {
      product_ = H_.transpose();
      H_ = 0.5 * (H_ + product_);
      return H_.allFinite();
    }
  }
  return false;
}

bool RiccatiSolver::refine(const Eigen::Ref<const Eigen::MatrixXd>& A, const Eigen::Ref<const Eigen::MatrixXd>& B,
                           const Eigen::Ref<const Eigen::MatrixXd>& Q, const Eigen::Ref<const Eigen::MatrixXd>& R,
                           int max_steps) {
  // H_ holds P. One step: Y = B'PA, S = R + B'PB, P+ = Q + A'PA - Y' S^-1 Y.
  for (iterations_ = 1; iterations_ <= max_steps; ++iterations_) {
    product_.noalias() = H_.lazyProduct(A);  // PA
    PB_.noalias() = H_ * B;
    gain_rows_.noalias() = B.transpose() * product_;
    S_ = R;
    S_.noalias() += B.transpose() * PB_;
    r_factor_.compute(S_);
    scaled_gain_rows_ = gain_rows_;
    r_factor_.solveInPlace(scaled_gain_rows_);
    H_next_ = Q;
    H_next_.noalias() += A.transpose().lazyProduct(product_);
    H_next_.noalias() -= gain_rows_.transpose() * scaled_gain_rows_;
    const double change = (H_next_ - H_).cwiseAbs().maxCoeff();
    H_.swap(H_next_);
    if (!std::isfinite(change)) return false;
    if (change <= tolerance_ * H_.cwiseAbs().maxCoeff()) break;
  }
  product_ = H_.transpose();
  H_ = 0.5 * (H_ + product_);
  return iterations_ <= max_steps && H_.allFinite();
}

}  // namespace lbmpc
