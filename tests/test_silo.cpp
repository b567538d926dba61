// Reduced silos through the whole pipeline (io/silo.hpp): deposition fill, settling with the
// shutter closed, saved packing with contact history, discharge from the packing, recorders;
// a narrow orifice that jams; snapshot files and the XDMF index.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "io/config.hpp"
#include "io/runner.hpp"
#include "io/silo.hpp"
#include "scratch.hpp"
#include "summary_keys.hpp"

using namespace granaria;
namespace fs = std::filesystem;

namespace {

// A reduced silo: B = 0.01 m, Table 2 diameters in reduced counts, SOFT material (largest
// step), floor at y = 0.
// The wide orifice leaves 0.1 mm ledges, less than the smallest radius (0.156 mm), so no sphere
// can rest on them and a discharge ends empty (with 0.5 mm ledges one sphere could stay: seen).
constexpr double kWide = 0.0098;
std::string silo_config(double orifice, const std::string& particles_block,
                        const std::string& sections, int64_t steps, double damping) {
  std::ostringstream o;
  o << R"(
[run]
dimension = 2
steps = )" << steps << R"(
progress_interval_s = 100.0
[time]
dt_fraction = 0.2
[domain]
lo = [-0.006, -0.006]
hi = [0.006, 0.03]
[contact]
normal = "hertz"
tangential = "mindlin_deresiewicz"
[damping]
beta = )" << damping << R"(
[[materials]]
name = "soft"
density = 2650.0
youngs_modulus = 7.0e7
poisson_ratio = 0.25
friction = 0.35
[[materials]]
name = "wall"
youngs_modulus = 7.0e10
poisson_ratio = 0.3
friction = 0.35
[silo]
width = 0.01
orifice_width = )" << orifice << R"(
material = "wall"
)" << particles_block
    << sections;
  return o.str();
}

const char* kFill = R"(
[particles.fill]
method = "deposit"
material = "soft"
seed = 11
region_lo = [-0.005, 0.0]
region_hi = [0.005, 0.028]
classes = [
  { diameter = 0.9358e-3, count = 15 },
  { diameter = 0.7802e-3, count = 69 },
  { diameter = 0.6236e-3, count = 86 },
  { diameter = 0.4680e-3, count = 115 },
  { diameter = 0.3122e-3, count = 15 },
]
)";

const char* kSettle = R"(
[settle]
ke_per_particle_J = 1e-13
min_time_s = 0.004
check_interval_steps = 100
)";

std::string packing_block(const std::string& path) {
  return "[particles]\nfrom_packing = \"" + path + "\"\npacking_material = \"soft\"\n";
}

io::RunOutcome run(const std::string& text, const std::string& out) {
  const io::RunConfig rc = io::load_config_text(text, "test_silo.toml");
  io::RunOptions opt;
  opt.out = out;
  opt.force = true;
  opt.console = false;
  return io::run_simulation(rc, opt);
}

std::string slurp(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

std::vector<std::vector<std::string>> csv(const fs::path& p) {
  std::vector<std::vector<std::string>> rows;
  std::ifstream in(p);
  for (std::string line; std::getline(in, line);) {
    if (line.empty() || line[0] == '#') continue;
    std::vector<std::string> r;
    std::stringstream ss(line);
    for (std::string c; std::getline(ss, c, ',');) r.push_back(c);
    if (!line.empty() && line.back() == ',') r.push_back("");
    rows.push_back(r);
  }
  return rows;
}

// JSON value of a top-level key of summary.json (numbers and strings, as text).
std::string json_value(const std::string& j, const std::string& key) {
  const auto p = j.find("\"" + key + "\": ");
  if (p == std::string::npos) return "";
  const auto s = p + key.size() + 4;
  const auto e = j.find_first_of(",\n", s);
  std::string v = j.substr(s, e - s);
  if (!v.empty() && v.front() == '"') v = v.substr(1, v.size() - 2);
  return v;
}

// The settled packing, made once for the whole file.
const fs::path& packing() {
  static fs::path p;
  if (p.empty()) {
    const fs::path dir = testing_scratch::scratch_dir("granaria_test_silo_fill");
    const auto out = run(silo_config(kWide, kFill, kSettle, 40000, 2000.0), dir.string());
    EXPECT_EQ(out.exit_reason, "settled");
    p = dir / "packing.h5";
  }
  return p;
}

const char* kDischargeWide = R"(
[discharge]
removal_distance_m = 0.003
time_limit_s = 0.5
jam_time_s = 0.08
tracked_interval_steps = 20
snapshot_fractions = [0.24, 0.5]
profile_heights_m = [0.002, 0.005, 0.008]
profile_bins = 8
[snapshots]
interval_steps = 4000
)";

}  // namespace

TEST(Silo, FillSettlesAndKeepsContactHistory) {
  const fs::path& p = packing();
  ASSERT_TRUE(fs::exists(p));
  const io::Packing pk = io::load_packing(p.string());
  EXPECT_EQ(pk.id.size(), 300u);
  EXPECT_GT(pk.pairs.a.size(), 300u);  // a settled 2D bed: > 1 contact per sphere
  EXPECT_GT(pk.walls.a.size(), 10u);
  bool tangential = false;
  for (const auto& c : pk.pairs.columns)
    if (c.name == "tangential_force_x")
      for (double v : c.values) tangential = tangential || v != 0.0;
  EXPECT_TRUE(tangential) << "the packing lost its tangential history";
  EXPECT_GT(pk.bed_height_m, 0.005);
  EXPECT_LT(pk.bed_height_m, 0.02);
  EXPECT_EQ(testing_docs::undocumented_summary_keys(slurp(p.parent_path() / "summary.json")), "")
      << "summary.json keys not in docs/cli.md or docs/config.md";
}

TEST(Silo, WideOrificeDischargesEverythingExactly) {
  const fs::path dir = testing_scratch::scratch_dir("granaria_test_silo_wide");
  const auto out = run(silo_config(kWide, packing_block(packing().string()), kDischargeWide,
                                   400000, 0.0),
                       dir.string());
  ASSERT_EQ(out.exit_reason, "empty");
  const std::string j = slurp(dir / "summary.json");
  EXPECT_EQ(testing_docs::undocumented_summary_keys(j), "") << "summary.json keys not in docs/cli.md or docs/config.md";
  const double m0 = std::stod(json_value(j, "initial_mass_kg"));
  const auto d = csv(dir / "discharge.csv");
  ASSERT_GT(d.size(), 3u);
  double prev_m = -1, prev_t = -1;
  long prev_n = -1;
  for (size_t k = 1; k < d.size(); ++k) {
    const double t = std::stod(d[k][0]), m = std::stod(d[k][2]);
    const long n = std::stol(d[k][1]);
    EXPECT_GE(t, prev_t);
    EXPECT_GT(m, prev_m);
    EXPECT_GT(n, prev_n);
    prev_t = t, prev_m = m, prev_n = n;
  }
  EXPECT_EQ(prev_n, 300);
  // exactly: the curve sums class masses times class counts, as initial_mass_kg does
  EXPECT_EQ(std::stod(d.back()[2]), m0) << d.back()[2];
  // and against a plain sum over the packing's spheres
  const io::Packing pk = io::load_packing(packing().string());
  double direct = 0;
  for (double r : pk.radius) direct += 4.0 / 3.0 * M_PI * 2650.0 * r * r * r;
  EXPECT_NEAR(m0, direct, 1e-12 * direct);
  // removed ids unique and complete
  const auto rem = csv(dir / "removed.csv");
  std::set<std::string> ids;
  for (size_t k = 1; k < rem.size(); ++k) EXPECT_TRUE(ids.insert(rem[k][0]).second) << rem[k][0];
  EXPECT_EQ(ids.size(), 300u);
  // tracked ids stable over the whole file
  const auto tr = csv(dir / "tracked.csv");
  ASSERT_GT(tr.size(), 10u);
  for (int q = 0; q < 3; ++q) {
    const std::string id = tr[1][size_t(1 + 5 * q)];
    EXPECT_FALSE(id.empty() || id == "-1");
    for (size_t k = 1; k < tr.size(); ++k) EXPECT_EQ(tr[k][size_t(1 + 5 * q)], id);
  }
  for (const char* key : {"t_25", "t_50", "t_75", "t_95", "t_empty", "cycles_to_empty",
                          "mean_flow_rate_kg_per_s", "beverloo_prediction_kg_per_s",
                          "free_fall_events", "settled_bed_height_m", "size_classes"})
    EXPECT_FALSE(json_value(j, key).empty() || json_value(j, key) == "null") << key;
  EXPECT_TRUE(fs::exists(dir / "snapshot_24.csv"));
  EXPECT_TRUE(fs::exists(dir / "profiles_24.csv"));
  EXPECT_TRUE(fs::exists(dir / "snapshot_50.csv"));
  // No output holds NaN or Inf (issue 5): an empty profile bin leaves its mean empty.
  const std::regex bad("(^|[,: \\[])-?(nan|inf)", std::regex::icase);
  for (const auto& e : fs::directory_iterator(dir)) {
    const auto ext = e.path().extension();
    if (ext != ".csv" && ext != ".json") continue;
    std::ifstream in(e.path());
    for (std::string line; std::getline(in, line);)
      EXPECT_FALSE(std::regex_search(line, bad)) << e.path() << ": " << line;
  }

  // Snapshots: h5py opens each file, the XDMF parses and its DataItems exist with the shapes
  // they state.
  const fs::path py = dir / "check_snapshots.py";
  std::ofstream(py) << R"(
import sys, os, h5py
import xml.etree.ElementTree as ET
xdmf = sys.argv[1]
base = os.path.dirname(xdmf)
root = ET.parse(xdmf).getroot()
grids = root.findall('./Domain/Grid/Grid')
assert len(grids) >= 2, len(grids)
times = [float(g.find('Time').get('Value')) for g in grids]
assert times == sorted(times), times
for g in grids:
    n = int(g.find('Topology').get('NumberOfElements'))
    for item in g.iter('DataItem'):
        f, ds = item.text.strip().split(':')
        dims = tuple(int(x) for x in item.get('Dimensions').split())
        with h5py.File(os.path.join(base, f), 'r') as h:
            assert h[ds].shape == dims, (f, ds, h[ds].shape, dims)
            assert dims[0] == n
        names = {a.get('Name') for a in g.findall('Attribute')}
    assert {'velocity', 'radius', 'id', 'class', 'layer'} <= names, names
print('ok', len(grids))
)";
  const std::string cmd = "/usr/bin/python3 " + py.string() + " " +
                          (dir / "snapshots.xdmf").string() + " > " +
                          (dir / "check.out").string() + " 2>&1";
  EXPECT_EQ(std::system(cmd.c_str()), 0) << slurp(dir / "check.out");
}

TEST(Silo, NarrowOrificeJams) {
  const fs::path dir = testing_scratch::scratch_dir("granaria_test_silo_jam");
  // b = 0.9 mm = 1.5 mean diameters
  const auto out = run(silo_config(0.0009, packing_block(packing().string()), R"(
[discharge]
removal_distance_m = 0.002
time_limit_s = 1.0
jam_time_s = 0.04
)",
                                   2000000, 0.0),
                       dir.string());
  EXPECT_EQ(out.exit_reason, "jammed");
  const std::string j = slurp(dir / "summary.json");
  EXPECT_EQ(json_value(j, "exit_reason"), "jammed");
  EXPECT_LT(std::stol(json_value(j, "discharged_count")), 300);
}

// A discharge interrupted by the step limit and resumed from its checkpoint records exactly
// what the unbroken run records: every recorder's state travels in the checkpoint.
TEST(Silo, ResumedDischargeRecordsTheSame) {
  const fs::path base = testing_scratch::scratch_dir("granaria_test_silo_resume");
  fs::create_directories(base);
  const std::string text = silo_config(kWide, packing_block(packing().string()), kDischargeWide,
                                       400000, 0.0);
  std::ofstream(base / "wide.toml") << text;
  const auto straight = run(text, (base / "straight").string());
  ASSERT_EQ(straight.exit_reason, "empty");
  const std::string bin = GRANARIA_BINARY;
  const std::string cfg = (base / "wide.toml").string(), broken = (base / "broken").string();
  ASSERT_EQ(std::system((bin + " run " + cfg + " --out " + broken +
                         " --steps 30000 > /dev/null 2>&1").c_str()), 0);
  ASSERT_EQ(std::system((bin + " resume " + broken + " > /dev/null 2>&1").c_str()), 0);
  for (const char* f : {"discharge.csv", "removed.csv", "tracked.csv", "free_fall.csv",
                        "profiles_24.csv", "snapshot_50.csv", "snapshots.xdmf"})
    EXPECT_EQ(slurp(base / "straight" / f), slurp(base / "broken" / f)) << f;
  const std::string a = slurp(base / "straight" / "summary.json"), b = slurp(base / "broken" / "summary.json");
  // The import's figures too, restored from the checkpoint (session 31: they were left out).
  for (const char* k : {"t_50", "packing_contact_law", "packing_pair_contacts", "packing_wall_contacts",
                        "packing_columns_defaulted"}) {
    EXPECT_NE(b.find("\"" + std::string(k) + "\":"), std::string::npos) << k;  // (the last may be "")
    EXPECT_EQ(json_value(a, k), json_value(b, k)) << k;
  }
  // The same snapshot files, and the first segment's end snapshot (step 30,000: that run reached
  // its --steps end), which an extension keeps.
  auto listing = [](const fs::path& d) {
    std::set<std::string> names;
    for (const auto& e : fs::directory_iterator(d)) names.insert(e.path().filename().string());
    return names;
  };
  std::set<std::string> want = listing(base / "straight" / "snapshots");
  EXPECT_GE(want.size(), 3u);
  want.insert("snap_000030000.h5");
  EXPECT_EQ(listing(base / "broken" / "snapshots"), want);
}

// The ended run in out, resumed after its summary.json was lost (a crash between the last
// checkpoint and the summary): a summary of the same state, and every other file (the
// recorders' outputs, written again, the HDF5 ones too; the checkpoints, untouched) keeps its
// bytes. `before`: the run's files (files_but_log) before the summary was removed.
static void expect_resume_without_summary_keeps_files(const std::string& out, const std::string& summary,
                                                      const std::map<std::string, std::string>& before) {
  fs::remove(fs::path(out) / "summary.json");
  ::usleep(1100000);  // HDF5's object timestamps (which the outputs leave off) count seconds
  const std::string bin = GRANARIA_BINARY;
  ASSERT_EQ(std::system((bin + " resume " + out + " > /dev/null 2>&1").c_str()), 0);
  const std::string again = slurp(fs::path(out) / "summary.json");
  for (const char* k : {"exit_reason", "steps", "state_digest"})
    EXPECT_EQ(json_value(again, k), json_value(summary, k)) << k;
  const auto after = testing_scratch::files_but_log(out);
  EXPECT_EQ(after.size(), before.size());
  for (const auto& [path, bytes] : before) {
    if (fs::path(path).filename() != "summary.json") {
      EXPECT_TRUE(after.count(path) && after.at(path) == bytes) << path << " changed";
    }
  }
}

// A discharge that ended (empty) and is resumed steps no further: one step more would change
// its state, digest and files. Its checkpoints and outputs stay byte for byte; without its
// summary.json the resume writes one for the same state, and still no checkpoint.
TEST(Silo, ResumingAnEndedDischargeStepsNoFurther) {
  const fs::path base = testing_scratch::scratch_dir("granaria_test_silo_ended");
  fs::create_directories(base);
  std::ofstream(base / "wide.toml") << silo_config(kWide, packing_block(packing().string()),
                                                   kDischargeWide, 400000, 0.0);
  const std::string bin = GRANARIA_BINARY, out = (base / "out").string();
  ASSERT_EQ(std::system((bin + " run " + (base / "wide.toml").string() + " --out " + out +
                         " > /dev/null 2>&1").c_str()), 0);
  const std::string summary = slurp(base / "out" / "summary.json");
  ASSERT_EQ(json_value(summary, "exit_reason"), "empty");
  auto files = [&] { return testing_scratch::files_but_log(out); };
  const auto before = files();
  ASSERT_EQ(std::system((bin + " resume " + out + " > /dev/null 2>&1").c_str()), 0);
  EXPECT_TRUE(files() == before) << "a resume of the ended run changed its files";
  EXPECT_NE(slurp(base / "out" / "run.log").find("no step left to run"), std::string::npos);
  expect_resume_without_summary_keeps_files(out, summary, before);
}

// A fill that settled, resumed after its summary.json was lost (a crash between the last
// checkpoint and the summary): no step runs, and every file but the summary keeps its bytes --
// the settled packing is the same state, so it must not be written again differently.
TEST(Silo, ResumingASettledFillWithoutSummaryKeepsItsPackingBytes) {
  const fs::path base = testing_scratch::scratch_dir("granaria_test_silo_settled");
  fs::create_directories(base);
  std::ofstream(base / "fill.toml") << silo_config(kWide, kFill, kSettle, 40000, 2000.0);
  const std::string bin = GRANARIA_BINARY, out = (base / "out").string();
  ASSERT_EQ(std::system((bin + " run " + (base / "fill.toml").string() + " --out " + out +
                         " > /dev/null 2>&1").c_str()), 0);
  const std::string summary = slurp(base / "out" / "summary.json");
  ASSERT_EQ(json_value(summary, "exit_reason"), "settled");
  const auto before = testing_scratch::files_but_log(out);
  ASSERT_TRUE(before.count((base / "out" / "packing.h5").string()));
  expect_resume_without_summary_keeps_files(out, summary, before);
}

// A packing saved by an older engine lacks the history columns added since; the import starts
// each at its value in a new contact, not at zero (md_theta_end = -1 means "not known, recompute
// theta"; a zero would claim a fully slipped contact), and lists it.
TEST(Silo, PackingImportStartsMissingColumnsAtANewContactsValues) {
  SceneSpec s;
  s.dim = 2;
  s.gravity = Vec3::Zero();
  s.materials = {{"hard", 2650, 7e10, 0.25, 0.35, 0.0}};
  s.normal_law = "hertz", s.tangential_law = "mindlin_deresiewicz";
  s.dt = 1e-8;
  s.lo = Vec3(0, 0, 0), s.hi = Vec3(0.01, 0.01, 1.0);
  for (double x : {0.004, 0.0049996}) {  // overlap 4e-7 m, within the tolerance
    ParticleSpec p;
    p.x = Vec3(x, 0.005, 0.0), p.radius = 0.0005;
    s.particles.push_back(p);
  }
  auto sim = make_simulation(s);
  io::Packing pk;
  pk.id = {0, 1};
  pk.pairs.a = {0}, pk.pairs.b = {1};
  pk.pairs.columns = {{"tangential_force_x", "N", {0.25}}, {"normal_force_prev", "N", {3.0}}};
  const auto defaulted = io::import_packing_contacts(*sim, pk);
  const ContactState got = sim->export_contacts(false);
  ASSERT_EQ(got.a.size(), 1u);
  std::map<std::string, double> v;
  for (const auto& c : got.columns) v[c.name] = c.values.at(0);
  EXPECT_EQ(v.at("tangential_force_x"), 0.25);
  EXPECT_EQ(v.at("normal_force_prev"), 3.0);
  EXPECT_EQ(v.at("md_theta_end"), -1.0);
  EXPECT_EQ(v.at("md_sign"), 1.0);
  EXPECT_EQ(v.at("md_radius_prev"), 0.0);
  EXPECT_NE(std::find(defaulted.begin(), defaulted.end(), "md_theta_end"), defaulted.end());
  EXPECT_EQ(std::find(defaulted.begin(), defaulted.end(), "tangential_force_x"), defaulted.end());
}
