// The work queue of the pair loop, gather and integration (engine/chunk_queue.hpp): every
// chunk is taken exactly once whatever the threads and their speeds, each thread starts on
// its own share from the end facing its partner, and a thread done early takes the chunks
// next to its own.
#include <gtest/gtest.h>
#include <omp.h>

#include <chrono>
#include <thread>
#include <vector>

#include "engine/chunk_queue.hpp"

using granaria::ChunkQueue;

namespace {

// Shares of sizes 7, 0, 16, 12, 8: one empty, uneven.
long share_first(int t) {
  long f = 0;
  for (int u = 0; u < t; ++u) f += (u * 13 + 7) % 17 == 3 ? 0 : (u * 13 + 7) % 17;
  return f;
}

// How often each of the total chunks was handed out to a team of threads taking until the
// queue is empty; the thread slow sleeps after each of its chunks.
std::vector<int> take_all(ChunkQueue& q, long total, int team, int slow = -1) {
  std::vector<int> taken(size_t(total), 0);
#pragma omp parallel num_threads(team)
  {
    const int t = omp_get_thread_num();
    for (long c = q.next(t); c >= 0; c = q.next(t)) {
#pragma omp atomic
      ++taken[size_t(c)];
      if (t == slow) std::this_thread::sleep_for(std::chrono::microseconds(200));
    }
  }
  return taken;
}

}  // namespace

TEST(ChunkQueue, EveryChunkTakenExactlyOnceWhateverTheThreads) {
  for (int shares : {1, 2, 3, 4, 5}) {
    for (int team : {1, 2, 3, 4}) {
      for (int slow : {-1, 0, 1}) {  // a thread that sleeps after each chunk
        ChunkQueue q;
        q.reset(shares, share_first);
        const long total = share_first(shares);
        const std::vector<int> taken = take_all(q, total, team, slow);
        for (long c = 0; c < total; ++c)
          ASSERT_EQ(taken[size_t(c)], 1) << "chunk " << c << ", " << shares << " shares, team "
                                         << team << ", slow thread " << slow;
      }
    }
  }
}

// All threads on one share's two ends at once: the claims race on one word.
TEST(ChunkQueue, ContendedShareHandsOutEachChunkOnce) {
  constexpr long n = 200000;
  for (int team : {2, 4}) {
    ChunkQueue q;
    q.reset(1, [](int t) { return t == 0 ? 0L : n; });
    const std::vector<int> taken = take_all(q, n, team);
    long wrong = 0;
    for (long c = 0; c < n; ++c) wrong += taken[size_t(c)] != 1;
    EXPECT_EQ(wrong, 0) << "team " << team;
  }
}

TEST(ChunkQueue, ThreadsStartFromTheFacingEndsAndStealNextToTheirOwn) {
  ChunkQueue q;
  const long first[] = {0, 4, 10};  // share 0: chunks 0-3, share 1: 4-9
  q.reset(2, [&](int t) { return first[t]; });
  EXPECT_EQ(q.next(0), 0);
  EXPECT_EQ(q.next(1), 9);  // the odd thread from its share's back
  EXPECT_EQ(q.next(1), 8);
  for (long c : {1, 2, 3}) EXPECT_EQ(q.next(0), c);
  // Thread 0 is done with its share: it continues into share 1 from its front, next to chunk 3.
  EXPECT_EQ(q.next(0), 4);
  EXPECT_EQ(q.next(0), 5);
  for (long c : {7, 6}) EXPECT_EQ(q.next(1), c);
  EXPECT_EQ(q.next(0), -1);
  EXPECT_EQ(q.next(1), -1);

  // The odd thread, done first, continues into share 0 from its back.
  q.reset(2, [&](int t) { return first[t]; });
  for (long c = 9; c >= 4; --c) EXPECT_EQ(q.next(1), c);
  EXPECT_EQ(q.next(1), 3);
  EXPECT_EQ(q.next(0), 0);
  EXPECT_EQ(q.next(1), 2);
  EXPECT_EQ(q.next(0), 1);
  EXPECT_EQ(q.next(0), -1);
}
