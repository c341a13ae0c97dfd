// The LSTM's gate kernel and its layout for each precision (whatever the SIMD width of the build), against plain
// double-precision products written from the definitions.
#include <gtest/gtest.h>

#include <cfenv>
#include <cmath>
#include <random>

#include "lbmpc/lstm_kernels.hpp"

namespace {

using lbmpc::LstmPrecision;
using lbmpc::lstm_kernels::GatePanels;
using lbmpc::lstm_kernels::kGroupUnits;
using lbmpc::lstm_kernels::kMaxColumns;

// Nearest value with 8 significant bits, ties to even (the bfloat16 values), by frexp/ldexp arithmetic.
float round_to_8_bits(float value) {
  int exponent = 0;
  const double mantissa = std::frexp(static_cast<double>(value), &exponent);  // value = mantissa 2^exponent
  std::fesetround(FE_TONEAREST);
  return static_cast<float>(std::ldexp(std::nearbyint(std::ldexp(mantissa, 8)), exponent - 8));
}

Eigen::MatrixXf random_matrix(Eigen::Index rows, Eigen::Index cols, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  Eigen::MatrixXf m(rows, cols);
  for (Eigen::Index k = 0; k < m.size(); ++k) m.data()[k] = u(rng);
  return m;
}

int padded(int hidden) { return (hidden + kGroupUnits - 1) / kGroupUnits * kGroupUnits; }

TEST(LstmKernels, BfloatSixteenRoundsToNearestEven) {
  using lbmpc::lstm_kernels::from_bfloat16;
  using lbmpc::lstm_kernels::to_bfloat16;
  EXPECT_EQ(from_bfloat16(to_bfloat16(1.0f)), 1.0f);
  EXPECT_EQ(from_bfloat16(to_bfloat16(-3.5f)), -3.5f);
  // 1 + 2^-8 lies halfway between 1 and 1 + 2^-7: ties go to the even significand (1); 1 + 3 2^-8 goes up.
  EXPECT_EQ(from_bfloat16(to_bfloat16(1.0f + std::ldexp(1.0f, -8))), 1.0f);
  EXPECT_EQ(from_bfloat16(to_bfloat16(1.0f + 3 * std::ldexp(1.0f, -8))), 1.0f + std::ldexp(1.0f, -6));
  std::mt19937 rng(3);
  std::normal_distribution<float> n(0.0f, 0.1f);
  for (int k = 0; k < 10000; ++k) {
    const float v = n(rng);
    ASSERT_EQ(from_bfloat16(to_bfloat16(v)), round_to_8_bits(v)) << v;
  }
  EXPECT_THROW(to_bfloat16(3.4e38f), std::invalid_argument);  // rounds up beyond the largest bfloat16
}

TEST(LstmKernels, PrecisionNamesRoundTripAndUnknownOnesAreRejected) {
  for (const LstmPrecision p : {LstmPrecision::float32, LstmPrecision::bfloat16}) {
    EXPECT_EQ(lbmpc::parse_precision(lbmpc::precision_name(p)), p);
  }
  try {
    lbmpc::parse_precision("int4", "MpcSettings.lstm_precision");
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("MpcSettings.lstm_precision"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("\"int4\""), std::string::npos) << e.what();
  }
}

class GatePanelsOf : public ::testing::TestWithParam<std::tuple<LstmPrecision, int>> {};

TEST_P(GatePanelsOf, UnpackGivesTheStoredWeightsInPyTorchOrder) {
  const auto [precision, hidden] = GetParam();
  const Eigen::MatrixXf w = random_matrix(4 * hidden, 13, 1);
  const GatePanels panels(w, hidden, padded(hidden), precision);
  const Eigen::MatrixXf back = panels.unpack(hidden);
  for (Eigen::Index k = 0; k < w.size(); ++k) {
    const float expected = precision == LstmPrecision::float32 ? w.data()[k] : round_to_8_bits(w.data()[k]);
    ASSERT_EQ(back.data()[k], expected) << "element " << k;
  }
  const std::int64_t value_bytes = precision == LstmPrecision::float32 ? 4 : 2;
  EXPECT_EQ(panels.bytes(), 4 * padded(hidden) * 13 * value_bytes);
}

// accumulate against gates = init + W x in double precision, with W as stored (rounded for bfloat16), for every
// column count up to two kernel calls, each group, and unit-group row order.
TEST_P(GatePanelsOf, AccumulateAddsTheProductForEveryColumnCount) {
  const auto [precision, hidden] = GetParam();
  const int depth = 29, hp = padded(hidden), groups = hp / kGroupUnits, group_rows = 4 * kGroupUnits;
  const Eigen::MatrixXf w = random_matrix(4 * hidden, depth, 2);
  const GatePanels panels(w, hidden, hp, precision);
  const Eigen::MatrixXd stored = panels.unpack(hidden).cast<double>();
  for (int columns = 1; columns <= 2 * kMaxColumns + 1; ++columns) {
    const Eigen::MatrixXf x = random_matrix(depth, columns, 10 + columns);
    std::vector<const float*> pointers;
    for (int c = 0; c < columns; ++c) pointers.push_back(x.col(c).data());
    const Eigen::MatrixXf init = random_matrix(4 * hp, columns, 20 + columns);
    Eigen::MatrixXf gates = init;
    // Group by group, and all groups at once (several panels per kernel call): the same sums.
    for (int j = 0; j < groups; ++j) panels.accumulate(j, 1, pointers.data(), columns, gates.data() + j * group_rows, 4 * hp);
    Eigen::MatrixXf at_once = init;
    panels.accumulate(0, groups, pointers.data(), columns, at_once.data(), 4 * hp);
    ASSERT_EQ(at_once, gates) << "columns " << columns;
    for (int c = 0; c < columns; ++c) {
      for (int j = 0; j < groups; ++j) {
        for (int gate = 0; gate < 4; ++gate) {
          for (int u = 0; u < kGroupUnits; ++u) {
            const int unit = j * kGroupUnits + u, row = j * group_rows + gate * kGroupUnits + u;
            double expected = init(row, c);
            if (unit < hidden) expected += stored.row(gate * hidden + unit).dot(x.col(c).cast<double>());
            ASSERT_NEAR(gates(row, c), expected, 1e-5) << "columns " << columns << " column " << c << " unit " << unit;
          }
        }
      }
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Cases, GatePanelsOf,
                         ::testing::Combine(::testing::Values(LstmPrecision::float32, LstmPrecision::bfloat16),
                                            ::testing::Values(8, 37, 64)),
                         [](const auto& info) {
                           return std::string(lbmpc::precision_name(std::get<0>(info.param))) + "_hidden" +
                                  std::to_string(std::get<1>(info.param));
                         });

TEST(LstmKernels, UpdateCellIsTheLstmCell) {
  std::mt19937 rng(4);
  std::normal_distribution<float> n(0.0f, 2.0f);
  const auto sigmoid = [](double z) { return 1.0 / (1.0 + std::exp(-z)); };
  for (const bool zero_state : {false, true}) {
    std::vector<float> gates(4 * kGroupUnits), cell(kGroupUnits), hidden(kGroupUnits);
    for (float& g : gates) g = n(rng);
    for (float& c : cell) c = n(rng);
    const std::vector<float> cell_before = cell;
    lbmpc::lstm_kernels::update_cell(gates.data(), zero_state, cell.data(), hidden.data());
    for (int u = 0; u < kGroupUnits; ++u) {
      const double i = sigmoid(gates[u]), f = sigmoid(gates[kGroupUnits + u]);
      const double g = std::tanh(gates[2 * kGroupUnits + u]), o = sigmoid(gates[3 * kGroupUnits + u]);
      const double c = f * (zero_state ? 0.0 : cell_before[u]) + i * g;
      EXPECT_NEAR(cell[u], c, 1e-6 * (1 + std::abs(c)));
      EXPECT_NEAR(hidden[u], o * std::tanh(c), 1e-6);
    }
  }
}

}  // namespace
