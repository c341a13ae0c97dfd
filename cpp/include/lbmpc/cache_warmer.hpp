#pragma once
// Prefetching of a computation's working set after something else has streamed through the caches.
#include "lbmpc/eigen_abi.hpp"
#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace lbmpc {

/// A fixed list of memory ranges (a controller's workspace) that can be prefetched into the L2 cache in
/// slices. After a large residual model has streamed its weights through the core's caches, the controller's
/// data is in L3 only; re-reading it on first touch costs one L3 latency per 64-byte line, while a few prefetch
/// instructions per stage, issued ahead of use, overlap that refill with the stage's arithmetic.
/// Ranges are registered once (add allocates); restart and prefetch_lines do not allocate.
class CacheWarmer {
 public:
  static constexpr std::size_t kLineBytes = 64;

  /// Registers `bytes` bytes at `data` (ignored if empty). Order of registration = order of prefetching.
  void add(const void* data, std::size_t bytes);
  /// Registers the storage of a dense Eigen matrix or vector.
  template <class Derived>
  void add(const Eigen::PlainObjectBase<Derived>& m) {
    add(m.data(), static_cast<std::size_t>(m.size()) * sizeof(typename Derived::Scalar));
  }

  std::size_t lines() const { return total_lines_; }  ///< 64-byte lines over all ranges
  std::size_t ranges() const { return ranges_.size(); }
  /// The next prefetch_lines starts again at the first line of the first range.
  void restart();
  /// Prefetches the next `count` lines (fewer at the end of the list) into L2; returns how many were issued.
  std::size_t prefetch_lines(std::size_t count);

 private:
  struct Range {
    std::uintptr_t first_line;  // address of the start rounded down to a line boundary
    std::size_t lines;
  };
  std::vector<Range> ranges_;
  std::size_t total_lines_ = 0;
  std::size_t range_ = 0, line_ = 0;  // cursor: range index and line within it
};

}  // namespace lbmpc
