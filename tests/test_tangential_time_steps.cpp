// Time-step convergence of the tangential laws alone, driven along a prescribed smooth contact
// history (Hertz normal overlap alpha(t) = A sin(pi t / tc), a tangential displacement that
// slides, sticks, reverses and slides back): coarse steps against a 256x finer run of the same
// law. The laws integrate their history in Strang steps (physics/mindlin_deresiewicz.hpp,
// noslip_spring_step); the first-order steps they replace (Thornton's printed M&D step, the
// no-slip scaling before the increment) miss these tolerances by 2-20x.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "physics/mindlin_deresiewicz.hpp"
#include "physics/mindlin_noslip.hpp"

using namespace granaria;
using namespace granaria::physics;

namespace {
// The paper's glass on glass at R* = 0.15 mm; contact time 2.16 us, peak overlap 0.63 um.
struct Path {
  double Estar = 3.5e10, Gstar = 1.4e10, Rstar = 1.5e-4, mu = 0.35;
  double A = 6.3e-7, tc = 2.16e-6, Vt = 0.2;  // Vt: tangential speed scale (m/s)
  double D = 0;  // > 0: the displacement D sin^2(pi t / tc) instead (starts at rest)
  double overlap(double t) const { return A * std::sin(M_PI * t / tc); }
  // Tangential displacement: integral of Vt (cos(1.3 pi t / tc) - 0.2) dt.
  double disp(double t) const {
    if (D > 0) return D * std::pow(std::sin(M_PI * t / tc), 2);
    return Vt * (tc / (1.3 * M_PI) * std::sin(1.3 * M_PI * t / tc) - 0.2 * t);
  }
};

// T / (mu N) at t = k tc / 10 (k = 1..9) with `steps` steps over the contact; the law sees
// what the engine and the Hertz law hand it (overlap, vn, vt = displacement increment / dt, N,
// dN, a, a_onset).
template <class Law>
std::vector<double> drive(const Path& P, int steps) {
  MaterialPair mp;
  mp.Estar = P.Estar, mp.Gstar = P.Gstar, mp.mu = P.mu;
  const typename Law::Params p = Law::Params::from(mp);
  typename Law::History h;
  const double dt = P.tc / steps;
  double N_prev = 0;
  std::vector<double> out;
  for (int k = 1; k < steps; ++k) {
    const double t = k * dt;
    ContactGeom g;
    g.overlap = P.overlap(t), g.Rstar = P.Rstar, g.n = Vec3(1, 0, 0), g.dt = dt;
    g.vn = -(P.overlap(t) - P.overlap(t - dt)) / dt;
    g.vt = Vec3(0, (P.disp(t) - P.disp(t - dt)) / dt, 0);
    NormalResult nr;
    nr.active = true;
    nr.a = std::sqrt(P.Rstar * g.overlap);
    nr.N = 4.0 * P.Estar * nr.a * nr.a * nr.a / (3.0 * P.Rstar);
    nr.dN = nr.N - N_prev;
    if (k == 1) nr.a_onset = (2.0 / 3.0) * nr.a;  // touch at t = 0, a ~ sqrt(t)
    N_prev = nr.N;
    const Vec3 T = Law::compute(p, g, nr, h);
    if ((10 * k) % steps == 0) out.push_back(T[1] / (P.mu * nr.N));
  }
  return out;
}

template <class Law>
double worst_error(const Path& P, int steps) {
  const std::vector<double> c = drive<Law>(P, steps), f = drive<Law>(P, 256 * steps);
  EXPECT_EQ(c.size(), 9u);
  EXPECT_EQ(f.size(), 9u);
  double e = 0;
  for (size_t k = 0; k < c.size() && k < f.size(); ++k) e = std::max(e, std::abs(c[k] - f[k]));
  return e;
}
}  // namespace

TEST(TangentialTimeSteps, MindlinDeresiewiczAt40StepsPerContactIsWithinHalfAPercentOfMuN) {
  // Micro-slip from the first touch (Vt = 0.2) and sliding from it (Vt = 0.5).
  for (double Vt : {0.2, 0.5}) {
    Path P;
    P.Vt = Vt;
    EXPECT_LT(worst_error<MindlinDeresiewicz>(P, 40), 5e-3) << "Vt = " << Vt;
  }
}

TEST(TangentialTimeSteps, MindlinDeresiewiczErrorShrinksWhenTheStepHalves) {
  Path P;
  EXPECT_LT(worst_error<MindlinDeresiewicz>(P, 80), 0.6 * worst_error<MindlinDeresiewicz>(P, 40));
}

TEST(TangentialTimeSteps, NoSlipSpringAt40StepsPerContactIsWithinAThousandthOfMuNAndConverges) {
  // A displacement that starts at rest and stays below mu N until late unloading: the spring
  // with its unloading scaling. Measured: 5.2e-4 at 40 steps, 1.7e-4 at 80 (the first-order
  // form: 1.25e-2 and 6.3e-3); the order is below 2 because a ~ sqrt(t) at the touch and
  // sqrt(tc - t) at separation.
  Path P;
  P.D = 2e-8;
  const double e40 = worst_error<MindlinNoSlip>(P, 40), e80 = worst_error<MindlinNoSlip>(P, 80);
  EXPECT_LT(e40, 1e-3);
  EXPECT_GT(e40 / e80, 2.5) << e40 << " " << e80;
}

TEST(TangentialTimeSteps, TurningPointDoesNotDependOnWhereTheReversalFallsInAStep) {
  // Rising N (guard steps near the reversal): the turning point, net of the slip limit it
  // moves with (T* - mu N, constant while unloading), must not depend on the grid's phase.
  // Taking T* at a step boundary instead errs by up to mu dN / 2.
  MaterialPair mp;
  mp.Estar = 3.5e10, mp.Gstar = 1.4e10, mp.mu = 0.35;
  const MindlinDeresiewicz::Params p = MindlinDeresiewicz::Params::from(mp);
  const double R = 1.5e-4, N0 = 0.05, Ndot = 0.05 / 1e-6, dmax = 2e-9, w = M_PI / 2e-6;
  const double dt = 2e-8;  // 50 steps to the reversal at t = 1 us
  std::vector<double> X;
  for (double phase : {0.05, 0.35, 0.65, 0.95}) {
    MindlinDeresiewicz::History h;
    double N_prev = N0, t_prev = 0;
    for (int k = 0; k < 60; ++k) {
      const double t = (k + phase) * dt, N = N0 + Ndot * t;
      ContactGeom g;
      g.n = Vec3(1, 0, 0), g.dt = t - t_prev, g.overlap = 1e-7, g.Rstar = R;
      g.vt = Vec3(0, dmax * (std::sin(w * t) - std::sin(w * t_prev)) / g.dt, 0);
      NormalResult nr;
      nr.active = true, nr.N = N, nr.dN = N - N_prev;
      nr.a = std::cbrt(3 * R * N / (4 * mp.Estar));
      MindlinDeresiewicz::compute(p, g, nr, h);
      N_prev = N, t_prev = t;
    }
    ASSERT_EQ(h.md.branch, 1);
    X.push_back(h.md.Tstar - mp.mu * N_prev);
  }
  const double scale = mp.mu * Ndot * dt;  // mu dN of one step
  for (double x : X) EXPECT_NEAR(x, X[0], 0.02 * scale);
}
