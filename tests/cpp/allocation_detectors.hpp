#pragma once
// The two allocation detectors of the no-allocation tests, for one source file per test executable: the handler of
// Eigen's runtime malloc guard (the core copy built with eigen_malloc_guard.hpp calls it) and a counting
// malloc/calloc/realloc/aligned_alloc/posix_memalign that sees every heap allocation, OSQP's C code included, while
// `counting` is set (not under ASan, which owns malloc: LBMPC_COUNTS_MALLOC is then 0).
#include <atomic>
#include <cstddef>

namespace {
std::atomic<long> eigen_assertion_failures{0};
std::atomic<long> heap_allocations{0};
std::atomic<bool> counting{false};
}  // namespace

void lbmpc_eigen_assertion_failed(const char* /*condition*/) { ++eigen_assertion_failures; }

#if !defined(__SANITIZE_ADDRESS__)
#define LBMPC_COUNTS_MALLOC 1
extern "C" {
void* __libc_malloc(std::size_t size);
void* __libc_calloc(std::size_t count, std::size_t size);
void* __libc_realloc(void* pointer, std::size_t size);
void* __libc_memalign(std::size_t alignment, std::size_t size);
void __libc_free(void* pointer);

void* malloc(std::size_t size) {
  if (counting) ++heap_allocations;
  return __libc_malloc(size);
}
void* calloc(std::size_t count, std::size_t size) {
  if (counting) ++heap_allocations;
  return __libc_calloc(count, size);
}
void* realloc(void* pointer, std::size_t size) {
  if (counting) ++heap_allocations;
  return __libc_realloc(pointer, size);
}
void* aligned_alloc(std::size_t alignment, std::size_t size) {
  if (counting) ++heap_allocations;
  return __libc_memalign(alignment, size);
}
int posix_memalign(void** pointer, std::size_t alignment, std::size_t size) {
  if (counting) ++heap_allocations;
  *pointer = __libc_memalign(alignment, size);
  return *pointer ? 0 : 12;  // ENOMEM
}
void free(void* pointer) { __libc_free(pointer); }
}
#else
#define LBMPC_COUNTS_MALLOC 0
#endif
