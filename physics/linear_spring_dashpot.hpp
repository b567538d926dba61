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
// Time integration (ours): the engine hands v_n at the half step; the dashpot takes it at the
// step, 1.5 v_n - 0.5 v_n,prev (linear extrapolation), and the jumps of c v_n at touch and at
// separation are weighted by where they fall in the step: the force at step n acts over
// [n - 1/2, n + 1/2], so a touch f steps before it (f from alpha / |v_n| dt) scales the dashpot
// by 1/2 + f, and a separation predicted g < 1 steps after it by 1/2 + g. Second order in dt
// (the half-step v_n and unweighted jumps are first order: 0.6% in e_t from 0.2 to 0.1 dt_R).
#include <cmath>

#include "physics/contact_geometry.hpp"
#include "physics/material.hpp"

namespace granaria::physics {

struct LinearSpringDashpot {
  static constexpr const char* keyword = "linear_spring_dashpot";
  static constexpr bool adhesive = false;
  static constexpr bool uses_mass = true;  // reads ContactGeom::mstar (stiffness, damping)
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
    double vn_prev = 0;  // v_n handed in at the previous step (m/s)
    template <class V> void visit(V&& v) {
      v("normal_force_prev", N_prev, "N");
      v("lsd_stiffness", k, "N/m");
      v("lsd_normal_velocity_prev", vn_prev, "m/s");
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
    const bool first = h.k == 0.0;
    if (first) h.k = stiffness(p, g.Rstar, g.mstar);
    const double k = h.k;
    const double c = 2.0 * p.zeta * std::sqrt(k * g.mstar);
    const double v = first ? g.vn : 1.5 * g.vn - 0.5 * h.vn_prev;  // v_n at the step
    double w = 1.0;  // weight of the dashpot in this step's impulse
    if (first) {
      const double f = onset_fraction(g);
      w = 0.5 + f;
      r.a_onset = (2.0 / 3.0) * f * std::sqrt(g.Rstar * g.overlap);  // a ~ sqrt(t)
    } else if (v > 0.0 && g.overlap < v * g.dt) {
      w = 0.5 + g.overlap / (v * g.dt);
    }
    h.vn_prev = g.vn;
    r.N = k * g.overlap - w * c * v;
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
