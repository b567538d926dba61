#pragma once
// Hertz normal contact (Hertz 1882; Johnson 1985 "Contact Mechanics" §4.2; paper eq. 5):
// a = sqrt(R* alpha), N = 4 E* a^3 / (3 R*), k_n = 2 E* a. Total (not incremental) form:
// exact for elastic Hertz, no drift (contact-physics.md §1.2).
#include <cmath>

#include "physics/contact_geometry.hpp"
#include "physics/material.hpp"

namespace granaria::physics {

struct HertzNormal {
  static constexpr const char* keyword = "hertz";
  static constexpr bool adhesive = false;
  static constexpr bool uses_mass = false;  // does not read ContactGeom::mstar
  struct Params {
    double Estar = 0;
    static Params from(const MaterialPair& p) { return {p.Estar}; }
  };
  struct History {
    double N_prev = 0;  // normal force of the previous step (N), for the tangential law
    template <class V> void visit(V&& v) { v("normal_force_prev", N_prev, "N"); }
  };
  // Gap beyond contact at which the pair must already be a candidate (m).
  static double detection_range(const Params&, double /*Rstar_max*/) { return 0.0; }

  static NormalResult compute(const Params& p, const ContactGeom& g, History& h) {
    NormalResult r;
    if (g.overlap <= 0.0) return r;  // inactive: caller resets history
    r.active = true;
    r.a = std::sqrt(g.Rstar * g.overlap);
    r.N = 4.0 * p.Estar * r.a * r.a * r.a / (3.0 * g.Rstar);
    r.kn = 2.0 * p.Estar * r.a;
    r.dN = r.N - h.N_prev;
    if (h.N_prev == 0.0) r.a_onset = (2.0 / 3.0) * onset_fraction(g) * r.a;  // a ~ sqrt(t)
    h.N_prev = r.N;
    return r;
  }
  // Stored elastic energy int N dalpha = (8/15) E* sqrt(R*) alpha^(5/2) = (2/5) N alpha (J).
  static double energy(const Params&, const ContactGeom& g, const NormalResult& r) {
    return r.active ? 0.4 * r.N * g.overlap : 0.0;
  }
};

}  // namespace granaria::physics
