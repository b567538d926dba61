#pragma once
// Engine-level description of a scene: plain data, built by io/ from a config or by tests.
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "physics/material.hpp"
#include "physics/vec.hpp"

namespace granaria {

struct WallSpec {
  enum class Kind { Plane, Plate };
  std::string name;
  Kind kind = Kind::Plane;
  // Plane: a point on it and the unit normal pointing into the domain (one-sided).
  // Plate: centre, two orthogonal unit in-plane axes and half extents (two-sided; edges and
  // corners act through the closest point of the rectangle). An infinite half extent is allowed.
  Vec3 point = Vec3::Zero();
  Vec3 normal = Vec3::UnitY();
  Vec3 axis_u = Vec3::UnitX(), axis_v = Vec3::UnitZ();
  double half_u = std::numeric_limits<double>::infinity();
  double half_v = std::numeric_limits<double>::infinity();
  int material = 0;
  bool enabled = true;
  // Surface energy of particle-wall contacts (J/m^2); < 0 means "the particle's own".
  double surface_energy = -1.0;
};

struct ParticleSpec {
  Vec3 x = Vec3::Zero(), v = Vec3::Zero(), w = Vec3::Zero();
  double radius = 0;
  int material = 0;
  int group = 0;
};

enum class DampingKind { MassProportional, Absolute };

struct SceneSpec {
  int dim = 3;  // 2 = quasi-2D (sphere centres coplanar in z = const), 3 = full 3D
  Vec3 lo = Vec3::Zero(), hi = Vec3::Ones();  // domain; a particle leaving it stops the run
  Vec3 gravity = Vec3(0, -9.81, 0);
  // Global damping of paper eq. 1-2: MassProportional: F - c m v, M - c I w (c in 1/s);
  // Absolute: F - beta v, M - beta w (beta in kg/s, literal paper form).
  DampingKind damping_kind = DampingKind::MassProportional;
  double damping = 0.0;
  std::vector<physics::Material> materials;
  std::vector<WallSpec> walls;
  std::vector<ParticleSpec> particles;
  std::string normal_law = "hertz";
  std::string tangential_law = "mindlin_noslip";
  double dt = 0;                       // s
  // Neighbour (Verlet) list skin as a fraction of the smallest radius: candidate pairs within
  // r_i + r_j + range + skin are listed and re-tested each step until some particle has moved
  // 0.45 skin; 0 rebuilds the list whenever a particle has moved. Same bits either way.
  double neighbour_skin_fraction = 0.2;
  // Threads per step: at most one per this many particles (a small store runs faster on one
  // thread than it synchronises on two); 0 = always every thread. Same bits either way.
  size_t min_particles_per_thread = 0;
  // 3D: from this many particles the pair loop prefetches partners' positions and the gather
  // the forces in range (measured in simulation_impl.hpp). Engine tuning, no config key; same bits.
  size_t far_prefetch_particles = 75000;
  // The sort moves only the particles that changed cell (and those between their old and new
  // places) while they are at most this many; above, or 0, the counting sort. Engine tuning,
  // no config key; same bits.
  size_t resort_few_max = 64;
  // 3D: the cells ordered with the axis of most cells slowest (setup_grid); false: x, y, z.
  // Engine tuning, no config key; same bits.
  bool cell_order_by_extent = true;
  double overlap_tolerance = 1e-3;     // initial overlap allowed, fraction of the smaller radius
  // Blow-up guard: an overlap above this fraction of the smaller radius stops the run.
  double max_overlap_fraction = 0.1;
  // Energy guard: every energy_check_interval steps the mechanical energy E = kinetic +
  // gravitational + stored contact energy is computed; the run stops when E exceeds the lowest
  // E of the last energy_check_window checks by more than max_energy_gain_fraction x the largest
  // kinetic + sum of |contact energy| of those checks. Nothing in a scene supplies energy (the JKR
  // surface energy is part of the contact energy). 0 disables.
  double max_energy_gain_fraction = 0.05;
  uint64_t energy_check_interval = 100;
  int energy_check_window = 10;
};

// Rayleigh critical step over all particles: min over particles of pi R / v_R(material).
double rayleigh_time_step(const SceneSpec& s);

}  // namespace granaria
