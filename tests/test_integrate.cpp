// The integration and sort scan of engine/integrate.hpp: the two-lane quasi-2D and 3D forms
// against the one-particle form, bit for bit, over every damping form, odd blocks and the edge
// cases (the domain's faces, a particle outside, non-finite forces and torques).
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "engine/integrate.hpp"

namespace granaria {
namespace {

struct State {
  std::vector<double> mass, inertia, fx, fy, tz, vx, vy, wz, x, y, x0, y0;
  std::vector<uint32_t> row_of, old, cell;
  MotionFields fields() {
    MotionFields M{};
    M.mass = mass.data(), M.inertia = inertia.data();
    M.f[0] = fx.data(), M.f[1] = fy.data(), M.t[2] = tz.data();
    M.v[0] = vx.data(), M.v[1] = vy.data(), M.w[2] = wz.data();
    M.x[0] = x.data(), M.x[1] = y.data();
    return M;
  }
};

bool same_bits(const std::vector<double>& a, const std::vector<double>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0;
}

// v = n draws of u(rng), in [lo, hi).
void fill_uniform(std::vector<double>& v, long n, double lo, double hi, std::uniform_real_distribution<double>& u,
                  std::mt19937_64& rng) {
  v.resize(size_t(n));
  for (auto& e : v) e = lo + (hi - lo) * u(rng);
}

// n particles in the domain [0, 0.2] x [0, 0.5] (a 7 x 17 grid), a quarter at rest, some on its
// faces, one outside, one with a non-finite force and one with a non-finite torque.
State make_state(long n, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  State s;
  auto fill = [&](std::vector<double>& v, double lo, double hi) { fill_uniform(v, n, lo, hi, u, rng); };
  fill(s.mass, 1e-4, 3e-3), fill(s.inertia, 1e-10, 1e-8);
  fill(s.fx, -0.05, 0.05), fill(s.fy, -0.08, 0.02), fill(s.tz, -1e-5, 1e-5);
  fill(s.vx, -0.5, 0.5), fill(s.vy, -1.5, 0.5), fill(s.wz, -50, 50);
  fill(s.x, 0.0, 0.2), fill(s.y, 0.0, 0.5);
  s.x0 = s.x, s.y0 = s.y;
  // Every fourth at rest: its new velocity is F / m dt alone, so an operation's rounding shows.
  for (long p = 0; p < n; p += 4) s.vx[size_t(p)] = s.vy[size_t(p)] = s.wz[size_t(p)] = 0;
  for (size_t k = 0; k < s.x0.size(); ++k) s.x0[k] += 1e-4 * (u(rng) - 0.5), s.y0[k] -= 1e-4 * u(rng);
  s.row_of.resize(size_t(n));
  for (long p = 0; p < n; ++p) s.row_of[size_t(p)] = uint32_t((p * 41) % n);  // a permutation (41 is prime to n)
  s.old.resize(size_t(n));
  for (auto& c : s.old) c = uint32_t(u(rng) * 7 * 17);
  s.cell.assign(size_t(n), 12345u);
  // Faces (a particle at rest there stays on them): x == hi and y == hi fall in the last cell.
  s.x[5] = 0.2, s.vx[5] = 0, s.fx[5] = 0, s.y[6] = 0.5, s.vy[6] = 0, s.fy[6] = 0;
  s.x[7] = 0.0, s.vx[7] = 0, s.fx[7] = 0;
  s.x[10] = -0.01, s.vx[10] = 0, s.fx[10] = 0;  // outside, at rest
  s.fy[20] = std::numeric_limits<double>::quiet_NaN();
  s.tz[31] = std::numeric_limits<double>::infinity();
  return s;
}

ScanGrid grid(State& s, bool track, bool compare) {
  ScanGrid G{};
  const double lo[3] = {0, 0, 0}, hi[3] = {0.2, 0.5, 0.01};
  const long nc[3] = {7, 17, 1};
  for (int d = 0; d < 3; ++d) G.lo[d] = lo[d], G.hi[d] = hi[d], G.nc[d] = nc[d], G.inv[d] = nc[d] / (hi[d] - lo[d]);
  G.st[0] = 1, G.st[1] = nc[0], G.st[2] = 0;  // quasi-2D: x, then y
  G.track = track, G.compare = compare;
  G.row_of = s.row_of.data(), G.x0 = s.x0.data(), G.y0 = s.y0.data(), G.z0 = nullptr;
  G.old = s.old.data(), G.cell = s.cell.data();
  return G;
}

// The forms of engine/integrate.hpp, each on its own: it runs from b and returns the first
// index it left, which the one-particle form then takes.
enum class Form { TwoLanes, EightLanes, Block };
template <int Dim>
void run_form(Form form, const MotionFields& M, const MotionParams& P, const ScanGrid& G, long b, long e,
              IntegrateAcc& A) {
  if (form == Form::Block) return integrate_block<Dim>(M, P, G, b, e, false, A);
#if defined(GRANARIA_EIGHT_LANES)
  if (form == Form::EightLanes) b = integrate_octets<Dim>(M, P, G, b, e, A);
#endif
#if defined(__SSE2__)
  if (form == Form::TwoLanes) b = Dim == 2 ? integrate_pairs_2d(M, P, G, b, e, A) : integrate_pairs_3d(M, P, G, b, e, A);
#endif
  for (long p = b; p < e; ++p) integrate_one<Dim>(M, P, G, p, false, A);
}

// Why a form cannot run here, or "" if it can.
std::string form_missing(Form form) {
#if !defined(__SSE2__)
  if (form == Form::TwoLanes) return "no SSE2: the one-particle form is the only form";
#endif
#if defined(GRANARIA_EIGHT_LANES)
  if (form == Form::EightLanes && !cpu_has_eight_lanes()) return "this CPU has no AVX-512F/VL or BMI2";
#else
  if (form == Form::EightLanes) return "not an x86-64 build with GCC's target attribute";
#endif
  return "";
}

// A form against the one-particle form, bit for bit: three damping forms x the scan's track
// and compare flags x blocks [b, e) with ends at every remainder of the form's width.
// make(n, seed): a state; grid_of(state, track, compare): its scan grid; same(a, c): its
// velocities, spins, positions and cells equal.
template <int Dim, class Make, class Grid, class Same>
void expect_forms_agree(Form form, unsigned seed, Make make, Grid grid_of, Same same) {
  const long n = 259;
  const MotionParams forms[] = {{1.6446e-7, 0.0, false}, {1.6446e-7, 80.0, false}, {8.2228e-8, 2e-3, true}};
  int cases = 0;
  for (const MotionParams& P : forms)
    for (int flags = 0; flags < 4; ++flags)
      for (long b : {0L, 3L})
        for (long e : {n, n - 1, n - 4, n - 7, 42L}) {
          auto a = make(n, seed + unsigned(flags)), c = a;
          const ScanGrid Ga = grid_of(a, flags & 1, flags & 2), Gc = grid_of(c, flags & 1, flags & 2);
          constexpr double inf = std::numeric_limits<double>::infinity();
          IntegrateAcc Aa{n, n, 0, 0.0, {inf, inf, inf}, 0.0}, Ac = Aa;
          run_form<Dim>(form, a.fields(), P, Ga, b, e, Aa);
          for (long p = b; p < e; ++p) integrate_one<Dim>(c.fields(), P, Gc, p, false, Ac);
          SCOPED_TRACE(::testing::Message() << "beta " << P.beta << " absolute " << P.absolute
                                            << " flags " << flags << " block [" << b << ", " << e << ")");
          EXPECT_TRUE(same(a, c));
          EXPECT_EQ(Aa.bad, Ac.bad);
          EXPECT_EQ(Aa.sbad, Ac.sbad);
          EXPECT_EQ(Aa.changed, Ac.changed);
          EXPECT_EQ(std::memcmp(&Aa.d2, &Ac.d2, sizeof(double)), 0) << Aa.d2 << " vs " << Ac.d2;
          for (int d = 0; d < Dim; ++d) EXPECT_EQ(Aa.lo[d], Ac.lo[d]) << d;
          EXPECT_EQ(std::memcmp(&Aa.step2, &Ac.step2, sizeof(double)), 0) << Aa.step2 << " vs " << Ac.step2;
          EXPECT_GT(Ac.step2, 0.0);
          ++cases;
        }
  EXPECT_EQ(cases, 3 * 4 * 2 * 5);
}

bool same_state(const State& a, const State& c) {
  return same_bits(a.vx, c.vx) && same_bits(a.vy, c.vy) && same_bits(a.wz, c.wz) && same_bits(a.x, c.x) &&
         same_bits(a.y, c.y) && a.cell == c.cell;
}

TEST(Integrate, TwoLaneFormMatchesTheScalarFormBitForBit) {
  if (const std::string why = form_missing(Form::TwoLanes); !why.empty()) GTEST_SKIP() << why;
  expect_forms_agree<2>(Form::TwoLanes, 7u, make_state, grid, same_state);
}

TEST(Integrate, EightLaneFormMatchesTheScalarFormBitForBit) {
  if (const std::string why = form_missing(Form::EightLanes); !why.empty()) GTEST_SKIP() << why;
  expect_forms_agree<2>(Form::EightLanes, 7u, make_state, grid, same_state);
}

// What the engine runs (the widest form, then the narrower ones).
TEST(Integrate, DispatchedFormMatchesTheScalarFormBitForBit) {
  expect_forms_agree<2>(Form::Block, 7u, make_state, grid, same_state);
}

// step2, which bounds the next step's overlaps (the engine's overlap bound), is the largest
// |v dt|^2 of the new velocities, in every form; a fast particle in any lane or the tail.
TEST(Integrate, EveryFormFindsTheLargestStep) {
  const long n = 67;
  const MotionParams P{1.6446e-7, 0.0, false};
  constexpr double inf = std::numeric_limits<double>::infinity();
  int forms = 0;
  for (Form form : {Form::TwoLanes, Form::EightLanes, Form::Block}) {
    if (!form_missing(form).empty()) continue;
    ++forms;
    for (long fast : {0L, 9L, 42L, 66L}) {
      State s = make_state(n, 11u);
      s.vy[size_t(fast)] = -3.0;  // m/s: the largest
      const ScanGrid G = grid(s, false, false);
      IntegrateAcc A{n, n, 0, 0.0, {inf, inf, inf}, 0.0};
      run_form<2>(form, s.fields(), P, G, 0, n, A);
      double want = 0;
      long at = -1;
      for (long p = 0; p < n; ++p) {
        const double sx = s.vx[size_t(p)] * P.dt, sy = s.vy[size_t(p)] * P.dt, s2 = sx * sx + sy * sy;
        if (s2 > want) want = s2, at = p;
      }
      EXPECT_EQ(at, fast);
      EXPECT_EQ(A.step2, want) << "form " << int(form) << ", fast particle " << fast;
    }
  }
  EXPECT_GE(forms, 1);
}

// changed: 0 when every cell is as before, 1 when a single one differs, in any lane of the
// two- and eight-lane forms and in the tail.
TEST(Integrate, EveryFormNotesASingleChangedCell) {
  const long n = 65;
  State base = make_state(n, 5u);
  base.x[10] = 0.1, base.fy[20] = 0, base.tz[31] = 0;  // all inside, all finite
  const MotionParams P{1e-6, 0.0, false};
  constexpr double inf = std::numeric_limits<double>::infinity();
  State ref = base;  // the new cells, by the one-particle form
  {
    const ScanGrid G = grid(ref, false, false);
    IntegrateAcc A{n, n, 0, 0.0, {inf, inf, inf}, 0.0};
    for (long p = 0; p < n; ++p) integrate_one<2>(ref.fields(), P, G, p, false, A);
  }
  int forms = 0;
  for (Form form : {Form::TwoLanes, Form::EightLanes, Form::Block}) {
    if (!form_missing(form).empty()) continue;
    ++forms;
    for (long flip : {-1L, 40L, 41L, 44L, 47L, 63L, 64L}) {
      State s = base;
      s.old = ref.cell;
      if (flip >= 0) s.old[size_t(flip)] += 1;
      const ScanGrid G = grid(s, false, true);
      IntegrateAcc A{n, n, 0, 0.0, {inf, inf, inf}, 0.0};
      run_form<2>(form, s.fields(), P, G, 0, n, A);
      EXPECT_EQ(A.changed, flip >= 0 ? 1 : 0) << "form " << int(form) << ", flipped " << flip;
      EXPECT_EQ(s.cell, ref.cell);
      EXPECT_EQ(A.bad, n);
      EXPECT_EQ(A.sbad, n);
    }
  }
  EXPECT_GE(forms, 1);
}

// The edge cases the comparison relies on, against the definitions: the first non-finite
// particle, the first outside the domain, the faces' cells, the largest displacement, the
// smallest coordinates.
TEST(Integrate, ScanFindsTheFirstBadParticleAndTheFaceCells) {
  const long n = 64;
  State s = make_state(n, 3u);
  const ScanGrid G = grid(s, true, true);
  constexpr double inf = std::numeric_limits<double>::infinity();
  IntegrateAcc A{n, n, 0, 0.0, {inf, inf, inf}, 0.0};
  integrate_block<2>(s.fields(), MotionParams{1e-6, 0.0, false}, G, 0, n, false, A);
  EXPECT_EQ(A.bad, 20);   // NaN f_y (index 31 has the infinite torque)
  EXPECT_EQ(A.sbad, 10);  // x < lo (20's NaN position comes later)
  EXPECT_EQ(s.cell[5], 6u + 7u * uint32_t(s.y[5] * G.inv[1]));  // x == hi: the last column
  EXPECT_EQ(s.cell[6] / 7u, 16u);                              // y == hi: the last row
  EXPECT_EQ(s.cell[7] % 7u, 0u);                               // x == lo: the first column
  EXPECT_EQ(s.cell[10], 0u);
  EXPECT_EQ(A.changed, 1);
  double d2 = 0;
  for (long p = 0; p < n; ++p) {
    const uint32_t r = s.row_of[size_t(p)];
    const double dx = s.x[size_t(p)] - s.x0[r], dy = s.y[size_t(p)] - s.y0[r];
    if (std::isfinite(dx * dx + dy * dy)) d2 = std::max(d2, dx * dx + dy * dy);
  }
  EXPECT_EQ(A.d2, d2);
  EXPECT_GT(A.d2, 0.0);
  double ylo = inf;  // NaN (particle 20) is not a minimum
  for (double y : s.y)
    if (y < ylo) ylo = y;
  EXPECT_EQ(A.lo[1], ylo);
  EXPECT_EQ(A.lo[0], -0.01);  // particle 10, outside
}

// 3D: every field of every particle, the domain [0, 0.2] x [0, 0.5] x [0, 0.1] (a 7 x 17 x 5
// grid), the same kinds of edge cases on every axis.
struct State3 {
  std::vector<double> mass, inertia, f[3], t[3], v[3], w[3], x[3], x0[3];
  std::vector<uint32_t> row_of, old, cell;
  MotionFields fields() {
    MotionFields M{};
    M.mass = mass.data(), M.inertia = inertia.data();
    for (int d = 0; d < 3; ++d)
      M.f[d] = f[d].data(), M.t[d] = t[d].data(), M.v[d] = v[d].data(), M.w[d] = w[d].data(), M.x[d] = x[d].data();
    return M;
  }
  bool same(const State3& o) const {
    for (int d = 0; d < 3; ++d)
      if (!same_bits(v[d], o.v[d]) || !same_bits(w[d], o.w[d]) || !same_bits(x[d], o.x[d])) return false;
    return cell == o.cell;
  }
};
constexpr double kHi3[3] = {0.2, 0.5, 0.1};
constexpr long kNc3[3] = {7, 17, 5};

State3 make_state3(long n, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  State3 s;
  auto fill = [&](std::vector<double>& v, double lo, double hi) { fill_uniform(v, n, lo, hi, u, rng); };
  fill(s.mass, 1e-4, 3e-3), fill(s.inertia, 1e-10, 1e-8);
  for (int d = 0; d < 3; ++d) {
    fill(s.f[d], -0.05, 0.05), fill(s.t[d], -1e-5, 1e-5), fill(s.v[d], -1.0, 1.0), fill(s.w[d], -50, 50);
    fill(s.x[d], 0.0, kHi3[d]);
    s.x0[d] = s.x[d];
    for (auto& e : s.x0[d]) e += 1e-4 * (u(rng) - 0.5);
  }
  for (long p = 0; p < n; p += 4)  // at rest: the new velocity is F / m dt alone
    for (int d = 0; d < 3; ++d) s.v[d][size_t(p)] = s.w[d][size_t(p)] = 0;
  s.row_of.resize(size_t(n));
  for (long p = 0; p < n; ++p) s.row_of[size_t(p)] = uint32_t((p * 41) % n);
  s.old.resize(size_t(n));
  for (auto& c : s.old) c = uint32_t(u(rng) * 7 * 17 * 5);
  s.cell.assign(size_t(n), 12345u);
  auto rest = [&](long p, int d, double at) { s.x[d][size_t(p)] = at, s.v[d][size_t(p)] = 0, s.f[d][size_t(p)] = 0; };
  rest(5, 0, 0.2), rest(6, 1, 0.5), rest(7, 2, 0.1), rest(8, 2, 0.0), rest(9, 0, 0.0);  // faces
  rest(10, 2, -0.01);                                                                 // outside, in z
  rest(13, 1, 0.51);                                                                  // outside, in y
  s.f[2][20] = std::numeric_limits<double>::quiet_NaN();
  s.t[0][31] = std::numeric_limits<double>::infinity();
  s.t[1][33] = -std::numeric_limits<double>::infinity();
  return s;
}

ScanGrid grid3(State3& s, bool track, bool compare) {
  ScanGrid G{};
  for (int d = 0; d < 3; ++d) G.lo[d] = 0, G.hi[d] = kHi3[d], G.nc[d] = kNc3[d], G.inv[d] = kNc3[d] / kHi3[d];
  // The engine's order for these cells: y (the most) slowest, so x, then z, then y.
  G.st[0] = 1, G.st[2] = kNc3[0], G.st[1] = kNc3[0] * kNc3[2];
  G.track = track, G.compare = compare;
  G.row_of = s.row_of.data(), G.x0 = s.x0[0].data(), G.y0 = s.x0[1].data(), G.z0 = s.x0[2].data();
  G.old = s.old.data(), G.cell = s.cell.data();
  return G;
}

TEST(Integrate, TwoLane3DFormMatchesTheScalarFormBitForBit) {
  if (const std::string why = form_missing(Form::TwoLanes); !why.empty()) GTEST_SKIP() << why;
  expect_forms_agree<3>(Form::TwoLanes, 11u, make_state3, grid3, [](const State3& a, const State3& c) { return a.same(c); });
}

TEST(Integrate, EightLane3DFormMatchesTheScalarFormBitForBit) {
  if (const std::string why = form_missing(Form::EightLanes); !why.empty()) GTEST_SKIP() << why;
  expect_forms_agree<3>(Form::EightLanes, 11u, make_state3, grid3, [](const State3& a, const State3& c) { return a.same(c); });
}

TEST(Integrate, Dispatched3DFormMatchesTheScalarFormAndFindsTheEdgeCases) {
  expect_forms_agree<3>(Form::Block, 11u, make_state3, grid3, [](const State3& a, const State3& c) { return a.same(c); });
  // What the comparison relies on: the cases are there (against the definitions).
  State3 s = make_state3(64, 3u);
  const ScanGrid G = grid3(s, true, true);
  constexpr double inf = std::numeric_limits<double>::infinity();
  IntegrateAcc A{64, 64, 0, 0.0, {inf, inf, inf}, 0.0};
  integrate_block<3>(s.fields(), MotionParams{1e-6, 0.0, false}, G, 0, 64, false, A);
  EXPECT_EQ(A.bad, 20);   // NaN f_z (31 and 33 have infinite torques)
  EXPECT_EQ(A.sbad, 10);  // z < lo
  EXPECT_EQ(s.cell[7] / 7u % 5u, 4u);     // z == hi: the last layer (cell = x + 7 z + 35 y)
  EXPECT_EQ(s.cell[8] / 7u % 5u, 0u);     // z == lo: the first
  EXPECT_EQ(s.cell[5] % 7u, 6u);          // x == hi: the last column
  EXPECT_EQ(s.cell[6] / 35u, 16u);        // y == hi: the last row
  EXPECT_EQ(s.cell[13], 0u);              // outside in y
  EXPECT_EQ(A.lo[2], -0.01);
  EXPECT_GT(A.d2, 0.0);
}

}  // namespace
}  // namespace granaria
