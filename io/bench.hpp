#pragma once
// `granaria bench`: throughput and phase breakdown of named scenes at several thread counts.
#include <cstdint>
#include <string>
#include <vector>

namespace granaria::io {

struct BenchOptions {
  std::vector<std::string> scenes{"quick"};
  std::vector<int> threads{1, 2};
  uint64_t steps = 2000;
  int repeat = 3;
  std::string json;         // write results here if not empty
  std::string configs_dir;  // where the scenes' configs are; default: ./configs, else the source tree's
  std::vector<std::string> sets;  // KEY=VALUE overrides applied to every scene (after its own)
  // Each round also runs one thread pinned to each of the first max(threads) CPUs this process
  // may use: on a VM whose virtual CPUs run at unequal and changing speeds, a team's rate is
  // then compared with the sum of its CPUs' (capacity_efficiency), not with one CPU's.
  bool cpu_capacity = false;
};

// Scene name -> config file and overrides (hard-noslip = hard.toml with the no-slip law).
// Returns 0, or 2 for an unknown scene / bad option.
int run_bench(const BenchOptions& opt);

// The engine's promise: a scene's final state is the same bits for every thread count and
// repeat. digests[k][r]: the state digest of the runs named runs[k] ("threads 2") in round r.
// Returns "" when all agree, else the first that differs from runs[0]'s round 1, both named.
std::string bench_digest_disagreement(const std::vector<std::string>& runs,
                                      const std::vector<std::vector<std::string>>& digests);

}  // namespace granaria::io
