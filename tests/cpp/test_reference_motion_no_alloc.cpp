// ReferenceMotionPlanner::solve from given inputs allocates nothing after construction. Two detectors, as in
// test_no_alloc.cpp: Eigen's runtime malloc guard (this executable links the core built with
// EIGEN_RUNTIME_NO_MALLOC, eigen_malloc_guard.hpp) and a counting malloc that sees every heap allocation.
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <memory>

#include "arm_lstm_metadata.hpp"
#include "lbmpc/arm.hpp"
#include "lbmpc/lstm.hpp"
#include "lbmpc/reference_motion.hpp"

#include "allocation_detectors.hpp"

namespace {

/// Runs `call` with both detectors on; returns {Eigen allocations, heap allocations}.
template <class Call>
std::pair<long, long> allocations_in(Call call) {
  const long eigen_before = eigen_assertion_failures, heap_before = heap_allocations;
  Eigen::internal::set_is_malloc_allowed(false);
  counting = true;
  call();
  counting = false;
  Eigen::internal::set_is_malloc_allowed(true);
  return {eigen_assertion_failures - eigen_before, heap_allocations - heap_before};
}

Eigen::MatrixXd slow_circle(int samples) {
  Eigen::MatrixXd path(samples, 2);
  for (int k = 0; k < samples; ++k) {
    const double tau = k / 2000.0, s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
    path.row(k) << 1.8 + 0.2 * std::cos(2.0 * M_PI * s), 0.2 * std::sin(2.0 * M_PI * s);
  }
  return path;
}

TEST(ReferenceMotionNoAllocation, DetectorsSeeAnAllocation) {
  const auto [eigen, heap] = allocations_in([] {
    Eigen::VectorXd v(64);
    v.setZero();
  });
  EXPECT_GT(eigen, 0);
  EXPECT_GT(heap, 0);
}

TEST(ReferenceMotionNoAllocation, WarmStartedSolveDoesNotAllocate) {
  const lbmpc::FlexibleArm arm{lbmpc::ArmParams{}};
  const int samples = 301;
  const Eigen::MatrixXd path = slow_circle(samples);
  const Eigen::VectorXd x0 = Eigen::VectorXd::Zero(arm.nx());
  const Eigen::Vector2d u_prev = Eigen::Vector2d::Zero();
  const lbmpc::Lstm small = lbmpc::Lstm::random(arm_lstm_metadata(arm, "state", 16), 1, 1e-5);
  const lbmpc::Lstm large = lbmpc::Lstm::random(arm_lstm_metadata(arm, "paper", 256), 2, 1e-5);
  ASSERT_TRUE(large.uses_wavefront());
  for (const lbmpc::Lstm* lstm : {static_cast<const lbmpc::Lstm*>(nullptr), &small, &large}) {
    lbmpc::ReferenceMotionSettings settings;
    settings.max_iterations = 4;
    settings.du_max.setConstant(0.05);  // the guess below is beyond it: bounds active, every branch runs
    auto planner = lstm ? std::make_unique<lbmpc::ReferenceMotionPlanner>(arm, settings, samples, *lstm)
                        : std::make_unique<lbmpc::ReferenceMotionPlanner>(arm, settings, samples);
    Eigen::MatrixXd start = planner->solve(path, x0, u_prev).inputs;
    start.col(0) = 1.4 * start.col(0);
    const auto [eigen, heap] = allocations_in([&] { planner->solve(path, x0, u_prev, start); });
    EXPECT_EQ(eigen, 0) << "Eigen heap allocations inside ReferenceMotionPlanner::solve";
    EXPECT_EQ(heap, 0) << "heap allocations inside ReferenceMotionPlanner::solve";
    EXPECT_GE(planner->result().iterations, 2) << (lstm ? lstm->hidden() : 0) << " cost " << planner->result().cost;
    EXPECT_GT(planner->result().bound_active_samples, 0);
  }
}

}  // namespace
