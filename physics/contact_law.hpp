#pragma once
// A contact law composed at compile time from a normal and a tangential sub-model
// (architecture.md lessons 1-2). The engine's step loop is instantiated once per law.
#include "physics/contact_geometry.hpp"
#include "physics/material.hpp"

namespace granaria::physics {

struct ContactForce {
  bool active = false;
  Vec3 force = Vec3::Zero();  // total force on i (N)
  Vec3 tang = Vec3::Zero();   // tangential part of the force on i (N), for torques
};

template <class NormalLaw, class TangentialLaw>
struct ContactLaw {
  using Normal = NormalLaw;
  using Tangential = TangentialLaw;
  struct Params {
    typename Normal::Params normal;
    typename Tangential::Params tangential;
    static Params from(const MaterialPair& p) {
      return {Normal::Params::from(p), Tangential::Params::from(p)};
    }
  };
  struct History {
    typename Normal::History normal;
    typename Tangential::History tangential;
    template <class V> void visit(V&& v) {
      normal.visit(v);
      tangential.visit(v);
    }
  };
  static constexpr bool adhesive = Normal::adhesive;
  static constexpr bool uses_mass = Normal::uses_mass;  // the tangential laws do not

  static double detection_range(const Params& p, double Rstar_max) {
    return Normal::detection_range(p.normal, Rstar_max);
  }

  // Force on i; resets the history when the contact is not active.
  [[gnu::always_inline]] static ContactForce compute(const Params& p, const ContactGeom& g, History& h) {
    ContactForce out;
    const NormalResult nr = Normal::compute(p.normal, g, h.normal);
    if (!nr.active) {
      h = History{};
      return out;
    }
    out.active = true;
    out.tang = Tangential::compute(p.tangential, g, nr, h.tangential);
    out.force = out.tang - nr.N * g.n;
    return out;
  }

  // Potential energy stored in the contact (normal + tangential spring) at geometry g, with
  // the history of the last force evaluation; read-only (J). For the engine's energy guard.
  static double energy(const Params& p, const ContactGeom& g, const History& h) {
    typename Normal::History hn = h.normal;
    const NormalResult nr = Normal::compute(p.normal, g, hn);
    if (!nr.active) return 0.0;
    return Normal::energy(p.normal, g, nr) + Tangential::energy(p.tangential, nr, h.tangential);
  }
};

}  // namespace granaria::physics
