#pragma once
// What the engine hands a contact law for one contact, and what a normal law hands the
// tangential law (architecture.md lesson 3).
#include "physics/vec.hpp"

namespace granaria::physics {

// Geometry and kinematics of one contact, i = the particle with the lower id (or the particle
// of a particle-wall contact), j = the other body.
struct ContactGeom {
  double overlap = 0;  // alpha = R_i + R_j - |x_j - x_i| (m); > 0 in compression
  double Rstar = 0;    // effective radius (m); R for a wall contact
  double mstar = 0;    // effective mass (kg); m for a wall contact (pairs: set only for laws
                       // with uses_mass, the normal laws that read it)
  Vec3 n;              // unit normal from i to j (from the particle towards the wall)
  double vn = 0;       // (v_c . n): relative normal velocity of j w.r.t. i, < 0 approaching
  Vec3 vt;             // tangential relative velocity of j's contact point w.r.t. i's
  double dt = 0;       // time step (s)
  bool planar = false; // quasi-2D: n and vt lie in the xy-plane (laws may use scalar forms)
};

// Output of a normal law, input of the tangential law.
struct NormalResult {
  bool active = false;  // false: no force, the pair's history is reset
  double N = 0;         // normal force magnitude, > 0 repulsive (N)
  double a = 0;         // contact radius (m)
  double kn = 0;        // tangent normal stiffness dN/dalpha (N/m)
  double Nc = 0;        // JKR pull-off force (N); 0 without adhesion
  double dN = 0;        // N - N_prev (N), for Mindlin-Deresiewicz
  // First step of a contact only (else 0): the contact radius averaged over the step, counting
  // 0 before the touch (m): f (2/3) a when a ~ sqrt(alpha) grows from 0 (Hertz, spring-dashpot),
  // f a when the radius is finite at once (JKR), f = onset_fraction. The tangential laws' first
  // increment is 8 G* a_onset ddelta (the self-similar onset).
  double a_onset = 0;
};

// Fraction of the step during which a contact now at overlap alpha, approaching at vn (< 0),
// has existed: min(1, alpha / (-vn dt)); 1 when not approaching.
inline double onset_fraction(const ContactGeom& g) {
  if (!(g.vn < 0.0 && g.overlap > 0.0)) return 1.0;
  const double travel = -g.vn * g.dt;  // overlap gained over the step
  return g.overlap < travel ? g.overlap / travel : 1.0;
}

}  // namespace granaria::physics
