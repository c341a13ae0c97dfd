// CacheWarmer: line counting of registered ranges and the slicing cursor of prefetch_lines.
#include <gtest/gtest.h>

#include <cstdint>
#include <vector>

#include "lbmpc/cache_warmer.hpp"

namespace {

using lbmpc::CacheWarmer;

// 64-byte lines touched by [address, address + bytes): index of the last line minus index of the first, plus one.
std::size_t lines_touched(const void* data, std::size_t bytes) {
  const auto address = reinterpret_cast<std::uintptr_t>(data);
  return (address + bytes - 1) / 64 - address / 64 + 1;
}

TEST(CacheWarmer, CountsEveryLineARangeTouches) {
  alignas(64) static char buffer[1024];
  CacheWarmer warmer;
  warmer.add(buffer + 63, 1);  // the last byte of line 0
  EXPECT_EQ(warmer.lines(), 1u);
  warmer.add(buffer + 63, 2);  // straddles lines 0 and 1
  EXPECT_EQ(warmer.lines(), 3u);
  warmer.add(buffer, 1024);  // 16 whole lines
  EXPECT_EQ(warmer.lines(), 19u);
  warmer.add(buffer, 0);  // empty: ignored
  warmer.add(nullptr, 100);
  EXPECT_EQ(warmer.ranges(), 3u);

  const Eigen::VectorXd vector = Eigen::VectorXd::Zero(101);
  const Eigen::MatrixXf matrix = Eigen::MatrixXf::Zero(7, 13);
  CacheWarmer eigen;
  eigen.add(vector);
  eigen.add(matrix);
  EXPECT_EQ(eigen.lines(), lines_touched(vector.data(), 101 * sizeof(double)) +
                               lines_touched(matrix.data(), 7 * 13 * sizeof(float)));
}

TEST(CacheWarmer, PrefetchesEachLineOncePerRestartInSlices) {
  std::vector<double> a(1000), b(37), c(5000);
  CacheWarmer warmer;
  warmer.add(a.data(), a.size() * sizeof(double));
  warmer.add(b.data(), b.size() * sizeof(double));
  warmer.add(c.data(), c.size() * sizeof(double));
  const std::size_t total = warmer.lines();
  for (const std::size_t slice : {std::size_t{1}, std::size_t{7}, std::size_t{64}, total, total + 5}) {
    warmer.restart();
    std::size_t issued = 0, calls = 0;
    while (true) {
      const std::size_t now = warmer.prefetch_lines(slice);
      ASSERT_LE(now, slice);
      if (now == 0) break;
      issued += now;
      ++calls;
    }
    EXPECT_EQ(issued, total) << "slice " << slice;
    EXPECT_EQ(calls, (total + slice - 1) / slice) << "slice " << slice;  // only the last slice is short
    EXPECT_EQ(warmer.prefetch_lines(slice), 0u);                        // exhausted until restart
  }
  CacheWarmer empty;
  EXPECT_EQ(empty.prefetch_lines(10), 0u);
}

}  // namespace
