// Thornton (1991) adhesive tangential model (physics/thornton_adhesive_tangential.hpp), §4.
#include <gtest/gtest.h>

#include <cmath>

#include "physics/contact_law.hpp"
#include "physics/jkr_normal.hpp"
#include "physics/thornton_adhesive_tangential.hpp"

using namespace granaria;
using namespace granaria::physics;
using Law = ContactLaw<JkrNormal, ThorntonAdhesiveTangential>;

namespace {
struct Rig {
  MaterialPair mp;
  Law::Params p;
  Law::History h;
  ContactGeom g;
  double Nc;
  explicit Rig(double mu, double alpha) {
    Material m;
    m.density = 2650, m.youngs_modulus = 7e10, m.poisson_ratio = 0.25, m.surface_energy = 0.01;
    mp = mix(m, m, mu, 0.01);
    p = Law::Params::from(mp);
    g.overlap = alpha, g.Rstar = 0.25e-3, g.n = Vec3(1, 0, 0), g.vt = Vec3::Zero(), g.dt = 1;
    Nc = 3 * M_PI * 0.01 * g.Rstar;
  }
};
}  // namespace

TEST(ThorntonAdhesive, NoSlipBeforePeelingAndPeelsAtTc) {
  Rig r(0.35, 2e-10);
  Law::compute(r.p, r.g, r.h);
  const double N = -Law::compute(r.p, r.g, r.h).force[0];
  const double a = JkrNormal::contact_radius(r.p.normal, r.g.Rstar, r.g.overlap);
  const double Tc = ThorntonAdhesiveTangential::peeling_force(r.p.tangential, N, r.Nc);
  r.g.vt = Vec3(0, 1e-3 * Tc / (8 * r.mp.Gstar * a), 0);
  double T = 0;
  int k = 0;
  while (!r.h.tangential.peeled && k < 5000) {
    T = Law::compute(r.p, r.g, r.h).tang[1];
    if (!r.h.tangential.peeled) {
      EXPECT_NEAR(T, (k + 1) * 1e-3 * Tc, 1e-9 * Tc);
    }
    ++k;
  }
  EXPECT_NEAR(k * 1e-3, 1.0, 2e-3);
  // mu (N + 2 Nc) < T_c here: the contact slides at once after peeling.
  EXPECT_NEAR(T, 0.35 * (N + 2 * r.Nc), 1e-12);
}

TEST(ThorntonAdhesive, PeeledStateIsIrreversibleUntilBreak) {
  Rig r(0.35, 2e-10);
  Law::compute(r.p, r.g, r.h);
  r.g.vt = Vec3(0, 1e-6, 0);
  for (int k = 0; k < 100; ++k) Law::compute(r.p, r.g, r.h);
  ASSERT_EQ(r.h.tangential.peeled, 1);
  r.g.vt = Vec3(0, -1e-6, 0);
  for (int k = 0; k < 100; ++k) Law::compute(r.p, r.g, r.h);
  EXPECT_EQ(r.h.tangential.peeled, 1);
  r.g.overlap = -1e-8;  // below alpha_f: the bond breaks and all history goes
  EXPECT_FALSE(Law::compute(r.p, r.g, r.h).active);
  EXPECT_EQ(r.h.tangential.peeled, 0);
}

TEST(ThorntonAdhesive, SlidingLimitIsMuNPlusTwoNc) {
  Rig r(1.0, 3e-9);
  Law::compute(r.p, r.g, r.h);
  const double N = -Law::compute(r.p, r.g, r.h).force[0];
  r.g.vt = Vec3(0, 1e-9, 0);
  double T = 0;
  for (int k = 0; k < 20000; ++k) T = Law::compute(r.p, r.g, r.h).tang[1];
  EXPECT_NEAR(T, 1.0 * (N + 2 * r.Nc), 1e-12 * T);
}
