#include "io/config.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <optional>
#include <set>
#include <sstream>
#include <toml++/toml.h>

#include "engine/errors.hpp"
#include "engine/simulation.hpp"
#include "io/silo.hpp"
#include "io/random.hpp"
#include "io/toml_tab.hpp"
#include "physics/registry.hpp"
#include "physics/stability.hpp"

namespace granaria::io {
namespace {

// --set a.b.c=value: value parsed as a TOML value, else taken as a string.
void apply_override(toml::table& root, const std::string& spec) {
  const auto eq = spec.find('=');
  if (eq == std::string::npos || eq == 0)
    throw InputError("--set '" + spec + "': expected KEY=VALUE");
  const std::string path = spec.substr(0, eq), value = spec.substr(eq + 1);
  toml::table parsed;
  try {
    parsed = toml::parse("v = " + value);
  } catch (const toml::parse_error&) {
    parsed = toml::table{{"v", value}};
  }
  std::vector<std::string> parts;
  std::stringstream ss(path);
  for (std::string p; std::getline(ss, p, '.');) parts.push_back(p);
  toml::node* cur = &root;
  auto is_index = [](const std::string& q) {
    return !q.empty() && std::all_of(q.begin(), q.end(), [](char c) { return c >= '0' && c <= '9'; });
  };
  for (size_t i = 0; i + 1 < parts.size(); ++i) {
    const std::string& p = parts[i];
    if (auto* t = cur->as_table()) {
      if (!t->contains(p)) {
        if (is_index(parts[i + 1]))  // would become a table {"0" = ...}, reported as a bad type
          throw InputError("--set '" + spec + "': the config has no array '" + p + "' to index (no [[" + p +
                           "]] entries" + (p == "walls" ? "; a [silo]'s walls are set by silo.* keys)" : ")"));
        t->insert(p, toml::table{});
      }
      cur = t->get(p);
    } else if (auto* a = cur->as_array()) {
      char* end = nullptr;
      const long idx = std::strtol(p.c_str(), &end, 10);
      if (*end || idx < 0 || size_t(idx) >= a->size())
        throw InputError("--set '" + spec + "': '" + p + "' is not an index of that array");
      cur = a->get(size_t(idx));
    } else {
      throw InputError("--set '" + spec + "': '" + parts[i - 1] + "' is not a table");
    }
  }
  auto* leaf = cur->as_table();
  if (!leaf) throw InputError("--set '" + spec + "': parent is not a table");
  leaf->insert_or_assign(parts.back(), *parsed.get("v"));
  // [time] takes exactly one of dt and dt_fraction: setting one replaces the config's other.
  if (parts.size() == 2 && parts[0] == "time") {
    if (parts[1] == "dt") {
      leaf->erase("dt_fraction");
      if (!leaf->get("dt")->is_string()) leaf->erase("safety_fraction");  // only with dt = "auto"
    }
    if (parts[1] == "dt_fraction") leaf->erase("dt"), leaf->erase("safety_fraction");
  }
}

void check_material(Tab& m, physics::Material& mat) {
  if (!(mat.youngs_modulus > 0)) m.fail("youngs_modulus", "must be > 0 (Pa)");
  if (!(mat.poisson_ratio > -1 && mat.poisson_ratio < 0.5))
    m.fail("poisson_ratio", "must lie in (-1, 0.5)");
  if (!(mat.friction >= 0)) m.fail("friction", "must be >= 0");
  if (!(mat.surface_energy >= 0)) m.fail("surface_energy", "must be >= 0 (J/m^2)");
}

// Regular sites in the fill region, bottom layer first; classes shuffled over them, jittered
// inside each site's slack. Cannot overlap by construction.
void fill_particles(Tab& f, SceneSpec& s, RunConfig& rc, const std::vector<std::string>& mats) {
  const std::string mname = f.str("material");
  const auto it = std::find(mats.begin(), mats.end(), mname);
  if (it == mats.end()) f.fail("material", "names no [[materials]] entry: '" + mname + "'");
  const int mat = int(it - mats.begin());
  uint64_t rng = static_cast<uint64_t>(f.integer("seed", 1));
  const Vec3 lo = f.vec("region_lo"), hi = f.vec("region_hi");
  const double spacing = f.num("spacing", 1.02);
  const double jitter_v = f.num("velocity_jitter", 0.0);
  // "grid": regular sites (below); "deposit": sequential deposition (io/silo_fill.cpp)
  const std::string method = f.str("method", "grid");
  if (method != "grid" && method != "deposit")
    f.fail("method", "must be \"grid\" or \"deposit\", not \"" + method + "\"");
  if (!(spacing >= 1.0)) f.fail("spacing", "must be >= 1 (site pitch in largest diameters)");
  if (!(jitter_v >= 0)) f.fail("velocity_jitter", "must be >= 0 (m/s)");
  std::vector<double> diam;
  std::vector<int64_t> count;
  int64_t total = 0;
  for (auto& c : f.tables("classes")) {
    const double d = c.num("diameter");
    const int64_t n = c.integer("count");
    if (!(d > 0)) c.fail("diameter", "must be > 0 (m)");
    if (n < 0) c.fail("count", "must be >= 0");
    diam.push_back(d), count.push_back(n), total += n;
    c.finish();
  }
  if (diam.empty()) f.fail("classes", "needs at least one {diameter, count} entry");
  const double pitch = spacing * *std::max_element(diam.begin(), diam.end());
  long ns[3] = {1, 1, 1};
  for (int d = 0; d < s.dim; ++d) {
    if (!(hi[d] > lo[d])) f.fail("region_hi", "must exceed region_lo on every axis");
    ns[d] = static_cast<long>(std::floor((hi[d] - lo[d]) / pitch));
  }
  const int64_t sites = int64_t(ns[0]) * ns[1] * ns[2];
  if (method == "grid" && sites < total)
    f.fail("region_hi", "gives room for " + std::to_string(sites) + " particles at pitch " +
                            std::to_string(pitch) + " m, but the classes ask for " +
                            std::to_string(total));
  std::vector<int> cls;
  for (size_t c = 0; c < count.size(); ++c) cls.insert(cls.end(), size_t(count[c]), int(c));
  for (size_t k = cls.size(); k > 1; --k)  // Fisher-Yates with our own generator
    std::swap(cls[k - 1], cls[size_t(splitmix64(rng) % k)]);
  if (method == "deposit") {
    std::vector<double> radii;
    for (int c : cls) radii.push_back(0.5 * diam[size_t(c)]);
    const std::vector<Vec3> X = deposit_spheres(radii, lo, hi, s.dim, rng);
    for (size_t k = 0; k < X.size(); ++k) {
      ParticleSpec p;
      p.x = X[k];
      for (int d = 0; d < s.dim; ++d) p.v[d] = jitter_v * (2 * uniform01(rng) - 1);
      p.radius = radii[k];
      p.material = mat;
      p.group = cls[k];
      s.particles.push_back(p);
    }
  }
  for (int64_t k = 0; method == "grid" && k < total; ++k) {
    // bottom first: x fastest, then z, then y (height)
    const long ix = long(k % ns[0]);
    const long iz = s.dim == 3 ? long((k / ns[0]) % ns[2]) : 0;
    const long iy = s.dim == 3 ? long(k / (int64_t(ns[0]) * ns[2])) : long(k / ns[0]);
    const double r = 0.5 * diam[size_t(cls[size_t(k)])];
    const double slack = 0.5 * pitch - r;
    ParticleSpec p;
    const long idx[3] = {ix, iy, iz};
    for (int d = 0; d < 3; ++d) {
      if (d == 2 && s.dim == 2) {
        p.x[2] = 0;
        continue;
      }
      p.x[d] = lo[d] + (idx[d] + 0.5) * pitch + slack * (2 * uniform01(rng) - 1);
      p.v[d] = jitter_v * (2 * uniform01(rng) - 1);
    }
    p.radius = r;
    p.material = mat;
    p.group = cls[size_t(k)];
    s.particles.push_back(p);
  }
  for (double d : diam) {
    std::ostringstream o;
    o << d;
    rc.size_class_labels.push_back(o.str());
  }
  f.finish();
}

void explicit_particles(std::vector<Tab>& list, SceneSpec& s,
                        const std::vector<std::string>& mats) {
  for (auto& e : list) {
    ParticleSpec p;
    p.x = e.vec("position");
    p.v = e.vec("velocity", Vec3::Zero());
    p.w = e.vec("angular_velocity", Vec3::Zero());
    p.radius = e.num("radius");
    if (!(p.radius > 0)) e.fail("radius", "must be > 0 (m)");
    const std::string m = e.str("material");
    const auto it = std::find(mats.begin(), mats.end(), m);
    if (it == mats.end()) e.fail("material", "names no [[materials]] entry: '" + m + "'");
    p.material = int(it - mats.begin());
    p.group = int(e.integer("group", 0));
    e.finish();
    s.particles.push_back(p);
  }
}

RunConfig build(toml::table& root, const std::string& origin, const std::string& stem) {
  RunConfig rc;
  SceneSpec& s = rc.scene;
  Tab top(root, "", origin);

  Tab run = top.sub("run");
  rc.name = run.str("name", stem);
  s.dim = int(run.integer("dimension", 3));
  if (s.dim != 2 && s.dim != 3) run.fail("dimension", "must be 2 (quasi-2D) or 3");
  const int64_t steps = run.integer("steps");
  if (steps < 0) run.fail("steps", "must be >= 0");
  rc.steps = uint64_t(steps);
  rc.threads = int(run.integer("threads", 0));
  if (rc.threads < 0) run.fail("threads", "must be >= 0 (0 = all cores)");
  const int64_t per = run.integer("min_particles_per_thread", 450);
  if (per < 0) run.fail("min_particles_per_thread", "must be >= 0 (0 = always every thread)");
  s.min_particles_per_thread = size_t(per);
  rc.progress_interval_s = run.num("progress_interval_s", 5.0);
  if (!(rc.progress_interval_s > 0)) run.fail("progress_interval_s", "must be > 0 (s)");
  rc.output_dir = run.str("output_dir", "runs/" + rc.name);
  run.finish();

  Tab dom = top.sub("domain");
  s.lo = dom.vec("lo");
  s.hi = dom.vec("hi");
  for (int d = 0; d < s.dim; ++d)
    if (!(s.hi[d] > s.lo[d])) dom.fail("hi", "must exceed domain.lo on every axis");
  dom.finish();

  Tab phys = top.sub("physics");
  s.gravity = phys.vec("gravity", Vec3(0, -9.81, 0));
  phys.finish();

  Tab damp = top.sub("damping");
  const std::string dk = damp.str("kind", "mass_proportional");
  if (dk == "mass_proportional") s.damping_kind = DampingKind::MassProportional;
  else if (dk == "absolute") s.damping_kind = DampingKind::Absolute;
  else damp.fail("kind", "must be \"mass_proportional\" or \"absolute\", not \"" + dk + "\"");
  s.damping = damp.num("beta", 0.0);
  if (!(s.damping >= 0)) damp.fail("beta", "must be >= 0");
  damp.finish();

  Tab con = top.sub("contact");
  s.normal_law = con.str("normal", "hertz");
  s.tangential_law = con.str("tangential", "mindlin_noslip");
  if (!physics::dispatch_law(s.normal_law, s.tangential_law, [](auto) {}))
    throw InputError(origin + ": contact.normal = \"" + s.normal_law +
                     "\" with contact.tangential = \"" + s.tangential_law +
                     "\" is not a supported combination; supported (normal + tangential): " +
                     physics::supported_law_list());
  s.neighbour_skin_fraction = con.num("neighbour_skin_fraction", 0.2);
  if (!(s.neighbour_skin_fraction >= 0 && s.neighbour_skin_fraction <= 10))
    con.fail("neighbour_skin_fraction", "must be from 0 to 10 (fraction of the smallest radius)");
  con.finish();

  std::vector<std::string> mat_names;
  auto mats = top.tables("materials");
  if (mats.empty()) top.fail("materials", "needs at least one [[materials]] entry");
  std::vector<bool> density_given;
  for (auto& m : mats) {
    physics::Material mat;
    mat.name = m.str("name");
    if (std::find(mat_names.begin(), mat_names.end(), mat.name) != mat_names.end())
      m.fail("name", "repeats material '" + mat.name + "'");
    density_given.push_back(m.has("density"));
    mat.density = density_given.back() ? m.num("density") : 0.0;
    if (density_given.back() && !(mat.density > 0)) m.fail("density", "must be > 0 (kg/m^3)");
    mat.youngs_modulus = m.num("youngs_modulus");
    mat.poisson_ratio = m.num("poisson_ratio");
    mat.friction = m.num("friction");
    mat.surface_energy = m.num("surface_energy", 0.0);
    mat.restitution = m.num("restitution", 1.0);
    if (!(mat.restitution > 0 && mat.restitution <= 1)) m.fail("restitution", "must lie in (0, 1]");
    check_material(m, mat);
    m.finish();
    mat_names.push_back(mat.name);
    s.materials.push_back(mat);
  }

  for (auto& w : top.tables("walls")) {
    WallSpec ws;
    ws.name = w.str("name", w.path());
    const std::string type = w.str("type");
    if (type == "plane") {
      ws.kind = WallSpec::Kind::Plane;
      ws.point = w.vec("point");
      ws.normal = w.vec("normal");
      if (!(ws.normal.norm() > 0)) w.fail("normal", "must be a non-zero vector");
      ws.normal.normalize();
    } else if (type == "plate") {
      ws.kind = WallSpec::Kind::Plate;
      ws.point = w.vec("center");
      ws.axis_u = w.vec("axis_u");
      ws.half_u = w.num("half_u");
      ws.axis_v = w.vec("axis_v", Vec3::UnitZ());
      ws.half_v = w.num("half_v", s.dim == 2 ? INFINITY : -1.0);
      if (!(ws.axis_u.norm() > 0)) w.fail("axis_u", "must be a non-zero vector");
      ws.axis_u.normalize();
      ws.axis_v -= ws.axis_v.dot(ws.axis_u) * ws.axis_u;
      if (!(ws.axis_v.norm() > 0)) w.fail("axis_v", "must not be parallel to axis_u");
      ws.axis_v.normalize();
      if (!(ws.half_u > 0)) w.fail("half_u", "must be > 0 (m)");
      if (!(ws.half_v > 0)) w.fail("half_v", s.dim == 3 ? "is required and must be > 0 (m) in 3D" : "must be > 0 (m)");
    } else {
      w.fail("type", "must be \"plane\" or \"plate\", not \"" + type + "\"");
    }
    const std::string m = w.str("material");
    const auto it = std::find(mat_names.begin(), mat_names.end(), m);
    if (it == mat_names.end()) w.fail("material", "names no [[materials]] entry: '" + m + "'");
    ws.material = int(it - mat_names.begin());
    ws.enabled = w.boolean("enabled", true);
    if (w.has("surface_energy")) {
      ws.surface_energy = w.num("surface_energy");
      if (!(ws.surface_energy >= 0)) w.fail("surface_energy", "must be >= 0 (J/m^2)");
    }
    w.finish();
    s.walls.push_back(ws);
  }
  parse_silo_sections(top, s, rc, mat_names);  // [silo] walls, [settle], [discharge], [snapshots]

  Tab stab = top.sub("stability");
  s.max_overlap_fraction = stab.num("max_overlap_fraction", 0.1);
  if (!(s.max_overlap_fraction > 0)) stab.fail("max_overlap_fraction", "must be > 0");
  s.max_energy_gain_fraction = stab.num("max_energy_gain_fraction", 0.05);
  if (!(s.max_energy_gain_fraction >= 0))
    stab.fail("max_energy_gain_fraction", "must be >= 0 (0 disables the energy guard)");
  const int64_t eci = stab.integer("energy_check_interval_steps", 100);
  if (eci < 1) stab.fail("energy_check_interval_steps", "must be >= 1");
  s.energy_check_interval = uint64_t(eci);
  const int64_t ecw = stab.integer("energy_check_window", 10);
  if (ecw < 2 || ecw > 10000) stab.fail("energy_check_window", "must be from 2 to 10000");
  s.energy_check_window = int(ecw);
  stab.finish();

  Tab parts = top.sub("particles");
  // A saved packing has settled overlaps: 5% of the smaller radius by default.
  s.overlap_tolerance = parts.num("overlap_tolerance", parts.has("from_packing") ? 0.05 : 1e-3);
  if (!(s.overlap_tolerance >= 0)) parts.fail("overlap_tolerance", "must be >= 0");
  if (parts.has("fill")) {
    Tab f = parts.sub("fill");
    fill_particles(f, s, rc, mat_names);
  }
  if (parts.has("from_packing")) {  // a saved packing (io/silo.hpp); contacts at the start
    // A relative path is tried from the working folder, then from the config's folder; the
    // resolved config records the absolute path, so a run folder's config.toml finds it too.
    std::string path = parts.str("from_packing");
    if (!path.empty() && std::filesystem::path(path).is_relative() && !std::filesystem::exists(path)) {
      const auto beside = std::filesystem::path(origin).parent_path() / path;
      if (std::filesystem::exists(beside)) path = beside.string();
    }
    if (std::filesystem::exists(path)) {
      path = std::filesystem::absolute(path).lexically_normal().string();
      parts.table().insert_or_assign("from_packing", path);
    }
    const std::string m = parts.str("packing_material");
    const auto it = std::find(mat_names.begin(), mat_names.end(), m);
    if (it == mat_names.end())
      parts.fail("packing_material", "names no [[materials]] entry: '" + m + "'");
    Packing pk;
    try {
      pk = load_packing(path);
    } catch (const InputError& e) {
      parts.fail("from_packing", std::string("cannot be read: ") + e.what());
    }
    if (pk.dim != s.dim)
      parts.fail("from_packing", "is a " + std::to_string(pk.dim) + "D packing, run.dimension is " +
                                     std::to_string(s.dim));
    for (size_t k = 0; k < pk.id.size(); ++k) {
      ParticleSpec p;
      p.x = Vec3(pk.x[k], pk.y[k], pk.z[k]);
      p.v = Vec3(pk.vx[k], pk.vy[k], pk.vz[k]);
      p.w = Vec3(pk.wx[k], pk.wy[k], pk.wz[k]);
      p.radius = pk.radius[k];
      p.material = int(it - mat_names.begin());
      p.group = pk.group[k];
      s.particles.push_back(p);
    }
    rc.silo->packing_path = path;
  }
  auto ex = parts.tables("explicit");
  explicit_particles(ex, s, mat_names);
  if (s.particles.empty()) parts.fail("fill", "or particles.explicit must create at least one particle");
  for (const auto& p : s.particles)
    if (!density_given[size_t(p.material)])
      throw InputError(origin + ": key 'materials[" + std::to_string(p.material) +
                       "].density' is required: particles use material '" +
                       s.materials[size_t(p.material)].name + "'");
  parts.finish();
  check_silo_setup(top, s, rc);

  rc.rayleigh_dt = rayleigh_time_step(s);
  Tab time = top.sub("time");
  const bool has_dt = time.has("dt"), has_frac = time.has("dt_fraction");
  if (has_dt == has_frac) time.fail("dt", "or time.dt_fraction: give exactly one of the two");
  const bool above_ok = time.boolean("allow_above_rayleigh", false);
  const bool auto_dt = has_dt && root["time"]["dt"].is_string();
  if (auto_dt) {  // dt = "auto": safety_fraction x dt_R (docs/stability.md)
    const std::string v = time.str("dt");
    if (v != "auto") time.fail("dt", "must be a number (s) or \"auto\", not \"" + v + "\"");
    const double sf = time.num("safety_fraction", 0.2);
    if (!(sf > 0) || !std::isfinite(sf)) time.fail("safety_fraction", "must be > 0");
    s.dt = sf * rc.rayleigh_dt;
  } else if (time.has("safety_fraction")) {
    time.fail("safety_fraction", "is used only with time.dt = \"auto\"");
  }
  if (has_dt && !auto_dt) {
    s.dt = time.num("dt");
    if (!(s.dt > 0) || !std::isfinite(s.dt)) time.fail("dt", "must be > 0 (s)");
  } else if (!has_dt) {
    const double f = time.num("dt_fraction");
    if (!(f > 0) || !std::isfinite(f)) time.fail("dt_fraction", "must be > 0");
    s.dt = f * rc.rayleigh_dt;
  }
  rc.dt_fraction = s.dt / rc.rayleigh_dt;
  // 1e-4 slack: the Rayleigh constants (0.1631, 0.8766) carry 4 digits; the paper's own
  // HARD step is 1.00002 dt_R (seed-digest.md, Table 3).
  if (rc.dt_fraction > 1.0 + 1e-4 && !above_ok) {
    std::ostringstream m;
    m << "is " << s.dt << " s = " << rc.dt_fraction << " x the Rayleigh critical step "
      << rc.rayleigh_dt << " s; set time.allow_above_rayleigh = true to run it anyway";
    time.fail(has_dt ? (auto_dt ? "safety_fraction" : "dt") : "dt_fraction", m.str());
  }
  // Above the largest stable fraction measured for this law (physics/stability.hpp): warn.
  double min_e = INFINITY;  // softest particle material
  for (const auto& p : s.particles) min_e = std::min(min_e, s.materials[size_t(p.material)].youngs_modulus);
  const double stable = physics::measured_stable_fraction(s.normal_law, s.tangential_law, min_e);
  if (stable > 0 && rc.dt_fraction > stable) {
    std::ostringstream m;
    m << "time step " << s.dt << " s = " << rc.dt_fraction << " x the Rayleigh step exceeds "
      << stable << " x, the largest stable fraction measured for contact law '"
      << s.normal_law << " + " << s.tangential_law
      << "' (docs/stability.md): the run may blow up or gain energy";
    rc.warnings.push_back(m.str());
  }
  time.finish();

  Tab ck = top.sub("checkpoint");  // restart checkpoints (docs/checkpoint-format.md)
  const int64_t ck_steps = ck.integer("every_steps", 0);
  if (ck_steps < 0) ck.fail("every_steps", "must be >= 0 (0 = no step cadence)");
  rc.checkpoint.every_steps = uint64_t(ck_steps);
  rc.checkpoint.every_wall_seconds = ck.num("every_wall_seconds", 600.0);
  if (!(rc.checkpoint.every_wall_seconds >= 0) || !std::isfinite(rc.checkpoint.every_wall_seconds))
    ck.fail("every_wall_seconds", "must be >= 0 (s; 0 = no wall-time cadence)");
  const int64_t ck_keep = ck.integer("keep", 3);
  if (ck_keep < 1 || ck_keep > 1000000) ck.fail("keep", "must be >= 1");
  rc.checkpoint.keep = int(ck_keep);
  ck.finish();

  top.finish();
  // Geometric checks (domain, overlaps) through the engine, reported against the config.
  try {
    (void)make_simulation(s);
  } catch (const InputError& e) {
    throw InputError(origin + ": particles: " + e.what());
  }
  std::ostringstream out;
  out << root;
  rc.resolved_toml = out.str() + "\n";
  return rc;
}

RunConfig load_table(toml::table& root, const std::string& origin, const std::string& stem,
                     const std::vector<std::string>& overrides) {
  for (const auto& o : overrides) {
    try {
      apply_override(root, o);
    } catch (const InputError& e) {
      throw InputError(origin + ": " + e.what());  // the config the override was for
    }
  }
  return build(root, origin, stem);
}

}  // namespace

RunConfig load_config(const std::filesystem::path& file, const std::vector<std::string>& overrides) {
  if (std::filesystem::is_directory(file))
    throw InputError(file.string() + ": is a folder, not a config file (granaria resume takes a run folder)");
  std::ifstream in(file);
  if (!in) throw InputError(file.string() + ": cannot open config file: " + std::strerror(errno));
  std::stringstream ss;
  ss << in.rdbuf();
  RunConfig rc = load_config_text(ss.str(), file.string(), overrides);
  rc.source = file;
  return rc;
}

RunConfig load_config_text(const std::string& text, const std::string& origin,
                           const std::vector<std::string>& overrides) {
  toml::table root;
  try {
    root = toml::parse(text, origin);
  } catch (const toml::parse_error& e) {
    std::ostringstream m;
    m << origin << ":" << e.source().begin.line << ":" << e.source().begin.column
      << ": TOML syntax error: " << e.description();
    throw InputError(m.str());
  }
  const std::string stem = std::filesystem::path(origin).stem().string();
  return load_table(root, origin, stem, overrides);
}

}  // namespace granaria::io
