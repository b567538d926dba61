#pragma once
// Mindlin & Deresiewicz (1953, J Appl Mech 20:327) tangential force with micro-slip and loading
// history, in the incremental form of Thornton & Yin (1991, Powder Technol 65:153) and Thornton
// (1999), as specified in contact-physics.md §2.2 (rules derived and checked there against an
// exact MDR spring bed; the constant-N forms confirmed in MercuryDPM and ParaEllip3d). In the
// limit of small steps the rules are the rate equations
//   dT = 8 G* a theta ddelta + s (-1)^k mu dN (1 - theta),   k = 0 loading, 1 unloading, 2 reloading
//   theta^3 = 1 - w / C:  loading w = s T, C = mu N;  unloading w = s (T* - T), reloading
//   w = s (T - T**), C = 2 mu N;  dT* = s mu dN, dT** = -s mu dN (turning points move with the
//   slip limit).
// Masing: reloading past T* -> loading; unloading past -T* -> loading in the opposite
// direction. Guard (first touch / normal-dominated steps, §2.2 pitfall 1): if dN > 0 and
// |ddelta| < mu dN / (8 G* a) nothing slips and dT = 8 G* a ddelta. Sliding at |T| = mu N.
// No a/a_prev rescaling: the dN term already handles a falling N (§2.2 pitfall 2).
// Time integration (ours; Thornton's printed step, theta^3 = 1 - (w + mu dN)/C applied once,
// converges at first order, 0.5% in e_t at 0.2 dt_R): each step is a Strang splitting
// A(1/2) B A(1/2) of the two exact sub-flows, A = the tangential increment at fixed N (Cattaneo:
// theta^2 falls by (2/3) 8 G* a |ddelta| / C) and B = the normal increment at fixed delta
// ((1 - theta^2) N^(2/3) is constant on the loading branch, (1/2 - theta^2) N^(2/3) on the
// others: the rate equations integrated in closed form), with a ~ N^(1/3) (Hertz, and
// Thornton's peeled radius for N + 2 Nc). A reversal inside a step is located by linear
// interpolation of the last two increments and the turning point corrected by what T and the
// slip limit did between the reversal and the step's start. A first loaded step (from N = 0)
// takes the self-similar onset T = min(mu N, 8 G* a_onset |ddelta|), a_onset = (2/3) f a for a
// Hertz radius growing as sqrt(t) from the touch, f the in-contact fraction of the step
// (NormalResult::a_onset). Second order in dt except at the guard and Masing switches.
// Cost (ours, same rules to rounding): the start-of-step radius a0 is last step's (history),
// so (N0/N)^(2/3) = (a0/a)^2 needs no cube root; in quasi-2D theta at a step's start is last
// step's end theta (history; -1 after guard, onset and Masing steps, which recompute it).
// One difference beyond rounding: after a slide the carried theta is exactly 0, where the
// recomputation took the cube root of rounding noise (~5e-6), seen in a reversal's shift.
// 3D (§2.2 caveat, §2.3): the scalar rules act along a loading axis e, set by the first
// displacement and re-set to the force direction whenever the contact slides; T and e are
// rotated into the current tangent plane each step (magnitude preserved, Luding 2008 eq. 17).
// The part of ddelta normal to e adds 8 G* a theta ddelta_perp elastically. Exact for collinear
// loading (quasi-2D, in-plane oblique impacts), an approximation for non-collinear 3D paths.
// Quasi-2D runs use md_step_planar: the same rules on signed components along the tangent line.
#include <cmath>
#include <cstdint>

#include "physics/contact_geometry.hpp"
#include "physics/fast_math.hpp"
#include "physics/lanes.hpp"  // GRANARIA_EIGHT_LANES
#include "physics/material.hpp"

namespace granaria::physics {

// Per-contact state of the Mindlin-Deresiewicz rules (shared with Thornton's adhesive model).
struct MdState {
  Vec3 T = Vec3::Zero();  // tangential force on i (N)
  Vec3 e = Vec3::Zero();  // loading axis (unit; zero until the first tangential displacement)
  double Tstar = 0;       // T*: last turning point on the loading branch, along e (N)
  double Tstar2 = 0;      // T**: last turning point on the unloading branch, along e (N)
  int32_t branch = 0;     // k: 0 loading, 1 unloading, 2 reloading
  int32_t sign = 1;       // s: current loading direction along e (+1 / -1)
  double dd_prev = 0;     // last step's tangential displacement increment along e (m)
  double a_prev = 0;      // contact radius of the last step (m); 0: not known
  double theta = -1;      // theta at the last step's end (quasi-2D); -1: not known
  template <class V> void visit(V&& v) {
    v("tangential_force_x", T[0], "N");
    v("tangential_force_y", T[1], "N");
    v("tangential_force_z", T[2], "N");
    v("md_axis_x", e[0], "1");
    v("md_axis_y", e[1], "1");
    v("md_axis_z", e[2], "1");
    v("md_turning_force_1", Tstar, "N");
    v("md_turning_force_2", Tstar2, "N");
    v("md_branch", branch, "1");
    v("md_sign", sign, "1");
    v("md_increment_prev", dd_prev, "m");
    v("md_radius_prev", a_prev, "m");
    v("md_theta_end", theta, "1");
  }
};

// Rotates v into the plane normal to n, keeping |v| (Luding 2008, eq. 17).
inline Vec3 rotate_into_plane(const Vec3& v, const Vec3& n) {
  const double m0 = v.norm();
  if (!(m0 > 0.0)) return Vec3::Zero();
  Vec3 w = v - v.dot(n) * n;
  const double m1 = w.norm();
  return m1 > 0.0 ? Vec3(w * (m0 / m1)) : Vec3::Zero();
}

// Quasi-2D form of rotate_into_plane: the tangent plane meets the xy-plane in the line of
// t = (-n_y, n_x, 0), and v (in the xy-plane) maps to sign(v.t) |v| -- its signed component.
[[gnu::always_inline]] inline double rotate_into_line(const Vec3& v, const Vec3& t) {
  const double vt = v[0] * t[0] + v[1] * t[1];
  if (vt == 0.0) return 0.0;
  const double m0 = std::sqrt(v[0] * v[0] + v[1] * v[1]);
  return vt > 0.0 ? m0 : -m0;
}

// A stored tangential vector carried into this step's tangent plane, |v| kept: the line form
// in quasi-2D, the plane form otherwise. Inlined by force, with rotate_into_line: in the pair
// loop over spans GCC 12 made it a call per bonded Thornton contact (230 of 6,900 perf
// samples of the adhe bench at 1 thread).
[[gnu::always_inline]] inline Vec3 into_tangent(const Vec3& v, const Vec3& n, bool planar) {
  if (!planar) return rotate_into_plane(v, n);
  const Vec3 t(-n[1], n[0], 0.0);
  return rotate_into_line(v, t) * t;
}

// Energy of a tangential spring holding force T at stiffness k_t = 8 G* a: |T|^2 / (2 k_t) (J).
inline double tangential_spring_energy(const Vec3& T, double Gstar, double a) {
  return a > 0.0 ? T.squaredNorm() / (16.0 * Gstar * a) : 0.0;
}

// One step of the no-slip spring dT = 8 G* a ddelta whose force is scaled by a/a_prev while a
// shrinks (Thornton, Cummins & Cleary 2013, Powder Technol 233:30, eq. 18b), as a Strang
// splitting: half the scaling, the increment at the step's mean radius, the other half (second
// order in dt; scaling then incrementing at a is first order). a_prev = 0: first step, whose
// mean radius is a_onset (NormalResult).
inline Vec3 noslip_spring_step(const Vec3& T, double Gstar, double a, double a_prev,
                               double a_onset, const Vec3& ddelta) {
  const double r = (a_prev > 0.0 && a < a_prev) ? std::sqrt(a / a_prev) : 1.0;
  const double am = a_prev > 0.0 ? 0.5 * (a + a_prev) : a_onset;
  return r * (r * T + (8.0 * Gstar * am) * ddelta);
}

// The scalar M&D rules along the loading axis e for one step: L = mu N and kt1 = 8 G* a at the
// step's end, kt_prev = 8 G* a of the last step (0: not known), mdN = mu dN, Te = T.e at the
// step's start, dde = ddelta.e, kt_onset = 8 G* a_onset (a first step's stiffness); carry:
// theta may be carried from step to step in h.theta (quasi-2D, where T.e is the same number at
// the end of one step and the start of the next). Updates branch, turning points, Masing
// transitions and h.theta; returns theta at the step's end (1 on guard steps) and in kt the
// step's mean stiffness 8 G* a, which the caller applies to the part of ddelta normal to e.
[[gnu::always_inline]] inline double md_axis_step(double L, double kt1, double kt_prev, double mdN, double dN,
                           double dd_norm, double dde, double kt_onset, bool carry, double& Te,
                           double& kt, MdState& h) {
  const double s = h.sign;
  const double L0 = L - mdN;  // slip limit at the step's start
  // rho = (N0 / N)^(2/3) and kt0 = 8 G* a0 with a ~ N^(1/3): from last step's radius when
  // known and consistent with the slip limits ((a0 / a)^3 = L0 / L to rounding; not so after a
  // packing made with other materials), no cube root; else from the slip limits.
  double rho = 0.0, kt0 = 0.0;
  if (L0 > 0.0) {
    const double r = kt_prev / kt1;
    if (kt_prev > 0.0 && std::abs(r * r * r * L - L0) <= 1e-9 * L0) {
      rho = r * r, kt0 = kt_prev;
    } else {
      rho = cbrt_nonneg((L0 / L) * (L0 / L));
      kt0 = kt1 * std::sqrt(rho);
    }
  }
  kt = 0.5 * (kt0 + kt1);
  // theta at the step's start on the stored branch: 1 - w / C = theta^3 of last step's end
  // (C at last step's end is this step's C0), so a carried theta spares the cube root.
  const double th_known = carry ? h.theta : -1.0;
  h.theta = -1.0;
  const bool guard = dN > 0.0 && kt * dd_norm < mdN;  // the normal increment dominates
  auto w_of = [&](int k) { return k == 0 ? s * Te : (k == 1 ? s * (h.Tstar - Te) : s * (Te - h.Tstar2)); };
  auto C_of = [&](int k, double Lk) { return k == 0 ? Lk : 2.0 * Lk; };
  // Branch from the direction of the increment relative to s, also on guard steps. The
  // reversal time, phi steps after the previous step's midpoint (linear interpolation of the
  // increments), is (phi - 1/2) dt after the step's start; until then T moved at
  // s mu dN (1 - theta) / dt (0 on guard steps, theta = 1) and T* at s mu dN / dt, so the
  // turning point is moved back by s theta mu dN (phi - 1/2) (T** forward by as much).
  const double sd = s * dde;
  const int next = (h.branch != 1 && sd < 0.0) ? 1 : ((h.branch == 1 && sd > 0.0) ? 2 : h.branch);
  const bool branch_kept = next == h.branch;
  if (!branch_kept) {
    double shift = 0.0;
    if (h.dd_prev * dde < 0.0) {
      const double phi = h.dd_prev / (h.dd_prev - dde);
      double thr = 1.0;
      if (!guard && L0 > 0.0) {
        if (th_known >= 0.0) {
          thr = th_known;
        } else {
          const double t3 = 1.0 - w_of(h.branch) / C_of(h.branch, L0);
          thr = cbrt_nonneg(t3 < 0.0 ? 0.0 : (t3 > 1.0 ? 1.0 : t3));
        }
      }
      shift = thr * mdN * (phi - 0.5);
    }
    if (next == 1) h.Tstar = Te - s * shift;  // two stored points only: nested loops lose memory
    else h.Tstar2 = Te + s * shift;
    h.branch = next;
  }
  // The turning points move with the slip limit over the whole step.
  h.Tstar += s * mdN;
  h.Tstar2 -= s * mdN;
  double th = 1.0;
  if (!(L0 > 0.0)) {
    // First loaded step: the self-similar onset (T grows as the stick zone, kt_onset |ddelta|).
    const double T1 = kt_onset * std::abs(dde);
    Te = (dde < 0.0 ? -1.0 : 1.0) * (T1 < L ? T1 : L);
  } else if (guard) {
    Te += kt * dde;  // nothing slips
  } else {
    // w and theta at the step's start (turning points as they were).
    const double C0 = C_of(h.branch, L0), C1 = C_of(h.branch, L);
    double th0;
    if (branch_kept && th_known >= 0.0) {
      th0 = th_known;
    } else {
      const double Ts0 = h.Tstar - s * mdN, Ts20 = h.Tstar2 + s * mdN;
      const double w0 = h.branch == 0 ? s * Te : (h.branch == 1 ? s * (Ts0 - Te) : s * (Te - Ts20));
      double t3 = 1.0 - w0 / C0;
      t3 = t3 < 0.0 ? 0.0 : (t3 > 1.0 ? 1.0 : t3);
      th0 = cbrt_nonneg(t3);
    }
    const double q = std::abs(dde) / 3.0;  // (2/3) x half the increment
    double t2 = th0 * th0 - q * kt0 / C0;   // A(1/2) at N0
    t2 = t2 > 0.0 ? t2 : 0.0;
    const double off = h.branch == 0 ? 1.0 : 0.5;
    t2 = off + (t2 - off) * rho;             // B: N0 -> N
    t2 = t2 < 0.0 ? 0.0 : (t2 > 1.0 ? 1.0 : t2);
    t2 -= q * kt1 / C1;                      // A(1/2) at N
    t2 = t2 > 0.0 ? t2 : 0.0;
    th = std::sqrt(t2);
    const double w1 = C1 * (1.0 - t2 * th);  // theta^3 = 1 - w / C at the step's end
    Te = h.branch == 0 ? s * w1 : (h.branch == 1 ? h.Tstar - s * w1 : h.Tstar2 + s * w1);
    if (carry) h.theta = th;
  }
  // Masing transitions (theta then refers to another branch: not carried).
  if (h.branch == 2 && s * Te >= s * h.Tstar) {
    h.branch = 0, h.theta = -1.0;
  } else if (h.branch == 1 && s * Te <= -s * h.Tstar) {
    h.branch = 0, h.sign = -h.sign, h.theta = -1.0;
  }
  return th;
}

// One step of the M&D rules. N, dN: the normal load entering the rules (N + 2 Nc after peeling
// in Thornton's adhesive model), a: the contact radius that goes with it. Returns T on i.
inline Vec3 md_step(double Gstar, double mu, double N, double dN, double a, const Vec3& n,
                    const Vec3& ddelta, double a_onset, MdState& h) {
  const double L = mu * N;  // slip limit
  if (!(L > 0.0) || !(a > 0.0)) {
    h = MdState{};
    return Vec3::Zero();
  }
  const double kt_prev = 8.0 * Gstar * h.a_prev;
  h.a_prev = a;
  h.T = rotate_into_plane(h.T, n);
  h.e = rotate_into_plane(h.e, n);
  const double dd_norm = ddelta.norm();
  if (h.e.squaredNorm() == 0.0) {
    if (!(dd_norm > 0.0) && h.T.squaredNorm() == 0.0) return h.T;  // nothing to do yet
    h.e = dd_norm > 0.0 ? Vec3(ddelta / dd_norm) : Vec3(h.T.normalized());
    h.sign = 1, h.branch = 0, h.Tstar = h.Tstar2 = 0.0;
  }
  double Te = h.T.dot(h.e);
  Vec3 Tp = h.T - Te * h.e;
  const double dde = ddelta.dot(h.e);
  const Vec3 ddp = ddelta - dde * h.e;
  double kt;
  const double th =
      md_axis_step(L, 8.0 * Gstar * a, kt_prev, mu * dN, dN, dd_norm, dde, 8.0 * Gstar * a_onset,
                   false, Te, kt, h);
  Tp += kt * th * ddp;
  Vec3 T = Te * h.e + Tp;
  const double Tm = T.norm();
  if (Tm >= L) {
    // Gross sliding: |T| = mu N, memory erased, loading axis = force direction.
    T *= L / Tm;
    h.e = T / L;
    h.sign = 1, h.branch = 0, h.Tstar = h.Tstar2 = 0.0;
  }
  h.T = T;
  h.dd_prev = ddelta.dot(h.e);
  return T;
}

// Quasi-2D md_step (n, ddelta, T, e in the xy-plane): the same rules with every vector reduced
// to its signed component along t = (-n_y, n_x, 0); nothing lies normal to e.
inline Vec3 md_step_planar(double Gstar, double mu, double N, double dN, double a, const Vec3& n,
                           const Vec3& ddelta, double a_onset, MdState& h) {
  const double L = mu * N;
  if (!(L > 0.0) || !(a > 0.0)) {
    h = MdState{};
    return Vec3::Zero();
  }
  const double kt_prev = 8.0 * Gstar * h.a_prev;
  h.a_prev = a;
  const Vec3 t(-n[1], n[0], 0.0);
  const double Tt = rotate_into_line(h.T, t);
  const double et = h.e[0] * t[0] + h.e[1] * t[1];
  double es = et > 0.0 ? 1.0 : (et < 0.0 ? -1.0 : 0.0);  // 0 before the first displacement
  const double dd = ddelta[0] * t[0] + ddelta[1] * t[1];
  if (es == 0.0) {
    if (dd == 0.0 && Tt == 0.0) {
      h.T = Vec3::Zero();
      return h.T;
    }
    es = (dd != 0.0 ? dd : Tt) > 0.0 ? 1.0 : -1.0;
    h.sign = 1, h.branch = 0, h.Tstar = h.Tstar2 = 0.0, h.theta = -1.0;
  }
  double Te = Tt * es;
  const double dde = dd * es;
  double kt;
  md_axis_step(L, 8.0 * Gstar * a, kt_prev, mu * dN, dN, std::abs(dd), dde, 8.0 * Gstar * a_onset,
               true, Te, kt, h);
  if (std::abs(Te) >= L) {  // gross sliding, as in md_step; w = C: theta = 0
    if (Te < 0.0) es = -es;
    Te = L;
    h.sign = 1, h.branch = 0, h.Tstar = h.Tstar2 = 0.0, h.theta = 0.0;
  }
  h.e = es * t;
  h.T = (Te * es) * t;
  h.dd_prev = dd * es;
  return h.T;
}

#if defined(GRANARIA_EIGHT_LANES)
// md_step_planar for eight contacts at once (AVX-512F, where the CPU has it), on the path most
// steps of a lasting contact take: loaded (L > 0, a > 0), its axis set, L0 > 0, last step's
// radius consistent with the slip limits (no cube root), the branch kept, and either a guard
// step (nothing slips) or theta carried. The same IEEE operations per lane in md_step_planar's order (no FMA), so the
// same bits; a lane off that path is left to md_step_planar (the returned mask says which
// lanes were done). In: the contacts' arguments and histories, by lane; out: the histories'
// new fields and T, for the lanes done.
struct MdOctet {
  double G[8], mu[8], N[8], dN[8], a[8], n0[8], n1[8], d0[8], d1[8];  // d: ddelta
  double T0[8], T1[8], e0[8], e1[8], Ts[8], Ts2[8], br[8], sg[8], th[8], ap[8];
  double oT0[8], oT1[8], oT2[8], oe0[8], oe1[8], oe2[8], oTs[8], oTs2[8], obr[8], osg[8], oth[8], odd[8];
};
// Lane l's inputs: md_step_planar's arguments (d0, d1: ddelta's components) and history h.
inline void md_octet_set(MdOctet& o, int l, double Gstar, double mu, double N, double dN, double a, const Vec3& n,
                         double d0, double d1, const MdState& h) {
  o.G[l] = Gstar, o.mu[l] = mu, o.N[l] = N, o.dN[l] = dN, o.a[l] = a, o.n0[l] = n[0], o.n1[l] = n[1];
  o.d0[l] = d0, o.d1[l] = d1, o.T0[l] = h.T[0], o.T1[l] = h.T[1], o.e0[l] = h.e[0], o.e1[l] = h.e[1];
  o.Ts[l] = h.Tstar, o.Ts2[l] = h.Tstar2, o.br[l] = h.branch, o.sg[l] = h.sign, o.th[l] = h.theta;
  o.ap[l] = h.a_prev;
}
// An unused lane: finite inputs, and md_planar_octet is not asked for it.
inline void md_octet_empty(MdOctet& o, int l) { md_octet_set(o, l, 0, 0, 0, 0, 0, Vec3::Zero(), 0, 0, MdState{}); }
// A done lane's results into its history h (md_step_planar's writes); returns T.
inline Vec3 md_octet_take(const MdOctet& o, int l, MdState& h) {
  h.a_prev = o.a[l];
  h.T = Vec3(o.oT0[l], o.oT1[l], o.oT2[l]), h.e = Vec3(o.oe0[l], o.oe1[l], o.oe2[l]);
  h.Tstar = o.oTs[l], h.Tstar2 = o.oTs2[l], h.branch = int32_t(o.obr[l]), h.sign = int32_t(o.osg[l]);
  h.theta = o.oth[l], h.dd_prev = o.odd[l];
  return h.T;
}
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wuninitialized"  // GCC bug 105593, as in engine/integrate.hpp
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wpsabi"  // __m512d in and out of the always-inlined helpers
template <int Predicate>
__attribute__((target("avx512f"), always_inline)) inline __mmask8 lane_cmp(__m512d u, __m512d v) {
  return _mm512_cmp_pd_mask(u, v, Predicate);
}
// lanes: the lanes to try.
__attribute__((target("avx512f"))) inline unsigned md_planar_octet(MdOctet& o, unsigned lanes) {
  auto ld = [](const double* p) __attribute__((target("avx512f"), always_inline)) { return _mm512_loadu_pd(p); };
  auto st = [](double* p, __m512d v) __attribute__((target("avx512f"), always_inline)) { _mm512_storeu_pd(p, v); };
  const __m512d zero = _mm512_setzero_pd(), one = _mm512_set1_pd(1.0), two = _mm512_set1_pd(2.0);
  const __m512d half = _mm512_set1_pd(0.5), eight = _mm512_set1_pd(8.0), three = _mm512_set1_pd(3.0);
  const __m512d mone = _mm512_set1_pd(-1.0);
  const __m512i sgnbit = _mm512_set1_epi64(int64_t(1) << 63);
  auto neg = [&](__m512d v) __attribute__((target("avx512f"), always_inline)) {  // -v: the sign bit flipped
    return _mm512_castsi512_pd(_mm512_xor_si512(_mm512_castpd_si512(v), sgnbit));
  };
  auto magnitude = [](__m512d v) __attribute__((target("avx512f"), always_inline)) { return _mm512_abs_pd(v); };
  const __m512d G = ld(o.G), mu = ld(o.mu), N = ld(o.N), dN = ld(o.dN), a = ld(o.a);
  const __m512d L = _mm512_mul_pd(mu, N);
  const __m512d G8 = _mm512_mul_pd(eight, G);
  const __m512d kt_prev = _mm512_mul_pd(G8, ld(o.ap)), kt1 = _mm512_mul_pd(G8, a);
  const __m512d t0 = neg(ld(o.n1)), t1 = ld(o.n0);  // t = (-n_y, n_x, 0)
  const __m512d T0 = ld(o.T0), T1 = ld(o.T1);
  // rotate_into_line(T, t)
  const __m512d vt = _mm512_add_pd(_mm512_mul_pd(T0, t0), _mm512_mul_pd(T1, t1));
  const __m512d m0 = _mm512_sqrt_pd(_mm512_add_pd(_mm512_mul_pd(T0, T0), _mm512_mul_pd(T1, T1)));
  __m512d Tt = _mm512_mask_blend_pd(lane_cmp<_CMP_GT_OQ>(vt, zero), neg(m0), m0);
  Tt = _mm512_mask_blend_pd(lane_cmp<_CMP_EQ_OQ>(vt, zero), Tt, zero);
  const __m512d et = _mm512_add_pd(_mm512_mul_pd(ld(o.e0), t0), _mm512_mul_pd(ld(o.e1), t1));
  const __mmask8 et_pos = lane_cmp<_CMP_GT_OQ>(et, zero), et_neg = lane_cmp<_CMP_LT_OQ>(et, zero);
  __m512d es = _mm512_mask_blend_pd(et_pos, mone, one);  // 0 lanes (et = 0 or NaN) are not done
  const __m512d dd = _mm512_add_pd(_mm512_mul_pd(ld(o.d0), t0), _mm512_mul_pd(ld(o.d1), t1));
  const __m512d Te0 = _mm512_mul_pd(Tt, es);
  const __m512d dde = _mm512_mul_pd(dd, es);
  const __m512d mdN = _mm512_mul_pd(mu, dN);
  // md_axis_step
  const __m512d s = ld(o.sg), br = ld(o.br);
  const __m512d L0 = _mm512_sub_pd(L, mdN);
  const __m512d r = _mm512_div_pd(kt_prev, kt1);
  const __m512d rr = _mm512_mul_pd(r, r);
  const __mmask8 consistent =
      lane_cmp<_CMP_LE_OQ>(magnitude(_mm512_sub_pd(_mm512_mul_pd(_mm512_mul_pd(rr, r), L), L0)),
                           _mm512_mul_pd(_mm512_set1_pd(1e-9), L0));
  const __m512d kt0 = kt_prev, rho = rr;
  const __m512d kt = _mm512_mul_pd(half, _mm512_add_pd(kt0, kt1));
  const __mmask8 guard = lane_cmp<_CMP_GT_OQ>(dN, zero) & lane_cmp<_CMP_LT_OQ>(_mm512_mul_pd(kt, magnitude(dd)), mdN);
  const __m512d sd = _mm512_mul_pd(s, dde);
  const __mmask8 b0 = lane_cmp<_CMP_EQ_OQ>(br, zero), b1 = lane_cmp<_CMP_EQ_OQ>(br, one);
  const __mmask8 b2 = lane_cmp<_CMP_EQ_OQ>(br, two);
  const __mmask8 turns = (__mmask8(~b1) & lane_cmp<_CMP_LT_OQ>(sd, zero)) | (b1 & lane_cmp<_CMP_GT_OQ>(sd, zero));
  const __m512d th0 = ld(o.th);
  const __mmask8 done = __mmask8(lanes) & lane_cmp<_CMP_GT_OQ>(L, zero) & lane_cmp<_CMP_GT_OQ>(a, zero) &
                        (et_pos | et_neg) & lane_cmp<_CMP_GT_OQ>(L0, zero) & lane_cmp<_CMP_GT_OQ>(kt_prev, zero) &
                        consistent & __mmask8(~turns) & (guard | lane_cmp<_CMP_GE_OQ>(th0, zero));
  if (done == 0) return 0;
  const __m512d smdN = _mm512_mul_pd(s, mdN);
  const __m512d Ts = _mm512_add_pd(ld(o.Ts), smdN), Ts2 = _mm512_sub_pd(ld(o.Ts2), smdN);
  const __m512d C0 = _mm512_mask_blend_pd(b0, _mm512_mul_pd(two, L0), L0);
  const __m512d C1 = _mm512_mask_blend_pd(b0, _mm512_mul_pd(two, L), L);
  const __m512d q = _mm512_div_pd(magnitude(dde), three);
  auto pos = [&](__m512d v) __attribute__((target("avx512f"), always_inline)) {  // v > 0 ? v : 0
    return _mm512_mask_blend_pd(lane_cmp<_CMP_GT_OQ>(v, zero), zero, v);
  };
  __m512d t2 = pos(_mm512_sub_pd(_mm512_mul_pd(th0, th0), _mm512_div_pd(_mm512_mul_pd(q, kt0), C0)));
  const __m512d off = _mm512_mask_blend_pd(b0, half, one);
  t2 = _mm512_add_pd(off, _mm512_mul_pd(_mm512_sub_pd(t2, off), rho));
  t2 = _mm512_mask_blend_pd(lane_cmp<_CMP_GT_OQ>(t2, one), t2, one);  // t2 < 0 ? 0 : (t2 > 1 ? 1 : t2)
  t2 = _mm512_mask_blend_pd(lane_cmp<_CMP_LT_OQ>(t2, zero), t2, zero);
  t2 = pos(_mm512_sub_pd(t2, _mm512_div_pd(_mm512_mul_pd(q, kt1), C1)));
  const __m512d th = _mm512_sqrt_pd(t2);
  const __m512d sw1 = _mm512_mul_pd(s, _mm512_mul_pd(C1, _mm512_sub_pd(one, _mm512_mul_pd(t2, th))));
  __m512d Te = _mm512_mask_blend_pd(b1, _mm512_add_pd(Ts2, sw1), _mm512_sub_pd(Ts, sw1));
  Te = _mm512_mask_blend_pd(b0, Te, sw1);
  Te = _mm512_mask_blend_pd(guard, Te, _mm512_add_pd(Te0, _mm512_mul_pd(kt, dde)));  // guard: nothing slips
  // Masing transitions (br kept, so b0 to b2 still hold).
  __m512d sign = s, branch = br, theta = _mm512_mask_blend_pd(guard, th, mone);  // a guard step carries none
  const __mmask8 m2 = b2 & lane_cmp<_CMP_GE_OQ>(_mm512_mul_pd(s, Te), _mm512_mul_pd(s, Ts));
  const __mmask8 m1 = __mmask8(~m2) & b1 & lane_cmp<_CMP_LE_OQ>(_mm512_mul_pd(s, Te), _mm512_mul_pd(neg(s), Ts));
  branch = _mm512_mask_blend_pd(m1 | m2, branch, zero);
  theta = _mm512_mask_blend_pd(m1 | m2, theta, mone);
  sign = _mm512_mask_blend_pd(m1, sign, neg(s));
  // Gross sliding.
  const __mmask8 slide = lane_cmp<_CMP_GE_OQ>(magnitude(Te), L);
  es = _mm512_mask_blend_pd(slide & lane_cmp<_CMP_LT_OQ>(Te, zero), es, neg(es));
  Te = _mm512_mask_blend_pd(slide, Te, L);
  sign = _mm512_mask_blend_pd(slide, sign, one);
  branch = _mm512_mask_blend_pd(slide, branch, zero);
  theta = _mm512_mask_blend_pd(slide, theta, zero);
  st(o.oTs, _mm512_mask_blend_pd(slide, Ts, zero)), st(o.oTs2, _mm512_mask_blend_pd(slide, Ts2, zero));
  st(o.oe0, _mm512_mul_pd(es, t0)), st(o.oe1, _mm512_mul_pd(es, t1)), st(o.oe2, _mm512_mul_pd(es, zero));
  const __m512d f = _mm512_mul_pd(Te, es);
  st(o.oT0, _mm512_mul_pd(f, t0)), st(o.oT1, _mm512_mul_pd(f, t1)), st(o.oT2, _mm512_mul_pd(f, zero));
  st(o.obr, branch), st(o.osg, sign), st(o.oth, theta), st(o.odd, _mm512_mul_pd(dd, es));
  return done;
}
#pragma GCC diagnostic pop
#endif

// md_step for the engine's dimension (planar: quasi-2D).
inline Vec3 md_step_for(bool planar, double Gstar, double mu, double N, double dN, double a,
                        const Vec3& n, const Vec3& ddelta, double a_onset, MdState& h) {
  return planar ? md_step_planar(Gstar, mu, N, dN, a, n, ddelta, a_onset, h)
                : md_step(Gstar, mu, N, dN, a, n, ddelta, a_onset, h);
}

struct MindlinDeresiewicz {
  static constexpr const char* keyword = "mindlin_deresiewicz";
  struct Params {
    double Gstar = 0, mu = 0;
    static Params from(const MaterialPair& p) { return {p.Gstar, p.mu}; }
  };
  struct History {
    MdState md;
    template <class V> void visit(V&& v) { md.visit(v); }
  };
  // Returns the tangential force on i (friction drags i along with j: ddelta = vt dt).
  static Vec3 compute(const Params& p, const ContactGeom& g, const NormalResult& nr,
                      History& h) {
    return md_step_for(g.planar, p.Gstar, p.mu, nr.N, nr.dN, nr.a, g.n, g.vt * g.dt, nr.a_onset,
                       h.md);
  }
  // |T|^2 / (2 k_t) with the initial stiffness k_t = 8 G* a: a lower bound of the M&D spring's
  // energy (micro-slip softens it), good enough for the energy guard (J).
  static double energy(const Params& p, const NormalResult& nr, const History& h) {
    return tangential_spring_energy(h.md.T, p.Gstar, nr.a);
  }
};

}  // namespace granaria::physics
