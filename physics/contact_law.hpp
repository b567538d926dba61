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

  // A tangential law may split off a first part, prepare(p, g, nr, h) -> double, whose value
  // compute(p, g, nr, value, h) takes.
  static constexpr bool prepares =
      requires(const typename Tangential::Params& p, const ContactGeom& g, const NormalResult& nr,
               const typename Tangential::History& h) { Tangential::prepare(p, g, nr, h); };

  // Force on i; resets the history when the contact is not active. In stages, which the
  // engine's pair loop runs each over a block of contacts (all normal stages, then all
  // preparations, then all tangential stages): each stage is a chain of roots and divisions,
  // and the processor then overlaps the chains of neighbouring contacts instead of waiting
  // for each law's end.
  [[gnu::always_inline]] static ContactForce compute(const Params& p, const ContactGeom& g, History& h) {
    const NormalResult nr = normal_stage(p, g, h);
    return tangential_stage(p, g, nr, prepare_stage(p, g, nr, h), h);
  }
  [[gnu::always_inline]] static NormalResult normal_stage(const Params& p, const ContactGeom& g, History& h) {
    const NormalResult nr = Normal::compute(p.normal, g, h.normal);
    if (!nr.active) h = History{};
    return nr;
  }
  // A normal law may split its compute() around a root solve (Normal::Solve, begin, end,
  // newton_side_by_side: JKR): the engine then solves a block's contacts side by side.
  static constexpr bool solves = requires { typename Normal::Solve; };
  template <class S>
  [[gnu::always_inline]] static bool normal_begin(const Params& p, const ContactGeom& g, History& h,
                                                  NormalResult& r, S& s, bool& first) {
    if (Normal::begin(p.normal, g, h.normal, r, s, first)) return true;
    if (!r.active) h = History{};
    return false;
  }
  [[gnu::always_inline]] static void normal_end(const Params& p, const ContactGeom& g, History& h,
                                                NormalResult& r, double x, bool first) {
    Normal::end(p.normal, g, h.normal, r, x, first);
  }
  [[gnu::always_inline]] static double prepare_stage(const Params& p, const ContactGeom& g,
                                                     const NormalResult& nr, const History& h) {
    if constexpr (prepares) return nr.active ? Tangential::prepare(p.tangential, g, nr, h.tangential) : 0.0;
    else return 0.0;
  }
  [[gnu::always_inline]] static ContactForce tangential_stage(const Params& p, const ContactGeom& g,
                                                              const NormalResult& nr, double prep,
                                                              History& h) {
    ContactForce out;
    if (!nr.active) return out;
    out.active = true;
    if constexpr (prepares) out.tang = Tangential::compute(p.tangential, g, nr, prep, h.tangential);
    else out.tang = Tangential::compute(p.tangential, g, nr, h.tangential);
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
