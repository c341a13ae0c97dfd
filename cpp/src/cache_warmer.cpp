#include "lbmpc/cache_warmer.hpp"

#include <algorithm>

namespace lbmpc {

void CacheWarmer::add(const void* data, std::size_t bytes) {
  if (data == nullptr || bytes == 0) return;
  const auto begin = reinterpret_cast<std::uintptr_t>(data);
  const std::uintptr_t first = begin / kLineBytes * kLineBytes;
  const std::size_t lines = (begin + bytes - first + kLineBytes - 1) / kLineBytes;
  ranges_.push_back({first, lines});
  total_lines_ += lines;
}

void CacheWarmer::restart() {
  range_ = 0;
  line_ = 0;
}

std::size_t CacheWarmer::prefetch_lines(std::size_t count) {
  std::size_t issued = 0;
  while (issued < count && range_ < ranges_.size()) {
    const Range& range = ranges_[range_];
    const std::size_t now = std::min(range.lines - line_, count - issued);
    std::uintptr_t address = range.first_line + line_ * kLineBytes;
    for (std::size_t i = 0; i < now; ++i, address += kLineBytes) {
      __builtin_prefetch(reinterpret_cast<const void*>(address), 0, 2);  // read, into L2 (prefetcht1)
    }
    issued += now;
    line_ += now;
    if (line_ == range.lines) {
      ++range_;
      line_ = 0;
    }
  }
  return issued;
}

}  // namespace lbmpc
