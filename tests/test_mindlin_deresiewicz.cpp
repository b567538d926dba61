// Mindlin-Deresiewicz with loading history (physics/mindlin_deresiewicz.hpp) against the
// constant-N closed forms of contact-physics.md §2.2, plus invariants under varying N.
#include <gtest/gtest.h>

#include <cmath>

#include "physics/mindlin_deresiewicz.hpp"

using namespace granaria;
using namespace granaria::physics;

namespace {
struct Rig {
  MaterialPair mp;
  MindlinDeresiewicz::Params p;
  MindlinDeresiewicz::History h;
  double Rstar = 1e-3, N_prev = 0;
  Rig() {
    Material m;
    m.density = 2650, m.youngs_modulus = 7e10, m.poisson_ratio = 0.25;
    mp = mix(m, m, 0.3, 0);
    p = MindlinDeresiewicz::Params::from(mp);
  }
  double a(double N) const { return std::cbrt(3 * Rstar * N / (4 * mp.Estar)); }
  Vec3 step(double N, const Vec3& dd, const Vec3& n = Vec3(1, 0, 0)) {
    ContactGeom g;
    g.n = n, g.dt = 1, g.vt = dd;
    NormalResult nr;
    nr.active = true, nr.N = N, nr.a = a(N), nr.dN = N - N_prev;
    N_prev = N;
    return MindlinDeresiewicz::compute(p, g, nr, h);
  }
};
}  // namespace

TEST(MindlinDeresiewicz, VirginLoadingMatchesClosedForm) {
  Rig r;
  const double N = 2.0, muN = 0.3 * N;
  const double dmu = 3 * 0.3 * N / (16 * r.mp.Gstar * r.a(N));
  r.step(N, Vec3::Zero());
  double d = 0;
  for (int k = 0; k < 1000; ++k) {
    const double T = r.step(N, Vec3(0, 0.9 * dmu / 1000, 0))[1];
    d += 0.9 * dmu / 1000;
    EXPECT_NEAR(T, muN * (1 - std::pow(1 - d / dmu, 1.5)), 1e-4 * muN);
  }
}

TEST(MindlinDeresiewicz, SlidesAtMuNAndNeverExceedsIt) {
  Rig r;
  const double N = 1.0;
  r.step(N, Vec3::Zero());
  for (int k = 0; k < 100; ++k) {
    const Vec3 T = r.step(N, Vec3(0, 1e-6, 0));
    EXPECT_LE(T.norm(), 0.3 * N * (1 + 1e-12));
  }
  EXPECT_NEAR(r.h.md.T.norm(), 0.3 * N, 1e-12);
}

TEST(MindlinDeresiewicz, FirstTouchGuardGivesNoForceWithoutDisplacement) {
  Rig r;
  for (int k = 1; k <= 10; ++k) EXPECT_EQ(r.step(0.1 * k, Vec3::Zero()).norm(), 0.0);
}

TEST(MindlinDeresiewicz, FallingNormalForceLowersTAtConstantDisplacement) {
  // Path G of §2.2: load to 0.6 mu N, then N falls at fixed delta: T follows the slip limit
  // down and never exceeds it.
  Rig r;
  const double N0 = 1.0, dmu = 3 * 0.3 * N0 / (16 * r.mp.Gstar * r.a(N0));
  r.step(N0, Vec3::Zero());
  for (int k = 0; k < 500; ++k) r.step(N0, Vec3(0, 0.5 * dmu / 500, 0));
  const double T0 = r.h.md.T[1];
  for (int k = 1; k <= 500; ++k) {
    const double N = N0 * (1 - 0.7 * k / 500.0);
    const double T = r.step(N, Vec3::Zero())[1];
    EXPECT_LE(std::abs(T), 0.3 * N * (1 + 1e-12));
  }
  EXPECT_LT(r.h.md.T[1], T0);
}

TEST(MindlinDeresiewicz, StoredForceFollowsTheRotatingContactPlane) {
  Rig r;
  r.step(1.0, Vec3::Zero());
  r.step(1.0, Vec3(0, 1e-8, 0));
  const double T0 = r.h.md.T.norm();
  // Rotate the normal by 0.1 rad about z: T must lie in the new tangent plane, |T| kept.
  const Vec3 n(std::cos(0.1), std::sin(0.1), 0);
  const Vec3 T = r.step(1.0, Vec3::Zero(), n);
  EXPECT_NEAR(T.dot(n), 0.0, 1e-15);
  EXPECT_NEAR(T.norm(), T0, 1e-12 * T0);
}

TEST(MindlinDeresiewicz, ReversalUnderGuardStoresTrueTurningPoint) {
  // A reversal during a normal-dominated (guard) step must switch to unloading there.
  Rig r;
  r.step(1.0, Vec3::Zero());
  for (int k = 0; k < 10; ++k) r.step(1.0, Vec3(0, 1e-8, 0));
  const double Tturn = r.h.md.T[1];
  r.step(1.5, Vec3(0, -1e-12, 0));  // N rises a lot, tiny reverse displacement: guard
  EXPECT_EQ(r.h.md.branch, 1);
  // Increments 1e-8 then -1e-12: the reversal lies phi = 1e-8 / (1e-8 + 1e-12) steps after the
  // last step's midpoint, phi - 1/2 into this one; T did not move before it (guard) and T*
  // moves with s mu dN only for the rest of the step.
  const double phi = 1e-8 / (1e-8 + 1e-12);
  EXPECT_NEAR(r.h.md.Tstar, Tturn + 0.3 * 0.5 * (1.5 - phi), 1e-12);
}
