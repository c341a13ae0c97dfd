// The vendored OSQP build solves small QPs whose minimizers are known in closed form.
#include <gtest/gtest.h>

#include <vector>

extern "C" {
#include <osqp.h>
}

namespace {

struct CscStorage {
  std::vector<c_float> x;
  std::vector<c_int> i;
  std::vector<c_int> p;
  csc matrix{};
  CscStorage(c_int rows, c_int cols, std::vector<c_float> values, std::vector<c_int> row_index,
             std::vector<c_int> col_ptr)
      : x(std::move(values)), i(std::move(row_index)), p(std::move(col_ptr)) {
    matrix.nzmax = static_cast<c_int>(x.size());
    matrix.m = rows;
    matrix.n = cols;
    matrix.p = p.data();
    matrix.i = i.data();
    matrix.x = x.data();
    matrix.nz = -1;
  }
};

// min (x1-1)^2 + (x2-2)^2  s.t.  x1 + x2 <= 2,  0 <= x <= 10.
// The unconstrained minimizer (1, 2) violates the coupling row; the solution is its projection onto
// x1 + x2 = 2, i.e. (0.5, 1.5), with multiplier 1 on that row (gradient 2(x - c) = -(1, 1)).
TEST(Osqp, ProjectionOntoHalfspaceHasClosedFormSolution) {
  CscStorage P(2, 2, {2.0, 2.0}, {0, 1}, {0, 1, 2});
  CscStorage A(3, 2, {1.0, 1.0, 1.0, 1.0}, {0, 1, 0, 2}, {0, 2, 4});
  std::vector<c_float> q{-2.0, -4.0};
  std::vector<c_float> l{-OSQP_INFTY, 0.0, 0.0};
  std::vector<c_float> u{2.0, 10.0, 10.0};

  OSQPData data{};
  data.n = 2;
  data.m = 3;
  data.P = &P.matrix;
  data.A = &A.matrix;
  data.q = q.data();
  data.l = l.data();
  data.u = u.data();

  OSQPSettings settings{};
  osqp_set_default_settings(&settings);
  settings.verbose = 0;
  settings.eps_abs = 1e-9;
  settings.eps_rel = 1e-9;
  settings.polish = 1;

  OSQPWorkspace* work = nullptr;
  ASSERT_EQ(osqp_setup(&work, &data, &settings), 0);
  ASSERT_EQ(osqp_solve(work), 0);
  EXPECT_EQ(work->info->status_val, OSQP_SOLVED);
  EXPECT_NEAR(work->solution->x[0], 0.5, 1e-7);
  EXPECT_NEAR(work->solution->x[1], 1.5, 1e-7);
  EXPECT_NEAR(work->solution->y[0], 1.0, 1e-6);
  EXPECT_NEAR(work->solution->y[1], 0.0, 1e-6);

  // Moving the linear cost so the unconstrained minimizer (0.2, 0.3) is feasible: bounds go inactive.
  std::vector<c_float> q2{-0.4, -0.6};
  ASSERT_EQ(osqp_update_lin_cost(work, q2.data()), 0);
  ASSERT_EQ(osqp_solve(work), 0);
  EXPECT_EQ(work->info->status_val, OSQP_SOLVED);
  EXPECT_NEAR(work->solution->x[0], 0.2, 1e-7);
  EXPECT_NEAR(work->solution->x[1], 0.3, 1e-7);
  EXPECT_NEAR(work->solution->y[0], 0.0, 1e-6);
  osqp_cleanup(work);
}

// x1 >= 1 and x1 <= 0 at once: OSQP must report primal infeasibility rather than a solution.
TEST(Osqp, ReportsPrimalInfeasibility) {
  CscStorage P(1, 1, {1.0}, {0}, {0, 1});
  CscStorage A(2, 1, {1.0, 1.0}, {0, 1}, {0, 2});
  std::vector<c_float> q{0.0};
  std::vector<c_float> l{1.0, -OSQP_INFTY};
  std::vector<c_float> u{OSQP_INFTY, 0.0};
  OSQPData data{};
  data.n = 1;
  data.m = 2;
  data.P = &P.matrix;
  data.A = &A.matrix;
  data.q = q.data();
  data.l = l.data();
  data.u = u.data();
  OSQPSettings settings{};
  osqp_set_default_settings(&settings);
  settings.verbose = 0;
  OSQPWorkspace* work = nullptr;
  ASSERT_EQ(osqp_setup(&work, &data, &settings), 0);
  osqp_solve(work);
  EXPECT_EQ(work->info->status_val, OSQP_PRIMAL_INFEASIBLE);
  osqp_cleanup(work);
}

}  // namespace
