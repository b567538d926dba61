#pragma once
// Chunks of a parallel loop, handed out so that a thread slowed by anything (a busier or
// slower core, an interrupt) does not hold the others up, while each chunk's data mostly stay
// with one core from step to step. Thread t owns share t: an even thread takes its chunks
// from the front, an odd one from the back, so threads 2k and 2k + 1 work towards each other
// and meet where their speeds put them. A thread done with its share first steals from the
// share it was heading into (even: the next one's front; odd: the previous one's back), the
// chunks next to its own, then from any share. Two loops over the same kind of work meet at
// about the same place, so a core mostly writes (in one loop) what it read (in the other).
// Every chunk is taken exactly once. Use only for chunks that are independent and whose
// results are merged by exact reductions: which thread ran a chunk then changes no bit.
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <memory>

namespace granaria {

class ChunkQueue {
 public:
  // Thread t's share: chunks [first(t), first(t + 1)) of first(0) = 0 .. first(nt) (the
  // total, < 2^32). Call before the parallel region or Team::run that takes them (its start
  // publishes the reset).
  template <class First> void reset(int nt, First first) {
    if (nt != nt_) shares_ = std::make_unique<Share[]>(size_t(nt)), nt_ = nt;
    for (int t = 0; t < nt; ++t)
      shares_[size_t(t)].fb.store(pack(uint32_t(first(t)), uint32_t(first(t + 1))),
                                  std::memory_order_relaxed);
  }
  // The next chunk for thread t, or -1 when none is left. Threads beyond the shares only steal.
  long next(int t) {
    const bool even = t % 2 == 0;
    if (t < nt_)
      if (const long c = pop(shares_[size_t(t)], even); c >= 0) return c;
    const int toward = even ? t + 1 : t - 1;
    if (toward >= 0 && toward < nt_)
      if (const long c = pop(shares_[size_t(toward)], even); c >= 0) return c;
    for (int u = 0; u < nt_; ++u)
      if (const long c = pop(shares_[size_t(u)], true); c >= 0) return c;
    return -1;
  }

 private:
  static uint64_t pack(uint32_t front, uint32_t back) { return uint64_t(back) << 32 | front; }
  struct alignas(64) Share {  // one cache line each: the owner's claims do not bounce
    std::atomic<uint64_t> fb{0};  // [front, back) of the chunks left
  };
  static long pop(Share& s, bool front) {
    uint64_t v = s.fb.load(std::memory_order_relaxed);
    for (;;) {
      const uint32_t f = uint32_t(v), b = uint32_t(v >> 32);
      if (f >= b) return -1;
      const uint64_t nv = front ? pack(f + 1, b) : pack(f, b - 1);
      if (s.fb.compare_exchange_weak(v, nv, std::memory_order_relaxed)) return front ? long(f) : long(b) - 1;
    }
  }
  std::unique_ptr<Share[]> shares_;
  int nt_ = 0;
};

}  // namespace granaria
