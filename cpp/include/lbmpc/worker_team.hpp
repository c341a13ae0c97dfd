#pragma once
// A fixed team of pinned threads that share chunked jobs with the calling thread, for the control loop: the threads
// are created once; a job takes no lock and allocates nothing.
//
// A job is `function(context, chunk)` for chunk = 0 .. chunks-1. The caller publishes it and then works on it too;
// every thread claims the next unclaimed chunk (a compare-and-swap on one word holding the job's number and the
// next chunk) until none is left, and the caller returns once all chunks are done. So a worker that is slow to wake
// up or is preempted (a busy core) delays the job by at most the chunk it holds. Waiting workers spin for
// kSpinMicroseconds, then sleep on a futex (an idle controller does not burn a core); the caller wakes them only if
// one sleeps.
#include <atomic>
#include <cstdint>
#include <thread>
#include <vector>

namespace lbmpc {

class WorkerTeam {
 public:
  using ChunkFunction = void (*)(void* context, int chunk);
  /// How long a waiting thread spins before it sleeps (a worker) or yields its core (the caller) [us].
  static constexpr int kSpinMicroseconds = 200;

  /// threads >= 1 (the caller counts as one) starts threads - 1 workers. Each is pinned to one CPU of the process's
  /// affinity set other than the one the constructing thread runs on (in order, round robin; unpinned if the set
  /// has no other CPU). Throws std::invalid_argument naming `field` for threads < 1.
  explicit WorkerTeam(int threads, const char* field = "threads");
  /// Stops and joins the workers.
  ~WorkerTeam();
  WorkerTeam(const WorkerTeam&) = delete;
  WorkerTeam& operator=(const WorkerTeam&) = delete;

  int threads() const { return static_cast<int>(workers_.size()) + 1; }
  /// CPUs the workers are pinned to (-1: not pinned), one per worker.
  const std::vector<int>& worker_cpus() const { return worker_cpus_; }

  /// Runs function(context, c) for c = 0 .. chunks-1, each exactly once, on the caller and the workers; returns when
  /// all are done (their writes visible to the caller). One caller at a time; function must not throw.
  void run(ChunkFunction function, void* context, int chunks);

 private:
  void worker_loop(int cpu);
  /// Claims and runs chunks of job `job` until none is left.
  void work_on(std::uint32_t job);

  // Written by the caller per job, read by the workers after they saw the job's number.
  alignas(64) std::atomic<ChunkFunction> function_{nullptr};
  std::atomic<void*> context_{nullptr};
  std::atomic<int> chunks_{0};
  alignas(64) std::atomic<std::uint64_t> claim_{0};  ///< (job << 32) | next unclaimed chunk
  alignas(64) std::atomic<int> done_{0};             ///< chunks of the current job completed
  alignas(64) std::atomic<std::uint32_t> job_{0};    ///< number of the latest job (the workers' futex word)
  std::atomic<int> sleepers_{0};
  std::atomic<bool> stop_{false};
  std::vector<std::thread> workers_;
  std::vector<int> worker_cpus_;
};

}  // namespace lbmpc
