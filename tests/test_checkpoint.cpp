// Restart checkpoints (issue 4): a run stopped at N and resumed to 2N ends with the same
// state_digest as a straight run to 2N -- bits, not tolerances -- for the paper's two laws,
// across thread counts, through the CLI, after kill -9 (also inside a checkpoint write) and
// SIGTERM; every kind of damaged file gives its own clear error.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <hdf5.h>
#include <omp.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <toml++/toml.h>

#include "engine/errors.hpp"
#include "engine/simulation.hpp"
#include "io/checkpoint.hpp"
#include "io/config.hpp"
#include "io/runner.hpp"
#include "io/silo_h5.hpp"
#include "scratch.hpp"
#include "summary_keys.hpp"

using namespace granaria;
namespace fs = std::filesystem;

namespace {

// Quasi-2D box of 250 polydisperse spheres filled almost touching, with random velocities,
// under 100 g: the bed compacts within ~2 ms (1000 steps), so a checkpoint holds hundreds of
// enduring contacts with loading history (a quiet settling scene would hold almost none).
std::string scene(const std::string& normal, const std::string& tangential, double gamma,
                  uint64_t steps, const std::string& extra = "") {
  std::ostringstream o;
  // min_particles_per_thread = 0: the 250 spheres run on the threads asked for (the thread
  // identities below would otherwise compare one thread with itself).
  o << "[run]\ndimension = 2\nsteps = " << steps << "\nprogress_interval_s = 100.0\n"
    << "min_particles_per_thread = 0\n"
    << "[time]\ndt_fraction = 0.3\n[physics]\ngravity = [0.0, -1000.0]\n"
    << "[domain]\nlo = [-0.0065, -0.001]\nhi = [0.0065, 0.02]\n"
    << "[contact]\nnormal = \"" << normal << "\"\ntangential = \"" << tangential << "\"\n"
    << "[[materials]]\nname = \"soft\"\ndensity = 2650.0\nyoungs_modulus = 7.0e7\n"
    << "poisson_ratio = 0.25\nfriction = 0.35\nsurface_energy = " << gamma << "\n"
    << "[[materials]]\nname = \"wall\"\nyoungs_modulus = 7.0e10\npoisson_ratio = 0.3\n"
    << "friction = 0.35\n"
    << "[[walls]]\nname = \"floor\"\ntype = \"plane\"\npoint = [0.0, 0.0]\nnormal = [0.0, 1.0]\n"
    << "material = \"wall\"\n"
    << "[[walls]]\nname = \"left\"\ntype = \"plane\"\npoint = [-0.006, 0.0]\nnormal = [1.0, 0.0]\n"
    << "material = \"wall\"\n"
    << "[[walls]]\nname = \"right\"\ntype = \"plane\"\npoint = [0.006, 0.0]\nnormal = [-1.0, 0.0]\n"
    << "material = \"wall\"\n"
    << "[particles.fill]\nmaterial = \"soft\"\nseed = 3\nregion_lo = [-0.0059, 0.0001]\n"
    << "region_hi = [0.0059, 0.0085]\nvelocity_jitter = 0.1\n"
    << "classes = [ { diameter = 0.5e-3, count = 150 }, { diameter = 0.4e-3, count = 100 } ]\n"
    << extra;
  return o.str();
}

std::string hertz_md(uint64_t steps, const std::string& extra = "") {
  return scene("hertz", "mindlin_deresiewicz", 0.0, steps, extra);
}

fs::path fresh_dir(const std::string& name) {
  return testing_scratch::scratch_dir("granaria_ckpt", name);
}

io::RunOutcome run_inproc(const std::string& text, const fs::path& dir, int64_t steps, int threads,
                          const std::vector<std::string>& sets = {}) {
  const auto rc = io::load_config_text(text, "ckpt_test.toml", sets);
  io::RunOptions opt;
  opt.out = dir.string();
  opt.steps = steps;
  opt.threads = threads;
  opt.console = false;
  return io::run_simulation(rc, opt);
}

io::RunOutcome resume_inproc(const fs::path& dir, int64_t steps, int threads) {
  io::ResumeOptions o;
  o.steps = steps;
  o.threads = threads;
  o.console = false;
  return io::resume_run(dir.string(), o);
}

std::string read_text(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string summary_digest(const fs::path& dir) {
  const std::string s = read_text(dir / "summary.json");
  const std::string key = "\"state_digest\": \"";
  const auto at = s.find(key);
  return at == std::string::npos ? "" : s.substr(at + key.size(), 64);
}

std::string sh_quote(const std::string& s) { return "'" + s + "'"; }

int cli(const std::string& args) {
  const std::string cmd = std::string(GRANARIA_BINARY) + " " + args + " >/dev/null 2>&1";
  const int st = std::system(cmd.c_str());
  return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

// Starts `granaria ARGS...` in the background (stdout/stderr to /dev/null).
pid_t spawn(const std::vector<std::string>& args, const std::vector<std::string>& env = {}) {
  const pid_t pid = ::fork();
  if (pid == 0) {
    const int null = ::open("/dev/null", O_WRONLY);
    ::dup2(null, 1), ::dup2(null, 2);
    ::setenv("OMP_WAIT_POLICY", "active", 1);
    for (const auto& e : env) ::putenv(const_cast<char*>(e.c_str()));
    std::vector<char*> argv{const_cast<char*>(GRANARIA_BINARY)};
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    ::execv(GRANARIA_BINARY, argv.data());
    ::_exit(127);
  }
  return pid;
}

int wait_exit(pid_t pid) {
  int st = 0;
  ::waitpid(pid, &st, 0);
  return WIFEXITED(st) ? WEXITSTATUS(st) : (WIFSIGNALED(st) ? 128 + WTERMSIG(st) : -1);
}

bool has_tmp(const fs::path& run) {
  std::error_code ec;
  if (!fs::is_directory(run / "checkpoints", ec)) return false;
  for (const auto& e : fs::directory_iterator(run / "checkpoints", ec))
    if (e.path().extension() == ".tmp") return true;
  return false;
}

// Polls until pred() or the timeout; returns pred().
template <class P> bool wait_for(P pred, double seconds) {
  const auto t0 = std::chrono::steady_clock::now();
  while (!pred()) {
    if (std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() > seconds)
      return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return true;
}

// Every file under a checkpoint name is complete and verifies.
void expect_all_checkpoints_verify(const fs::path& run) {
  for (const auto& f : io::list_checkpoints(run.string())) {
    EXPECT_NO_THROW((void)io::read_checkpoint(f)) << f;
  }
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const InputError& e) {
    return e.what();
  } catch (const std::exception& e) {
    return std::string("NOT AN InputError: ") + e.what();
  }
  return "no error";
}

#define EXPECT_HAS(msg, frag) EXPECT_NE((msg).find(frag), std::string::npos) << "message: " << (msg)

// One good checkpoint to damage: a short Hertz-MD run (cached per test binary run).
fs::path good_checkpoint() {
  static fs::path path;
  if (path.empty()) {
    const fs::path d = fresh_dir("good");
    run_inproc(hertz_md(300), d, 300, 1);
    path = io::list_checkpoints(d.string()).at(0);
  }
  return path;
}

fs::path damaged_copy(const std::string& name) {
  const fs::path d = fresh_dir("damaged_" + name);
  fs::create_directories(d);
  const fs::path p = d / "ckpt_000000000300.h5";
  fs::copy_file(good_checkpoint(), p);
  return p;
}

// Edits a checkpoint with HDF5 in place, then reseals its header (as a tool would).
template <class F> void edit_h5(const fs::path& p, F&& f) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  const hid_t file = H5Fopen(p.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
  ASSERT_GE(file, 0);
  f(file);
  H5Fclose(file);
  io::reseal_checkpoint(p.string());
}

template <class T>
void replace_dataset(hid_t file, const char* path, hid_t type, const std::vector<T>& v) {
  ASSERT_GE(H5Ldelete(file, path, H5P_DEFAULT), 0);
  const hsize_t dims[1] = {v.size()};
  const hid_t sp = H5Screate_simple(1, dims, nullptr);
  const hid_t ds = H5Dcreate2(file, path, type, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  ASSERT_GE(ds, 0);
  H5Dwrite(ds, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data());
  H5Dclose(ds);
  H5Sclose(sp);
}

size_t column_nonzero(const ContactState& s, const std::string& name) {
  for (const auto& c : s.columns)
    if (c.name == name) return size_t(std::count_if(c.values.begin(), c.values.end(), [](double v) { return v != 0; }));
  return 0;
}

}  // namespace

// ---- identity: straight 2N == N + checkpoint + resume to 2N ---------------------------------------

TEST(Checkpoint, ResumeIsBitIdenticalHertzMindlinDeresiewiczAcrossThreadCounts) {
  const uint64_t N = 1200;
  const fs::path a = fresh_dir("md_straight"), b = fresh_dir("md_split");
  const auto straight = run_inproc(hertz_md(2 * N), a, 2 * N, 1);
  const auto first = run_inproc(hertz_md(2 * N), b, N, 2);
  ASSERT_EQ(first.steps, N);
  const auto ck = io::read_checkpoint(io::list_checkpoints(b.string()).at(0));
  ASSERT_EQ(ck.step, N);
  // The checkpoint carries real history: contacts with tangential force and M-D turning points
  // (187-207 pair contacts at step 1200, depending on rounding: the compacting bed is chaotic).
  EXPECT_GT(ck.pairs.a.size(), 150u);
  EXPECT_GT(ck.walls.a.size(), 10u);
  EXPECT_GT(column_nonzero(ck.pairs, "tangential_force_x"), 100u);
  EXPECT_GT(column_nonzero(ck.pairs, "md_branch"), 0u);  // some contacts unloading/reloading
  const auto resumed = resume_inproc(b, 2 * N, 1);  // other thread count
  EXPECT_EQ(resumed.steps, 2 * N);
  EXPECT_EQ(resumed.state_digest, straight.state_digest);
  EXPECT_EQ(summary_digest(b), straight.state_digest);
  // resume appended to run.log
  const std::string log = read_text(b / "run.log");
  EXPECT_HAS(log, "resume of");
  EXPECT_HAS(log, "running from step 1200");
}

TEST(Checkpoint, ResumeIsBitIdenticalJkrThornton) {
  const uint64_t N = 1500;
  const std::string text = scene("jkr", "thornton_adhesive", 0.05, 2 * N);
  const fs::path a = fresh_dir("jkr_straight"), b = fresh_dir("jkr_split");
  const auto straight = run_inproc(text, a, 2 * N, 1);
  run_inproc(text, b, N, 1);
  const auto ck = io::read_checkpoint(io::list_checkpoints(b.string()).at(0));
  EXPECT_EQ(ck.law, "jkr + thornton_adhesive");
  EXPECT_GT(column_nonzero(ck.pairs, "jkr_bonded"), 100u);
  EXPECT_GT(column_nonzero(ck.pairs, "tangential_force_x"), 100u);
  EXPECT_GT(column_nonzero(ck.pairs, "contact_radius_prev"), 100u);  // in the peeling regime
  EXPECT_GT(column_nonzero(ck.pairs, "peeled"), 0u);                 // peeled: M-D sliding regime
  const auto resumed = resume_inproc(b, 2 * N, 2);
  EXPECT_EQ(resumed.state_digest, straight.state_digest);
}

TEST(Checkpoint, CliRunThenResumeMatchesStraightRun) {
  const fs::path d = fresh_dir("cli");
  fs::create_directories(d);
  const fs::path cfg = d / "scene.toml";
  std::ofstream(cfg) << hertz_md(2000);
  const fs::path a = d / "straight", b = d / "split";
  ASSERT_EQ(cli("run " + sh_quote(cfg) + " --steps 2000 --threads 1 --out " + sh_quote(a)), 0);
  ASSERT_EQ(cli("run " + sh_quote(cfg) + " --steps 1000 --threads 1 --out " + sh_quote(b)), 0);
  const auto files = io::list_checkpoints(b.string());
  ASSERT_FALSE(files.empty());
  EXPECT_EQ(cli("info " + sh_quote(files.at(0))), 0);
  ASSERT_EQ(cli("resume " + sh_quote(b) + " --steps 2000 --threads 1"), 0);
  EXPECT_EQ(summary_digest(b), summary_digest(a));
  EXPECT_EQ(summary_digest(a).size(), 64u);
  // Run length may change between run and resume (non-physics key): resume to the new end.
  std::string conf = read_text(b / "config.toml");
  const auto at = conf.find("steps = 2000");
  ASSERT_NE(at, std::string::npos);
  conf.replace(at, 12, "steps = 2500");
  std::ofstream(b / "config.toml") << conf;
  ASSERT_EQ(cli("resume " + sh_quote(b) + " --threads 1"), 0);
  EXPECT_HAS(read_text(b / "summary.json"), "\"steps\": 2500");
  EXPECT_HAS(read_text(b / "run.log"), "non-physics keys only: run.steps");
}

// The names of the files in folder d.
static std::set<std::string> file_names(const fs::path& d) {
  std::set<std::string> names;
  for (const auto& e : fs::directory_iterator(d)) names.insert(e.path().filename().string());
  return names;
}

// Run b's CSV records, compared byte for byte with run a's; returns how many a has.
static int expect_same_csv_records(const fs::path& a, const fs::path& b) {
  int compared = 0;
  for (const auto& e : fs::directory_iterator(a)) {
    if (e.path().extension() != ".csv") continue;
    EXPECT_EQ(read_text(b / e.path().filename()), read_text(e.path())) << e.path().filename();
    ++compared;
  }
  return compared;
}

// DIR (created) holding TEXT as DIR/silo.toml; returns that file.
static fs::path config_in(const fs::path& dir, const std::string& text) {
  fs::create_directories(dir);
  std::ofstream(dir / "silo.toml") << text;
  return dir / "silo.toml";
}

// A small adhesive (JKR + Thornton) silo of 200 spheres discharging under 100 g (4,000 steps).
static std::string adhesive_silo() {
  return R"(
[run]
dimension = 2
steps = 4000
progress_interval_s = 100.0
[time]
dt_fraction = 0.3
[physics]
gravity = [0.0, -1000.0]
[domain]
lo = [-0.0035, -0.004]
hi = [0.0035, 0.02]
[contact]
normal = "jkr"
tangential = "thornton_adhesive"
[[materials]]
name = "adhe"
density = 2650.0
youngs_modulus = 7.0e7
poisson_ratio = 0.25
friction = 0.35
surface_energy = 0.01
[[materials]]
name = "wall"
youngs_modulus = 7.0e10
poisson_ratio = 0.3
friction = 0.35
[silo]
width = 0.006
orifice_width = 0.003
floor_y = 0.0
material = "wall"
shutter = true
[particles.fill]
material = "adhe"
seed = 5
region_lo = [-0.0029, 0.0001]
region_hi = [0.0029, 0.015]
velocity_jitter = 0.05
classes = [ { diameter = 0.5e-3, count = 100 }, { diameter = 0.4e-3, count = 100 } ]
[discharge]
open_at_s = 0.001
removal_distance_m = 0.002
tracked_group = 1
tracked_interval_steps = 50
profile_heights_m = [0.001, 0.003]
snapshot_fractions = [0.2]
)";
}

// A small adhesive (JKR + Thornton) silo discharging under 100 g: the checkpoint falls in the
// middle of the discharge (shutter open, particles removed, recorders mid-record). The resumed
// run ends with the same digest and byte-identical discharge records (every CSV file).
TEST(Checkpoint, AdhesiveSiloDischargeResumeGivesIdenticalRecords) {
  const fs::path cfg = config_in(fresh_dir("silo"), adhesive_silo());
  const fs::path a = cfg.parent_path() / "straight", b = cfg.parent_path() / "split";
  ASSERT_EQ(cli("run " + sh_quote(cfg) + " --threads 1 --out " + sh_quote(a)), 0);
  ASSERT_EQ(cli("run " + sh_quote(cfg) + " --threads 1 --steps 2000 --out " + sh_quote(b)), 0);
  const auto ck = io::read_checkpoint(io::list_checkpoints(b.string()).at(0));
  EXPECT_LT(ck.particles.size(), ck.initial_particle_count);  // discharge under way
  EXPECT_EQ(ck.wall_enabled.back(), 0);                       // shutter open
  EXPECT_GT(column_nonzero(ck.pairs, "jkr_bonded"), 10u);
  ASSERT_EQ(cli("resume " + sh_quote(b) + " --threads 1"), 0);
  EXPECT_EQ(summary_digest(b), summary_digest(a));
  EXPECT_GE(expect_same_csv_records(a, b), 3);
}

// ---- kill -9 and signals -----------------------------------------------------------------------------

// A silo run stopped by SIGTERM writes no end snapshot (its resume goes on from that step: a
// run never stopped has no snapshot there, and the index would not list it), and its resume
// ends with the straight run's snapshot files and index.
TEST(Checkpoint, SigtermedSiloRunLeavesNoSnapshotTheStraightRunLacks) {
  const fs::path cfg = config_in(fresh_dir("silo_sigterm"),
                                 adhesive_silo() + "[snapshots]\ninterval_steps = 1000\n[checkpoint]\nevery_steps = 1500\n");
  const fs::path a = cfg.parent_path() / "straight", b = cfg.parent_path() / "stopped";
  ASSERT_EQ(cli("run " + sh_quote(cfg) + " --threads 1 --out " + sh_quote(a)), 0);
  // Signalled while its first checkpoint (step 1,500) is held open: it stops at that step.
  const pid_t pid = spawn({"run", cfg.string(), "--out", b.string(), "--threads", "1"},
                          {"GRANARIA_TEST_PAUSE_IN_CHECKPOINT_WRITE=0.5"});
  ASSERT_TRUE(wait_for([&] { return has_tmp(b); }, 30));
  ::kill(pid, SIGTERM);
  ASSERT_EQ(wait_exit(pid), io::kInterrupted);
  const std::string index = read_text(b / "snapshots.xdmf");
  for (const std::string& f : file_names(b / "snapshots")) EXPECT_HAS(index, f);  // every file written is indexed
  EXPECT_EQ(file_names(b / "snapshots"), (std::set<std::string>{"snap_000000000.h5", "snap_000001000.h5"}));
  ASSERT_EQ(cli("resume " + sh_quote(b) + " --threads 1"), 0);
  EXPECT_EQ(summary_digest(b), summary_digest(a));
  EXPECT_EQ(file_names(b / "snapshots"), file_names(a / "snapshots"));
  EXPECT_EQ(read_text(b / "snapshots.xdmf"), read_text(a / "snapshots.xdmf"));
}

// Held at its first checkpoint (step 1,500), a silo run loses its snapshot folder (a file now
// stands there): the snapshot of step 2,000 cannot be written. The run stops after that step
// with exit 1, a summary naming the error and the log naming the checkpoint to resume from --
// it writes none past it, as the recorders' state holds half a step's record. Once the folder
// is back, resume ends with the straight run's state, snapshots, index and records.
TEST(Checkpoint, ASnapshotThatCannotBeWrittenStopsTheRunAndItsResumeFinishesIt) {
  const fs::path cfg = config_in(fresh_dir("silo_snapfail"),
                                 adhesive_silo() + "[snapshots]\ninterval_steps = 1000\n[checkpoint]\nevery_steps = 1500\n");
  const fs::path a = cfg.parent_path() / "straight", b = cfg.parent_path() / "failed";
  // --steps below run.steps (4,000): the hint must keep that end.
  ASSERT_EQ(cli("run " + sh_quote(cfg) + " --threads 1 --steps 3500 --out " + sh_quote(a)), 0);
  const pid_t pid = spawn({"run", cfg.string(), "--out", b.string(), "--threads", "1", "--steps", "3500"},
                          {"GRANARIA_TEST_PAUSE_IN_CHECKPOINT_WRITE=0.5"});
  ASSERT_TRUE(wait_for([&] { return has_tmp(b); }, 30));
  fs::rename(b / "snapshots", b / "snapshots.away");
  std::ofstream(b / "snapshots") << "not a folder\n";
  ASSERT_EQ(wait_exit(pid), io::kError);
  const std::string summary = read_text(b / "summary.json"), log = read_text(b / "run.log");
  EXPECT_HAS(summary, "\"exit_reason\": \"output_error\"");
  EXPECT_HAS(summary, "\"error\": \"after step 2000: snapshots: ");
  EXPECT_HAS(summary, "\"steps\": 2000,");
  EXPECT_EQ(testing_docs::undocumented_summary_keys(summary), "");
  const auto ck = io::list_checkpoints(b.string());
  ASSERT_EQ(ck.size(), 1u);
  EXPECT_EQ(io::read_checkpoint(ck[0]).step, 1500u);
  EXPECT_HAS(log, "resume from " + ck[0] + " with: granaria resume " + b.string() + " --steps 3500\n");
  fs::remove(b / "snapshots");
  fs::rename(b / "snapshots.away", b / "snapshots");
  ASSERT_EQ(cli("resume " + sh_quote(b) + " --threads 1 --steps 3500"), 0);
  EXPECT_EQ(summary_digest(b), summary_digest(a));
  EXPECT_EQ(read_text(b / "snapshots.xdmf"), read_text(a / "snapshots.xdmf"));
  EXPECT_EQ(file_names(b / "snapshots"), file_names(a / "snapshots"));
  EXPECT_GE(file_names(a / "snapshots").size(), 3u);
  EXPECT_GE(expect_same_csv_records(a, b), 3);
}

// A snapshot that cannot be written at step 0 (a file stands at the folder's name) ends the run
// before its first step with exit 1, and run.log says why, not only stderr.
TEST(Checkpoint, AnOutputThatFailsAtTheStartIsNamedInTheRunLog) {
  const fs::path cfg = config_in(fresh_dir("silo_startfail"), adhesive_silo() + "[snapshots]\ninterval_steps = 1000\n");
  const fs::path b = cfg.parent_path() / "failed";
  fs::create_directories(b);
  std::ofstream(b / "snapshots") << "not a folder\n";
  EXPECT_EQ(cli("run " + sh_quote(cfg) + " --threads 1 --force --out " + sh_quote(b)), io::kError);
  EXPECT_HAS(read_text(b / "run.log"), "[error] snapshots at step 0: ");
  EXPECT_FALSE(fs::exists(b / "checkpoints" / io::checkpoint_file_name(0)));
}

// A silo run whose removed.csv cannot be written at its end (a folder stands at its temporary
// name) still writes every other file and its summary, which names the failure; it exits 1.
// Resume then writes the outputs again from the end's checkpoint, steps no further, and they
// are the straight run's.
TEST(Checkpoint, AnOutputThatCannotBeWrittenAtTheEndIsNamedAndResumeWritesItAgain) {
  const fs::path cfg = config_in(fresh_dir("silo_endfail"), adhesive_silo() + "[checkpoint]\nevery_steps = 1500\n");
  const fs::path a = cfg.parent_path() / "straight", b = cfg.parent_path() / "failed";
  ASSERT_EQ(cli("run " + sh_quote(cfg) + " --threads 1 --out " + sh_quote(a)), 0);
  const pid_t pid = spawn({"run", cfg.string(), "--out", b.string(), "--threads", "1"},
                          {"GRANARIA_TEST_PAUSE_IN_CHECKPOINT_WRITE=0.2"});
  ASSERT_TRUE(wait_for([&] { return has_tmp(b); }, 30));
  fs::create_directories(b / "removed.csv.tmp");
  ASSERT_EQ(wait_exit(pid), io::kError);
  const std::string summary = read_text(b / "summary.json");
  EXPECT_EQ(summary_digest(b), summary_digest(a));
  EXPECT_HAS(summary, "\"output_errors\": \"discharge: cannot write " + (b / "removed.csv.tmp").string());
  EXPECT_HAS(summary, "\"t_50\": ");  // the discharge's keys are there
  EXPECT_EQ(testing_docs::undocumented_summary_keys(summary), "");
  EXPECT_FALSE(fs::exists(b / "removed.csv"));
  for (const char* f : {"discharge.csv", "flow_rate.csv", "tracked.csv"})
    EXPECT_EQ(read_text(b / f), read_text(a / f)) << f;
  EXPECT_HAS(read_text(b / "run.log"), "1 failure(s) writing the outputs (above); once the cause is fixed, `granaria resume " + b.string() + "` writes them again from ");
  fs::remove(b / "removed.csv.tmp");
  const std::string step_before = io::list_checkpoints(b.string()).at(0);
  ASSERT_EQ(cli("resume " + sh_quote(b) + " --threads 1"), 0);
  EXPECT_EQ(io::list_checkpoints(b.string()).at(0), step_before);  // no step further
  EXPECT_EQ(summary_digest(b), summary_digest(a));
  EXPECT_EQ(read_text(b / "summary.json").find("output_errors"), std::string::npos);
  // The contact counts are the end state's, though this resume ran no step.
  auto line = [](const std::string& text, const std::string& key) {
    const auto at = text.find("\"" + key + "\": ");
    return at == std::string::npos ? std::string("none") : text.substr(at, text.find('\n', at) - at);
  };
  for (const char* k : {"pair_contacts", "wall_contacts"})
    EXPECT_EQ(line(read_text(b / "summary.json"), k), line(read_text(a / "summary.json"), k));
  EXPECT_NE(line(read_text(a / "summary.json"), "pair_contacts"), "\"pair_contacts\": 0,");
  EXPECT_GE(expect_same_csv_records(a, b), 3);
  // A second resume finds the summary its state's: nothing written.
  ASSERT_EQ(cli("resume " + sh_quote(b) + " --threads 1"), 0);
  EXPECT_HAS(read_text(b / "run.log"), "summary.json is this state's: nothing written");
}

TEST(Checkpoint, KillNineAtSeveralMomentsThenResumeReachesTheSameDigest) {
  const uint64_t total = 3000;
  const std::string text = hertz_md(total, "[checkpoint]\nevery_steps = 200\nkeep = 2\n");
  const fs::path root = fresh_dir("kill");
  fs::create_directories(root);
  const fs::path cfg = root / "scene.toml";
  std::ofstream(cfg) << text;
  const auto t0 = std::chrono::steady_clock::now();
  const std::string want = run_inproc(text, root / "straight", total, 1).state_digest;
  const double t_run = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  int n = 0;
  for (double delay : {0.0, 0.3 * t_run}) {  // right after the first checkpoint; about 1/3 in
    const fs::path run = root / ("k" + std::to_string(n++));
    const pid_t pid = spawn({"run", cfg.string(), "--out", run.string(), "--threads", "1"});
    ASSERT_TRUE(wait_for([&] { return !io::list_checkpoints(run.string()).empty(); }, 30));
    std::this_thread::sleep_for(std::chrono::duration<double>(delay));
    ::kill(pid, SIGKILL);
    wait_exit(pid);
    if (delay == 0.0) {
      EXPECT_FALSE(fs::exists(run / "summary.json"));  // killed mid-run
    }
    expect_all_checkpoints_verify(run);
    ASSERT_EQ(cli("resume " + sh_quote(run) + " --threads 1"), 0)
        << "after kill -9 at delay " << delay;
    EXPECT_EQ(summary_digest(run), want) << "after kill -9 at delay " << delay;
  }
  // Inside a checkpoint write: the writer pauses between fsync and rename; kill it there.
  const fs::path run = root / "in_write";
  const pid_t pid = spawn({"run", cfg.string(), "--out", run.string(), "--threads", "1"},
                          {"GRANARIA_TEST_PAUSE_IN_CHECKPOINT_WRITE=0.3"});
  ASSERT_TRUE(wait_for([&] { return !io::list_checkpoints(run.string()).empty() && has_tmp(run); }, 30));
  ::kill(pid, SIGKILL);
  wait_exit(pid);
  EXPECT_TRUE(has_tmp(run));  // the half-done write is only ever a .tmp file
  const auto before = io::list_checkpoints(run.string());
  ASSERT_FALSE(before.empty());
  expect_all_checkpoints_verify(run);
  ASSERT_EQ(cli("resume " + sh_quote(run) + " --threads 1"), 0);
  EXPECT_EQ(summary_digest(run), want);
  EXPECT_FALSE(has_tmp(run));  // the next write cleared the leftover
}

TEST(Checkpoint, SigtermFinishesTheStepCheckpointsAndExitsInterrupted) {
  const uint64_t total = 3000;
  const std::string text = hertz_md(total, "[checkpoint]\nevery_steps = 500\n");
  const fs::path root = fresh_dir("sigterm");
  fs::create_directories(root);
  const fs::path cfg = root / "scene.toml";
  std::ofstream(cfg) << text;
  const std::string want = run_inproc(text, root / "straight", total, 1).state_digest;
  const fs::path run = root / "run";
  const pid_t pid = spawn({"run", cfg.string(), "--out", run.string(), "--threads", "1"});
  ASSERT_TRUE(wait_for([&] { return !io::list_checkpoints(run.string()).empty(); }, 30));
  ::kill(pid, SIGTERM);
  const int code = wait_exit(pid);
  if (code == io::kOk) GTEST_SKIP() << "the run finished before the signal arrived";
  EXPECT_EQ(code, io::kInterrupted);
  const std::string summary = read_text(run / "summary.json");
  EXPECT_HAS(summary, "\"exit_reason\": \"interrupted\"");
  EXPECT_HAS(read_text(run / "run.log"), "resume with: granaria resume");
  // The checkpoint is of the step the run stopped at.
  const auto ck = io::read_checkpoint(io::list_checkpoints(run.string()).at(0));
  EXPECT_HAS(summary, "\"steps\": " + std::to_string(ck.step));
  ASSERT_EQ(cli("resume " + sh_quote(run) + " --threads 1"), 0);
  EXPECT_EQ(summary_digest(run), want);
}

// A run started with --steps below run.steps and stopped (here: a crash after step 1,000,
// its later checkpoints and summary never written) resumes, by default, to the end it was
// started for -- what `resume with: granaria resume DIR` in its log promises -- not to
// run.steps; and reaches the same state as the run never stopped.
TEST(Checkpoint, ResumeEndsWhereTheStoppedRunWasToEnd) {
  const std::string text = hertz_md(5000, "[checkpoint]\nevery_steps = 500\nkeep = 20\n");
  const fs::path a = fresh_dir("endstep_straight"), b = fresh_dir("endstep");
  const auto want = run_inproc(text, a, 3000, 1);
  run_inproc(text, b, 3000, 1);
  for (const auto& f : io::list_checkpoints(b.string()))
    if (io::read_checkpoint(f).step > 1000) fs::remove(f);
  fs::remove(b / "summary.json");
  ASSERT_EQ(io::read_checkpoint(io::list_checkpoints(b.string()).at(0)).end_step, 3000u);
  const auto r = resume_inproc(b, -1, 1);
  EXPECT_EQ(r.steps, 3000u);
  EXPECT_EQ(r.exit_reason, "step_limit");
  EXPECT_EQ(summary_digest(b), want.state_digest);
  // Without --steps the end is run.steps, as config.toml has it when resumed (it may be edited).
  const fs::path c = fresh_dir("endstep_edited");
  run_inproc(text, c, 5000, 1);
  for (const auto& f : io::list_checkpoints(c.string()))
    if (io::read_checkpoint(f).step > 1000) fs::remove(f);
  ASSERT_EQ(io::read_checkpoint(io::list_checkpoints(c.string()).at(0)).end_step, 0u);
  std::string conf = read_text(c / "config.toml");
  conf.replace(conf.find("steps = 5000"), 12, "steps = 1500");
  std::ofstream(c / "config.toml") << conf;
  EXPECT_EQ(resume_inproc(c, -1, 1).steps, 1500u);
}

// ---- cadence, keep, recorders ------------------------------------------------------------------------

TEST(Checkpoint, CadenceKeepsTheNewestK) {
  const fs::path d = fresh_dir("keep");
  run_inproc(hertz_md(1000, "[checkpoint]\nevery_steps = 100\nkeep = 3\n"), d, 1050, 1);
  const auto files = io::list_checkpoints(d.string());
  ASSERT_EQ(files.size(), 3u);
  EXPECT_EQ(fs::path(files[0]).filename(), "ckpt_000000001050.h5");  // the end of the run
  EXPECT_EQ(fs::path(files[1]).filename(), "ckpt_000000001000.h5");
  EXPECT_EQ(fs::path(files[2]).filename(), "ckpt_000000000900.h5");
  EXPECT_HAS(read_text(d / "summary.json"), "\"checkpoints_written\": 11");
}

TEST(Checkpoint, ForcedFreshRunMovesAnEarlierRunsCheckpointsAside) {
  const fs::path d = fresh_dir("force");
  run_inproc(hertz_md(400), d, 400, 1);
  const auto rc = io::load_config_text(hertz_md(400), "f.toml");
  io::RunOptions opt;
  opt.out = d.string(), opt.steps = 200, opt.force = true, opt.console = false, opt.threads = 1;
  io::run_simulation(rc, opt);
  const auto files = io::list_checkpoints(d.string());
  ASSERT_EQ(files.size(), 1u);  // only the new run's: resume cannot pick the old step 400
  EXPECT_EQ(fs::path(files[0]).filename(), "ckpt_000000000200.h5");
  // The earlier run's summary too: summary.json is this run's own.
  int moved = 0;
  for (const auto& e : fs::directory_iterator(d)) {
    const std::string f = e.path().filename().string();
    moved += f.rfind("checkpoints.replaced-", 0) == 0;
    if (f.rfind("summary.replaced-", 0) == 0) {
      ++moved;
      EXPECT_HAS(read_text(e.path()), "\"steps\": 400,");
    }
  }
  EXPECT_EQ(moved, 2);
  EXPECT_HAS(read_text(d / "summary.json"), "\"steps\": 200,");
}

TEST(Checkpoint, ConfigSectionIsValidated) {
  for (const char* bad : {"checkpoint.keep=0", "checkpoint.every_steps=-1",
                          "checkpoint.every_wall_seconds=-5", "checkpoint.often=1"}) {
    const std::string m = error_of([&] { (void)io::load_config_text(hertz_md(10), "c.toml", {bad}); });
    EXPECT_HAS(m, "c.toml");
    EXPECT_HAS(m, "checkpoint.");
  }
  const auto rc = io::load_config_text(hertz_md(10), "c.toml");
  EXPECT_EQ(rc.checkpoint.every_steps, 0u);
  EXPECT_EQ(rc.checkpoint.every_wall_seconds, 600.0);
  EXPECT_EQ(rc.checkpoint.keep, 3);
  EXPECT_HAS(rc.resolved_toml, "every_wall_seconds");
}

namespace {
struct FakeRecorder : io::Recorder {
  std::string n;
  std::vector<io::NamedArray> s;
  std::string name() const override { return n; }
  std::vector<io::NamedArray> state() const override { return s; }
  void restore(const std::vector<io::NamedArray>& a) override { s = a; }
};
}  // namespace

TEST(Checkpoint, RecorderStateAndEveryParticleArrayRoundTrip) {
  const auto rc = io::load_config_text(hertz_md(200), "r.toml");
  auto sim = make_simulation(rc.scene);
  sim->run(200, {});
  std::vector<std::unique_ptr<io::Recorder>> recs;
  auto r1 = std::make_unique<FakeRecorder>();
  r1->n = "discharge";
  r1->s = {{"ids", "1", {3, 1, 4, 1, 5}}, {"times", "s", {0.1, 0.2}}, {"empty", "1", {}}};
  auto r2 = std::make_unique<FakeRecorder>();
  r2->n = "tracked";
  recs.push_back(std::move(r1));
  recs.push_back(std::move(r2));
  const fs::path d = fresh_dir("rec");
  const std::string path = io::write_checkpoint(d.string(), *sim, rc, recs, 3, 12345);
  const auto ck = io::read_checkpoint(path);
  EXPECT_EQ(ck.end_step, 12345u);  // resume's default end
  ASSERT_EQ(ck.recorders.size(), 2u);
  EXPECT_EQ(ck.recorders[0].first, "discharge");
  ASSERT_EQ(ck.recorders[0].second.size(), 3u);
  EXPECT_EQ(ck.recorders[0].second[0].values, (std::vector<double>{3, 1, 4, 1, 5}));
  EXPECT_EQ(ck.recorders[0].second[1].unit, "s");
  EXPECT_TRUE(ck.recorders[1].second.empty());
  // Particle arrays: identical bits in store order, each with a unit attribute.
  bool all_equal = true;
  ck.particles.for_each_field([&](std::string_view name, const auto& v) {
    const auto* live = &v;
    sim->particles().for_each_field([&](std::string_view n2, const auto& w) {
      if (n2 == name) {
        using A = std::decay_t<decltype(*live)>;
        using B = std::decay_t<decltype(w)>;
        if constexpr (std::is_same_v<A, B>) all_equal = all_equal && (*live == w);
      }
    });
  });
  EXPECT_TRUE(all_equal);
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  ASSERT_GE(f, 0);
  sim->particles().for_each_field([&](std::string_view name, const auto&) {
    const std::string p = "/particles/" + std::string(name);
    const hid_t ds = H5Dopen2(f, p.c_str(), H5P_DEFAULT);
    ASSERT_GE(ds, 0) << p;
    EXPECT_GT(H5Aexists(ds, "unit"), 0) << p;
    const hid_t a = H5Aopen(ds, "unit", H5P_DEFAULT);
    const hid_t t = H5Aget_type(a);
    EXPECT_GT(H5Tget_size(t), 0u);
    std::string u(H5Tget_size(t), '\0');
    H5Aread(a, t, u.data());
    EXPECT_NE(u[0], '\0') << p << " has an empty unit: add it to particle_unit() in io/checkpoint.cpp";
    H5Tclose(t), H5Aclose(a), H5Dclose(ds);
  });
  H5Fclose(f);
  // Restore into a fresh simulation: digest equal, recorders restored.
  auto sim2 = make_simulation(rc.scene);
  std::vector<std::unique_ptr<io::Recorder>> recs2;
  for (const char* n : {"discharge", "tracked"}) {
    auto r = std::make_unique<FakeRecorder>();
    r->n = n;
    recs2.push_back(std::move(r));
  }
  io::check_checkpoint_fits(ck, rc, *sim2);
  io::restore_checkpoint(ck, *sim2, recs2);
  EXPECT_EQ(state_digest(*sim2), state_digest(*sim));
  EXPECT_EQ(static_cast<FakeRecorder&>(*recs2[0]).s[0].values, (std::vector<double>{3, 1, 4, 1, 5}));
  // A recorder the config creates but the checkpoint lacks, and the reverse, are refused.
  recs2.pop_back();
  EXPECT_HAS(error_of([&] { io::restore_checkpoint(ck, *sim2, recs2); }), "recorder 'tracked'");
}

// A silo removes discharged particles and opens its shutter: the store shrinks (ids keep their
// values, the id space does not) and a wall flag changes; both must survive a checkpoint.
TEST(Checkpoint, ResumeAfterParticleRemovalAndWallToggleIsBitIdentical) {
  const std::string lid =
      "[[walls]]\nname = \"lid\"\ntype = \"plane\"\npoint = [0.0, 0.0195]\nnormal = [0.0, -1.0]\n"
      "material = \"wall\"\n";
  // 30 g: holes left by the removal cause no violent impacts
  const auto rc = io::load_config_text(hertz_md(1000, lid), "rm.toml", {"physics.gravity=[0.0, -300.0]"});
  auto a = make_simulation(rc.scene);
  a->run(300, {});
  std::vector<char> keep(a->particles().size(), 1);
  for (size_t k = 0; k < keep.size(); k += 7) keep[k] = 0;  // every 7th store slot
  a->remove_particles(keep);
  a->set_wall_enabled(3, false);
  a->run(300, {});
  std::vector<std::unique_ptr<io::Recorder>> none;
  const fs::path d = fresh_dir("removal");
  const auto ck = io::read_checkpoint(io::write_checkpoint(d.string(), *a, rc, none, 3, rc.steps));
  EXPECT_EQ(ck.particles.size(), a->particles().size());
  auto b = make_simulation(rc.scene);
  io::check_checkpoint_fits(ck, rc, *b);
  io::restore_checkpoint(ck, *b, none);
  EXPECT_FALSE(b->wall_enabled(3));
  EXPECT_EQ(state_digest(*b), state_digest(*a));
  omp_set_num_threads(1);
  b->run(400, {});
  omp_set_num_threads(2);
  a->run(400, {});
  EXPECT_EQ(state_digest(*b), state_digest(*a));
}

// ---- damaged files: each gives its own clear error -----------------------------------------------------

TEST(CheckpointDamage, CorruptBytesAreDetectedBeforeParsing) {
  const fs::path p = damaged_copy("bytes");
  const auto size = fs::file_size(p);
  for (uint64_t off : {uint64_t(600), size / 2, size - 10}) {
    fs::copy_file(good_checkpoint(), p, fs::copy_options::overwrite_existing);
    std::fstream f(p, std::ios::in | std::ios::out | std::ios::binary);
    f.seekg(std::streamoff(off));
    char c;
    f.get(c);
    f.seekp(std::streamoff(off));
    f.put(char(c ^ 0x5a));
    f.close();
    const std::string m = error_of([&] { (void)io::read_checkpoint(p.string()); });
    EXPECT_HAS(m, p.string());
    EXPECT_HAS(m, "corrupt");
  }
}

TEST(CheckpointDamage, TruncatedFile) {
  const fs::path p = damaged_copy("trunc");
  fs::resize_file(p, fs::file_size(p) / 2);
  const std::string m = error_of([&] { (void)io::read_checkpoint(p.string()); });
  EXPECT_HAS(m, p.string());
  EXPECT_HAS(m, "truncated");
  fs::resize_file(p, 100);
  EXPECT_HAS(error_of([&] { (void)io::read_checkpoint(p.string()); }), "not an HDF5 file");
}

TEST(CheckpointDamage, NotHdf5AndPlainHdf5) {
  const fs::path d = fresh_dir("nothdf5");
  fs::create_directories(d);
  const fs::path p = d / "ckpt_000000000001.h5";
  std::ofstream(p) << std::string(4000, 'x');
  EXPECT_HAS(error_of([&] { (void)io::read_checkpoint(p.string()); }), "not an HDF5 file");
  const fs::path q = d / "plain.h5";
  H5Fclose(H5Fcreate(q.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT));
  EXPECT_HAS(error_of([&] { (void)io::read_checkpoint(q.string()); }), "not a Granaria checkpoint");
  EXPECT_HAS(error_of([&] { (void)io::read_checkpoint((d / "absent.h5").string()); }), "cannot open");
}

TEST(CheckpointDamage, WrongFormatVersion) {
  const fs::path p = damaged_copy("version");
  edit_h5(p, [](hid_t f) {
    const hid_t a = H5Aopen(f, "format_version", H5P_DEFAULT);
    const int32_t v = 2;
    H5Awrite(a, H5T_NATIVE_INT32, &v);
    H5Aclose(a);
  });
  const std::string m = error_of([&] { (void)io::read_checkpoint(p.string()); });
  EXPECT_HAS(m, p.string());
  EXPECT_HAS(m, "format version 2");
}

TEST(CheckpointDamage, MissingDatasetWrongLengthWrongType) {
  const fs::path p = damaged_copy("struct");
  const auto ck = io::read_checkpoint(p.string());
  const size_t n = ck.particles.size();
  edit_h5(p, [](hid_t f) { H5Ldelete(f, "/clock/dt", H5P_DEFAULT); });
  EXPECT_HAS(error_of([&] { (void)io::read_checkpoint(p.string()); }), "missing dataset /clock/dt");

  fs::copy_file(good_checkpoint(), p, fs::copy_options::overwrite_existing);
  edit_h5(p, [&](hid_t f) {
    replace_dataset(f, "/particles/x", H5T_NATIVE_DOUBLE, std::vector<double>(n - 1, 0.0));
  });
  std::string m = error_of([&] { (void)io::read_checkpoint(p.string()); });
  EXPECT_HAS(m, "dataset /particles/x has " + std::to_string(n - 1) + " elements, expected " +
                    std::to_string(n));

  fs::copy_file(good_checkpoint(), p, fs::copy_options::overwrite_existing);
  edit_h5(p, [&](hid_t f) {
    replace_dataset(f, "/particles/vx", H5T_NATIVE_INT32, std::vector<int32_t>(n, 0));
  });
  m = error_of([&] { (void)io::read_checkpoint(p.string()); });
  EXPECT_HAS(m, "dataset /particles/vx has type i32, expected f64");

  fs::copy_file(good_checkpoint(), p, fs::copy_options::overwrite_existing);
  const size_t m_pairs = ck.pairs.a.size();
  edit_h5(p, [&](hid_t f) {
    replace_dataset(f, "/contacts/pair/history/md_branch", H5T_NATIVE_DOUBLE,
                    std::vector<double>(m_pairs + 3, 0.0));
  });
  EXPECT_HAS(error_of([&] { (void)io::read_checkpoint(p.string()); }),
             "dataset /contacts/pair/history/md_branch has " + std::to_string(m_pairs + 3));
}

TEST(CheckpointDamage, ChangedDataFailsTheDatasetChecksum) {
  const fs::path p = damaged_copy("checksum");
  edit_h5(p, [](hid_t f) {
    const hid_t ds = H5Dopen2(f, "/particles/y", H5P_DEFAULT);
    std::vector<double> v(size_t(H5Sget_simple_extent_npoints(H5Dget_space(ds))));
    H5Dread(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data());
    v[7] = std::nextafter(v[7], 1.0);
    H5Dwrite(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data());
    H5Dclose(ds);
  });
  EXPECT_HAS(error_of([&] { (void)io::read_checkpoint(p.string()); }), "dataset checksum mismatch");
}

// Resuming a run already at its end step runs nothing and writes nothing: its checkpoint and
// its summary (with the run's timings) stay byte for byte.
TEST(Checkpoint, ResumingARunAtItsEndStepWritesNothing) {
  const fs::path d = fresh_dir("atend");
  const auto done = run_inproc(hertz_md(400), d, 400, 1);
  ASSERT_EQ(done.exit_reason, "completed");
  auto files = [&] { return testing_scratch::files_but_log(d); };
  const auto before = files();
  const auto again = resume_inproc(d, 400, 2);
  EXPECT_EQ(again.steps, 400u);
  EXPECT_EQ(again.exit_reason, "completed");
  EXPECT_EQ(again.state_digest, done.state_digest);
  EXPECT_TRUE(files() == before) << "a resume at the end step changed the run's files";
  EXPECT_HAS(read_text(d / "run.log"), "no step left to run");
}

TEST(CheckpointDamage, ConfigHashMismatchAndLawMismatchAreRefused) {
  const fs::path d = fresh_dir("confmismatch");
  run_inproc(hertz_md(600), d, 300, 1);
  const std::string conf = read_text(d / "config.toml");
  // Sets one key of the run's config.toml (as a user editing it would).
  auto edit = [&](const std::function<void(toml::table&)>& f) {
    toml::table t = toml::parse(conf);
    f(t);
    std::ofstream(d / "config.toml") << t << "\n";
  };
  edit([](toml::table& t) {
    t["materials"].as_array()->get(0)->as_table()->insert_or_assign("friction", 0.36);
  });
  std::string m = error_of([&] { resume_inproc(d, 600, 1); });
  EXPECT_HAS(m, "config hash mismatch");
  EXPECT_HAS(m, "materials[0].friction");
  EXPECT_EQ(io::list_checkpoints(d.string()).size(), 1u);  // nothing deleted or moved
  edit([](toml::table& t) { t["contact"].as_table()->insert_or_assign("tangential", "mindlin_noslip"); });
  m = error_of([&] { resume_inproc(d, 600, 1); });
  EXPECT_HAS(m, "law mismatch");
  EXPECT_HAS(m, "hertz + mindlin_deresiewicz");
  // Non-physics keys may change.
  edit([](toml::table& t) {
    t["run"].as_table()->insert_or_assign("progress_interval_s", 50.0);
    t["checkpoint"].as_table()->insert_or_assign("keep", 5);
  });
  EXPECT_EQ(resume_inproc(d, 600, 1).steps, 600u);
  EXPECT_TRUE(io::physics_config_differences(conf, conf).empty());
}

TEST(CheckpointDamage, ResumeFallsBackToThePreviousGoodCheckpointAndRefusesWhenNoneVerifies) {
  const uint64_t total = 800;
  const std::string text = hertz_md(total, "[checkpoint]\nevery_steps = 200\n");
  const fs::path a = fresh_dir("fb_straight"), b = fresh_dir("fb_split");
  const std::string want = run_inproc(text, a, total, 1).state_digest;
  run_inproc(text, b, 600, 1);
  auto files = io::list_checkpoints(b.string());
  ASSERT_EQ(files.size(), 3u);  // 600, 400, 200
  fs::resize_file(files[0], fs::file_size(files[0]) - 1000);  // newest truncated
  // No good one at all: refused, nothing deleted.
  const fs::path c = fresh_dir("fb_none");
  fs::create_directories(c / "checkpoints");
  fs::copy_file(b / "config.toml", c / "config.toml");
  fs::copy_file(files[0], c / "checkpoints" / fs::path(files[0]).filename());
  std::ofstream(c / "checkpoints" / "ckpt_000000000100.h5") << "garbage";
  std::string m = error_of([&] { resume_inproc(c, total, 1); });
  EXPECT_HAS(m, "no checkpoint in");
  EXPECT_HAS(m, "truncated");
  EXPECT_HAS(m, "not an HDF5 file");
  EXPECT_EQ(io::list_checkpoints(c.string()).size(), 2u);
  // With an older good one: it is used, the bad one reported and moved aside.
  const auto r = resume_inproc(b, total, 1);
  EXPECT_EQ(r.state_digest, want);
  const std::string log = read_text(b / "run.log");
  EXPECT_HAS(log, "checkpoint rejected");
  EXPECT_HAS(log, fs::path(files[0]).filename().string());
  EXPECT_HAS(log, "truncated");
  EXPECT_TRUE(fs::exists(files[0] + ".bad"));
}

TEST(CheckpointDamage, InfoReportsAndNeverThrows) {
  bool ok = false;
  std::string s = io::checkpoint_info(good_checkpoint().string(), &ok);
  EXPECT_TRUE(ok);
  for (const char* k : {"step: 300", "particles: 250", "pair_contacts:", "config_sha256:",
                        "(0 of 250 particles removed)",
                        "format_version: 1", "law: hertz + mindlin_deresiewicz", "verifies"})
    EXPECT_HAS(s, k);
  const fs::path p = damaged_copy("info");
  fs::resize_file(p, 5000);
  s = io::checkpoint_info(p.string(), &ok);
  EXPECT_FALSE(ok);
  EXPECT_HAS(s, "DOES NOT VERIFY");
}

// A file built in memory with an object left open (a write that threw before closing its
// dataset) still closes and hands its buffer over: the driver must not outlive the file, whose
// callbacks' data it points to.
TEST(MemoryFile, AnObjectLeftOpenStillClosesTheFileAndHandsItsBytesOver) {
  io::h5::MemoryFile f;
  const hid_t g = H5Gcreate2(f, "left_open", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  ASSERT_GE(g, 0);
  const io::h5::Image img = f.image();  // g is never closed by us
  ASSERT_GE(img.size(), 8u);
  EXPECT_EQ(std::string(reinterpret_cast<const char*>(img.data()) + 1, 3), "HDF");
  EXPECT_LT(H5Iis_valid(g), 1);  // closed with the file
}
