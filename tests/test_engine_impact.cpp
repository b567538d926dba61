// Hertz contacts through the full engine step loop, against the analytic oracles of
// contact-physics.md §1.3 (Hertz; Timoshenko & Goodier) and the static Hertz solution.
#include <gtest/gtest.h>

#include <cmath>

#include "engine/simulation.hpp"

using namespace granaria;

namespace {

struct Impact {
  double duration = 0, max_overlap = 0, max_force = 0, restitution = 0;
};

struct Oracle {
  double alpha_max, f_max, t_c;
};

// Hertz head-on oracle: alpha_max = (15 m* v^2 / (16 E* sqrt(R*)))^(2/5), t_c = 2.94328 alpha/v.
Oracle hertz_oracle(double mstar, double Rstar, double Estar, double v) {
  Oracle o;
  o.alpha_max = std::pow(15 * mstar * v * v / (16 * Estar * std::sqrt(Rstar)), 0.4);
  o.f_max = 4.0 / 3.0 * Estar * std::sqrt(Rstar) * std::pow(o.alpha_max, 1.5);
  o.t_c = 2.94328 * o.alpha_max / v;
  return o;
}

SceneSpec impact_scene(const physics::Material& mat, double R) {
  SceneSpec s;
  s.dim = 3;
  s.gravity = Vec3::Zero();
  s.materials = {mat};
  s.tangential_law = "none";
  s.lo = Vec3(-10 * R, -10 * R, -10 * R), s.hi = Vec3(10 * R, 10 * R, 10 * R);
  return s;
}

// Runs until the contact ends; overlap(sim) gives the current overlap, relv(sim) the
// relative normal velocity (positive = separating).
template <class Ov, class Rv, class Fn>
Impact run_until_separated(Simulation& sim, double v, Ov overlap, Rv relv, Fn force) {
  Impact r;
  bool in = false;
  double t_in = 0;
  while (sim.step() < 1000000) {
    sim.run(1, {});
    const double ov = overlap();
    if (ov > 0 && !in) in = true, t_in = sim.time() - sim.dt();
    if (in) r.max_overlap = std::max(r.max_overlap, ov), r.max_force = std::max(r.max_force, force());
    if (in && ov <= 0) {
      r.duration = sim.time() - sim.dt() - t_in;
      break;
    }
  }
  r.restitution = relv() / v;
  return r;
}

Impact sphere_sphere(const physics::Material& mat, double R, double v, double dt_frac) {
  SceneSpec s = impact_scene(mat, R);
  const double gap = 1e-3 * R;
  s.particles.push_back({Vec3(-R - gap, 0, 0), Vec3(v / 2, 0, 0), Vec3::Zero(), R, 0, 0});
  s.particles.push_back({Vec3(R + gap, 0, 0), Vec3(-v / 2, 0, 0), Vec3::Zero(), R, 0, 0});
  const double m = 4.0 / 3.0 * M_PI * mat.density * R * R * R;
  const double Es = mat.youngs_modulus / (2 * (1 - mat.poisson_ratio * mat.poisson_ratio));
  s.dt = dt_frac * hertz_oracle(m / 2, R / 2, Es, v).t_c;
  auto sim = make_simulation(s);
  const auto& P = sim->particles();
  auto idx = [&](uint32_t id) { return P.id[0] == id ? 0 : 1; };
  return run_until_separated(
      *sim, v, [&] { return 2 * R - std::abs(P.x[idx(1)] - P.x[idx(0)]); },
      [&] { return P.vx[idx(1)] - P.vx[idx(0)]; }, [&] { return std::abs(P.fx[0]); });
}

// Sphere onto a plane of a 1e6 times stiffer material: E* = E/(1-nu^2) to 1e-6 (rigid wall).
Impact sphere_wall(const physics::Material& mat, double R, double v, double dt_frac) {
  SceneSpec s = impact_scene(mat, R);
  physics::Material rigid = mat;
  rigid.name = "rigid";
  rigid.youngs_modulus = mat.youngs_modulus * 1e6;
  s.materials.push_back(rigid);
  WallSpec w;
  w.point = Vec3(-R - 1e-3 * R, 0, 0);
  w.normal = Vec3(1, 0, 0);
  w.material = 1;
  s.walls.push_back(w);
  s.particles.push_back({Vec3(0, 0, 0), Vec3(-v, 0, 0), Vec3::Zero(), R, 0, 0});
  const double m = 4.0 / 3.0 * M_PI * mat.density * R * R * R;
  const double Es = mat.youngs_modulus / (1 - mat.poisson_ratio * mat.poisson_ratio);
  s.dt = dt_frac * hertz_oracle(m, R, Es, v).t_c;
  auto sim = make_simulation(s);
  const auto& P = sim->particles();
  const double wx = w.point[0];
  return run_until_separated(
      *sim, v, [&] { return R - (P.x[0] - wx); }, [&] { return P.vx[0]; },
      [&] { return std::abs(P.fx[0]); });
}

}  // namespace

TEST(Hertz, HeadOnSphereSphereImpactMatchesAnalytic) {
  // Chung & Ooi (2011) test 1, glass R = 0.01 m at 10 m/s each: alpha 2.741e-4 m,
  // F 1.0697e4 N, t_c 4.034e-5 s (contact-physics.md §1.3 table).
  const physics::Material glass{"glass", 2800, 4.8e10, 0.20, 0.0, 0.0};
  const Impact r = sphere_sphere(glass, 0.010, 20.0, 0.002);
  EXPECT_NEAR(r.restitution, 1.0, 1e-4);
  EXPECT_NEAR(r.max_overlap / 2.741e-4, 1.0, 1e-2);
  EXPECT_NEAR(r.max_force / 1.0697e4, 1.0, 1e-2);
  EXPECT_NEAR(r.duration / 4.034e-5, 1.0, 1e-2);
}

TEST(Hertz, HeadOnSphereWallImpactMatchesAnalytic) {
  // Chung & Ooi (2011) test 2, Al alloy R = 0.1 m at 0.2 m/s on a rigid plane:
  // alpha 4.972e-5 m, F 1.1370e4 N, t_c 7.317e-4 s.
  const physics::Material al{"al", 2699, 7.0e10, 0.30, 0.0, 0.0};
  const Impact r = sphere_wall(al, 0.10, 0.2, 0.002);
  EXPECT_NEAR(r.restitution, 1.0, 1e-4);
  EXPECT_NEAR(r.max_overlap / 4.972e-5, 1.0, 1e-2);
  EXPECT_NEAR(r.max_force / 1.1370e4, 1.0, 1e-2);
  EXPECT_NEAR(r.duration / 7.317e-4, 1.0, 1e-2);
}

TEST(Hertz, SphereRestingOnWallHasStaticHertzOverlap) {
  // Static Hertz: m g = (4/3) E* sqrt(R) alpha^(3/2). Settled with mass-proportional damping.
  const physics::Material mat{"m", 2650, 7e7, 0.25, 0.35, 0.0};
  const double R = 5e-4;
  SceneSpec s = impact_scene(mat, R);
  s.gravity = Vec3(0, -9.81, 0);
  s.tangential_law = "mindlin_noslip";
  s.damping = 2e4;  // 1/s: strongly damped so it settles in a few contact periods
  WallSpec w;
  w.point = Vec3(0, -R, 0);
  w.normal = Vec3(0, 1, 0);
  s.walls.push_back(w);
  s.particles.push_back({Vec3(0, 0, 0), Vec3::Zero(), Vec3::Zero(), R, 0, 0});
  const double Es = 1.0 / (2 * (1 - 0.25 * 0.25) / 7e7);
  const double m = 4.0 / 3.0 * M_PI * 2650 * R * R * R;
  const double alpha = std::pow(m * 9.81 / (4.0 / 3.0 * Es * std::sqrt(R)), 2.0 / 3.0);
  const double tc = 2.86827 * std::pow(m * m / (R * Es * Es * 0.01), 0.2);
  s.dt = tc / 200;
  auto sim = make_simulation(s);
  sim->run(20000, {});  // 0.015 s: about 150 damping times 2/c
  const double ov = R - (sim->particles().y[0] - (-R));
  EXPECT_NEAR(ov / alpha, 1.0, 5e-3);
  EXPECT_LT(std::abs(sim->particles().vy[0]), 1e-6);
}

// Newton's cradle of three spheres in 3D: B hits A, which takes B's velocity and hits C while
// the pair A-B, separated by much less than the skin, is still in the neighbour list. Every
// pair force acts equally and oppositely, so the total momentum stays m v to rounding. A slot
// out of range that still fed its last contact force to the gather would push A alone.
TEST(Hertz, CradleConservesMomentumWhileASeparatedPairIsListed) {
  const physics::Material mat{"hard", 2650.0, 7.0e10, 0.25, 0.35};
  const double R = 1e-3, v = 0.5, g = 1e-2 * R;
  SceneSpec s = impact_scene(mat, R);
  s.particles.push_back({Vec3(-2 * R - g, 0, 0), Vec3::Zero(), Vec3::Zero(), R, 0, 0});    // C
  s.particles.push_back({Vec3(0, 0, 0), Vec3::Zero(), Vec3::Zero(), R, 0, 0});             // A
  s.particles.push_back({Vec3(2 * R + 1e-3 * R, 0, 0), Vec3(-v, 0, 0), Vec3::Zero(), R, 0, 0});  // B
  const double m = 4.0 / 3.0 * M_PI * mat.density * R * R * R;
  const double Es = mat.youngs_modulus / (2 * (1 - mat.poisson_ratio * mat.poisson_ratio));
  s.dt = 0.01 * hertz_oracle(m / 2, R / 2, Es, v).t_c;
  auto sim = make_simulation(s);
  const auto& P = sim->particles();
  double worst = 0, vc = 0;
  for (int k = 0; k < 20000 && vc < 0.99 * v; ++k) {
    sim->run(1, {});
    double p = 0;
    for (size_t q = 0; q < 3; ++q) p += P.vx[q];
    worst = std::max(worst, std::abs(p + v));
    for (size_t q = 0; q < 3; ++q)
      if (P.id[q] == 0) vc = -P.vx[q];
  }
  EXPECT_GT(vc, 0.99 * v);  // C leaves with (nearly) all of B's velocity
  EXPECT_LT(worst, 1e-12 * v);
}
