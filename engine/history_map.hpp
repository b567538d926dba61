#pragma once
// Old->new carrier of per-contact history across steps and re-sorts (architecture.md lesson
// 5). Contacts are keyed by particle ids (a < b for pairs; (id, wall index) for walls), never
// by store positions, so a re-sort cannot misattribute history. build() indexes last step's
// keys by a; find() scans the few partners of a.
#include <algorithm>
#include <cstdint>
#include <vector>

namespace granaria {

class HistoryMap {
 public:
  // Keys (a[k], b[k]) of last step's contacts, ids < n_ids.
  void build(const std::vector<uint32_t>& a, const std::vector<uint32_t>& b, size_t n_ids) {
    start_.assign(n_ids + 1, 0);
    for (uint32_t x : a) ++start_[x + 1];
    for (size_t i = 0; i < n_ids; ++i) start_[i + 1] += start_[i];
    partner_.resize(a.size());
    index_.resize(a.size());
    cursor_.assign(start_.begin(), start_.end() - 1);
    for (size_t k = 0; k < a.size(); ++k) {
      const uint32_t s = cursor_[a[k]]++;
      partner_[s] = b[k];
      index_[s] = static_cast<uint32_t>(k);
    }
  }
  // The same, the ids bounded by the keys themselves.
  void build(const std::vector<uint32_t>& a, const std::vector<uint32_t>& b) {
    uint32_t n_ids = 0;
    for (uint32_t x : a) n_ids = std::max(n_ids, x + 1);
    build(a, b, n_ids);
  }
  // Index of (a, b) in last step's list, or -1 for a new contact.
  int64_t find(uint32_t a, uint32_t b) const {
    if (a + 1 >= start_.size()) return -1;
    for (uint32_t s = start_[a]; s < start_[a + 1]; ++s)
      if (partner_[s] == b) return index_[s];
    return -1;
  }

 private:
  std::vector<uint32_t> start_, partner_, index_, cursor_;
};

}  // namespace granaria
