#pragma once
// The step's parallel regions: OpenMP threads with a barrier of our own.
// libgomp's barrier ends with a futex_wake system call whether or not a thread sleeps, even in
// a team of one. On this VM kind (a paravirtualised guest, where a system call is slow) an
// OpenMP barrier costs 1.3 us at 1 thread and 1.65 at 2; SpinBarrier costs 0.007 and 0.33.
// A fork and join cost 1.45 us at 1 thread and 3.4 at 2, so a team of one runs on the caller.
#include <omp.h>

#include <atomic>
#include <exception>
#include <type_traits>

namespace granaria {

// Rounds a thread of a team of `team` spins before it blocks: 2^14 (0.3-1 ms), or 2^6 when
// the team outnumbers the CPUs, where a spinning thread holds a core the thread it waits for
// needs (as libgomp throttles its spin count). hard.toml, 2,000 steps, 3 threads on 2 CPUs:
// 3.3 s with 2^14, against 1.35 s at 1 thread.
inline unsigned spin_rounds(int team) {
  static const int procs = omp_get_num_procs();
  return team > procs ? (1u << 6) : (1u << 14);
}

// Waits until a holds another value than old, and returns it: spins for `spins` rounds, then
// blocks (std::atomic::wait), so that a waiting thread does not keep the core from the one it
// waits for (an oversubscribed machine, or that thread's long serial work: output,
// checkpoints). Whoever changes a then calls a.notify_all(): a load while no thread blocks.
inline unsigned wait_change(const std::atomic<unsigned>& a, unsigned old, unsigned spins) {
  unsigned v;
  for (unsigned k = 0; (v = a.load(std::memory_order_acquire)) == old; ++k) {
    if (k < spins) {
#if defined(__x86_64__) || defined(__i386__)
      __builtin_ia32_pause();
#endif
    } else {
      a.wait(old, std::memory_order_acquire);
    }
  }
  return v;
}

// Counting barrier with a generation number, waited for with wait_change. The last arriver's
// release of the generation publishes every thread's writes before the barrier (the
// arrivals' acq_rel read-modify-writes chain them to it).
class SpinBarrier {
 public:
  void wait(int n) {
    if (n <= 1) return;
    const unsigned g = gen_.load(std::memory_order_acquire);
    if (count_.fetch_add(1, std::memory_order_acq_rel) == n - 1) {
      count_.store(0, std::memory_order_relaxed);  // before the release: the next round sees it
      // seq_cst: notify_all's check for blocked threads must not pass the store.
      gen_.store(g + 1, std::memory_order_seq_cst);
      gen_.notify_all();
      return;
    }
    wait_change(gen_, g, spin_rounds(n));
  }

 private:
  alignas(64) std::atomic<int> count_{0};
  alignas(64) std::atomic<unsigned> gen_{0};
};

// The step's parallel work: Team::run(body) calls body(t, nt) on every thread of a team.
// Inside hold(threads, loop) the team is held for the whole loop: its other threads wait for
// each body (wait_change), so that a run() is a hand-over and a barrier (~0.4 us at 2
// threads) instead of an OpenMP region's fork and join (3.4 us). Outside hold, run() opens a
// region of omp_get_max_threads() threads; a team of one runs on the caller, in no region.
// Bodies must not throw, nor call run().
class Team {
 public:
  // Threads of the team run() uses now.
  int size() const { return held_ > 0 ? held_ : omp_get_max_threads(); }

  template <class F>
  void run(F&& body) {
    if (held_ <= 0) {
      const int threads = omp_get_max_threads();
      if (threads <= 1) return body(0, 1);
#pragma omp parallel num_threads(threads)
      body(omp_get_thread_num(), omp_get_num_threads());
      return;
    }
    if (held_ == 1) return body(0, 1);
    using B = std::remove_reference_t<F>;
    ctx_ = const_cast<void*>(static_cast<const void*>(&body));
    // noexcept: a body that throws (bad_alloc) terminates, where it would leave the other
    // threads waiting for ever.
    fn_ = [](void* c, int t, int nt) noexcept { (*static_cast<B*>(c))(t, nt); };
    gen_.fetch_add(1, std::memory_order_seq_cst);
    gen_.notify_all();
    fn_(ctx_, 0, held_);
    done_.wait(held_);
  }

  // loop() on the calling thread with up to `threads` OpenMP threads held for its run()s.
  // An exception from loop() is rethrown once the threads are released.
  template <class L>
  void hold(int threads, L&& loop) {
    if (threads <= 1 || held_ > 0 || omp_in_parallel()) return loop();
    std::exception_ptr err;
    quit_.store(false, std::memory_order_relaxed);
    const unsigned g0 = gen_.load(std::memory_order_relaxed);
#pragma omp parallel num_threads(threads)
    {
      const int t = omp_get_thread_num(), nt = omp_get_num_threads();
      if (t == 0) {
        held_ = nt;
        try {
          loop();
        } catch (...) {
          err = std::current_exception();
        }
        held_ = 0;
        quit_.store(true, std::memory_order_relaxed);
        gen_.fetch_add(1, std::memory_order_seq_cst);  // publishes quit_
        gen_.notify_all();
      } else {
        for (unsigned seen = g0;;) {
          seen = wait_change(gen_, seen, spin_rounds(nt));
          if (quit_.load(std::memory_order_relaxed)) break;
          fn_(ctx_, t, nt);
          done_.wait(nt);
        }
      }
    }
    if (err) std::rethrow_exception(err);
  }

 private:
  int held_ = 0;  // threads held by hold(), 0 outside it; read and written by thread 0 only
  void* ctx_ = nullptr;
  void (*fn_)(void*, int, int) = nullptr;
  alignas(64) std::atomic<unsigned> gen_{0};  // one more per job, and at the release
  std::atomic<bool> quit_{false};
  SpinBarrier done_;
};

}  // namespace granaria
