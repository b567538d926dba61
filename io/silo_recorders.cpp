// The silo's recorders (io/silo.hpp): packing import, settling, discharge (removal, discharge
// curve, tracked particles and free fall, layered snapshots and velocity profiles, summary),
// periodic HDF5 + XDMF snapshots. Every recorder's state is in state(): a resumed run writes
// the same files and summary as a straight one.
#include <hdf5.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "engine/errors.hpp"
#include "io/config.hpp"
#include "io/recorder.hpp"
#include "io/runner.hpp"
#include "io/silo.hpp"
#include "io/silo_h5.hpp"

namespace fs = std::filesystem;

namespace granaria::io {
namespace {

const double kNaN = std::numeric_limits<double>::quiet_NaN();

std::string fmt_g(double v) {
  std::ostringstream o;
  o.precision(10);
  o << v;
  return o.str();
}

const std::vector<double>* find(const std::vector<NamedArray>& s, const std::string& n) {
  for (const auto& a : s)
    if (a.name == n) return &a.values;
  return nullptr;
}
std::vector<double> get(const std::vector<NamedArray>& s, const std::string& n) {
  const auto* v = find(s, n);
  return v ? *v : std::vector<double>{};
}
double get1(const std::vector<NamedArray>& s, const std::string& n, double def = 0) {
  const auto* v = find(s, n);
  return v && !v->empty() ? (*v)[0] : def;
}

uint32_t max_id(const ParticleStore& P) {
  uint32_t m = 0;
  for (uint32_t i : P.id) m = std::max(m, i);
  return m;
}

// Layer of each particle by id from its height above `floor` over a bed of height H.
std::vector<double> layers_by_id(const ParticleStore& P, double floor, double H, int layers) {
  std::vector<double> L(P.size() ? size_t(max_id(P)) + 1 : 0, -1.0);
  for (size_t k = 0; k < P.size(); ++k) {
    const double f = H > 0 ? (P.y[k] - floor) / H : 0.0;
    L[P.id[k]] = double(std::clamp<long>(long(std::floor(f * layers)), 0, layers - 1));
  }
  return L;
}

// One particle snapshot, HDF5: position (n,3), velocity (n,3), radius, id, class (= group+1),
// layer (-1 when unknown); attributes time, step.
void write_snapshot_h5(const std::string& path, const Simulation& sim,
                       const std::vector<double>& layer_by_id) {
  const ParticleStore& P = sim.particles();
  const size_t n = P.size();
  std::vector<double> pos(3 * n), vel(3 * n);
  std::vector<int32_t> cls(n), layer(n);
  for (size_t k = 0; k < n; ++k) {
    pos[3 * k] = P.x[k], pos[3 * k + 1] = P.y[k], pos[3 * k + 2] = P.z[k];
    vel[3 * k] = P.vx[k], vel[3 * k + 1] = P.vy[k], vel[3 * k + 2] = P.vz[k];
    cls[k] = P.group[k] + 1;
    layer[k] = P.id[k] < layer_by_id.size() ? int32_t(layer_by_id[P.id[k]]) : -1;
  }
  const std::string tmp = path + ".tmp";
  h5::MemoryFile f;
  h5::attr_num(f, "time", sim.time());
  h5::attr_num(f, "step", double(sim.step()));
  h5::write(f, "position", pos.data(), n, 3);
  h5::write(f, "velocity", vel.data(), n, 3);
  h5::write(f, "radius", P.radius.data(), n, 1);
  h5::write(f, "id", P.id.data(), n, 1);
  h5::write(f, "class", cls.data(), n, 1);
  h5::write(f, "layer", layer.data(), n, 1);
  const h5::Image img = f.image();
  try {
    h5::write_image(tmp, "", img);
  } catch (const std::runtime_error& e) {
    throw std::runtime_error(std::string("snapshot: ") + e.what());  // I/O: exit 1
  }
  fs::rename(tmp, path);
}

struct SnapEntry {
  std::string file;  // relative to the XDMF file
  double time;
  size_t n;
};

// XDMF 3 temporal collection of polyvertex grids pointing into the snapshot files.
void write_xdmf(const std::string& path, const std::vector<SnapEntry>& E) {
  std::ostringstream o;
  o << "<?xml version=\"1.0\" ?>\n<!DOCTYPE Xdmf SYSTEM \"Xdmf.dtd\" []>\n"
    << "<Xdmf Version=\"3.0\">\n <Domain>\n"
    << "  <Grid Name=\"particles\" GridType=\"Collection\" CollectionType=\"Temporal\">\n";
  for (const auto& e : E) {
    const std::string n = std::to_string(e.n);
    auto item = [&](const std::string& ds, const std::string& dims, const char* type, int prec) {
      return "<DataItem Dimensions=\"" + dims + "\" NumberType=\"" + type + "\" Precision=\"" +
             std::to_string(prec) + "\" Format=\"HDF\">" + e.file + ":/" + ds + "</DataItem>";
    };
    o << "   <Grid Name=\"" << fs::path(e.file).stem().string() << "\" GridType=\"Uniform\">\n"
      << "    <Time Value=\"" << fmt_g(e.time) << "\"/>\n"
      << "    <Topology TopologyType=\"Polyvertex\" NumberOfElements=\"" << n
      << "\" NodesPerElement=\"1\"/>\n"
      << "    <Geometry GeometryType=\"XYZ\">" << item("position", n + " 3", "Float", 8)
      << "</Geometry>\n"
      << "    <Attribute Name=\"velocity\" AttributeType=\"Vector\" Center=\"Node\">"
      << item("velocity", n + " 3", "Float", 8) << "</Attribute>\n"
      << "    <Attribute Name=\"radius\" AttributeType=\"Scalar\" Center=\"Node\">"
      << item("radius", n, "Float", 8) << "</Attribute>\n"
      << "    <Attribute Name=\"id\" AttributeType=\"Scalar\" Center=\"Node\">"
      << item("id", n, "UInt", 4) << "</Attribute>\n"
      << "    <Attribute Name=\"class\" AttributeType=\"Scalar\" Center=\"Node\">"
      << item("class", n, "Int", 4) << "</Attribute>\n"
      << "    <Attribute Name=\"layer\" AttributeType=\"Scalar\" Center=\"Node\">"
      << item("layer", n, "Int", 4) << "</Attribute>\n"
      << "   </Grid>\n";
  }
  o << "  </Grid>\n </Domain>\n</Xdmf>\n";
  write_file_atomic(path, o.str());
}

// ---- packing import ---------------------------------------------------------------------
class PackingLoader final : public Recorder {
 public:
  explicit PackingLoader(std::string path) : path_(std::move(path)) {}
  std::string name() const override { return "packing"; }
  void on_start(Simulation& sim) override {
    const Packing p = load_packing(path_);
    if (p.id.size() != sim.particles().size())
      throw InputError("packing '" + path_ + "' holds " + std::to_string(p.id.size()) +
                       " particles, the scene " + std::to_string(sim.particles().size()));
    defaulted_ = import_packing_contacts(sim, p);
    law_ = p.contact_law;
    pairs_ = p.pairs.a.size(), walls_ = p.walls.a.size();
  }
  void on_finish(Simulation&, JsonObject& j) override {
    j.str("packing_file", path_);
    if (!law_.empty()) {
      j.str("packing_contact_law", law_)
          .integer("packing_pair_contacts", int64_t(pairs_))
          .integer("packing_wall_contacts", int64_t(walls_))
          .str("packing_columns_defaulted", defaulted());
    }
  }
  // What the import found, so that a resumed run's summary reports it too (the strings as
  // their bytes; a checkpoint written before session 31 has none: the keys are then left out).
  std::vector<NamedArray> state() const override {
    auto bytes = [](const std::string& t) { return std::vector<double>(t.begin(), t.end()); };
    return {{"packing.contacts", "pairs,walls", {double(pairs_), double(walls_)}},
            {"packing.law", "bytes", bytes(law_)},
            {"packing.columns_defaulted", "bytes", bytes(defaulted())}};
  }
  void restore(const std::vector<NamedArray>& arrays) override {
    auto text = [](const std::vector<double>& v) {
      std::string t;
      for (double c : v) t.push_back(char(int(c)));
      return t;
    };
    for (const auto& a : arrays) {
      if (a.name == "packing.contacts" && a.values.size() == 2) pairs_ = size_t(a.values[0]), walls_ = size_t(a.values[1]);
      if (a.name == "packing.law") law_ = text(a.values);
      if (a.name == "packing.columns_defaulted") {
        defaulted_.clear();
        std::stringstream ss(text(a.values));
        for (std::string c; std::getline(ss, c, ',');)
          if (const size_t at = c.find_first_not_of(' '); at != std::string::npos) defaulted_.push_back(c.substr(at));
      }
    }
  }

 private:
  std::string defaulted() const {
    std::string d;
    for (const auto& c : defaulted_) d += (d.empty() ? "" : ", ") + c;
    return d;
  }
  std::string path_, law_;
  std::vector<std::string> defaulted_;
  size_t pairs_ = 0, walls_ = 0;
};

// ---- settling ---------------------------------------------------------------------------
class SettleRecorder final : public Recorder {
 public:
  SettleRecorder(const RunConfig& rc, std::string dir) : rc_(rc), dir_(std::move(dir)) {}
  std::string name() const override { return "settle"; }
  std::string stop_reason() const override { return "settled"; }
  bool ended() const override { return settled_; }
  bool on_step(Simulation& sim) override {
    const auto& S = rc_.silo->settle;
    if (sim.step() % S.check_interval_steps != 0 || sim.time() < S.min_time_s) return true;
    const size_t n = sim.particles().size();
    ke_ = n ? sim.kinetic_energy() / double(n) : 0.0;
    hist_.push_back(sim.time()), hist_.push_back(ke_);
    if (ke_ < S.ke_per_particle_J) {
      settled_ = true;
      return false;
    }
    return true;
  }
  void on_finish(Simulation& sim, JsonObject& j) override {
    const auto& G = rc_.silo->geom;
    const auto& P = sim.particles();
    const double floor = G.present ? G.floor_y : rc_.scene.lo[1];
    const double x0 = G.present ? G.center_x - 0.5 * G.width : rc_.scene.lo[0];
    const double x1 = G.present ? G.center_x + 0.5 * G.width : rc_.scene.hi[0];
    const double H = bed_height(P, floor, x0, x1);
    double top = 0;
    for (size_t k = 0; k < P.size(); ++k) top = std::max(top, P.y[k] + P.radius[k] - floor);
    const std::string file = (fs::path(dir_) / rc_.silo->settle.packing_file).string();
    // Both files tried, and the keys given, before a failure is thrown.
    std::string failed;
    collect_failure(failed, [&] {
      fs::create_directories(fs::path(file).parent_path());  // packing_file may name a sub-folder
      save_packing(file, sim, H);
    });
    const size_t n = P.size();
    std::ostringstream o;
    o.precision(8);
    o << "time_s,ke_per_particle_J\n";
    for (size_t k = 0; k + 1 < hist_.size(); k += 2) o << hist_[k] << ',' << hist_[k + 1] << '\n';
    collect_failure(failed, [&] { write_file_atomic((fs::path(dir_) / "settle.csv").string(), o.str()); });
    j.boolean("settled", settled_)
        .num("settle_ke_threshold_J_per_particle", rc_.silo->settle.ke_per_particle_J)
        .num("ke_per_particle_J", n ? sim.kinetic_energy() / double(n) : 0.0)
        .num("settle_time_s", sim.time())
        .num("settled_bed_height_m", H)
        .num("settled_bed_top_m", top)
        .num("paper_bed_height_m", 0.068)
        .num("bed_height_ratio_to_paper", H / 0.068)
        .str("packing_file", file);
    if (!failed.empty()) throw std::runtime_error(failed);
  }
  std::vector<NamedArray> state() const override {
    return {{"settle.settled", "1", {settled_ ? 1.0 : 0.0}}, {"settle.ke", "J", {ke_}},
            {"settle.history", "s,J", hist_}};
  }
  void restore(const std::vector<NamedArray>& s) override {
    settled_ = get1(s, "settle.settled") != 0, ke_ = get1(s, "settle.ke");
    hist_ = get(s, "settle.history");
  }

 private:
  const RunConfig& rc_;
  std::string dir_;
  bool settled_ = false;
  double ke_ = 0;
  std::vector<double> hist_;  // (time, KE per particle) at every check
};

// ---- discharge --------------------------------------------------------------------------
class DischargeRecorder final : public Recorder {
 public:
  DischargeRecorder(const RunConfig& rc, std::string dir)
      : rc_(rc), D_(rc.silo->discharge), G_(rc.silo->geom), dir_(std::move(dir)) {}
  std::string name() const override { return "discharge"; }
  std::string stop_reason() const override { return reason_; }
  bool ended() const override { return reason_ != "completed"; }

  void on_start(Simulation& sim) override {
    if (D_.open_at_s <= sim.time()) open(sim);
  }

  bool on_step(Simulation& sim) override {
    if (!opened_) {
      if (sim.time() + 0.5 * sim.dt() < t_open_target()) return true;
      open(sim);
    }
    const double t = sim.time() - t_open_;
    // 1. removal
    const ParticleStore& P = sim.particles();  // read only: particles_mut() would drop the
                                               // engine's store link and cell cache every step
    const double ycut = G_.floor_y - D_.removal_distance_m;
    // Every step: the engine's bound (from its integration) spares a scan of the store.
    bool any = false;
    if (sim.position_lower_bound(1) < ycut)
      for (size_t k = 0; k < P.size() && !any; ++k) any = P.y[k] < ycut;
    if (any) {
      std::vector<char> keep(P.size(), 1);
      for (size_t k = 0; k < P.size(); ++k) {
        if (!(P.y[k] < ycut)) continue;
        keep[k] = 0;
        const int c = class_of(P.mass[k], P.radius[k]);
        rem_id_.push_back(P.id[k]);
        rem_t_.push_back(t);
        rem_cls_.push_back(c);
        ++count_[size_t(c)];
      }
      sim.remove_particles(keep);
      last_discharge_ = t;
      discharged_mass_ = mass_now();
    }
    // 2. tracked particles
    if ((sim.step() - step_open_) % D_.tracked_interval_steps == 0) sample_tracked(sim, t);
    // 3. snapshots and profiles at the requested fractions
    while (next_frac_ < D_.snapshot_fractions.size() &&
           discharged_mass_ >= D_.snapshot_fractions[next_frac_] * m0_) {
      fraction_snapshot(sim, D_.snapshot_fractions[next_frac_], t);
      ++next_frac_;
    }
    // 4. end
    const size_t n = sim.particles().size();
    if (n == 0 || (D_.end_fraction < 1 && discharged_mass_ >= D_.end_fraction * m0_)) {
      reason_ = "empty";
      return false;
    }
    if (t >= D_.time_limit_s - 0.5 * sim.dt()) {
      reason_ = "time_limit";
      return false;
    }
    if (t - last_discharge_ >= D_.jam_time_s) {
      reason_ = "jammed";
      return false;
    }
    return true;
  }

  void on_finish(Simulation& sim, JsonObject& j) override {
    if (!opened_) {
      j.boolean("orifice_opened", false);
      return;
    }
    close_free_fall_runs();
    const std::string failed = write_outputs();  // every file tried; thrown after the keys
    // discharge curve in mass
    const size_t nc = cls_mass_.size();
    std::vector<int64_t> cnt(nc, 0);
    std::vector<double> T, M, V;
    T.push_back(0), M.push_back(0), V.push_back(0);
    for (size_t k = 0; k < rem_id_.size(); ++k) {
      ++cnt[size_t(rem_cls_[k])];
      if (k + 1 < rem_id_.size() && rem_t_[k + 1] == rem_t_[k]) continue;
      T.push_back(rem_t_[k]), M.push_back(sum(cnt, cls_mass_)), V.push_back(sum(cnt, cls_vol_));
    }
    auto t_at = [&](double f) {
      for (size_t k = 0; k < M.size(); ++k)
        if (M[k] >= f * m0_) return T[k];
      return kNaN;
    };
    auto m_at = [&](const std::vector<double>& Y, double tq) {
      double y = 0;
      for (size_t k = 0; k < T.size() && T[k] <= tq; ++k) y = Y[k];
      return y;
    };
    const double t20 = t_at(0.2), t80 = t_at(0.8);
    const double dt = sim.dt();
    // "empty": every particle removed, or (end_fraction < 1) that fraction of the mass
    const bool all = rem_id_.size() == n0_;
    const double t_empty = all ? T.back() : D_.end_fraction < 1 ? t_at(D_.end_fraction) : kNaN;
    const bool empty = std::isfinite(t_empty);
    const double rate_kg = (m_at(M, t80) - m_at(M, t20)) / (t80 - t20);
    const double rate_m3 = (m_at(V, t80) - m_at(V, t20)) / (t80 - t20);
    // 2D Beverloo: W = C rho_A sqrt(g) (b - k d)^(3/2), rho_A = bed mass / (B H0) (kg/m^2),
    // d = number-mean diameter.
    const double rhoA = m0_ / (G_.width * H0_);
    const double g = std::abs(rc_.scene.gravity[1]);
    const double bk = G_.orifice_width - D_.beverloo_k * dmean_;
    double bev = D_.beverloo_C * rhoA * std::sqrt(g) * std::pow(std::max(bk, 0.0), 1.5);
    if (rc_.scene.dim == 3) bev *= G_.depth / dmean_;  // slot: per layer of depth d, times layers
    std::string classes = "[";
    for (size_t c = 0; c < group_diam_.size(); ++c)
      classes += std::string(c ? ", " : "") + "{\"class\": " + std::to_string(c + 1) +
                 ", \"diameter_m\": " + json_number(group_diam_[c]) +
                 ", \"count\": " + std::to_string(group_count_[c]) + "}";
    classes += "]";
    j.integer("initial_particle_count", int64_t(n0_))
        .raw("size_classes", classes)
        .num("initial_mass_kg", m0_)
        .num("discharged_mass_kg", discharged_mass_)
        .integer("discharged_count", int64_t(rem_id_.size()))
        .num("orifice_open_time_s", t_open_)
        .num("settled_bed_height_m", H0_)
        .num("paper_bed_height_m", 0.068)
        .num("t_25", t_at(0.25))
        .num("t_50", t_at(0.5))
        .num("t_75", t_at(0.75))
        .num("t_95", t_at(0.95))
        .num("t_empty", t_empty)
        .num("empty_fraction", D_.end_fraction)
        .raw("cycles_to_empty", empty ? std::to_string(std::llround(t_empty / dt)) : "null")
        .num("mean_flow_rate_kg_per_s", rate_kg)
        .num("mean_flow_rate_m3_per_s", rate_m3)
        .num("beverloo_C", D_.beverloo_C)
        .num("beverloo_k", D_.beverloo_k)
        .num("beverloo_mean_diameter_m", dmean_)
        .num("beverloo_areal_density_kg_per_m2", rhoA)
        .num("beverloo_prediction_kg_per_s", bev)
        .num("flow_rate_to_beverloo_ratio", rate_kg / bev)
        .integer("free_fall_events", int64_t(ff_in_silo_))
        .integer("free_fall_events_below_floor", int64_t(ff_below_))
        .str("tracked_ids", std::to_string(tracked_[0]) + " " + std::to_string(tracked_[1]) +
                                " " + std::to_string(tracked_[2]));
    if (!failed.empty()) throw std::runtime_error(failed);
  }

  std::vector<NamedArray> state() const override {
    std::vector<NamedArray> s;
    auto d = [](const auto& v) { return std::vector<double>(v.begin(), v.end()); };
    s.push_back({"discharge.scalars", "-",
                 {opened_ ? 1.0 : 0.0, t_open_, double(step_open_), m0_, double(n0_), H0_,
                  dmean_, last_discharge_, discharged_mass_, double(next_frac_),
                  double(ff_in_silo_), double(ff_below_)}});
    s.push_back({"discharge.reason_code", "-", {reason_code()}});
    s.push_back({"discharge.cls_mass", "kg", cls_mass_});
    s.push_back({"discharge.cls_vol", "m^3", cls_vol_});
    s.push_back({"discharge.cls_radius", "m", cls_r_});
    s.push_back({"discharge.count", "1", d(count_)});
    s.push_back({"discharge.group_diam", "m", group_diam_});
    s.push_back({"discharge.group_count", "1", d(group_count_)});
    s.push_back({"discharge.rem_id", "1", d(rem_id_)});
    s.push_back({"discharge.rem_t", "s", rem_t_});
    s.push_back({"discharge.rem_cls", "1", d(rem_cls_)});
    s.push_back({"discharge.layer", "1", layer_});
    s.push_back({"discharge.rem_group_of_cls", "1", d(cls_group_)});
    s.push_back({"discharge.tracked", "1", d(std::vector<double>(tracked_, tracked_ + 3))});
    s.push_back({"discharge.tr_rows", "-", tr_rows_});
    s.push_back({"discharge.ff_state", "-", d(ff_state())});
    s.push_back({"discharge.ff_events", "-", ff_events_});
    return s;
  }
  void restore(const std::vector<NamedArray>& s) override {
    const auto sc = get(s, "discharge.scalars");
    if (sc.size() == 12) {
      opened_ = sc[0] != 0, t_open_ = sc[1], step_open_ = uint64_t(sc[2]), m0_ = sc[3];
      n0_ = size_t(sc[4]), H0_ = sc[5], dmean_ = sc[6], last_discharge_ = sc[7];
      discharged_mass_ = sc[8], next_frac_ = size_t(sc[9]);
      ff_in_silo_ = size_t(sc[10]), ff_below_ = size_t(sc[11]);
    }
    cls_mass_ = get(s, "discharge.cls_mass"), cls_vol_ = get(s, "discharge.cls_vol");
    cls_r_ = get(s, "discharge.cls_radius");
    auto to_i = [](const std::vector<double>& v, auto& out) {
      out.assign(v.size(), {});
      for (size_t k = 0; k < v.size(); ++k) out[k] = static_cast<std::decay_t<decltype(out[0])>>(v[k]);
    };
    to_i(get(s, "discharge.count"), count_);
    group_diam_ = get(s, "discharge.group_diam");
    to_i(get(s, "discharge.group_count"), group_count_);
    to_i(get(s, "discharge.rem_id"), rem_id_);
    rem_t_ = get(s, "discharge.rem_t");
    to_i(get(s, "discharge.rem_cls"), rem_cls_);
    layer_ = get(s, "discharge.layer");
    to_i(get(s, "discharge.rem_group_of_cls"), cls_group_);
    const auto tr = get(s, "discharge.tracked");
    for (size_t k = 0; k < 3 && k < tr.size(); ++k) tracked_[k] = int64_t(tr[k]);
    tr_rows_ = get(s, "discharge.tr_rows");
    const auto fs_ = get(s, "discharge.ff_state");
    for (size_t k = 0; k < 3 && 4 * k + 3 < fs_.size(); ++k)
      ff_[k] = {fs_[4 * k], fs_[4 * k + 1], fs_[4 * k + 2], fs_[4 * k + 3] != 0};
    ff_events_ = get(s, "discharge.ff_events");
    const double rc = get1(s, "discharge.reason_code", 0);
    reason_ = rc == 1 ? "empty" : rc == 2 ? "time_limit" : rc == 3 ? "jammed" : "completed";
  }

 private:
  static constexpr size_t kTrRow = 16;  // time + 3 x (id, x, y, vx, vy)
  struct FreeFall {
    double t_start = kNaN, t_prev = kNaN, vy_prev = kNaN;
    bool below = false;
  };

  double t_open_target() const { return D_.open_at_s; }
  double reason_code() const {
    return reason_ == "empty" ? 1 : reason_ == "time_limit" ? 2 : reason_ == "jammed" ? 3 : 0;
  }
  static double sum(const std::vector<int64_t>& c, const std::vector<double>& w) {
    double s = 0;
    for (size_t k = 0; k < c.size(); ++k) s += double(c[k]) * w[k];
    return s;
  }
  double mass_now() const { return sum(count_, cls_mass_); }
  int class_of(double m, double r) {
    for (size_t c = 0; c < cls_mass_.size(); ++c)
      if (cls_mass_[c] == m && cls_r_[c] == r) return int(c);
    throw RunError("discharge: a particle of mass " + fmt_g(m) + " kg was not in the bed at the opening");
  }
  std::vector<double> ff_state() const {
    std::vector<double> v;
    for (const auto& f : ff_) v.insert(v.end(), {f.t_start, f.t_prev, f.vy_prev, f.below ? 1.0 : 0.0});
    return v;
  }

  void open(Simulation& sim) {
    if (G_.shutter_wall < rc_.scene.walls.size()) sim.set_wall_enabled(G_.shutter_wall, false);
    opened_ = true;
    t_open_ = sim.time();
    step_open_ = sim.step();
    last_discharge_ = 0;
    const ParticleStore& P = sim.particles();
    n0_ = P.size();
    H0_ = bed_height(P, G_.floor_y, G_.center_x - 0.5 * G_.width, G_.center_x + 0.5 * G_.width);
    // mass classes (exact: each removal adds its class's mass, so a full discharge sums to
    // exactly initial_mass_kg = sum over classes of count x mass)
    std::map<std::pair<double, double>, int64_t> cls;
    std::map<std::pair<double, double>, int> grp;
    double dsum = 0;
    int gmax = -1;
    for (size_t k = 0; k < P.size(); ++k) {
      ++cls[{P.mass[k], P.radius[k]}];
      grp[{P.mass[k], P.radius[k]}] = P.group[k];
      dsum += 2 * P.radius[k];
      gmax = std::max(gmax, P.group[k]);
    }
    dmean_ = n0_ ? dsum / double(n0_) : 0.0;
    cls_mass_.clear(), cls_vol_.clear(), cls_r_.clear(), cls_group_.clear();
    std::vector<int64_t> n_of_cls;
    for (const auto& [key, n] : cls) {
      cls_mass_.push_back(key.first), cls_r_.push_back(key.second);
      cls_vol_.push_back(4.0 / 3.0 * M_PI * key.second * key.second * key.second);
      cls_group_.push_back(grp[key]);
      n_of_cls.push_back(n);
    }
    count_.assign(cls_mass_.size(), 0);
    m0_ = sum(n_of_cls, cls_mass_);
    group_diam_.assign(size_t(gmax + 1), 0.0), group_count_.assign(size_t(gmax + 1), 0);
    for (size_t k = 0; k < P.size(); ++k) {
      group_diam_[size_t(P.group[k])] = 2 * P.radius[k];
      ++group_count_[size_t(P.group[k])];
    }
    layer_ = layers_by_id(P, G_.floor_y, H0_, D_.layers);
    // tracked: the group's particles nearest the centre line at the given bed heights
    for (size_t q = 0; q < 3; ++q) {
      tracked_[q] = -1;
      if (q >= D_.tracked_heights.size()) continue;
      const double yq = G_.floor_y + D_.tracked_heights[q] * H0_;
      double best = INFINITY;
      for (size_t k = 0; k < P.size(); ++k) {
        if (P.group[k] != D_.tracked_group) continue;
        const double dx = P.x[k] - G_.center_x, dy = P.y[k] - yq;
        const double d2 = dx * dx + dy * dy;
        if (d2 < best) best = d2, tracked_[q] = P.id[k];
      }
    }
    sample_tracked(sim, 0.0);
  }

  void sample_tracked(Simulation& sim, double t) {
    const ParticleStore& P = sim.particles();
    const double g = std::abs(rc_.scene.gravity[1]);
    std::vector<double> row(kTrRow, kNaN);
    row[0] = t;
    for (size_t q = 0; q < 3; ++q) {
      row[1 + 5 * q] = double(tracked_[q]);
      long k = -1;
      if (tracked_[q] >= 0)
        for (size_t i = 0; i < P.size(); ++i)
          if (P.id[i] == uint32_t(tracked_[q])) {
            k = long(i);
            break;
          }
      FreeFall& f = ff_[q];
      if (k < 0) {
        end_run(q);
        continue;
      }
      row[2 + 5 * q] = P.x[size_t(k)], row[3 + 5 * q] = P.y[size_t(k)];
      row[4 + 5 * q] = P.vx[size_t(k)], row[5 + 5 * q] = P.vy[size_t(k)];
      // Free fall: no contact (the force is gravity alone) and dv_y/dt = -g within tolerance.
      const double m = P.mass[size_t(k)];
      const double fx = P.fx[size_t(k)], fy = P.fy[size_t(k)];
      const Vec3 gv = rc_.scene.gravity;
      const bool no_contact = std::abs(fx - m * gv[0]) <= 1e-9 * m * g &&
                              std::abs(fy - m * gv[1]) <= 1e-9 * m * g;
      const double vy = P.vy[size_t(k)];
      bool ff = false;
      if (no_contact && std::isfinite(f.t_prev) && t > f.t_prev) {
        const double a = (vy - f.vy_prev) / (t - f.t_prev);
        ff = std::abs(a + g) <= D_.free_fall_tolerance * g;
      }
      const bool below = P.y[size_t(k)] < G_.floor_y;
      if (ff && std::isfinite(f.t_start) && below != f.below) end_run(q);
      if (ff) {
        if (!std::isfinite(f.t_start)) f.t_start = f.t_prev, f.below = below;
      } else {
        end_run(q);
      }
      f.t_prev = t, f.vy_prev = vy;
    }
    tr_rows_.insert(tr_rows_.end(), row.begin(), row.end());
  }
  void end_run(size_t q) {
    FreeFall& f = ff_[q];
    if (std::isfinite(f.t_start) && f.t_prev - f.t_start >= D_.free_fall_min_duration_s) {
      (f.below ? ff_below_ : ff_in_silo_)++;
      ff_events_.insert(ff_events_.end(), {double(q + 1), double(tracked_[q]), f.t_start,
                                           f.t_prev, f.below ? 1.0 : 0.0});
    }
    f.t_start = kNaN;
  }
  void close_free_fall_runs() {
    for (size_t q = 0; q < 3; ++q) end_run(q);
  }

  void fraction_snapshot(Simulation& sim, double f, double t) {
    const ParticleStore& P = sim.particles();
    const std::string tag = std::to_string(int(std::lround(f * 100)));
    std::ostringstream o;
    o.precision(10);
    o << "# time_s " << t << " discharged_fraction " << discharged_mass_ / m0_ << "\n";
    o << "id,x,y,z,radius,class,layer,vx,vy,vz\n";
    for (size_t k = 0; k < P.size(); ++k)
      o << P.id[k] << ',' << P.x[k] << ',' << P.y[k] << ',' << P.z[k] << ',' << P.radius[k] << ','
        << P.group[k] + 1 << ',' << (P.id[k] < layer_.size() ? layer_[P.id[k]] : -1) << ','
        << P.vx[k] << ',' << P.vy[k] << ',' << P.vz[k] << '\n';
    write_file_atomic((fs::path(dir_) / ("snapshot_" + tag + ".csv")).string(), o.str());
    // Horizontal profiles of the vertical velocity: bins across the width at each height,
    // particles whose centre lies within the band of full height profile_band_m.
    std::ostringstream p;
    p.precision(10);
    p << "# time_s " << t << " discharged_fraction " << discharged_mass_ / m0_
      << " band_m " << D_.profile_band_m << "\n";
    p << "height_m,x_m,mean_vy_m_per_s,count\n";
    const int nb = D_.profile_bins;
    const double x0 = G_.center_x - 0.5 * G_.width;
    for (double h : D_.profile_heights_m) {
      std::vector<double> s(size_t(nb), 0.0);
      std::vector<int> c(size_t(nb), 0);
      for (size_t k = 0; k < P.size(); ++k) {
        if (std::abs(P.y[k] - (G_.floor_y + h)) > 0.5 * D_.profile_band_m) continue;
        const long b = std::clamp<long>(long((P.x[k] - x0) / G_.width * nb), 0, nb - 1);
        s[size_t(b)] += P.vy[k], ++c[size_t(b)];
      }
      for (int b = 0; b < nb; ++b) {  // an empty bin has no mean: the field stays empty
        p << h << ',' << x0 + (b + 0.5) * G_.width / nb << ',';
        if (c[size_t(b)]) p << s[size_t(b)] / c[size_t(b)];
        p << ',' << c[size_t(b)] << '\n';
      }
    }
    write_file_atomic((fs::path(dir_) / ("profiles_" + tag + ".csv")).string(), p.str());
  }

  // Writes every file, even after one fails; returns the failures' messages ("" if none).
  std::string write_outputs() {
    const fs::path dir(dir_);
    std::string failed;
    auto put = [&failed](const std::string& path, const std::string& text) {
      collect_failure(failed, [&] { write_file_atomic(path, text); });
    };
    {  // removed particles
      std::ostringstream o;
      o.precision(17);
      o << "id,time_s,class,mass_kg,volume_m3\n";
      for (size_t k = 0; k < rem_id_.size(); ++k) {
        const size_t c = size_t(rem_cls_[k]);
        o << rem_id_[k] << ',' << rem_t_[k] << ',' << cls_group_[c] + 1 << ',' << cls_mass_[c]
          << ',' << cls_vol_[c] << '\n';
      }
      put((dir / "removed.csv").string(), o.str());
    }
    // discharge curve: one row per step with a removal, cumulative
    std::vector<double> T{0}, M{0}, V{0}, N{0};
    {
      std::vector<int64_t> cnt(cls_mass_.size(), 0);
      for (size_t k = 0; k < rem_id_.size(); ++k) {
        ++cnt[size_t(rem_cls_[k])];
        if (k + 1 < rem_id_.size() && rem_t_[k + 1] == rem_t_[k]) continue;
        T.push_back(rem_t_[k]), N.push_back(double(k + 1));
        M.push_back(sum(cnt, cls_mass_)), V.push_back(sum(cnt, cls_vol_));
      }
      std::ostringstream o;
      o.precision(17);
      o << "time_s,count,mass_kg,volume_m3\n";
      for (size_t k = 0; k < T.size(); ++k)
        o << T[k] << ',' << int64_t(N[k]) << ',' << M[k] << ',' << V[k] << '\n';
      put((dir / "discharge.csv").string(), o.str());
    }
    {  // volumetric flow rate, centred moving window (Fig. 4b)
      const double w = D_.flow_rate_window_s, tend = T.back();
      auto vol_at = [&](double tq) {
        double v = 0;
        for (size_t k = 0; k < T.size() && T[k] <= tq; ++k) v = V[k];
        return v;
      };
      std::ostringstream o;
      o.precision(10);
      o << "# centred moving window " << w << " s over discharge.csv\n";
      o << "time_s,volume_rate_m3_per_s,mass_rate_kg_per_s\n";
      const double step = w / 4;
      const double rho = cls_vol_.empty() ? 0 : cls_mass_[0] / cls_vol_[0];
      for (double tc = 0.5 * w; tc <= tend - 0.5 * w + 1e-15; tc += step) {
        const double q = (vol_at(tc + 0.5 * w) - vol_at(tc - 0.5 * w)) / w;
        o << tc << ',' << q << ',' << q * rho << '\n';
      }
      put((dir / "flow_rate.csv").string(), o.str());
    }
    {  // tracked particles
      std::ostringstream o;
      o.precision(10);
      o << "time_s";
      for (int q = 1; q <= 3; ++q)
        o << ",id" << q << ",x" << q << ",y" << q << ",vx" << q << ",vy" << q;
      o << '\n';
      for (size_t r = 0; r + kTrRow <= tr_rows_.size(); r += kTrRow) {
        for (size_t c = 0; c < kTrRow; ++c) {
          if (c) o << ',';
          const double v = tr_rows_[r + c];
          if (std::isfinite(v)) o << v;
        }
        o << '\n';
      }
      put((dir / "tracked.csv").string(), o.str());
      std::ostringstream e;
      e.precision(10);
      e << "particle,id,t_start_s,t_end_s,below_floor\n";
      for (size_t r = 0; r + 5 <= ff_events_.size(); r += 5)
        e << ff_events_[r] << ',' << ff_events_[r + 1] << ',' << ff_events_[r + 2] << ','
          << ff_events_[r + 3] << ',' << ff_events_[r + 4] << '\n';
      put((dir / "free_fall.csv").string(), e.str());
    }
    return failed;
  }

  const RunConfig& rc_;
  const DischargeSpec& D_;
  const SiloGeometry& G_;
  std::string dir_, reason_ = "completed";
  bool opened_ = false;
  double t_open_ = 0, m0_ = 0, H0_ = 0, dmean_ = 0, last_discharge_ = 0, discharged_mass_ = 0;
  uint64_t step_open_ = 0;
  size_t n0_ = 0, next_frac_ = 0, ff_in_silo_ = 0, ff_below_ = 0;
  std::vector<double> cls_mass_, cls_vol_, cls_r_, group_diam_, rem_t_, layer_, tr_rows_, ff_events_;
  std::vector<int64_t> count_, group_count_, cls_group_;
  std::vector<int32_t> rem_cls_;
  std::vector<uint32_t> rem_id_;
  int64_t tracked_[3] = {-1, -1, -1};
  FreeFall ff_[3];
};

// ---- periodic snapshots -------------------------------------------------------------------
class SnapshotRecorder final : public Recorder {
 public:
  SnapshotRecorder(const RunConfig& rc, std::string dir) : rc_(rc), dir_(std::move(dir)) {}
  std::string name() const override { return "snapshots"; }
  void on_start(Simulation& sim) override {
    const auto& G = rc_.silo->geom;
    const auto& P = sim.particles();
    const double floor = G.present ? G.floor_y : rc_.scene.lo[1];
    double top = floor;
    for (size_t k = 0; k < P.size(); ++k) top = std::max(top, P.y[k]);
    const double H = G.present ? bed_height(P, floor, G.center_x - 0.5 * G.width,
                                            G.center_x + 0.5 * G.width)
                               : top - floor;
    layer_ = layers_by_id(P, floor, H, rc_.silo->snapshots.layers);
    write(sim);
  }
  bool on_step(Simulation& sim) override {
    if (sim.step() % rc_.silo->snapshots.interval_steps == 0) write(sim);
    return true;
  }
  void on_finish(Simulation& sim, JsonObject& j) override {
    // The end's snapshot, unless a signal stopped the run: its resume goes on from this step,
    // and a snapshot here would be one a run never stopped does not write.
    std::string failed;  // the keys are given before a failure is thrown
    collect_failure(failed, [&] {
      if (!interrupted_ && (entries_.empty() || entries_.back().time != sim.time())) write(sim);
    });
    j.integer("snapshots", int64_t(entries_.size()))
        .str("snapshot_index", (fs::path(dir_) / "snapshots.xdmf").string());
    if (!failed.empty()) throw std::runtime_error(failed);
  }
  std::vector<NamedArray> state() const override {
    NamedArray steps{"snapshots.step", "1", {}}, times{"snapshots.time", "s", {}},
        ns{"snapshots.n", "1", {}};
    for (size_t k = 0; k < entries_.size(); ++k)
      steps.values.push_back(double(steps_[k])), times.values.push_back(entries_[k].time),
          ns.values.push_back(double(entries_[k].n));
    return {steps, times, ns, {"snapshots.layer", "1", layer_}};
  }
  void restore(const std::vector<NamedArray>& s) override {
    const auto st = get(s, "snapshots.step"), ti = get(s, "snapshots.time"), n = get(s, "snapshots.n");
    entries_.clear(), steps_.clear();
    for (size_t k = 0; k < st.size() && k < ti.size() && k < n.size(); ++k) {
      steps_.push_back(uint64_t(st[k]));
      entries_.push_back({file_of(uint64_t(st[k])), ti[k], size_t(n[k])});
    }
    layer_ = get(s, "snapshots.layer");
  }
  void on_interrupted() override { interrupted_ = true; }

 private:
  std::string file_of(uint64_t step) const {
    char b[32];
    std::snprintf(b, sizeof b, "snap_%09llu.h5", static_cast<unsigned long long>(step));
    return (fs::path(rc_.silo->snapshots.folder) / b).string();
  }
  void write(Simulation& sim) {
    if (!steps_.empty() && steps_.back() == sim.step()) return;
    const fs::path dir(dir_);
    fs::create_directories(dir / rc_.silo->snapshots.folder);
    const std::string rel = file_of(sim.step());
    write_snapshot_h5((dir / rel).string(), sim, layer_);
    entries_.push_back({rel, sim.time(), sim.particles().size()});
    steps_.push_back(sim.step());
    write_xdmf((dir / "snapshots.xdmf").string(), entries_);
  }
  const RunConfig& rc_;
  std::string dir_;
  std::vector<double> layer_;
  std::vector<SnapEntry> entries_;
  std::vector<uint64_t> steps_;
  bool interrupted_ = false;
};

}  // namespace

std::vector<std::unique_ptr<Recorder>> make_silo_recorders(const RunConfig& rc,
                                                           const std::string& out_dir) {
  std::vector<std::unique_ptr<Recorder>> r;
  if (!rc.silo) return r;
  const SiloSetup& S = *rc.silo;
  if (!S.packing_path.empty()) r.push_back(std::make_unique<PackingLoader>(S.packing_path));
  if (S.settle.present) r.push_back(std::make_unique<SettleRecorder>(rc, out_dir));
  if (S.discharge.present) r.push_back(std::make_unique<DischargeRecorder>(rc, out_dir));
  if (S.snapshots.interval_steps > 0) r.push_back(std::make_unique<SnapshotRecorder>(rc, out_dir));
  return r;
}

}  // namespace granaria::io
