// [silo], [settle], [discharge], [snapshots]: parsing and the walls the silo generates.
#include <algorithm>
#include <cmath>
#include <filesystem>

#include "io/config.hpp"
#include "io/silo.hpp"

namespace granaria::io {
namespace {

// A file or folder the run writes in its run folder: a relative path that stays inside it (no
// absolute path, no `..`) and out of its checkpoint folders, so a run never writes over another's
// files or its own checkpoints. A file must be named *.h5 (not the run's config, log, summary or
// records).
void inside_run_folder(Tab& t, const std::string& k, const std::string& v, bool file) {
  const std::filesystem::path p(v);
  if (v.empty()) t.fail(k, "must not be empty");
  if (p.is_absolute()) t.fail(k, "must be a path inside the run folder, not the absolute '" + v + "'");
  for (const auto& part : p)
    if (part == "..") t.fail(k, "must be a path inside the run folder, without '..' ('" + v + "')");
  const std::filesystem::path q = p.lexically_normal();  // ./checkpoints/x is checkpoints/x
  const std::string first = q.begin()->string();
  if (first == "checkpoints" || first == "blowup")
    t.fail(k, "must not be in the run's " + first + " folder ('" + v + "')");
  if (file && (q.extension() != ".h5" || q.stem().empty()))
    t.fail(k, "must name an HDF5 file, NAME.h5, inside the run folder ('" + v + "')");
}

// A list of numbers (any length >= 1); the default is written back to the resolved config.
std::vector<double> nums(Tab& t, const std::string& k, const std::vector<double>& def) {
  if (!t.has(k)) {
    toml::array a;
    for (double v : def) a.push_back(v);
    t.table().insert_or_assign(k, a);
    return def;
  }
  auto* a = t.table().get(k)->as_array();
  if (!a || a->empty()) t.fail(k, "must be a non-empty array of numbers");
  std::vector<double> out;
  for (size_t i = 0; i < a->size(); ++i) {
    const auto& e = *a->get(i);
    if (auto d = e.value_exact<double>()) out.push_back(*d);
    else if (auto q = e.value_exact<int64_t>()) out.push_back(double(*q));
    else t.fail(k, "must be an array of numbers");
    if (!std::isfinite(out.back())) t.fail(k, "must be an array of finite numbers");
  }
  return out;
}

uint64_t positive_steps(Tab& t, const std::string& k, int64_t def, bool zero_ok) {
  const int64_t v = t.integer(k, def);
  if (v < 0 || (!zero_ok && v == 0)) t.fail(k, zero_ok ? "must be >= 0" : "must be >= 1");
  return uint64_t(v);
}

WallSpec plate(const std::string& name, Vec3 c, double half_u, double half_v, int mat) {
  WallSpec w;
  w.name = name;
  w.kind = WallSpec::Kind::Plate;
  w.point = c;
  w.axis_u = Vec3::UnitX();
  w.axis_v = Vec3::UnitZ();
  w.half_u = half_u;
  w.half_v = half_v;
  w.material = mat;
  return w;
}

WallSpec plane(const std::string& name, Vec3 p, Vec3 n, int mat) {
  WallSpec w;
  w.name = name;
  w.kind = WallSpec::Kind::Plane;
  w.point = p;
  w.normal = n;
  w.material = mat;
  return w;
}

}  // namespace

void parse_silo_sections(Tab& top, SceneSpec& s, RunConfig& rc,
                         const std::vector<std::string>& mats) {
  auto setup = std::make_shared<SiloSetup>();
  SiloGeometry& g = setup->geom;
  if (top.has("silo")) {
    Tab t = top.sub("silo");
    g.present = true;
    g.width = t.num("width");
    g.orifice_width = t.num("orifice_width");
    g.floor_y = t.num("floor_y", 0.0);
    g.center_x = t.num("center_x", 0.0);
    g.depth = s.dim == 3 ? t.num("depth") : 0.0;
    g.shutter = t.boolean("shutter", true);
    const std::string m = t.str("material");
    const auto it = std::find(mats.begin(), mats.end(), m);
    if (it == mats.end()) t.fail("material", "names no [[materials]] entry: '" + m + "'");
    const double ws = t.num("surface_energy", -1.0);
    if (!(g.width > 0)) t.fail("width", "must be > 0 (m)");
    if (!(g.orifice_width >= 0 && g.orifice_width < g.width))
      t.fail("orifice_width", "must lie in [0, silo.width) (m)");
    if (s.dim == 3 && !(g.depth > 0)) t.fail("depth", "must be > 0 (m)");
    t.finish();
    const int mat = int(it - mats.begin());
    const double B = g.width, b = g.orifice_width, x0 = g.center_x, y0 = g.floor_y;
    const double hv = s.dim == 3 ? 0.5 * g.depth : INFINITY;
    g.first_wall = s.walls.size();
    // Side walls: one-sided planes. Floor: two plates leaving the centred gap |x - x0| < b/2
    // (two-sided, so the orifice edges act through their end points). Shutter: a plate filling
    // the gap exactly, in the floor's plane; it touches the floor plates only at the seams,
    // where a sphere's overlap with both is at most its overlap with the floor.
    std::vector<WallSpec> ws_list;
    ws_list.push_back(plane("left", Vec3(x0 - 0.5 * B, y0, 0), Vec3::UnitX(), mat));
    ws_list.push_back(plane("right", Vec3(x0 + 0.5 * B, y0, 0), -Vec3::UnitX(), mat));
    const double hu = 0.25 * (B - b);
    ws_list.push_back(plate("floor_left", Vec3(x0 - 0.5 * b - hu, y0, 0), hu, hv, mat));
    ws_list.push_back(plate("floor_right", Vec3(x0 + 0.5 * b + hu, y0, 0), hu, hv, mat));
    if (s.dim == 3) {
      ws_list.push_back(plane("front", Vec3(x0, y0, -hv), Vec3::UnitZ(), mat));
      ws_list.push_back(plane("back", Vec3(x0, y0, hv), -Vec3::UnitZ(), mat));
    }
    if (g.shutter && b > 0) {
      g.shutter_wall = g.first_wall + ws_list.size();
      ws_list.push_back(plate("shutter", Vec3(x0, y0, 0), 0.5 * b, hv, mat));
    }
    for (auto& w : ws_list) {
      w.surface_energy = ws;
      s.walls.push_back(w);
    }
  }

  if (top.has("settle")) {
    Tab t = top.sub("settle");
    SettleSpec& st = setup->settle;
    st.present = true;
    st.ke_per_particle_J = t.num("ke_per_particle_J", st.ke_per_particle_J);
    st.min_time_s = t.num("min_time_s", st.min_time_s);
    st.check_interval_steps = positive_steps(t, "check_interval_steps", 100, false);
    st.packing_file = t.str("packing_file", st.packing_file);
    inside_run_folder(t, "packing_file", st.packing_file, true);
    if (!(st.ke_per_particle_J > 0)) t.fail("ke_per_particle_J", "must be > 0 (J)");
    if (!(st.min_time_s >= 0)) t.fail("min_time_s", "must be >= 0 (s)");
    t.finish();
  }

  if (top.has("discharge")) {
    Tab t = top.sub("discharge");
    DischargeSpec& d = setup->discharge;
    if (!g.present) t.fail("open_at_s", "needs a [silo] section (the floor and the shutter)");
    d.present = true;
    d.open_at_s = t.num("open_at_s", d.open_at_s);
    d.removal_distance_m = t.num("removal_distance_m", d.removal_distance_m);
    d.end_fraction = t.num("end_fraction", d.end_fraction);
    d.time_limit_s = t.num("time_limit_s", d.time_limit_s);
    d.jam_time_s = t.num("jam_time_s", d.jam_time_s);
    d.tracked_group = int(t.integer("tracked_group", d.tracked_group));
    d.tracked_heights = nums(t, "tracked_heights", d.tracked_heights);
    d.tracked_interval_steps = positive_steps(t, "tracked_interval_steps", 50, false);
    d.free_fall_tolerance = t.num("free_fall_tolerance", d.free_fall_tolerance);
    d.free_fall_min_duration_s = t.num("free_fall_min_duration_s", d.free_fall_min_duration_s);
    d.snapshot_fractions = nums(t, "snapshot_fractions", d.snapshot_fractions);
    d.layers = int(t.integer("layers", d.layers));
    d.profile_heights_m = nums(t, "profile_heights_m", d.profile_heights_m);
    d.profile_bins = int(t.integer("profile_bins", d.profile_bins));
    d.profile_band_m = t.num("profile_band_m", d.profile_band_m);
    d.flow_rate_window_s = t.num("flow_rate_window_s", d.flow_rate_window_s);
    d.beverloo_C = t.num("beverloo_C", d.beverloo_C);
    d.beverloo_k = t.num("beverloo_k", d.beverloo_k);
    if (!(d.open_at_s >= 0)) t.fail("open_at_s", "must be >= 0 (s)");
    if (!(d.removal_distance_m > 0)) t.fail("removal_distance_m", "must be > 0 (m)");
    if (!(d.end_fraction > 0 && d.end_fraction <= 1)) t.fail("end_fraction", "must lie in (0, 1]");
    if (!(d.time_limit_s > 0)) t.fail("time_limit_s", "must be > 0 (s)");
    if (!(d.jam_time_s > 0)) t.fail("jam_time_s", "must be > 0 (s)");
    if (d.tracked_group < 0) t.fail("tracked_group", "must be >= 0 (a fill class index)");
    for (double h : d.tracked_heights)
      if (!(h > 0 && h < 1)) t.fail("tracked_heights", "entries must lie in (0, 1)");
    if (!(d.free_fall_tolerance > 0)) t.fail("free_fall_tolerance", "must be > 0");
    if (!(d.free_fall_min_duration_s >= 0)) t.fail("free_fall_min_duration_s", "must be >= 0 (s)");
    for (double f : d.snapshot_fractions)
      if (!(f > 0 && f < 1)) t.fail("snapshot_fractions", "entries must lie in (0, 1)");
    std::sort(d.snapshot_fractions.begin(), d.snapshot_fractions.end());
    if (d.layers < 1) t.fail("layers", "must be >= 1");
    if (d.profile_bins < 1) t.fail("profile_bins", "must be >= 1");
    if (!(d.profile_band_m > 0)) t.fail("profile_band_m", "must be > 0 (m)");
    if (!(d.flow_rate_window_s > 0)) t.fail("flow_rate_window_s", "must be > 0 (s)");
    if (!(d.beverloo_C > 0)) t.fail("beverloo_C", "must be > 0");
    if (!(d.beverloo_k >= 0)) t.fail("beverloo_k", "must be >= 0");
    t.finish();
  }

  if (top.has("snapshots")) {
    Tab t = top.sub("snapshots");
    SnapshotSpec& sn = setup->snapshots;
    sn.interval_steps = positive_steps(t, "interval_steps", 0, true);
    sn.folder = t.str("folder", sn.folder);
    sn.layers = int(t.integer("layers", sn.layers));
    if (sn.layers < 1) t.fail("layers", "must be >= 1");
    inside_run_folder(t, "folder", sn.folder, false);
    t.finish();
  }
  rc.silo = setup;
}

void check_silo_setup(const Tab& top, const SceneSpec& s, const RunConfig& rc) {
  if (!rc.silo) return;
  const SiloSetup& S = *rc.silo;
  if (S.discharge.present) {
    double rmax = 0;
    for (const auto& p : s.particles) rmax = std::max(rmax, p.radius);
    const double need = S.geom.floor_y - S.discharge.removal_distance_m - 2.0 * rmax;
    if (!(s.lo[1] < need))
      top.fail("domain.lo",
               "must reach below the removal level: lo[1] = " + std::to_string(s.lo[1]) +
                   " m, but discharged particles are removed only at silo.floor_y - "
                   "discharge.removal_distance_m = " +
                   std::to_string(S.geom.floor_y - S.discharge.removal_distance_m) +
                   " m; give lo[1] < " + std::to_string(need) + " m");
    if (S.geom.shutter_wall == std::numeric_limits<size_t>::max() && S.discharge.open_at_s > 0)
      top.fail("discharge.open_at_s", "> 0 needs silo.shutter = true");
  }
}

}  // namespace granaria::io
