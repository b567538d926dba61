// The M&D step carries two derived quantities from one step to the next (physics/
// mindlin_deresiewicz.hpp): last step's contact radius (for (N0/N)^(2/3) = (a0/a)^2) and, in
// quasi-2D, theta at the step's end (theta^3 = 1 - w/C at the next step's start). Both are the
// same numbers, in exact arithmetic, as recomputing them from N, T, T* and T** -- so a run that
// forgets them before every step must give the same forces to rounding.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "physics/mindlin_deresiewicz.hpp"
#include "physics/thornton_adhesive_tangential.hpp"

using namespace granaria;
using namespace granaria::physics;

namespace {

// Paper's glass at R* = 0.15 mm over one contact of 400 steps: Hertz overlap A sin(pi t / tc),
// tangential displacement whose rate Vt (cos(1.3 pi t / tc) - 0.2) [+ an out-of-line part in
// 3D] slides, sticks, reverses (Masing) and slides back. Returns the largest |T - T_forgetful|
// over mu N along the contact, and counts the steps that slid and that reversed.
struct Outcome {
  double worst = 0;
  int slid = 0, reversals = 0;
};

Outcome run(bool planar) {
  const double Estar = 3.5e10, Gstar = 1.4e10, Rstar = 1.5e-4, mu = 0.35;
  const double A = 6.3e-7, tc = 2.16e-6, Vt = 0.2;
  const int steps = 400;
  const double dt = tc / steps;
  MdState carried, forgetful;
  double N_prev = 0;
  int last_branch = 0;
  Outcome o;
  for (int k = 1; k < steps; ++k) {
    const double t = k * dt;
    const double ov = A * std::sin(M_PI * t / tc);
    const double a = std::sqrt(Rstar * ov);
    const double N = 4.0 * Estar * a * a * a / (3.0 * Rstar);
    const double rate = Vt * (std::cos(1.3 * M_PI * t / tc) - 0.2);
    // The normal turns slowly in the xy-plane (the tangent line turns with it).
    const double phi = 0.3 * t / tc;
    const Vec3 n(std::cos(phi), std::sin(phi), 0.0), tl(-n[1], n[0], 0.0);
    Vec3 dd = rate * dt * tl;
    if (!planar) dd += 0.3 * Vt * std::sin(2.0 * M_PI * t / tc) * dt * Vec3(0, 0, 1);
    const double a_onset = k == 1 ? (2.0 / 3.0) * a : 0.0;
    forgetful.a_prev = 0.0, forgetful.theta = -1.0;  // recompute both from the state
    const Vec3 T1 = md_step_for(planar, Gstar, mu, N, N - N_prev, a, n, dd, a_onset, carried);
    const Vec3 T2 = md_step_for(planar, Gstar, mu, N, N - N_prev, a, n, dd, a_onset, forgetful);
    N_prev = N;
    o.worst = std::max(o.worst, (T1 - T2).norm() / (mu * N));
    o.slid += carried.branch == 0 && carried.Tstar == 0.0 && T1.norm() >= (1 - 1e-12) * mu * N;
    o.reversals += carried.branch != last_branch && carried.branch == 1;
    last_branch = carried.branch;
  }
  return o;
}

}  // namespace

TEST(MdCarriedState, PlanarStepWithCarriedRadiusAndThetaEqualsRecomputingThem) {
  const Outcome o = run(true);
  EXPECT_GT(o.slid, 20);  // the path exercises sliding, micro-slip and a reversal
  EXPECT_GE(o.reversals, 1);
  EXPECT_LT(o.worst, 1e-12);
}

TEST(MdCarriedState, SpatialStepWithCarriedRadiusEqualsRecomputingIt) {
  const Outcome o = run(false);
  EXPECT_GE(o.reversals, 1);
  EXPECT_LT(o.worst, 1e-12);
}

// Thornton's peeled regime hands M&D the radius of N + 2 Nc, which also goes as (N + 2 Nc)^(1/3):
// the carried radius is exact there too (the JKR radius would not be).
TEST(MdCarriedState, PeeledAdhesiveStepWithCarriedStateEqualsRecomputingIt) {
  ThorntonAdhesiveTangential::Params p{1.4e10, 3.5e10, 0.35};
  ThorntonAdhesiveTangential::History carried, forgetful;
  carried.peeled = forgetful.peeled = 1;
  const double Rstar = 1.5e-4, Nc = 3.0 * M_PI * 0.05 * Rstar, dt = 5.4e-9;
  double N_prev = 0, worst = 0;
  for (int k = 1; k < 400; ++k) {
    const double t = k * dt;
    ContactGeom g;
    g.Rstar = Rstar, g.dt = dt, g.planar = true, g.n = Vec3(1, 0, 0);
    g.vt = Vec3(0, 0.2 * (std::cos(1.3 * M_PI * k / 400.0) - 0.2), 0);
    NormalResult nr;
    nr.active = true;
    nr.N = 5.0 * Nc * std::sin(M_PI * k / 400.0) - 0.5 * Nc;  // through tension and back
    nr.Nc = Nc;
    nr.dN = nr.N - N_prev;
    nr.a = 1e-6;  // (the JKR radius; the peeled rules use their own)
    N_prev = nr.N;
    (void)t;
    forgetful.md.a_prev = 0.0, forgetful.md.theta = -1.0;
    const Vec3 T1 = ThorntonAdhesiveTangential::compute(p, g, nr, carried);
    const Vec3 T2 = ThorntonAdhesiveTangential::compute(p, g, nr, forgetful);
    worst = std::max(worst, (T1 - T2).norm() / (p.mu * (nr.N + 2.0 * Nc)));
  }
  EXPECT_GT(carried.md.a_prev, 0.0);
  EXPECT_LT(worst, 1e-12);
}

// A carried radius that does not go with the carried normal force (a packing made with other
// elastic constants: the radius is geometry, N_prev scales with E*) must not be used: the step
// then recomputes (N0/N)^(2/3) from the slip limits, as it does with no radius at all.
TEST(MdCarriedState, RadiusInconsistentWithTheSlipLimitIsNotUsed) {
  const double Estar = 3.5e10, Gstar = 1.4e10, Rstar = 1.5e-4, mu = 0.35, dt = 5.4e-9;
  MdState h;
  double N_prev = 0;
  const Vec3 n(1, 0, 0);
  auto hertz = [&](double ov, double& a) {
    a = std::sqrt(Rstar * ov);
    return 4.0 * Estar * a * a * a / (3.0 * Rstar);
  };
  for (int k = 1; k <= 150; ++k) {  // load and shear into micro-slip
    double a;
    const double N = hertz(6.3e-7 * std::sin(M_PI * k / 400.0), a);
    md_step_for(true, Gstar, mu, N, N - N_prev, a, n, Vec3(0, 0.05 * dt, 0), k == 1 ? a : 0.0, h);
    N_prev = N;
  }
  double a;
  const double N = hertz(6.3e-7 * std::sin(M_PI * 151 / 400.0), a);
  MdState wrong = h, none = h;
  wrong.a_prev *= 10.0;  // a radius that does not go with N_prev
  none.a_prev = 0.0;
  const Vec3 T1 = md_step_for(true, Gstar, mu, N, N - N_prev, a, n, Vec3(0, 0.05 * dt, 0), 0.0, wrong);
  const Vec3 T2 = md_step_for(true, Gstar, mu, N, N - N_prev, a, n, Vec3(0, 0.05 * dt, 0), 0.0, none);
  EXPECT_LT((T1 - T2).norm(), 1e-12 * mu * N);
  EXPECT_GT(h.a_prev, 0.0);
}
