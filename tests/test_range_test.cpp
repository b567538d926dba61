// The pair loop's eight-lane range test (engine/range_test.hpp) against the scalar test it
// replaces (engine/simulation_impl.hpp, range_stage): the same live flags, the same slots in
// range in the same order with the same d2, bit for bit, and quasi-2D's zeroed slot forces.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <vector>

#include "engine/range_test.hpp"

namespace granaria {
namespace {

struct Pairs {
  std::vector<double> x, y, z, rad, fc;
  std::vector<uint32_t> ci, cj;
};

// n particles in a 4 mm cube, radii 0.3-0.6 mm, m slots between particles that are often
// near each other; among them slots with i = j (a removed row's), a pair one ulp inside the
// range, and a particle at NaN.
Pairs make_pairs(int dim, long n, long m, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  Pairs P;
  for (long p = 0; p < n; ++p) {
    P.x.push_back(4e-3 * u(rng)), P.y.push_back(4e-3 * u(rng)), P.z.push_back(dim == 3 ? 4e-3 * u(rng) : 0.0);
    P.rad.push_back(0.3e-3 + 0.3e-3 * u(rng));
  }
  for (long s = 0; s < m; ++s) {
    const uint32_t i = uint32_t(u(rng) * double(n));
    P.ci.push_back(i), P.cj.push_back(uint32_t((i + 1 + uint32_t(u(rng) * 6.0)) % uint32_t(n)));
  }
  for (long s = 5; s < m; s += 23) P.cj[size_t(s)] = P.ci[size_t(s)];
  // Slot 9: j at about x_i + (r_i + r_j) + range along x, one ulp inside.
  const double range = 1e-4;
  P.x[1] = 1e-3, P.y[1] = 1e-3, P.z[1] = dim == 3 ? 1e-3 : 0.0, P.rad[1] = 0.5e-3;
  P.x[2] = std::nextafter(1e-3 + ((0.5e-3 + 0.25e-3) + range), 0.0), P.y[2] = 1e-3, P.z[2] = P.z[1];
  P.rad[2] = 0.25e-3;
  P.ci[9] = 1, P.cj[9] = 2;
  P.x[3] = std::numeric_limits<double>::quiet_NaN();
  P.ci[12] = 3;
  P.fc.assign(size_t(3 * m), 7.0);
  return P;
}

// The scalar test, as range_stage writes it.
template <int Dim>
int scalar_range(long b, long e, const Pairs& P, double range, std::vector<uint8_t>& live, std::vector<double>& fc,
                 std::vector<uint32_t>& sel, std::vector<double>& d2s) {
  int cnt = 0;
  for (long s = b; s < e; ++s) {
    const uint32_t i = P.ci[size_t(s)], j = P.cj[size_t(s)];
    const double dx = P.x[j] - P.x[i], dy = P.y[j] - P.y[i];
    double d2 = dx * dx + dy * dy;
    if constexpr (Dim == 3) {
      const double dz = P.z[j] - P.z[i];
      d2 += dz * dz;
    }
    const double rr = (P.rad[i] + P.rad[j]) + range;
    const bool in = (i != j) & (d2 < rr * rr);
    live[size_t(s)] = in;
    if constexpr (Dim == 2) fc[size_t(3 * s)] = fc[size_t(3 * s + 1)] = fc[size_t(3 * s + 2)] = 0.0;
    sel[size_t(cnt)] = uint32_t(s), d2s[size_t(cnt)] = d2;
    cnt += in;
  }
  return cnt;
}

template <int Dim>
void expect_range_forms_agree(unsigned seed) {
#if defined(GRANARIA_EIGHT_LANES)
  if (!cpu_has_eight_lanes()) GTEST_SKIP() << "this CPU has no AVX-512F/VL or BMI2";
  const long n = 40, m = 203;
  const double range = 1e-4;
  const Pairs P = make_pairs(Dim, n, m, seed);
  int total_in = 0, total_out = 0;
  for (long b : {0L, 16L, 5L})
    for (long e : {m, m - 3, 16L + b}) {
      std::vector<uint8_t> la(size_t(m), 9), lc(size_t(m), 9);
      std::vector<double> fa = P.fc, fcs = P.fc, da(size_t(m + 8)), dc(size_t(m + 8));
      std::vector<uint32_t> sa(size_t(m + 8)), sc(size_t(m + 8));
      int cnt = 0;
      const long s = range_octets<Dim>(b, e, P.ci.data(), P.cj.data(), P.x.data(), P.y.data(), P.z.data(),
                                       P.rad.data(), range, la.data(), fa.data(), sa.data(), da.data(), cnt);
      EXPECT_EQ((s - b) % 8, 0);
      EXPECT_LT(e - s, 8);
      const int cs = scalar_range<Dim>(b, s, P, range, lc, fcs, sc, dc);
      SCOPED_TRACE(::testing::Message() << "slots [" << b << ", " << s << ")");
      EXPECT_EQ(cnt, cs);
      EXPECT_EQ(la, lc);
      EXPECT_EQ(std::memcmp(fa.data(), fcs.data(), fa.size() * sizeof(double)), 0);
      for (int k = 0; k < cs; ++k) {
        EXPECT_EQ(sa[size_t(k)], sc[size_t(k)]) << k;
        EXPECT_EQ(std::memcmp(&da[size_t(k)], &dc[size_t(k)], sizeof(double)), 0) << k;
      }
      total_in += cs, total_out += int(s - b) - cs;
    }
  // What the comparison relies on: both verdicts occur, and the edge slots go as defined.
  EXPECT_GT(total_in, 50);
  EXPECT_GT(total_out, 50);
  std::vector<uint8_t> live(size_t(m), 9);
  std::vector<double> fc = P.fc, d2(size_t(m + 8));
  std::vector<uint32_t> sel(size_t(m + 8));
  int cnt = 0;
  range_octets<Dim>(0, 16, P.ci.data(), P.cj.data(), P.x.data(), P.y.data(), P.z.data(), P.rad.data(), range,
                    live.data(), fc.data(), sel.data(), d2.data(), cnt);
  EXPECT_EQ(live[5], 0);   // i = j
  EXPECT_EQ(live[9], 1);   // just inside the range (x_2 one ulp below the edge)
  EXPECT_EQ(live[12], 0);  // NaN position
  if constexpr (Dim == 2) EXPECT_EQ(fc[3 * 9], 0.0);
  else EXPECT_EQ(fc[3 * 9], 7.0);  // 3D: fc untouched
#else
  (void)seed;
  GTEST_SKIP() << "not an x86-64 GCC build: no eight-lane form";
#endif
}

TEST(RangeTest, EightLaneFormMatchesTheScalarTestBitForBit) { expect_range_forms_agree<2>(3u); }
TEST(RangeTest, EightLane3DFormMatchesTheScalarTestBitForBit) { expect_range_forms_agree<3>(4u); }

}  // namespace
}  // namespace granaria
