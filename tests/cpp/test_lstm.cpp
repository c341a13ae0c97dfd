// lbmpc::Lstm: the forward pass (float32, and bfloat16 against the same reference with rounded weights) against an
// independent double-precision reference written from the PyTorch equations, threads (bit-identical to one),
// save/load round trips, and one test per invalid model file.
// GCC 12 false positive in its AVX-512 intrinsics under Eigen's vectorized reductions (GCC bug 105593).
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ == 12
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#endif
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <iterator>
#include <random>
#include <thread>
#include <utility>
#include <vector>

#include "lbmpc/lstm.hpp"
#include "lbmpc/lstm_residual_model.hpp"
#include "lbmpc/safetensors.hpp"
#include "temp_files.hpp"

namespace {

using lbmpc::FileFormatError;
using lbmpc::Lstm;
using lbmpc::LstmMetadata;
using lbmpc::SafetensorsFile;
using lbmpc::SafetensorsTensor;
using lbmpc::testing::TempDir;

LstmMetadata metadata(const std::string& feature_set, int nx, int window, int hidden, int layers) {
  LstmMetadata m;
  m.feature_set = feature_set;
  m.nx = nx;
  m.window = window;
  m.hidden = hidden;
  m.layers = layers;
  m.dt = 0.01;
  m.nominal_fingerprint = "0123456789abcdef";
  return m;
}

Eigen::MatrixXd random_window(int rows, int cols, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> n(0.0, 2.0);
  Eigen::MatrixXd w(rows, cols);
  for (Eigen::Index k = 0; k < w.size(); ++k) w.data()[k] = n(rng);
  return w;
}

// The PyTorch LSTM equations in double precision, reading the tensors as stored (gate rows i, f, g, o).
Eigen::VectorXd reference_forward(const std::string& path, const Eigen::MatrixXd& window) {
  const SafetensorsFile file = SafetensorsFile::read(path);
  const auto& meta = file.metadata();
  const int hidden = std::stoi(meta.at("hidden")), layers = std::stoi(meta.at("layers"));
  const int n_in = std::stoi(meta.at("n_in")), n_out = std::stoi(meta.at("n_out"));
  const auto tensor = [&](const std::string& name, Eigen::Index rows, Eigen::Index cols, const char* dtype) {
    const std::vector<double> v = file.real_tensor(name, cols == 0 ? std::vector<std::int64_t>{rows}
                                                                   : std::vector<std::int64_t>{rows, cols},
                                                   dtype);
    const Eigen::Index c = cols == 0 ? 1 : cols;
    Eigen::MatrixXd m(rows, c);
    for (Eigen::Index r = 0; r < rows; ++r)
      for (Eigen::Index j = 0; j < c; ++j) m(r, j) = v[static_cast<std::size_t>(r * c + j)];
    return m;
  };
  const auto sigmoid = [](double z) { return 1.0 / (1.0 + std::exp(-z)); };
  const Eigen::MatrixXd x_mean = tensor("norm.x_mean", n_in, 0, "F64"), x_std = tensor("norm.x_std", n_in, 0, "F64");
  std::vector<Eigen::VectorXd> inputs;
  for (Eigen::Index t = 0; t < window.rows(); ++t) {
    inputs.push_back(((window.row(t).transpose() - x_mean).array() / x_std.array()).matrix());
  }
  for (int l = 0; l < layers; ++l) {
    const std::string s = std::to_string(l);
    const Eigen::MatrixXd w_ih = tensor("lstm.weight_ih_l" + s, 4 * hidden, l == 0 ? n_in : hidden, "F32");
    const Eigen::MatrixXd w_hh = tensor("lstm.weight_hh_l" + s, 4 * hidden, hidden, "F32");
    const Eigen::VectorXd b = tensor("lstm.bias_ih_l" + s, 4 * hidden, 0, "F32") +
                              tensor("lstm.bias_hh_l" + s, 4 * hidden, 0, "F32");
    Eigen::VectorXd h = Eigen::VectorXd::Zero(hidden), c = Eigen::VectorXd::Zero(hidden);
    for (auto& x : inputs) {
      const Eigen::VectorXd z = w_ih * x + w_hh * h + b;
      for (int k = 0; k < hidden; ++k) {
        const double i = sigmoid(z(k)), f = sigmoid(z(hidden + k)), g = std::tanh(z(2 * hidden + k)),
                     o = sigmoid(z(3 * hidden + k));
        c(k) = f * c(k) + i * g;
        h(k) = o * std::tanh(c(k));
      }
      x = h;
    }
  }
  const Eigen::VectorXd y = tensor("head.weight", n_out, hidden, "F32") * inputs.back() +
                            tensor("head.bias", n_out, 0, "F32");
  return (y.array() * tensor("norm.y_std", n_out, 0, "F64").array() + tensor("norm.y_mean", n_out, 0, "F64").array())
      .matrix();
}

struct Size {
  const char* feature_set;
  int nx, window, hidden, layers;
};

class LstmSizes : public ::testing::TestWithParam<Size> {};

TEST_P(LstmSizes, MatchesTheDoublePrecisionReference) {
  const Size s = GetParam();
  TempDir dir;
  Lstm lstm = Lstm::random(metadata(s.feature_set, s.nx, s.window, s.hidden, s.layers), 7);
  lstm.save(dir.file("m.safetensors"));
  for (unsigned k = 0; k < 5; ++k) {
    const Eigen::MatrixXd w = random_window(s.window, lstm.n_in(), k);
    const Eigen::VectorXd expected = reference_forward(dir.file("m.safetensors"), w);
    const Eigen::VectorXd got = lstm.predict(w);
    ASSERT_EQ(got.size(), s.nx);
    EXPECT_LE((got - expected).cwiseAbs().maxCoeff(), 1e-5 * expected.cwiseAbs().maxCoeff());
  }
}

INSTANTIATE_TEST_SUITE_P(Sizes, LstmSizes,
                         ::testing::Values(Size{"paper", 8, 5, 8, 1}, Size{"paper", 8, 5, 64, 2},
                                           Size{"state", 4, 3, 37, 3}, Size{"paper", 12, 1, 16, 2},
                                           Size{"paper", 6, 64, 8, 1}, Size{"paper", 8, 5, 512, 2},
                                           Size{"state", 3, 13, 32, 2}),
                         [](const ::testing::TestParamInfo<Size>& info) {
                           const Size& s = info.param;
                           return std::string(s.feature_set) + "_nx" + std::to_string(s.nx) + "_p" +
                                  std::to_string(s.window) + "_h" + std::to_string(s.hidden) + "_l" +
                                  std::to_string(s.layers);
                         });

TEST(Lstm, LoadReproducesTheSavedModel) {
  TempDir dir;
  Lstm lstm = Lstm::random(metadata("state", 6, 4, 24, 2), 1);
  lstm.save(dir.file("m.safetensors"));
  Lstm loaded = Lstm::load(dir.file("m.safetensors"), lbmpc::LstmPrecision::float32);
  EXPECT_EQ(Lstm::load(dir.file("m.safetensors")).precision(), lbmpc::kDefaultLstmPrecision);
  EXPECT_EQ(loaded.metadata().feature_set, "state");
  EXPECT_EQ(loaded.n_in(), 14);
  EXPECT_EQ(loaded.n_out(), 6);
  EXPECT_EQ(loaded.metadata().nominal_fingerprint, "0123456789abcdef");
  EXPECT_DOUBLE_EQ(loaded.metadata().dt, 0.01);
  const Eigen::MatrixXd w = random_window(4, 14, 3);
  EXPECT_EQ(lstm.predict(w), loaded.predict(w));
}

TEST(Lstm, PredictIntoReadsARowBlockOfALargerMatrix) {
  Lstm lstm = Lstm::random(metadata("paper", 8, 5, 32, 2), 2);
  const Eigen::MatrixXd history = random_window(12, 10, 4);
  Eigen::VectorXd out(8);
  lstm.predict_into(history.middleRows(3, 5), out);
  const Eigen::MatrixXd copy = history.middleRows(3, 5);
  EXPECT_EQ(out, lstm.predict(copy));
}

// The autoregressive pass against count predict() calls with the same feedback, done by hand: identical (a window
// is a horizon of one; each window's arithmetic does not depend on the others in its stages).
void expect_autoregressive_matches_windows(Lstm& lstm, int count, int feedback_column) {
  const int p = lstm.window();
  const Eigen::MatrixXd start = random_window(count + p - 1, lstm.n_in(), 11);
  Eigen::MatrixXd expected_rows = start, expected(lstm.n_out(), count);
  for (int l = 0; l < count; ++l) {
    const Eigen::MatrixXd window = expected_rows.middleRows(l, p);
    expected.col(l) = lstm.predict(window);
    if (l + p < expected_rows.rows()) {
      expected_rows.row(l + p).segment(feedback_column, lstm.n_out()) = expected.col(l).transpose();
    }
  }
  Eigen::MatrixXd rows = start, got(lstm.n_out(), count);
  lstm.predict_autoregressive_into(rows, count, feedback_column, got);
  EXPECT_EQ(got, expected);
  EXPECT_EQ(rows, expected_rows);
  EXPECT_EQ(rows.topRows(p), start.topRows(p));  // the untouched rows stay as they were
}

TEST(Lstm, AutoregressivePassMatchesWindowByWindowPrediction) {
  Lstm large = Lstm::random(metadata("paper", 8, 5, 512, 2), 21);
  expect_autoregressive_matches_windows(large, 20, 0);
  expect_autoregressive_matches_windows(large, 1, 0);
  Lstm deep = Lstm::random(metadata("state", 4, 7, 256, 3), 22);  // 7 columns: two calls of the AVX2 kernel
  expect_autoregressive_matches_windows(deep, 9, 4);
  Lstm small = Lstm::random(metadata("paper", 8, 5, 37, 2), 23, 1.0, lbmpc::LstmPrecision::bfloat16);
  expect_autoregressive_matches_windows(small, 12, 0);
}

TEST(Lstm, AutoregressivePassRejectsBadArguments) {
  Lstm lstm = Lstm::random(metadata("paper", 8, 5, 8, 1), 0);
  Eigen::MatrixXd rows = Eigen::MatrixXd::Zero(10, 10), out(8, 6);
  EXPECT_THROW(lstm.predict_autoregressive_into(rows, 0, 0, out.leftCols(1)), std::invalid_argument);
  EXPECT_THROW(lstm.predict_autoregressive_into(rows, 7, 0, out), std::invalid_argument);  // needs 11 rows
  EXPECT_THROW(lstm.predict_autoregressive_into(rows, 6, 3, out), std::invalid_argument);  // 3 + 8 > 10 columns
  EXPECT_THROW(lstm.predict_autoregressive_into(rows, 6, -1, out), std::invalid_argument);
  EXPECT_THROW(lstm.predict_autoregressive_into(rows, 5, 0, out), std::invalid_argument);  // outputs 8 x 6, not 8 x 5
  rows(9, 4) = std::nan("");
  EXPECT_THROW(lstm.predict_autoregressive_into(rows, 6, 0, out), std::invalid_argument);
  rows(9, 4) = 0.0;
  EXPECT_NO_THROW(lstm.predict_autoregressive_into(rows, 6, 0, out));
}

TEST(Lstm, CopiesPredictIndependently) {
  Lstm a = Lstm::random(metadata("paper", 8, 5, 32, 2), 5);
  Lstm b = a;
  const Eigen::MatrixXd w1 = random_window(5, 10, 1), w2 = random_window(5, 10, 2);
  const Eigen::VectorXd first = a.predict(w1);
  b.predict(w2);
  EXPECT_EQ(a.predict(w1), first);
  EXPECT_EQ(b.predict(w1), first);
}

TEST(Lstm, CopiesShareTheConstantModel) {
  const Lstm a = Lstm::random(metadata("paper", 8, 5, 32, 2), 5);
  const Lstm b = a;
  EXPECT_EQ(a.model().get(), b.model().get());
  const lbmpc::LstmResidualModel residual(a, 2);
  EXPECT_EQ(residual.workspace().shared_model().get(), a.model().get());
  EXPECT_EQ(residual.workspace().threads(), 2);
}

// ---- reduced precision and threads ----

// A copy of the file at `path` with every gate weight rounded to 8 significant bits, ties to even (the bfloat16
// values), by frexp/ldexp arithmetic: the model a bfloat16 Lstm must compute.
void write_rounded_copy(const std::string& path, const std::string& rounded_path) {
  const SafetensorsFile file = SafetensorsFile::read(path);
  std::map<std::string, SafetensorsTensor> tensors = file.tensors();
  for (auto& [name, tensor] : tensors) {
    if (name.rfind("lstm.weight_", 0) != 0) continue;
    std::vector<double> values = file.real_tensor(name, tensor.shape, "F32");
    for (double& v : values) {
      int exponent = 0;
      const double mantissa = std::frexp(v, &exponent);
      v = std::ldexp(std::nearbyint(std::ldexp(mantissa, 8)), exponent - 8);
    }
    tensor = lbmpc::make_real_tensor(tensor.shape, values, "F32");
  }
  lbmpc::write_safetensors(rounded_path, tensors, file.metadata());
}

TEST_P(LstmSizes, BfloatSixteenComputesTheModelWithRoundedWeights) {
  const Size s = GetParam();
  TempDir dir;
  Lstm::random(metadata(s.feature_set, s.nx, s.window, s.hidden, s.layers), 7).save(dir.file("m.safetensors"));
  write_rounded_copy(dir.file("m.safetensors"), dir.file("rounded.safetensors"));
  Lstm lstm = Lstm::load(dir.file("m.safetensors"), lbmpc::LstmPrecision::bfloat16);
  EXPECT_EQ(lstm.precision(), lbmpc::LstmPrecision::bfloat16);
  double largest_rounding_effect = 0.0;
  for (unsigned k = 0; k < 3; ++k) {
    const Eigen::MatrixXd w = random_window(s.window, lstm.n_in(), k);
    const Eigen::VectorXd expected = reference_forward(dir.file("rounded.safetensors"), w);
    const Eigen::VectorXd got = lstm.predict(w);
    EXPECT_LE((got - expected).cwiseAbs().maxCoeff(), 1e-5 * expected.cwiseAbs().maxCoeff());
    const Eigen::VectorXd exact = reference_forward(dir.file("m.safetensors"), w);
    largest_rounding_effect = std::max(largest_rounding_effect, (exact - expected).cwiseAbs().maxCoeff() /
                                                                    expected.cwiseAbs().maxCoeff());
  }
  EXPECT_GT(largest_rounding_effect, 1e-5);  // the rounding is visible: the comparison above can tell
}

TEST(Lstm, ReducedPrecisionModelsCannotBeSavedOrConverted) {
  TempDir dir;
  const Lstm full = Lstm::random(metadata("paper", 8, 5, 16, 1), 3);
  const Lstm reduced = full.with_precision(lbmpc::LstmPrecision::bfloat16);
  EXPECT_EQ(reduced.precision(), lbmpc::LstmPrecision::bfloat16);
  EXPECT_LT(reduced.weight_bytes(), full.weight_bytes());
  EXPECT_THROW(reduced.save(dir.file("r.safetensors")), std::logic_error);
  EXPECT_THROW(reduced.with_precision(lbmpc::LstmPrecision::float32), std::logic_error);
}

// Outputs of one window and of a horizon (predict_horizon_stage with the feedback of the "paper" features).
struct Outputs {
  Eigen::VectorXd window;
  Eigen::MatrixXd horizon;
};

Outputs run_workspace(lbmpc::LstmWorkspace& ws, int count) {
  const lbmpc::LstmModel& m = ws.model();
  const int p = m.window();
  Outputs o{Eigen::VectorXd(m.n_out()), Eigen::MatrixXd(m.n_out(), count)};
  Eigen::MatrixXd rows = random_window(count + p - 1, m.n_in(), 5);
  for (int repeat = 0; repeat < 2; ++repeat) {  // a second horizon starts from zero state again
    Eigen::MatrixXd r = rows;
    for (int stage = 0; stage < count + p - 1; ++stage) {
      const int l = ws.predict_horizon_stage(stage, count, r, o.horizon, 0);
      if (l >= 0 && l + p < r.rows()) r.row(l + p).head(m.n_out()) = o.horizon.col(l).transpose();
      if (stage == 2) ws.predict_into(rows.topRows(p), o.window);  // between stages: its own state
    }
  }
  return o;
}

class LstmThreads : public ::testing::TestWithParam<std::tuple<lbmpc::LstmPrecision, int>> {};

// Threaded workspaces split every layer's units between threads: each unit's arithmetic is unchanged, so the
// results are bit-identical to one thread, for hidden sizes that are and are not multiples of the SIMD width.
TEST_P(LstmThreads, ResultsAreIdenticalToOneThread) {
  const auto [precision, hidden] = GetParam();
  const auto model = Lstm::random(metadata("paper", 8, 5, hidden, 2), 31, 0.1, precision).model();
  lbmpc::LstmWorkspace one(model, 1);
  const Outputs expected = run_workspace(one, 20);
  EXPECT_GT(expected.horizon.cwiseAbs().maxCoeff(), 1e-3);
  for (const int threads : {2, 3}) {
    lbmpc::LstmWorkspace many(model, threads);
    EXPECT_EQ(many.threads(), threads);
    const Outputs got = run_workspace(many, 20);
    EXPECT_EQ(got.window, expected.window) << threads << " threads";
    EXPECT_EQ(got.horizon, expected.horizon) << threads << " threads";
  }
}

TEST_P(LstmThreads, ResultsAreIdenticalWhenTheOtherCoreIsBusy) {
  const auto [precision, hidden] = GetParam();
  const auto model = Lstm::random(metadata("paper", 8, 5, hidden, 2), 32, 0.1, precision).model();
  lbmpc::LstmWorkspace one(model, 1);
  const Outputs expected = run_workspace(one, 12);
  lbmpc::LstmWorkspace two(model, 2);
  std::atomic<bool> stop{false};
  std::vector<std::thread> busy;
  for (unsigned k = 0; k < std::max(2u, std::thread::hardware_concurrency()); ++k) {
    busy.emplace_back([&] {
      volatile unsigned long x = 0;
      while (!stop.load(std::memory_order_relaxed)) x = x + 1;
    });
  }
  for (int k = 0; k < 3; ++k) {
    const Outputs got = run_workspace(two, 12);
    EXPECT_EQ(got.horizon, expected.horizon);
    EXPECT_EQ(got.window, expected.window);
  }
  stop.store(true);
  for (std::thread& t : busy) t.join();
}

// The multiply-adds of a horizon, from the equations: from scratch, every window does p steps, the first without
// the recurrent product, layer 0 projects each of the count + p - 1 rows once; with the kept history (here p = 3,
// count = 4, history 2), one stage of 3 windows (2 past their first step), then stages 2 .. 5 with 3, 3, 2, 1
// windows of which 2, 2, 2, 1 past their first step.
TEST(Lstm, HorizonMultiplyAddsCountTheWavefront) {
  const auto model = Lstm::random(metadata("paper", 8, 3, 16, 2), 1).model();
  const std::int64_t h4 = 4 * 16, n_in = model->n_in(), heads = 4 * 8 * 16;
  // One row through layer 0's W_ih; one column through a 16-deep matrix.
  const std::int64_t row = h4 * n_in, step = h4 * 16;
  EXPECT_EQ(model->horizon_multiply_adds(4), 6 * row + 4 * 3 * step + 2 * 4 * 2 * step + heads);
  const std::int64_t push = row + 3 * step + 2 * 2 * step;
  const std::int64_t stages = 4 * row + (3 + 3 + 2 + 1) * step + 2 * (2 + 2 + 2 + 1) * step;
  EXPECT_EQ(model->horizon_multiply_adds(4, 2), push + stages + heads);
  // The same stages as (columns, recurrent) pairs.
  const auto pairs = [](const std::vector<lbmpc::LstmModel::HorizonStage>& list) {
    std::vector<std::pair<int, int>> out;
    for (const auto& s : list) out.emplace_back(s.columns, s.recurrent);
    return out;
  };
  using Pairs = std::vector<std::pair<int, int>>;
  EXPECT_EQ(pairs(model->horizon_stages(4)), (Pairs{{1, 0}, {2, 1}, {3, 2}, {3, 2}, {2, 2}, {1, 1}}));
  EXPECT_EQ(pairs(model->horizon_stages(4, 2)), (Pairs{{3, 2}, {3, 2}, {3, 2}, {2, 2}, {1, 1}}));
}

// One horizon over `rows` whose first h rows are history, the "paper" feedback into the later rows; the outputs.
Eigen::MatrixXd run_horizon(lbmpc::LstmWorkspace& ws, Eigen::MatrixXd rows, int count, int h) {
  const int p = ws.model().window(), n_out = ws.model().n_out();
  Eigen::MatrixXd outputs = Eigen::MatrixXd::Constant(n_out, count, std::nan(""));
  for (int stage = 0; stage < count + p - 1; ++stage) {
    const int l = ws.predict_horizon_stage(stage, count, rows, outputs, h);
    EXPECT_EQ(l, stage - p + 1 >= 0 ? stage - p + 1 : -1) << "stage " << stage;
    if (l >= 0 && l + p < rows.rows()) rows.row(l + p).head(n_out) = outputs.col(l).transpose();
  }
  return outputs;
}

// The kept history, as the controller uses it: every sample's p finished rows are the last sample's moved up by
// one, the horizon rows after them new; "rti" passes all p with h = p, "step" the last p - 1 with h = p - 1; a
// second pass of one sample (SQP), and jumps to unrelated rows (a reset). Against a workspace without history, bit
// for bit, and the history is reused on every horizon that can reuse it.
TEST_P(LstmThreads, KeptHistoryGivesTheSameOutputs) {
  const auto [precision, hidden] = GetParam();
  const auto model = Lstm::random(metadata("paper", 8, 5, hidden, 2), 33, 0.1, precision).model();
  const int p = 5, count = 7, n_in = model->n_in();
  const Eigen::MatrixXd first = random_window(40, n_in, 6), second = random_window(40, n_in, 7);
  // Its first row equals the workspace's initial (unknown) history row: only the validity of the kept windows tells
  // that window 0 is not kept after a "step" horizon.
  Eigen::MatrixXd zero_first = random_window(40, n_in, 8);
  zero_first.row(0).setZero();
  struct Sample {
    const Eigen::MatrixXd* trajectory;
    int k;
    bool rti;
  };
  const Sample samples[] = {{&zero_first, 0, false}, {&zero_first, 0, true},
                            {&first, 0, true},  {&first, 1, true},   {&first, 1, false}, {&first, 2, false},
                            {&first, 3, false}, {&first, 4, true},   {&second, 9, false}, {&second, 10, true},
                            {&second, 11, true}, {&second, 11, false}, {&second, 12, false}};
  for (const int threads : {1, 2}) {
    lbmpc::LstmWorkspace kept(model, threads), plain(model, 1);
    for (std::size_t n = 0; n < std::size(samples); ++n) {
      const Sample& s = samples[n];
      // History: trajectory rows k .. k+p-1; horizon rows: new ones for every pass.
      const int first_row = s.rti ? 0 : 1, h = p - first_row, rows_needed = count + p - 1;
      Eigen::MatrixXd rows(rows_needed, n_in);
      rows.topRows(h) = s.trajectory->middleRows(s.k + first_row, h);
      rows.bottomRows(rows_needed - h) = random_window(rows_needed - h, n_in, 100 + static_cast<unsigned>(n));
      const Eigen::MatrixXd expected = run_horizon(plain, rows, count, 0);
      ASSERT_EQ(run_horizon(kept, rows, count, h), expected) << "sample " << n << ", " << threads << " threads";
    }
    // Not reused: the first two (nothing kept; window 0 not kept), the first of `first` and the jump.
    EXPECT_EQ(kept.history_reuses(), static_cast<long>(std::size(samples)) - 4) << threads << " threads";
    EXPECT_EQ(plain.history_reuses(), 0);
  }
}

INSTANTIATE_TEST_SUITE_P(Cases, LstmThreads,
                         ::testing::Combine(::testing::Values(lbmpc::LstmPrecision::float32,
                                                              lbmpc::LstmPrecision::bfloat16),
                                            ::testing::Values(64, 512, 37)),
                         [](const auto& info) {
                           return std::string(lbmpc::precision_name(std::get<0>(info.param))) + "_hidden" +
                                  std::to_string(std::get<1>(info.param));
                         });

TEST(Lstm, WorkspaceRejectsBadThreadCountsNamingTheField) {
  const Lstm lstm = Lstm::random(metadata("paper", 8, 5, 16, 1), 3);
  for (const int threads : {0, -1, lbmpc::LstmLimits::max_threads + 1}) {
    try {
      lbmpc::LstmResidualModel model(lstm, threads, "MpcSettings.lstm_threads");
      FAIL() << threads;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("MpcSettings.lstm_threads"), std::string::npos) << e.what();
    }
  }
}

TEST(Lstm, PredictRejectsBadWindows) {
  Lstm lstm = Lstm::random(metadata("paper", 8, 5, 8, 1), 0);
  EXPECT_THROW(lstm.predict(Eigen::MatrixXd::Zero(4, 10)), std::invalid_argument);
  EXPECT_THROW(lstm.predict(Eigen::MatrixXd::Zero(5, 9)), std::invalid_argument);
  Eigen::MatrixXd w = Eigen::MatrixXd::Zero(5, 10);
  w(2, 3) = std::nan("");
  try {
    lstm.predict(w);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("(2, 3)"), std::string::npos) << e.what();
  }
}

TEST(Lstm, RandomRejectsBadMetadata) {
  EXPECT_THROW(Lstm::random(metadata("paper", 8, 5, 4, 1), 0), std::invalid_argument);     // hidden < 8
  EXPECT_THROW(Lstm::random(metadata("paper", 8, 5, 2048, 1), 0), std::invalid_argument);  // hidden > 1024
  EXPECT_THROW(Lstm::random(metadata("paper", 8, 5, 8, 4), 0), std::invalid_argument);     // layers > 3
  EXPECT_THROW(Lstm::random(metadata("paper", 8, 65, 8, 1), 0), std::invalid_argument);    // window > 64
  EXPECT_THROW(Lstm::random(metadata("delta", 8, 5, 8, 1), 0), std::invalid_argument);
  LstmMetadata m = metadata("paper", 8, 5, 8, 1);
  m.n_in = 11;
  EXPECT_THROW(Lstm::random(m, 0), std::invalid_argument);
}

// ---- invalid model files: start from a good file, change one thing, expect an error naming file and problem ----

struct ModelFile {
  std::map<std::string, SafetensorsTensor> tensors;
  std::map<std::string, std::string> metadata;
};

ModelFile good_model_file(const TempDir& dir) {
  Lstm::random(metadata("paper", 8, 5, 16, 2), 3).save(dir.file("good.safetensors"));
  const SafetensorsFile file = SafetensorsFile::read(dir.file("good.safetensors"));
  return {file.tensors(), file.metadata()};
}

void expect_load_error(const TempDir& dir, const ModelFile& model, const std::string& problem) {
  const std::string path = dir.file("bad.safetensors");
  lbmpc::write_safetensors(path, model.tensors, model.metadata);
  try {
    Lstm::load(path);
    FAIL() << "no error, expected: " << problem;
  } catch (const FileFormatError& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find(path), std::string::npos) << message;
    EXPECT_NE(message.find(problem), std::string::npos) << message;
  }
}

TEST(LstmFile, GoodFileLoads) {
  TempDir dir;
  const ModelFile model = good_model_file(dir);
  lbmpc::write_safetensors(dir.file("copy.safetensors"), model.tensors, model.metadata);
  EXPECT_EQ(Lstm::load(dir.file("copy.safetensors")).hidden(), 16);
}

struct BadModelFile {
  const char* name;
  void (*change)(ModelFile&);  ///< applied to a good file
  const char* problem;         ///< expected in the error message
};

class LstmBadFile : public ::testing::TestWithParam<BadModelFile> {};

TEST_P(LstmBadFile, LoadFailsNamingTheFileAndTheProblem) {
  TempDir dir;
  ModelFile model = good_model_file(dir);
  GetParam().change(model);
  expect_load_error(dir, model, GetParam().problem);
}

INSTANTIATE_TEST_SUITE_P(
    Cases, LstmBadFile,
    ::testing::Values(
        BadModelFile{"MissingTensor",
                     [](ModelFile& m) {
                       m.tensors.erase("lstm.weight_hh_l1");
                     },
                     "missing tensor 'lstm.weight_hh_l1'"},
        BadModelFile{"ExtraTensor",
                     [](ModelFile& m) {
                       m.tensors["lstm.weight_ih_l2"] = m.tensors["lstm.weight_ih_l1"];
                     },
                     "unexpected tensor 'lstm.weight_ih_l2'"},
        BadModelFile{"TensorShapeDoesNotFitTheMetadata",
                     [](ModelFile& m) {
                       m.metadata["hidden"] = "17";
                     },
                     "expected [68, 10] from the metadata"},
        BadModelFile{"WeightOfWrongDtype",
                     [](ModelFile& m) {
                       m.tensors["head.bias"] = lbmpc::make_real_tensor({8}, std::vector<double>(8, 0.5), "F64");
                     },
                     "tensor 'head.bias' has dtype F64, expected F32"},
        BadModelFile{"NanWeight",
                     [](ModelFile& m) {
                       std::vector<double> values(16 * 4 * 16, 0.1);
                       values[5] = std::nan("");
                       m.tensors["lstm.weight_hh_l0"] = lbmpc::make_real_tensor({64, 16}, values, "F32");
                     },
                     "tensor 'lstm.weight_hh_l0' holds a non-finite value (nan) at flat index 5"},
        BadModelFile{"ZeroStandardDeviation",
                     [](ModelFile& m) {
                       m.tensors["norm.x_std"] = lbmpc::make_real_tensor({10}, std::vector<double>(10, 0.0), "F64");
                     },
                     "'norm.x_std' must be > 0"},
        BadModelFile{"WrongFormatName",
                     [](ModelFile& m) {
                       m.metadata["format"] = "something else";
                     },
                     "'format' must be 'lbmpc.residual_lstm'"},
        BadModelFile{"NoMetadataAtAll",
                     [](ModelFile& m) {
                       m.metadata.clear();
                     },
                     "'format' must be"},
        BadModelFile{"UnsupportedFormatVersion",
                     [](ModelFile& m) {
                       m.metadata["format_version"] = "2";
                     },
                     "unsupported format_version '2'"},
        BadModelFile{"MissingMetadataKey",
                     [](ModelFile& m) {
                       m.metadata.erase("nominal_fingerprint");
                     },
                     "lacks the key 'nominal_fingerprint'"},
        BadModelFile{"NonIntegerWindow",
                     [](ModelFile& m) {
                       m.metadata["window"] = "5.5";
                     },
                     "'window' is not an integer: '5.5'"},
        BadModelFile{"NonFiniteDt",
                     [](ModelFile& m) {
                       m.metadata["dt"] = "nan";
                     },
                     "'dt' is not a finite number"},
        BadModelFile{"HiddenOutOfRange",
                     [](ModelFile& m) {
                       m.metadata["hidden"] = "4096";
                     },
                     "LstmMetadata.hidden: expected 8..1024, got 4096"},
        BadModelFile{"InputWidthInconsistentWithTheFeatureSet",
                     [](ModelFile& m) {
                       m.metadata["feature_set"] = "state";
                     },
                     "feature set 'state' with nx = 8 needs 18, got 10"},
        BadModelFile{"UnknownFeatureSet",
                     [](ModelFile& m) {
                       m.metadata["feature_set"] = "everything";
                     },
                     "expected \"paper\" or \"state\", got \"everything\""},
        BadModelFile{"OutputWidthDifferentFromNx",
                     [](ModelFile& m) {
                       m.metadata["n_out"] = "7";
                     },
                     "n_out: must equal nx = 8, got 7"}),
    [](const ::testing::TestParamInfo<BadModelFile>& info) { return std::string(info.param.name); });

}  // namespace
