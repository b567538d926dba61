#include "engine/particle_store.hpp"

#include <omp.h>

#include <utility>

namespace granaria {

// One parallel region: the fields are dealt out to the threads, each permuting whole fields
// through its own scratch buffers (a field per thread at a time, no barrier per field). When
// a few particles changed cell, the stable counting sort leaves most slots where they were
// (perm[k] = k): then only the runs of moved slots (fixed gaps under 16 slots bridged) are
// gathered into the scratch buffer and written back -- the same result, without streaming
// every field of a large store through memory each step.
void ParticleStore::apply_permutation(const std::vector<uint32_t>& perm) {
  const int nt = omp_get_max_threads();
  plan_permutation(perm, nt);
#pragma omp parallel num_threads(nt)
  permute_fields(perm, omp_get_thread_num(), omp_get_num_threads());
}

void ParticleStore::plan_permutation(const std::vector<uint32_t>& perm, int nt) {
  const size_t n = perm.size();
  runs_.clear();
  moved_ = 0;
  for (size_t k = 0; k < n;) {
    if (perm[k] == k) {
      ++k;
      continue;
    }
    size_t last = k, e = k + 1;
    for (; e < n && e - last <= 16; ++e)
      if (perm[e] != e) last = e;
    runs_.emplace_back(k, last + 1);
    moved_ += last + 1 - k;
    k = e;
  }
  if (scratch_.size() < size_t(nt)) scratch_.resize(size_t(nt));
}

void ParticleStore::plan_runs(const std::vector<std::pair<size_t, size_t>>& runs, int nt) {
  runs_ = runs;
  moved_ = 0;
  for (const auto& [b, e] : runs_) moved_ += e - b;
  if (scratch_.size() < size_t(nt)) scratch_.resize(size_t(nt));
}

void ParticleStore::permute_fields(const std::vector<uint32_t>& perm, int t, int nt) {
  const size_t n = perm.size();
  const bool partial = 2 * moved_ < n;
  Scratch& sc = scratch_[size_t(t)];
  int idx = 0;
  for_each_field([&](std::string_view, auto& v) {
    if (idx++ % nt != t) return;
    using T = typename std::decay_t<decltype(v)>::value_type;
    auto& tmp = sc.get<T>();
    if (partial) {  // every read of old values before any write
      tmp.resize(moved_);
      size_t s = 0;
      for (const auto& [b, e] : runs_)
        for (size_t k = b; k < e; ++k) tmp[s++] = v[perm[k]];
      s = 0;
      for (const auto& [b, e] : runs_)
        for (size_t k = b; k < e; ++k) v[k] = tmp[s++];
    } else {
      tmp.resize(n);
      for (size_t k = 0; k < n; ++k) tmp[k] = v[perm[k]];
      v.swap(tmp);
    }
  });
}

void ParticleStore::compact(const std::vector<char>& keep) {
  for_each_field([&](std::string_view, auto& v) {
    size_t w = 0;
    for (size_t k = 0; k < v.size(); ++k)
      if (keep[k]) v[w++] = v[k];
    v.resize(w);
  });
}

}  // namespace granaria
