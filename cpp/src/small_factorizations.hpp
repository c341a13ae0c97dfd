#pragma once
// Factorizations of small fixed-size matrices with compile-time loops, for the arm's mass matrix and the terminal
// Riccati equation. Eigen's solves with a matrix right-hand side go through its runtime-sized triangular kernels,
// which cost several times more at these sizes (measured: the arm's linearization 9.3 -> 5.9 us with the Cholesky
// below). Internal to the library (not installed).
#include <Eigen/Core>
#include <cmath>

namespace lbmpc::detail {

/// Cholesky factor L L' of an N x N symmetric positive definite matrix.
template <int N>
class SmallCholesky {
 public:
  explicit SmallCholesky(const Eigen::Matrix<double, N, N>& M) {
    for (int j = 0; j < N; ++j) {
      double d = M(j, j);
      for (int k = 0; k < j; ++k) d -= L_(j, k) * L_(j, k);
      inverse_diagonal_[j] = 1.0 / std::sqrt(d);
      for (int i = j + 1; i < N; ++i) {
        double v = M(i, j);
        for (int k = 0; k < j; ++k) v -= L_(i, k) * L_(j, k);
        L_(i, j) = v * inverse_diagonal_[j];
      }
    }
  }
  /// B <- M^-1 B, B with N rows.
  template <class Derived>
  void solve_in_place(Eigen::MatrixBase<Derived>& B) const {
    for (int i = 0; i < N; ++i) {  // L y = B
      for (int k = 0; k < i; ++k) B.row(i) -= L_(i, k) * B.row(k);
      B.row(i) *= inverse_diagonal_[i];
    }
    for (int i = N - 1; i >= 0; --i) {  // L' x = y
      for (int k = i + 1; k < N; ++k) B.row(i) -= L_(k, i) * B.row(k);
      B.row(i) *= inverse_diagonal_[i];
    }
  }

 private:
  Eigen::Matrix<double, N, N> L_;  // strictly lower part used
  Eigen::Matrix<double, N, 1> inverse_diagonal_;
};

/// LU factorization with partial (row) pivoting, P M = L U, of an N x N matrix.
template <int N>
class SmallLu {
 public:
  explicit SmallLu(const Eigen::Matrix<double, N, N>& M) : LU_(M) {
    for (int j = 0; j < N; ++j) {
      int pivot = j;
      for (int i = j + 1; i < N; ++i) {
        if (std::abs(LU_(i, j)) > std::abs(LU_(pivot, j))) pivot = i;
      }
      row_of_[j] = pivot;
      if (pivot != j) LU_.row(j).swap(LU_.row(pivot));
      const double inverse_pivot = 1.0 / LU_(j, j);
      for (int i = j + 1; i < N; ++i) {
        LU_(i, j) *= inverse_pivot;
        LU_.row(i).tail(N - j - 1) -= LU_(i, j) * LU_.row(j).tail(N - j - 1);
      }
    }
  }
  /// B <- M^-1 B, B with N rows.
  template <class Derived>
  void solve_in_place(Eigen::MatrixBase<Derived>& B) const {
    for (int j = 0; j < N; ++j) {
      if (row_of_[j] != j) B.row(j).swap(B.row(row_of_[j]));
    }
    for (int i = 0; i < N; ++i) {  // L y = P B, unit diagonal
      for (int k = 0; k < i; ++k) B.row(i) -= LU_(i, k) * B.row(k);
    }
    for (int i = N - 1; i >= 0; --i) {  // U x = y
      for (int k = i + 1; k < N; ++k) B.row(i) -= LU_(i, k) * B.row(k);
      B.row(i) /= LU_(i, i);
    }
  }

 private:
  Eigen::Matrix<double, N, N> LU_;
  int row_of_[N];  // the row swapped with row j at step j
};

}  // namespace lbmpc::detail
