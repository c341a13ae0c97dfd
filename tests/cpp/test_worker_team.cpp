// WorkerTeam: every chunk of every job runs exactly once, also with a busy core, after the workers fell asleep, and
// with more threads than cores; bad thread counts are rejected; destruction joins.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <thread>
#include <vector>

#include "lbmpc/worker_team.hpp"

namespace {

using lbmpc::WorkerTeam;

struct Counting {
  std::vector<std::atomic<int>> runs;
  explicit Counting(int chunks) : runs(static_cast<std::size_t>(chunks)) {}
};

void count_chunk(void* context, int chunk) {
  static_cast<Counting*>(context)->runs[static_cast<std::size_t>(chunk)].fetch_add(1, std::memory_order_relaxed);
}

// Runs `jobs` jobs of `chunks` chunks and checks that each chunk ran once per job.
void expect_each_chunk_once(WorkerTeam& team, int jobs, int chunks) {
  Counting counting(chunks);
  for (int job = 0; job < jobs; ++job) team.run(&count_chunk, &counting, chunks);
  for (int c = 0; c < chunks; ++c) ASSERT_EQ(counting.runs[static_cast<std::size_t>(c)].load(), jobs) << "chunk " << c;
}

TEST(WorkerTeam, RunsEveryChunkOnce) {
  for (const int threads : {1, 2, 3}) {
    WorkerTeam team(threads);
    EXPECT_EQ(team.threads(), threads);
    EXPECT_EQ(team.worker_cpus().size(), static_cast<std::size_t>(threads - 1));
    expect_each_chunk_once(team, 2000, 7);
    expect_each_chunk_once(team, 100, 1);
    team.run(&count_chunk, nullptr, 0);  // nothing to do
  }
}

TEST(WorkerTeam, WorkersThatSleptStillTakePartAndEveryChunkRunsOnce) {
  WorkerTeam team(2);
  std::atomic<bool> worker_ran{false};
  const std::thread::id caller = std::this_thread::get_id();
  struct Context {
    std::thread::id caller;
    std::atomic<bool>* worker_ran;
  } context{caller, &worker_ran};
  const auto note = [](void* c, int) {
    auto* ctx = static_cast<Context*>(c);
    if (std::this_thread::get_id() != ctx->caller) ctx->worker_ran->store(true);
    std::this_thread::sleep_for(std::chrono::microseconds(50));
  };
  for (int round = 0; round < 20 && !worker_ran.load(); ++round) {
    std::this_thread::sleep_for(std::chrono::microseconds(4 * WorkerTeam::kSpinMicroseconds));  // workers asleep
    team.run(note, &context, 64);
  }
  EXPECT_TRUE(worker_ran.load()) << "the worker never took a chunk";
  std::this_thread::sleep_for(std::chrono::microseconds(4 * WorkerTeam::kSpinMicroseconds));
  expect_each_chunk_once(team, 50, 9);
}

TEST(WorkerTeam, CorrectWhenTheOtherCoresAreBusy) {
  std::atomic<bool> stop{false};
  std::vector<std::thread> busy;
  for (unsigned k = 0; k < std::max(2u, std::thread::hardware_concurrency()); ++k) {
    busy.emplace_back([&] {
      volatile unsigned long x = 0;
      while (!stop.load(std::memory_order_relaxed)) x = x + 1;
    });
  }
  {
    WorkerTeam team(2);
    expect_each_chunk_once(team, 300, 16);
  }
  WorkerTeam oversubscribed(5);  // more threads than cores, next to the busy ones
  expect_each_chunk_once(oversubscribed, 100, 16);
  stop.store(true);
  for (std::thread& t : busy) t.join();
}

TEST(WorkerTeam, CreatedAndDestroyedManyTimes) {
  for (int k = 0; k < 50; ++k) {
    WorkerTeam team(2);
    if (k % 2 == 0) expect_each_chunk_once(team, 3, 4);
  }
}

TEST(WorkerTeam, RejectsThreadCountsBelowOneNamingTheField) {
  try {
    WorkerTeam team(0, "MpcSettings.lstm_threads");
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("MpcSettings.lstm_threads"), std::string::npos) << e.what();
  }
}

}  // namespace
