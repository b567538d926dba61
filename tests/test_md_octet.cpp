// The quasi-2D M&D step eight contacts at a time (md_planar_octet, physics/mindlin_deresiewicz.hpp)
// against md_step_planar, one contact at a time: the same history and T, bit for bit, on every
// step of contacts driven through loading, unloading, reversals, guard steps, Masing
// transitions, gross sliding and separation; lanes off the octet's path left to the scalar step
// as the engine does.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "physics/registry.hpp"

using namespace granaria;
using namespace granaria::physics;

namespace {

// Every field of two histories, bit for bit (names from visit).
std::string first_difference(MdState a, MdState b) {
  std::vector<std::pair<std::string, std::vector<unsigned char>>> fa, fb;
  auto grab = [](auto& out) {
    return [&out](const char* name, auto& v, const char*) {
      std::vector<unsigned char> bytes(sizeof v);
      std::memcpy(bytes.data(), &v, sizeof v);
      out.emplace_back(name, bytes);
    };
  };
  a.visit(grab(fa)), b.visit(grab(fb));
  for (size_t k = 0; k < fa.size(); ++k)
    if (fa[k].second != fb[k].second) return fa[k].first;
  return "";
}

}  // namespace

TEST(MdOctet, EightLaneStepEqualsThePlanarStepBitForBit) {
#if defined(GRANARIA_EIGHT_LANES)
  if (!cpu_has_eight_lanes()) GTEST_SKIP() << "this CPU has no AVX-512F/VL or BMI2: no octet form to compare";
  Material m;
  m.density = 2650, m.youngs_modulus = 7e10, m.poisson_ratio = 0.25;
  const MaterialPair P = mix(m, m, 0.35, 0.0);
  const HertzNormal::Params hp = HertzNormal::Params::from(P);
  constexpr int kC = 64;  // eight octets
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  // Per contact: overlap = 2e-7 m x (mean + amp sin(w k + phase)) (amp > mean: it separates),
  // tangential speed reversing every `period` steps, scaled so that some slide and some only
  // micro-slip; the normal turning slowly.
  struct Drive {
    double mean, amp, w, phase, vt, period, phi;
  };
  std::vector<Drive> d(kC);
  for (int c = 0; c < kC; ++c)
    d[size_t(c)] = {1.0 + 0.3 * u(rng), c % 5 == 0 ? 1.4 : 0.4 + 0.2 * u(rng), 0.01 * (1.0 + 0.5 * u(rng)),
                    3.0 * u(rng), std::pow(10.0, -3.0 + 1.5 * (0.5 + 0.5 * u(rng))), double(40 + (c * 7) % 90),
                    3.0 * u(rng)};
  std::vector<MdState> ha(kC), hb(kC);
  std::vector<double> Nprev(kC, 0.0);
  const double Rstar = 1.5e-4, dt = 1e-7;
  long done_lanes = 0, scalar_lanes = 0, masing = 0, slides = 0, guards = 0;
  for (int k = 0; k < 3000; ++k) {
    for (int o0 = 0; o0 < kC; o0 += 8) {
      MdOctet o;
      unsigned lanes = 0;
      Vec3 n[8], dd[8];
      double N[8], dN[8], a[8], aon[8];
      bool active[8];
      for (int l = 0; l < 8; ++l) {
        const int c = o0 + l;
        Drive& q = d[size_t(c)];
        q.phi += 1e-3 * u(rng);
        const double alpha = 2e-7 * (q.mean + q.amp * std::sin(q.w * k + q.phase));
        ContactGeom g;
        g.overlap = alpha, g.Rstar = Rstar, g.dt = dt, g.planar = true;
        n[l] = Vec3(std::cos(q.phi), std::sin(q.phi), 0.0);
        const double sgn = (long(k / q.period) % 2 == 0) ? 1.0 : -1.0;
        const Vec3 t(-n[l][1], n[l][0], 0.0);
        g.vt = sgn * q.vt * (1.0 + 0.1 * u(rng)) * t, g.n = n[l];
        HertzNormal::History hh{Nprev[size_t(c)]};
        const NormalResult nr = HertzNormal::compute(hp, g, hh);
        Nprev[size_t(c)] = nr.active ? hh.N_prev : 0.0;
        if (!nr.active) ha[size_t(c)] = hb[size_t(c)] = MdState{};  // the composite's reset
        N[l] = nr.N, dN[l] = nr.dN, a[l] = nr.a, aon[l] = nr.a_onset, dd[l] = g.vt * dt, active[l] = nr.active;
        // A lane not asked for (inactive, or at random) takes the scalar step.
        const bool ask = nr.active && (k + c) % 13 != 0;
        lanes |= unsigned(ask) << l;
        md_octet_set(o, l, P.Gstar, P.mu, N[l], dN[l], a[l], n[l], dd[l][0], dd[l][1], hb[size_t(c)]);
      }
      const unsigned done = md_planar_octet(o, lanes);
      ASSERT_EQ(done & ~lanes, 0u);
      for (int l = 0; l < 8; ++l) {
        const size_t c = size_t(o0 + l);
        if (!active[l]) continue;  // not in contact: the engine calls neither
        const MdState before = ha[c];
        const Vec3 Ta = md_step_planar(P.Gstar, P.mu, N[l], dN[l], a[l], n[l], dd[l], aon[l], ha[c]);
        Vec3 Tb;
        if ((done >> l) & 1) {
          Tb = md_octet_take(o, l, hb[c]);
          ++done_lanes;
          masing += before.branch != 0 && ha[c].branch == 0 && ha[c].theta == -1.0;  // theta not carried
          slides += ha[c].theta == 0.0 && ha[c].Tstar == 0.0 && ha[c].Tstar2 == 0.0;
          guards += ha[c].theta == -1.0 && ha[c].branch == before.branch;  // nothing slipped
        } else {
          Tb = md_step_planar(P.Gstar, P.mu, N[l], dN[l], a[l], n[l], dd[l], aon[l], hb[c]);
          ++scalar_lanes;
        }
        ASSERT_EQ(first_difference(ha[c], hb[c]), "") << "contact " << c << " step " << k;
        ASSERT_EQ(std::memcmp(Ta.data(), Tb.data(), sizeof(double) * 3), 0) << "contact " << c << " step " << k;
      }
    }
  }
  // What the comparison relies on: most lanes took the octet's path, some the scalar one, and
  // the octet's path saw guard steps, Masing transitions and slides.
  EXPECT_GT(done_lanes, 2 * scalar_lanes);
  EXPECT_GT(scalar_lanes, 1000);
  EXPECT_GT(masing, 10);
  EXPECT_GT(slides, 10);
  EXPECT_GT(guards, 10);
#else
  GTEST_SKIP() << "not an x86-64 GCC build: no octet form";
#endif
}

// Thornton's peeled contacts in the engine's octets (engine/simulation_impl.hpp, pair_forces):
// md_planar_octet with N + 2 Nc and prepare()'s radius, a_onset 0, then force = T - N n, gives
// ContactLaw<JkrNormal, ThorntonAdhesiveTangential>::compute's history and force bit for bit, on
// contacts that bond, peel, slide, reverse, unload and break.
TEST(MdOctet, ThorntonPeeledStepEqualsItsComputeBitForBit) {
#if defined(GRANARIA_EIGHT_LANES)
  if (!cpu_has_eight_lanes()) GTEST_SKIP() << "this CPU has no AVX-512F/VL or BMI2: no octet form to compare";
  using Law = ContactLaw<JkrNormal, ThorntonAdhesiveTangential>;
  Material m;  // paper Table 1, ADHE
  m.density = 2650, m.youngs_modulus = 7e10, m.poisson_ratio = 0.25, m.surface_energy = 0.01;
  const Law::Params P = Law::Params::from(mix(m, m, 0.35, 0.01));
  constexpr int kC = 64;
  std::mt19937_64 rng(23);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  struct Drive {
    double mean, amp, w, phase, vt, period, phi;
  };
  std::vector<Drive> d(kC);
  for (int c = 0; c < kC; ++c)  // amp > mean on every fifth: it unloads past alpha_f and breaks
    d[size_t(c)] = {1.0 + 0.3 * u(rng), c % 5 == 0 ? 2.5 : 0.4 + 0.2 * u(rng), 0.01 * (1.0 + 0.5 * u(rng)),
                    3.0 * u(rng), std::pow(10.0, -2.5 + 1.5 * (0.5 + 0.5 * u(rng))), double(40 + (c * 7) % 90),
                    3.0 * u(rng)};
  std::vector<Law::History> ha(kC), hb(kC);
  const double Rstar = 1.5e-4, dt = 1e-7;
  long done_lanes = 0, peeled_scalar = 0, breaks = 0;
  for (int k = 0; k < 3000; ++k) {
    for (int o0 = 0; o0 < kC; o0 += 8) {
      MdOctet o;
      ContactGeom g[8];
      NormalResult nr[8];
      double aprep[8];
      unsigned lanes = 0;
      for (int l = 0; l < 8; ++l) {
        const size_t c = size_t(o0 + l);
        Drive& q = d[c];
        q.phi += 1e-3 * u(rng);
        g[l].overlap = 2e-7 * (q.mean + q.amp * std::sin(q.w * k + q.phase)), g[l].Rstar = Rstar, g[l].dt = dt;
        g[l].planar = true, g[l].n = Vec3(std::cos(q.phi), std::sin(q.phi), 0.0);
        const double sgn = (long(k / q.period) % 2 == 0) ? 1.0 : -1.0;
        g[l].vt = sgn * q.vt * (1.0 + 0.1 * u(rng)) * Vec3(-g[l].n[1], g[l].n[0], 0.0), g[l].vn = 0.0;
        const bool was = hb[c].normal.bonded != 0;
        nr[l] = Law::normal_stage(P, g[l], hb[c]);  // the engine's stages, as pair_forces runs them
        breaks += was && !nr[l].active;
        const double a = aprep[l] = Law::prepare_stage(P, g[l], nr[l], hb[c]);
        const bool lane = nr[l].active && hb[c].tangential.peeled != 0 && (k + int(c)) % 13 != 0;
        lanes |= unsigned(lane) << l;
        md_octet_set(o, l, P.tangential.Gstar, P.tangential.mu, nr[l].N + 2.0 * nr[l].Nc, nr[l].dN, a, g[l].n,
                     g[l].vt[0] * dt, g[l].vt[1] * dt, hb[c].tangential.md);
      }
      const unsigned done = md_planar_octet(o, lanes);
      ASSERT_EQ(done & ~lanes, 0u);
      for (int l = 0; l < 8; ++l) {
        const size_t c = size_t(o0 + l);
        const ContactForce fa = Law::compute(P, g[l], ha[c]);
        ContactForce fb;
        if ((done >> l) & 1) {
          fb.active = true, fb.tang = md_octet_take(o, l, hb[c].tangential.md);
          fb.force = fb.tang - nr[l].N * g[l].n;
          ++done_lanes;
        } else {
          fb = Law::tangential_stage(P, g[l], nr[l], aprep[l], hb[c]);
          peeled_scalar += nr[l].active && hb[c].tangential.peeled != 0;
        }
        ASSERT_EQ(fa.active, fb.active) << "contact " << c << " step " << k;
        ASSERT_EQ(std::memcmp(fa.force.data(), fb.force.data(), sizeof(double) * 3), 0) << "contact " << c << " step " << k;
        ASSERT_EQ(std::memcmp(fa.tang.data(), fb.tang.data(), sizeof(double) * 3), 0) << "contact " << c << " step " << k;
        ASSERT_EQ(first_difference(ha[c].tangential.md, hb[c].tangential.md), "") << "contact " << c << " step " << k;
        const double xa[3] = {ha[c].tangential.a_prev, ha[c].normal.N_prev, ha[c].normal.a_prev};
        const double xb[3] = {hb[c].tangential.a_prev, hb[c].normal.N_prev, hb[c].normal.a_prev};
        ASSERT_EQ(std::memcmp(xa, xb, sizeof xa), 0) << "contact " << c << " step " << k;
        ASSERT_EQ(ha[c].tangential.peeled, hb[c].tangential.peeled);
        ASSERT_EQ(ha[c].normal.bonded, hb[c].normal.bonded);
      }
    }
  }
  // What the comparison relies on: peeled contacts took the octet's path, some the scalar one
  // (off the path, or not asked), and bonds broke.
  EXPECT_GT(done_lanes, 20000);
  EXPECT_GT(peeled_scalar, 1000);
  EXPECT_GT(breaks, 5);
#else
  GTEST_SKIP() << "not an x86-64 GCC build: no octet form";
#endif
}
