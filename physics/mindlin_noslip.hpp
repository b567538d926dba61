#pragma once
// No-slip Mindlin tangential spring with a Coulomb cap (Mindlin 1949; contact-physics.md §2.1):
// k_t = 8 G* a, incremental dT = k_t * v_t * dt (the force on i drags i along with j),
// |T| <= mu N (mu (N + 2 Nc) with adhesion). Unloading correction of Thornton, Cummins & Cleary (2013, Powder Technol
// 233:30, eq. 18b): T <- T a/a_prev when a < a_prev; with the increment, one Strang step
// (noslip_spring_step: second order in dt).
// The stored T is kept in the tangent plane by projection with magnitude preserved
// (Luding 2008, Granular Matter 10:235, eq. 17).
#include <cmath>

#include "physics/contact_geometry.hpp"
#include "physics/material.hpp"
#include "physics/mindlin_deresiewicz.hpp"  // into_tangent, noslip_spring_step, tangential_spring_energy

namespace granaria::physics {

struct MindlinNoSlip {
  static constexpr const char* keyword = "mindlin_noslip";
  struct Params {
    double Gstar = 0, mu = 0;
    static Params from(const MaterialPair& p) { return {p.Gstar, p.mu}; }
  };
  struct History {
    Vec3 T = Vec3::Zero();  // tangential force on i (N)
    double a_prev = 0;      // contact radius of the previous step (m)
    template <class V> void visit(V&& v) {
      v("tangential_force_x", T[0], "N");
      v("tangential_force_y", T[1], "N");
      v("tangential_force_z", T[2], "N");
      v("contact_radius_prev", a_prev, "m");
    }
  };

  // Returns the tangential force on i.
  static Vec3 compute(const Params& p, const ContactGeom& g, const NormalResult& nr,
                      History& h) {
    // The stored force, rotated into the current tangent plane with its magnitude.
    Vec3 T = noslip_spring_step(into_tangent(h.T, g.n, g.planar), p.Gstar, nr.a, h.a_prev,
                                nr.a_onset, g.vt * g.dt);
    // Coulomb cap; with JKR adhesion mu (N + 2 Nc) (Thornton 1991; LAMMPS/Lethe jkr), Nc = 0
    // without adhesion.
    const double cap = p.mu * (nr.N + 2.0 * nr.Nc);
    const double m = T.norm();
    if (m > cap) T *= (cap > 0.0 ? cap / m : 0.0);
    h.T = T;
    h.a_prev = nr.a;
    return T;
  }
  // Energy of the tangential spring, |T|^2 / (2 k_t), k_t = 8 G* a (J).
  static double energy(const Params& p, const NormalResult& nr, const History& h) {
    return tangential_spring_energy(h.T, p.Gstar, nr.a);
  }
};

// Frictionless: no tangential force, no history.
struct NoTangential {
  static constexpr const char* keyword = "none";
  struct Params {
    static Params from(const MaterialPair&) { return {}; }
  };
  struct History {
    template <class V> void visit(V&&) {}
  };
  static Vec3 compute(const Params&, const ContactGeom&, const NormalResult&, History&) {
    return Vec3::Zero();
  }
  static double energy(const Params&, const NormalResult&, const History&) { return 0.0; }
};

}  // namespace granaria::physics
