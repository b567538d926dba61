#pragma once
// Linear spring-dashpot normal contact (Cundall & Strack 1979), the cheap alternative for the
// speed/accuracy study: N = k_n alpha - c_n v_n (v_n < 0 approaching).
// Stiffness, config-free: k_n = m* (pi / t_H)^2, so that the elastic contact time pi sqrt(m*/k_n)
// equals the Hertz contact time t_H = 2.86827 (m*^2 / (R* E*^2 v_ref))^(1/5) (contact-physics.md
// §1.3) at the reference impact speed v_ref (MaterialPair::reference_velocity, 1 m/s by default).
// Damping from the restitution e: zeta = -ln e / sqrt(pi^2 + ln^2 e), c_n = 2 zeta sqrt(k_n m*),
// which gives exactly e for a contact that ends when alpha returns to 0. N is therefore allowed
// to become slightly tensile near the end of the contact (not clamped; clamping at N >= 0 would
// end the contact early and raise e above its input, Chung & Ooi 2011 test 3).
// The contact radius handed to the tangential law is the geometric a = sqrt(R* alpha).
#include <cmath>

#include "physics/contact_geometry.hpp"
#include "physics/material.hpp"

namespace granaria::physics {

struct LinearSpringDashpot {
  static constexpr const char* keyword = "linear_spring_dashpot";
  static constexpr bool adhesive = false;
  struct Params {
    double Estar = 0, vref = 1.0, zeta = 0;
    static Params from(const MaterialPair& p) {
      Params q;
      q.Estar = p.Estar;
      q.vref = p.reference_velocity;
      const double e = p.restitution;
      if (e >= 1.0) {
        q.zeta = 0.0;
      } else if (e <= 0.0) {
        q.zeta = 1.0;
      } else {
        const double le = std::log(e);
        q.zeta = -le / std::sqrt(M_PI * M_PI + le * le);
      }
      return q;
    }
  };
  struct History {
    double N_prev = 0;
    double k = 0;  // k_n of this pair (N/m), set at first touch: constant, and a pow() to compute
    template <class V> void visit(V&& v) {
      v("normal_force_prev", N_prev, "N");
      v("lsd_stiffness", k, "N/m");
    }
  };
  static double detection_range(const Params&, double) { return 0.0; }

  // Normal stiffness of a contact (N/m).
  static double stiffness(const Params& p, double Rstar, double mstar) {
    const double tH = 2.86827 * std::pow(mstar * mstar / (Rstar * p.Estar * p.Estar * p.vref), 0.2);
    return mstar * (M_PI / tH) * (M_PI / tH);
  }

  static NormalResult compute(const Params& p, const ContactGeom& g, History& h) {
    NormalResult r;
    if (g.overlap <= 0.0) return r;
    r.active = true;
    if (h.k == 0.0) h.k = stiffness(p, g.Rstar, g.mstar);
    const double k = h.k;
    const double c = 2.0 * p.zeta * std::sqrt(k * g.mstar);
    r.N = k * g.overlap - c * g.vn;
    r.a = std::sqrt(g.Rstar * g.overlap);
    r.kn = k;
    r.dN = r.N - h.N_prev;
    h.N_prev = r.N;
    return r;
  }
  // Energy stored in the spring, k alpha^2 / 2 (J); the dashpot stores none.
  static double energy(const Params&, const ContactGeom& g, const NormalResult& r) {
    return r.active ? 0.5 * r.kn * g.overlap * g.overlap : 0.0;
  }
};

}  // namespace granaria::physics
