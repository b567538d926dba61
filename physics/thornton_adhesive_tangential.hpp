#pragma once
// Tangential force with JKR adhesion after Thornton (1991, J Phys D 24:1942), who joins
// Savkoor & Briggs (1977, Proc R Soc A 356:103) peeling to Mindlin-Deresiewicz
// (contact-physics.md §4):
// 1. Peeling (not yet peeled): no slip, dT = 8 G* a ddelta with a the JKR radius of the normal
//    law; the stored T is scaled by a/a_prev when a shrinks (Thornton, Cummins & Cleary 2013
//    eq. 18b), so the no-slip spring creates no energy when the contact unloads (Strang form,
//    noslip_spring_step).
// 2. Peeling is complete when |T| reaches T_c = 4 sqrt((N Nc + Nc^2) G*/E*), where the
//    Savkoor-Briggs root a^3 = 3R*/(4E*) [N + 2Nc + sqrt(4 N Nc + 4 Nc^2 - T^2 E*/(4 G*))]
//    vanishes (Griffith balance with k_t = 8 G* a; derived in §4, Thornton's printed notation
//    not seen). The peeled flag is history and irreversible until the bond breaks.
// 3. Peeled: Hertz-like M&D (mindlin_deresiewicz.hpp) with N replaced by N + 2 Nc in every
//    expression (theta rules, turning points, slip limit mu (N + 2 Nc)) and the contact radius
//    a^3 = 3 R* (N + 2 Nc)/(4 E*) -- the Savkoor-Briggs radius at T_c, so the switch is
//    continuous in a. If |T| > mu (N + 2 Nc) at the switch (usual for N < ~30 Nc at mu = 0.35),
//    the contact slides at once.
// Decisions (unconfirmed in the primary paper, see the report): the normal law is not altered
// by peeling (N and a stay JKR's through regime 1; Savkoor-Briggs is a fixed-N relation), and
// T_c is used only as the switch.
#include <cmath>
#include <cstdint>

#include "physics/contact_geometry.hpp"
#include "physics/material.hpp"
#include "physics/mindlin_deresiewicz.hpp"

namespace granaria::physics {

struct ThorntonAdhesiveTangential {
  static constexpr const char* keyword = "thornton_adhesive";
  struct Params {
    double Gstar = 0, Estar = 0, mu = 0;
    static Params from(const MaterialPair& p) { return {p.Gstar, p.Estar, p.mu}; }
  };
  struct History {
    MdState md;           // T lives here in both regimes
    double a_prev = 0;    // contact radius of the previous step (peeling regime)
    int32_t peeled = 0;   // 1 once peeling is complete
    template <class V> void visit(V&& v) {
      md.visit(v);
      v("contact_radius_prev", a_prev, "m");
      v("peeled", peeled, "1");
    }
  };

  // Tangential force at which peeling completes (N), and its square (the step compares |T|^2).
  static double peeling_force_sq(const Params& p, double N, double Nc) {
    const double q = N * Nc + Nc * Nc;
    return q > 0.0 ? 16.0 * q * p.Gstar / p.Estar : 0.0;
  }
  static double peeling_force(const Params& p, double N, double Nc) {
    return std::sqrt(peeling_force_sq(p, N, Nc));
  }

  // The first part of compute(), a stage of its own over the engine's blocks (ContactLaw):
  // the peeled contact's radius, a^3 = 3 R* (N + 2 Nc) / (4 E*); 0 while peeling.
  [[gnu::always_inline]] static double prepare(const Params& p, const ContactGeom& g,
                                               const NormalResult& nr, const History& h) {
    if (h.peeled == 0) return 0.0;
    return cbrt_nonneg(3.0 * g.Rstar * (nr.N + 2.0 * nr.Nc) / (4.0 * p.Estar));
  }
  static Vec3 compute(const Params& p, const ContactGeom& g, const NormalResult& nr,
                      History& h) {
    return compute(p, g, nr, prepare(p, g, nr, h), h);
  }
  // aeff: prepare()'s value for this contact and step. Inlined by force: GCC 12 kept it a call
  // per contact, with its arguments through memory (22% of ADHE's samples as a function of its
  // own at the start of the discharge, where most contacts are bonded and not peeled).
  [[gnu::always_inline]] static Vec3 compute(const Params& p, const ContactGeom& g, const NormalResult& nr,
                                             double aeff, History& h) {
    const Vec3 dd = g.vt * g.dt;
    const double Neff = nr.N + 2.0 * nr.Nc;
    if (h.peeled == 0) {
      Vec3 T = noslip_spring_step(into_tangent(h.md.T, g.n, g.planar), p.Gstar, nr.a, h.a_prev,
                                  nr.a_onset, dd);
      h.a_prev = nr.a;
      const double T2 = T.squaredNorm();
      if (T2 < peeling_force_sq(p, nr.N, nr.Nc) || T2 == 0.0) {
        h.md.T = T;
        return T;
      }
      const double Tm = std::sqrt(T2);
      // Peeling complete: start M&D virgin loading along T, capped at mu (N + 2 Nc).
      h.peeled = 1;
      const double L = p.mu * Neff;
      h.md = MdState{};
      h.md.e = T / Tm;  // unit loading axis, taken before the cap
      if (Tm > L) T *= (L > 0.0 ? L / Tm : 0.0);
      h.md.T = T;
      return T;
    }
    return md_step_for(g.planar, p.Gstar, p.mu, Neff, nr.dN, aeff, g.n, dd, 0.0, h.md);
  }
  // |T|^2 / (2 k_t), k_t = 8 G* a with the JKR radius (J).
  static double energy(const Params& p, const NormalResult& nr, const History& h) {
    return tangential_spring_energy(h.md.T, p.Gstar, nr.a);
  }
};

}  // namespace granaria::physics
