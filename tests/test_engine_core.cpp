// Engine invariants: cell-pair detection equals brute force, the sort moves every field,
// history follows ids across re-sorts, results are bit-identical for any thread count.
#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <set>
#include <stdexcept>

#include "engine/errors.hpp"
#include "engine/history_map.hpp"
#include "engine/simulation.hpp"
#include "io/config.hpp"

using namespace granaria;

namespace {

// Table 2 diameters (mm): the paper's 3:1 size ratio.
const double kDiam[5] = {0.9358e-3, 0.7802e-3, 0.6236e-3, 0.4680e-3, 0.3122e-3};

physics::Material hard() { return {"hard", 2650, 7e10, 0.25, 0.35, 0.0}; }

// Random polydisperse particles in a domain whose length is a whole number of cells, some
// placed exactly on cell boundaries and on the domain faces.
SceneSpec random_scene(int dim, int n, uint64_t seed) {
  SceneSpec s;
  s.dim = dim;
  s.gravity = Vec3::Zero();
  s.materials = {hard()};
  s.dt = 1e-12;
  s.overlap_tolerance = 10.0;  // allow any overlap: we test detection, not packing
  s.max_overlap_fraction = 1e3;
  const double cell = kDiam[0];  // cell size = largest diameter for Hertz
  const int nc = 12;
  s.lo = Vec3::Zero();
  s.hi = Vec3(nc * cell, nc * cell, dim == 3 ? nc * cell : 1.0);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, nc * cell);
  std::uniform_int_distribution<int> cls(0, 4), face(0, nc);
  for (int k = 0; k < n; ++k) {
    ParticleSpec p;
    for (int d = 0; d < dim; ++d) p.x[d] = u(rng);
    if (k % 5 == 0) p.x[k % dim] = face(rng) * cell;  // exactly on a cell boundary or a face
    else if (k % 17 == 0) p.x[0] = s.hi[0];           // on the upper domain face
    p.radius = 0.5 * kDiam[cls(rng)];
    s.particles.push_back(p);
  }
  return s;
}

std::set<std::pair<uint32_t, uint32_t>> brute_force_pairs(const SceneSpec& s) {
  std::set<std::pair<uint32_t, uint32_t>> out;
  for (size_t a = 0; a < s.particles.size(); ++a)
    for (size_t b = a + 1; b < s.particles.size(); ++b) {
      Vec3 d = s.particles[b].x - s.particles[a].x;
      if (s.dim == 2) d[2] = 0;
      const double rr = s.particles[a].radius + s.particles[b].radius;
      if (d.squaredNorm() < rr * rr) out.insert({uint32_t(a), uint32_t(b)});
    }
  return out;
}

// skin: contact.neighbour_skin_fraction (0: the list rebuilt whenever a particle moved; > 0:
// reaching further, rebuilt less often; its build reaches 1 or, for the large skin, 2 cells out).
void expect_detection_matches_brute_force(int dim, double skin) {
  for (uint64_t seed = 1; seed <= 4; ++seed) {
    SceneSpec s = random_scene(dim, dim == 2 ? 900 : 2500, seed);
    s.neighbour_skin_fraction = skin;
    auto sim = make_simulation(s);
    sim->run(1, {});
    const ContactState c = sim->export_contacts(false);
    std::set<std::pair<uint32_t, uint32_t>> found;
    for (size_t k = 0; k < c.a.size(); ++k) found.insert({c.a[k], c.b[k]});
    EXPECT_EQ(found.size(), c.a.size()) << "a pair was listed twice";
    const auto expected = brute_force_pairs(s);
    EXPECT_GT(expected.size(), 100u);
    EXPECT_EQ(found, expected) << "seed " << seed << ", skin " << skin;
    EXPECT_EQ(sim->pair_contact_count(), expected.size());
  }
}

}  // namespace

TEST(Detection, CellPairsEqualBruteForce2D) {
  for (double skin : {0.0, 0.2, 3.0}) expect_detection_matches_brute_force(2, skin);
}
TEST(Detection, CellPairsEqualBruteForce3D) {
  for (double skin : {0.0, 0.2, 3.0}) expect_detection_matches_brute_force(3, skin);
}

namespace {
// A box of moving, colliding spheres (no initial overlap) under gravity, walls on every side.
SceneSpec moving_box(int dim, double spacing = 1.05) {
  SceneSpec s;
  s.dim = dim;
  s.materials = {hard()};
  s.tangential_law = "mindlin_deresiewicz";
  const int m = dim == 2 ? 30 : 8;  // spheres per side
  const double h = spacing * kDiam[0], L = m * h;
  s.lo = Vec3::Zero();
  s.hi = Vec3(L, L, dim == 3 ? L : 1.0);
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> jit(-0.02 * h, 0.02 * h), vel(-5.0, 5.0);
  std::uniform_int_distribution<int> cls(0, 1);  // the two largest classes: frequent collisions
  for (int k = 0; k < (dim == 2 ? m * m : m * m * m); ++k) {
    ParticleSpec p;
    const int ix[3] = {k % m, (k / m) % m, k / (m * m)};
    for (int d = 0; d < dim; ++d) p.x[d] = (ix[d] + 0.5) * h + jit(rng), p.v[d] = vel(rng);
    p.radius = 0.5 * kDiam[cls(rng)];
    s.particles.push_back(p);
  }
  for (int d = 0; d < dim; ++d)
    for (int side = 0; side < 2; ++side) {
      WallSpec w;
      w.point = Vec3::Zero();
      w.point[d] = side ? L : 0.0;
      w.normal = Vec3::Zero();
      w.normal[d] = side ? -1.0 : 1.0;
      s.walls.push_back(w);
    }
  s.dt = 0.2 * rayleigh_time_step(s);
  return s;
}

// jkr: adhesive spheres (the detection range reaches past contact); removal: every 7th
// particle is removed half way, as the discharge recorder does.
std::string moving_box_digest(int dim, double skin, int threads, uint64_t steps, bool jkr = false,
                              bool removal = false) {
  omp_set_num_threads(threads);
  SceneSpec s = moving_box(dim);
  s.neighbour_skin_fraction = skin;
  if (jkr) s.normal_law = "jkr", s.tangential_law = "thornton_adhesive", s.materials[0].surface_energy = 0.5;
  auto sim = make_simulation(s);
  double contact_steps = 0, wall_steps = 0;  // the collisions exercise the detection
  auto count = [&](const Simulation& m) {
    return contact_steps += m.pair_contact_count(), wall_steps += m.wall_contact_count(), true;
  };
  if (removal) {
    sim->run(steps / 2, count);
    std::vector<char> keep(sim->particles().size(), 1);
    for (size_t k = 0; k < keep.size(); ++k) keep[k] = sim->particles().id[k] % 7 != 0;
    sim->remove_particles(keep);
    sim->run(steps - steps / 2, count);
  } else {
    sim->run(steps, count);
  }
  EXPECT_GT(contact_steps, 0.01 * double(steps * s.particles.size()));
  EXPECT_GT(wall_steps, 0.2 * double(steps));  // the wall slots too
  if (skin > 0) {
    EXPECT_GT(sim->phase_times().neighbour_builds, skin < 0.1 ? 20u : 1u);
  }
  omp_set_num_threads(2);
  return state_digest(*sim);
}
}  // namespace

// The neighbour list changes how pairs are found, not which: every skin (rebuilt every few
// steps at 0.02, rarely at 1.0) gives the bits of skin 0 (rebuilt every step), at 1 and 2 threads.
TEST(Detection, NeighbourListGivesTheSameBitsForAnySkin) {
  for (int dim : {2, 3}) {
    const uint64_t steps = dim == 2 ? 5000 : 1500;
    const std::string ref = moving_box_digest(dim, 0.0, 1, steps);
    for (auto [skin, threads] : {std::pair{0.02, 2}, {0.2, 1}, {1.0, 2}})
      EXPECT_EQ(moving_box_digest(dim, skin, threads, steps), ref)
          << dim << "D, skin " << skin << ", " << threads << " thread(s)";
  }
  // 2D with JKR + Thornton (detection range > 0) and with particles removed mid-run.
  for (auto [jkr, removal] : {std::pair{true, false}, {false, true}}) {
    const std::string ref = moving_box_digest(2, 0.0, 1, 3000, jkr, removal);
    for (double skin : {0.02, 0.2})
      EXPECT_EQ(moving_box_digest(2, skin, 2, 3000, jkr, removal), ref)
          << (jkr ? "jkr" : "removal") << ", skin " << skin;
  }
}

// 3D cells are ordered with the axis of most cells slowest (setup_grid). The pairs found
// equal brute force in boxes long along x, y and z (each order, with the tie a cube keeps), and
// the 3D silo (29 x 315 x 4 cells: x, z, y) steps to the same bits in either order, at 1 and 2
// threads.
TEST(Detection, CellOrderChangesNoBit) {
  struct Box {
    double lx, ly, lz;
    const char* order;
  };
  for (const Box b : {Box{5, 1, 1, "yzx"}, Box{1, 5, 1, "xzy"}, Box{1, 1, 5, "xyz"}, Box{3, 3, 3, "xyz"}}) {
    SceneSpec s = random_scene(3, 2500, 7);
    const Vec3 scale(b.lx, b.ly, b.lz);
    for (auto& p : s.particles) p.x = p.x.cwiseProduct(scale) / 3.0;
    s.hi = s.hi.cwiseProduct(scale) / 3.0;
    auto sim = make_simulation(s);
    sim->run(1, {});
    EXPECT_EQ(sim->cell_order(), b.order);
    const ContactState c = sim->export_contacts(false);
    std::set<std::pair<uint32_t, uint32_t>> found;
    for (size_t k = 0; k < c.a.size(); ++k) found.insert({c.a[k], c.b[k]});
    const auto expected = brute_force_pairs(s);
    EXPECT_GT(expected.size(), 100u) << b.order;
    EXPECT_EQ(found, expected) << "box " << b.lx << " x " << b.ly << " x " << b.lz;
  }
  auto rc = io::load_config(GRANARIA_SOURCE_DIR "/configs/hard3d.toml", {});
  std::string ref;
  for (const bool by_extent : {false, true})
    for (const int threads : {1, 2}) {
      omp_set_num_threads(threads);
      rc.scene.cell_order_by_extent = by_extent;
      auto sim = make_simulation(rc.scene);
      sim->run(300, {});
      EXPECT_EQ(sim->cell_order(), by_extent ? "xzy" : "xyz");
      const std::string d = state_digest(*sim);
      if (ref.empty()) ref = d;
      EXPECT_EQ(d, ref) << (by_extent ? "by extent" : "x, y, z") << ", " << threads << " thread(s)";
    }
  omp_set_num_threads(2);
}

// Three threads (more than the cores here): the pair loop's cost-balanced shares and every
// region's blocks split unevenly, and no bit changes (2D Hertz + M&D, 2D JKR + Thornton with
// removals, 3D). A mutation dropping the first block of the third share fails it.
TEST(Determinism, ThreeThreadsGiveTheBitsOfOne) {
  EXPECT_EQ(moving_box_digest(2, 0.2, 3, 2000), moving_box_digest(2, 0.2, 1, 2000));
  EXPECT_EQ(moving_box_digest(2, 0.2, 3, 2000, true, true), moving_box_digest(2, 0.2, 1, 2000, true, true));
  EXPECT_EQ(moving_box_digest(3, 0.2, 3, 600), moving_box_digest(3, 0.2, 1, 600));
}

// Runs half steps, removes the particles whose id is a multiple of every, runs half more.
void run_removing_every(Simulation& sim, uint64_t half, uint32_t every) {
  sim.run(half, {});
  std::vector<char> keep(sim.particles().size(), 1);
  for (size_t k = 0; k < keep.size(); ++k) keep[k] = sim.particles().id[k] % every != 0;
  sim.remove_particles(keep);
  sim.run(half, {});
}

// run.min_particles_per_thread: the step's thread count drops from 2 to 1 when removal takes
// the 900 spheres below 2 x 400 half way; the bits stay those of one thread throughout.
TEST(Determinism, ThreadCountChangingMidRunChangesNoBit) {
  auto digest = [](int threads, size_t per, uint64_t* fewer) {
    omp_set_num_threads(threads);
    SceneSpec s = moving_box(2);
    s.min_particles_per_thread = per;
    auto sim = make_simulation(s);
    run_removing_every(*sim, 1500, 7);
    if (fewer) *fewer = sim->phase_times().fewer_thread_steps;
    const int after = omp_get_max_threads();
    omp_set_num_threads(2);
    EXPECT_EQ(after, threads) << "run() must restore the thread count";
    return state_digest(*sim);
  };
  const std::string ref = digest(1, 0, nullptr);
  uint64_t fewer = 0;
  EXPECT_EQ(digest(2, 400, &fewer), ref);
  EXPECT_EQ(fewer, 1500u);  // 900 / 400 = 2 threads, then 771 / 400 = 1
}

// The large-store prefetches (3D: partners' positions in the pair loop, forces in range in
// the gather) forced on for 512 spheres, with removals between steps: hints only, so the bits
// of the default path, at 1 and 2 threads (and, under the sanitizer presets, no read out of
// bounds).
TEST(Determinism, LargeStorePrefetchesChangeNoBit) {
  auto digest = [](int threads, size_t far) {
    omp_set_num_threads(threads);
    SceneSpec s = moving_box(3);
    s.far_prefetch_particles = far;
    auto sim = make_simulation(s);
    double contact_steps = 0;
    auto count = [&](const Simulation& m) { return contact_steps += m.pair_contact_count(), true; };
    sim->run(300, count);
    std::vector<char> keep(sim->particles().size(), 1);
    for (size_t k = 0; k < keep.size(); ++k) keep[k] = sim->particles().id[k] % 5 != 0;
    sim->remove_particles(keep);
    sim->run(300, count);
    EXPECT_GT(contact_steps, 0.01 * 600 * 512);
    omp_set_num_threads(2);
    return state_digest(*sim);
  };
  const std::string ref = digest(1, SceneSpec{}.far_prefetch_particles);
  for (int threads : {1, 2}) EXPECT_EQ(digest(threads, 0), ref) << threads << " thread(s)";
}

// The sort that moves only the few particles that changed cell (and those between their old
// and new places) gives the counting sort's order: the same bits with it off (0), on
// (the default), and limited to one mover (mostly falling back), at 1 and 2 threads, with
// removals between, and the same store order (ids by store index); and in the moving boxes
// (900 spheres in 2D, 512 in 3D, 5 m/s) it is the one that runs on most steps whose cells
// change. 1,500 steps on each side of the removal include steps where two movers enter one
// cell (the movers' tie order reversed fails here; at 300 steps it did not).
TEST(Determinism, FewMoverSortGivesTheCountingSortsBits) {
  for (int dim : {2, 3}) {
    auto digest = [dim](int threads, size_t few, PhaseTimes& pt) {
      omp_set_num_threads(threads);
      SceneSpec s = moving_box(dim);
      s.resort_few_max = few;
      auto sim = make_simulation(s);
      run_removing_every(*sim, 1500, 7);
      pt = sim->phase_times();
      omp_set_num_threads(2);
      std::string order;
      for (uint32_t id : sim->particles().id) order += std::to_string(id) + ",";
      return state_digest(*sim) + " " + order;
    };
    PhaseTimes full, few, one;
    const std::string ref = digest(1, 0, full);
    EXPECT_EQ(full.few_mover_sorts, 0u) << dim << "D";
    EXPECT_GT(full.counting_sorts, 20u) << dim << "D";
    for (int threads : {1, 2}) {
      EXPECT_EQ(digest(threads, SceneSpec{}.resort_few_max, few), ref) << dim << "D, " << threads << " thread(s)";
      EXPECT_GT(few.few_mover_sorts, few.counting_sorts) << dim << "D";
      EXPECT_EQ(few.few_mover_sorts + few.counting_sorts, full.counting_sorts) << dim << "D";
      EXPECT_EQ(digest(threads, 1, one), ref) << dim << "D, one mover, " << threads << " thread(s)";
      EXPECT_GT(one.few_mover_sorts, 0u) << dim << "D";
    }
  }
}

// A sparse 3D gas (spheres 3 diameters apart: far more cells than particles) sorts with one
// counting block instead of one per thread; the bits are those of one thread either way.
TEST(Determinism, SparseGasSortGivesTheSameBitsFor1And2Threads) {
  auto digest = [](int threads) {
    omp_set_num_threads(threads);
    auto sim = make_simulation(moving_box(3, 3.0));
    double contact_steps = 0;
    sim->run(3000, [&](const Simulation& m) { return contact_steps += m.pair_contact_count(), true; });
    EXPECT_GT(contact_steps, 0.0);  // some collide
    omp_set_num_threads(2);
    return state_digest(*sim);
  };
  EXPECT_EQ(digest(2), digest(1));
}

// The integration hands the next step's cell sort its scan of the new positions; a change
// through particles_mut between steps must void it: a particle put outside the domain is
// reported at the next step, naming it, and nothing moves.
TEST(Determinism, ParticleMovedOutOfTheDomainBetweenStepsIsReported) {
  auto sim = make_simulation(moving_box(2));
  sim->run(200, {});
  ParticleStore& P = sim->particles_mut();
  const uint32_t id = P.id[17];
  P.x[17] = sim->scene().hi[0] + 1.0;
  const ParticleStore before = sim->particles();
  try {
    sim->run(1, {});
    FAIL() << "no error for a particle outside the domain";
  } catch (const RunError& e) {
    EXPECT_NE(std::string(e.what()).find("particle id " + std::to_string(id) + " left the domain"),
              std::string::npos) << e.what();
  }
  EXPECT_EQ(sim->particles().x, before.x);
  EXPECT_EQ(sim->step(), 200u);
}

// A particle that leaves the domain: the message names it and the domain. One that flies out
// at a speed the step resolves (0.05 radii a step) is the scene's bounds, not the time step
// (step_related false); one thrown 5 radii in a step may be a blow-up (step_related true).
TEST(Domain, FlightOutIsNotBlamedOnTheStepButAThrowIs) {
  for (double radii_a_step : {0.05, 5.0}) {
    SceneSpec s;
    s.dim = 2;
    s.materials = {hard()};
    s.tangential_law = "mindlin_deresiewicz";
    s.gravity = Vec3::Zero();
    const double r = 0.5 * kDiam[0];
    s.lo = Vec3::Zero();
    s.hi = Vec3(40 * r, 40 * r, 1.0);
    ParticleSpec still, flyer;
    still.x = Vec3(10 * r, 10 * r, 0.0), still.radius = r;
    flyer.x = Vec3(30 * r, 30 * r, 0.0), flyer.radius = r;
    s.particles = {still, flyer};
    s.dt = 0.2 * rayleigh_time_step(s);
    s.particles[1].v = Vec3(radii_a_step * r / s.dt, 0.0, 0.0);  // towards hi[0], 10 r away
    auto sim = make_simulation(s);
    try {
      sim->run(1000, {});
      FAIL() << "no error for a particle leaving the domain";
    } catch (const RunError& e) {
      const std::string m = e.what();
      EXPECT_NE(m.find("left the domain"), std::string::npos) << m;
      EXPECT_NE(m.find("domain.hi"), std::string::npos) << m;
      EXPECT_EQ(e.step_related(), radii_a_step > 0.1) << m;
      EXPECT_EQ(m.find("time step may be too large") != std::string::npos, radii_a_step > 0.1) << m;
      // Its centre crossed the 10 radii to domain.hi in 10 / radii_a_step steps (the next
      // step's sort finds it there).
      EXPECT_NEAR(double(sim->step()), 10.0 / radii_a_step, 1.0) << m;
      const std::vector<double>& x = sim->particles().x;
      EXPECT_GT(*std::max_element(x.begin(), x.end()), s.hi[0]) << m;
    }
  }
}

// position_lower_bound: the exact minimum after a step (2D and 3D, every axis), still a bound
// after a removal, and the minimum now after particles_mut.
TEST(Determinism, PositionLowerBoundIsTheMinimumAfterAStep) {
  omp_set_num_threads(2);  // the threads' minima are merged
  for (int dim : {2, 3}) {
    auto sim = make_simulation(moving_box(dim));
    auto minimum = [&](int axis) {
      const ParticleStore& P = sim->particles();
      const std::vector<double>& c = axis == 0 ? P.x : axis == 1 ? P.y : P.z;
      return *std::min_element(c.begin(), c.end());
    };
    EXPECT_EQ(sim->position_lower_bound(1), minimum(1));  // before the first step
    // Step by step: the store is in y-major cell order, so the lowest y sits in the first
    // thread's block; the lowest x is in the second thread's half at some steps.
    int second_half = 0;
    for (int k = 0; k < 150; ++k) {
      sim->run(1, {});
      for (int axis = 0; axis < 3; ++axis)
        ASSERT_EQ(sim->position_lower_bound(axis), minimum(axis)) << dim << " " << axis << " " << k;
      const std::vector<double>& x = sim->particles().x;
      second_half += size_t(std::min_element(x.begin(), x.end()) - x.begin()) >= x.size() / 2;
    }
    EXPECT_GT(second_half, 0) << dim;
    const ParticleStore& P = sim->particles();
    std::vector<char> keep(P.size(), 1);
    keep[size_t(std::min_element(P.y.begin(), P.y.end()) - P.y.begin())] = 0;
    const double before = sim->position_lower_bound(1);
    sim->remove_particles(keep);
    EXPECT_EQ(sim->position_lower_bound(1), before);
    EXPECT_LT(sim->position_lower_bound(1), minimum(1));
    {
      ParticleStore& Q = sim->particles_mut();  // the lowest one 1 nm lower
      *std::min_element(Q.y.begin(), Q.y.end()) -= 1e-9;
    }
    EXPECT_EQ(sim->position_lower_bound(1), minimum(1));
    sim->run(1, {});
    EXPECT_EQ(sim->position_lower_bound(1), minimum(1));
    EXPECT_THROW(sim->position_lower_bound(3), std::out_of_range);
  }
}

// Quasi-2D integrates x, y, v_x, v_y and w_z only; out-of-plane values a caller sets (a
// foreign checkpoint) stay as they are, and a non-finite one is still caught.
TEST(Determinism, QuasiTwoDKeepsAndChecksTheOutOfPlaneFields) {
  auto sim = make_simulation(moving_box(2));
  sim->run(100, {});
  {
    ParticleStore& P = sim->particles_mut();
    P.vz[3] = 0.5, P.wx[4] = 2.0;
  }
  const uint32_t a = sim->particles().id[3], b = sim->particles().id[4];
  sim->run(300, {});
  const ParticleStore& P = sim->particles();
  for (size_t k = 0; k < P.size(); ++k) {
    EXPECT_EQ(P.vz[k], P.id[k] == a ? 0.5 : 0.0);
    EXPECT_EQ(P.wx[k], P.id[k] == b ? 2.0 : 0.0);
    EXPECT_EQ(P.z[k], 0.0);
    EXPECT_EQ(P.fz[k], 0.0);
  }
  sim->particles_mut().wy[9] = std::nan("");
  EXPECT_THROW(sim->run(1, {}), RunError);
  EXPECT_EQ(sim->step(), 400u);
}

TEST(ParticleStore, EveryFieldIsPermuted) {
  ParticleStore st;
  const size_t n = 7;
  st.resize(n);
  size_t nfields = 0;
  st.for_each_field([&](std::string_view, auto& v) {
    ++nfields;
    for (size_t k = 0; k < n; ++k) v[k] = static_cast<std::decay_t<decltype(v[0])>>(10 * nfields + k);
  });
  // Every std::vector member of the store is in the field list (the two scratch lists aside).
  EXPECT_EQ(nfields + 2, sizeof(ParticleStore) / sizeof(std::vector<double>));
  const std::vector<uint32_t> perm = {3, 1, 6, 0, 2, 5, 4};
  st.apply_permutation(perm);
  size_t f = 0;
  st.for_each_field([&](std::string_view name, auto& v) {
    ++f;
    for (size_t k = 0; k < n; ++k)
      EXPECT_EQ(double(v[k]), double(10 * f + perm[k])) << "field " << name << " index " << k;
  });
}

// A few particles changing cell leave most slots fixed: apply_permutation then moves only the
// runs that change (ParticleStore::apply_permutation); the result must be the full gather's.
TEST(ParticleStore, PermutationWithFewMovesEqualsFullGather) {
  const size_t n = 5000;
  std::vector<uint32_t> perm(n);
  for (size_t k = 0; k < n; ++k) perm[k] = uint32_t(k);
  // one particle moves from slot 100 to 600 (the stable sort shifts the slots between), one from
  // 4000 to 3990, and slots 10 and 4990 swap with fixed slots between them
  std::rotate(perm.begin() + 100, perm.begin() + 101, perm.begin() + 601);
  std::rotate(perm.begin() + 3990, perm.begin() + 4000, perm.begin() + 4001);
  std::swap(perm[10], perm[4990]);
  ParticleStore st;
  st.resize(n);
  size_t nf = 0;
  st.for_each_field([&](std::string_view, auto& v) {
    ++nf;
    for (size_t k = 0; k < n; ++k) v[k] = static_cast<std::decay_t<decltype(v[0])>>(7 * nf + 11 * k);
  });
  st.apply_permutation(perm);
  size_t f = 0;
  st.for_each_field([&](std::string_view name, auto& v) {
    ++f;
    for (size_t k = 0; k < n; ++k)
      ASSERT_EQ(double(v[k]), double(7 * f + 11 * perm[k])) << "field " << name << " index " << k;
  });
}

TEST(HistoryMap, FindsEveryOldKeyAndNothingElse) {
  std::vector<uint32_t> a = {0, 5, 5, 2, 9, 0}, b = {3, 6, 8, 7, 10, 1};
  HistoryMap m;
  m.build(a, b, 11);
  for (size_t k = 0; k < a.size(); ++k) EXPECT_EQ(m.find(a[k], b[k]), int64_t(k));
  EXPECT_EQ(m.find(5, 7), -1);
  EXPECT_EQ(m.find(3, 0), -1);  // keys are ordered pairs (lower id first)
  EXPECT_EQ(m.find(10, 11), -1);
}

// A sheared pair keeps its tangential history while a third particle crosses cells and
// re-sorts the store: the pair evolves bit for bit as without the third particle.
TEST(History, PersistentContactSurvivesResorting) {
  auto make = [](bool with_flyer) {
    SceneSpec s;
    s.dim = 2;
    s.gravity = Vec3::Zero();
    s.materials = {{"soft", 2650, 7e7, 0.25, 0.35, 0.0}};
    s.lo = Vec3(0, 0, 0), s.hi = Vec3(0.05, 0.05, 0);
    const double R = 4e-4;
    // Oblique collision: j approaches i along -x at 0.1 m/s while sliding along +y.
    s.particles.push_back({Vec3(0.025, 0.025, 0), Vec3::Zero(), Vec3::Zero(), R, 0, 0});
    s.particles.push_back({Vec3(0.025 + 2 * R + 1e-7, 0.025, 0), Vec3(-0.1, 0.02, 0), Vec3::Zero(), R, 0, 0});
    if (with_flyer)  // starts one cell row below the pair, ends rows above: indices shift
      s.particles.push_back({Vec3(0.005, 0.0245, 0), Vec3(0, 40.0, 0), Vec3::Zero(), R, 0, 0});
    s.dt = 1e-7;
    return make_simulation(s);
  };
  auto ref = make(false), sim = make(true);
  bool permuted = false;
  for (int k = 0; k < 300; ++k) {
    ref->run(1, {}), sim->run(1, {});
    const auto& P = sim->particles();
    if (P.id[0] != 0) permuted = true;
  }
  EXPECT_TRUE(permuted) << "the flyer never moved ahead of the pair in the store";
  const ContactState a = ref->export_contacts(false), b = sim->export_contacts(false);
  ASSERT_EQ(a.a.size(), 1u);
  ASSERT_EQ(b.a.size(), 1u);
  ASSERT_EQ(a.columns.size(), b.columns.size());
  double tang = 0, a_prev = 0;
  for (size_t c = 0; c < a.columns.size(); ++c) {
    EXPECT_EQ(a.columns[c].values[0], b.columns[c].values[0]) << a.columns[c].name;
    if (a.columns[c].name == "tangential_force_y") tang = a.columns[c].values[0];
    if (a.columns[c].name == "contact_radius_prev") a_prev = a.columns[c].values[0];
  }
  // The spring accumulated over many steps: far more than one step's increment
  // 8 G* a |v_t| dt (G* = 8e6 Pa for this pair, |v_t| about 0.02 m/s), so history was carried.
  EXPECT_GT(std::abs(tang), 10 * 8 * 8e6 * a_prev * 0.02 * 1e-7) << "history was not carried";
  auto find = [](const Simulation& s, uint32_t id) {
    const auto& P = s.particles();
    return size_t(std::find(P.id.begin(), P.id.end(), id) - P.id.begin());
  };
  for (uint32_t id : {0u, 1u}) {
    const size_t i = find(*ref, id), j = find(*sim, id);
    EXPECT_EQ(ref->particles().x[i], sim->particles().x[j]);
    EXPECT_EQ(ref->particles().vy[i], sim->particles().vy[j]);
    EXPECT_EQ(ref->particles().wz[i], sim->particles().wz[j]);
  }
}

namespace {
const char* kSettle = R"(
[run]
dimension = 2
steps = 20000
[time]
dt_fraction = 0.5
[domain]
lo = [-0.016, -0.001]
hi = [0.016, 0.060]
[[materials]]
name = "soft"
density = 2650.0
youngs_modulus = 7.0e7
poisson_ratio = 0.25
friction = 0.35
[[materials]]
name = "wall"
youngs_modulus = 7.0e10
poisson_ratio = 0.3
friction = 0.35
[[walls]]
type = "plane"
point = [0.0, 0.0]
normal = [0.0, 1.0]
material = "wall"
[[walls]]
type = "plane"
point = [-0.015, 0.0]
normal = [1.0, 0.0]
material = "wall"
[[walls]]
type = "plate"
center = [0.015, 0.02]
axis_u = [0.0, 1.0]
half_u = 0.02
material = "wall"
[particles.fill]
material = "soft"
seed = 3
spacing = 1.0
region_lo = [-0.0148, 0.0002]
region_hi = [0.0148, 0.034]
velocity_jitter = 0.02
classes = [
  { diameter = 0.9358e-3, count = 50 },
  { diameter = 0.7802e-3, count = 230 },
  { diameter = 0.6236e-3, count = 287 },
  { diameter = 0.4680e-3, count = 383 },
  { diameter = 0.3122e-3, count = 50 },
]
)";

std::string settle_digest(int threads, uint64_t steps) {
  omp_set_num_threads(threads);
  const auto rc = io::load_config_text(kSettle, "settle.toml");
  EXPECT_EQ(rc.scene.particles.size(), 1000u);
  auto sim = make_simulation(rc.scene);
  sim->run(steps, {});
  EXPECT_GT(sim->pair_contact_count(), 200u);  // the bed is forming: contacts are exercised
  return state_digest(*sim);
}
}  // namespace

// The settling scene run 20,000 steps straight, and run split_at + the rest with `between`
// applied to the second simulation at the split: expects the same digest.
template <class F> void expect_split_run_gives_the_same_bits(uint64_t split_at, F&& between) {
  omp_set_num_threads(2);
  const auto rc = io::load_config_text(kSettle, "settle.toml");
  auto straight = make_simulation(rc.scene), split = make_simulation(rc.scene);
  straight->run(20000, {});
  split->run(split_at, {});
  between(*split, *straight);
  split->run(20000 - split_at, {});
  EXPECT_GT(split->pair_contact_count(), 200u);
  EXPECT_EQ(state_digest(*straight), state_digest(*split));
}

// Exporting and re-importing every contact's history mid-run (the checkpoint path: the pairs
// go into a freshly built neighbour list by id key) continues bit for bit.
TEST(History, ExportImportMidRunContinuesBitForBit) {
  expect_split_run_gives_the_same_bits(16000, [](Simulation& split, const Simulation&) {
    ASSERT_GT(split.pair_contact_count(), 50u);
    const ContactState pairs = split.export_contacts(false), walls = split.export_contacts(true);
    split.import_contacts(false, pairs);
    split.import_contacts(true, walls);
    (void)split.particles_mut();  // as a restore would: the store link is dropped
  });
}

TEST(Determinism, SettlingRunIsBitIdenticalFor1And2ThreadsAndRepeated) {
  const std::string d1 = settle_digest(1, 20000);
  const std::string d2 = settle_digest(2, 20000);
  const std::string d2b = settle_digest(2, 20000);
  EXPECT_EQ(d1, d2);
  EXPECT_EQ(d2, d2b);
  omp_set_num_threads(2);
}

// Each particle sums its pair forces in ascending partner id, not in store order: reversing
// the store mid-run (every field, ids kept) changes no bit of the run.
TEST(Determinism, StoreOrderChangesNoBit) {
  expect_split_run_gives_the_same_bits(10000, [](Simulation& split, const Simulation& straight) {
    ParticleStore& P = split.particles_mut();
    std::vector<uint32_t> rev(P.size());
    for (size_t k = 0; k < rev.size(); ++k) rev[k] = uint32_t(rev.size() - 1 - k);
    P.apply_permutation(rev);
    ASSERT_NE(P.id[0], straight.particles().id[0]);
  });
}

// A step stopped by the overlap guard leaves every contact's history as the last completed
// step left it (the diagnostic checkpoint writes that state): whether the failed step rebuilt
// the neighbour list (skins 0 and 0.2: the driven particle moves 0.3 radius per step; then
// pairs that moved out of reach must still be there) or not (3.0), and whether the list it
// started from was imported (as after a resume).
TEST(History, FailedStepLeavesTheLastCompletedContactState) {
  omp_set_num_threads(2);
  for (bool imported : {false, true})
    for (double skin : {0.0, 0.2, 3.0}) {
      const std::string what = "skin " + std::to_string(skin) + (imported ? ", imported" : "");
      auto rc = io::load_config_text(kSettle, "settle.toml");
      rc.scene.neighbour_skin_fraction = skin;
      auto sim = make_simulation(rc.scene);
      sim->run(20000, {});
      ASSERT_GT(sim->pair_contact_count(), 200u);
      // Settling, the overlap bound cleared every step that kept its list: none copied the
      // history first.
      EXPECT_EQ(sim->phase_times().history_copies, 0u) << what;
      // The first particle with 4 contacts is driven into one of them at 0.3 of its radius
      // per step; the step after next finds the overlap beyond max_overlap_fraction = 0.1.
      const ContactState first = sim->export_contacts(false);
      std::vector<int> degree(rc.scene.particles.size(), 0);
      for (size_t k = 0; k < first.a.size(); ++k) ++degree[first.a[k]], ++degree[first.b[k]];
      size_t c = 0;
      while (c < first.a.size() && degree[first.a[c]] < 4) ++c;
      ASSERT_LT(c, first.a.size());
      ParticleStore& P = sim->particles_mut();
      size_t i = 0, j = 0;
      for (size_t k = 0; k < P.size(); ++k) {
        if (P.id[k] == first.a[c]) i = k;
        if (P.id[k] == first.b[c]) j = k;
      }
      const Vec3 d(P.x[j] - P.x[i], P.y[j] - P.y[i], 0.0);
      const double speed = 0.3 * P.radius[i] / sim->dt();
      P.vx[i] = speed * d[0] / d.norm(), P.vy[i] = speed * d[1] / d.norm();
      sim->run(1, {});
      const ContactState pairs = sim->export_contacts(false), walls = sim->export_contacts(true);
      if (imported) sim->import_contacts(false, pairs);
      auto by_id = [](const ParticleStore& S) {  // a failed step may have re-sorted the store
        std::vector<double> x(S.size());
        for (size_t k = 0; k < S.size(); ++k) x[S.id[k]] = S.x[k];
        return x;
      };
      const std::vector<double> x = by_id(sim->particles());
      const uint64_t builds = sim->phase_times().neighbour_builds, copies = sim->phase_times().history_copies;
      EXPECT_THROW(sim->run(1, {}), RunError);
      const bool rebuilt = skin < 1.0 || imported;
      EXPECT_EQ(sim->phase_times().neighbour_builds, builds + (rebuilt ? 1 : 0)) << what;
      // A step 0.3 radius long is past the bound: without a rebuild it copied the history.
      EXPECT_EQ(sim->phase_times().history_copies, copies + (rebuilt ? 0 : 1)) << what;
      EXPECT_TRUE(sim->last_step_history_kept()) << what;
      EXPECT_EQ(by_id(sim->particles()), x) << "a failed step moved particles, " << what;
      for (bool w : {false, true}) {
        const ContactState& before = w ? walls : pairs;
        const ContactState after = sim->export_contacts(w);
        ASSERT_EQ(after.a, before.a) << (w ? "walls, " : "pairs, ") << what;
        ASSERT_EQ(after.b, before.b);
        ASSERT_EQ(after.columns.size(), before.columns.size());
        for (size_t k = 0; k < before.columns.size(); ++k)
          EXPECT_EQ(after.columns[k].values, before.columns[k].values) << before.columns[k].name << ", " << what;
      }
    }
}

// A non-finite force on a step that the overlap bound cleared and that kept its neighbour
// list (tests/centre_on_centre.toml: two spheres meet centre on centre at step 3, their normal
// 0/0): the pair loop had already advanced the history in place, so the engine reports it as
// no longer the last completed step's (the runner then writes no diagnostic checkpoint). With
// skin 0 the step rebuilds its list and the old slots are kept; with max_overlap_fraction 1.5
// the bound does not clear, the overlap guard stops the step and the history was copied first.
TEST(History, NonFiniteForceOnAClearedStepReportsTheHistoryAdvanced) {
  struct Case {
    double skin, limit;
    bool kept;
    const char* error;
  };
  for (const Case c : {Case{10.0, 3.0, false, "non-finite force"}, Case{0.0, 3.0, true, "non-finite force"},
                       Case{10.0, 1.5, true, "overlap"}}) {
    const std::string what = "skin " + std::to_string(c.skin) + ", limit " + std::to_string(c.limit);
    auto rc = io::load_config(GRANARIA_SOURCE_DIR "/tests/centre_on_centre.toml", {});
    rc.scene.neighbour_skin_fraction = c.skin;
    rc.scene.max_overlap_fraction = c.limit;
    auto sim = make_simulation(rc.scene);
    sim->run(3, {});
    const ParticleStore& P = sim->particles();
    ASSERT_EQ(P.size(), 2u);
    EXPECT_EQ(P.x[0], 0.0) << what;  // exactly centre on centre
    EXPECT_EQ(P.x[1], 0.0) << what;
    const uint64_t builds = sim->phase_times().neighbour_builds, copies = sim->phase_times().history_copies;
    try {
      sim->run(1, {});
      ADD_FAILURE() << "no error, " << what;
    } catch (const RunError& e) {
      EXPECT_NE(std::string(e.what()).find(c.error), std::string::npos) << e.what() << ", " << what;
    }
    EXPECT_EQ(sim->last_step_history_kept(), c.kept) << what;
    EXPECT_EQ(sim->phase_times().neighbour_builds, builds + (c.skin == 0 ? 1 : 0)) << what;
    EXPECT_EQ(sim->phase_times().history_copies, copies + (c.limit < 2 ? 1 : 0)) << what;
    EXPECT_EQ(P.x[0], 0.0) << "the failed step moved a particle, " << what;
    EXPECT_EQ(P.x[1], 0.0) << what;
    EXPECT_EQ(sim->step(), 3u) << what;
  }
}

// A blow-up's message names which of the particle's force, torque, velocity and spin are not
// finite, prints all four with units, and NaN as "NaN": glibc prints 0/0 as "-nan", a sign
// that means nothing.
TEST(Blowup, NonFiniteMessageNamesTheQuantitiesAndPrintsNaNWithoutASign) {
  auto message = [](Simulation& sim) {
    try {
      sim.run(1, {});
    } catch (const RunError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  auto rc = io::load_config(GRANARIA_SOURCE_DIR "/tests/centre_on_centre.toml", {});
  auto coc = make_simulation(rc.scene);
  coc->run(3, {});
  const std::string m = message(*coc);  // the normal is 0/0 at step 3
  EXPECT_NE(m.find("particle id 0 has a non-finite force and torque at step 3: force (NaN, NaN, 0) N, "
                   "torque (0, 0, NaN) N m, velocity (1024, 0, 0) m/s, spin (0, 0, 0) rad/s"),
            std::string::npos)
      << m;
  auto box = make_simulation(moving_box(2));
  box->run(10, {});
  box->particles_mut().wy[9] = -std::numeric_limits<double>::infinity();
  const uint32_t id = box->particles().id[9];
  const std::string b = message(*box);
  EXPECT_NE(b.find("particle id " + std::to_string(id) + " has a non-finite spin at step 10: "), std::string::npos)
      << b;
  EXPECT_NE(b.find(", -inf, "), std::string::npos) << b;
  for (const std::string& s : {m, b}) EXPECT_EQ(s.find("nan"), std::string::npos) << s;
}

// The exported pair list holds no removed particle, whether or not the neighbour list was
// current at the removal, and is in ascending (a, b) also right after an import in any order.
TEST(History, ExportHoldsNoRemovedParticleAndIsInKeyOrder) {
  omp_set_num_threads(2);
  const auto rc = io::load_config_text(kSettle, "settle.toml");
  for (int variant : {0, 1, 2}) {  // list current; dropped by particles_mut; imported list
    auto sim = make_simulation(rc.scene);
    sim->run(20000, {});
    ContactState p = sim->export_contacts(false);
    ASSERT_GT(p.a.size(), 200u);
    std::reverse(p.a.begin(), p.a.end()), std::reverse(p.b.begin(), p.b.end());
    for (auto& col : p.columns) std::reverse(col.values.begin(), col.values.end());
    if (variant == 1) (void)sim->particles_mut();
    if (variant == 2) sim->import_contacts(false, p);
    std::vector<char> keep(sim->particles().size(), 1);
    for (size_t k = 0; k < keep.size(); ++k) keep[k] = sim->particles().id[k] % 5 != 0;
    sim->remove_particles(keep);
    const ContactState q = sim->export_contacts(false);
    EXPECT_GT(q.a.size(), p.a.size() / 3);
    for (size_t k = 0; k < q.a.size(); ++k) {
      ASSERT_TRUE(q.a[k] % 5 != 0 && q.b[k] % 5 != 0) << "variant " << variant << ": pair ("
                                                    << q.a[k] << ", " << q.b[k] << ") of a removed particle";
      if (k > 0) {
        ASSERT_TRUE(q.a[k - 1] < q.a[k] || (q.a[k - 1] == q.a[k] && q.b[k - 1] < q.b[k]))
            << "variant " << variant << ": not in key order at " << k;
      }
    }
  }
}

namespace {
// Closest-point overlap of a sphere with a wall, written independently of the engine.
double wall_overlap(const WallSpec& w, const Vec3& x, double r, int dim) {
  if (w.kind == WallSpec::Kind::Plane) return r - (x - w.point).dot(w.normal);
  const Vec3 rel = x - w.point;
  const double u = std::clamp(rel.dot(w.axis_u), -w.half_u, w.half_u);
  const double v = dim == 2 ? 0.0 : std::clamp(rel.dot(w.axis_v), -w.half_v, w.half_v);
  Vec3 d = rel - u * w.axis_u - v * w.axis_v;
  if (dim == 2) d[2] = 0;
  return r - d.norm();
}

void expect_wall_detection_matches_brute_force(int dim) {
  SceneSpec s = random_scene(dim, dim == 2 ? 900 : 2500, 11);
  const double L = s.hi[0];
  WallSpec tilted;  // a plane through the box at an angle
  tilted.point = Vec3(0.5 * L, 0.3 * L, 0.5 * L);
  tilted.normal = Vec3(0.3, 1.0, dim == 3 ? 0.2 : 0.0).normalized();
  WallSpec plate;  // a finite plate in the middle: its edges and corners are reachable
  plate.kind = WallSpec::Kind::Plate;
  plate.point = Vec3(0.4 * L, 0.6 * L, 0.5 * L);
  plate.axis_u = Vec3(1, 0.2, 0).normalized();
  plate.half_u = 0.2 * L;
  plate.axis_v = Vec3(0, 0, 1);
  plate.half_v = dim == 3 ? 0.15 * L : std::numeric_limits<double>::infinity();
  WallSpec floor_plane;
  floor_plane.point = Vec3(0, 0, 0);
  floor_plane.normal = Vec3(0, 1, 0);
  s.walls = {tilted, plate, floor_plane};
  auto sim = make_simulation(s);
  sim->run(1, {});
  const ContactState c = sim->export_contacts(true);
  std::set<std::pair<uint32_t, uint32_t>> found, expected;
  for (size_t k = 0; k < c.a.size(); ++k) found.insert({c.a[k], c.b[k]});
  for (size_t p = 0; p < s.particles.size(); ++p)
    for (size_t w = 0; w < s.walls.size(); ++w)
      if (wall_overlap(s.walls[w], s.particles[p].x, s.particles[p].radius, dim) > 0)
        expected.insert({uint32_t(p), uint32_t(w)});
  EXPECT_GT(expected.size(), 50u);
  EXPECT_EQ(found.size(), c.a.size()) << "a wall contact listed twice";
  EXPECT_EQ(found, expected);
}
}  // namespace

TEST(Detection, WallContactsEqualBruteForce2D) { expect_wall_detection_matches_brute_force(2); }
TEST(Detection, WallContactsEqualBruteForce3D) { expect_wall_detection_matches_brute_force(3); }
