// The step's parallel work (engine/team.hpp): the spinning barrier orders every thread's
// writes before the next phase, a held team runs each body once on every thread and returns
// only when all are done, and an exception from the held loop releases the threads.
#include <gtest/gtest.h>
#include <omp.h>

#include <atomic>
#include <chrono>
#include <stdexcept>
#include <thread>
#include <vector>

#include "engine/team.hpp"

using granaria::SpinBarrier;
using granaria::Team;

namespace {

// Rounds in which each thread writes its slot, waits, checks every slot, waits again; thread
// 0 first sleeps pause_ms, long enough for the others to block rather than spin. Returns the
// number of slots seen with another round's value (0 when the barrier orders them).
long barrier_mismatches(int threads, int rounds, int pause_ms = 0) {
  SpinBarrier bar;
  std::vector<long> slot(size_t(threads) * 16, -1);  // a cache line apart
  std::atomic<long> bad{0};
#pragma omp parallel num_threads(threads)
  {
    const int t = omp_get_thread_num(), nt = omp_get_num_threads();
    for (int r = 0; r < rounds; ++r) {
      if (t == 0 && pause_ms > 0) std::this_thread::sleep_for(std::chrono::milliseconds(pause_ms));
      std::atomic_ref<long>(slot[size_t(t) * 16]).store(r, std::memory_order_relaxed);
      bar.wait(nt);
      for (int u = 0; u < nt; ++u)
        bad += std::atomic_ref<long>(slot[size_t(u) * 16]).load(std::memory_order_relaxed) != r;
      bar.wait(nt);
    }
  }
  return bad.load();
}

}  // namespace

TEST(SpinBarrier, OrdersEveryThreadsWritesBeforeTheNextPhase) {
  EXPECT_EQ(barrier_mismatches(2, 100000), 0);
  // More threads than this machine's cores: the waiting threads yield their cores.
  EXPECT_EQ(barrier_mismatches(5, 300), 0);
}

TEST(Team, HeldThreadsRunEachBodyOnceAndTheCallerWaitsForAll) {
  Team team;
  constexpr int kJobs = 20000;
  std::vector<int> ran(4 * 16, 0);  // per thread, a cache line apart
  std::vector<long> out(4 * 16, -1);
  long wrong = 0;  // a thread's output of a job not there when run() returned
  int held = 0;
  bool in_parallel = false;
  team.hold(2, [&] {
    held = team.size();
    in_parallel = omp_in_parallel() != 0;
    for (int k = 0; k < kJobs; ++k) {
      team.run([&](int t, int nt) {
        ++ran[size_t(t) * 16];
        if (nt != held) ran[size_t(t) * 16] = -1000000;
        out[size_t(t) * 16] = k;
      });
      for (int u = 0; u < held; ++u) wrong += out[size_t(u) * 16] != k;
    }
  });
  ASSERT_TRUE(held == 1 || held == 2) << held;
  EXPECT_EQ(in_parallel, held > 1);
  for (int u = 0; u < held; ++u) EXPECT_EQ(ran[size_t(u) * 16], kJobs) << "thread " << u;
  EXPECT_EQ(wrong, 0);
  EXPECT_EQ(team.size(), omp_get_max_threads());  // released
}

TEST(Team, ExceptionInTheHeldLoopReleasesTheThreads) {
  Team team;
  int runs = 0;
  EXPECT_THROW(team.hold(2,
                         [&] {
                           for (int k = 0; k < 100; ++k)
                             team.run([&](int t, int) {
                               if (t == 0) ++runs;
                             });
                           throw std::runtime_error("step failed");
                         }),
               std::runtime_error);
  EXPECT_EQ(runs, 100);
  // The threads were released: a second hold gets them again.
  int second = 0;
  team.hold(2, [&] {
    team.run([&](int t, int nt) {
      if (t == 0) second = nt;
    });
  });
  EXPECT_TRUE(second == 1 || second == 2) << second;
}

TEST(Team, ATeamOfOneRunsOnTheCallerOutsideAnyRegion) {
  Team team;
  const int saved = omp_get_max_threads();
  omp_set_num_threads(1);
  int calls = 0;
  bool in_parallel = true;
  team.run([&](int t, int nt) { calls += t == 0 && nt == 1, in_parallel = omp_in_parallel() != 0; });
  team.hold(1, [&] { team.run([&](int t, int nt) { calls += t == 0 && nt == 1; }); });
  omp_set_num_threads(saved);
  EXPECT_EQ(calls, 2);
  EXPECT_FALSE(in_parallel);
}

// Waits long enough that the waiting threads block (std::atomic::wait) rather than spin: every
// job and every barrier round still completes, in order.
TEST(Team, ThreadsThatBlockedAreWokenForTheNextJob) {
  Team team;
  constexpr int kJobs = 20;
  std::vector<int> ran(2 * 16, 0);
  int held = 0;
  team.hold(2, [&] {
    held = team.size();
    for (int k = 0; k < kJobs; ++k) {
      std::this_thread::sleep_for(std::chrono::milliseconds(3));  // the others block meanwhile
      team.run([&](int t, int) { ++ran[size_t(t) * 16]; });
    }
  });
  for (int u = 0; u < held; ++u) EXPECT_EQ(ran[size_t(u) * 16], kJobs) << "thread " << u;

  EXPECT_EQ(barrier_mismatches(2, 10, 3), 0);
}
