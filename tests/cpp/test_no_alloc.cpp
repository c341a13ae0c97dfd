// Controller::prepare, feedback and step must not allocate. Two independent detectors: Eigen's runtime malloc guard (this executable
// and its copy of the core are built with EIGEN_RUNTIME_NO_MALLOC, see eigen_malloc_guard.hpp), and a counting
// malloc/calloc/realloc/aligned_alloc that sees every heap allocation, OSQP's C code included (not under ASan,
// which owns malloc).
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <memory>
#include <vector>

#include "lbmpc/arm.hpp"
#include "lbmpc/controller.hpp"
#include "arm_lstm_metadata.hpp"

#include "allocation_detectors.hpp"

namespace {

/// Starts both detectors; the destructor-free stop() returns what they saw.
struct AllocationWatch {
  long eigen_before = 0, heap_before = 0;
  void start() {
    eigen_before = eigen_assertion_failures;
    heap_before = heap_allocations;
    Eigen::internal::set_is_malloc_allowed(false);
    counting = true;
  }
  void stop(long& eigen, long& heap) {
    counting = false;
    Eigen::internal::set_is_malloc_allowed(true);
    eigen = eigen_assertion_failures - eigen_before;
    heap = heap_allocations - heap_before;
  }
};

/// A residual model that does not allocate: dx = 1e-4 * (sum of the last window row) on every entry, with its row
/// Jacobians; every `nan_every`-th prediction is NaN (0: never).
class SumModel : public lbmpc::ResidualModel {
 public:
  SumModel(int nx, int nu, const char* features = "paper", int nan_every = 0) : nan_every_(nan_every) {
    info_.feature_set = features;
    info_.window = 5;
    info_.n_in = lbmpc::FeatureLayout::of(features, nx, nu).width;
    info_.n_out = nx;
    info_.dt = 0.01;
    info_.nominal_fingerprint = lbmpc::ArmParams{}.fingerprint();
  }
  const lbmpc::ResidualModelInfo& info() const override { return info_; }
  void predict_into(const Eigen::Ref<const Eigen::MatrixXd>& window, Eigen::Ref<Eigen::VectorXd> out) override {
    ++calls_;
    out.setConstant(nan_every_ > 0 && calls_ % nan_every_ == 0 ? NAN : 1e-4 * window.row(window.rows() - 1).sum());
  }
  bool has_row_jacobian() const override { return true; }
  void row_jacobian_into(const Eigen::Ref<const Eigen::MatrixXd>&, Eigen::Ref<Eigen::MatrixXd> d_x,
                         Eigen::Ref<Eigen::MatrixXd> d_u) override {
    d_x.setConstant(info_.feature_set == "state" ? 1e-4 : 0.0);
    d_u.setConstant(1e-4);
  }

 private:
  lbmpc::ResidualModelInfo info_;
  int nan_every_;
  long calls_ = 0;
};

void run_closed_loop_without_allocation(lbmpc::Controller& controller, int steps) {
  const lbmpc::FlexibleArm& arm = controller.nominal();
  lbmpc::ArmWorkspace plant_ws(arm);
  const int H = controller.settings().horizon;
  Eigen::VectorXd x = Eigen::VectorXd::Zero(arm.nx()), x_next = x;
  Eigen::MatrixXd ref(H, 2);
  Eigen::Vector2d u;
  // Every other step with a state and input reference (the rest state and zero inputs).
  const Eigen::MatrixXd state_ref = Eigen::MatrixXd::Zero(H, arm.nx());
  const Eigen::MatrixXd input_ref = Eigen::MatrixXd::Zero(H, 2);
  controller.reset(x, Eigen::Vector2d::Zero());
  AllocationWatch watch;
  long eigen = 0, heap = 0;
  watch.start();
  for (int k = 0; k < steps; ++k) {
    for (int l = 0; l < H; ++l) {
      const double angle = 0.4 * std::sin(0.01 * (k + l + 1));
      ref(l, 0) = 1.9 * std::cos(angle);
      ref(l, 1) = 1.9 * std::sin(angle);
    }
    // Samples alternate between step and prepare + feedback (the measured state off the prediction by 1e-4).
    switch (k % 4) {
      case 0:
        u = controller.step(x, ref);
        break;
      case 1:
        u = controller.step(x, ref, state_ref, input_ref);
        break;
      case 2:
        controller.prepare(ref);
        x.array() += 1e-4;
        u = controller.feedback(x);
        break;
      default:
        controller.prepare(ref, state_ref, input_ref);
        u = controller.feedback(x);
        break;
    }
    arm.step_into(x, u, 0.01, 1, x_next, plant_ws);
    x.swap(x_next);
  }
  watch.stop(eigen, heap);
  EXPECT_EQ(eigen, 0) << "Eigen heap allocations inside Controller::prepare, feedback or step";
  EXPECT_EQ(heap, 0) << "heap allocations inside Controller::prepare, feedback or step";
  EXPECT_TRUE(x.allFinite());
}

TEST(NoAllocation, DetectorsSeeAnAllocation) {
  AllocationWatch watch;
  long eigen = 0, heap = 0;
  watch.start();
  {
    Eigen::VectorXd v(64);
    v.setZero();
  }
  watch.stop(eigen, heap);
  EXPECT_GT(eigen, 0);
  if (LBMPC_COUNTS_MALLOC) {
    EXPECT_GT(heap, 0);
  }
}

TEST(NoAllocation, NominalStepDoesNotAllocate) {
  const lbmpc::FlexibleArm arm{lbmpc::ArmParams{}};
  for (const auto solver : {lbmpc::QpSolverKind::active_set, lbmpc::QpSolverKind::osqp}) {
    lbmpc::MpcSettings settings;
    settings.qp_solver = solver;
    lbmpc::Controller controller(arm, settings);
    run_closed_loop_without_allocation(controller, 150);
  }
}

TEST(NoAllocation, ActiveSetQpSolverDoesNotAllocate) {
  const lbmpc::FlexibleArm arm{lbmpc::ArmParams{}};
  lbmpc::MpcSettings settings;
  settings.qp_solver = lbmpc::QpSolverKind::active_set;
  settings.du_max = Eigen::Vector2d(0.05, 0.05);  // tight enough that bounds are added and dropped
  lbmpc::Controller nominal(arm, settings);
  run_closed_loop_without_allocation(nominal, 150);
  settings.sqp_iterations = 2;
  lbmpc::Controller with_residual(arm, settings, std::make_unique<SumModel>(arm.nx(), arm.nu()));
  run_closed_loop_without_allocation(with_residual, 60);
  EXPECT_GT(with_residual.info().qp_iterations, 0) << "no bound was active: the test misses the active-set updates";
}

TEST(NoAllocation, StepWithResidualModelAndSqpIterationsDoesNotAllocate) {
  const lbmpc::FlexibleArm arm{lbmpc::ArmParams{}};
  lbmpc::MpcSettings settings;
  settings.horizon = 12;
  settings.sqp_iterations = 2;
  lbmpc::Controller controller(arm, settings, std::make_unique<SumModel>(arm.nx(), arm.nu()));
  run_closed_loop_without_allocation(controller, 100);
}

TEST(NoAllocation, EveryOptionOnDoesNotAllocate) {
  // Residual Jacobians, SQP iterations, substeps, the modal weights, both feature sets; and models that return NaN
  // now and then (the rejection path).
  const lbmpc::FlexibleArm arm{lbmpc::ArmParams{}};
  for (const char* features : {"paper", "state"}) {
    for (int nan_every : {0, 7}) {
      lbmpc::MpcSettings settings;
      settings.horizon = 10;
      settings.sqp_iterations = 2;
      settings.substeps = 2;
      settings.residual_jacobians = true;
      settings.modal_weight = 1.0;
      lbmpc::Controller controller(arm, settings, std::make_unique<SumModel>(arm.nx(), arm.nu(), features, nan_every));
      run_closed_loop_without_allocation(controller, 40);
      EXPECT_EQ(controller.info().residual_rejected, nan_every > 0);  // every 7th of >= 10 windows a sample: each rejected
    }
  }
}

TEST(NoAllocation, StepWithTheResidualLstmDoesNotAllocate) {
  const lbmpc::FlexibleArm arm{lbmpc::ArmParams{}};
  for (const char* features : {"paper", "state"}) {
    // float32 on the controller's thread, and bfloat16 with a pinned worker (lstm_threads = 2).
    for (const int threads : {1, 2}) {
      const auto precision = threads == 1 ? lbmpc::LstmPrecision::float32 : lbmpc::LstmPrecision::bfloat16;
      const lbmpc::Lstm lstm = lbmpc::Lstm::random(arm_lstm_metadata(arm, features, 32), 3, 1.0, precision);
      lbmpc::MpcSettings settings;
      settings.lstm_threads = threads;
      lbmpc::Controller controller(arm, settings, lstm);
      run_closed_loop_without_allocation(controller, 60);
    }
  }
  // Models too large for the cache: their windows run as a wavefront (outputs scaled down to keep the loop on
  // track), for the "state" features interleaved with the linearization.
  for (const char* features : {"paper", "state"}) {
    const lbmpc::Lstm large = lbmpc::Lstm::random(arm_lstm_metadata(arm, features, 256), 4, 1e-6);
    ASSERT_TRUE(large.uses_wavefront());
    lbmpc::Controller controller(arm, lbmpc::MpcSettings{}, large);
    run_closed_loop_without_allocation(controller, 30);
  }
}

TEST(NoAllocation, FallbackAndBrakeDoNotAllocate) {
  const lbmpc::FlexibleArm arm{lbmpc::ArmParams{}};
  lbmpc::MpcSettings settings;
  settings.horizon = 10;
  settings.qp_solver = lbmpc::QpSolverKind::osqp;  // one ADMM iteration never solves: every QP fails
  settings.osqp.max_iter = 1;
  settings.osqp.check_termination = 1;
  settings.osqp.eps_abs = settings.osqp.eps_rel = 1e-12;
  lbmpc::Controller controller(arm, settings);
  run_closed_loop_without_allocation(controller, 30);  // 10 samples of the shifted plan, then the brake
  EXPECT_TRUE(controller.info().braking);
}

}  // namespace
