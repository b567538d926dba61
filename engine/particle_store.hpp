#pragma once
// Structure-of-arrays particle store. Every persistent per-particle array is listed once in
// for_each_field(), so a re-sort or a removal moves all of them together (architecture.md
// lesson 6): a field added to the struct but not to the list is caught by
// ParticleStore.EveryFieldIsPermuted.
#include <cstdint>
#include <string_view>
#include <type_traits>
#include <utility>
#include <vector>

namespace granaria {

struct ParticleStore {
  std::vector<uint32_t> id;  // stable identity, never changes
  std::vector<double> x, y, z;
  std::vector<double> vx, vy, vz;  // velocity at the half step (leapfrog)
  std::vector<double> wx, wy, wz;  // angular velocity at the half step
  std::vector<double> fx, fy, fz;  // force of the last step (N), gravity included
  std::vector<double> tx, ty, tz;  // torque of the last step (N m)
  std::vector<double> radius, mass, inertia;
  std::vector<int32_t> material;  // index into the scene's materials
  std::vector<int32_t> group;     // user tag (size class), carried along

  size_t size() const { return id.size(); }

  template <class F> void for_each_field(F&& f) {
    f("id", id);
    f("x", x), f("y", y), f("z", z);
    f("vx", vx), f("vy", vy), f("vz", vz);
    f("wx", wx), f("wy", wy), f("wz", wz);
    f("fx", fx), f("fy", fy), f("fz", fz);
    f("tx", tx), f("ty", ty), f("tz", tz);
    f("radius", radius), f("mass", mass), f("inertia", inertia);
    f("material", material), f("group", group);
  }
  template <class F> void for_each_field(F&& f) const {
    const_cast<ParticleStore*>(this)->for_each_field(
        [&](std::string_view name, auto& v) { f(name, std::as_const(v)); });
  }

  void resize(size_t n) {
    for_each_field([n](std::string_view, auto& v) { v.resize(n); });
  }
  // new[k] = old[perm[k]] for every field; only the slots that move are touched when they are
  // fewer than half.
  void apply_permutation(const std::vector<uint32_t>& perm);
  // The same in two parts, for a caller already inside a parallel region of nt threads: one
  // thread plans (finds the runs that move), then, after a barrier, every thread t permutes
  // its share of the fields (no barrier inside).
  void plan_permutation(const std::vector<uint32_t>& perm, int nt);
  void permute_fields(const std::vector<uint32_t>& perm, int t, int nt);
  // Instead of plan_permutation: the runs [begin, end) that move are known (each a permutation
  // of itself, together fewer than half the store).
  void plan_runs(const std::vector<std::pair<size_t, size_t>>& runs, int nt);
  // Keeps the particles with keep[k] != 0, in order.
  void compact(const std::vector<char>& keep);

 private:
  struct Scratch {
    std::vector<double> d;
    std::vector<uint32_t> u;
    std::vector<int32_t> i;
    template <class T> std::vector<T>& get() {
      if constexpr (std::is_same_v<T, double>) return d;
      else if constexpr (std::is_same_v<T, uint32_t>) return u;
      else return i;
    }
  };
  std::vector<Scratch> scratch_;  // one per thread
  std::vector<std::pair<size_t, size_t>> runs_;  // plan_permutation: [begin, end) that move
  size_t moved_ = 0;                             // slots in runs_
};

}  // namespace granaria
