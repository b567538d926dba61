#pragma once
// Mindlin & Deresiewicz (1953, J Appl Mech 20:327) tangential force with micro-slip and loading
// history, in the incremental form of Thornton & Yin (1991, Powder Technol 65:153) and Thornton
// (1999), as specified in contact-physics.md §2.2 (rules derived and checked there against an
// exact MDR spring bed; the constant-N forms confirmed in MercuryDPM and ParaEllip3d):
//   dT = 8 G* a theta ddelta + s (-1)^k mu dN (1 - theta),   k = 0 loading, 1 unloading, 2 reloading
//   loading:   theta^3 = 1 - (s T + mu dN) / (mu N)
//   unloading: theta^3 = 1 - (s (T* - T) + 2 mu dN) / (2 mu N)
//   reloading: theta^3 = 1 - (s (T - T**) + 2 mu dN) / (2 mu N)
// with N the normal force at the end of the step, dN = N - N_prev, T the force at the start of
// the step, T* and T** the turning points before this step's update T* += s mu dN,
// T** -= s mu dN. Masing: reloading past T* -> loading; unloading past -T* -> loading in the
// opposite direction. Guard (first touch / normal-dominated steps, §2.2 pitfall 1): if dN > 0 and
// |ddelta| < mu dN / (8 G* a) nothing slips and dT = 8 G* a ddelta. Sliding at |T| = mu N.
// No a/a_prev rescaling: the dN term already handles a falling N (§2.2 pitfall 2).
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
inline double rotate_into_line(const Vec3& v, const Vec3& t) {
  const double vt = v[0] * t[0] + v[1] * t[1];
  if (vt == 0.0) return 0.0;
  const double m0 = std::sqrt(v[0] * v[0] + v[1] * v[1]);
  return vt > 0.0 ? m0 : -m0;
}

// A stored tangential vector carried into this step's tangent plane, |v| kept: the line form
// in quasi-2D, the plane form otherwise.
inline Vec3 into_tangent(const Vec3& v, const Vec3& n, bool planar) {
  if (!planar) return rotate_into_plane(v, n);
  const Vec3 t(-n[1], n[0], 0.0);
  return rotate_into_line(v, t) * t;
}

// Energy of a tangential spring holding force T at stiffness k_t = 8 G* a: |T|^2 / (2 k_t) (J).
inline double tangential_spring_energy(const Vec3& T, double Gstar, double a) {
  return a > 0.0 ? T.squaredNorm() / (16.0 * Gstar * a) : 0.0;
}

// The scalar M&D rules along the loading axis e for one step: Te = T.e at the start of the
// step, dde = ddelta.e; updates branch, turning points and Masing transitions in h and
// returns theta (1 on guard steps), which also scales the elastic part normal to e.
inline double md_axis_step(double L, double kt0, double mdN, double dN, double dd_norm,
                           double dde, double& Te, MdState& h) {
  const double s = h.sign;
  // Branch from the direction of the increment relative to s. Done also on guard steps, so a
  // reversal during a normal-dominated step stores its true turning point (else T* would be
  // taken later, at a dt-dependent point past the reversal).
  const double sd = s * dde;
  if (h.branch == 0 && sd < 0.0) {
    h.branch = 1, h.Tstar = Te;
  } else if (h.branch == 1 && sd > 0.0) {
    h.branch = 2, h.Tstar2 = Te;
  } else if (h.branch == 2 && sd < 0.0) {
    h.branch = 1, h.Tstar = Te;  // two stored points only: nested loops lose memory
  }
  // Slip limit of the branch and the distance travelled along it (loading from 0, unloading
  // from T*, reloading from T**): theta^3 = 1 - w / C at fixed N.
  const double C = h.branch == 0 ? L : 2.0 * L;
  auto w = [&] { return h.branch == 0 ? s * Te : (h.branch == 1 ? s * (h.Tstar - Te) : s * (Te - h.Tstar2)); };
  const bool guard = dN > 0.0 && kt0 * dd_norm < mdN;  // the normal increment dominates
  double th = 1.0;
  if (!guard) {
    double th3 = 1.0 - (w() + (h.branch == 0 ? mdN : 2.0 * mdN)) / C;
    th3 = th3 < 0.0 ? 0.0 : (th3 > 1.0 ? 1.0 : th3);
    th = cbrt_nonneg(th3);
  }
  // Turning points move with the slip limit (§2.2, stage-1 argument).
  h.Tstar += s * mdN;
  h.Tstar2 -= s * mdN;
  if (guard) {
    Te += kt0 * dde;  // nothing slips
  } else {
    // Stage 1 (normal increment at fixed stick radius): s (-1)^k mu dN (1 - theta).
    Te += (h.branch == 1 ? -s : s) * mdN * (1.0 - th);
    // Stage 2 (Cattaneo increment at the new N): dT/ddelta = 8 G* a (1 - w/C)^(1/3) along the
    // branch, integrated exactly over the step from the state stage 1 left, u^3 = 1 - w/C:
    // u^(2/3) falls by (2/3) 8 G* a |ddelta| / C. For small steps this is 8 G* a theta ddelta
    // (the rule above). Starting from stage 1's state, not from theta, keeps gross sliding
    // exact: a sliding contact whose increment overshoots the limit stays at mu N instead of
    // being left mu dN theta below it, where the cube root made the outcome hang on rounding
    // (convergence in dt was erratic, +-0.4% in e_t).
    double u3 = 1.0 - w() / C;
    u3 = u3 < 0.0 ? 0.0 : (u3 > 1.0 ? 1.0 : u3);
    const double u = cbrt_nonneg(u3);
    const double x = u * u - (2.0 / 3.0) * kt0 * std::abs(dde) / C;
    const double u1 = x > 0.0 ? x * std::sqrt(x) : 0.0;
    Te += (dde > 0.0 ? 1.0 : (dde < 0.0 ? -1.0 : 0.0)) * C * (u3 - u1);
  }
  // Masing transitions.
  if (h.branch == 2 && s * Te >= s * h.Tstar) {
    h.branch = 0;
  } else if (h.branch == 1 && s * Te <= -s * h.Tstar) {
    h.branch = 0, h.sign = -h.sign;
  }
  return th;
}

// One step of the M&D rules. N, dN: the normal load entering the rules (N + 2 Nc after peeling
// in Thornton's adhesive model), a: the contact radius that goes with it. Returns T on i.
inline Vec3 md_step(double Gstar, double mu, double N, double dN, double a, const Vec3& n,
                    const Vec3& ddelta, MdState& h) {
  const double L = mu * N;  // slip limit
  if (!(L > 0.0) || !(a > 0.0)) {
    h = MdState{};
    return Vec3::Zero();
  }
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
  const double kt0 = 8.0 * Gstar * a;
  const double th = md_axis_step(L, kt0, mu * dN, dN, dd_norm, dde, Te, h);
  Tp += kt0 * th * ddp;
  Vec3 T = Te * h.e + Tp;
  const double Tm = T.norm();
  if (Tm >= L) {
    // Gross sliding: |T| = mu N, memory erased, loading axis = force direction.
    T *= L / Tm;
    h.e = T / L;
    h.sign = 1, h.branch = 0, h.Tstar = h.Tstar2 = 0.0;
  }
  h.T = T;
  return T;
}

// Quasi-2D md_step (n, ddelta, T, e in the xy-plane): the same rules with every vector reduced
// to its signed component along t = (-n_y, n_x, 0); nothing lies normal to e.
inline Vec3 md_step_planar(double Gstar, double mu, double N, double dN, double a, const Vec3& n,
                           const Vec3& ddelta, MdState& h) {
  const double L = mu * N;
  if (!(L > 0.0) || !(a > 0.0)) {
    h = MdState{};
    return Vec3::Zero();
  }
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
    h.sign = 1, h.branch = 0, h.Tstar = h.Tstar2 = 0.0;
  }
  double Te = Tt * es;
  const double dde = dd * es;
  md_axis_step(L, 8.0 * Gstar * a, mu * dN, dN, std::abs(dd), dde, Te, h);
  if (std::abs(Te) >= L) {  // gross sliding, as in md_step
    if (Te < 0.0) es = -es;
    Te = L;
    h.sign = 1, h.branch = 0, h.Tstar = h.Tstar2 = 0.0;
  }
  h.e = es * t;
  h.T = (Te * es) * t;
  return h.T;
}

// md_step for the engine's dimension (planar: quasi-2D).
inline Vec3 md_step_for(bool planar, double Gstar, double mu, double N, double dN, double a,
                        const Vec3& n, const Vec3& ddelta, MdState& h) {
  return planar ? md_step_planar(Gstar, mu, N, dN, a, n, ddelta, h)
                : md_step(Gstar, mu, N, dN, a, n, ddelta, h);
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
    return md_step_for(g.planar, p.Gstar, p.mu, nr.N, nr.dN, nr.a, g.n, g.vt * g.dt, h.md);
  }
  // |T|^2 / (2 k_t) with the initial stiffness k_t = 8 G* a: a lower bound of the M&D spring's
  // energy (micro-slip softens it), good enough for the energy guard (J).
  static double energy(const Params& p, const NormalResult& nr, const History& h) {
    return tangential_spring_energy(h.md.T, p.Gstar, nr.a);
  }
};

}  // namespace granaria::physics
