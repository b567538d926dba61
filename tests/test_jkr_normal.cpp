// JKR normal contact in Thornton's form (physics/jkr_normal.hpp), contact-physics.md §3.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <vector>

#include "physics/contact_law.hpp"
#include "physics/jkr_normal.hpp"
#include "physics/thornton_adhesive_tangential.hpp"

using namespace granaria;
using namespace granaria::physics;

namespace {
struct Rig {
  JkrNormal::Params p;
  JkrNormal::History h;
  double Rstar = 0.25e-3, Nc, alpha_f, unit;
  Rig() {
    Material m;
    m.density = 2650, m.youngs_modulus = 7e10, m.poisson_ratio = 0.25, m.surface_energy = 0.01;
    const auto mp = mix(m, m, 0.35, 0.01);
    p = JkrNormal::Params::from(mp);
    Nc = 3 * M_PI * 0.01 * Rstar;
    alpha_f = -0.75 * std::cbrt(4 * M_PI * M_PI * 1e-4 * Rstar / (mp.Estar * mp.Estar));
    const double a0 = std::cbrt(9 * M_PI * 0.01 * Rstar * Rstar / mp.Estar);
    unit = a0 * a0 / Rstar;
  }
  NormalResult at(double alpha) {
    ContactGeom g;
    g.overlap = alpha, g.Rstar = Rstar, g.n = Vec3(1, 0, 0), g.dt = 1;
    const auto r = JkrNormal::compute(p, g, h);
    if (!r.active) h = {};
    return r;
  }
};
}  // namespace

TEST(Jkr, NoSnapInWhileApproaching) {
  Rig r;
  for (double a = -0.5 * r.unit; a < 0; a += 0.01 * r.unit) EXPECT_FALSE(r.at(a).active);
}

TEST(Jkr, FirstTouchForceIsMinusEightNinthsNc) {
  Rig r;
  const auto n = r.at(1e-12 * r.unit);
  ASSERT_TRUE(n.active);
  EXPECT_NEAR(n.N / r.Nc, -8.0 / 9.0, 1e-4);
  EXPECT_DOUBLE_EQ(n.Nc, r.Nc);
}

TEST(Jkr, ZeroLoadAtOneThirdA0SquaredOverR) {
  Rig r;
  r.at(0.01 * r.unit);
  EXPECT_NEAR(r.at(r.unit / 3).N / r.Nc, 0.0, 1e-9);
}

TEST(Jkr, SeparatesAtAnalyticOverlap) {
  Rig r;
  r.at(0.5 * r.unit);
  EXPECT_NEAR(r.at(r.alpha_f * (1 - 1e-9)).N / r.Nc, -5.0 / 9.0, 1e-3);
  EXPECT_FALSE(r.at(r.alpha_f * (1 + 1e-9)).active);
  EXPECT_FALSE(r.at(0.5 * r.alpha_f).active);  // broken stays broken until touching again
  EXPECT_NEAR(JkrNormal::separation_overlap(r.p, r.Rstar), r.alpha_f, 1e-12 * std::abs(r.alpha_f));
}

TEST(Jkr, DetectionRangeCoversSeparationOverlap) {
  Rig r;
  EXPECT_GT(JkrNormal::detection_range(r.p, r.Rstar), std::abs(r.alpha_f));
}

TEST(Jkr, ContactRadiusSatisfiesOverlapRelation) {
  Rig r;
  for (double x : {-0.27, -0.2, -0.1, 0.0, 0.3, 1.0, 10.0, 1000.0}) {
    const double alpha = x * r.unit;
    const double a = JkrNormal::contact_radius(r.p, r.Rstar, alpha);
    const double f = a * a / r.Rstar - 2 * std::sqrt(M_PI * 0.01 * a / (r.p.Estar)) - alpha;
    EXPECT_NEAR(f / r.unit, 0.0, 1e-9) << x;
  }
}

TEST(Jkr, WithoutSurfaceEnergyIsHertz) {
  Material m;
  m.youngs_modulus = 7e10, m.poisson_ratio = 0.25;
  const auto p = JkrNormal::Params::from(mix(m, m, 0.3, 0.0));
  JkrNormal::History h;
  ContactGeom g;
  g.overlap = 1e-6, g.Rstar = 1e-3;
  const auto r = JkrNormal::compute(p, g, h);
  EXPECT_NEAR(r.N, 4.0 / 3.0 * p.Estar * std::sqrt(1e-3) * std::pow(1e-6, 1.5), 1e-12);
  EXPECT_EQ(JkrNormal::detection_range(p, 1e-3), 0.0);
}

// Newton warm-started from any stable-branch radius (last step's, in the engine) lands on the
// same root as the cold start, to rounding, whether the start lies left or right of the root:
// Newton stops when x no longer decreases, which different starts reach a few ulp apart (2 ulp
// seen in a Debug build at -0.2); at -0.27 (2% above alpha_f = -0.275) f'(x) -> 0 and the root is
// ill-conditioned (4 ulp seen).
TEST(Jkr, WarmStartedContactRadiusEqualsColdStart) {
  Rig r;
  const double xs[] = {-0.27, -0.2, -0.05, 0.0, 0.01, 0.3, 1.0, 10.0, 1000.0};
  for (double x : xs) {
    const double cold = JkrNormal::contact_radius(r.p, r.Rstar, x * r.unit);
    for (double y : xs) {
      const double guess = JkrNormal::contact_radius(r.p, r.Rstar, y * r.unit);
      const double warm = JkrNormal::contact_radius(r.p, r.Rstar, x * r.unit, guess);
      EXPECT_NEAR(warm / cold, 1.0, x < -0.25 ? 2e-15 : 1e-15) << x << " from " << y;
    }
  }
}

// Near separation f'(x) -> 0 and the root is ill-conditioned: once x sits within rounding of
// it, f alternates in sign by an ulp. Newton must stop there (not alternate to its iteration
// cap, seen at 1 - alpha/alpha_f ~ 1e-11) and still land within the conditioning of the root.
TEST(Jkr, NewtonStopsNearSeparationWithinTheRootsConditioning) {
  Rig r;
  const double C = 2.0 * r.Rstar * r.p.sqrt_pg_over_E;
  int worst_it = 0;
  double worst_err = 0;
  for (int k = 0; k < 2000; ++k) {
    const double eps = std::pow(10.0, -12.0 + 10.0 * k / 2000.0);  // 1 - alpha/alpha_f
    const double alpha = r.alpha_f * (1.0 - eps);
    // reference root in long double, from the right (monotone decrease)
    long double x = std::sqrt(std::sqrt(std::abs((long double)alpha * r.Rstar))) + std::cbrt((long double)C);
    for (int i = 0; i < 500; ++i) {
      const long double fp = 4 * x * x * x - C, xn = x - (x * x * x * x - C * x - (long double)alpha * r.Rstar) / fp;
      if (!(xn < x)) break;
      x = xn;
    }
    for (double guess_rel : {0.0, 1e-9, -1e-9, 1e-4}) {
      const double guess = guess_rel == 0.0 ? 0.0 : double(x * x) * (1.0 + guess_rel);
      int it = 0;
      const double got = JkrNormal::contact_radius_sqrt(r.p, r.Rstar, alpha, guess, &it);
      worst_it = std::max(worst_it, it);
      // conditioning: dx = df / f'(x); df ~ 4 ulp of x^4 (the terms of f are ~x^4)
      const double xd = double(x), fp = 4 * xd * xd * xd - C;
      const double tol = 8.0 * 2.2e-16 * xd * xd * xd * xd / std::max(fp, 1e-300) + 4e-16 * xd;
      worst_err = std::max(worst_err, std::abs(got - xd) / tol);
    }
  }
  EXPECT_LE(worst_it, 40);
  EXPECT_LE(worst_err, 1.0);
}

// The engine solves a block's contacts side by side (newton_side_by_side: AVX-512 or SSE2
// lanes and masks); each solve must take the plain loop's steps, so give its bits and step
// count. Cases: warm starts 1e-12 to 0.3 off the root (1 to 9 steps: past kSideSteps), starts
// left of the root (the first step moves right), cold starts, warm and cold starts near
// separation (the loop stops on a rightward step), starts at and just right of x_f (f' <= 0
// and f' > 0 by an ulp), non-finite inputs and x = 0; blocks of 0 to 37 (odd sizes leave the
// pairs a lone solve for the scalar loop, sizes not a multiple of 8 mask the octets' last
// register).
using SolveForm = void (*)(const double*, const double*, double*, int, int*);
// lanes: 2 for the pairs (an odd block's last solve is not in a lane), else 1.
static void expect_plain_loop_steps(SolveForm form, int lanes) {
  Rig r;
  std::vector<double> C, q, x0;
  auto add_cq = [&](double c, double qq, double x) { C.push_back(c), q.push_back(qq), x0.push_back(x); };
  auto add = [&](double alpha, double x) {
    const auto s = JkrNormal::newton_start(r.p, r.Rstar, alpha, 0.0);
    add_cq(s.C, s.q, x > 0.0 ? x : s.x);
  };
  uint64_t seed = 12345;
  auto uni = [&seed] {
    seed = seed * 6364136223846793005ull + 1442695040888963407ull;
    return double(seed >> 11) * 0x1p-53;
  };
  const double Cr = 2.0 * r.Rstar * r.p.sqrt_pg_over_E;
  for (int k = 0; k < 400; ++k) {
    const double alpha = r.alpha_f + (4.0 * r.unit - r.alpha_f) * uni();
    const double root = JkrNormal::contact_radius_sqrt(r.p, r.Rstar, alpha, 0.0);
    const double mag = std::pow(10.0, -12.0 + 11.5 * uni());
    const double rel = uni() < 0.5 ? -mag : mag;
    add(alpha, root * (1.0 + rel));
    if (k % 8 == 0) add(alpha, 0.0);  // cold start
  }
  for (double eps : {1e-12, 1e-10, 1e-8, 1e-6, 1e-4, 1e-3}) {
    const double alpha = r.alpha_f * (1.0 - eps);
    const double root = JkrNormal::contact_radius_sqrt(r.p, r.Rstar, alpha, 0.0);
    add(alpha, 0.0);
    for (double rel : {-1e-9, 1e-9, 1e-4}) add(alpha, root * (1.0 + rel));
  }
  // x_f: the largest x with f'(x) = 4 x^3 - C <= 0 (no step), and the next double (a step
  // from f' of an ulp or so).
  double xf = std::cbrt(Cr / 4.0);
  while (4.0 * xf * xf * xf - Cr > 0.0) xf = std::nextafter(xf, 0.0);
  while (!(4.0 * std::nextafter(xf, 1.0) * std::nextafter(xf, 1.0) * std::nextafter(xf, 1.0) - Cr > 0.0))
    xf = std::nextafter(xf, 1.0);
  for (double alpha : {r.alpha_f, 0.5 * r.alpha_f, r.unit}) {
    add(alpha, xf);
    add(alpha, std::nextafter(xf, 1.0));
  }
  const double inf = std::numeric_limits<double>::infinity(), nan = std::nan("");
  add_cq(Cr, nan, 1e-3), add_cq(Cr, 0.0, nan), add_cq(Cr, 0.0, inf), add_cq(inf, 0.0, 1e-3), add_cq(Cr, 0.0, 0.0);
  int x_f_steps = -1, most_in_lanes = 0;
  for (int n = 0; n <= 37; ++n) {
    for (size_t b = 0; b + size_t(n) <= C.size(); b += size_t(n) + 1) {
      std::vector<double> x(x0.begin() + long(b), x0.begin() + long(b) + n);
      std::vector<int> it(size_t(n), -1);
      form(C.data() + b, q.data() + b, x.data(), n, it.data());
      for (int v = 0; v < n; ++v) {
        const size_t w = b + size_t(v);
        int s = 0;
        const double want = JkrNormal::newton_loop(C[w], q[w], x0[w], s);
        ASSERT_EQ(std::memcmp(&x[size_t(v)], &want, sizeof want), 0) << "solve " << w << " of a block of " << n;
        ASSERT_EQ(it[size_t(v)], s) << "solve " << w;
        if (lanes != 2 || v < n - n % 2) most_in_lanes = std::max(most_in_lanes, s);  // not the lone tail
        if (x0[w] == xf && q[w] == r.alpha_f * r.Rstar) x_f_steps = s;
      }
    }
  }
  EXPECT_EQ(x_f_steps, 0);                          // f'(x_f) <= 0: no step
  EXPECT_GT(most_in_lanes, JkrNormal::kSideSteps);  // lanes went on in the plain loop
}

TEST(Jkr, SideBySideSolvesTakeThePlainLoopsSteps) {
  expect_plain_loop_steps(&JkrNormal::newton_pairs, 2);
  expect_plain_loop_steps(&JkrNormal::newton_side_by_side, 1);  // what the engine calls
}

TEST(Jkr, EightLaneSolvesTakeThePlainLoopsSteps) {
#if defined(GRANARIA_EIGHT_LANES)
  if (!cpu_has_eight_lanes()) GTEST_SKIP() << "no AVX-512F/VL and BMI2 on this CPU: no octet form to compare";
  expect_plain_loop_steps(&JkrNormal::newton_octets, 8);
#else
  GTEST_SKIP() << "not x86-64 GCC: no octet form to compare";
#endif
}

// The engine's route (ContactLaw::normal_begin, the block's solves side by side,
// normal_end) against normal_stage, bit for bit in the result and the history, over five
// contacts loaded at once: approach without snap-in, touch, loading, unloading past alpha_f
// (the bond breaks and the history is reset), a new touch (14 touches, 13 breaks); and a
// pair without surface energy (the Hertz path).
TEST(Jkr, BlockRouteEqualsNormalStage) {
  using Law = ContactLaw<JkrNormal, ThorntonAdhesiveTangential>;
  Rig r;
  Material m;
  m.density = 2650, m.youngs_modulus = 7e10, m.poisson_ratio = 0.25, m.surface_energy = 0.01;
  const Law::Params pj = Law::Params::from(mix(m, m, 0.35, 0.01));
  m.surface_energy = 0.0;
  const Law::Params p0 = Law::Params::from(mix(m, m, 0.35, 0.0));
  constexpr int kC = 5;
  Law::History ha[kC], hb[kC];
  for (int c = 0; c < kC; ++c) ha[c].tangential.a_prev = hb[c].tangential.a_prev = 1.0;  // to see resets
  auto same = [](double u, double v) { return std::memcmp(&u, &v, sizeof u) == 0; };
  int touches = 0, breaks = 0, solves = 0;
  double prev[kC] = {};
  for (int step = 0; step < 4000; ++step) {
    ContactGeom g[kC];
    NormalResult ra[kC], rb[kC];
    const Law::Params* pp[kC];
    bool first[kC];
    double sc[kC], sq[kC], sx[kC];
    int su[kC], ns = 0;
    for (int c = 0; c < kC; ++c) {
      const double t = 0.003 * step * (1.0 + 0.37 * c) + c;
      const double alpha = r.unit * (1.2 * std::sin(t) + 0.4 - 0.1 * c);  // dips below alpha_f
      g[c].overlap = alpha, g[c].Rstar = r.Rstar, g[c].n = Vec3(1, 0, 0), g[c].dt = 1.0;
      g[c].vn = -(alpha - prev[c]), prev[c] = alpha;
      pp[c] = c == kC - 1 ? &p0 : &pj;
      const bool was = ha[c].normal.bonded != 0;
      ra[c] = Law::normal_stage(*pp[c], g[c], ha[c]);  // one contact at a time
      touches += !was && ha[c].normal.bonded != 0, breaks += was && ha[c].normal.bonded == 0;
      JkrNormal::Solve sv;  // the engine's route
      if (Law::normal_begin(*pp[c], g[c], hb[c], rb[c], sv, first[ns]))
        sc[ns] = sv.C, sq[ns] = sv.q, sx[ns] = sv.x, su[ns++] = c;
    }
    JkrNormal::newton_side_by_side(sc, sq, sx, ns);
    solves += ns;
    for (int v = 0; v < ns; ++v) Law::normal_end(*pp[su[v]], g[su[v]], hb[su[v]], rb[su[v]], sx[v], first[v]);
    for (int c = 0; c < kC; ++c) {
      const NormalResult &x = ra[c], &y = rb[c];
      ASSERT_EQ(x.active, y.active) << "contact " << c << " step " << step;
      ASSERT_TRUE(same(x.N, y.N) && same(x.a, y.a) && same(x.kn, y.kn) && same(x.Nc, y.Nc) &&
                  same(x.dN, y.dN) && same(x.a_onset, y.a_onset))
          << "contact " << c << " step " << step;
      const JkrNormal::History &u = ha[c].normal, &w = hb[c].normal;
      ASSERT_EQ(u.bonded, w.bonded) << "contact " << c << " step " << step;
      ASSERT_TRUE(same(u.N_prev, w.N_prev) && same(u.a_prev, w.a_prev)) << "contact " << c << " step " << step;
      ASSERT_TRUE(same(ha[c].tangential.a_prev, hb[c].tangential.a_prev)) << "contact " << c << " step " << step;
    }
  }
  EXPECT_GT(touches, 8);
  EXPECT_GT(breaks, 4);
  EXPECT_GT(solves, 5000);
}
