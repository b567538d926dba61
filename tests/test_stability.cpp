// Numerical stability at the extremes (issue 5, "Stability"). Every case ends either in a
// bounded, energy-consistent result or in granaria::RunError -- never a crash, a hang (every
// loop is bounded by a step count) or silent NaN (after every run that did not throw, every
// particle array and every exported contact-history column is checked finite).
//
// Energy rules used below:
//  - two-body impacts without adhesion (every law head-on: no tangential motion; LSD with e = 1)
//    are elastic: kinetic energy after separation / before = 1 within kImpactEnergyTol;
//  - with JKR adhesion energy can only be lost in a separated impact; a pair that stays bonded
//    holds at most KE0 + the JKR well depth (bounded by 2 Nc (alpha_0 + |alpha_f|));
//  - a packing released at rest with no initial overlap obeys KE(t) <= KE(0) + sum m g (y0 - y)
//    (elastic energy >= 0, friction and damping only dissipate), plus the JKR well depth per
//    bonded contact with adhesion.
//
// DISABLED_StabilityScan.* measure the largest stable dt fraction per law (docs/stability.md):
//   build/granaria_tests --gtest_also_run_disabled_tests --gtest_filter='DISABLED_StabilityScan.*'
#include <gtest/gtest.h>
#include <omp.h>

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <string>
#include <vector>

#include "engine/errors.hpp"
#include "engine/simulation.hpp"
#include "io/config.hpp"
#include "physics/jkr_normal.hpp"
#include "physics/stability.hpp"

using namespace granaria;

namespace {

// Paper Table 1: HARD, SOFT (1000x softer), walls.
const physics::Material kHard{"hard", 2650, 7e10, 0.25, 0.35, 0.0};
const physics::Material kSoft{"soft", 2650, 7e7, 0.25, 0.35, 0.0};
const physics::Material kWall{"wall", 2650, 7e10, 0.30, 0.35, 0.0};
// Paper Table 2 diameters (m) and the quick scene's class counts (configs/quick.toml).
const double kTable2Diam[5] = {0.9358e-3, 0.7802e-3, 0.6236e-3, 0.4680e-3, 0.3122e-3};
const int kTable2Count[5] = {20, 92, 115, 153, 20};

constexpr double kImpactEnergyTol = 0.02;  // |KE_after / KE_before - 1| of an elastic impact

struct Law {
  const char* normal;
  const char* tangential;
  bool adhesive() const { return std::string(normal) == "jkr"; }
  std::string name() const { return std::string(normal) + " + " + tangential; }
};
const std::vector<Law> kLaws = {{"hertz", "mindlin_deresiewicz"}, {"jkr", "thornton_adhesive"},
                                {"hertz", "mindlin_noslip"},      {"jkr", "mindlin_noslip"},
                                {"linear_spring_dashpot", "mindlin_noslip"}, {"hertz", "none"}};

double sphere_mass(const physics::Material& m, double R) {
  return 4.0 / 3.0 * M_PI * m.density * R * R * R;
}
double estar(const physics::Material& a, const physics::Material& b) {
  return 1.0 / ((1 - a.poisson_ratio * a.poisson_ratio) / a.youngs_modulus +
                (1 - b.poisson_ratio * b.poisson_ratio) / b.youngs_modulus);
}
// Hertz head-on: alpha_max = (15 m* v^2 / (16 E* sqrt(R*)))^(2/5), t_c = 2.94328 alpha_max / v.
double hertz_alpha(double mstar, double Rstar, double Es, double v) {
  return std::pow(15 * mstar * v * v / (16 * Es * std::sqrt(Rstar)), 0.4);
}
// Bound on the depth of the JKR energy well of one contact: 2 Nc (alpha_0 + |alpha_f|), where
// alpha_0 = 2.29 a_f^2 / R* is the zero-load overlap (a_0 = 18^(1/3) a_f).
double jkr_well_bound(double Es, double gamma, double Rstar) {
  if (!(gamma > 0)) return 0.0;
  physics::JkrNormal::Params p{Es, gamma, std::sqrt(M_PI * gamma / Es), std::sqrt(M_PI * gamma * Es)};
  const double af = physics::JkrNormal::separation_radius(p, Rstar);
  const double Nc = physics::JkrNormal::pulloff_force(p, Rstar);
  return 2.0 * Nc * (2.29 * af * af / Rstar + 3.0 * af * af / Rstar);
}

// Every particle array and every exported contact column is finite.
::testing::AssertionResult all_finite(const Simulation& sim) {
  std::string bad;
  sim.particles().for_each_field([&](std::string_view name, const auto& v) {
    for (size_t k = 0; k < v.size() && bad.empty(); ++k)
      if (!std::isfinite(double(v[k]))) bad = "particle field " + std::string(name);
  });
  for (bool walls : {false, true}) {
    const ContactState cs = sim.export_contacts(walls);
    for (const auto& c : cs.columns)
      for (double x : c.values)
        if (bad.empty() && !std::isfinite(x))
          bad = std::string(walls ? "wall" : "pair") + " contact column " + c.name;
  }
  if (!bad.empty()) return ::testing::AssertionFailure() << "non-finite " << bad;
  return ::testing::AssertionSuccess();
}

// Runs that did not blow up must end with every array finite: records the verdict.
void record_finite(const Simulation& sim, bool& finite, std::string& msg) {
  const auto f = all_finite(sim);
  finite = bool(f);
  if (!f) msg = f.message();
}

// ---- two-body head-on impact ------------------------------------------------------------------
struct ImpactCase {
  physics::Material mat = kHard;
  Law law{"hertz", "none"};
  double R = 1e-3;       // both spheres (R2 = ratio R)
  double ratio = 1.0;
  double v = 1.0;        // relative approach speed (m/s)
  double vt = 0.0;       // relative tangential speed (m/s), along y: oblique impact
  double dt_fraction = 0.1;
  double gamma = 0.0;    // surface energy (jkr)
  double energy_guard = 0.05;  // stability.max_energy_gain_fraction (0: off)
  uint64_t min_steps = 0;      // keep flying apart until this step (the guard checks every 100)
};
struct ImpactResult {
  bool blew_up = false;
  std::string error;
  bool separated = false;
  double ke0 = 0, ke1 = 0;     // before / at the end (after separation if separated)
  double well = 0;             // JKR well-depth bound (J)
  double alpha_pred = 0;       // Hertz-predicted max overlap / smaller radius
  uint64_t steps = 0;
  bool finite = true;
  std::string finite_msg;
};

// Two-body scenes run on one thread: the engine gives the same bits for any thread count, and
// fork/join per step costs more than two particles' work.
struct OneThread {
  int saved = omp_get_max_threads();
  OneThread() { omp_set_num_threads(1); }
  ~OneThread() { omp_set_num_threads(saved); }
};

ImpactResult head_on(const ImpactCase& c) {
  OneThread one;
  ImpactResult out;
  physics::Material m = c.mat;
  m.surface_energy = c.gamma;
  SceneSpec s;
  s.dim = 3;
  s.gravity = Vec3::Zero();
  s.materials = {m};
  s.normal_law = c.law.normal;
  s.tangential_law = c.law.tangential;
  s.max_energy_gain_fraction = c.energy_guard;
  const double R1 = c.R, R2 = c.R * c.ratio, Rmin = std::min(R1, R2), Rmax = std::max(R1, R2);
  const double m1 = sphere_mass(m, R1), m2 = sphere_mass(m, R2);
  const double mstar = m1 * m2 / (m1 + m2), Rstar = R1 * R2 / (R1 + R2);
  const double Es = estar(m, m);
  s.dt = c.dt_fraction * physics::rayleigh_time_step(m, Rmin);
  double alpha = hertz_alpha(mstar, Rstar, Es, c.v);
  double tc = 2.94328 * alpha / c.v;
  if (std::string(c.law.normal) == "linear_spring_dashpot") {  // t_c of Hertz at 1 m/s, fixed
    tc = 2.94328 * hertz_alpha(mstar, Rstar, Es, 1.0);
    alpha = c.v * tc / M_PI;
  }
  out.alpha_pred = alpha / Rmin;
  out.well = jkr_well_bound(Es, c.gamma, Rstar);
  const double gap = 2.0 * c.v * s.dt;  // touch after about two steps
  // velocities in the centre-of-mass frame
  const double w1 = m2 / (m1 + m2), w2 = -m1 / (m1 + m2);
  const Vec3 v1(c.v * w1, c.vt * w1, 0), v2(c.v * w2, c.vt * w2, 0);
  s.particles.push_back({Vec3(-R1 - gap / 2, 0, 0), v1, Vec3::Zero(), R1, 0, 0});
  s.particles.push_back({Vec3(R2 + gap / 2, 0, 0), v2, Vec3::Zero(), R2, 0, 0});
  const double L = 6 * Rmax + 2.0 * (c.v + std::abs(c.vt)) * s.dt * double(c.min_steps);
  s.lo = Vec3(-L, -L, -L), s.hi = Vec3(L, L, L);
  out.ke0 = 0.5 * m1 * v1.squaredNorm() + 0.5 * m2 * v2.squaredNorm();
  auto sim = make_simulation(s);
  const uint64_t max_steps = std::min<uint64_t>(200000, uint64_t(4.0 * tc / s.dt) + 200);
  const auto& P = sim->particles();
  try {
    bool touched = false;
    while (sim->step() < max_steps) {
      sim->run(1, {});
      const bool in = sim->pair_contact_count() > 0;
      touched = touched || in;
      if (touched && !in) {
        // Adhesive pairs may be within the detection range without force: require a real gap.
        const Vec3 dx(P.x[1] - P.x[0], P.y[1] - P.y[0], P.z[1] - P.z[0]);
        const double d = dx.norm() - R1 - R2;
        if (d > 0 && (!c.law.adhesive() || d > 0.1 * alpha)) {
          out.separated = true;
          if (sim->step() >= c.min_steps) break;
        }
      }
    }
  } catch (const RunError& e) {
    out.blew_up = true;
    out.error = e.what();
  }
  out.steps = sim->step();
  out.ke1 = sim->kinetic_energy();
  if (!out.blew_up) record_finite(*sim, out.finite, out.finite_msg);
  return out;
}

// The verdict of an impact: RunError, or bounded and energy-consistent.
::testing::AssertionResult impact_ok(const ImpactCase& c, const ImpactResult& r) {
  std::ostringstream where;
  where << c.law.name() << " E=" << c.mat.youngs_modulus << " R=" << c.R << " ratio=" << c.ratio
 << " v=" << c.v << " vt=" << c.vt << " gamma=" << c.gamma << " f=" << c.dt_fraction << ": ";
  if (r.blew_up) return ::testing::AssertionSuccess() << where.str() << "RunError " << r.error;
  if (!r.finite) return ::testing::AssertionFailure() << where.str() << r.finite_msg;
  if (!std::isfinite(r.ke1)) return ::testing::AssertionFailure() << where.str() << "KE not finite";
  const double ratio = r.ke1 / r.ke0;
  if (!r.separated && !(c.gamma > 0))
    return ::testing::AssertionFailure() << where.str() << "non-adhesive pair did not separate in "
                                         << r.steps << " steps";
  if (c.gamma > 0 || c.vt != 0) {  // adhesion or friction: energy can only be lost
    if (r.separated && ratio > 1 + kImpactEnergyTol)
      return ::testing::AssertionFailure() << where.str() << "impact gained energy: " << ratio;
    if (!r.separated && r.ke1 > r.ke0 * (1 + kImpactEnergyTol) + r.well)
      return ::testing::AssertionFailure() << where.str() << "bonded pair KE " << r.ke1
                                           << " above KE0 + well " << r.ke0 + r.well;
    return ::testing::AssertionSuccess();
  }
  if (std::abs(ratio - 1) > kImpactEnergyTol)
    return ::testing::AssertionFailure() << where.str() << "KE after/before = " << ratio;
  return ::testing::AssertionSuccess();
}

// ---- quasi-2D packing settling under gravity -------------------------------------------------
// Ballistic deposition in a box [0, width] x [0, ...): each sphere (in the given order) drops at
// a random x onto the floor or the first sphere it meets; all touch (gap 1e-6 relative) at rest.
std::vector<Vec3> deposit2d(const std::vector<double>& radii, double width, uint64_t seed) {
  std::vector<Vec3> X;
  uint64_t st = seed;
  auto u01 = [&] {
    uint64_t z = (st += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return double((z ^ (z >> 31)) >> 11) * 0x1.0p-53;
  };
  for (size_t k = 0; k < radii.size(); ++k) {
    const double r = radii[k];
    const double x = r * (1 + 1e-6) + (width - 2 * r * (1 + 1e-6)) * u01();
    double y = r * (1 + 1e-6);
    for (size_t j = 0; j < k; ++j) {
      const double rr = (r + radii[j]) * (1 + 1e-6), dx = x - X[j][0];
      if (std::abs(dx) < rr) y = std::max(y, X[j][1] + std::sqrt(rr * rr - dx * dx));
    }
    X.emplace_back(x, y, 0.0);
  }
  return X;
}

std::vector<double> shuffled(std::vector<double> r, uint64_t seed) {
  uint64_t st = seed;
  for (size_t k = r.size(); k > 1; --k) {
    st = st * 6364136223846793005ULL + 1442695040888963407ULL;
    std::swap(r[k - 1], r[size_t(st >> 33) % k]);
  }
  return r;
}

std::vector<double> table2_radii(double scale = 1.0) {  // 400 spheres
  std::vector<double> r;
  for (int c = 0; c < 5; ++c)
    for (int k = 0; k < int(std::lround(kTable2Count[c] * scale)); ++k) r.push_back(0.5 * kTable2Diam[c]);
  return shuffled(r, 11);
}

struct PackingCase {
  physics::Material mat = kHard;
  Law law{"hertz", "mindlin_deresiewicz"};
  std::vector<double> radii;
  double width = 0.02;
  double dt_fraction = 0.2;
  double gamma = 0.0;
  double jitter = 0.0;  // amplitude of uniform random initial velocity components (m/s)
  uint64_t steps = 2000;
};
struct PackingResult {
  bool blew_up = false;
  std::string error;
  uint64_t steps = 0;
  double ke = 0, bound = 0;  // final KE and its energy bound
  double wall_s = 0;
  bool finite = true;
  std::string finite_msg;
  size_t contacts = 0;
};

PackingResult settle(const PackingCase& c) {
  OneThread one;
  PackingResult out;
  physics::Material m = c.mat;
  m.surface_energy = c.gamma;
  SceneSpec s;
  s.dim = 2;
  s.materials = {m, kWall};
  s.normal_law = c.law.normal;
  s.tangential_law = c.law.tangential;
  const std::vector<Vec3> X = deposit2d(c.radii, c.width, 5);
  double rmin = 1e300, rmax = 0, top = 0;
  uint64_t st = 99;
  auto jit = [&] {
    st = st * 6364136223846793005ULL + 1442695040888963407ULL;
    return c.jitter * (2.0 * double(st >> 11) * 0x1.0p-53 - 1.0);
  };
  double ke0 = 0;
  for (size_t k = 0; k < X.size(); ++k) {
    const Vec3 v(jit(), jit(), 0.0);
    ke0 += 0.5 * sphere_mass(m, c.radii[k]) * v.squaredNorm();
    s.particles.push_back({X[k], v, Vec3::Zero(), c.radii[k], 0, 0});
    rmin = std::min(rmin, c.radii[k]), rmax = std::max(rmax, c.radii[k]);
    top = std::max(top, X[k][1] + c.radii[k]);
  }
  s.lo = Vec3(-2 * rmax, -2 * rmax, -1), s.hi = Vec3(c.width + 2 * rmax, 2 * top + 4 * rmax, 1);
  auto wall = [&](Vec3 p, Vec3 n, const char* name) {
    WallSpec w;
    w.name = name, w.point = p, w.normal = n, w.material = 1;
    s.walls.push_back(w);
  };
  wall(Vec3(0, 0, 0), Vec3(0, 1, 0), "floor");
  wall(Vec3(0, 0, 0), Vec3(1, 0, 0), "left");
  wall(Vec3(c.width, 0, 0), Vec3(-1, 0, 0), "right");
  s.dt = c.dt_fraction * rayleigh_time_step(s);
  auto sim = make_simulation(s);
  // JKR well per bonded contact, at most 3 per sphere in the plane (6 neighbours, counted twice)
  // plus its walls; E* and R* of the softest, largest pair bound it from above.
  const double well = jkr_well_bound(estar(m, m), c.gamma, rmax) * 4.0 * double(X.size());
  const auto t0 = std::chrono::steady_clock::now();
  try {
    sim->run(c.steps, {});
  } catch (const RunError& e) {
    out.blew_up = true;
    out.error = e.what();
  }
  out.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  out.steps = sim->step();
  const auto& P = sim->particles();
  double dpe = 0;
  for (size_t p = 0; p < P.size(); ++p) dpe += P.mass[p] * 9.81 * (X[P.id[p]][1] - P.y[p]);
  out.ke = sim->kinetic_energy();
  out.bound = 1.02 * std::max(ke0 + dpe, 0.0) + well + 1e-300;
  out.contacts = sim->pair_contact_count() + sim->wall_contact_count();
  if (!out.blew_up) record_finite(*sim, out.finite, out.finite_msg);
  return out;
}

::testing::AssertionResult packing_ok(const PackingCase& c, const PackingResult& r) {
  std::ostringstream where;
  where << c.law.name() << " E=" << c.mat.youngs_modulus << " n=" << c.radii.size()
        << " f=" << c.dt_fraction << " gamma=" << c.gamma << ": ";
  if (r.blew_up) return ::testing::AssertionSuccess() << where.str() << "RunError " << r.error;
  if (!r.finite) return ::testing::AssertionFailure() << where.str() << r.finite_msg;
  if (!(r.ke <= r.bound))
    return ::testing::AssertionFailure() << where.str() << "KE " << r.ke << " J above the energy bound "
                                         << r.bound << " J after " << r.steps << " steps";
  return ::testing::AssertionSuccess();
}

}  // namespace

// ---- impacts at the extremes --------------------------------------------------------------------

namespace {
// RunError is required when the Hertz-predicted overlap is far above the guard
// (max_overlap_fraction 0.1), a bounded result when it is far below; in between either.
void expect_impact(const ImpactCase& c) {
  const ImpactResult r = head_on(c);
  EXPECT_TRUE(impact_ok(c, r));
  if (r.alpha_pred > 0.2) {
    EXPECT_TRUE(r.blew_up) << c.law.name() << " E=" << c.mat.youngs_modulus << " v=" << c.v
                           << " predicted overlap " << r.alpha_pred;
  }
  if (r.alpha_pred < 0.05) {
    EXPECT_FALSE(r.blew_up) << c.law.name() << " E=" << c.mat.youngs_modulus << " R=" << c.R
                            << " v=" << c.v << ": " << r.error;
  }
}
}  // namespace

TEST(Stability, ModulusSweep1e5To1e12EndsBoundedOrInBlowUpError) {
  for (const Law& law : kLaws)
    for (double E = 1e5; E <= 1.01e12; E *= 10) {
      ImpactCase c;
      c.mat.youngs_modulus = E;
      c.law = law;
      c.R = 1e-3, c.v = 1.0, c.dt_fraction = 0.1;
      c.gamma = law.adhesive() ? 0.01 : 0.0;
      expect_impact(c);
    }
}

TEST(Stability, RadiusSweep1umTo10cmEndsBoundedAndEnergyConsistent) {
  for (const Law& law : kLaws)
    for (double R = 1e-6; R <= 0.101; R *= 10)
      for (double ratio : {1.0, 10.0}) {
        ImpactCase c;
        c.law = law;
        c.R = R, c.ratio = ratio, c.v = 1.0, c.dt_fraction = 0.1;
        c.gamma = law.adhesive() ? 0.01 : 0.0;
        expect_impact(c);
      }
}

TEST(Stability, VelocitySweep0p0001To100EndsBoundedOrInBlowUpError) {
  for (const Law& law : kLaws)
    for (const physics::Material& m : {kHard, kSoft})
      for (double v = 1e-4; v <= 101; v *= 10)
        for (double vt : {0.0, 1.0}) {
          ImpactCase c;
          c.mat = m, c.law = law;
          c.R = 5e-4, c.v = v, c.vt = vt * v, c.dt_fraction = 0.1;
          c.gamma = law.adhesive() ? 0.01 : 0.0;
          expect_impact(c);
        }
}

TEST(Stability, StrongAdhesionPairSticksOrReboundsWithoutEnergyGain) {
  // JKR up to gamma = 1 J/m^2 at R = 10 um: slow pairs stay bonded (bounded), fast ones rebound
  // having lost energy.
  for (const Law& law : kLaws) {
    if (!law.adhesive()) continue;
    for (const physics::Material& m : {kHard, kSoft})
      for (double gamma : {0.1, 1.0})
        for (double v : {1e-4, 1e-2, 1.0, 10.0})
          for (double vt : {0.0, 1.0}) {
            ImpactCase c;
            c.mat = m, c.law = law;
            c.R = 1e-5, c.v = v, c.vt = vt * v, c.dt_fraction = 0.1, c.gamma = gamma;
            expect_impact(c);
            if (v <= 1e-4) {
              const ImpactResult r = head_on(c);
              EXPECT_FALSE(r.separated) << "a 1e-4 m/s pair must stick at gamma " << gamma;
            }
          }
  }
}

TEST(Stability, TimeStepSweepImpactIsEnergyConsistentUpToRayleigh) {
  // Head-on impact of two of the smallest Table 2 spheres at 1 m/s (HARD); beyond dt_R the
  // result must still be RunError or bounded (finite), whatever its accuracy.
  for (const Law& law : kLaws)
    for (double f : {0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0}) {
      ImpactCase c;
      c.law = law;
      c.R = 0.5 * kTable2Diam[4], c.v = 1.0, c.dt_fraction = f;
      const ImpactResult r = head_on(c);
      EXPECT_TRUE(r.blew_up || r.finite) << r.finite_msg;
      if (f <= 0.5) {
        EXPECT_TRUE(impact_ok(c, r));
      }
    }
}

// The energy guard: a SOFT 1 m/s impact of the smallest spheres at 1.5 dt_R gains energy (the
// contact lasts ~2.9 dt_R, docs/stability.md); with the guard off it ends normally with the gain,
// with the default guard (5%) it ends in RunError naming the energy. At 0.1 dt_R it is silent.
TEST(Stability, EnergyGuardStopsAnImpactThatGainsEnergyAndIsSilentOtherwise) {
  int shown = 0;
  for (const Law& law : kLaws) {
    ImpactCase c;
    c.mat = kSoft, c.law = law;
    c.R = 0.5 * kTable2Diam[4], c.v = 1.0, c.dt_fraction = 1.5;
    c.energy_guard = 0.0, c.min_steps = 250;
    const ImpactResult off = head_on(c);
    if (off.blew_up) continue;  // the overlap guard got there first: nothing to show here
    ASSERT_TRUE(off.separated) << law.name();
    EXPECT_GT(off.ke1 / off.ke0, 1.05) << law.name() << ": the premise (an energy gain) fails";
    ++shown;
    c.energy_guard = 0.05;
    const ImpactResult on = head_on(c);
    EXPECT_TRUE(on.blew_up) << law.name();
    EXPECT_NE(on.error.find("mechanical energy"), std::string::npos) << on.error;
    c.dt_fraction = 0.1;
    const ImpactResult fine = head_on(c);
    EXPECT_FALSE(fine.blew_up) << law.name() << ": " << fine.error;
  }
  EXPECT_GE(shown, 5);  // observed: all six laws gain energy without tripping the overlap guard
}

// A finite but huge spin (1e200 rad/s: I w^2 overflows) on one of two touching spheres. M&D
// caps the contact's tangential force at mu N, so the step itself stays finite; the energy guard
// then names the particle whose energy is not finite, instead of a gain of -nan J.
TEST(Stability, EnergyGuardNamesTheParticleWhoseEnergyIsNotFinite) {
  OneThread one;
  SceneSpec s;
  s.dim = 3;
  s.gravity = Vec3::Zero();
  s.materials = {kHard};
  s.normal_law = "hertz", s.tangential_law = "mindlin_deresiewicz";
  const double R = 1e-3;
  s.dt = 0.1 * physics::rayleigh_time_step(kHard, R);
  s.particles.push_back({Vec3(-R, 0, 0), Vec3::Zero(), Vec3::Zero(), R, 0, 0});
  s.particles.push_back({Vec3(R - 1e-7, 0, 0), Vec3::Zero(), Vec3(0, 0, 1e200), R, 0, 0});
  s.lo = Vec3(-6 * R, -6 * R, -6 * R), s.hi = Vec3(6 * R, 6 * R, 6 * R);
  auto sim = make_simulation(s);
  std::string error;
  try {
    sim->run(200, {});
  } catch (const RunError& e) {
    error = e.what();
  }
  EXPECT_NE(error.find("mechanical energy is not finite at step 1 "), std::string::npos) << error;
  EXPECT_NE(error.find("particle id 1 has velocity"), std::string::npos) << error;
  EXPECT_NE(error.find("spin (0, 0, 1e+200) rad/s"), std::string::npos) << error;
  EXPECT_EQ(error.find("nan"), std::string::npos) << error;
}

// ---- packings ----------------------------------------------------------------------------------

TEST(Stability, SizeRatio10To1PackingSettlesBoundedForEveryLaw) {
  // 16 spheres of R = 0.5 mm among 200 of R = 0.05 mm, deposited in a 6 mm quasi-2D box, SOFT,
  // 0.2 dt_R of the small ones, 3000 steps under gravity.
  std::vector<double> radii(16, 5e-4);
  radii.insert(radii.end(), 200, 5e-5);
  radii = shuffled(radii, 3);
  for (const Law& law : kLaws) {
    PackingCase c;
    c.mat = kSoft, c.law = law, c.radii = radii, c.width = 6e-3, c.dt_fraction = 0.2;
    c.gamma = law.adhesive() ? 0.01 : 0.0;
    c.steps = 3000;
    const PackingResult r = settle(c);
    EXPECT_TRUE(packing_ok(c, r));
    EXPECT_FALSE(r.blew_up) << r.error;
    EXPECT_GT(r.contacts, 0u);
  }
}

TEST(Stability, TimeStepSweepPackingBoundedUpToRayleighAndBlowsUpFarBeyond) {
  // 200 Table 2 spheres (HARD, paper law) deposited in a 10 mm quasi-2D box with random velocity
  // components up to 0.5 m/s, 3000 steps: bounded and energy-consistent from 0.05 to 1 dt_R;
  // at 5 and 10 dt_R the run ends in RunError, within the first few hundred steps.
  for (double f : {0.05, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0}) {
    PackingCase c;
    c.mat = kHard, c.radii = table2_radii(0.5), c.width = 0.01, c.dt_fraction = f;
    c.jitter = 0.5, c.steps = 3000;
    const PackingResult r = settle(c);
    EXPECT_TRUE(packing_ok(c, r));
    if (f <= 1.0) {
      EXPECT_FALSE(r.blew_up) << "f = " << f << ": " << r.error;
    }
    if (f >= 5.0) {
      EXPECT_TRUE(r.blew_up) << "f = " << f << ": KE " << r.ke << " bound " << r.bound;
      EXPECT_LT(r.steps, 500u);
    }
  }
}

TEST(Stability, StrongAdhesionAgglomerateStaysBounded) {
  // 36 spheres of R = 10 um (+-0.5%) on a 6 x 6 grid of pitch 2.02 R in uniform compression
  // v = -k x, neighbours approaching at k pitch = 0.015 m/s (below the sticking speed, ~0.04 m/s
  // for HARD at gamma = 0.1), no gravity: JKR with gamma up to 1 J/m^2 agglomerates them into
  // one bonded cluster that stays bounded. The snap-in of SOFT at gamma = 1 overshoots to
  // overlaps ~0.1 R (the JKR zero-load overlap alone is 0.03 R), so the guard is raised to 0.2.
  for (const Law& law : kLaws) {
    if (!law.adhesive()) continue;
    for (const physics::Material& m0 : {kHard, kSoft})
      for (double gamma : {0.1, 1.0}) {
        physics::Material m = m0;
        m.surface_energy = gamma;
        SceneSpec s;
        s.dim = 2;
        s.gravity = Vec3::Zero();
        s.materials = {m};
        s.normal_law = law.normal, s.tangential_law = law.tangential;
        s.damping = 2000;  // 1/s
        s.max_overlap_fraction = 0.2;
        const double R = 1e-5, pitch = 2.02 * R;
        uint64_t st = 7;
        auto u = [&] {
          st = st * 6364136223846793005ULL + 1442695040888963407ULL;
          return double(st >> 11) * 0x1.0p-53;
        };
        for (int i = 0; i < 6; ++i)
          for (int j = 0; j < 6; ++j) {
            const Vec3 x((i - 2.5) * pitch, (j - 2.5) * pitch, 0);
            const Vec3 v = -(0.015 / pitch) * x;
            s.particles.push_back({x, v, Vec3::Zero(), R * (0.995 + 0.01 * u()), 0, 0});
          }
        s.lo = Vec3(-20 * pitch, -20 * pitch, -1), s.hi = Vec3(20 * pitch, 20 * pitch, 1);
        s.dt = 0.2 * rayleigh_time_step(s);
        OneThread one;
        auto sim = make_simulation(s);
        const double ke0 = sim->kinetic_energy();
        const double well = 3.0 * 36 * jkr_well_bound(estar(m, m), gamma, 0.51 * R);
        const uint64_t steps = 20000;  // HARD: 2x the time for the widest gap to close
        std::string err;
        try {
          sim->run(steps, {});
        } catch (const RunError& e) {
          err = e.what();
        }
        ASSERT_TRUE(err.empty()) << law.name() << " gamma " << gamma << ": " << err;
        EXPECT_TRUE(all_finite(*sim));
        EXPECT_LE(sim->kinetic_energy(), ke0 + well);
        EXPECT_GE(sim->pair_contact_count(), 35u) << law.name() << " gamma " << gamma
                                                  << ": the cluster did not agglomerate";
        // Bounded: no sphere left the cluster, each keeps a bond. (Where the bonded cluster comes
        // to rest is history: with exact gross sliding in the M&D rules the SOFT gamma = 1 cluster
        // settles with a radius of gyration 2.86 pitch instead of 2.37, at rest, 53 bonds.)
        std::vector<int> bonds(36, 0);
        const ContactState c = sim->export_contacts(false);
        for (size_t k = 0; k < c.a.size(); ++k) ++bonds[c.a[k]], ++bonds[c.b[k]];
        for (int id = 0; id < 36; ++id)
          EXPECT_GE(bonds[id], 1) << law.name() << " " << m.name << " gamma " << gamma << ": sphere " << id << " left";
      }
  }
}

// ---- the measurement (disabled by default; docs/stability.md) -------------------------------

namespace {

// Largest f in [lo, 32] with stable(f), bisected to 2% between the last stable and first
// unstable point of the ladder lo, 2 lo, 4 lo, ...
double largest_stable(const std::function<bool(double)>& stable, double lo = 0.125) {
  if (!stable(lo)) return 0.0;
  double a = lo, b = 2 * lo;
  while (b <= 32 && stable(b)) a = b, b *= 2;
  if (b > 32) return a;
  while (b / a > 1.02) {
    const double mid = std::sqrt(a * b);
    (stable(mid) ? a : b) = mid;
  }
  return a;
}

}  // namespace

TEST(DISABLED_StabilityScan, LargestStableDtFractionPerLaw) {
  struct Mat {
    const char* name;
    physics::Material m;
  };
  const Mat mats[2] = {{"HARD", kHard}, {"SOFT", kSoft}};
  std::printf("| law | material | impact: bounded | impact: 1%% energy | packing at rest | "
              "packing agitated |\n|---|---|---|---|---|---|\n");
  for (const Law& law : kLaws) {
    const double gamma = law.adhesive() ? 0.01 : 0.0;  // paper ADHE
    for (const Mat& mt : mats) {
      // (a) head-on impact of two of the smallest Table 2 spheres at 1 m/s. Bounded: no
      // RunError, separated, KE after / before <= 1.1. Accurate: KE after / before within 0.01
      // of its value at 0.02 dt_R.
      ImpactCase ic;
      ic.mat = mt.m, ic.law = law, ic.R = 0.5 * kTable2Diam[4], ic.v = 1.0, ic.gamma = gamma;
      ic.dt_fraction = 0.02;
      const ImpactResult ref = head_on(ic);
      const double ref_ratio = ref.ke1 / ref.ke0;
      auto impact = [&](double f, bool accurate) {
        ImpactCase k = ic;
        k.dt_fraction = f;
        const ImpactResult r = head_on(k);
        const double q = r.ke1 / r.ke0;
        return !r.blew_up && r.finite && r.separated &&
               (accurate ? std::abs(q - ref_ratio) < 0.01 : q <= 1.1);
      };
      const double fb = largest_stable([&](double f) { return impact(f, false); });
      const double fa = largest_stable([&](double f) { return impact(f, true); });
      // (b) 400 Table 2 spheres deposited in a 20 mm quasi-2D box, 3000 steps, at rest or with
      // random velocity components up to 0.5 m/s. Stable: no RunError, KE within the bound.
      double fp[2];
      for (int j = 0; j < 2; ++j) {
        PackingCase pc;
        pc.mat = mt.m, pc.law = law, pc.radii = table2_radii(), pc.gamma = gamma, pc.steps = 3000;
        pc.jitter = j == 0 ? 0.0 : 0.5;
        fp[j] = largest_stable([&](double f) {
          PackingCase k = pc;
          k.dt_fraction = f;
          const PackingResult r = settle(k);
          return !r.blew_up && r.finite && r.ke <= r.bound;
        });
      }
      std::printf("| %s | %s | %.3g | %.3g | %.3g | %.3g |\n", law.name().c_str(), mt.name, fb,
                  fa, fp[0], fp[1]);
      std::fflush(stdout);
    }
  }
}

TEST(DISABLED_StabilityScan, FrictionlessSoftAgitatedEnergyRatio) {
  // The frictionless SOFT agitated packing has no dissipation: its "bound" is energy drift.
  for (double f : {0.1, 0.2, 0.3, 0.5, 0.8, 1.0, 1.5}) {
    PackingCase c;
    c.mat = kSoft, c.law = {"hertz", "none"}, c.radii = table2_radii(), c.jitter = 0.5;
    c.steps = 3000, c.dt_fraction = f;
    const PackingResult r = settle(c);
    std::printf("f=%g blew_up=%d steps=%llu KE/bound=%.4f %s\n", f, int(r.blew_up),
                (unsigned long long)r.steps, r.ke / r.bound, r.error.substr(0, 50).c_str());
  }
}

// ---- dt = "auto" and the stable-fraction warning (io/config.cpp, physics/stability.hpp) -------

namespace {
// Two SOFT spheres (paper Table 1), quasi-2D; the [time] section is appended by each test.
const char* kTwoSoft = R"(
[run]
dimension = 2
steps = 10
[domain]
lo = [-0.01, -0.01]
hi = [0.01, 0.01]
[contact]
normal = "hertz"
tangential = "mindlin_deresiewicz"
[[materials]]
name = "soft"
density = 2650.0
youngs_modulus = 7e7
poisson_ratio = 0.25
friction = 0.35
[[particles.explicit]]
position = [0.0, 0.0]
radius = 5e-4
material = "soft"
[[particles.explicit]]
position = [0.002, 0.0]
radius = 5e-4
material = "soft"
)";
std::string num(double x) {
  std::ostringstream o;
  o.precision(17);
  o << x;
  return o.str();
}
io::RunConfig load_time(const std::string& time_section, const std::vector<std::string>& sets = {}) {
  return io::load_config_text(std::string(kTwoSoft) + "[time]\n" + time_section + "\n", "t.toml", sets);
}
}  // namespace

TEST(StabilityConfig, DtAutoIsSafetyFractionTimesRayleighStepDefault02) {
  const io::RunConfig rc = load_time("dt = \"auto\"");
  EXPECT_NEAR(rc.dt_fraction, 0.2, 1e-12);
  EXPECT_NEAR(rc.scene.dt, 0.2 * rc.rayleigh_dt, 1e-20);
  EXPECT_NE(rc.resolved_toml.find("safety_fraction = 0.2"), std::string::npos);
  EXPECT_TRUE(rc.warnings.empty());
  const io::RunConfig r2 = load_time("dt = \"auto\"\nsafety_fraction = 0.05");
  EXPECT_NEAR(r2.dt_fraction, 0.05, 1e-12);
}

TEST(StabilityConfig, BadAutoDtAndStraySafetyFractionAreRejected) {
  EXPECT_THROW(load_time("dt = \"fast\""), InputError);
  EXPECT_THROW(load_time("dt = \"auto\"\nsafety_fraction = 0.0"), InputError);
  EXPECT_THROW(load_time("dt = 1e-7\nsafety_fraction = 0.2"), InputError);
  EXPECT_THROW(load_time("dt = \"auto\"\nsafety_fraction = 2.0"), InputError);  // above dt_R
  EXPECT_NO_THROW(load_time("dt = \"auto\"\nsafety_fraction = 2.0\nallow_above_rayleigh = true"));
}

TEST(StabilityConfig, DtAboveMeasuredStableFractionRecordsAWarning) {
  const double limit = physics::measured_stable_fraction("hertz", "mindlin_deresiewicz", 7e7);
  ASSERT_GT(limit, 0.0);
  const io::RunConfig below = load_time("dt_fraction = " + num(0.9 * limit));
  EXPECT_TRUE(below.warnings.empty());
  const io::RunConfig above = load_time("dt_fraction = " + num(1.05 * limit));
  ASSERT_EQ(above.warnings.size(), 1u);
  EXPECT_NE(above.warnings[0].find("hertz + mindlin_deresiewicz"), std::string::npos);
  EXPECT_NE(above.warnings[0].find("docs/stability.md"), std::string::npos);
  // an absolute dt is judged the same way; so is dt = "auto" with a large safety fraction
  const io::RunConfig abs_dt = load_time("dt = " + num(1.05 * limit * below.rayleigh_dt));
  EXPECT_EQ(abs_dt.warnings.size(), 1u);
  const io::RunConfig aut = load_time("dt = \"auto\"\nsafety_fraction = " + num(1.05 * limit));
  EXPECT_EQ(aut.warnings.size(), 1u);
  // HARD: its measured limit is higher, the same fraction passes
  const io::RunConfig hard = load_time("dt_fraction = " + num(1.05 * limit),
                                       {"materials.0.youngs_modulus=7e10"});
  EXPECT_TRUE(hard.warnings.empty());
}

TEST(StabilityConfig, RunLogCarriesTheWarning) {
  namespace fs = std::filesystem;
  const fs::path d = fs::temp_directory_path() / ("granaria_stab_warn_" + std::to_string(::getpid()));
  fs::remove_all(d);
  const std::string quick = std::string(GRANARIA_SOURCE_DIR) + "/configs/quick.toml";
  const std::string cmd = std::string(GRANARIA_BINARY) + " run " + quick +
                          " --steps 5 --set time.dt_fraction=1.0 --out " + d.string() + " >/dev/null 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0);
  std::ifstream f(d / "run.log");
  std::stringstream ss;
  ss << f.rdbuf();
  EXPECT_NE(ss.str().find("[warning]"), std::string::npos) << ss.str();
  EXPECT_NE(ss.str().find("largest stable fraction"), std::string::npos);
  fs::remove_all(d);
}
