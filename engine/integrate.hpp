#pragma once
// Steps 5+6 of the step loop, per particle: the integration (paper eq. 1-4, central
// differences as in TRUBAL) and the scan of the new position for the next step's sort (its
// cell, the domain test, the displacement since the neighbour list was built).
//   v^{n+1/2} = [v^{n-1/2}(1 - c dt/2) + (F/m) dt] / (1 + c dt/2),  x^{n+1} = x^n + v^{n+1/2} dt,
//   c = beta (1/s), or beta/m (Absolute); likewise for the spin with T and I.
// Three forms: one particle at a time, two at a time (SSE2) and eight at a time (AVX-512F,
// where the CPU has it), one per lane. Each lane does the scalar form's IEEE operations in its
// order (no -ffast-math, no FMA contraction: -ffp-contract=off in CMakeLists.txt), so all give
// the same bits (test_integrate.cpp). NaN payloads and signs are not part of that promise: a
// NaN stops the run (the guards name the particle).
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

#include "physics/lanes.hpp"  // GRANARIA_EIGHT_LANES, eight_lanes()

#if defined(__SSE2__)
#include <emmintrin.h>
#endif
#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#endif

namespace granaria {

// The cell coordinate along one axis; v == hi falls in the last cell.
inline long cell_coord(double v, double lo, double inv, long nc) {
  return std::min<long>(static_cast<long>((v - lo) * inv), nc - 1);
}

// The grid and arrays of the sort's scan. track: fold the displacement since the list build
// (x0/y0/z0 by row, row_of by store index) into d2max; compare: note whether cell[p] differs
// from old[p].
struct ScanGrid {
  double lo[3], hi[3], inv[3];
  long nc[3];
  long st[3];  // cell = sum over the axes d of st[d] * (cell coordinate along d); quasi-2D: 1, nc[0]
  bool track, compare;
  const uint32_t* row_of;
  const double *x0, *y0, *z0;
  const uint32_t* old;
  uint32_t* cell;
};

// The scan of one particle: d2max (if track), the domain test (outside or not finite: bad =
// min(bad, p), cell 0), its cell into cell[p], changed |= cell differs (if compare).
template <int Dim>
inline void scan_cell(const ScanGrid& G, long p, double x, double y, double z, double& d2max,
                      long& bad, int& changed) {
  if (G.track) {
    const uint32_t a = G.row_of[p];
    const double dx = x - G.x0[a], dy = y - G.y0[a];
    double d2 = dx * dx + dy * dy;
    if constexpr (Dim == 3) {
      const double dz = z - G.z0[a];
      d2 += dz * dz;
    }
    d2max = std::max(d2max, d2);
  }
  bool in = (x >= G.lo[0]) & (x <= G.hi[0]) & (y >= G.lo[1]) & (y <= G.hi[1]);  // false for NaN
  if constexpr (Dim == 3) in = in & (z >= G.lo[2]) & (z <= G.hi[2]);
  if (!in) {
    bad = std::min(bad, p);
    G.cell[p] = 0;
    return;
  }
  auto coord = [&G](double v, int d) { return cell_coord(v, G.lo[d], G.inv[d], G.nc[d]); };
  long c = G.st[0] * coord(x, 0) + G.st[1] * coord(y, 1);
  if constexpr (Dim == 3) c += G.st[2] * coord(z, 2);
  G.cell[p] = static_cast<uint32_t>(c);
  if (G.compare) changed |= int(G.old[p] != uint32_t(c));
}

// The store's fields the integration reads (mass, inertia, f, t) and writes (v, w, x).
// Quasi-2D uses f[0..1], t[2], v[0..1], w[2], x[0..1]; v[2], w[0..1] only with check_inert.
struct MotionFields {
  const double *mass, *inertia;
  const double *f[3], *t[3];
  double *v[3], *w[3], *x[3];
};
struct MotionParams {
  double dt, beta;  // beta: the damping (paper eq. 1-2); 0: undamped
  bool absolute;    // c = beta / m (and beta / I), else c = beta
};
struct IntegrateAcc {
  long bad, sbad;  // first particle with a non-finite v or w / outside the domain
  int changed;     // a cell changed
  double d2;       // largest squared displacement since the list build
  double lo[3];    // smallest new coordinate per axis (quasi-2D: x, y)
  double step2;    // largest squared step |v dt|^2 (v the new velocity; the sum over axes in
                   // order): bounds the next step's overlaps (the engine's overlap bound)
};

// One particle. check_inert (quasi-2D, after particles_mut): v_z, w_x, w_y, not integrated,
// are checked for finiteness too.
template <int Dim>
inline void integrate_one(const MotionFields& M, const MotionParams& P, const ScanGrid& G, long p,
                          bool check_inert, IntegrateAcc& A) {
  const double m = M.mass[p], I = M.inertia[p], dt = P.dt, beta = P.beta;
  const double F[3] = {M.f[0][p], M.f[1][p], Dim == 3 ? M.f[2][p] : 0.0};
  const double T[3] = {Dim == 3 ? M.t[0][p] : 0.0, Dim == 3 ? M.t[1][p] : 0.0, M.t[2][p]};
  double* v[3] = {&M.v[0][p], &M.v[1][p], Dim == 3 || check_inert ? &M.v[2][p] : nullptr};
  double* w[3] = {Dim == 3 || check_inert ? &M.w[0][p] : nullptr,
                  Dim == 3 || check_inert ? &M.w[1][p] : nullptr, &M.w[2][p]};
  double* x[3] = {&M.x[0][p], &M.x[1][p], Dim == 3 ? &M.x[2][p] : nullptr};
  // beta = 0: c = 0, and v (1 - 0) and / (1 + 0) are exact, so the short form gives the same
  // bits without two divisions.
  if (beta == 0.0) {
    for (int e = 0; e < Dim; ++e) *v[e] += F[e] / m * dt, *x[e] += *v[e] * dt;
    for (int e = (Dim == 2 ? 2 : 0); e < 3; ++e) *w[e] += T[e] / I * dt;
  } else {
    const double ct = (P.absolute ? beta / m : beta) * 0.5 * dt;
    const double cr = (P.absolute ? beta / I : beta) * 0.5 * dt;
    for (int e = 0; e < Dim; ++e) {
      *v[e] = (*v[e] * (1.0 - ct) + F[e] / m * dt) / (1.0 + ct);
      *x[e] += *v[e] * dt;
    }
    for (int e = (Dim == 2 ? 2 : 0); e < 3; ++e)
      *w[e] = (*w[e] * (1.0 - cr) + T[e] / I * dt) / (1.0 + cr);
  }
  const bool fin = Dim == 3 ? std::isfinite(*v[0] + *v[1] + *v[2] + *w[0] + *w[1] + *w[2])
                            : std::isfinite(*v[0] + *v[1] + *w[2]) &&
                                  (!check_inert || std::isfinite(*v[2] + *w[0] + *w[1]));
  if (!fin) A.bad = std::min(A.bad, p);
  double s2 = 0;
  for (int d = 0; d < Dim; ++d) s2 = d == 0 ? (*v[0] * dt) * (*v[0] * dt) : s2 + (*v[d] * dt) * (*v[d] * dt);
  A.step2 = std::max(A.step2, s2);
  for (int d = 0; d < Dim; ++d) A.lo[d] = std::min(A.lo[d], *x[d]);
  scan_cell<Dim>(G, p, *x[0], *x[1], Dim == 3 ? *x[2] : 0.0, A.d2, A.sbad, A.changed);
}

#if defined(__SSE2__)
// Bit k set: lane k of s is finite (|s| < inf is false for inf and NaN), as std::isfinite.
inline int finite_lanes(__m128d s) {
  const __m128d abs_mask = _mm_castsi128_pd(_mm_set1_epi64x(0x7fffffffffffffffLL));
  const __m128d inf = _mm_set1_pd(std::numeric_limits<double>::infinity());
  return _mm_movemask_pd(_mm_cmplt_pd(_mm_and_pd(s, abs_mask), inf));
}

// Quasi-2D, the particles [b, e) two at a time; returns the first index left for the scalar
// form (the last one when e - b is odd). A pair with a lane outside the domain or not finite
// is rescanned by scan_cell, lane by lane (max and min are idempotent).
inline long integrate_pairs_2d(const MotionFields& M, const MotionParams& P, const ScanGrid& G,
                               long b, long e, IntegrateAcc& A) {
  const double* __restrict mass = M.mass;
  const double* __restrict inertia = M.inertia;
  const double* __restrict fx = M.f[0];
  const double* __restrict fy = M.f[1];
  const double* __restrict tz = M.t[2];
  double* __restrict vx = M.v[0];
  double* __restrict vy = M.v[1];
  double* __restrict wz = M.w[2];
  double* __restrict px = M.x[0];
  double* __restrict py = M.x[1];
  const uint32_t* __restrict row_of = G.row_of;
  const double* __restrict x0 = G.x0;
  const double* __restrict y0 = G.y0;
  const uint32_t* __restrict old = G.old;
  uint32_t* __restrict cell = G.cell;
  const bool track = G.track, compare = G.compare;
  const bool undamped = P.beta == 0.0, absolute = P.absolute;
  const __m128d dt = _mm_set1_pd(P.dt), beta = _mm_set1_pd(P.beta);
  const __m128d half = _mm_set1_pd(0.5), one = _mm_set1_pd(1.0);
  const __m128d lo0 = _mm_set1_pd(G.lo[0]), hi0 = _mm_set1_pd(G.hi[0]);
  const __m128d lo1 = _mm_set1_pd(G.lo[1]), hi1 = _mm_set1_pd(G.hi[1]);
  const __m128d inv0 = _mm_set1_pd(G.inv[0]), inv1 = _mm_set1_pd(G.inv[1]);
  // cell_coord: min(long(u), nc - 1) = long(min(u, nc - 1)) for u >= 0 (nc - 1 is an integer,
  // truncation is monotone). Below 2e8 cells (setup_grid), 32-bit lanes and doubles hold every
  // coordinate and cell number exactly.
  const __m128d last0 = _mm_set1_pd(double(G.nc[0] - 1)), last1 = _mm_set1_pd(double(G.nc[1] - 1));
  const __m128d nc0 = _mm_set1_pd(double(G.nc[0]));
  __m128d d2 = _mm_set1_pd(A.d2), xlo = _mm_set1_pd(A.lo[0]), ylo = _mm_set1_pd(A.lo[1]);
  __m128d st2 = _mm_set1_pd(A.step2);
  __m128i diff = _mm_setzero_si128();
  long p = b;
  for (; p + 1 < e; p += 2) {
    const __m128d m = _mm_loadu_pd(mass + p), I = _mm_loadu_pd(inertia + p);
    __m128d v0 = _mm_loadu_pd(vx + p), v1 = _mm_loadu_pd(vy + p), w = _mm_loadu_pd(wz + p);
    const __m128d a0 = _mm_mul_pd(_mm_div_pd(_mm_loadu_pd(fx + p), m), dt);  // F / m * dt
    const __m128d a1 = _mm_mul_pd(_mm_div_pd(_mm_loadu_pd(fy + p), m), dt);
    const __m128d aw = _mm_mul_pd(_mm_div_pd(_mm_loadu_pd(tz + p), I), dt);  // T / I * dt
    if (undamped) {
      v0 = _mm_add_pd(v0, a0), v1 = _mm_add_pd(v1, a1), w = _mm_add_pd(w, aw);
    } else {
      const __m128d ct = _mm_mul_pd(_mm_mul_pd(absolute ? _mm_div_pd(beta, m) : beta, half), dt);
      const __m128d cr = _mm_mul_pd(_mm_mul_pd(absolute ? _mm_div_pd(beta, I) : beta, half), dt);
      const __m128d ctm = _mm_sub_pd(one, ct), ctp = _mm_add_pd(one, ct);
      v0 = _mm_div_pd(_mm_add_pd(_mm_mul_pd(v0, ctm), a0), ctp);
      v1 = _mm_div_pd(_mm_add_pd(_mm_mul_pd(v1, ctm), a1), ctp);
      w = _mm_div_pd(_mm_add_pd(_mm_mul_pd(w, _mm_sub_pd(one, cr)), aw), _mm_add_pd(one, cr));
    }
    const __m128d sx = _mm_mul_pd(v0, dt), sy = _mm_mul_pd(v1, dt);
    const __m128d x = _mm_add_pd(_mm_loadu_pd(px + p), sx);
    const __m128d y = _mm_add_pd(_mm_loadu_pd(py + p), sy);
    st2 = _mm_max_pd(_mm_add_pd(_mm_mul_pd(sx, sx), _mm_mul_pd(sy, sy)), st2);
    _mm_storeu_pd(vx + p, v0), _mm_storeu_pd(vy + p, v1), _mm_storeu_pd(wz + p, w);
    _mm_storeu_pd(px + p, x), _mm_storeu_pd(py + p, y);
    xlo = _mm_min_pd(x, xlo), ylo = _mm_min_pd(y, ylo);
    const int fin = finite_lanes(_mm_add_pd(_mm_add_pd(v0, v1), w));  // isfinite(v_x + v_y + w_z)
    if (fin != 3) A.bad = std::min(A.bad, (fin & 1) ? p + 1 : p);
    if (track) {  // std::max(acc, d2) keeps acc for a NaN d2; so does maxpd(d2, acc)
      const uint32_t r0 = row_of[p], r1 = row_of[p + 1];
      const __m128d dx = _mm_sub_pd(x, _mm_set_pd(x0[r1], x0[r0]));
      const __m128d dy = _mm_sub_pd(y, _mm_set_pd(y0[r1], y0[r0]));
      d2 = _mm_max_pd(_mm_add_pd(_mm_mul_pd(dx, dx), _mm_mul_pd(dy, dy)), d2);
    }
    const __m128d in = _mm_and_pd(_mm_and_pd(_mm_cmpge_pd(x, lo0), _mm_cmple_pd(x, hi0)),
                                  _mm_and_pd(_mm_cmpge_pd(y, lo1), _mm_cmple_pd(y, hi1)));
    if (_mm_movemask_pd(in) != 3) {  // NaN compares false
      double d2s = 0;
      scan_cell<2>(G, p, px[p], py[p], 0.0, d2s, A.sbad, A.changed);
      scan_cell<2>(G, p + 1, px[p + 1], py[p + 1], 0.0, d2s, A.sbad, A.changed);
      continue;
    }
    const __m128d ux = _mm_min_pd(_mm_mul_pd(_mm_sub_pd(x, lo0), inv0), last0);
    const __m128d uy = _mm_min_pd(_mm_mul_pd(_mm_sub_pd(y, lo1), inv1), last1);
    const __m128d cx = _mm_cvtepi32_pd(_mm_cvttpd_epi32(ux)), cy = _mm_cvtepi32_pd(_mm_cvttpd_epi32(uy));
    const __m128i c = _mm_cvttpd_epi32(_mm_add_pd(cx, _mm_mul_pd(nc0, cy)));
    _mm_storel_epi64(reinterpret_cast<__m128i*>(cell + p), c);
    if (compare)
      diff = _mm_or_si128(diff, _mm_xor_si128(c, _mm_loadl_epi64(reinterpret_cast<const __m128i*>(old + p))));
  }
  auto lane_max = [](__m128d v) { return std::max(_mm_cvtsd_f64(v), _mm_cvtsd_f64(_mm_unpackhi_pd(v, v))); };
  auto lane_min = [](__m128d v) { return std::min(_mm_cvtsd_f64(v), _mm_cvtsd_f64(_mm_unpackhi_pd(v, v))); };
  A.d2 = std::max(A.d2, lane_max(d2));
  A.step2 = std::max(A.step2, lane_max(st2));
  A.lo[0] = std::min(A.lo[0], lane_min(xlo)), A.lo[1] = std::min(A.lo[1], lane_min(ylo));
  if (_mm_movemask_epi8(_mm_cmpeq_epi32(diff, _mm_setzero_si128())) != 0xffff) A.changed = 1;
  return p;
}

// 3D, the particles [b, e) two at a time, as integrate_pairs_2d with the third axis and the
// full spin: the scalar form's operations in its order per lane (a pair's twelve divisions in
// six divpd). Returns the first index left for the scalar form.
inline long integrate_pairs_3d(const MotionFields& M, const MotionParams& P, const ScanGrid& G,
                               long b, long e, IntegrateAcc& A) {
  const double* __restrict mass = M.mass;
  const double* __restrict inertia = M.inertia;
  const double* __restrict f[3] = {M.f[0], M.f[1], M.f[2]};
  const double* __restrict t[3] = {M.t[0], M.t[1], M.t[2]};
  double* __restrict v[3] = {M.v[0], M.v[1], M.v[2]};
  double* __restrict w[3] = {M.w[0], M.w[1], M.w[2]};
  double* __restrict x[3] = {M.x[0], M.x[1], M.x[2]};
  const double* __restrict x0[3] = {G.x0, G.y0, G.z0};
  const uint32_t* __restrict row_of = G.row_of;
  const uint32_t* __restrict old = G.old;
  uint32_t* __restrict cell = G.cell;
  const bool track = G.track, compare = G.compare;
  const bool undamped = P.beta == 0.0, absolute = P.absolute;
  const __m128d dt = _mm_set1_pd(P.dt), beta = _mm_set1_pd(P.beta);
  const __m128d half = _mm_set1_pd(0.5), one = _mm_set1_pd(1.0);
  __m128d lo[3], hi[3], inv[3], last[3], xlo[3];
  for (int d = 0; d < 3; ++d)
    lo[d] = _mm_set1_pd(G.lo[d]), hi[d] = _mm_set1_pd(G.hi[d]), inv[d] = _mm_set1_pd(G.inv[d]),
    last[d] = _mm_set1_pd(double(G.nc[d] - 1)), xlo[d] = _mm_set1_pd(A.lo[d]);
  // The cell number in doubles, exact below 2e8 cells (setup_grid), as in integrate_pairs_2d.
  const __m128d st0 = _mm_set1_pd(double(G.st[0])), st1 = _mm_set1_pd(double(G.st[1])),
                st2c = _mm_set1_pd(double(G.st[2]));
  __m128d d2 = _mm_set1_pd(A.d2), st2 = _mm_set1_pd(A.step2);
  __m128i diff = _mm_setzero_si128();
  long p = b;
  for (; p + 1 < e; p += 2) {
    const __m128d m = _mm_loadu_pd(mass + p), I = _mm_loadu_pd(inertia + p);
    __m128d vv[3], ww[3], xx[3], ct = one, cr = one;
    if (!undamped)
      ct = _mm_mul_pd(_mm_mul_pd(absolute ? _mm_div_pd(beta, m) : beta, half), dt),
      cr = _mm_mul_pd(_mm_mul_pd(absolute ? _mm_div_pd(beta, I) : beta, half), dt);
    for (int d = 0; d < 3; ++d) {
      const __m128d a = _mm_mul_pd(_mm_div_pd(_mm_loadu_pd(f[d] + p), m), dt);  // F / m * dt
      vv[d] = _mm_loadu_pd(v[d] + p);
      if (undamped) {
        vv[d] = _mm_add_pd(vv[d], a);
      } else {
        vv[d] = _mm_div_pd(_mm_add_pd(_mm_mul_pd(vv[d], _mm_sub_pd(one, ct)), a), _mm_add_pd(one, ct));
      }
      xx[d] = _mm_add_pd(_mm_loadu_pd(x[d] + p), _mm_mul_pd(vv[d], dt));
    }
    {
      __m128d s2 = _mm_setzero_pd();
      for (int d = 0; d < 3; ++d) {
        const __m128d sd = _mm_mul_pd(vv[d], dt);
        s2 = d == 0 ? _mm_mul_pd(sd, sd) : _mm_add_pd(s2, _mm_mul_pd(sd, sd));
      }
      st2 = _mm_max_pd(s2, st2);
    }
    for (int d = 0; d < 3; ++d) {
      const __m128d a = _mm_mul_pd(_mm_div_pd(_mm_loadu_pd(t[d] + p), I), dt);  // T / I * dt
      ww[d] = _mm_loadu_pd(w[d] + p);
      if (undamped) {
        ww[d] = _mm_add_pd(ww[d], a);
      } else {
        ww[d] = _mm_div_pd(_mm_add_pd(_mm_mul_pd(ww[d], _mm_sub_pd(one, cr)), a), _mm_add_pd(one, cr));
      }
    }
    for (int d = 0; d < 3; ++d) {
      _mm_storeu_pd(v[d] + p, vv[d]), _mm_storeu_pd(w[d] + p, ww[d]), _mm_storeu_pd(x[d] + p, xx[d]);
      xlo[d] = _mm_min_pd(xx[d], xlo[d]);
    }
    // isfinite(v_x + v_y + v_z + w_x + w_y + w_z), summed in that order
    const int fin = finite_lanes(_mm_add_pd(
        _mm_add_pd(_mm_add_pd(_mm_add_pd(_mm_add_pd(vv[0], vv[1]), vv[2]), ww[0]), ww[1]), ww[2]));
    if (fin != 3) A.bad = std::min(A.bad, (fin & 1) ? p + 1 : p);
    if (track) {  // std::max(acc, d2) keeps acc for a NaN d2; so does maxpd(d2, acc)
      const uint32_t r0 = row_of[p], r1 = row_of[p + 1];
      __m128d s2 = _mm_setzero_pd();
      for (int d = 0; d < 3; ++d) {
        const __m128d dx = _mm_sub_pd(xx[d], _mm_set_pd(x0[d][r1], x0[d][r0]));
        s2 = d == 0 ? _mm_mul_pd(dx, dx) : _mm_add_pd(s2, _mm_mul_pd(dx, dx));
      }
      d2 = _mm_max_pd(s2, d2);
    }
    __m128d in = _mm_and_pd(_mm_cmpge_pd(xx[0], lo[0]), _mm_cmple_pd(xx[0], hi[0]));
    for (int d = 1; d < 3; ++d)
      in = _mm_and_pd(in, _mm_and_pd(_mm_cmpge_pd(xx[d], lo[d]), _mm_cmple_pd(xx[d], hi[d])));
    if (_mm_movemask_pd(in) != 3) {  // NaN compares false
      double d2s = 0;
      for (long q : {p, p + 1}) scan_cell<3>(G, q, x[0][q], x[1][q], x[2][q], d2s, A.sbad, A.changed);
      continue;
    }
    __m128d cc[3];
    for (int d = 0; d < 3; ++d)
      cc[d] = _mm_cvtepi32_pd(_mm_cvttpd_epi32(_mm_min_pd(_mm_mul_pd(_mm_sub_pd(xx[d], lo[d]), inv[d]), last[d])));
    const __m128i c = _mm_cvttpd_epi32(
        _mm_add_pd(_mm_add_pd(_mm_mul_pd(st0, cc[0]), _mm_mul_pd(st1, cc[1])), _mm_mul_pd(st2c, cc[2])));
    _mm_storel_epi64(reinterpret_cast<__m128i*>(cell + p), c);
    if (compare)
      diff = _mm_or_si128(diff, _mm_xor_si128(c, _mm_loadl_epi64(reinterpret_cast<const __m128i*>(old + p))));
  }
  auto lane_max = [](__m128d u) { return std::max(_mm_cvtsd_f64(u), _mm_cvtsd_f64(_mm_unpackhi_pd(u, u))); };
  auto lane_min = [](__m128d u) { return std::min(_mm_cvtsd_f64(u), _mm_cvtsd_f64(_mm_unpackhi_pd(u, u))); };
  A.d2 = std::max(A.d2, lane_max(d2));
  A.step2 = std::max(A.step2, lane_max(st2));
  for (int d = 0; d < 3; ++d) A.lo[d] = std::min(A.lo[d], lane_min(xlo[d]));
  if (_mm_movemask_epi8(_mm_cmpeq_epi32(diff, _mm_setzero_si128())) != 0xffff) A.changed = 1;
  return p;
}
#endif

#if defined(GRANARIA_EIGHT_LANES)
// The forms above with eight particles at a time in AVX-512 lanes (chosen at run time,
// eight_lanes()): the same IEEE operations per lane in the same order, so the same bits. The
// integration is bound by its divisions (3D with damping: twelve a particle), and a 512-bit
// divide takes as long as a 128-bit one on this machine kind (docs/performance.md, session
// 22). Returns the first index left for the narrower forms.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wpsabi"  // __m512d in and out of an always-inlined helper
// GCC 12's AVX-512 intrinsics start some results from an undefined vector (GCC bug 105593).
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
// One axis of v (f = F, by = m, c = ct) or w (T, I, cr) for eight particles from q: the
// scalar form's update, stored and returned.
__attribute__((target("avx512f"), always_inline)) inline __m512d octet_axis_step(double* q, const double* f,
                                                                              __m512d by, __m512d c, __m512d dt,
                                                                              bool undamped) {
  const __m512d one = _mm512_set1_pd(1.0);
  const __m512d a = _mm512_mul_pd(_mm512_div_pd(_mm512_loadu_pd(f), by), dt);  // F / m * dt
  __m512d u = _mm512_loadu_pd(q);
  u = undamped ? _mm512_add_pd(u, a)
               : _mm512_div_pd(_mm512_add_pd(_mm512_mul_pd(u, _mm512_sub_pd(one, c)), a), _mm512_add_pd(one, c));
  _mm512_storeu_pd(q, u);
  return u;
}

template <int Dim>
__attribute__((target("avx512f"))) long integrate_octets(const MotionFields& M, const MotionParams& P,
                                                         const ScanGrid& G, long b, long e, IntegrateAcc& A) {
  constexpr int nf = Dim, nt0 = Dim == 2 ? 2 : 0;  // velocity axes; first spin axis
  const double* __restrict mass = M.mass;
  const double* __restrict inertia = M.inertia;
  const double* __restrict x0[3] = {G.x0, G.y0, G.z0};
  const uint32_t* __restrict row_of = G.row_of;
  const uint32_t* __restrict old = G.old;
  uint32_t* __restrict cell = G.cell;
  const bool track = G.track, compare = G.compare;
  const bool undamped = P.beta == 0.0, absolute = P.absolute;
  const __m512d dt = _mm512_set1_pd(P.dt), beta = _mm512_set1_pd(P.beta);
  const __m512d half = _mm512_set1_pd(0.5), one = _mm512_set1_pd(1.0);
  const __m512i abs_mask = _mm512_set1_epi64(0x7fffffffffffffffLL);
  const __m512d inf = _mm512_set1_pd(std::numeric_limits<double>::infinity());
  __m512d lo[3], hi[3], inv[3], last[3], xlo[3];
  for (int d = 0; d < Dim; ++d)
    lo[d] = _mm512_set1_pd(G.lo[d]), hi[d] = _mm512_set1_pd(G.hi[d]), inv[d] = _mm512_set1_pd(G.inv[d]),
    last[d] = _mm512_set1_pd(double(G.nc[d] - 1)), xlo[d] = _mm512_set1_pd(A.lo[d]);
  const __m512d st0 = _mm512_set1_pd(double(G.st[0])), st1 = _mm512_set1_pd(double(G.st[1])),
                st2c = _mm512_set1_pd(double(G.st[2]));
  __m512d d2 = _mm512_set1_pd(A.d2), st2 = _mm512_set1_pd(A.step2);
  __m256i diff = _mm256_setzero_si256();
  long p = b;
  for (; p + 7 < e; p += 8) {
    const __m512d m = _mm512_loadu_pd(mass + p), I = _mm512_loadu_pd(inertia + p);
    __m512d ct = one, cr = one;
    if (!undamped)
      ct = _mm512_mul_pd(_mm512_mul_pd(absolute ? _mm512_div_pd(beta, m) : beta, half), dt),
      cr = _mm512_mul_pd(_mm512_mul_pd(absolute ? _mm512_div_pd(beta, I) : beta, half), dt);
    __m512d vv[3], ww[3], xx[3], s2 = _mm512_setzero_pd();
    for (int d = 0; d < nf; ++d) {
      vv[d] = octet_axis_step(M.v[d] + p, M.f[d] + p, m, ct, dt, undamped);
      const __m512d sd = _mm512_mul_pd(vv[d], dt);
      xx[d] = _mm512_add_pd(_mm512_loadu_pd(M.x[d] + p), sd);
      _mm512_storeu_pd(M.x[d] + p, xx[d]);
      xlo[d] = _mm512_min_pd(xx[d], xlo[d]);
      s2 = d == 0 ? _mm512_mul_pd(sd, sd) : _mm512_add_pd(s2, _mm512_mul_pd(sd, sd));
    }
    st2 = _mm512_max_pd(s2, st2);
    for (int d = nt0; d < 3; ++d) ww[d] = octet_axis_step(M.w[d] + p, M.t[d] + p, I, cr, dt, undamped);
    // isfinite of v_x + v_y (+ v_z) (+ w_x + w_y) + w_z, summed in that order
    __m512d sum = vv[0];
    for (int d = 1; d < nf; ++d) sum = _mm512_add_pd(sum, vv[d]);
    for (int d = nt0; d < 3; ++d) sum = _mm512_add_pd(sum, ww[d]);
    const __m512d mag = _mm512_castsi512_pd(_mm512_and_si512(_mm512_castpd_si512(sum), abs_mask));
    const unsigned fin = _mm512_cmp_pd_mask(mag, inf, _CMP_LT_OQ);
    if (fin != 0xffu) A.bad = std::min(A.bad, p + __builtin_ctz(~fin & 0xffu));
    // max(s2, acc) keeps acc for a NaN s2, as std::max(acc, s2). The rows' x0 by eight loads:
    // vgatherdpd cost more (HARD's first 30,000 steps, 1 thread: 0.28 against 0.22 of M&D's time).
    if (track) {
      const uint32_t* r = row_of + p;
      __m512d s2 = _mm512_setzero_pd();
      for (int d = 0; d < Dim; ++d) {
        const double* a = x0[d];
        const __m512d at = _mm512_set_pd(a[r[7]], a[r[6]], a[r[5]], a[r[4]], a[r[3]], a[r[2]], a[r[1]], a[r[0]]);
        const __m512d dx = _mm512_sub_pd(xx[d], at);
        s2 = d == 0 ? _mm512_mul_pd(dx, dx) : _mm512_add_pd(s2, _mm512_mul_pd(dx, dx));
      }
      d2 = _mm512_max_pd(s2, d2);
    }
    unsigned in = 0xffu;  // NaN compares false
    for (int d = 0; d < Dim; ++d)
      in &= _mm512_cmp_pd_mask(xx[d], lo[d], _CMP_GE_OQ) & _mm512_cmp_pd_mask(xx[d], hi[d], _CMP_LE_OQ);
    if (in != 0xffu) {
      double d2s = 0;
      for (long q = p; q < p + 8; ++q)
        scan_cell<Dim>(G, q, M.x[0][q], M.x[1][q], Dim == 3 ? M.x[2][q] : 0.0, d2s, A.sbad, A.changed);
      continue;
    }
    __m512d cc[3];
    for (int d = 0; d < Dim; ++d)
      cc[d] = _mm512_cvtepi32_pd(
          _mm512_cvttpd_epi32(_mm512_min_pd(_mm512_mul_pd(_mm512_sub_pd(xx[d], lo[d]), inv[d]), last[d])));
    __m512d cn = _mm512_add_pd(_mm512_mul_pd(st0, cc[0]), _mm512_mul_pd(st1, cc[1]));
    if constexpr (Dim == 3) cn = _mm512_add_pd(cn, _mm512_mul_pd(st2c, cc[2]));
    const __m256i c = _mm512_cvttpd_epi32(cn);
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(cell + p), c);
    if (compare)
      diff = _mm256_or_si256(diff, _mm256_xor_si256(c, _mm256_loadu_si256(reinterpret_cast<const __m256i*>(old + p))));
  }
  A.d2 = std::max(A.d2, _mm512_reduce_max_pd(d2));
  A.step2 = std::max(A.step2, _mm512_reduce_max_pd(st2));
  for (int d = 0; d < Dim; ++d) A.lo[d] = std::min(A.lo[d], _mm512_reduce_min_pd(xlo[d]));
  if (!_mm256_testz_si256(diff, diff)) A.changed = 1;
  return p;
}
#pragma GCC diagnostic pop

#endif

// The widest form integrate_block runs on this machine: 8, 2 or 1 particles at a time
// (quasi-2D on the step after particles_mut: one at a time, which checks the inert fields).
inline int integration_lanes() {
#if defined(GRANARIA_EIGHT_LANES)
  if (eight_lanes()) return 8;
#endif
#if defined(__SSE2__)
  return 2;
#else
  return 1;
#endif
}

// The particles [b, e): the widest form that applies, then the two-lane form, then one at a time.
template <int Dim>
inline void integrate_block(const MotionFields& M, const MotionParams& P, const ScanGrid& G,
                            long b, long e, bool check_inert, IntegrateAcc& A) {
#if defined(GRANARIA_EIGHT_LANES)
  if ((Dim == 3 || !check_inert) && eight_lanes()) b = integrate_octets<Dim>(M, P, G, b, e, A);
#endif
#if defined(__SSE2__)
  // The pairs' forms leave at most the odd last particle.
  if constexpr (Dim == 2) {
    if (!check_inert) b = integrate_pairs_2d(M, P, G, b, e, A);
  } else {
    b = integrate_pairs_3d(M, P, G, b, e, A);
  }
  if (b + 1 == e) return integrate_one<Dim>(M, P, G, b, check_inert, A);
#endif
  for (long p = b; p < e; ++p) integrate_one<Dim>(M, P, G, p, check_inert, A);
}

}  // namespace granaria
