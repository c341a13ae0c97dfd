#include "lbmpc/worker_team.hpp"

#include <chrono>
#include <climits>
#include <stdexcept>
#include <string>

#if defined(__linux__)
#include <linux/futex.h>
#include <sched.h>
#include <sys/syscall.h>
#include <unistd.h>
#endif
#if defined(__SSE2__)
#include <immintrin.h>
#endif

namespace lbmpc {

namespace {

using Clock = std::chrono::steady_clock;

inline void cpu_relax() {
#if defined(__SSE2__)
  _mm_pause();
#endif
}

static_assert(sizeof(std::atomic<std::uint32_t>) == sizeof(std::uint32_t) &&
                  std::atomic<std::uint32_t>::is_always_lock_free,
              "the futex word must be a plain 32-bit integer");

// Sleeps while *word == expected (or returns at once if it differs, or spuriously).
void futex_wait(std::atomic<std::uint32_t>& word, std::uint32_t expected) {
#if defined(__linux__)
  syscall(SYS_futex, reinterpret_cast<std::uint32_t*>(&word), FUTEX_WAIT_PRIVATE, expected, nullptr, nullptr, 0);
#else
  (void)word, (void)expected;
  std::this_thread::yield();
#endif
}

void futex_wake_all(std::atomic<std::uint32_t>& word) {
#if defined(__linux__)
  syscall(SYS_futex, reinterpret_cast<std::uint32_t*>(&word), FUTEX_WAKE_PRIVATE, INT_MAX, nullptr, nullptr, 0);
#else
  (void)word;
#endif
}

// The CPUs the workers get: those of the caller's affinity set other than the caller's own, round robin (the other
// online CPUs when the caller is pinned to one).
std::vector<int> cpus_for_workers(int workers) {
  std::vector<int> cpus(static_cast<std::size_t>(workers), -1);
#if defined(__linux__)
  cpu_set_t allowed;
  CPU_ZERO(&allowed);
  if (sched_getaffinity(0, sizeof(allowed), &allowed) != 0) return cpus;
  const int caller = sched_getcpu();
  std::vector<int> others;
  for (int cpu = 0; cpu < CPU_SETSIZE; ++cpu) {
    if (CPU_ISSET(cpu, &allowed) && cpu != caller) others.push_back(cpu);
  }
  if (others.empty()) {
    // The caller pinned itself (as a real-time loop does) and its mask is all the workers would inherit: take the
    // other online CPUs instead, so that a worker never shares the caller's core.
    const long online = sysconf(_SC_NPROCESSORS_ONLN);
    for (int cpu = 0; cpu < online && cpu < CPU_SETSIZE; ++cpu) {
      if (cpu != caller) others.push_back(cpu);
    }
  }
  if (others.empty()) return cpus;
  for (int w = 0; w < workers; ++w) cpus[static_cast<std::size_t>(w)] = others[static_cast<std::size_t>(w) % others.size()];
#endif
  return cpus;
}

void pin_this_thread(int cpu) {
#if defined(__linux__)
  if (cpu < 0) return;
  cpu_set_t set;
  CPU_ZERO(&set);
  CPU_SET(cpu, &set);
  sched_setaffinity(0, sizeof(set), &set);  // best effort: an unpinned worker is slower, not wrong
#else
  (void)cpu;
#endif
}

}  // namespace

WorkerTeam::WorkerTeam(int threads, const char* field) {
  if (threads < 1) {
    throw std::invalid_argument(std::string(field) + ": expected >= 1, got " + std::to_string(threads));
  }
  worker_cpus_ = cpus_for_workers(threads - 1);
  workers_.reserve(static_cast<std::size_t>(threads - 1));
  for (int w = 0; w + 1 < threads; ++w) {
    workers_.emplace_back([this, cpu = worker_cpus_[static_cast<std::size_t>(w)]] { worker_loop(cpu); });
  }
}

WorkerTeam::~WorkerTeam() {
  stop_.store(true, std::memory_order_seq_cst);
  job_.fetch_add(1, std::memory_order_seq_cst);
  futex_wake_all(job_);
  for (std::thread& worker : workers_) worker.join();
}

void WorkerTeam::run(ChunkFunction function, void* context, int chunks) {
  if (chunks <= 0) return;
  if (workers_.empty()) {
    for (int c = 0; c < chunks; ++c) function(context, c);
    return;
  }
  // The previous job is complete (all its chunks done), so no worker reads these until it sees the new number.
  const std::uint32_t job = job_.load(std::memory_order_relaxed) + 1;
  function_.store(function, std::memory_order_relaxed);
  context_.store(context, std::memory_order_relaxed);
  chunks_.store(chunks, std::memory_order_relaxed);
  done_.store(0, std::memory_order_relaxed);
  claim_.store(static_cast<std::uint64_t>(job) << 32, std::memory_order_release);
  job_.store(job, std::memory_order_seq_cst);
  if (sleepers_.load(std::memory_order_seq_cst) > 0) futex_wake_all(job_);
  work_on(job);
  // Wait for chunks still running on workers: spin, then yield the core (a worker may have been moved onto it).
  const auto start = Clock::now();
  for (int n = 0; done_.load(std::memory_order_acquire) < chunks; ++n) {
    cpu_relax();
    if (n % 64 == 63 && Clock::now() - start > std::chrono::microseconds(kSpinMicroseconds)) {
      std::this_thread::yield();
    }
  }
}

void WorkerTeam::work_on(std::uint32_t job) {
  const ChunkFunction function = function_.load(std::memory_order_relaxed);
  void* const context = context_.load(std::memory_order_relaxed);
  const int chunks = chunks_.load(std::memory_order_relaxed);
  std::uint64_t claim = claim_.load(std::memory_order_acquire);
  // The values above belong to `job` if a claim of it succeeds: the caller replaces them only once every chunk of
  // the job is done, which the claimed chunk is not.
  while (static_cast<std::uint32_t>(claim >> 32) == job && static_cast<int>(claim & 0xFFFFFFFFu) < chunks) {
    if (claim_.compare_exchange_weak(claim, claim + 1, std::memory_order_acq_rel, std::memory_order_acquire)) {
      function(context, static_cast<int>(claim & 0xFFFFFFFFu));
      done_.fetch_add(1, std::memory_order_release);
      claim = claim_.load(std::memory_order_acquire);
    }
  }
}

void WorkerTeam::worker_loop(int cpu) {
  pin_this_thread(cpu);
  std::uint32_t seen = 0;
  while (true) {
    std::uint32_t job = job_.load(std::memory_order_acquire);
    if (job == seen) {
      const auto start = Clock::now();
      for (int n = 0; job == seen; ++n) {
        cpu_relax();
        job = job_.load(std::memory_order_acquire);
        if (job == seen && n % 64 == 63 && Clock::now() - start > std::chrono::microseconds(kSpinMicroseconds)) {
          // Announce the sleep, then check again: the caller stores the job number before it reads sleepers_
          // (both sequentially consistent), so either it sees the sleeper or this thread sees the job.
          sleepers_.fetch_add(1, std::memory_order_seq_cst);
          job = job_.load(std::memory_order_seq_cst);
          if (job == seen) futex_wait(job_, seen);
          sleepers_.fetch_sub(1, std::memory_order_seq_cst);
          job = job_.load(std::memory_order_acquire);
          break;
        }
      }
      if (job == seen) continue;
    }
    if (stop_.load(std::memory_order_acquire)) return;
    seen = job;
    work_on(job);
  }
}

}  // namespace lbmpc
