#pragma once
// JKR adhesive normal contact (Johnson, Kendall & Roberts 1971, Proc R Soc A 324:301) in the form
// used by Thornton (paper eq. 7-8; Thornton & Yin 1991; Thornton & Ning 1998), gamma = surface
// energy per surface (w = 2 gamma), contact-physics.md §3:
//   N1 = 4 E* a^3 / (3 R*),  N = N1 - 4 sqrt(pi gamma E* a^3),  Nc = 3 pi gamma R*,
//   alpha = a^2 / R* - 2 sqrt(pi gamma a / E*).
// Thornton's incremental form dN = 2 E* a dalpha (3 sqrt(N1) - 3 sqrt(Nc)) / (3 sqrt(N1) - sqrt(Nc))
// (paper eq. 8) is exactly dN/dalpha of the pair above, but it is singular at separation
// (N1 = Nc/9, a = a_f, where dalpha/da = 0), so we do NOT integrate it: each step a is solved
// from alpha by Newton on the stable branch a >= a_f, started from last step's a (history), and
// N follows from a (total form, no drift).
// Life cycle (§3.3): no force while approaching at alpha < 0 (no snap-in); the bond forms when
// alpha first exceeds 0 (N = -8/9 Nc at alpha = 0), follows JKR in loading and unloading, stays
// bonded at negative overlap down to alpha_f = -3 a_f^2 / R*, a_f^3 = pi gamma R*^2 / (4 E*)
// (N = -5/9 Nc there, Thornton & Ning 1998 eq. 49) and breaks below it: the law then returns
// active = false and the composite erases the whole history.
#include <algorithm>
#include <cmath>
#include <cstdint>

#if defined(__SSE2_MATH__)
#include <emmintrin.h>
#endif

#include "physics/contact_geometry.hpp"
#include "physics/lanes.hpp"  // GRANARIA_EIGHT_LANES, eight_lanes()
#include "physics/material.hpp"

namespace granaria::physics {

struct JkrNormal {
  static constexpr const char* keyword = "jkr";
  static constexpr bool adhesive = true;
  static constexpr bool uses_mass = false;  // does not read ContactGeom::mstar
  struct Params {
    double Estar = 0, gamma = 0;
    double sqrt_pg_over_E = 0;  // sqrt(pi gamma / E*)
    double sqrt_pgE = 0;        // sqrt(pi gamma E*)
    static Params from(const MaterialPair& p) {
      return {p.Estar, p.gamma, std::sqrt(M_PI * p.gamma / p.Estar),
              std::sqrt(M_PI * p.gamma * p.Estar)};
    }
  };
  struct History {
    int32_t bonded = 0;  // 1 from first touch until alpha < alpha_f
    double N_prev = 0;   // normal force of the previous step (N)
    double a_prev = 0;   // contact radius of the previous step (m): Newton's start
    template <class V> void visit(V&& v) {
      v("jkr_bonded", bonded, "1");
      v("normal_force_prev", N_prev, "N");
      v("jkr_contact_radius_prev", a_prev, "m");
    }
  };

  // Separation contact radius and overlap (m) of a contact of effective radius R*.
  static double separation_radius(const Params& p, double Rstar) {
    return std::cbrt(M_PI * p.gamma * Rstar * Rstar / (4.0 * p.Estar));
  }
  static double separation_overlap(const Params& p, double Rstar) {
    const double af = separation_radius(p, Rstar);
    return -3.0 * af * af / Rstar;
  }
  static double pulloff_force(const Params& p, double Rstar) { return 3.0 * M_PI * p.gamma * Rstar; }

  // |alpha_f| grows as R*^(1/3): the largest R* bounds it; 25% margin.
  static double detection_range(const Params& p, double Rstar_max) {
    if (!(p.gamma > 0.0)) return 0.0;
    return 1.25 * std::abs(separation_overlap(p, Rstar_max));
  }

  // Newton's start for the stable-branch contact radius (below): f's coefficients, and
  // sqrt(a_guess) (last step's radius) if right of x_f, else x0 = (|alpha| R*)^(1/4) + C^(1/3),
  // where f(x0) >= 0.
  struct Solve {
    double C, q, x;
  };
  static Solve newton_start(const Params& p, double Rstar, double alpha, double a_guess) {
    Solve s{2.0 * Rstar * p.sqrt_pg_over_E, alpha * Rstar, std::sqrt(a_guess)};
    if (!(a_guess > 0.0 && 4.0 * s.x * s.x * s.x > s.C))  // no guess, or one left of x_f
      s.x = std::sqrt(std::sqrt(std::abs(s.q))) + std::cbrt(s.C);
    return s;
  }
  // Stable-branch contact radius for an overlap alpha >= alpha_f. With x = sqrt(a):
  // f(x) = x^4 - C x - alpha R* = 0, C = 2 R* sqrt(pi gamma / E*). f is convex, and increasing
  // for x > x_f = (C/4)^(1/3). Newton from any start right of x_f reaches the root: from the
  // left one step overshoots to the right (convexity), from the right it decreases
  // monotonically. Stops when the next correction would be below half an ulp (Newton's error
  // after a step d is f''/(2 f') d^2 = 6 x^2 d^2 / f'), or, after the first step, when x no
  // longer decreases (the ill-conditioned end near x_f). Returns x = sqrt(a) (compute() uses
  // a^(3/2) = x^3); iterations: the steps that did not stop it (newton_loop).
  static double contact_radius_sqrt(const Params& p, double Rstar, double alpha, double a_guess,
                                    int* iterations = nullptr) {
    const Solve s = newton_start(p, Rstar, alpha, a_guess);
    int it = 0;
    const double x = newton_loop(s.C, s.q, s.x, it);
    if (iterations) *iterations = it;
    return x;
  }
  static double contact_radius(const Params& p, double Rstar, double alpha, double a_guess = 0.0) {
    const double x = contact_radius_sqrt(p, Rstar, alpha, a_guess);
    return x * x;
  }
  // Newton from x; it counts the steps that did not stop it (cap kMaxSteps), it > 0: past
  // the first step.
  static constexpr int kMaxSteps = 200;
  static double newton_loop(double C, double q, double x, int& it) {
    for (; it < kMaxSteps; ++it) {
      const double x3 = x * x * x;
      const double fp = 4.0 * x3 - C;
      if (!(fp > 0.0)) break;  // reached x_f (double root at alpha = alpha_f)
      const double f = x3 * x - C * x - q;
      const double d = f / fp;
      const double xn = x - d;
      // No longer decreasing: converged (only the first step may move right, from a start
      // left of the root; later a rightward step is rounding noise, which near x_f would
      // otherwise alternate about the root until the iteration cap).
      if (!(xn < x) && (f >= 0.0 || it > 0)) break;
      x = xn;
      if (6.0 * x * d * d < 0x1p-54 * fp) break;  // the next correction < 2^-54 x
    }
    return x;
  }
  // newton_loop for n solves side by side: step k of all, then step k + 1, for kSideSteps
  // steps, the stops as masks; solves still going finish in newton_loop. The same operations
  // per lane (no FMA: -ffp-contract=off), so the same bits and counts. A stopped lane still
  // divides (it may raise the divide-by-zero flag; nothing traps). it: per solve, the steps
  // that did not stop it (may be null). Eight per AVX-512 register where the CPU has it
  // (newton_octets), else two per SSE2 register (newton_pairs).
  static constexpr int kSideSteps = 4;
  static_assert(kSideSteps < kMaxSteps);
  static void newton_side_by_side(const double* __restrict C, const double* __restrict q,
                                  double* __restrict x, int n, int* __restrict it = nullptr) {
#if defined(GRANARIA_EIGHT_LANES)
    if (eight_lanes()) return newton_octets(C, q, x, n, it);
#endif
    newton_pairs(C, q, x, n, it);
  }
  static void newton_pairs(const double* __restrict C, const double* __restrict q, double* __restrict x,
                           int n, int* __restrict it = nullptr) {
    int v = 0;
#if defined(__SSE2_MATH__)  // and so scalar doubles in SSE2 too, not x87
    const __m128d four = _mm_set1_pd(4.0), six = _mm_set1_pd(6.0), zero = _mm_setzero_pd();
    const __m128d tiny = _mm_set1_pd(0x1p-54);
    // Step k of every pair, then step k + 1: the pairs' chains of dependent steps overlap.
    constexpr int kPairs = 8;
    for (; v + 2 <= n;) {
      const int np = std::min(kPairs, (n - v) / 2);
      __m128d xv[kPairs], live[kPairs];
      __m128i steps[kPairs];
      for (int u = 0; u < np; ++u)
        xv[u] = _mm_loadu_pd(x + v + 2 * u), live[u] = _mm_castsi128_pd(_mm_set1_epi32(-1)),
        steps[u] = _mm_setzero_si128();
      for (int k = 0; k < kSideSteps; ++k) {
        int any = 0;
        for (int u = 0; u < np; ++u) {
          const __m128d c = _mm_loadu_pd(C + v + 2 * u), qq = _mm_loadu_pd(q + v + 2 * u);
          const __m128d x3 = _mm_mul_pd(_mm_mul_pd(xv[u], xv[u]), xv[u]);
          const __m128d fp = _mm_sub_pd(_mm_mul_pd(four, x3), c);
          const __m128d f = _mm_sub_pd(_mm_sub_pd(_mm_mul_pd(x3, xv[u]), _mm_mul_pd(c, xv[u])), qq);
          const __m128d d = _mm_div_pd(f, fp);  // not used where fp <= 0
          const __m128d xn = _mm_sub_pd(xv[u], d);
          __m128d rightward = _mm_cmpnlt_pd(xn, xv[u]);  // !(xn < x)
          if (k == 0) rightward = _mm_and_pd(rightward, _mm_cmpge_pd(f, zero));
          const __m128d take = _mm_andnot_pd(rightward, _mm_and_pd(live[u], _mm_cmpgt_pd(fp, zero)));
          xv[u] = _mm_or_pd(_mm_and_pd(take, xn), _mm_andnot_pd(take, xv[u]));
          const __m128d conv =
              _mm_cmplt_pd(_mm_mul_pd(_mm_mul_pd(_mm_mul_pd(six, xn), d), d), _mm_mul_pd(tiny, fp));
          live[u] = _mm_andnot_pd(conv, take);
          steps[u] = _mm_sub_epi64(steps[u], _mm_castpd_si128(live[u]));  // a live lane is -1
          any |= _mm_movemask_pd(live[u]);
        }
        if (any == 0) break;
      }
      for (int u = 0; u < np; ++u) {
        _mm_storeu_pd(x + v + 2 * u, xv[u]);
        const int lm = _mm_movemask_pd(live[u]);
        alignas(16) int64_t st[2];
        _mm_store_si128(reinterpret_cast<__m128i*>(st), steps[u]);
        for (int l = 0; l < 2; ++l) {
          const int w = v + 2 * u + l;
          int s = int(st[l]);
          if ((lm >> l) & 1) x[w] = newton_loop(C[w], q[w], x[w], s);
          if (it) it[w] = s;
        }
      }
      v += 2 * np;
    }
#endif
    for (; v < n; ++v) {
      int s = 0;
      x[v] = newton_loop(C[v], q[v], x[v], s);
      if (it) it[v] = s;
    }
  }

#if defined(GRANARIA_EIGHT_LANES)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wuninitialized"  // GCC bug 105593, as in engine/integrate.hpp
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
  // newton_pairs' steps eight solves to a register (AVX-512F: the CPU must have it), up to
  // kOctets registers side by side; the last register's missing lanes are masked off (never
  // live). A 512-bit divide takes as long as a 128-bit one on this machine kind
  // (docs/performance.md, session 22).
  static constexpr int kOctets = 4;
  __attribute__((target("avx512f"))) static void newton_octets(const double* __restrict C,
                                                               const double* __restrict q, double* __restrict x,
                                                               int n, int* __restrict it = nullptr) {
    const __m512d four = _mm512_set1_pd(4.0), six = _mm512_set1_pd(6.0), zero = _mm512_setzero_pd();
    const __m512d tiny = _mm512_set1_pd(0x1p-54);
    const __m512i one = _mm512_set1_epi64(1);
    for (int v = 0; v < n;) {
      const int no = std::min(kOctets, (n - v + 7) / 8);
      __m512d xv[kOctets], cv[kOctets], qv[kOctets];
      __mmask8 live[kOctets], in[kOctets];
      __m512i steps[kOctets];
      for (int u = 0; u < no; ++u) {
        const int b = v + 8 * u, left = n - b;
        in[u] = left >= 8 ? __mmask8(0xff) : __mmask8((1u << left) - 1u);
        xv[u] = _mm512_maskz_loadu_pd(in[u], x + b), cv[u] = _mm512_maskz_loadu_pd(in[u], C + b);
        qv[u] = _mm512_maskz_loadu_pd(in[u], q + b);
        live[u] = in[u], steps[u] = _mm512_setzero_si512();
      }
      for (int k = 0; k < kSideSteps; ++k) {
        __mmask8 any = 0;
        for (int u = 0; u < no; ++u) {
          const __m512d x3 = _mm512_mul_pd(_mm512_mul_pd(xv[u], xv[u]), xv[u]);
          const __m512d fp = _mm512_sub_pd(_mm512_mul_pd(four, x3), cv[u]);
          const __m512d f = _mm512_sub_pd(_mm512_sub_pd(_mm512_mul_pd(x3, xv[u]), _mm512_mul_pd(cv[u], xv[u])), qv[u]);
          const __m512d d = _mm512_div_pd(f, fp);  // not used where fp <= 0
          const __m512d xn = _mm512_sub_pd(xv[u], d);
          __mmask8 rightward = _mm512_cmp_pd_mask(xn, xv[u], _CMP_NLT_UQ);  // !(xn < x)
          if (k == 0) rightward &= _mm512_cmp_pd_mask(f, zero, _CMP_GE_OQ);
          const __mmask8 take = __mmask8(~rightward & live[u] & _mm512_cmp_pd_mask(fp, zero, _CMP_GT_OQ));
          xv[u] = _mm512_mask_mov_pd(xv[u], take, xn);
          const __mmask8 conv =
              _mm512_cmp_pd_mask(_mm512_mul_pd(_mm512_mul_pd(_mm512_mul_pd(six, xn), d), d), _mm512_mul_pd(tiny, fp),
                                 _CMP_LT_OQ);
          live[u] = __mmask8(take & ~conv);
          steps[u] = _mm512_mask_add_epi64(steps[u], live[u], steps[u], one);
          any |= live[u];
        }
        if (any == 0) break;
      }
      for (int u = 0; u < no; ++u) {
        const int b = v + 8 * u;
        _mm512_mask_storeu_pd(x + b, in[u], xv[u]);
        alignas(64) int64_t st[8];
        _mm512_store_epi64(st, steps[u]);
        for (int l = 0; l < 8; ++l) {
          if (!((in[u] >> l) & 1)) break;
          int s = int(st[l]);
          if ((live[u] >> l) & 1) x[b + l] = newton_loop(C[b + l], q[b + l], x[b + l], s);
          if (it) it[b + l] = s;
        }
      }
      v += 8 * no;
    }
  }
#pragma GCC diagnostic pop
#endif

  // compute() in two parts around the solve, so that the engine can solve a block of
  // contacts side by side: begin() returns true when a solve is needed (s: its C, q and
  // start), end() takes its root x. first: the touch step (for end()).
  [[gnu::always_inline]] static bool begin(const Params& p, const ContactGeom& g, History& h,
                                           NormalResult& r, Solve& s, bool& first) {
    const double alpha = g.overlap;
    if (!(p.gamma > 0.0)) {  // no surface energy: plain Hertz
      if (alpha <= 0.0) return false;
      r.active = true;
      r.a = std::sqrt(g.Rstar * alpha);
      r.N = 4.0 * p.Estar * r.a * r.a * r.a / (3.0 * g.Rstar);
      r.kn = 2.0 * p.Estar * r.a;
      r.dN = r.N - h.N_prev;
      if (h.N_prev == 0.0) r.a_onset = (2.0 / 3.0) * onset_fraction(g) * r.a;  // a ~ sqrt(t)
      h.N_prev = r.N;
      return false;
    }
    first = h.bonded == 0;
    if (first) {
      if (alpha <= 0.0) return false;  // approaching: no force, no snap-in
      h.bonded = 1;                    // first touch
    } else if (alpha < 0.0 && alpha < separation_overlap(p, g.Rstar)) {
      return false;  // bond breaks: caller resets the history
    }
    r.active = true;
    s = newton_start(p, g.Rstar, alpha, h.a_prev);
    return true;
  }
  [[gnu::always_inline]] static void end(const Params& p, const ContactGeom& g, History& h,
                                         NormalResult& r, double x, bool first) {
    const double a = x * x, x3 = x * x * x;  // x3 = a^(3/2)
    h.a_prev = a;
    r.a = a;
    r.N = 4.0 * p.Estar * x3 * x3 / (3.0 * g.Rstar) - 4.0 * p.sqrt_pgE * x3;
    r.Nc = pulloff_force(p, g.Rstar);
    // Hertz (elastic) stiffness 2 E* a; the JKR tangent (paper eq. 8 factor) is singular at
    // separation and is not used by any consumer of kn.
    r.kn = 2.0 * p.Estar * a;
    r.dN = r.N - h.N_prev;
    if (first) r.a_onset = onset_fraction(g) * a;  // the radius snaps in at the touch
    h.N_prev = r.N;
  }
  [[gnu::always_inline]] static NormalResult compute(const Params& p, const ContactGeom& g, History& h) {
    NormalResult r;
    Solve s;
    bool first = false;
    if (begin(p, g, h, r, s, first)) {
      int it = 0;
      end(p, g, h, r, newton_loop(s.C, s.q, s.x, it), first);
    }
    return r;
  }
  // Total (elastic + surface) energy along the JKR curve, U = int N dalpha from a = 0:
  // U(a) = 8 E* a^5 / (15 R*^2) - (8/3) sqrt(pi gamma E*) a^(7/2) / R* + 2 pi gamma a^2
  // (integrating N(a) dalpha/da of the pair in the header; U(a=0) = 0, U = -1.2 pi gamma a^2
  // at alpha = 0, so the snap-in's release of surface energy is counted). gamma = 0: Hertz.
  static double energy(const Params& p, const ContactGeom& g, const NormalResult& r) {
    if (!r.active) return 0.0;
    const double a = r.a, R = g.Rstar;
    if (!(p.gamma > 0.0)) return 0.4 * r.N * g.overlap;
    const double a2 = a * a;
    return 8.0 * p.Estar * a2 * a2 * a / (15.0 * R * R) -
           (8.0 / 3.0) * p.sqrt_pgE * a2 * a * std::sqrt(a) / R + 2.0 * M_PI * p.gamma * a2;
  }
};

}  // namespace granaria::physics
