// The quasi-2D scalar forms of the tangential laws (g.planar) and the inline cube root
// (physics/fast_math.hpp) against the general 3D vector forms and libm: an exact identity up
// to rounding for in-plane loading paths.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "physics/fast_math.hpp"
#include "physics/registry.hpp"

using namespace granaria;
using namespace granaria::physics;

TEST(FastMath, CubeRootMatchesLibm) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> mant(1.0, 2.0);
  std::uniform_int_distribution<int> ex(-1020, 1020);
  for (int k = 0; k < 200000; ++k) {
    const double c = std::ldexp(mant(rng), ex(rng));
    EXPECT_NEAR(cbrt_nonneg(c) / std::cbrt(c), 1.0, 1e-15) << c;
  }
  std::uniform_real_distribution<double> unit(0.0, 1.0);  // theta^3 range of M&D
  for (int k = 0; k < 200000; ++k) {
    const double c = unit(rng);
    ASSERT_NEAR(cbrt_nonneg(c) / std::cbrt(c), 1.0, 1e-15) << c;
  }
  EXPECT_EQ(cbrt_nonneg(0.0), 0.0);
  EXPECT_EQ(cbrt_nonneg(1.0), 1.0);
  EXPECT_EQ(cbrt_nonneg(8.0), 2.0);
  EXPECT_NEAR(cbrt_nonneg(1e-310) / std::cbrt(1e-310), 1.0, 1e-15);  // subnormal
  EXPECT_TRUE(std::isnan(cbrt_nonneg(std::nan(""))));
}

namespace {
// A contact in the xy-plane driven along a random in-plane path: the normal turns, the overlap
// loads and unloads (so N and dN change sign), the tangential displacement reverses at random
// with speed vt_scale (0.05: slides; 0.0015: micro-slip only). Returns the largest
// |T_planar - T_3D| / (mu N_max); peak_ratio gets the largest |T| / (mu N) seen.
struct Path {
  double E = 7e10, gamma = 0.01;   // material
  double mean = 1.0, amp = 0.4;    // overlap = 2e-7 m x (mean + amp sin)
  double dt = 1e-7;
};
template <class Law>
double planar_vs_vector(uint64_t seed, int steps, double vt_scale, double* peak_ratio = nullptr,
                        const Path& path = {}) {
  Material m;
  m.density = 2650, m.youngs_modulus = path.E, m.poisson_ratio = 0.25;
  m.surface_energy = path.gamma;
  const auto P = Law::Params::from(mix(m, m, 0.35, Law::adhesive ? path.gamma : 0.0));
  typename Law::History h2{}, h3{};
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const double Rstar = 1.5e-4, dt = path.dt, amp = 2e-7;
  double phi = 0.3, worst = 0, vt = 0.0, Nmax = 0, peak = 0, sgn = 1.0;
  for (int k = 0; k < steps; ++k) {
    phi += 2e-3 * u(rng);
    if (k % 97 == 0) sgn = -sgn, vt = sgn * vt_scale * (0.75 + 0.25 * u(rng));  // reversals
    ContactGeom g;
    g.n = Vec3(std::cos(phi), std::sin(phi), 0.0);
    g.overlap = amp * (path.mean + path.amp * std::sin(2e-3 * k));  // loads and unloads
    g.Rstar = Rstar, g.mstar = 1e-6, g.dt = dt;
    g.vt = vt * Vec3(-g.n[1], g.n[0], 0.0);
    g.vn = 0.0;
    g.planar = false;
    const ContactForce f3 = Law::compute(P, g, h3);
    g.planar = true;
    const ContactForce f2 = Law::compute(P, g, h2);
    EXPECT_EQ(f2.active, f3.active);
    const double N = -f3.force.dot(g.n);
    Nmax = std::max(Nmax, std::abs(N));
    if (N > 0.0) peak = std::max(peak, f3.tang.norm() / (0.35 * N));
    if constexpr (requires { h3.tangential.peeled; })
      if (peak_ratio && h3.tangential.peeled) peak = std::max(peak, 1.0);  // peeled counts as slid
    worst = std::max(worst, (f2.tang - f3.tang).norm());
  }
  if (peak_ratio) *peak_ratio = peak;
  return worst / (0.35 * Nmax);
}
}  // namespace

// Micro-slip paths (|T| < mu N throughout): the forms agree to rounding, amplified where
// theta^3 -> 0 (near the slip limit and Masing points) by d theta / d theta^3 = 1/(3 theta^2):
// observed up to 4e-11 mu N for M&D and Thornton, 1e-16 for the no-slip spring.
TEST(PlanarKernels, ScalarFormsEqualVectorFormsBelowTheSlipLimit) {
  for (uint64_t s = 1; s <= 3; ++s) {
    double peak = 0;
    EXPECT_LT((planar_vs_vector<ContactLaw<HertzNormal, MindlinDeresiewicz>>(s, 20000, 0.0015, &peak)), 1e-9) << s;
    EXPECT_LT(peak, 0.999) << s;  // the path really stays below sliding
    EXPECT_GT(peak, 0.3) << s;    // and loads the contact well into micro-slip
    EXPECT_LT((planar_vs_vector<ContactLaw<JkrNormal, ThorntonAdhesiveTangential>>(s, 20000, 0.0015)), 1e-9) << s;
    EXPECT_LT((planar_vs_vector<ContactLaw<HertzNormal, MindlinNoSlip>>(s, 20000, 0.0015)), 1e-12) << s;
  }
}

// With gross sliding the M&D rules are ill-conditioned right after a slide: theta =
// (theta^3)^(1/3) with theta^3 ~ rounding (1e-16) gives theta ~ 5e-6 or 0, so the two forms,
// whose |T| = mu N differ in the last bit, part by up to ~1e-5 mu N per sliding episode. The
// bound below is that conditioning, not a widened tolerance: a wrong rule differs by O(1).
TEST(PlanarKernels, ScalarFormsEqualVectorFormsWithSlidingToConditioning) {
  for (uint64_t s = 1; s <= 3; ++s) {
    double peak = 0;
    EXPECT_LT((planar_vs_vector<ContactLaw<HertzNormal, MindlinDeresiewicz>>(s, 20000, 0.05, &peak)), 1e-4) << s;
    EXPECT_GT(peak, 0.999) << s;  // it slides
    EXPECT_LT((planar_vs_vector<ContactLaw<JkrNormal, ThorntonAdhesiveTangential>>(s, 20000, 0.05)), 1e-4) << s;
    EXPECT_LT((planar_vs_vector<ContactLaw<HertzNormal, MindlinNoSlip>>(s, 20000, 0.05)), 1e-12) << s;
  }
}

// A soft adhesive bond pulled in tension (overlap oscillating about zero) and sheared: it peels
// (Savkoor-Briggs) and then slides in M&D. Regression: the loading axis set at peeling was not a
// unit vector (the scalar form read its length as a sign: forces 3x too small).
TEST(PlanarKernels, PeeledAdhesiveBondScalarFormEqualsVectorForm) {
  Path soft;
  soft.E = 7e7, soft.gamma = 0.05, soft.mean = 0.0, soft.amp = 1.0, soft.dt = 2e-6;
  for (uint64_t s = 1; s <= 3; ++s) {
    double peeled = 0;
    EXPECT_LT((planar_vs_vector<ContactLaw<JkrNormal, ThorntonAdhesiveTangential>>(s, 20000, 0.05, &peeled, soft)), 1e-4) << s;
    EXPECT_GE(peeled, 1.0) << s;  // it peeled
  }
}
