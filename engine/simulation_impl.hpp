#pragma once
// The templated step loop SimulationT<Dim, Law> (architecture.md "Data flow of one step"):
//   1. sort the store by cell (stable counting sort, one permutation for every field; when
//      few particles changed cell, only they and those between their old and new places move,
//      to the same order)
//   2. pair slots: the neighbour list (pairs within reach + skin over the half stencil of
//      cells), each pair once, holding the pair's history; rebuilt when a particle has moved
//      0.45 skin, the history carried to the new slots by id key; with them, each particle's
//      wall slots (the walls within range + skin, from its cell's wall list)
//   3+4. per pair or wall slot in range: the law, its history advanced in place (pairs; a
//      copy first only when the overlap bound cannot rule out a failing step) or from last
//      step's into this step's (walls)
//   5+6. per particle: gather its contacts (pairs by ascending partner id, then walls in wall
//      order), integrate paper eq. 1-4, and scan the new position for the next step's sort
//      (cell, domain test, displacement since the list build)
// Every bit is independent of the thread count and of when the list was built: a pair's law
// sees only its own history and geometry, and each particle sums its forces in an order fixed
// by ids. No floating-point atomics.
#include <omp.h>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include <algorithm>
#include <atomic>
#include <bit>
#include <cassert>
#include <chrono>
#include <cmath>
#include <limits>
#include <new>
#include <sstream>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

#include "engine/errors.hpp"
#include "engine/chunk_queue.hpp"
#include "engine/history_map.hpp"
#include "engine/integrate.hpp"
#include "engine/range_test.hpp"
#include "engine/simulation.hpp"
#include "engine/team.hpp"
#include "physics/contact_law.hpp"
#include "physics/registry.hpp"

namespace granaria {

// Pair friction and surface energy: same material -> its own values; different materials ->
// the mean friction and the geometric mean of the surface energies (documented in docs/config.md).
physics::MaterialPair pair_properties(const physics::Material& a, const physics::Material& b,
                                      bool same);
// Particle-wall: the wall material's friction; surface energy from the wall spec (< 0: the
// particle's own).
physics::MaterialPair wall_properties(const physics::Material& particle,
                                      const physics::Material& wall, const WallSpec& w);

template <int Dim, class Law>
class SimulationT final : public Simulation {
  static_assert(Dim == 2 || Dim == 3);
  using History = typename Law::History;
  using Params = typename Law::Params;
  using Clock = std::chrono::steady_clock;

 public:
  explicit SimulationT(const SceneSpec& spec) : spec_(spec) {
    dt_ = spec.dt;
    const size_t nm = spec.materials.size(), nw = spec.walls.size();
    pp_params_.resize(nm * nm);
    pw_params_.resize(nm * std::max<size_t>(nw, 1));
    for (size_t a = 0; a < nm; ++a) {
      for (size_t b = 0; b < nm; ++b)
        pp_params_[a * nm + b] =
            Params::from(pair_properties(spec.materials[a], spec.materials[b], a == b));
      for (size_t w = 0; w < nw; ++w)
        pw_params_[a * nw + w] = Params::from(
            wall_properties(spec.materials[a], spec.materials[spec.walls[w].material], spec.walls[w]));
    }
    wall_on_.resize(nw);
    for (size_t w = 0; w < nw; ++w) wall_on_[w] = spec.walls[w].enabled;
    load_particles();
    setup_grid();
  }

  // ---- Simulation interface -------------------------------------------------------------
  // The steps in stretches of one team size (run.min_particles_per_thread), each stretch with
  // its threads held (Team::hold): the step's parallel work is then handed to them, not forked.
  void run(uint64_t n, const std::function<bool(const Simulation&)>& hook) override {
    const int threads = omp_get_max_threads();
    struct Restore {
      int t;
      ~Restore() { omp_set_num_threads(t); }
    } restore{threads};
    const size_t per = spec_.min_particles_per_thread;
    auto wanted = [&] {
      return per == 0 ? threads : int(std::clamp<size_t>(st_.size() / per, 1, size_t(threads)));
    };
    uint64_t s = 0;
    bool stop = false;
    while (s < n && !stop) {
      const int want = wanted();
      omp_set_num_threads(want);
      pool_.hold(want, [&] {
        for (; s < n && !stop && wanted() == want; ++s) {
          step_once();
          times_.fewer_thread_steps += want < threads;
          if (hook) {
            const auto t0 = Clock::now();
            stop = !hook(*this);
            times_.hooks += secs(t0);
          }
        }
      });
    }
  }
  const SceneSpec& scene() const override { return spec_; }
  const ParticleStore& particles() const override { return st_; }
  ParticleStore& particles_mut() override {
    cells_valid_ = false;
    planar_clean_ = false;  // the caller may set any field
    pos_lo_valid_ = false;
    nb_valid_ = false;    // the caller may move, add or reorder particles
    energy_window_.clear();  // the caller may change the energy
    bound_valid_ = false;    // and any position, velocity or radius
    return st_;
  }
  uint64_t step() const override { return step_; }
  double time() const override { return time_; }
  double dt() const override { return dt_; }
  size_t pair_contact_count() const override { return active_pairs_; }
  size_t wall_contact_count() const override { return active_walls_; }
  std::string law_name() const override { return physics::law_name<Law>(); }
  std::string cell_order() const override { return {char('x' + ax_[0]), char('x' + ax_[1]), char('x' + ax_[2])}; }
  void set_wall_enabled(size_t w, bool on) override {
    if (wall_on_.at(w) != on) energy_window_.clear();  // its contacts' energy goes or comes
    if (on && !wall_on_.at(w)) bound_valid_ = false;  // its overlaps appear (one going raises none)
    wall_on_.at(w) = on;
  }
  bool wall_enabled(size_t w) const override { return wall_on_.at(w); }
  void set_clock(uint64_t step, double time) override { step_ = step, time_ = time; }
  const PhaseTimes& phase_times() const override { return times_; }
  bool last_step_history_kept() const override { return !history_advanced_; }

  void remove_particles(const std::vector<char>& keep) override {
    if (nb_valid_) {  // the list keeps its rows; a removed particle's row is dead
      size_t w = 0;
      for (size_t k = 0; k < keep.size(); ++k) {
        if (!keep[k]) kill_row(row_of_[k]);
        else row_of_[w++] = row_of_[k];
      }
      row_of_.resize(w);
      cur_valid_ = false;
    } else {  // rows are stale: drop the removed ids' pairs from the slots and the stash
      std::vector<char> gone;
      for (size_t k = 0; k < keep.size(); ++k)
        if (!keep[k]) {
          if (st_.id[k] >= gone.size()) gone.resize(st_.id[k] + 1, 0);
          gone[st_.id[k]] = 1;
        }
      auto is_gone = [&gone](uint32_t id) { return id < gone.size() && gone[id]; };
      for (size_t s = 0; s < sl_.live.size(); ++s)
        if (is_gone(sl_.a[s]) || is_gone(sl_.b[s])) sl_.live[s] = 0;
      for (size_t s = 0; s < sl_.w_live.size(); ++s)
        if (is_gone(sl_.w_id[s])) sl_.w_live[s] = 0;
      for (Stash* st : {&stash_, &wall_stash_}) {
        size_t w = 0;
        for (size_t k = 0; k < st->a.size(); ++k)
          if (!is_gone(st->a[k]) && (st == &wall_stash_ || !is_gone(st->b[k])))
            st->a[w] = st->a[k], st->b[w] = st->b[k], st->hist[w] = st->hist[k], ++w;
        st->a.resize(w), st->b.resize(w), st->hist.resize(w);
      }
    }
    st_.compact(keep);
    if (st_.size() == 0) nb_valid_ = false;  // no row left to stand in for a dead one
    cells_valid_ = false;
  }

  double position_lower_bound(int axis) const override {
    if (axis < 0 || axis > 2) throw std::out_of_range("position_lower_bound: axis " + std::to_string(axis));
    // Quasi-2D: z is not integrated, so its bound is the minimum now.
    if (pos_lo_valid_ && axis < Dim && st_.size() > 0) return pos_lo_[axis];
    const std::vector<double>& c = axis == 0 ? st_.x : axis == 1 ? st_.y : st_.z;
    double m = std::numeric_limits<double>::infinity();
    for (double v : c) m = std::min(m, v);
    return m;
  }

  double kinetic_energy() const override {
    double e = 0;
    for (size_t p = 0; p < st_.size(); ++p) e += kinetic_energy(p);
    return e;
  }
  double kinetic_energy(size_t p) const {  // translation + rotation
    const double v2 = st_.vx[p] * st_.vx[p] + st_.vy[p] * st_.vy[p] + st_.vz[p] * st_.vz[p];
    const double w2 = st_.wx[p] * st_.wx[p] + st_.wy[p] * st_.wy[p] + st_.wz[p] * st_.wz[p];
    return 0.5 * st_.mass[p] * v2 + 0.5 * st_.inertia[p] * w2;
  }

  // In ascending keys, (a, b) for pairs and (particle id, wall) for walls: the same file
  // whatever the thread count or the neighbour list's history.
  ContactState export_contacts(bool walls) const override {
    ContactState s;
    History h0{};
    h0.visit([&](const char* name, auto& v, const char* unit) {
      s.columns.push_back({name, unit, {}, static_cast<double>(v)});
    });
    auto put = [&s](const History& hc) {
      History h = hc;
      size_t col = 0;
      h.visit([&](const char*, auto& v, const char*) {
        s.columns[col++].values.push_back(static_cast<double>(v));
      });
    };
    const Stash& st = walls ? wall_stash_ : stash_;
    if (st.valid) {
      s.a = st.a, s.b = st.b;
      for (const History& h : st.hist) put(h);
      return s;
    }
    const std::vector<uint8_t>& lv = walls ? sl_.w_live : sl_.live;
    const std::vector<uint32_t>& ka = walls ? sl_.w_id : sl_.a;
    const std::vector<uint32_t>& kb = walls ? sl_.w_wall : sl_.b;
    const std::vector<History>& hs = walls ? sl_.w_hist : sl_.hist;
    std::vector<uint32_t> live;
    for (uint32_t k = 0; k < lv.size(); ++k)
      if (lv[k]) live.push_back(k);
    std::sort(live.begin(), live.end(), [&](uint32_t u, uint32_t v) {
      return ka[u] != ka[v] ? ka[u] < ka[v] : kb[u] < kb[v];
    });
    for (uint32_t k : live) s.a.push_back(ka[k]), s.b.push_back(kb[k]), put(hs[k]);
    return s;
  }

  void import_contacts(bool walls, const ContactState& s) override {
    if (!walls) history_advanced_ = false;  // the imported history replaces it
    const size_t n = s.a.size();
    std::vector<std::string> names;
    History probe{};
    probe.visit([&](const char* name, auto&, const char*) { names.push_back(name); });
    if (s.b.size() != n || s.columns.size() != names.size())
      throw InputError("contact history: expected " + std::to_string(names.size()) +
                       " columns for law '" + law_name() + "', found " +
                       std::to_string(s.columns.size()));
    for (size_t c = 0; c < names.size(); ++c)
      if (s.columns[c].name != names[c] || s.columns[c].values.size() != n)
        throw InputError("contact history: column " + std::to_string(c) + " is '" +
                         s.columns[c].name + "' with " +
                         std::to_string(s.columns[c].values.size()) + " rows, expected '" +
                         names[c] + "' with " + std::to_string(n));
    std::vector<History> hist(n, History{});
    for (size_t k = 0; k < n; ++k) {
      size_t col = 0;
      hist[k].visit([&](const char*, auto& v, const char*) {
        v = static_cast<std::decay_t<decltype(v)>>(s.columns[col++].values[k]);
      });
    }
    energy_window_.clear();
    // The contacts a checkpoint or packing holds are those in range at its step (export_contacts):
    // its contact counts until the next step (a resumed run that ends at once reports them).
    (walls ? active_walls_ : active_pairs_) = n;
    // Carried into the slots by id key when the list is built at the next step.
    std::vector<uint32_t> order(n);
    for (uint32_t k = 0; k < n; ++k) order[k] = k;
    std::sort(order.begin(), order.end(), [&s](uint32_t u, uint32_t v) {
      return s.a[u] != s.a[v] ? s.a[u] < s.a[v] : s.b[u] < s.b[v];
    });
    Stash& st = walls ? wall_stash_ : stash_;
    st.a.resize(n), st.b.resize(n), st.hist.resize(n);
    for (size_t k = 0; k < n; ++k)
      st.a[k] = s.a[order[k]], st.b[k] = s.b[order[k]], st.hist[k] = hist[order[k]];
    st.valid = true, nb_valid_ = false;
  }

 private:
  // Pair slots: the neighbour list's pairs, each once, i = the lower id. A slot's history is
  // advanced in place; a failed step still leaves the last completed one (forces_and_motion:
  // the overlap bound, the old slots after a rebuild, or a copy). It is meaningful only while
  // the pair was in range (old_live). Wall slots' history is double-buffered (last step's
  // in, this step's out).
  // What the gather reads of a slot, in one place: quasi-2D f_x, f_y and (n x T)_z.
  struct SlotForce {
    double f[Dim];
    double c[Dim == 2 ? 1 : 3];
  };
  struct Slots {
    std::vector<uint32_t> ri, rj;            // rows of i and j
    // Store indices of i and j now (cur_ of ri, rj), refreshed by the step after cur_ changes;
    // a slot of a removed row holds ci = cj = 0.
    std::vector<uint32_t> ci, cj;
    std::vector<uint32_t> a, b;              // ids of i and j (a < b)
    // The contacts' history, advanced in place by the pair loop; old_hist: a copy taken before a
    // step that the overlap bound does not clear (forces_and_motion), restored if it fails.
    std::vector<History> hist, old_hist;
    std::vector<uint8_t> live, old_live;     // in range this step / last step
    std::vector<SlotForce> fc;               // force on i, n x T (torque / radius)
    std::vector<uint32_t> g_start, g_list;   // by row: 2 slot + (row is j), ascending partner id
    // Per block of kBlock slots: its slots in range this step / last step (the pair loop's
    // split between threads).
    std::vector<uint32_t> blk, old_blk;
    // Per block, the row whose candidate search listed its first slot (ascending; then n):
    // rows [blk_row[b], blk_row[b + 1]) listed their pairs in block b or later ones.
    std::vector<uint32_t> blk_row;
    // Wall slots, listed with the pairs: row r's are [w_start[r], w_start[r + 1]), its walls
    // in ascending index within range + skin at the build. Per slot: row, wall, particle id;
    // history, in range and force as for the pairs (out of range: f = c = +0).
    std::vector<uint32_t> w_start, w_row, w_wall, w_id;
    std::vector<History> w_hist, w_old_hist;
    std::vector<uint8_t> w_live, w_old_live;
    std::vector<SlotForce> w_fc;
    void rotate_buffers() {
      live.swap(old_live), blk.swap(old_blk);
      w_hist.swap(w_old_hist), w_live.swap(w_old_live);
    }
  };
  static constexpr uint32_t kDead = 0xffffffffu;  // cur_ of a removed particle's row

  // A removed particle's row: never again a partner; its slots hold no contact.
  void kill_row(uint32_t row) {
    cur_[row] = kDead;
    for (uint32_t k = sl_.g_start[row]; k < sl_.g_start[row + 1]; ++k) sl_.live[sl_.g_list[k] >> 1] = 0;
    for (uint32_t k = sl_.w_start[row]; k < sl_.w_start[row + 1]; ++k) sl_.w_live[k] = 0;
  }

  static double secs(Clock::time_point t0) {
    return std::chrono::duration<double>(Clock::now() - t0).count();
  }

  void load_particles() {
    const auto& P = spec_.particles;
    st_.resize(P.size());
    for (size_t k = 0; k < P.size(); ++k) {
      const auto& s = P[k];
      const auto& m = spec_.materials[s.material];
      st_.id[k] = static_cast<uint32_t>(k);
      st_.x[k] = s.x[0], st_.y[k] = s.x[1], st_.z[k] = Dim == 2 ? 0.0 : s.x[2];
      st_.vx[k] = s.v[0], st_.vy[k] = s.v[1], st_.vz[k] = Dim == 2 ? 0.0 : s.v[2];
      st_.wx[k] = Dim == 2 ? 0.0 : s.w[0], st_.wy[k] = Dim == 2 ? 0.0 : s.w[1];
      st_.wz[k] = s.w[2];
      st_.fx[k] = st_.fy[k] = st_.fz[k] = st_.tx[k] = st_.ty[k] = st_.tz[k] = 0.0;
      st_.radius[k] = s.radius;
      // Real spheres in quasi-2D too (contact-physics.md §7).
      st_.mass[k] = 4.0 / 3.0 * M_PI * m.density * s.radius * s.radius * s.radius;
      st_.inertia[k] = 0.4 * st_.mass[k] * s.radius * s.radius;
      st_.material[k] = s.material;
      st_.group[k] = s.group;
    }
  }

  void setup_grid() {
    double rmax = 0, rstar_max = 0, rmin = std::numeric_limits<double>::infinity();
    for (double r : st_.radius) rmax = std::max(rmax, r), rmin = std::min(rmin, r);
    rstar_max = rmax;  // sphere-wall contacts have R* = R
    rmax_ = rmax;
    skin_ = st_.size() > 0 ? spec_.neighbour_skin_fraction * rmin : 0.0;
    nb_valid_ = false;
    range_ = 0;
    for (const auto& pr : pp_params_) range_ = std::max(range_, Law::detection_range(pr, rstar_max));
    for (const auto& pr : pw_params_) range_ = std::max(range_, Law::detection_range(pr, rstar_max));
    // Cells wider than the neighbour list's reach 2 r_max + range + skin while the skin is at
    // most r_min / 2 (the default is 0.2): its build then searches only the cells next to a
    // particle's (K = 1 in build_neighbours). Independent of the skin, as the store order and
    // the energy sums' order (store index) are then.
    const double cs = std::max(2.0 * rmax + range_ + 0.5 * (st_.size() > 0 ? rmin : 0.0), 1e-300);
    for (int d = 0; d < 3; ++d) {
      const double len = spec_.hi[d] - spec_.lo[d];
      ncell_[d] = (Dim == 2 && d == 2) ? 1 : std::max<long>(1, static_cast<long>(len / cs));
      inv_cell_[d] = ncell_[d] / len;
    }
    // The cells' order: along ax_[0] fastest, then ax_[1], then ax_[2]. In 3D the axis of most
    // cells is the slowest, so a layer of cells across it -- the farthest a partner lies ahead
    // in the store, and the border between two threads' shares -- is the smallest: the 3D silo's
    // 29 x 315 x 4 cells with z slowest put 1,421 of the second thread's 10,103 spheres in the
    // first one's slots. Quasi-2D keeps x, then y. Any order gives the same bits.
    ax_[0] = 0, ax_[1] = 1, ax_[2] = 2;
    if (Dim == 3 && spec_.cell_order_by_extent) {
      int slow = 2;
      for (int d = 1; d >= 0; --d)
        if (ncell_[d] > ncell_[slow]) slow = d;
      for (int d = 0, k = 0; d < 3; ++d)
        if (d != slow) ax_[k++] = d;
      ax_[2] = slow;
    }
    stride_[ax_[0]] = 1, stride_[ax_[1]] = ncell_[ax_[0]], stride_[ax_[2]] = ncell_[ax_[0]] * ncell_[ax_[1]];
    if (Dim == 2) stride_[2] = 0;
    const double ncells = double(ncell_[0]) * ncell_[1] * ncell_[2];
    if (ncells > 2e8)
      throw InputError("domain: " + std::to_string(ncells) +
                       " cells of size " + std::to_string(cs) +
                       " m would be needed; shrink domain.lo/domain.hi");
    cell_start_.assign(static_cast<size_t>(ncells) + 1, 0);
    cells_valid_ = false;
    build_cell_walls();
  }

  // ---- 1. sort by cell ----------------------------------------------------------------------
  long cell_coord(double v, int d) const {
    return granaria::cell_coord(v, spec_.lo[d], inv_cell_[d], ncell_[d]);
  }
  // The grid is a local copy: the callers store doubles, which the compiler must assume could
  // alias spec_'s.
  ScanGrid scan_grid(bool track, bool compare) {
    ScanGrid G{};
    for (int d = 0; d < 3; ++d)
      G.lo[d] = spec_.lo[d], G.hi[d] = spec_.hi[d], G.inv[d] = inv_cell_[d], G.nc[d] = ncell_[d],
      G.st[d] = stride_[d];
    G.track = track, G.compare = compare;
    G.row_of = row_of_.data(), G.x0 = x0_.data(), G.y0 = y0_.data(), G.z0 = z0_.data();
    G.old = cell_.data(), G.cell = cell_new_.data();
    return G;
  }
  void sort_by_cell() {
    const long n = static_cast<long>(st_.size());
    long bad = n;  // first particle (store index) outside the domain or not finite
    const bool compare = cells_valid_ && cell_.size() == size_t(n);
    int changed = 0;
    double d2max = 0;
    // Done by last step's integration, unless something moved, removed or re-gridded the
    // particles since (each of which clears cells_valid_).
    if (scan_.valid && cells_valid_ && cell_new_.size() == size_t(n)) {
      bad = scan_.bad, changed = scan_.changed, d2max = scan_.d2max;
    } else {
      cell_new_.resize(n);
      // track: the largest displacement since the neighbour list was built
      const ScanGrid G = scan_grid(nb_valid_, compare);
      scan_parts_.resize(size_t(pool_.size()));
      int team = 1;
      pool_.run([&](int t, int nt) {
        ScanPart& q = scan_parts_[size_t(t)];
        q = {n, 0, 0.0};
        for (long p = n * t / nt, e = n * (t + 1) / nt; p < e; ++p)
          scan_cell<Dim>(G, p, st_.x[p], st_.y[p], Dim == 3 ? st_.z[p] : 0.0, q.d2max, q.bad, q.changed);
        if (t == 0) team = nt;
      });
      for (int u = 0; u < team; ++u) {  // min, | and max: exact in any order
        const ScanPart& q = scan_parts_[size_t(u)];
        bad = std::min(bad, q.bad), changed |= q.changed, d2max = std::max(d2max, q.d2max);
      }
    }
    scan_.valid = false;
    changed = changed || !compare;
    max_disp2_ = d2max;
    if (bad < n) {
      const long p = bad;
      const double speed = std::sqrt(st_.vx[p] * st_.vx[p] + st_.vy[p] * st_.vy[p] + st_.vz[p] * st_.vz[p]);
      const bool finite = std::isfinite(st_.x[p]) && std::isfinite(st_.y[p]) && std::isfinite(st_.z[p]) &&
                          std::isfinite(speed);
      // A finite particle that moved at most a tenth of its radius in its last step flew out
      // of the box: a blown-up step throws particles radii or more.
      const double radii_a_step = speed * dt_ / st_.radius[p];
      const bool flew = finite && radii_a_step <= 0.1;
      std::ostringstream m;
      m.precision(9);
      m << "particle id " << st_.id[p] << (finite ? " left the domain" : " left the domain or became non-finite")
        << " at step " << step_ << ": position (" << num(st_.x[p]) << ", " << num(st_.y[p]) << ", "
        << num(st_.z[p]) << ") m, velocity (" << num(st_.vx[p]) << ", " << num(st_.vy[p]) << ", "
        << num(st_.vz[p]) << ") m/s";
      if (finite) {
        m << ", domain.lo (" << spec_.lo[0] << ", " << spec_.lo[1] << ", " << spec_.lo[2] << "), domain.hi ("
          << spec_.hi[0] << ", " << spec_.hi[1] << ", " << spec_.hi[2] << "); it moved " << radii_a_step
          << " radii a step";
      }
      if (flew)
        m << " -- a flight the time step resolves, not a blow-up: enlarge domain.lo/domain.hi or close "
             "the scene with walls";
      else
        m << " -- the time step may be too large, or domain.lo/domain.hi too small";
      throw RunError(m.str(), !flew);
    }
    if (!changed) return;
    if (compare && resort_few(n)) {
      ++times_.few_mover_sorts;
      return;
    }
    ++times_.counting_sorts;
    cell_.swap(cell_new_);
    cell_new_.resize(n);
    // Stable counting sort (perm[new] = old) in one Team body: each thread counts its
    // block's cells; one thread turns the counts into each block's first slot per cell (cell
    // c: block 0's particles of c, then block 1's, ... -- the serial sort's order); each
    // thread places its block; the fields and the index arrays are permuted in parallel.
    const size_t nc = cell_start_.size() - 1;
    const int nmax = pool_.size();
    // One count per cell and block: per thread only while the cells are few against the
    // particles (a sparse 3D domain keeps one block, the serial sort's memory).
    const bool blocked = size_t(nmax) * nc <= 4 * size_t(n);
    cell_hist_.resize((blocked ? size_t(nmax) : 1) * nc);
    unsorted_.assign(size_t(nmax), 0);
    const bool rows = nb_valid_;
    perm_.resize(n);
    if (rows) row_tmp_.resize(n);
    pool_.run([&](int t, int team) {
      const int nt = blocked ? team : 1;  // blocks (the team may be smaller)
      const long b = t < nt ? n * t / nt : n, e = t < nt ? n * (t + 1) / nt : n;
      uint32_t* h = cell_hist_.data() + size_t(t < nt ? t : 0) * nc;
      if (t < nt) std::fill(h, h + nc, 0u);
      bool in_order = true;
      for (long p = b; p < e; ++p) {
        ++h[cell_[p]];
        in_order = in_order && !(p > 0 && cell_[p] < cell_[p - 1]);
      }
      if (t < nt) unsorted_[size_t(t)] = !in_order;
      bar_.wait(team);
      if (t == 0) {
        uint32_t run = 0;
        for (size_t c = 0; c < nc; ++c) {
          cell_start_[c] = run;
          for (int u = 0; u < nt; ++u) {
            uint32_t& k = cell_hist_[size_t(u) * nc + c];
            const uint32_t cnt = k;
            k = run, run += cnt;
          }
        }
        cell_start_[nc] = run;
      }
      bar_.wait(team);
      bool sorted = true;
      for (int u = 0; u < nt; ++u) sorted = sorted && !unsorted_[size_t(u)];
      if (!sorted) {
        for (long p = b; p < e; ++p) perm_[h[cell_[p]]++] = static_cast<uint32_t>(p);
        bar_.wait(team);
        if (t == 0) st_.plan_permutation(perm_, team);
        bar_.wait(team);
        st_.permute_fields(perm_, t, team);
        // The rows follow, and cur_ with them (what detect would otherwise refresh in a
        // region of its own): every live row's store index now; removed rows stay kDead.
        for (long k = n * t / team, ke = n * (t + 1) / team; k < ke; ++k) {
          const uint32_t o = perm_[k];
          if (rows) row_tmp_[k] = row_of_[o], cur_[row_tmp_[k]] = uint32_t(k);
          cell_new_[k] = cell_[o];
        }
      }
    });
    if (!std::all_of(unsorted_.begin(), unsorted_.end(), [](char u) { return u == 0; })) {
      if (rows) row_of_.swap(row_tmp_), cur_valid_ = true, slot_cur_valid_ = false;
      cell_.swap(cell_new_);
    }
    cells_valid_ = true;
  }

  // The counting sort's order (new cell, then old index) when few particles changed cell,
  // without counting or placing the others. The store is sorted by cell_ (old cells, starts
  // cell_start_) and only the movers' cells changed, so the others keep their order. A mover
  // m from old index a_m into cell c goes before cell c's others if it came from below them
  // (a_m < cell_start_[c]), else after them: among the store's old indices at
  // B_m = cell_start_[c] or cell_start_[c + 1]. Its new index is B_m - #{a < B_m} + its rank
  // among the movers by (c, a); another particle b moves to b + #{B <= b} - #{a < b}.
  // Only the runs between the movers' old and new places move, each onto itself. Returns
  // false, having changed nothing, for more than spec_.resort_few_max movers or runs over a
  // quarter of the store (Determinism.FewMoverSortGivesTheCountingSortsBits).
  bool resort_few(long n) {
    const size_t kmax = spec_.resort_few_max;
    if (kmax == 0) return false;
    const uint32_t* __restrict oc = cell_.data();
    const uint32_t* __restrict nw = cell_new_.data();
    uint32_t* __restrict cs = cell_start_.data();
    std::vector<long>& A = few_a_;  // movers' old indices, ascending
    A.clear();
    for (long b = 0; b < n; b += 16) {
      const long e = std::min(n, b + 16);
      uint32_t diff = 0;
      for (long p = b; p < e; ++p) diff |= oc[p] ^ nw[p];
      if (diff == 0) continue;
      for (long p = b; p < e; ++p)
        if (oc[p] != nw[p]) {
          if (A.size() == kmax) return false;
          A.push_back(p);
        }
    }
    const size_t k = A.size();
    few_B_.resize(k), few_pos_.resize(k), few_order_.resize(k);
    for (size_t m = 0; m < k; ++m) {
      const uint32_t c = nw[A[m]];
      few_B_[m] = A[m] < long(cs[c]) ? long(cs[c]) : long(cs[c + 1]);
      few_order_[m] = m;
    }
    std::sort(few_order_.begin(), few_order_.end(), [&](size_t u, size_t v) {
      return nw[A[u]] != nw[A[v]] ? nw[A[u]] < nw[A[v]] : A[u] < A[v];
    });
    runs_few_.clear();
    for (size_t r = 0; r < k; ++r) {
      const size_t m = few_order_[r];
      const long B = few_B_[m], below = std::lower_bound(A.begin(), A.end(), B) - A.begin();
      few_pos_[m] = B - below + long(r);
      const long lo = std::min({A[m], B, few_pos_[m]}), hi = std::max({A[m], B - 1, few_pos_[m]});
      runs_few_.emplace_back(size_t(lo), size_t(hi) + 1);
    }
    std::sort(runs_few_.begin(), runs_few_.end());
    size_t w = 0, moved = 0;  // merged: overlapping or adjacent runs are one
    for (size_t r = 0; r < runs_few_.size(); ++r) {
      if (w > 0 && runs_few_[r].first <= runs_few_[w - 1].second)
        runs_few_[w - 1].second = std::max(runs_few_[w - 1].second, runs_few_[r].second);
      else
        runs_few_[w++] = runs_few_[r];
    }
    runs_few_.resize(w);
    for (const auto& [b, e] : runs_few_) moved += e - b;
    if (4 * moved > size_t(n)) return false;
    // perm_[new] = old inside the runs.
    std::vector<long>& Bs = few_Bs_;
    Bs.assign(few_B_.begin(), few_B_.end());
    std::sort(Bs.begin(), Bs.end());
    perm_.resize(size_t(n));
    for (const auto& [b0, e0] : runs_few_) {
      size_t jb = size_t(std::upper_bound(Bs.begin(), Bs.end(), long(b0)) - Bs.begin());
      size_t ja = size_t(std::lower_bound(A.begin(), A.end(), long(b0)) - A.begin());
      for (long b = long(b0); b < long(e0); ++b) {
        while (jb < k && Bs[jb] <= b) ++jb;
        while (ja < k && A[ja] < b) ++ja;
        if (ja < k && A[ja] == b) continue;  // a mover: placed below
        const long to = b + long(jb) - long(ja);
        if (to < long(b0) || to >= long(e0))  // each run maps onto itself (see above)
          throw std::logic_error("resort_few: particle " + std::to_string(b) + " leaves its run");
        perm_[size_t(to)] = uint32_t(b);
      }
    }
    for (size_t m = 0; m < k; ++m) perm_[size_t(few_pos_[m])] = uint32_t(A[m]);
    // The cell starts: a mover from cell o to c leaves the counts below (o, c] (or (c, o]).
    for (size_t m = 0; m < k; ++m) {
      const uint32_t o = oc[A[m]], c = nw[A[m]];
      if (c > o)
        for (uint32_t q = o + 1; q <= c; ++q) --cs[q];
      else
        for (uint32_t q = c + 1; q <= o; ++q) ++cs[q];
    }
    const bool rows = nb_valid_;
    if (rows) row_tmp_.resize(size_t(n));
    for (const auto& [b0, e0] : runs_few_)
      for (size_t p = b0; p < e0; ++p) {
        cell_[p] = nw[perm_[p]];
        if (rows) row_tmp_[p] = row_of_[perm_[p]];
      }
    if (rows) {
      for (const auto& [b0, e0] : runs_few_)
        for (size_t p = b0; p < e0; ++p) row_of_[p] = row_tmp_[p], cur_[row_of_[p]] = uint32_t(p);
      cur_valid_ = true, slot_cur_valid_ = false;
    }
    st_.plan_runs(runs_few_, 1);
    st_.permute_fields(perm_, 0, 1);
    cells_valid_ = true;
    return true;
  }

  // ---- 2. detection ---------------------------------------------------------------------------
  // Per cell, the walls that can reach a particle in it (conservative: every wall within
  // r_max + range + skin of the cell box). Walls never move, so this is built with the grid.
  void build_cell_walls() {
    const size_t nc = cell_start_.size() - 1, nw = spec_.walls.size();
    double rmax = 0;
    for (double r : st_.radius) rmax = std::max(rmax, r);
    const double reach = (rmax + range_ + skin_) * (1.0 + 1e-12) + 1e-12;
    cell_walls_start_.assign(nc + 1, 0);
    cell_walls_.clear(), wall_cells_.clear();
    const long nf = ncell_[ax_[0]], nm = ncell_[ax_[1]];
    for (size_t c = 0; c < nc; ++c) {
      long idx[3];
      idx[ax_[0]] = long(c) % nf, idx[ax_[1]] = (long(c) / nf) % nm, idx[ax_[2]] = long(c) / (nf * nm);
      Vec3 blo, bhi;
      for (int d = 0; d < 3; ++d) {
        const double w = 1.0 / inv_cell_[d];
        blo[d] = spec_.lo[d] + idx[d] * w;
        bhi[d] = blo[d] + w;
        if (Dim == 2 && d == 2) blo[d] = bhi[d] = 0.0;
      }
      for (size_t w = 0; w < nw; ++w)
        if (wall_reaches_box(spec_.walls[w], blo, bhi, reach)) cell_walls_.push_back(uint32_t(w));
      cell_walls_start_[c + 1] = uint32_t(cell_walls_.size());
      if (cell_walls_start_[c + 1] > cell_walls_start_[c]) wall_cells_.push_back(uint32_t(c));
    }
  }

  static bool wall_reaches_box(const WallSpec& w, const Vec3& blo, const Vec3& bhi, double reach) {
    if (w.kind == WallSpec::Kind::Plane) {  // some corner within reach (or behind the plane)
      double smin = std::numeric_limits<double>::infinity();
      for (int k = 0; k < 8; ++k) {
        const Vec3 c((k & 1) ? bhi[0] : blo[0], (k & 2) ? bhi[1] : blo[1], (k & 4) ? bhi[2] : blo[2]);
        smin = std::min(smin, (c - w.point).dot(w.normal));
      }
      return smin <= reach;
    }
    // Plate: its bounding box grown by reach overlaps the cell box.
    for (int d = 0; d < Dim; ++d) {
      const double ext = std::abs(w.axis_u[d]) * w.half_u +
                         (Dim == 3 ? std::abs(w.axis_v[d]) * w.half_v : 0.0);
      if (w.point[d] - ext - reach > bhi[d] || w.point[d] + ext + reach < blo[d]) return false;
    }
    return true;
  }

  // The pair and wall slots, rebuilt when needed; each row's store index now.
  void detect() {
    const long n = static_cast<long>(st_.size());
    // Valid while no particle has moved 0.45 skin since the build: a pair that was farther
    // apart than r_p + r_q + range + skin is then still farther than r_p + r_q + range.
    if (!nb_valid_ || 4.0 * max_disp2_ > 0.81 * skin_ * skin_) {
      const auto t0 = Clock::now();
      build_neighbours();
      times_.neighbour_build += secs(t0);
    }
    if (!cur_valid_) {  // by row: this step's store index (removed rows stay kDead)
      slot_cur_valid_ = false;
      pool_.run([&](int t, int nt) {
        for (long k = n * t / nt, ke = n * (t + 1) / nt; k < ke; ++k) cur_[row_of_[k]] = uint32_t(k);
      });
    }
    cur_valid_ = true;
  }

  // Neighbour list: every pair closer than r_p + r_q + range + skin, found over the forward
  // cells within that reach (K cells per axis), as slots in the store order of the build (so
  // a step walks them nearly in sequence); rows = the store indices at the build, row_of_
  // follows the particles through sorts and removals, cur_ maps a row to its store index now.
  // Last step's history (or an imported list) moves to the new slots by id key; positions by
  // row for the displacement test in sort_by_cell.
  void build_neighbours() {
    const long n = static_cast<long>(st_.size());
    const int nt = pool_.size();
    row_of_.resize(n), cur_.resize(n);
    x0_.resize(n), y0_.resize(n), z0_.resize(n);
    const double reach = 2.0 * rmax_ + range_ + skin_;
    long K[3];
    for (int d = 0; d < 3; ++d)
      K[d] = (Dim == 2 && d == 2) ? 0 : std::max<long>(1, long(std::ceil(reach * inv_cell_[d] * (1.0 + 1e-12))));
    // Along the cells' order (ax_): f fastest, m, then s.
    const int f = ax_[0], mid = ax_[1], sl = ax_[2];
    const long nf = ncell_[f], nm = ncell_[mid], ns = ncell_[sl];
    // A superset of the step's test (r_i + r_j) + range, whatever the rounding, for skin 0.
    const double range_skin = (range_ + skin_) * (1.0 + 1e-12) + 1e-12 * rmax_;
    nb_tl_.resize(nt), row_cnt_.resize(size_t(nt));
    int team = 1;
    pool_.run([&](int t, int nt) {  // the team may be smaller
      const long b = n * t / nt, e = n * (t + 1) / nt;
      if (t == 0) team = nt;
      std::vector<uint32_t> ab;  // pairs (row, row) as consecutive entries, on this thread's stack
      ab.swap(nb_tl_[t]);
      ab.clear();
      for (long k = b; k < e; ++k)
        row_of_[k] = cur_[k] = uint32_t(k), x0_[k] = st_.x[k], y0_[k] = st_.y[k], z0_[k] = st_.z[k];
      for (long p = b; p < e; ++p) {
        const double xp = st_.x[p], yp = st_.y[p], zp = st_.z[p];
        const double rp = st_.radius[p] + range_skin;
        const uint32_t a = uint32_t(p);
        auto test_range = [&](uint32_t q0, uint32_t q1) {
          for (uint32_t q = q0; q < q1; ++q) {
            const double dx = st_.x[q] - xp, dy = st_.y[q] - yp, dz = st_.z[q] - zp;
            const double rr = rp + st_.radius[q];
            if (dx * dx + dy * dy + dz * dz <= rr * rr) ab.push_back(a), ab.push_back(q);
          }
        };
        const long cc[3] = {cell_coord(xp, 0), cell_coord(yp, 1), Dim == 3 ? cell_coord(zp, 2) : 0};
        const long cf = cc[f], cm = cc[mid], cs = cc[sl];
        const long f0 = std::max<long>(cf - K[f], 0), f1 = std::min<long>(cf + K[f], nf - 1);
        const uint32_t c = cell_[p];
        test_range(uint32_t(p + 1), cell_start_[c + std::min<long>(K[f], nf - 1 - cf) + 1]);
        auto row = [&](long y, long z) {  // the run of cells along f at (m, s) = (y, z)
          if (y < 0 || y >= nm || z >= ns) return;
          const long r0 = f0 + nf * (y + nm * z);
          test_range(cell_start_[r0], cell_start_[r0 + (f1 - f0) + 1]);
        };
        for (long y = cm + 1; y <= cm + K[mid]; ++y) row(y, cs);
        for (long z = cs + 1; z <= cs + K[sl]; ++z)
          for (long y = cm - K[mid]; y <= cm + K[mid]; ++y) row(y, z);
      }
      ab.swap(nb_tl_[t]);
    });
    nb_tl_.resize(size_t(team));  // a smaller team left the others' lists stale
    // The source of the history: an imported list, else last step's slots.
    const bool from_stash = stash_.valid;
    const std::vector<History>& src_h = from_stash ? stash_.hist : sl_.hist;
    HistoryMap src;
    src.build(from_stash ? stash_.a : sl_.a, from_stash ? stash_.b : sl_.b);
    // The buffers of the list before last (spare_) are reused: no allocation, and no value
    // initialisation of the histories, which are written before they are read (where old_live
    // here, else by the pair loop).
    Slots S = std::move(spare_);
    std::vector<History>().swap(S.old_hist);  // a copy is made only when a step needs it
    const long nl = long(nb_tl_.size());
    std::vector<size_t> off(size_t(nl) + 1, 0);  // each thread list's first slot
    for (long t = 0; t < nl; ++t) off[t + 1] = off[t] + nb_tl_[t].size() / 2;
    const size_t m = off[nl];
    // A buffer that grows gets a quarter more: the list's length wanders with the flow, and
    // each reallocation copied the histories (HARD from 200,000: 4 in 67 builds took 60% of
    // the builds' allocation time).
    auto fit = [m](auto& v) {
      if (v.capacity() < m) v.reserve(m + m / 4);
      v.resize(m);
    };
    fit(S.ri), fit(S.rj), fit(S.ci), fit(S.cj), fit(S.a), fit(S.b), fit(S.hist);
    S.live.assign(m, 0), S.old_live.assign(m, 0);
    fit(S.fc);  // quasi-2D: written each step; 3D: written and read while in range
    S.blk.resize(size_t((long(m) + kBlock - 1) / kBlock)), S.old_blk.assign(S.blk.size(), 0);
    S.blk_row.resize(S.blk.size() + 1);
    S.blk_row.back() = uint32_t(n);
    S.g_start.assign(n + 1, 0);
    // In parallel: the slots (history by key) and each thread's count of its slots' entries
    // per row; one thread turns the counts into each row's start and each thread's first
    // entry in each row; each thread places its slots' entries; then each row's entries are
    // sorted by partner id -- unique in a row, so the order is too. No atomics: a locked
    // increment costs even on one thread, and a row both threads count bounces its line
    // between the cores (SOFT's builds: -12% at 1 thread, -10% at 2).
    pool_.run([&](int t, int nt) {
      std::vector<uint32_t>& cnt = row_cnt_[size_t(t)];
      cnt.assign(size_t(n), 0);
      const long l0 = nl * t / nt, l1 = nl * (t + 1) / nt;
      for (long l = l0; l < l1; ++l) {
        const std::vector<uint32_t>& ab = nb_tl_[l];
        size_t k = off[l];
        for (size_t u = 0; u < ab.size(); u += 2, ++k) {
          const uint32_t p = ab[u], q = ab[u + 1];
          const bool flip = st_.id[q] < st_.id[p];
          S.ri[k] = S.ci[k] = flip ? q : p, S.rj[k] = S.cj[k] = flip ? p : q;  // cur_ = identity
          S.a[k] = st_.id[S.ri[k]], S.b[k] = st_.id[S.rj[k]];
          const int64_t old = src.find(S.a[k], S.b[k]);
          if (old >= 0 && (from_stash || sl_.old_live[old]))
            S.hist[k] = src_h[old], S.old_live[k] = 1;
          ++cnt[p], ++cnt[q];
          if (k % kBlock == 0) S.blk_row[k / kBlock] = p;
        }
      }
      bar_.wait(nt);
      if (t == 0) {
        uint32_t run = 0;
        for (long r = 0; r < n; ++r) {
          S.g_start[r] = run;
          for (int u = 0; u < nt; ++u) {
            uint32_t& c = row_cnt_[size_t(u)][size_t(r)];
            const uint32_t here = c;
            c = run, run += here;
          }
        }
        S.g_start[n] = run;
        S.g_list.resize(run);
      }
      bar_.wait(nt);
      for (size_t s = off[l0]; s < off[l1]; ++s)
        S.g_list[cnt[S.ri[s]]++] = uint32_t(2 * s), S.g_list[cnt[S.rj[s]]++] = uint32_t(2 * s + 1);
      bar_.wait(nt);
      auto partner = [&S](uint32_t e) { return (e & 1) ? S.a[e >> 1] : S.b[e >> 1]; };
      for (long r = n * t / nt, re = n * (t + 1) / nt; r < re; ++r)  // insertion sort: a few entries per row
        for (uint32_t u = S.g_start[r] + 1; u < S.g_start[r + 1]; ++u)
          for (uint32_t v = u; v > S.g_start[r] && partner(S.g_list[v - 1]) > partner(S.g_list[v]); --v)
            std::swap(S.g_list[v - 1], S.g_list[v]);
    });
    for (size_t s = 0; s < m; ++s) S.old_blk[s / kBlock] += S.old_live[s];
    build_wall_slots(S);
    // The old slots (and a consumed stash) stay until the step completes: a failed step
    // restores them (step_once).
    prev_sl_ = std::move(sl_);
    sl_ = std::move(S);
    for (Stash* st : {&stash_, &wall_stash_}) st->consumed = st->valid, st->valid = false;
    rebuilt_ = true;
    nb_valid_ = true, cur_valid_ = true, slot_cur_valid_ = true;
    ++times_.neighbour_builds;
  }

  // S's wall slots: per row (= store index now), the walls of its cell's list (ascending)
  // within range + skin, a superset of the step's test (range) until the list's next build
  // (walls do not move, and a particle's distance to a plane or plate changes by at most its
  // displacement); history by key (id, wall) from an imported list, else last step's slots.
  // Serial: a few particles near walls, once per build.
  void build_wall_slots(Slots& S) {
    const long n = static_cast<long>(st_.size());
    const double range_skin = (range_ + skin_) * (1.0 + 1e-12) + 1e-12 * rmax_;
    S.w_start.assign(size_t(n) + 1, 0);
    S.w_row.clear(), S.w_wall.clear(), S.w_id.clear();
    for (const uint32_t c : wall_cells_)
      for (uint32_t p = cell_start_[c]; p < cell_start_[c + 1]; ++p) {
        for (uint32_t k = cell_walls_start_[c]; k < cell_walls_start_[c + 1]; ++k) {
          const uint32_t w = cell_walls_[k];
          double ov;
          Vec3 nrm;
          wall_geometry(p, spec_.walls[w], ov, nrm);
          if (ov > -range_skin) S.w_row.push_back(p), S.w_wall.push_back(w), S.w_id.push_back(st_.id[p]);
        }
        S.w_start[p + 1] = uint32_t(S.w_row.size());
      }
    for (long p = 0; p < n; ++p) S.w_start[p + 1] = std::max(S.w_start[p + 1], S.w_start[p]);
    const size_t m = S.w_row.size();
    S.w_hist.resize(m), S.w_old_hist.resize(m), S.w_live.assign(m, 0), S.w_old_live.assign(m, 0);
    S.w_fc.resize(m);
    const bool from_stash = wall_stash_.valid;
    const std::vector<History>& src_h = from_stash ? wall_stash_.hist : sl_.w_old_hist;
    HistoryMap src;
    src.build(from_stash ? wall_stash_.a : sl_.w_id, from_stash ? wall_stash_.b : sl_.w_wall);
    for (size_t k = 0; k < m; ++k) {
      const int64_t old = src.find(S.w_id[k], S.w_wall[k]);
      if (old >= 0 && (from_stash || sl_.w_old_live[size_t(old)]))
        S.w_old_hist[k] = src_h[size_t(old)], S.w_old_live[k] = 1;
    }
  }

  // Closest-point geometry of particle p against wall w: overlap and the unit normal from
  // the particle towards the wall.
  void wall_geometry(long p, const WallSpec& w, double& overlap, Vec3& nrm) const {
    const Vec3 x(st_.x[p], st_.y[p], st_.z[p]);
    if (w.kind == WallSpec::Kind::Plane) {
      overlap = st_.radius[p] - (x - w.point).dot(w.normal);
      nrm = -w.normal;
      return;
    }
    const Vec3 rel = x - w.point;
    const double tu = std::clamp(rel.dot(w.axis_u), -w.half_u, w.half_u);
    const double tv = Dim == 2 ? 0.0 : std::clamp(rel.dot(w.axis_v), -w.half_v, w.half_v);
    Vec3 d = rel - tu * w.axis_u - tv * w.axis_v;
    if (Dim == 2) d[2] = 0.0;
    const double dist = d.norm();
    overlap = st_.radius[p] - dist;
    if (dist > 0.0) {
      nrm = -d / dist;
    } else {
      nrm = -w.axis_u.cross(w.axis_v);  // centre exactly on the plate: push along its normal
    }
  }

  // ---- 3+4. forces ------------------------------------------------------------------------
  // Thread t of nt's part, called from one Team body; active and over (contacts whose
  // overlap exceeds stability.max_overlap_fraction of the smaller radius, tested without a
  // division) are the thread's own counts (TeamResult).
  // In blocks of kBlock slots: first every slot's range test (branch-free: in range or not is
  // close to random); then, over a span of kSpanBlocks blocks, the geometry of those in range,
  // then their laws' stages. Each geometry is a chain of a square root and divisions, as is
  // each stage of a law; with one stage of a span's contacts in one short loop the processor
  // overlaps their chains instead of waiting for each.
  // Each thread's share is a contiguous run of blocks of equal estimated cost: kBlock range
  // tests per block plus kLawCost for each of its slots in range last step. The slots in
  // range are not spread evenly over the list (an opening orifice empties the bottom's
  // contacts first: 434 against 2308 in the two halves of the hard bench at step 2000), and
  // a share that follows them keeps a slot, and its history, with the same thread (and cache)
  // from step to step, where a dynamic schedule moved them. The shares are handed out in
  // chunks of kChunkBlocks (ChunkQueue): a thread done with its own steals the rest of the
  // other's, so a slower core costs its own share's lag, not the whole gap. Any split gives
  // the same bits (each slot writes only itself).
  static constexpr long kBlock = 16;
  // pair_forces runs the laws' stages over spans of kSpanBlocks blocks (below). In 3D, where
  // no M&D octets run, one block: spans of 8 measured 1.00 on hard3d and about 9% slower on
  // the 500,000-sphere bed (its prefetches then run a span ahead).
  static constexpr long kSpanBlocks = Dim == 2 ? 8 : 1, kSpan = kSpanBlocks * kBlock;
  // Thornton's peeled contacts go by octets only in a span with at least this many.
  static constexpr int kMinPeeledLanes = 4;
  // In 3D, from spec_.far_prefetch_particles (75,000) on, the range test prefetches the
  // partners' positions kRangeAhead slots ahead and the gather a row's forces in range
  // kGatherAhead particles ahead (3D gas, 1 thread, per particle-step: 500,000 spheres forces
  // 37.9 -> 34.7 ns, gather + integrate 29.5 -> 23.8; 100,000 and 200,000: -9% and -8% in
  // all; 50,000: +12%, the extra instructions where the hardware prefetchers keep up).
  static constexpr long kRangeAhead = 4 * kBlock;
  static constexpr long kGatherAhead = 16;
  static constexpr long kChunkBlocks = 16;
  static constexpr uint64_t kRowCost = 10;  // a particle's gather and integration / a range test
  static constexpr long kMoveChunk = 256;   // particles per chunk of the gather and integration
  static constexpr uint64_t kSplitEvery = 8;        // steps between recomputed shares (split_work)
  static constexpr uint64_t kLawCost = 20;  // instructions of a law / of a range test, about
  static constexpr size_t kPrefetchBytes = size_t(8) << 20;  // slot histories and forces
  // A new contact's history (initialised before main, not for use before it). Wall slots
  // copy from a pointer to it or to last step's: the ternary's temporary cost a failed
  // store-to-load forward per contact (GCC stores its parts, then loads it whole).
  inline static const History kFreshHistory{};
  // The threads' shares of the pair loop and of the gather and integration, and their chunks
  // (ChunkQueue), for nt threads; before the Team body that takes them. Thread t's share of
  // the slots is blocks [B_t, B_t+1), of the particles the rows from blk_row[B_t] on: the
  // rows whose pairs its blocks hold. A thread then integrates the particles its pair loop read, most of
  // whose neighbours are its own too: where another core had read the positions and
  // velocities it writes, each cache line written costs a transfer (7 ns a line on this
  // VM, against 1.5 ns local: 5 arrays of 1,250 doubles in 7.2 us against 1.5). B_t: the
  // first block at which the cost prefix reaches total t / nt, a block costing kBlock range
  // tests, kLawCost per slot in range last step and kRowCost per row it starts.
  // Chunk c of the pairs is blocks [pair_chunk_[c], pair_chunk_[c + 1]), of the particles
  // [move_chunk_[c], move_chunk_[c + 1]).
  // The shares follow last step's contacts, which drift slowly: they are recomputed after a
  // build, when the store or the team changed, and every kSplitEvery steps (HARD from 200,000
  // at 2 threads: 1.1 us a step); the queues restart every step.
  void split_work(int nt) {
    const long nb = long(sl_.old_blk.size()), n = long(st_.size());
    const bool keep = split_.valid && !rebuilt_ && split_.nb == nb && split_.n == n && split_.nt == nt &&
                      step_ - split_.step < kSplitEvery;
    if (!keep) {
      split_shares(nt);
      split_ = {true, nb, n, nt, step_};
    }
    pair_queue_.reset(nt, [this](int t) { return share_chunk_[size_t(t)]; });
    gather_queue_.reset(nt, [this](int t) { return move_share_[size_t(t)]; });
    integrate_queue_.reset(nt, [this](int t) { return move_share_[size_t(t)]; });
  }
  // The starts, ascending, of chunks covering [b0, b1): of `full` units, but those nearest
  // the end a thief takes from (ChunkQueue: an even thread's share is robbed at its back, an
  // odd one's at its front) of least, 2 least, 4 least, ... up to full. The two threads then
  // meet in small chunks: the last one to finish waits for less (HARD from 200,000 at 2
  // threads, 16-block chunks: 2.2-2.6 us a step at the forces' barrier). An even least keeps
  // every start even from an even b0 (the two-lane kernels' pairs).
  static void graded_chunks(long b0, long b1, bool small_at_back, long least, long full,
                            std::vector<long>& out) {
    const size_t first = out.size();
    const long mask = least % 2 == 0 ? ~1L : ~0L;  // even cuts from an odd end too
    if (small_at_back) {
      for (long e = b1, sz = least; e > b0; sz = std::min(full, 2 * sz))
        out.push_back(e = std::max(b0, (e - sz) & mask));
      std::reverse(out.begin() + long(first), out.end());
    } else {
      for (long b = b0, sz = least; b < b1; b += sz, sz = std::min(full, 2 * sz)) out.push_back(b);
    }
  }
  void split_shares(int nt) {
    const long nb = long(sl_.old_blk.size()), n = long(st_.size());
    const uint32_t* ob = sl_.old_blk.data();
    const uint32_t* br = sl_.blk_row.data();
    auto cost = [ob, br](long b) { return uint64_t(kBlock) + kLawCost * ob[b] + kRowCost * (br[b + 1] - br[b]); };
    uint64_t total = 0;
    for (long b = 0; b < nb; ++b) total += cost(b);
    share_blk_.assign(size_t(nt) + 1, nb);
    share_blk_[0] = 0;
    uint64_t acc = 0;
    int u = 1;
    for (long b = 0; b < nb && u < nt; acc += cost(b), ++b)
      while (u < nt && acc >= total * uint64_t(u) / uint64_t(nt)) share_blk_[size_t(u++)] = b;
    share_chunk_.assign(size_t(nt) + 1, 0);
    pair_chunk_.clear();
    for (int t = 0; t < nt; ++t) {
      share_chunk_[size_t(t)] = long(pair_chunk_.size());
      graded_chunks(share_blk_[size_t(t)], share_blk_[size_t(t) + 1], t % 2 == 0, 1, kChunkBlocks, pair_chunk_);
    }
    share_chunk_[size_t(nt)] = long(pair_chunk_.size());
    pair_chunk_.push_back(nb);
    // The particles: share t from its first block's row (the store's order has moved on since
    // the build, and removals shrank it: only locality depends on this), even for the two-lane
    // kernels, in chunks of kMoveChunk.
    move_share_.assign(size_t(nt) + 1, 0);
    move_chunk_.clear();
    for (int t = 0; t < nt; ++t) {
      move_share_[size_t(t)] = long(move_chunk_.size());
      const long sb = share_blk_[size_t(t)], se = share_blk_[size_t(t) + 1];
      const long p0 = t == 0 ? 0 : std::min(n, long(br[sb]) & ~1L);
      const long p1 = t + 1 == nt ? n : std::min(n, long(br[se]) & ~1L);
      graded_chunks(p0, p1, t % 2 == 0, kMoveChunk / 8, kMoveChunk, move_chunk_);
    }
    move_share_[size_t(nt)] = long(move_chunk_.size());
    move_chunk_.push_back(n);
  }

  void pair_forces(int t, size_t& active, size_t& over, double& slack) {
    Slots& S = sl_;
    const long m = static_cast<long>(S.ri.size());
    const size_t nm = spec_.materials.size();
    const double dt = dt_, lim = spec_.max_overlap_fraction, range = range_;
    const double* __restrict X = st_.x.data();
    const double* __restrict Y = st_.y.data();
    const double* __restrict Z = st_.z.data();
    const double* __restrict Rad = st_.radius.data();
    // Local pointers: the stores below (uint8_t may alias anything) would otherwise make the
    // compiler reload every vector's data pointer for each slot.
    const uint32_t* __restrict Ri = S.ri.data();
    const uint32_t* __restrict Rj = S.rj.data();
    uint32_t* __restrict Ci = S.ci.data();
    uint32_t* __restrict Cj = S.cj.data();
    const uint32_t* __restrict Cur = cur_.data();
    uint8_t* __restrict Live = S.live.data();
    SlotForce* __restrict Fc = S.fc.data();
    const bool refresh = !slot_cur_valid_;  // cur_ changed: ci, cj follow it
    uint8_t* __restrict Touch = row_touch_[size_t(t)].data();  // cleared by clear_touch
    assert(S.old_blk.size() == size_t((m + kBlock - 1) / kBlock) && S.blk.size() == S.old_blk.size());
    uint32_t* __restrict Blk = S.blk.data();
    const bool far = Dim == 3 && st_.size() >= spec_.far_prefetch_particles;
    const uint32_t nlast = uint32_t(st_.size() - 1);
    // Range stage of a block [kb, ke): its slots in range into sel, their d2 into D2 (eight
    // slots at a time where the CPU has AVX-512, engine/range_test.hpp; the same slots and d2).
#if defined(GRANARIA_EIGHT_LANES)
    const bool octets = eight_lanes();
    static_assert(sizeof(SlotForce) == (Dim == 2 ? 3 : 6) * sizeof(double));
#endif
    auto range_stage = [&](long kb, uint32_t* __restrict sel, double* __restrict D2) {
      const long ke = std::min(m, kb + kBlock);
      int cnt = 0;
      if constexpr (Dim == 3)  // j = Cj[s]: last step's index until refreshed below, near enough
        if (far)
          for (long s = kb + kRangeAhead, se = std::min(m, ke + kRangeAhead); s < se; ++s) {
            const uint32_t j = std::min(Cj[s], nlast);
            __builtin_prefetch(X + j), __builtin_prefetch(Y + j), __builtin_prefetch(Z + j), __builtin_prefetch(Rad + j);
          }
      if (refresh)
        for (long s = kb; s < ke; ++s) {
          uint32_t i = Cur[Ri[s]], j = Cur[Rj[s]];
          const bool dead = (i == kDead) | (j == kDead);
          Ci[s] = dead ? 0 : i, Cj[s] = dead ? 0 : j;
        }
      long s = kb;
#if defined(GRANARIA_EIGHT_LANES)
      if (octets)
        s = range_octets<Dim>(s, ke, Ci, Cj, X, Y, Z, Rad, range, Live, reinterpret_cast<double*>(Fc), sel, D2, cnt);
#endif
      for (; s < ke; ++s) {
        const uint32_t i = Ci[s], j = Cj[s];
        const double dx = X[j] - X[i], dy = Y[j] - Y[i];
        double d2 = dx * dx + dy * dy;
        if constexpr (Dim == 3) {
          const double dz = Z[j] - Z[i];
          d2 += dz * dz;
        }
        const double rr = (Rad[i] + Rad[j]) + range;
        const bool in = (i != j) & (d2 < rr * rr);  // i = j: a removed row's slot
        Live[s] = in;
        // Quasi-2D: a slot out of range holds f = c = +0 for the gather (a store per slot is
        // cheaper there than a mask per read, which was +1.2% instructions on HARD). 3D reads
        // zero_fc in its place (gather_block) and stores nothing.
        if constexpr (Dim == 2) Fc[s] = SlotForce{};
        sel[cnt] = uint32_t(s), D2[cnt] = d2;
        cnt += in;
      }
      Blk[kb / kBlock] = uint32_t(cnt);
      return cnt;
    };
    // The next block's range stage runs before this block's laws, and its contacts' slot and
    // particle data are prefetched: in a large store they are far apart (a gas of 500,000
    // spheres has 2% of its slots in range) and each would otherwise wait on memory.
    // Inlined by force: GCC's IPA takes a function of prefetches alone for one without effect
    // and drops its calls.
    auto prefetch = [&](const uint32_t* sel, int cnt) __attribute__((always_inline)) {
      // Every cache line of [a, a + len) (len is a constant: unrolled), for writing.
      auto pfw = [](void* a, size_t len) __attribute__((always_inline)) {
        char* c = static_cast<char*>(a);
        for (size_t o = 0; o < len; o += 64) __builtin_prefetch(c + o, 1);
        __builtin_prefetch(c + len - 1, 1);
      };
      for (int u = 0; u < cnt; ++u) {
        const uint32_t s = sel[u], i = Ci[s], j = Cj[s];
        pfw(&S.hist[s], sizeof(History)), pfw(&Fc[s], sizeof(SlotForce));
        for (const uint32_t k : {i, j}) {
          __builtin_prefetch(&st_.vx[k]), __builtin_prefetch(&st_.vy[k]), __builtin_prefetch(&st_.wz[k]);
          if constexpr (Dim == 3)
            __builtin_prefetch(&st_.vz[k]), __builtin_prefetch(&st_.wx[k]), __builtin_prefetch(&st_.wy[k]);
          __builtin_prefetch(&st_.material[k]);
          if constexpr (Law::uses_mass) __builtin_prefetch(&st_.mass[k]);
        }
      }
    };
    // Prefetching pays only where the slots outgrow the caches; below, its instructions cost
    // 2% (HARD and ADHE at 1 thread). The threshold is the slot count measured when a slot
    // held two histories (session 18).
    const bool ahead = size_t(m) * (2 * sizeof(History) + sizeof(SlotForce)) > kPrefetchBytes;
    // The laws run over spans of kSpanBlocks blocks (the last one of a thread may be shorter):
    // a 16-slot block of the flowing silo holds about four contacts, so octets of one block's
    // contacts ran half empty (JKR's Newton, M&D's step). A span fills them, and each stage's
    // loop is longer.
    uint32_t sels[2][kSpan + 8];  // + 8: range_octets stores eight entries at a time
    double D2s[2][kSpan + 8];
    int cnts[2] = {0, 0};
    // Blocks from the chunks of pair_queue_ (split_work), in order. The next span's range
    // stage runs ahead, also across chunks: a chunk's last block claims the next chunk first.
    long c = pair_queue_.next(t), kb = 0, kend = 0;
    if (c >= 0) kb = pair_chunk_[size_t(c)] * kBlock, kend = std::min(m, pair_chunk_[size_t(c) + 1] * kBlock);
    auto span_stage = [&](uint32_t* sel, double* D2) {
      int n = 0;
      for (long b = 0; b < kSpanBlocks && c >= 0; ++b) {
        n += range_stage(kb, sel + n, D2 + n);
        if ((kb += kBlock) >= kend && (c = pair_queue_.next(t)) >= 0)
          kb = pair_chunk_[size_t(c)] * kBlock, kend = std::min(m, pair_chunk_[size_t(c) + 1] * kBlock);
      }
      return n;
    };
    bool staged = c >= 0;
    if (staged) cnts[0] = span_stage(sels[0], D2s[0]);
    for (int cur = 0; staged; cur ^= 1) {
      staged = c >= 0;
      if (staged) {
        cnts[cur ^ 1] = span_stage(sels[cur ^ 1], D2s[cur ^ 1]);
        if (ahead) prefetch(sels[cur ^ 1], cnts[cur ^ 1]);
      }
      const uint32_t* __restrict sel = sels[cur];
      const double* __restrict D2 = D2s[cur];
      const int cnt = cnts[cur];
      // Storage for 16 geometries, not default-initialised as a block; each one's lifetime
      // starts below, where all its members are then set (the compiler drops the zeroing).
      union Geom {
        physics::ContactGeom g;
        Geom() {}
      } G[kSpan];
      size_t mat[kSpan];  // index into pp_params_
      for (int u = 0; u < cnt; ++u) {
        const uint32_t i = Ci[sel[u]], j = Cj[sel[u]];
        const double ri = Rad[i], rj = Rad[j];
        physics::ContactGeom& g = *::new (static_cast<void*>(&G[u].g)) physics::ContactGeom;
        const double dist = std::sqrt(D2[u]);
        if constexpr (Dim == 2) {
          // In-plane scalars: the same values, bit for bit, as the 3-vector form below (every
          // z term is an exact zero), without the z work.
          const double dx = X[j] - X[i], dy = Y[j] - Y[i];
          const double nx = dx / dist, ny = dy / dist;
          g.n = Vec3(nx, ny, 0.0);
          const double W = ri * st_.wz[i] + rj * st_.wz[j];  // (ri wi + rj wj) x n = W (-ny, nx)
          const double vcx = (st_.vx[j] - st_.vx[i]) + W * ny;
          const double vcy = (st_.vy[j] - st_.vy[i]) - W * nx;
          g.vn = vcx * nx + vcy * ny;
          g.vt = Vec3(vcx - g.vn * nx, vcy - g.vn * ny, 0.0);
        } else {
          const Vec3 d(X[j] - X[i], Y[j] - Y[i], Z[j] - Z[i]);
          g.n = d / dist;
          const Vec3 vi(st_.vx[i], st_.vy[i], st_.vz[i]), vj(st_.vx[j], st_.vy[j], st_.vz[j]);
          const Vec3 wi(st_.wx[i], st_.wy[i], st_.wz[i]), wj(st_.wx[j], st_.wy[j], st_.wz[j]);
          const Vec3 vc = (vj - vi) - (ri * wi + rj * wj).cross(g.n);
          g.vn = vc.dot(g.n);
          g.vt = vc - g.vn * g.n;
        }
        g.overlap = ri + rj - dist;
        g.Rstar = ri * rj / (ri + rj);
        if constexpr (Law::uses_mass) g.mstar = st_.mass[i] * st_.mass[j] / (st_.mass[i] + st_.mass[j]);
        else g.mstar = 0.0;
        g.dt = dt;
        g.planar = Dim == 2;
        over += g.overlap > lim * std::min(ri, rj);
        slack = std::max(slack, g.overlap - lim * std::min(ri, rj));
        mat[u] = size_t(st_.material[i]) * nm + size_t(st_.material[j]);
      }
      // The laws in stages, each over the block (ContactLaw::compute): normal, the tangential
      // law's preparation (if it has one), tangential.
      union Normal {
        physics::NormalResult r;
        Normal() {}
      } NR[kSpan];
      if constexpr (Law::solves) {
        // The normal law's root solves side by side (JkrNormal::newton_side_by_side).
        double sC[kSpan], sq[kSpan], sx[kSpan];
        int su[kSpan], ns = 0;
        bool first[kSpan];
        for (int u = 0; u < cnt; ++u) {
          const uint32_t s = sel[u];
          History& h = S.hist[s];
          if (!S.old_live[s]) h = kFreshHistory;
          physics::NormalResult& r = *::new (static_cast<void*>(&NR[u].r)) physics::NormalResult;
          typename Law::Normal::Solve sv;
          if (Law::normal_begin(pp_params_[mat[u]], G[u].g, h, r, sv, first[ns]))
            sC[ns] = sv.C, sq[ns] = sv.q, sx[ns] = sv.x, su[ns++] = u;
        }
        Law::Normal::newton_side_by_side(sC, sq, sx, ns);
        for (int v = 0; v < ns; ++v) {
          const int u = su[v];
          Law::normal_end(pp_params_[mat[u]], G[u].g, S.hist[sel[u]], NR[u].r, sx[v], first[v]);
        }
      } else {
        for (int u = 0; u < cnt; ++u) {
          const uint32_t s = sel[u];
          History& h = S.hist[s];
          if (!S.old_live[s]) h = kFreshHistory;
          ::new (static_cast<void*>(&NR[u].r)) physics::NormalResult(Law::normal_stage(pp_params_[mat[u]], G[u].g, h));
        }
      }
      double prep[kSpan];
      if constexpr (Law::prepares)
        for (int u = 0; u < cnt; ++u) prep[u] = Law::prepare_stage(pp_params_[mat[u]], G[u].g, NR[u].r, S.hist[sel[u]]);
      auto store = [&](int u, const physics::ContactForce& r) __attribute__((always_inline)) {
        const uint32_t s = sel[u];
        const physics::ContactGeom& g = G[u].g;
        active += r.active;
        Touch[Ri[s]] = 1, Touch[Rj[s]] = 1;
        if constexpr (Dim == 2) {  // the gather reads in-plane forces and z torques only
          Fc[s].f[0] = r.force[0], Fc[s].f[1] = r.force[1];
          Fc[s].c[0] = g.n[0] * r.tang[1] - g.n[1] * r.tang[0];
        } else {
          const Vec3 cvec = g.n.cross(r.tang);
          for (int e = 0; e < 3; ++e) Fc[s].f[e] = r.force[e], Fc[s].c[e] = cvec[e];
        }
      };
      auto tangential = [&](int u) __attribute__((always_inline)) {
        return Law::tangential_stage(pp_params_[mat[u]], G[u].g, NR[u].r, Law::prepares ? prep[u] : 0.0,
                                     S.hist[sel[u]]);
      };
      bool by_octets = false;
#if defined(GRANARIA_EIGHT_LANES)
      // Quasi-2D M&D steps eight at a time on their common path (md_planar_octet), the others
      // one at a time; the same bits. M&D's active contacts, and Thornton's peeled ones: their
      // step is M&D's with N + 2 Nc and prepare()'s radius (ThorntonAdhesiveTangential::compute;
      // a_onset, which Thornton passes as 0, enters only a first loaded step, never an octet's).
      // 80-93% of ADHE's contacts are peeled in its discharge, about 4% in the first steps from
      // the settled bed, where octets of one or two lanes cost more than the scalar steps.
      using Tang = typename Law::Tangential;
      constexpr bool thornton = std::is_same_v<Tang, physics::ThorntonAdhesiveTangential>;
      if constexpr (Dim == 2 && (std::is_same_v<Tang, physics::MindlinDeresiewicz> || thornton))
        if (octets) {
          auto lane = [&](int u) {
            if constexpr (thornton) return NR[u].r.active & (S.hist[sel[u]].tangential.peeled != 0);
            else return NR[u].r.active;
          };
          int peeled = kMinPeeledLanes;
          if constexpr (thornton) {
            peeled = 0;
            for (int u = 0; u < cnt; ++u) peeled += lane(u);
          }
          by_octets = peeled >= kMinPeeledLanes;
          int lane_u[kSpan], nl = 0;  // the lanes' contacts; the others one at a time
          for (int u = 0; by_octets && u < cnt; ++u) {
            if (lane(u)) lane_u[nl++] = u;
            else store(u, tangential(u));
          }
          for (int v0 = 0; v0 < nl; v0 += 8) {
            const int nv = std::min(8, nl - v0);
            physics::MdOctet o;
            for (int l = 0; l < 8; ++l) {
              if (l >= nv) {
                physics::md_octet_empty(o, l);
                continue;
              }
              const int u = lane_u[v0 + l];
              const physics::NormalResult& nr = NR[u].r;
              const physics::ContactGeom& g = G[u].g;
              const auto& tp = pp_params_[mat[u]].tangential;
              double N = nr.N, a = nr.a;
              if constexpr (thornton) N = nr.N + 2.0 * nr.Nc, a = prep[u];
              physics::md_octet_set(o, l, tp.Gstar, tp.mu, N, nr.dN, a, g.n, g.vt[0] * g.dt, g.vt[1] * g.dt,
                                    S.hist[sel[u]].tangential.md);
            }
            const unsigned done = physics::md_planar_octet(o, (1u << nv) - 1);
            for (int l = 0; l < nv; ++l) {
              const int u = lane_u[v0 + l];
              if (!((done >> l) & 1)) {
                store(u, tangential(u));
                continue;
              }
              physics::ContactForce r;
              r.active = true, r.tang = physics::md_octet_take(o, l, S.hist[sel[u]].tangential.md);
              r.force = r.tang - NR[u].r.N * G[u].g.n;
              store(u, r);
            }
          }
        }
#endif
      if (!by_octets)
        for (int u = 0; u < cnt; ++u) store(u, tangential(u));
    }
  }

  // Rows with a pair or a wall in range (pair_forces, wall_forces), one array per thread (a
  // shared one would have both threads storing into the same cache lines for every contact);
  // the gather ORs them. Cleared before either stage writes it.
  void clear_touch(int t, int nt) {
    row_touch_[size_t(t)].assign(sl_.g_start.size() - 1, 0);
    if (t == 0) touch_team_ = nt;
  }

  // The wall slots: in range when the wall is on and the gap is below range; the law with last
  // step's history where the slot was in range then. A row with one in range is touched.
  void wall_forces(int t, int nt, size_t& active, size_t& over, double& slack) {
    Slots& S = sl_;
    const long m = static_cast<long>(S.w_row.size());
    const size_t nw = spec_.walls.size();
    const double dt = dt_, lim = spec_.max_overlap_fraction, range = range_;
    uint8_t* __restrict Touch = row_touch_[size_t(t)].data();
    for (long k = m * t / nt, ke = m * (t + 1) / nt; k < ke; ++k) {
      const uint32_t row = S.w_row[k], w = S.w_wall[k], p = cur_[row];
      physics::ContactGeom g;
      bool in = p != kDead && wall_on_[w];
      if (in) wall_geometry(p, spec_.walls[w], g.overlap, g.n), in = g.overlap > -range;
      S.w_live[k] = in;
      if (!in) {
        S.w_fc[k] = SlotForce{};
        continue;
      }
      History& h = S.w_hist[k];
      h = *(S.w_old_live[k] ? &S.w_old_hist[k] : &kFreshHistory);
      const double r = st_.radius[p];
      g.Rstar = r;
      g.mstar = st_.mass[p];
      const Vec3 v(st_.vx[p], st_.vy[p], st_.vz[p]), om(st_.wx[p], st_.wy[p], st_.wz[p]);
      const Vec3 vc = -v - (r * om).cross(g.n);
      g.vn = vc.dot(g.n);
      g.vt = vc - g.vn * g.n;
      g.dt = dt;
      g.planar = Dim == 2;
      const physics::ContactForce res =
          Law::compute(pw_params_[st_.material[p] * nw + w], g, h);
      active += res.active;
      over += g.overlap > lim * r;
      slack = std::max(slack, g.overlap - lim * r);
      Touch[row] = 1;
      const Vec3 cvec = g.n.cross(res.tang);
      for (int e = 0; e < Dim; ++e) S.w_fc[k].f[e] = res.force[e];
      if constexpr (Dim == 2) S.w_fc[k].c[0] = cvec[2];
      else for (int e = 0; e < 3; ++e) S.w_fc[k].c[e] = cvec[e];
    }
  }

  // Names the contact whose overlap exceeds the limit (the lowest key of those that do: the
  // same whatever the thread count or the list's history); throws RunError.
  [[noreturn]] void overlap_error(bool walls) const {
    const double lim = spec_.max_overlap_fraction;
    auto fail = [&](double ov, double rmin, uint32_t id, const std::string& other) {
      std::ostringstream m;
      m.precision(6);
      m << "overlap " << ov / rmin << " of the smaller radius between particle id " << id
        << " and " << other << " at step " << step_ << " exceeds stability.max_overlap_fraction = "
        << lim << ": the time step is too large for this contact, or the impact too violent";
      throw RunError(m.str());
    };
    if (walls) {  // the first in store order, then wall order
      for (size_t p = 0; p < st_.size(); ++p) {
        const uint32_t row = row_of_[p];
        for (uint32_t k = sl_.w_start[row]; k < sl_.w_start[row + 1]; ++k) {
          if (!sl_.w_live[k]) continue;
          const uint32_t w = sl_.w_wall[k];
          double ov;
          Vec3 nrm;
          wall_geometry(long(p), spec_.walls[w], ov, nrm);
          if (ov > lim * st_.radius[p])  // the test of wall_forces
            fail(ov, st_.radius[p], st_.id[p], "wall '" + spec_.walls[w].name + "'");
        }
      }
    } else {
      int64_t worst = -1;
      double wov = 0, wr = 0;
      for (size_t s = 0; s < sl_.live.size(); ++s) {
        if (!sl_.live[s]) continue;
        const uint32_t i = cur_[sl_.ri[s]], j = cur_[sl_.rj[s]];
        const double dx = st_.x[j] - st_.x[i], dy = st_.y[j] - st_.y[i], dz = st_.z[j] - st_.z[i];
        const double ri = st_.radius[i], rj = st_.radius[j];
        const double ov = ri + rj - std::sqrt(dx * dx + dy * dy + dz * dz);
        const bool lower = worst < 0 || sl_.a[s] < sl_.a[worst] ||
                           (sl_.a[s] == sl_.a[worst] && sl_.b[s] < sl_.b[worst]);
        if (ov > lim * std::min(ri, rj) && lower) worst = int64_t(s), wov = ov, wr = std::min(ri, rj);
      }
      if (worst >= 0) fail(wov, wr, sl_.a[worst], "particle id " + std::to_string(sl_.b[worst]));
    }
    throw RunError("overlap limit exceeded at step " + std::to_string(step_));
  }

  // A number for a message, to 9 digits; NaN as "NaN", without the sign glibc prints.
  static std::string num(double v) {
    if (std::isnan(v)) return "NaN";
    if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
    std::ostringstream o;
    o.precision(9);
    o << v;
    return o.str();
  }

  // Names the particle's non-finite quantities and prints all four.
  std::string non_finite_message(long p) const {
    struct Q {
      const char* name;
      const char* unit;
      double c[3];
    };
    const Q q[4] = {{"force", "N", {st_.fx[p], st_.fy[p], st_.fz[p]}},
                    {"torque", "N m", {st_.tx[p], st_.ty[p], st_.tz[p]}},
                    {"velocity", "m/s", {st_.vx[p], st_.vy[p], st_.vz[p]}},
                    {"spin", "rad/s", {st_.wx[p], st_.wy[p], st_.wz[p]}}};
    std::vector<std::string> bads;
    std::string bad, values;
    for (const Q& e : q) {
      if (!(std::isfinite(e.c[0]) && std::isfinite(e.c[1]) && std::isfinite(e.c[2]))) bads.push_back(e.name);
      values += std::string(values.empty() ? "" : ", ") + e.name + " (" + num(e.c[0]) + ", " + num(e.c[1]) +
                ", " + num(e.c[2]) + ") " + e.unit;
    }
    for (size_t k = 0; k < bads.size(); ++k)
      bad += (k == 0 ? "" : k + 1 == bads.size() ? " and " : ", ") + bads[k];
    // Every component finite: their sum, the engine's test, overflowed.
    if (bad.empty()) bad = "force, torque, velocity or spin (a sum of them overflows)";
    return "particle id " + std::to_string(st_.id[p]) + " has a non-finite " + bad + " at step " +
           std::to_string(step_) + ": " + values;
  }

  // ---- energy guard ---------------------------------------------------------------------------
  // Kinetic, gravitational (-m g.x) and stored contact energy of the state after a step, over
  // this step's contact lists (valid until the next sort). In fixed chunks of store indices,
  // in parallel, the chunks' sums then added in chunk order: the guard's verdict does not
  // depend on the thread count. (Serial, it was 2% of adhe's step at 2 threads: bench, 2000 steps.)
  struct Energy {
    double kinetic = 0, gravity = 0, contacts = 0;
    double contacts_abs = 0;  // sum of |U| per contact (JKR bonds store negative energy)
    double mechanical() const { return kinetic + gravity + contacts; }
  };
  static constexpr size_t kEnergyChunk = 256;  // store indices a chunk
  Energy energy_now() {
    const size_t n = st_.size(), nc = (n + kEnergyChunk - 1) / kEnergyChunk;
    energy_parts_.resize(nc);
    pool_.run([&](int t, int nt) {
      for (size_t c = nc * size_t(t) / size_t(nt), ce = nc * size_t(t + 1) / size_t(nt); c < ce; ++c)
        energy_parts_[c] = energy_chunk(c * kEnergyChunk, std::min(n, (c + 1) * kEnergyChunk));
    });
    Energy e;
    for (const Energy& q : energy_parts_)
      e.kinetic += q.kinetic, e.gravity += q.gravity, e.contacts += q.contacts, e.contacts_abs += q.contacts_abs;
    return e;
  }
  // Store indices [b, e): their kinetic and gravitational energy, their pairs as i (by store
  // index, then ascending partner id) and their walls (in wall order).
  Energy energy_chunk(size_t b, size_t e_) const {
    Energy e;
    const Vec3 g = spec_.gravity;
    for (size_t p = b; p < e_; ++p) {
      e.kinetic += kinetic_energy(p);
      e.gravity -= st_.mass[p] * (g[0] * st_.x[p] + g[1] * st_.y[p] + g[2] * st_.z[p]);
    }
    const size_t nm = spec_.materials.size(), nw = spec_.walls.size();
    for (size_t p = b; p < e_; ++p) {
      const uint32_t row = row_of_[p];
      for (uint32_t k = sl_.g_start[row]; k < sl_.g_start[row + 1]; ++k) {
        const uint32_t ent = sl_.g_list[k], s = ent >> 1;
        if ((ent & 1) || !sl_.live[s]) continue;
        const uint32_t i = uint32_t(p), j = cur_[sl_.rj[s]];
        physics::ContactGeom g2;
        const Vec3 d(st_.x[j] - st_.x[i], st_.y[j] - st_.y[i], st_.z[j] - st_.z[i]);
        const double ri = st_.radius[i], rj = st_.radius[j];
        g2.overlap = ri + rj - d.norm();
        g2.Rstar = ri * rj / (ri + rj);
        g2.mstar = st_.mass[i] * st_.mass[j] / (st_.mass[i] + st_.mass[j]);
        g2.n = d.normalized(), g2.dt = dt_, g2.planar = Dim == 2;
        const double u = Law::energy(pp_params_[st_.material[i] * nm + st_.material[j]], g2, sl_.hist[s]);
        e.contacts += u, e.contacts_abs += std::abs(u);
      }
      for (uint32_t k = sl_.w_start[row]; k < sl_.w_start[row + 1]; ++k) {
        if (!sl_.w_live[k]) continue;
        const uint32_t w = sl_.w_wall[k];
        physics::ContactGeom g2;
        wall_geometry(long(p), spec_.walls[w], g2.overlap, g2.n);
        g2.Rstar = st_.radius[p], g2.mstar = st_.mass[p], g2.dt = dt_, g2.planar = Dim == 2;
        const double u = Law::energy(pw_params_[st_.material[p] * nw + w], g2, sl_.w_hist[k]);
        e.contacts += u, e.contacts_abs += std::abs(u);
      }
    }
    return e;
  }

  void check_energy() {
    const Energy e = energy_now();
    energy_window_.push_back({step_, e.mechanical(), e.kinetic + e.contacts_abs});
    if (energy_window_.size() > size_t(std::max(spec_.energy_check_window, 1)))
      energy_window_.erase(energy_window_.begin());
    const EnergySample* low = &energy_window_.front();
    double scale = 0;
    for (const auto& s : energy_window_) {
      if (s.mechanical < low->mechanical) low = &s;
      scale = std::max(scale, s.active);
    }
    const double gain = e.mechanical() - low->mechanical;
    if (!(gain > spec_.max_energy_gain_fraction * scale) && std::isfinite(e.mechanical())) return;
    std::ostringstream m;
    if (!std::isfinite(e.mechanical())) {  // name the particle (lowest id) or the contacts
      m.precision(9);
      m << "mechanical energy is not finite at step " << step_ << " (kinetic " << num(e.kinetic)
        << " J, gravitational " << num(e.gravity) << " J, contact " << num(e.contacts) << " J)";
      size_t bad = st_.size();
      for (size_t p = 0; p < st_.size(); ++p)
        if (!std::isfinite(kinetic_energy(p)) && (bad == st_.size() || st_.id[p] < st_.id[bad])) bad = p;
      if (bad < st_.size())
        m << ": particle id " << st_.id[bad] << " has velocity (" << num(st_.vx[bad]) << ", "
          << num(st_.vy[bad]) << ", " << num(st_.vz[bad]) << ") m/s and spin (" << num(st_.wx[bad]) << ", "
          << num(st_.wy[bad]) << ", " << num(st_.wz[bad]) << ") rad/s";
      throw RunError(m.str());
    }
    size_t fast = 0;  // the fastest particle, to name one
    double v2max = -1;
    for (size_t p = 0; p < st_.size(); ++p) {
      const double v2 = st_.vx[p] * st_.vx[p] + st_.vy[p] * st_.vy[p] + st_.vz[p] * st_.vz[p];
      if (v2 > v2max) v2max = v2, fast = p;
    }
    m.precision(6);
    m << "mechanical energy (kinetic + gravitational + contact) rose by " << gain << " J = "
      << (scale > 0 ? gain / scale : 0.0) << " x the active energy " << scale << " J between step "
      << low->step << " and step " << step_ << " with no source (stability.max_energy_gain_fraction = "
      << spec_.max_energy_gain_fraction << ")";
    if (st_.size() > 0)
      m << "; fastest particle id " << st_.id[fast] << " at " << std::sqrt(v2max) << " m/s";
    m << " -- the time step is too large for these contacts";
    throw RunError(m.str());
  }


  // ---- 5+6. gather and integrate (paper eq. 1-4, central differences as in TRUBAL) --------
  // v^{n+1/2} = [v^{n-1/2}(1 - c dt/2) + (F/m) dt] / (1 + c dt/2), x^{n+1} = x^n + v^{n+1/2} dt;
  // c = damping (1/s) or beta/m (Absolute); likewise for spin with I.
  // Before the step's parallel region: what the passes need (prepare_motion); inside it, each
  // thread's share of both passes (move_particles); after it, the threads' results merged and
  // checked (finish_motion).
  struct alignas(64) TeamResult {  // per thread, a cache line apart
    long bad_force;                // first particle with a non-finite force in its chunks
    IntegrateAcc acc;
    size_t ap, aw, over_p, over_w;  // contacts active and past the overlap limit: pairs, walls
    double slack;                   // max over contacts in range of overlap - limit (m)
  };
  struct MotionSetup {
    bool check_inert;
    ScanGrid SG;
  };
  MotionSetup prepare_motion() {
    const long n = static_cast<long>(st_.size());
    // Quasi-2D: the passes write only the in-plane fields. f_z, t_x, t_y are zero (as
    // load_particles sets them; after particles_mut finish_motion zeroes them); v_z, w_x, w_y
    // are not integrated, so they stay finite once checked (check_inert, after particles_mut).
    // Nothing here changes the state: a step stopped by the overlap limit leaves it as it was.
    const bool check_inert = Dim == 2 && !planar_clean_;
    // The next step's sort scan (scan_cell) on the new positions, while they are in registers.
    cell_new_.resize(n);
    team_.resize(size_t(pool_.size()));
    return {check_inert, scan_grid(nb_valid_, cells_valid_ && cell_.size() == size_t(n))};
  }

  // Both passes in the chunks of split_work (whole pairs, for the two-lane kernels), each
  // thread's share the same contiguous run in both (ChunkQueue: the rest stolen by a thread
  // done with its own); min, | and max are exact in any order. Results in team_ (no lock: a
  // critical section's hand-over between cores cost more than the merge).
  void move_particles(int t, int nt, const MotionSetup& M) {
    const long n = static_cast<long>(st_.size());
    constexpr double inf = std::numeric_limits<double>::infinity();
    auto chunk = [this](long c, long& b, long& e) { b = move_chunk_[size_t(c)], e = move_chunk_[size_t(c) + 1]; };
    // Pass 1: forces and torques. All are checked before any particle moves, so a
    // non-finite force leaves the particles as the last completed step left them.
    long bf = n;
    for (long c = gather_queue_.next(t), b, e; c >= 0; c = gather_queue_.next(t))
      chunk(c, b, e), bf = std::min(bf, gather_block(b, e));
    team_[size_t(t)].bad_force = bf;
    bar_.wait(nt);
    if (t == 0) gather_end_ = Clock::now();  // every thread's gather is in
    long bad_force = n;  // the same for every thread
    for (int u = 0; u < nt; ++u) bad_force = std::min(bad_force, team_[size_t(u)].bad_force);
    // Pass 2: integrate and scan.
    IntegrateAcc A{n, n, 0, 0.0, {inf, inf, inf}, 0.0};
    if (bad_force == n)
      for (long c = integrate_queue_.next(t), b, e; c >= 0; c = integrate_queue_.next(t))
        chunk(c, b, e), integrate_block(b, e, M.SG, M.check_inert, A);
    team_[size_t(t)].acc = A;
  }

  void finish_motion(int nt, const MotionSetup& M) {
    const long n = static_cast<long>(st_.size());
    pos_lo_valid_ = false;  // pass 2 moved particles even if it then throws
    // The passes read and write none of these in quasi-2D (f_z, t_x, t_y; zero after
    // particles_mut may have set them).
    if (M.check_inert)
      for (auto* f : {&st_.fz, &st_.tx, &st_.ty}) std::fill(f->begin(), f->end(), 0.0);
    constexpr double inf = std::numeric_limits<double>::infinity();
    long bad_force = n;
    IntegrateAcc A{n, n, 0, 0.0, {inf, inf, inf}, 0.0};
    for (int u = 0; u < nt; ++u) {
      const TeamResult& r = team_[size_t(u)];
      bad_force = std::min(bad_force, r.bad_force);
      A.bad = std::min(A.bad, r.acc.bad), A.sbad = std::min(A.sbad, r.acc.sbad);
      A.changed |= r.acc.changed, A.d2 = std::max(A.d2, r.acc.d2);
      for (int d = 0; d < 3; ++d) A.lo[d] = std::min(A.lo[d], r.acc.lo[d]);
    }
    if (bad_force == n && A.bad == n) {
      scan_ = {true, A.changed, A.sbad, A.d2}, planar_clean_ = true;
      for (int d = 0; d < 3; ++d) pos_lo_[d] = A.lo[d];
      pos_lo_valid_ = true;
    }
    if (bad_force < n) {
      const std::string msg = non_finite_message(bad_force);
      // The failed step's forces are not kept: no output may hold a non-finite value.
      for (auto* f : {&st_.fx, &st_.fy, &st_.fz, &st_.tx, &st_.ty, &st_.tz})
        std::fill(f->begin(), f->end(), 0.0);
      throw RunError(msg);
    }
    if (A.bad < n) throw RunError(non_finite_message(A.bad));
  }

  // Pass 1 on the store indices [b, e): each particle's force and torque. Returns the first
  // one that is not finite, else the store size. Restrict pointers local to this function
  // (an OpenMP region's shared ones lose it): the double stores could otherwise alias anything
  // the loop reads through this.
  long gather_block(long b, long e) {
    const long n = static_cast<long>(st_.size());
    const uint32_t* __restrict gs = sl_.g_start.data();
    const uint32_t* __restrict gl = sl_.g_list.data();
    const SlotForce* __restrict sfc = sl_.fc.data();
    const uint8_t* __restrict live = sl_.live.data();
    // In 3D a slot out of range is read as this +0: its own fc is stale and, in a large store,
    // out of cache (the 500,000 gas: gather + integrate 34.4 -> 28.6-30.1 ns a particle-step).
    // It is selected by a mask, not a branch (which mispredicts: 58% of a settled bed's slots
    // are live): the 5,000 bed's gather 43 -> 26 ns a particle-step at 1 thread. The mask is
    // hidden from the optimiser: seeing a select between two addresses, GCC had turned it back
    // into a branch on live[s] (the 5,000 bed's gather was 50-55 ns again, 26-31 with it hidden).
    static constexpr SlotForce zero_fc{};
    auto slot_fc = [&](uint32_t s) -> const SlotForce* {
      if constexpr (Dim == 2) return sfc + s;
      const uintptr_t at = reinterpret_cast<uintptr_t>(sfc + s), z = reinterpret_cast<uintptr_t>(&zero_fc);
      uintptr_t mask = uintptr_t(0) - uintptr_t(live[s] != 0);
#if defined(__GNUC__)
      asm("" : "+r"(mask));
#endif
      return reinterpret_cast<const SlotForce*>(z ^ ((z ^ at) & mask));
    };
    const int tn = touch_team_;
    const bool far = Dim == 3 && size_t(n) >= spec_.far_prefetch_particles;
    const uint8_t* __restrict touch0 = row_touch_[0].data();
    const uint8_t* __restrict touch1 = row_touch_[tn > 1 ? 1 : 0].data();
    const double* __restrict mass = st_.mass.data();
    const double* __restrict radius = st_.radius.data();
    const uint32_t* __restrict row_of = row_of_.data();
    const uint32_t* __restrict wstart = sl_.w_start.data();
    const SlotForce* __restrict wfc = sl_.w_fc.data();
    double* __restrict fo[3] = {st_.fx.data(), st_.fy.data(), st_.fz.data()};
    double* __restrict to[3] = {st_.tx.data(), st_.ty.data(), st_.tz.data()};
    const double g[3] = {spec_.gravity[0], spec_.gravity[1], spec_.gravity[2]};
    long bad = n;
#if defined(__SSE2__)
    const __m128d g0 = _mm_set1_pd(g[0]), g1 = _mm_set1_pd(g[1]), zero = _mm_setzero_pd();
#endif
    for (long p = b; p < e; ++p) {
#if defined(__SSE2__)
      // Quasi-2D: two particles without a contact (no pair in range, no wall: most of them
      // late in the discharge) in two lanes, F = m g + 0 and T = +0 as below.
      if constexpr (Dim == 2) {
        if (p + 1 < e) {
          const uint32_t r0 = row_of[p], r1 = row_of[p + 1];
          bool busy = (touch0[r0] | touch1[r0] | touch0[r1] | touch1[r1]) != 0;
          for (int u = 2; u < tn; ++u) busy |= (row_touch_[size_t(u)][r0] | row_touch_[size_t(u)][r1]) != 0;
          if (!busy) {
            const __m128d m = _mm_loadu_pd(mass + p);
            const __m128d fx = _mm_add_pd(_mm_mul_pd(m, g0), zero), fy = _mm_add_pd(_mm_mul_pd(m, g1), zero);
            _mm_storeu_pd(fo[0] + p, fx), _mm_storeu_pd(fo[1] + p, fy), _mm_storeu_pd(to[2] + p, zero);
            const int fin = finite_lanes(_mm_add_pd(_mm_add_pd(fx, fy), zero));
            if (fin != 3) bad = std::min(bad, (fin & 1) ? p + 1 : p);
            ++p;  // and the loop's ++p
            continue;
          }
        }
      }
#endif
      const double m = mass[p], r = radius[p];
      // Quasi-2D: forces lie in the plane and torques along z, so only those are summed
      // (F[2] and T[0..1] stay 0).
      double F[3] = {m * g[0] + 0.0, m * g[1] + 0.0, Dim == 3 ? m * g[2] + 0.0 : 0.0}, T[3] = {0, 0, 0};
      constexpr int f0 = 0, f1 = Dim, t0 = Dim == 2 ? 2 : 0;
      // Pairs in ascending partner id, branch-free: a slot out of range adds +0 (its fc in
      // quasi-2D, zero_fc in 3D, where its fc is stale), and adding +-0 changes no sum
      // here (F and T start from m g + 0 and 0, never -0, and a sum is -0 only if both terms
      // are), so a row without a pair or wall in range skips them all (half the particles early
      // in the discharge, 98% late). j's side adds -f, negated by its sign bit (exact).
      const uint32_t row = row_of[p];
      if constexpr (Dim == 3)
        if (far) {  // a later row's entries, then its slots' forces (touch0, touch1 only: a hint)
          // Every slot's, in range or not: the address then waits on no load of live[s]; and
          // both of its lines, since a 48-byte SlotForce straddles two in half the slots (the
          // 500,000 bed at 2 threads: gather 34.7 -> 27.2 ns a particle-step; in another
          // interleaved pair, both lines of the slots in range only: 28.3 against 24.9).
          if (p + 2 * kGatherAhead < e) __builtin_prefetch(gl + gs[row_of[p + 2 * kGatherAhead]]);
          if (p + kGatherAhead < e) {
            const uint32_t q = row_of[p + kGatherAhead];
            if (touch0[q] | touch1[q])
              for (uint32_t k = gs[q]; k < gs[q + 1]; ++k) {
                const char* a = reinterpret_cast<const char*>(sfc + (gl[k] >> 1));
                __builtin_prefetch(a), __builtin_prefetch(a + sizeof(SlotForce) - 1);
              }
          }
        }
      bool any = touch0[row] | touch1[row];
      for (int u = 2; u < tn; ++u) any |= row_touch_[size_t(u)][row] != 0;
      if (any) {
#if defined(__SSE2__)
        if constexpr (Dim == 2) {  // (f_x, f_y) in the two lanes: the same two sums
          const __m128d sign[2] = {_mm_setzero_pd(), _mm_set1_pd(-0.0)};
          __m128d Fv = _mm_set_pd(F[1], F[0]);
          for (uint32_t k = gs[row]; k < gs[row + 1]; ++k) {
            const uint32_t ent = gl[k];
            const SlotForce& sf = sfc[ent >> 1];
            Fv = _mm_add_pd(Fv, _mm_xor_pd(_mm_loadu_pd(sf.f), sign[ent & 1]));
            T[2] += r * sf.c[0];
          }
          F[0] = _mm_cvtsd_f64(Fv), F[1] = _mm_cvtsd_f64(_mm_unpackhi_pd(Fv, Fv));
        } else
#endif
          for (uint32_t k = gs[row]; k < gs[row + 1]; ++k) {
            const uint32_t ent = gl[k], s = ent >> 1;
            const SlotForce& sf = *slot_fc(s);
            const uint64_t neg = uint64_t(ent & 1) << 63;
            for (int c = f0; c < f1; ++c)
              F[c] += std::bit_cast<double>(std::bit_cast<uint64_t>(sf.f[c]) ^ neg);
            for (int c = t0; c < 3; ++c) T[c] += r * sf.c[c - t0];
          }
        // Then the walls, in wall order (out of range: +0).
        for (uint32_t k = wstart[row]; k < wstart[row + 1]; ++k) {
          for (int c = f0; c < f1; ++c) F[c] += wfc[k].f[c];
          for (int c = t0; c < 3; ++c) T[c] += r * wfc[k].c[c - t0];
        }
      }
      for (int c = f0; c < f1; ++c) fo[c][p] = F[c];
      for (int c = t0; c < 3; ++c) to[c][p] = T[c];
      // In quasi-2D the zero terms would change neither the sum's value nor its finiteness.
      const double sum = Dim == 3 ? F[0] + F[1] + F[2] + T[0] + T[1] + T[2] : F[0] + F[1] + T[2];
      if (!std::isfinite(sum)) bad = std::min(bad, p);
    }
    return bad;
  }

  // Pass 2 on the store indices [b, e) (engine/integrate.hpp).
  void integrate_block(long b, long e, const ScanGrid& SG, bool check_inert, IntegrateAcc& A) {
    MotionFields M;
    for (int d = 0; d < 3; ++d) M.f[d] = nullptr, M.t[d] = nullptr;
    M.mass = st_.mass.data(), M.inertia = st_.inertia.data();
    M.f[0] = st_.fx.data(), M.f[1] = st_.fy.data(), M.f[2] = st_.fz.data();
    M.t[0] = st_.tx.data(), M.t[1] = st_.ty.data(), M.t[2] = st_.tz.data();
    M.v[0] = st_.vx.data(), M.v[1] = st_.vy.data(), M.v[2] = st_.vz.data();
    M.w[0] = st_.wx.data(), M.w[1] = st_.wy.data(), M.w[2] = st_.wz.data();
    M.x[0] = st_.x.data(), M.x[1] = st_.y.data(), M.x[2] = st_.z.data();
    const MotionParams P{dt_, spec_.damping, spec_.damping_kind == DampingKind::Absolute};
    granaria::integrate_block<Dim>(M, P, SG, b, e, check_inert, A);
  }

  void step_once() {
    auto t0 = Clock::now();
    sort_by_cell();
    times_.sort += secs(t0);

    t0 = Clock::now();
    sl_.rotate_buffers();
    rebuilt_ = stash_.consumed = wall_stash_.consumed = false;
    pairs_ran_ = backed_up_ = false;
    try {
      forces_and_motion(t0);
    } catch (const RunError&) {
      // Leave the state of the last completed step (particles untouched: every guard but the
      // one for a non-finite velocity throws before integrating), with its contact lists, for
      // the diagnostic checkpoint. After a rebuild that is the old slots (or the imported
      // list): the new ones lack the pairs that moved out of reach; the next step builds again
      // from them. Without, the history copied before the pair loop, if the overlap bound did
      // not clear the step; if it did, the history is the failed step's (history_advanced_,
      // kept until an import replaces it).
      if (rebuilt_) {
        sl_ = std::move(prev_sl_);
        nb_valid_ = false;
        for (Stash* st : {&stash_, &wall_stash_}) st->valid = st->consumed;
      } else if (backed_up_) {
        sl_.hist.swap(sl_.old_hist);
      } else {
        history_advanced_ = history_advanced_ || pairs_ran_;
      }
      sl_.rotate_buffers();
      cells_valid_ = false;
      split_.valid = false;
      throw;
    }
    if (rebuilt_) {
      spare_ = std::move(prev_sl_);
      prev_sl_ = Slots{};
      for (Stash* st : {&stash_, &wall_stash_})
        if (st->consumed) st->a.clear(), st->b.clear(), st->hist.clear();
    }
    ++step_;
    time_ = static_cast<double>(step_) * dt_;
    // Every interval steps, and right away when there is no baseline (start, after a reset).
    if (spec_.max_energy_gain_fraction > 0 && spec_.energy_check_interval > 0 &&
        (step_ % spec_.energy_check_interval == 0 || energy_window_.empty())) {
      const auto t0 = Clock::now();
      check_energy();
      times_.energy_check += secs(t0);
    }
  }

  // Every overlap at this step's positions is at most its value at the last step's plus the
  // two spheres' steps |v dt| (a wall's: plus one; walls are fixed, and distances to a plane or
  // a plate change by at most the step). So no contact can pass max_overlap_fraction if
  // slack + 2 step < 0, slack = the last step's largest overlap - limit over its contacts in
  // range, and -limit of the smallest sphere for the pairs out of range then. The margin
  // covers the rounding: 1e-9 of the step and of the smallest radius, and 16 ulp of the
  // largest coordinate of the domain (a stored step x + v dt - x differs from v dt by up to
  // half an ulp of x).
  bool overlap_bound_clears() const {
    const double margin = 1e-9 * rmin_ + 16.0 * std::numeric_limits<double>::epsilon() * coord_max_;
    return bound_valid_ && bound_slack_ + 2.0 * std::sqrt(bound_step2_) * (1.0 + 1e-9) + margin < 0.0;
  }

  void forces_and_motion(Clock::time_point t0) {
    detect();
    times_.detect += secs(t0);
    // The pair loop advances the contacts' history in place. If this step fails, the last
    // completed step's history is still there: after a rebuild in the old slots (prev_sl_),
    // and where the overlap bound clears the step in hist itself, since only the overlap
    // guard stops a step before the gather (a non-finite force, in the gather, then leaves it
    // advanced: history_advanced_). Otherwise it is copied first (old_hist).
    const bool clears = overlap_bound_clears();
    if (!bound_valid_) {  // the first step, after particles_mut, a wall switched on or a failed step
      rmin_ = std::numeric_limits<double>::infinity();
      for (double r : st_.radius) rmin_ = std::min(rmin_, r);
      coord_max_ = 0;
      for (int d = 0; d < 3; ++d) coord_max_ = std::max({coord_max_, std::abs(spec_.lo[d]), std::abs(spec_.hi[d])});
    }
    bound_valid_ = false;  // until this step completes
    backed_up_ = !rebuilt_ && !clears;
    if (backed_up_) {
      sl_.old_hist.resize(sl_.hist.size());
      std::copy(sl_.hist.begin(), sl_.hist.end(), sl_.old_hist.begin());
      ++times_.history_copies;
    }
    pairs_ran_ = true;

    // Forces, then gather and integration, in one parallel region (team.hpp: our barriers,
    // and no region for a team of one).
    t0 = Clock::now();
    const int threads = pool_.size();
    row_touch_.resize(size_t(threads));
    split_work(threads);
    const MotionSetup M = prepare_motion();
    std::atomic<size_t> over_all{0};
    Clock::time_point t1;
    int team = 1;
    pool_.run([&](int t, int nt) {
      TeamResult& R = team_[size_t(t)];
      R.ap = R.aw = R.over_p = R.over_w = 0;
      R.slack = -std::numeric_limits<double>::infinity();
      // The walls first, split evenly by slot: their contacts are not (thread 1's half took
      // 1.5-2x thread 0's time on the hard bench), and the pair loop's stealing then evens
      // that out before the barrier.
      clear_touch(t, nt);
      wall_forces(t, nt, R.aw, R.over_w, R.slack);
      pair_forces(t, R.ap, R.over_p, R.slack);
      if (R.over_p + R.over_w > 0) over_all.fetch_add(R.over_p + R.over_w, std::memory_order_relaxed);
      // Every force is in before the gather reads it; a contact past the overlap limit stops
      // the step here, before any particle moves.
      bar_.wait(nt);
      if (t == 0) t1 = Clock::now(), team = nt;
      if (over_all.load(std::memory_order_relaxed) == 0) move_particles(t, nt, M);
    });
    size_t ap = 0, aw = 0, over_p = 0, over_w = 0;
    double slack = -spec_.max_overlap_fraction * rmin_;  // the pairs out of range (see above)
    for (int u = 0; u < team; ++u) {
      const TeamResult& R = team_[size_t(u)];
      ap += R.ap, aw += R.aw, over_p += R.over_p, over_w += R.over_w, slack = std::max(slack, R.slack);
    }
    assert(!clears || over_p + over_w == 0);  // the overlap bound is sound
    slot_cur_valid_ = true;  // pair_forces refreshed ci, cj
    active_pairs_ = ap, active_walls_ = aw;
    if (over_p > 0) overlap_error(false);
    if (over_w > 0) overlap_error(true);
    times_.forces += std::chrono::duration<double>(t1 - t0).count();
    times_.gather += std::chrono::duration<double>(gather_end_ - t1).count();
    finish_motion(team, M);
    times_.integrate += secs(gather_end_);
    double step2 = 0;
    for (int u = 0; u < team; ++u) step2 = std::max(step2, team_[size_t(u)].acc.step2);
    bound_slack_ = slack, bound_step2_ = step2, bound_valid_ = true;
    // The copy's buffer is kept through a run of steps that copy, and freed by the first that
    // does not.
    if (!backed_up_ && !sl_.old_hist.empty()) std::vector<History>().swap(sl_.old_hist);
  }

  SceneSpec spec_;
  ParticleStore st_;
  double dt_ = 0, time_ = 0;
  uint64_t step_ = 0;
  std::vector<Params> pp_params_, pw_params_;
  std::vector<char> wall_on_;
  // grid
  long ncell_[3] = {1, 1, 1};
  int ax_[3] = {0, 1, 2};      // the cells' axes, fastest first (setup_grid)
  long stride_[3] = {1, 1, 1};  // cell = sum of stride_[d] x the cell coordinate along d
  double inv_cell_[3] = {1, 1, 1};
  double range_ = 0;
  double rmax_ = 0;
  // neighbour list (detect, build_neighbours)
  double skin_ = 0;                      // m; 0: rebuilt whenever a particle moved
  Slots sl_;                             // its pairs
  // An imported contact list (keys a < b for pairs; particle id, wall for walls), until the
  // next build carries it into the slots; consumed: by this step's build (a failed step
  // restores it).
  struct Stash {
    std::vector<uint32_t> a, b;
    std::vector<History> hist;
    bool valid = false, consumed = false;
  };
  Stash stash_, wall_stash_;
  Slots prev_sl_;              // the slots before this step's rebuild, until it completes
  Slots spare_;                // then their buffers, for the next rebuild
  bool rebuilt_ = false;       // this step rebuilt the list
  std::vector<std::vector<uint32_t>> nb_tl_;  // per-thread build buffers
  std::vector<std::vector<uint32_t>> row_cnt_;  // per thread, by row: its slots' entries, then its first
  std::vector<double> x0_, y0_, z0_;     // by row: positions at the build
  std::vector<std::vector<uint8_t>> row_touch_;  // per thread, by row: a pair or wall in range this step
  int touch_team_ = 1;                   // threads that filled row_touch_ this step
  // The pair loop's shares (first block, first chunk per thread) and chunks (first block).
  std::vector<long> share_blk_, share_chunk_, pair_chunk_;
  std::vector<long> move_share_, move_chunk_;  // the particles': first chunk, chunks' first index
  ChunkQueue pair_queue_, gather_queue_, integrate_queue_;
  struct Split {  // what the shares were computed for
    bool valid = false;
    long nb = 0, n = 0;
    int nt = 0;
    uint64_t step = 0;
  } split_;
  std::vector<TeamResult> team_;  // the forces region's results per thread
  struct alignas(64) ScanPart {    // the sort's own scan, per thread
    long bad;
    int changed;
    double d2max;
  };
  std::vector<ScanPart> scan_parts_;
  Team pool_;                     // the step's parallel work (team.hpp)
  SpinBarrier bar_;               // the barrier inside its bodies (one body at a time)
  std::vector<uint32_t> row_of_, row_tmp_;  // by store index: the particle's row
  std::vector<uint32_t> cur_;            // by row: store index now (kDead if removed)
  double max_disp2_ = 0;                 // this step's largest squared displacement since the build
  bool nb_valid_ = false, cur_valid_ = false;
  // The overlap bound (overlap_bound_clears): the last completed step's largest overlap -
  // limit (m, with the pairs out of range), its largest squared step |v dt|^2, the smallest
  // radius (recomputed when the bound was not valid; removals only raise the true one).
  double bound_slack_ = 0, bound_step2_ = 0, rmin_ = 0, coord_max_ = 0;  // coord_max_: of the domain
  bool bound_valid_ = false;     // since the last completed step, no particles_mut, no wall switched on
  bool backed_up_ = false;       // this step copied the history to old_hist first
  bool pairs_ran_ = false;       // this step's pair loop started
  bool history_advanced_ = false;  // a failed step left the contacts' history advanced (until an import)
  bool slot_cur_valid_ = false;          // the slots' ci, cj are cur_ of their rows
  bool planar_clean_ = false;            // quasi-2D: f_z, t_x, t_y zero, v_z, w_x, w_y finite
  double pos_lo_[3] = {0, 0, 0};         // position_lower_bound, per axis (the first Dim)
  bool pos_lo_valid_ = false;            // since the last integration (not after particles_mut)
  struct Scan {  // the sort's scan (scan_cell) of the positions now, done by the integration
    bool valid = false;
    int changed = 0;
    long bad = 0;
    double d2max = 0;
  } scan_;
  std::vector<uint32_t> cell_, cell_new_, cell_start_, perm_;
  // resort_few's movers (old index, place among the old indices, new index), their order by
  // (new cell, old index), and the runs it permutes.
  std::vector<long> few_a_, few_B_, few_Bs_, few_pos_;
  std::vector<size_t> few_order_;
  std::vector<std::pair<size_t, size_t>> runs_few_;
  std::vector<uint32_t> cell_hist_;      // sort: per thread block, per cell (counts, then slots)
  std::vector<char> unsorted_;           // sort: per thread block, out of cell order
  std::vector<uint32_t> cell_walls_start_, cell_walls_;  // per cell: walls within reach
  std::vector<uint32_t> wall_cells_;     // the cells with a wall within reach, ascending
  bool cells_valid_ = false;
  size_t active_pairs_ = 0, active_walls_ = 0;
  PhaseTimes times_;
  std::vector<Energy> energy_parts_;  // energy_now's chunk sums
  Clock::time_point gather_end_;  // set by thread 0 between the two passes of move_particles
  struct EnergySample {
    uint64_t step;
    double mechanical, active;  // E, and kinetic + sum of |contact energy|
  };
  std::vector<EnergySample> energy_window_;  // the last energy_check_window checks
};

}  // namespace granaria
