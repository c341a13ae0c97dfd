// The LSTM's predictions allocate nothing, with every precision and thread count. This file is built in its own
// executable with EIGEN_RUNTIME_NO_MALLOC and assertions on (see tests/cpp/CMakeLists.txt): an Eigen heap allocation
// while forbidden aborts the test, and a counting global operator new catches every other C++ allocation.
#include <gtest/gtest.h>

#include <atomic>
#include <cstdlib>
#include <new>

#include "lbmpc/lstm.hpp"
#include "lbmpc/lstm_residual_model.hpp"

// The replacement operator new/delete pair is malloc/free by design.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
#endif

namespace {
std::atomic<long> g_allocations{0};
}  // namespace

void* operator new(std::size_t size) {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  if (void* p = std::malloc(size == 0 ? 1 : size)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }

namespace {

#ifndef EIGEN_RUNTIME_NO_MALLOC
#error "this test must be compiled with EIGEN_RUNTIME_NO_MALLOC"
#endif
#ifdef NDEBUG
#error "this test must be compiled with assertions on"
#endif

lbmpc::LstmMetadata metadata(int nx, int window, int hidden, int layers) {
  lbmpc::LstmMetadata m;
  m.feature_set = "paper";
  m.nx = nx;
  m.window = window;
  m.hidden = hidden;
  m.layers = layers;
  return m;
}

TEST(LstmNoAlloc, GuardsCatchAllocations) {
  // Controls: the operator-new counter counts, and a forbidden Eigen allocation aborts.
  const long before = g_allocations.load();
  int* volatile p = new int(3);  // volatile: the pair must not be elided
  delete p;
  EXPECT_EQ(g_allocations.load() - before, 1);
  EXPECT_DEATH(
      {
        Eigen::internal::set_is_malloc_allowed(false);
        Eigen::VectorXf v(1000);
        v.setZero();
      },
      "heap allocation is forbidden");
}

// Every precision and 1 or 2 threads (the worker's loop counts too: operator new is global).
struct Option {
  lbmpc::LstmPrecision precision;
  int threads;
};
const Option kOptions[] = {{lbmpc::LstmPrecision::float32, 1},
                           {lbmpc::LstmPrecision::bfloat16, 1},
                           {lbmpc::LstmPrecision::float32, 2},
                           {lbmpc::LstmPrecision::bfloat16, 2}};

TEST(LstmNoAlloc, PredictIntoDoesNotAllocate) {
  for (const Option& option : kOptions) {
    for (const auto& m : {metadata(8, 5, 64, 2), metadata(8, 5, 512, 2), metadata(12, 64, 16, 3),
                          metadata(4, 1, 8, 1), metadata(8, 5, 37, 2)}) {
      const lbmpc::Lstm lstm = lbmpc::Lstm::random(m, 1, 1.0, option.precision);
      lbmpc::LstmResidualModel model(lstm, option.threads);
      const Eigen::MatrixXd history = Eigen::MatrixXd::Random(m.window + 3, lstm.n_in());
      Eigen::VectorXd out(lstm.n_out());
      const long before = g_allocations.load();
      Eigen::internal::set_is_malloc_allowed(false);
      for (int k = 0; k < 3; ++k) model.predict_into(history.middleRows(k, m.window), out);
      Eigen::internal::set_is_malloc_allowed(true);
      EXPECT_EQ(g_allocations.load() - before, 0) << "hidden " << m.hidden << ", threads " << option.threads;
      EXPECT_TRUE(out.allFinite());
    }
  }
}

TEST(LstmNoAlloc, HorizonStagesDoNotAllocate) {
  for (const Option& option : kOptions) {
    for (const auto& m : {metadata(8, 5, 512, 2), metadata(8, 7, 256, 3), metadata(8, 5, 64, 2)}) {
      const lbmpc::Lstm lstm = lbmpc::Lstm::random(m, 1, 1.0, option.precision);
      lbmpc::LstmResidualModel model(lstm, option.threads);
      const int count = 20;
      const Eigen::MatrixXd rows = Eigen::MatrixXd::Random(count + m.window - 1, lstm.n_in());
      Eigen::MatrixXd outputs(lstm.n_out(), count);
      const long before = g_allocations.load();
      Eigen::internal::set_is_malloc_allowed(false);
      for (int k = 0; k < 2; ++k) {
        // k = 0: the history stages run and are kept; k = 1: the same history, moved up by one row (a push).
        const auto horizon_rows = rows.bottomRows(rows.rows() - k);
        for (int stage = 0; stage < count + m.window - 1 - k; ++stage) {
          model.predict_horizon_stage(stage, count - k, horizon_rows, outputs, m.window - 1);
        }
      }
      Eigen::internal::set_is_malloc_allowed(true);
      EXPECT_EQ(g_allocations.load() - before, 0) << "hidden " << m.hidden << ", threads " << option.threads;
      EXPECT_TRUE(outputs.allFinite());
    }
  }
}

TEST(LstmNoAlloc, AutoregressivePassDoesNotAllocate) {
  lbmpc::Lstm lstm = lbmpc::Lstm::random(metadata(8, 5, 512, 2), 1);
  const int count = 20;
  Eigen::MatrixXd rows = Eigen::MatrixXd::Random(count + 4, lstm.n_in());
  Eigen::MatrixXd outputs(lstm.n_out(), count);
  const long before = g_allocations.load();
  Eigen::internal::set_is_malloc_allowed(false);
  lstm.predict_autoregressive_into(rows, count, 0, outputs);
  Eigen::internal::set_is_malloc_allowed(true);
  EXPECT_EQ(g_allocations.load() - before, 0);
  EXPECT_TRUE(outputs.allFinite());
}

}  // namespace
