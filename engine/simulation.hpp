#pragma once
// Run-time face of a simulation. make_simulation() turns the scene's law keywords and
// dimension into one template instance (SimulationT<Dim, Law>, simulation_impl.hpp); after
// that the only virtual call is run(), once per chunk of steps -- nothing per contact.
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "engine/particle_store.hpp"
#include "engine/scene.hpp"

namespace granaria {

// Per-contact history exported as named columns (for checkpoints and tests).
struct ContactState {
  std::vector<uint32_t> a, b;  // pair: ids a < b; wall: particle id, wall index
  struct Column {
    std::string name, unit;
    std::vector<double> values;
    double virgin = 0;  // the column's value in a new contact's history (History{})
  };
  std::vector<Column> columns;
};

// Wall-clock seconds spent per phase of the step (summed over steps).
struct PhaseTimes {
  double sort = 0, detect = 0, forces = 0, hooks = 0;
  double gather = 0;     // each particle's contact forces and torques summed (pass 1)
  double integrate = 0;  // the central-difference update and the next sort's scan (pass 2)
  double energy_check = 0;  // the energy guard (stability.max_energy_gain_fraction)
  double neighbour_build = 0;     // of detect: the neighbour-list (re)builds with their history
  uint64_t neighbour_builds = 0;  // neighbour-list (re)builds (counted in detect)
  uint64_t fewer_thread_steps = 0;  // steps run on fewer threads (min_particles_per_thread)
  uint64_t counting_sorts = 0;      // steps whose cell sort counted and placed every particle
  uint64_t few_mover_sorts = 0;     // steps whose cell sort moved only the few that changed cell
  uint64_t history_copies = 0;      // steps that copied the contacts' history first (the overlap
                                    // bound did not clear them and they did not rebuild the list)
};

class Simulation {
 public:
  virtual ~Simulation() = default;
  // Advances n steps; hook (may be empty) runs after every step and may return false to stop.
  virtual void run(uint64_t n, const std::function<bool(const Simulation&)>& hook) = 0;

  virtual const SceneSpec& scene() const = 0;
  virtual const ParticleStore& particles() const = 0;
  // Callers must not break ids or sort invariants, and must call it again before each change
  // (it invalidates the cached cells, neighbour list and contact links).
  virtual ParticleStore& particles_mut() = 0;
  virtual uint64_t step() const = 0;
  virtual double time() const = 0;
  virtual double dt() const = 0;
  virtual size_t pair_contact_count() const = 0;  // active contacts of the last step
  virtual size_t wall_contact_count() const = 0;
  virtual std::string law_name() const = 0;
  virtual std::string cell_order() const = 0;  // the cells' axes, fastest first: "xyz", "xzy", ...
  virtual void set_wall_enabled(size_t wall, bool on) = 0;
  virtual bool wall_enabled(size_t wall) const = 0;
  virtual void remove_particles(const std::vector<char>& keep) = 0;  // by store index
  virtual ContactState export_contacts(bool walls) const = 0;
  virtual void import_contacts(bool walls, const ContactState& s) = 0;
  virtual void set_clock(uint64_t step, double time) = 0;
  virtual const PhaseTimes& phase_times() const = 0;
  // After a step that threw RunError: whether the contacts' history is still the last completed
  // step's (false only after a non-finite force or velocity on a step the overlap bound
  // cleared, whose pair loop had advanced it in place). True after a completed step.
  virtual bool last_step_history_kept() const = 0;
  virtual double kinetic_energy() const = 0;
  // No particle's coordinate along axis (0..2) is below it: the minimum over the store after
  // the last step's integration (a removal since can only raise the true minimum), or the
  // minimum now after particles_mut, before the first step or after a failed step; +inf for an
  // empty store.
  virtual double position_lower_bound(int axis) const = 0;
};

// Throws InputError on an unsupported law combination (message lists the supported ones),
// on particles outside the domain and on initial overlaps beyond the tolerance.
std::unique_ptr<Simulation> make_simulation(const SceneSpec& spec);

// SHA-256 over the bit patterns of every particle array in id order, plus step and time.
std::string state_digest(const Simulation& sim);

}  // namespace granaria
