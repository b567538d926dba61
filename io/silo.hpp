#pragma once
// The paper's silo (Xu, Kafui & Thornton; seed-digest.md): config sections that generate the
// silo walls and the orifice shutter ([silo]), end a fill run once the bed has settled and save
// the packing ([settle]), run and record the discharge ([discharge]), and write periodic HDF5 +
// XDMF snapshots ([snapshots]). Every key: docs/config.md. The recorders live in
// io/silo_recorders.cpp, the packing file in io/silo_packing.cpp, the deposition fill in
// io/silo_fill.cpp.
#include <cstdint>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "engine/scene.hpp"
#include "engine/simulation.hpp"
#include "io/toml_tab.hpp"

namespace granaria::io {

struct RunConfig;
class Recorder;

struct SiloGeometry {
  bool present = false;
  double width = 0;          // B (m): side walls at center_x -+ B/2
  double orifice_width = 0;  // b (m): centred gap of the floor (a slot through the depth in 3D)
  double depth = 0;          // 3D only: front/back walls at z = -+ depth/2
  double floor_y = 0;        // top surface of the floor (m)
  double center_x = 0;
  bool shutter = true;       // a plate closing the orifice (wall "shutter"), enabled at start
  size_t first_wall = 0;     // index of the first generated wall
  size_t shutter_wall = std::numeric_limits<size_t>::max();
};

struct SettleSpec {
  bool present = false;
  double ke_per_particle_J = 1e-14;  // ends the run ("settled") when KE / N falls below
  double min_time_s = 0.0;           // never before this simulated time
  uint64_t check_interval_steps = 100;
  std::string packing_file = "packing.h5";  // in the run folder
};

struct DischargeSpec {
  bool present = false;
  double open_at_s = 0.0;            // shutter disabled at this simulated time
  double removal_distance_m = 0.01;  // centre below floor_y by this much -> removed
  double end_fraction = 1.0;         // of the initial mass: run ends "empty"
  double time_limit_s = 1.0;         // after the opening: run ends "time_limit"
  double jam_time_s = 0.1;           // no discharge for this long (after opening): "jammed"
  int tracked_group = 2;             // group index of the tracked particles (Table 2 class 3)
  std::vector<double> tracked_heights{0.25, 0.5, 0.75};  // fractions of the bed height
  uint64_t tracked_interval_steps = 50;
  double free_fall_tolerance = 0.02;      // |dv_y/dt + g| <= tol * g
  double free_fall_min_duration_s = 2e-3;  // shortest interval counted as a free-fall event
  std::vector<double> snapshot_fractions{0.24};
  int layers = 8;                          // initial-height layers (Fig. 2 colouring)
  std::vector<double> profile_heights_m{0.004, 0.012, 0.03};  // above floor_y (Fig. 3)
  int profile_bins = 23;
  double profile_band_m = 1.2e-3;          // full height of each profile's band
  double flow_rate_window_s = 0.01;        // centred moving window of flow_rate.csv (Fig. 4b)
  double beverloo_C = 1.0;                 // 2D Beverloo W = C rho_A sqrt(g) (b - k d)^1.5
  double beverloo_k = 1.5;
};

struct SnapshotSpec {
  uint64_t interval_steps = 0;  // 0 = none
  std::string folder = "snapshots";
  int layers = 8;
};

struct SiloSetup {
  SiloGeometry geom;
  SettleSpec settle;
  DischargeSpec discharge;
  SnapshotSpec snapshots;
  std::string packing_path;  // particles.from_packing: contacts imported at the first step
};

// Reads [silo], [settle], [discharge], [snapshots] of `top` (called by io/config.cpp build()
// after the [[walls]] and before the particles): appends the silo walls to s.walls.
void parse_silo_sections(Tab& top, SceneSpec& s, RunConfig& rc,
                         const std::vector<std::string>& material_names);
// Checks that need the particles and the domain (removal distance inside the domain, ...).
void check_silo_setup(const Tab& top, const SceneSpec& s, const RunConfig& rc);

// The recorders the silo sections ask for (io/recorders.cpp).
std::vector<std::unique_ptr<Recorder>> make_silo_recorders(const RunConfig& rc,
                                                           const std::string& out_dir);

// ---- deposition fill (io/silo_fill.cpp) -------------------------------------------------
// Sequential deposition of spheres in the order of `radii` into the box [lo, hi] (lo.y = the
// floor, lo.x/hi.x = side walls; z in 3D): each sphere is dropped at a random x (and z) and,
// in 2D, rolls down over the spheres it lands on until it rests on two supports, the floor or
// a wall (steepest descent; Visscher & Bolsterli 1972). In 3D it stops where it first lands
// (ballistic). Returns the centres; throws InputError if the box is too low.
std::vector<Vec3> deposit_spheres(const std::vector<double>& radii, const Vec3& lo,
                                  const Vec3& hi, int dim, uint64_t& rng);

// ---- packing file (io/silo_packing.cpp) ---------------------------------------------------
struct Packing {
  int dim = 3;
  uint64_t step = 0;
  double time = 0;
  std::string contact_law;
  std::vector<uint32_t> id;
  std::vector<double> x, y, z, vx, vy, vz, wx, wy, wz, radius;
  std::vector<int32_t> group, material;
  ContactState pairs, walls;
  double bed_height_m = 0;
};
// Particles in id order, their contact history (pairs and walls) and the law's name.
void save_packing(const std::string& path, const Simulation& sim, double bed_height_m);
Packing load_packing(const std::string& path);
// Imports a packing's contact history into sim: ids of the packing map to the store ids by
// position in the packing (particles are created in packing order); columns are matched by
// name, a column the law has but the packing lacks starts at its value in a new contact
// (History{}: zero for most, md_theta_end -1 = not known, md_sign 1). Returns the
// names of the defaulted columns.
std::vector<std::string> import_packing_contacts(Simulation& sim, const Packing& p);

// Bed height above floor_y: mean over x-bins of width 2 d_max of the highest sphere top.
double bed_height(const ParticleStore& P, double floor_y, double x_lo, double x_hi);

}  // namespace granaria::io
