// The granaria command line end to end: thread-count identity of the quick scene, refusal to
// overwrite a run folder, exit codes for bad input.
#include <gtest/gtest.h>
#include <sched.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "io/bench.hpp"
#include "physics/lanes.hpp"  // cpu_has_eight_lanes
#include "summary_keys.hpp"

namespace fs = std::filesystem;

namespace {

int sh(const std::string& cmd) {
  const int rc = std::system((cmd + " >/dev/null 2>&1").c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

int cpus_available() {  // in this process's affinity mask
  cpu_set_t mask;
  CPU_ZERO(&mask);
  return sched_getaffinity(0, sizeof mask, &mask) == 0 ? CPU_COUNT(&mask) : 0;
}

std::string read(const fs::path& p) {
  std::ifstream f(p);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

std::string json_string(const std::string& json, const std::string& key) {
  std::smatch m;
  std::regex re("\"" + key + "\": \"([^\"]*)\"");
  return std::regex_search(json, m, re) ? m[1].str() : "";
}

double json_number(const std::string& json, const std::string& key) {
  std::smatch m;
  std::regex re("\"" + key + "\": (-?[0-9.eE+-]+)");
  return std::regex_search(json, m, re) ? std::stod(m[1].str()) : std::nan("");
}

fs::path tmpdir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("granaria_cli_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  return d;
}

const std::string bin = GRANARIA_BINARY;
const std::string quick = std::string(GRANARIA_SOURCE_DIR) + "/configs/quick.toml";

}  // namespace

TEST(Cli, QuickSceneDigestIsTheSameFor1And2Threads) {
  const fs::path d = tmpdir("threads");
  // The 400 spheres would run on one thread by default (run.min_particles_per_thread = 450).
  const std::string all = " --set run.min_particles_per_thread=0";
  ASSERT_EQ(sh(bin + " run " + quick + all + " --steps 4000 --threads 1 --out " + (d / "t1").string()), 0);
  ASSERT_EQ(sh(bin + " run " + quick + all + " --steps 4000 --threads 2 --out " + (d / "t2").string()), 0);
  ASSERT_EQ(sh(bin + " run " + quick + " --steps 4000 --threads 2 --out " + (d / "t3").string()), 0);
  const std::string s1 = read(d / "t1" / "summary.json"), s2 = read(d / "t2" / "summary.json");
  const std::string s3 = read(d / "t3" / "summary.json");
  EXPECT_EQ(json_string(s1, "state_digest").size(), 64u);
  EXPECT_EQ(json_string(s1, "state_digest"), json_string(s2, "state_digest"));
  EXPECT_EQ(json_string(s3, "state_digest"), json_string(s2, "state_digest"));
  EXPECT_NE(s2.find("\"fewer_thread_steps\": 0"), std::string::npos) << s2;
  EXPECT_NE(s3.find("\"fewer_thread_steps\": 4000"), std::string::npos) << s3;
  EXPECT_EQ(json_string(s1, "exit_reason"), "step_limit");
  EXPECT_NE(s1.find("\"threads\": 1"), std::string::npos);
  EXPECT_NE(s2.find("\"threads\": 2"), std::string::npos);
  EXPECT_NE(s1.find("\"forces_s\": "), std::string::npos);  // the phase times (docs/cli.md)
  EXPECT_EQ(granaria::testing_docs::undocumented_summary_keys(s1), "") << "summary.json keys not in docs/cli.md";
  EXPECT_TRUE(fs::exists(d / "t1" / "config.toml"));
  EXPECT_TRUE(fs::exists(d / "t1" / "run.log"));
  fs::remove_all(d);
}

// The eight-lane forms (the integration, the pair loop's range test, quasi-2D M&D, with
// Thornton's peeled contacts, and JKR's Newton, where the CPU has AVX-512) and the narrower
// ones give the same state, in quasi-2D (quick, hard, adhe) and in 3D with damping (hard3d);
// summary.json names the integration's form.
TEST(Cli, EightAndTwoLaneFormsGiveTheSameState) {
#if defined(GRANARIA_EIGHT_LANES)
  if (!granaria::cpu_has_eight_lanes()) GTEST_SKIP() << "this CPU has no AVX-512F/VL or BMI2: no eight-lane forms";
#else
  GTEST_SKIP() << "not an x86-64 GCC build: no eight-lane form";
#endif
  const fs::path d = tmpdir("lanes");
  const std::string cfgs = std::string(GRANARIA_SOURCE_DIR) + "/configs/";
  // quick and hard3d: the integration and range test; hard: M&D's octets; adhe: JKR's, and
  // M&D's for Thornton's peeled contacts (a few spans of these 1,500 steps hold four or more).
  for (const auto& [cfg, steps] : {std::pair{quick, 2000}, std::pair{cfgs + "hard3d.toml", 300},
                                   std::pair{cfgs + "hard.toml", 1500}, std::pair{cfgs + "adhe.toml", 1500}}) {
    const std::string run = " run " + cfg + " --steps " + std::to_string(steps) + " --threads 2 --out ";
    ASSERT_EQ(sh(bin + run + (d / "eight").string() + " --force"), 0);
    ASSERT_EQ(sh("GRANARIA_EIGHT_LANES=0 " + bin + run + (d / "two").string() + " --force"), 0);
    const std::string s8 = read(d / "eight" / "summary.json"), s2 = read(d / "two" / "summary.json");
    SCOPED_TRACE(cfg);
    EXPECT_EQ(json_number(s8, "integration_lanes"), 8.0);
    EXPECT_EQ(json_number(s2, "integration_lanes"), 2.0);
    EXPECT_EQ(json_string(s8, "state_digest").size(), 64u);
    EXPECT_EQ(json_string(s8, "state_digest"), json_string(s2, "state_digest"));
  }
  fs::remove_all(d);
}

// granaria bench ARGS --json into folder d: the JSON's rows, one string each (empty if it failed).
static std::vector<std::string> bench_rows(const fs::path& d, const std::string& args) {
  fs::create_directories(d);
  const fs::path js = d / "bench.json";
  std::vector<std::string> rows;
  if (sh(bin + " bench --scene " + args + " --json " + js.string()) != 0) return rows;
  const std::string j = read(js);
  for (size_t at = j.find("\"scene\""), next; at != std::string::npos; at = next)
    next = j.find("\"scene\"", at + 1), rows.push_back(j.substr(at, next == std::string::npos ? next : next - at));
  return rows;
}

// granaria bench: one row per thread count, the same state at 1 and 2 threads, and phase
// times (docs/cli.md) that are disjoint parts of the measured run: their sum cannot exceed its
// wall time, and the untimed rest (thread start-up, the step's bookkeeping) is small.
TEST(Cli, BenchPhasesArePartsOfTheRunAndThreadCountsGiveTheSameState) {
  const fs::path d = tmpdir("bench");
  const std::vector<std::string> rows = bench_rows(d, "hard --threads 1,2 --steps 200 --repeat 1");
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(json_string(rows[0], "state_digest"), json_string(rows[1], "state_digest"));
  EXPECT_EQ(json_string(rows[0], "state_digest").size(), 64u);
  for (const std::string& r : rows) EXPECT_NE(r.find("\"state_digests_agree\": true"), std::string::npos) << r;
  for (const std::string& r : rows) {
    const double steps = json_number(r, "steps"), n = json_number(r, "particles");
    const double wall = steps * n / json_number(r, "particle_steps_per_s");
    double sum = 0;
    for (const char* k : {"sort_s", "detect_s", "forces_s", "gather_s", "integrate_s", "recorders_s", "energy_check_s"}) {
      const double v = json_number(r, k);
      EXPECT_GE(v, 0.0) << k << "\n" << r;
      sum += v;
    }
    EXPECT_GT(json_number(r, "gather_s"), 0.0) << r;
    EXPECT_GT(json_number(r, "integrate_s"), 0.0) << r;
    EXPECT_DOUBLE_EQ(json_number(r, "gather_and_integrate_s"),
                     json_number(r, "gather_s") + json_number(r, "integrate_s"));
    EXPECT_LE(json_number(r, "neighbour_list_build_s"), json_number(r, "detect_s"));
    EXPECT_LE(sum, wall * (1 + 1e-6)) << r;
    EXPECT_GE(sum, 0.9 * wall) << r;
  }
  fs::remove_all(d);
}

// granaria bench's rounds (io/bench.cpp): each thread count's rate per round, its median as the
// rate, and the speed-up as the median over rounds of the ratio within the round (exactly 1 for
// the first thread count), beside the ratio of the medians.
TEST(Cli, BenchSpeedupIsTheMedianOfTheRoundsRatios) {
  const fs::path d = tmpdir("bench_rounds");
  const std::vector<std::string> rows = bench_rows(d, "quick --threads 1,2 --steps 100 --repeat 3");
  ASSERT_EQ(rows.size(), 2u);
  auto rates = [](const std::string& r) {  // "round_rates": [a, b, c]
    std::vector<double> v;
    const size_t at = r.find("\"round_rates\": ["), end = r.find(']', at);
    if (at == std::string::npos || end == std::string::npos) return v;
    std::istringstream in(r.substr(at + 16, end - at - 16));
    for (std::string x; std::getline(in, x, ',');) v.push_back(std::stod(x));
    return v;
  };
  auto median3 = [](std::vector<double> v) { std::sort(v.begin(), v.end()); return v[1]; };
  const std::vector<double> r1 = rates(rows[0]), r2 = rates(rows[1]);
  ASSERT_EQ(r1.size(), 3u) << rows[0];
  ASSERT_EQ(r2.size(), 3u) << rows[1];
  EXPECT_EQ(json_number(rows[0], "particle_steps_per_s"), median3(r1));
  EXPECT_EQ(json_number(rows[1], "particle_steps_per_s"), median3(r2));
  EXPECT_EQ(json_number(rows[0], "speedup"), 1.0);
  EXPECT_EQ(json_number(rows[1], "speedup"), median3({r2[0] / r1[0], r2[1] / r1[1], r2[2] / r1[2]}));
  EXPECT_EQ(json_number(rows[1], "speedup_of_medians"), median3(r2) / median3(r1));
  EXPECT_EQ(json_number(rows[1], "efficiency"), json_number(rows[1], "speedup") / 2);
  fs::remove_all(d);
}

// --cpu-capacity: each round also runs one thread pinned to each CPU; the 2-thread row's
// capacity_efficiency is the median over the rounds of its rate over the two pinned rates'
// sum in the same round (the 1-thread row has none: its CPU is not known).
TEST(Cli, BenchCpuCapacityIsTheTeamsRateOverItsCpusSummedRates) {
  if (cpus_available() < 2) GTEST_SKIP() << "fewer than 2 CPUs available to this process";
  const fs::path d = tmpdir("bench_capacity");
  fs::create_directories(d);
  const fs::path js = d / "bench.json";
  ASSERT_EQ(sh("(" + bin + " bench --scene quick --threads 1,2 --steps 100 --repeat 3 --cpu-capacity --json " +
               js.string() + " > " + (d / "out").string() + ")"), 0);
  const std::string j = read(js), out = read(d / "out");
  auto rates_at = [&](size_t at) {  // the "round_rates": [a, b, c] from at on
    std::vector<double> v;
    at = j.find("\"round_rates\": [", at);
    if (at == std::string::npos) return std::make_pair(v, at);
    const size_t end = j.find(']', at);
    std::istringstream in(j.substr(at + 16, end - at - 16));
    for (std::string x; std::getline(in, x, ',');) v.push_back(std::stod(x));
    return std::make_pair(v, end);
  };
  const size_t cap = j.find("\"cpu_capacity\"");
  ASSERT_NE(cap, std::string::npos) << j;
  const auto [r1, e1] = rates_at(0);
  const auto [r2, e2] = rates_at(e1);
  const auto [c0, e3] = rates_at(cap);
  const auto [c1, e4] = rates_at(e3);
  ASSERT_TRUE(r1.size() == 3 && r2.size() == 3 && c0.size() == 3 && c1.size() == 3) << j;
  ASSERT_LT(e2, cap);
  std::vector<double> ratios;
  for (size_t r = 0; r < 3; ++r) ratios.push_back(r2[r] / (c0[r] + c1[r]));
  std::sort(ratios.begin(), ratios.end());
  const std::string rows = j.substr(0, cap);
  const size_t second = rows.find("\"threads\": 2");
  ASSERT_NE(second, std::string::npos) << j;
  EXPECT_EQ(rows.substr(0, second).find("capacity_efficiency"), std::string::npos) << j;
  EXPECT_EQ(json_number(rows.substr(second), "capacity_efficiency"), ratios[1]) << j;
  EXPECT_NE(out.find("--cpu-capacity: one thread pinned to each CPU"), std::string::npos) << out;
  EXPECT_NE(out.find("final states: the same bits"), std::string::npos) << out;
  fs::remove_all(d);
}

// The bench's determinism check (every thread count and round must end in the same state; a
// run that does not makes the bench exit 1): silent when all agree, else it names the first
// run that differs and the reference.
TEST(Bench, DigestDisagreementNamesTheFirstRunThatDiffers) {
  using granaria::io::bench_digest_disagreement;
  const std::vector<std::string> runs = {"threads 1", "threads 2", "1 thread pinned to cpu 1"};
  EXPECT_EQ(bench_digest_disagreement(runs, {{"aa", "aa", "aa"}, {"aa", "aa", "aa"}, {"aa", "aa", "aa"}}), "");
  EXPECT_EQ(bench_digest_disagreement({"threads 1"}, {{"aa"}}), "");
  EXPECT_EQ(bench_digest_disagreement(runs, {{"aa", "aa"}, {"aa", "bb"}, {"bb", "bb"}}),
            "threads 2, round 2: bb against threads 1, round 1: aa");
  EXPECT_EQ(bench_digest_disagreement(runs, {{"aa", "aa"}, {"aa", "aa"}, {"aa", "cc"}}),
            "1 thread pinned to cpu 1, round 2: cc against threads 1, round 1: aa");
  EXPECT_EQ(bench_digest_disagreement(runs, {{"aa", "dd"}, {"bb", "bb"}, {"aa", "aa"}}),
            "threads 1, round 2: dd against threads 1, round 1: aa");
}

TEST(Cli, ExistingRunFolderIsNotOverwrittenWithoutForce) {
  const fs::path d = tmpdir("force");
  ASSERT_EQ(sh(bin + " run " + quick + " --steps 10 --out " + d.string()), 0);
  const std::string before = read(d / "summary.json");
  EXPECT_EQ(sh(bin + " run " + quick + " --steps 20 --out " + d.string()), 2);
  EXPECT_EQ(read(d / "summary.json"), before);
  EXPECT_EQ(sh(bin + " run " + quick + " --steps 20 --force --out " + d.string()), 0);
  EXPECT_NE(read(d / "summary.json"), before);
  // Forced twice within a second: the earlier checkpoints are kept aside under unique names.
  EXPECT_EQ(sh(bin + " run " + quick + " --steps 20 --force --out " + d.string()), 0);
  EXPECT_EQ(sh(bin + " run " + quick + " --steps 20 --force --out " + d.string()), 0);
  size_t kept = 0;
  for (const auto& e : fs::directory_iterator(d))
    kept += e.path().filename().string().rfind("checkpoints.replaced-", 0) == 0;
  EXPECT_EQ(kept, 3u);
  fs::remove_all(d);
}

TEST(Cli, BadConfigExitsWithInputErrorAndWritesNothing) {
  const fs::path d = tmpdir("bad");
  EXPECT_EQ(sh(bin + " run " + quick + " --set time.dt_fraction=-1 --out " + d.string()), 2);
  EXPECT_FALSE(fs::exists(d));
  EXPECT_EQ(sh(bin + " run /nonexistent.toml --out " + d.string()), 2);
  EXPECT_EQ(sh(bin + " frobnicate"), 2);
}

TEST(Cli, TimeStepFarAboveRayleighEndsInBlowUpErrorWithoutNaN) {
  const fs::path d = tmpdir("blowup");
  const int rc = sh(bin + " run " + quick + " --set time.dt_fraction=5.0 --set time.allow_above_rayleigh=true --out " + d.string());
  EXPECT_EQ(rc, 3);
  const std::string s = read(d / "summary.json");
  EXPECT_EQ(json_string(s, "exit_reason"), "blow_up");
  EXPECT_EQ(s.find("nan"), std::string::npos);
  EXPECT_EQ(s.find("inf\""), std::string::npos);
  // The diagnostic checkpoint: the last completed step, verified, finite, away from the
  // checkpoints resume uses, and named in the summary.
  EXPECT_EQ(granaria::testing_docs::undocumented_summary_keys(s), "") << "summary.json keys not in docs/cli.md";
  const std::string diag = json_string(s, "diagnostic_checkpoint");
  ASSERT_FALSE(diag.empty()) << s;
  EXPECT_NE(diag.find("/blowup/checkpoints/ckpt_"), std::string::npos) << diag;
  EXPECT_TRUE(fs::exists(diag));
  EXPECT_EQ(sh(bin + " info " + diag + " > " + (d / "info.txt").string()), 0);
  const std::string info = read(d / "info.txt");
  EXPECT_EQ(info.find("nan"), std::string::npos) << info;
  EXPECT_FALSE(fs::exists(d / "checkpoints") && !fs::is_empty(d / "checkpoints"));
  EXPECT_NE(read(d / "run.log").find("diagnostic checkpoint of step"), std::string::npos);
  fs::remove_all(d);
}

// A blow-up whose step had already advanced the contacts' history in place (a non-finite force
// on a step the overlap bound cleared, tests/centre_on_centre.toml): exit 3, the error in the
// summary, and no diagnostic checkpoint, since none would hold the last completed step; the log
// says why.
TEST(Cli, NoDiagnosticCheckpointAfterTheHistoryWasAdvanced) {
  const fs::path d = tmpdir("advanced");
  const std::string cfg = std::string(GRANARIA_SOURCE_DIR) + "/tests/centre_on_centre.toml";
  EXPECT_EQ(sh(bin + " run " + cfg + " --out " + d.string()), 3);
  const std::string s = read(d / "summary.json");
  EXPECT_EQ(json_string(s, "exit_reason"), "blow_up") << s;
  EXPECT_NE(json_string(s, "error").find("non-finite force"), std::string::npos) << s;
  EXPECT_EQ(json_string(s, "diagnostic_checkpoint"), "") << s;
  EXPECT_FALSE(fs::exists(d / "blowup"));
  EXPECT_NE(read(d / "run.log").find("no diagnostic checkpoint: the failed step had already advanced"),
            std::string::npos)
      << read(d / "run.log");
  fs::remove_all(d);
}

// With OpenMP binding (OMP_PROC_BIND / OMP_PLACES) the runtime binds the initial thread to the
// first place before main, and main's re-execution (io/main.cpp) kept that one-CPU mask: both
// threads then shared a core (3x slower). They must land on different CPUs.
// The energy guard sums its energies in parallel, in fixed chunks of 256 particles (the quick
// scene's 400 make two): at 2 dt_R it stops the run at the same step with the same figures (to
// the message's 6 digits) at 1 and 2 threads (at 1.5 and 3 dt_R the overlap guard stops it first).
TEST(Cli, EnergyGuardStopsAtTheSameStepWithTheSameFiguresAt1And2Threads) {
  const fs::path d = tmpdir("guard");
  std::string msg[2];
  for (int th : {1, 2}) {
    const fs::path o = d / (th == 1 ? "t1" : "t2");
    const std::string args = " --set time.dt_fraction=2.0 --set time.allow_above_rayleigh=true"
                             " --set run.min_particles_per_thread=0 --threads ";
    EXPECT_EQ(sh(bin + " run " + quick + args + (th == 1 ? "1" : "2") + " --out " + o.string()), 3);
    const std::string s = read(o / "summary.json");
    EXPECT_EQ(json_string(s, "exit_reason"), "blow_up");
    msg[th - 1] = json_string(s, "error");
  }
  EXPECT_NE(msg[0].find("mechanical energy"), std::string::npos) << msg[0];
  EXPECT_EQ(msg[0], msg[1]);
  fs::remove_all(d);
}

TEST(Cli, BoundThreadsRunOnDifferentCpus) {
  if (cpus_available() < 2) GTEST_SKIP() << "fewer than 2 CPUs available to this process";
  const fs::path d = tmpdir("bind");
  fs::create_directories(d);
  const std::string log = (d / "log").string();
  // One place per hardware thread (cores may hold two); without a wait policy set, so that
  // main re-executes itself.
  const int rc = std::system(("env -u OMP_WAIT_POLICY -u GOMP_SPINCOUNT OMP_PROC_BIND=spread "
                              "OMP_PLACES=threads OMP_DISPLAY_AFFINITY=true " + bin +
                              " run " + quick + " --set run.min_particles_per_thread=0 --steps 10 --threads 2 --out " +
                              (d / "r").string() + " >" + log + " 2>&1")
                                 .c_str());
  ASSERT_TRUE(WIFEXITED(rc) && WEXITSTATUS(rc) == 0) << read(log);
  std::set<std::string> cpus;  // OMP_AFFINITY_FORMAT's default ends in "affinity %A"
  const std::string out = read(log);
  const std::regex re("affinity ([0-9,-]+)");
  for (auto it = std::sregex_iterator(out.begin(), out.end(), re); it != std::sregex_iterator(); ++it)
    cpus.insert((*it)[1].str());
  fs::remove_all(d);
  if (cpus.empty()) GTEST_SKIP() << "no OMP_DISPLAY_AFFINITY output";
  EXPECT_EQ(cpus.size(), 2u) << out;
}

// scripts/size_scaling.sh (SCENE=bed) times K x K copies of the settled 3D bed, each in a box of
// its own (scripts/tile_packing.py), as a packing of the same density at every N. That holds
// only if every copy evolves as the original does: K = 2 must have exactly 4x its contacts and
// (to rounding: the copies' coordinates differ by K L) 4x its kinetic energy. Without the
// plates between copies (and their wall contacts) the seams move the bed: after these 100 steps
// 4.4% fewer pair contacts than 4x and 4.7% more kinetic energy.
TEST(SizeScaling, TiledBedCopiesEvolveAsTheOriginal) {
  const fs::path d = tmpdir("tile");
  const std::string src = GRANARIA_SOURCE_DIR;
  std::string s[3];
  for (int K : {1, 2}) {
    const std::string k = std::to_string(K), dir = (d / ("bed" + k)).string();
    ASSERT_EQ(sh("/usr/bin/python3 " + src + "/scripts/tile_packing.py " + src + "/configs/bed3d_settle.toml " + src +
                 "/configs/packings/bed3d_5000.h5 " + k + " " + dir),
              0);
    ASSERT_EQ(sh(bin + " run " + dir + "/config.toml --steps 100 --threads 2 --out " + dir + "/r"), 0);
    s[K] = read(fs::path(dir) / "r" / "summary.json");
  }
  EXPECT_EQ(json_number(s[1], "particle_count"), 5000);
  EXPECT_EQ(json_number(s[2], "particle_count"), 4 * 5000);
  for (const char* key : {"packing_pair_contacts", "packing_wall_contacts", "pair_contacts", "wall_contacts"}) {
    EXPECT_GT(json_number(s[1], key), 0) << key;
    EXPECT_EQ(json_number(s[2], key), 4 * json_number(s[1], key)) << key;
  }
  const double ke1 = json_number(s[1], "kinetic_energy_J"), ke2 = json_number(s[2], "kinetic_energy_J");
  EXPECT_GT(ke1, 0);
  EXPECT_NEAR(ke2 / (4 * ke1), 1.0, 1e-6);
  fs::remove_all(d);
}

// Every option of every subcommand's --help, and every bench scene it lists, is in that
// subcommand's section of docs/cli.md (headed "## `granaria SUB", up to the next "## ").
TEST(Cli, EveryOptionOfEverySubcommandIsInDocsCli) {
  const std::string doc = read(fs::path(GRANARIA_SOURCE_DIR) / "docs" / "cli.md");
  ASSERT_FALSE(doc.empty());
  auto capture = [](const std::string& cmd) {
    std::string out;
    if (FILE* p = ::popen((cmd + " 2>&1").c_str(), "r")) {
      char buf[4096];
      for (size_t k; (k = std::fread(buf, 1, sizeof buf, p)) > 0;) out.append(buf, k);
      ::pclose(p);
    }
    return out;
  };
  size_t options = 0;
  for (const std::string sub : {"run", "resume", "info", "validate", "bench"}) {
    const size_t at = doc.find("## `granaria " + sub);
    ASSERT_NE(at, std::string::npos) << "docs/cli.md has no section for granaria " << sub;
    const size_t end = doc.find("\n## ", at + 1);
    const std::string section = doc.substr(at, end == std::string::npos ? std::string::npos : end - at);
    const std::string help = capture(bin + " " + sub + " --help");
    std::istringstream lines(help);
    const std::regex opt(R"(^\s+(?:-[a-z],)?(--[a-z][a-z-]*))");
    for (std::string l; std::getline(lines, l);) {
      std::smatch m;
      if (!std::regex_search(l, m, opt) || m[1] == "--help") continue;
      ++options;
      EXPECT_NE(section.find(m[1].str()), std::string::npos) << "granaria " << sub << " " << m[1] << " is not in docs/cli.md";
      if (sub == "bench" && m[1] == "--scene") {
        const std::string list = l.substr(l.find(':') + 1);
        std::regex name("[a-z0-9-]+");
        for (auto it = std::sregex_iterator(list.begin(), list.end(), name); it != std::sregex_iterator(); ++it)
          EXPECT_NE(section.find(it->str()), std::string::npos) << "bench scene " << it->str() << " is not in docs/cli.md";
      }
    }
  }
  EXPECT_GE(options, 14u);  // run 5, resume 2, validate 1, bench 8
}

// A checkpoint that cannot be written (here: past a file-size limit, EFBIG, as a full disk
// gives ENOSPC) is logged with the system's reason and the run goes on to its end: exit 0,
// the summary and the same digest as a run without the limit, and no partial file left. HDF5
// writing the file itself had kept it open after the failed flush and crashed at exit (139).
TEST(Cli, CheckpointsThatCannotBeWrittenLeaveTheRunToEndNormally) {
  const fs::path d = tmpdir("fsize");
  const std::string args = " run " + quick + " --threads 1 --set run.steps=20000 --set checkpoint.every_steps=10000 --out ";
  ASSERT_EQ(sh(bin + args + (d / "free").string()), 0);
  // 60 blocks (30 KiB in dash's 512-byte blocks, 60 in bash's 1 KiB): config, log and summary
  // fit, a 90 KB checkpoint does not; SIGXFSZ ignored, so the write fails with EFBIG instead of
  // killing the process.
  EXPECT_EQ(sh("sh -c \"trap '' XFSZ; ulimit -f 60; exec " + bin + args + (d / "limited").string() + "\""), 0);
  const std::string s = read(d / "limited" / "summary.json");
  EXPECT_EQ(json_string(s, "exit_reason"), "completed") << s;
  EXPECT_EQ(json_string(s, "state_digest"), json_string(read(d / "free" / "summary.json"), "state_digest"));
  EXPECT_NE(s.find("\"checkpoints_written\": 0"), std::string::npos) << s;
  EXPECT_NE(read(d / "limited" / "run.log").find("checkpoint at step 10000 failed: cannot write checkpoint: cannot write "),
            std::string::npos) << read(d / "limited" / "run.log");
  EXPECT_NE(read(d / "limited" / "run.log").find("File too large"), std::string::npos);
  // The end's retry of the step-20,000 checkpoint says it is one.
  EXPECT_NE(read(d / "limited" / "run.log").find("checkpoint at step 20000 failed again: "), std::string::npos);
  EXPECT_TRUE(fs::is_empty(d / "limited" / "checkpoints"));
  fs::remove_all(d);
}

// A negative --steps or --threads read as "not given" (-1), so a typo started the whole run on
// the default threads: they are refused with exit 2 before anything is written, as are bench
// thread counts that are not positive integers.
TEST(Cli, NegativeStepsOrThreadsAreRefusedBeforeAnythingIsWritten) {
  const fs::path d = tmpdir("negative"), r = tmpdir("negative_run");
  ASSERT_EQ(sh(bin + " run " + quick + " --steps 20 --out " + r.string()), 0);
  const std::string log = read(r / "run.log"), err = (fs::temp_directory_path() / ("granaria_cli_neg_" + std::to_string(::getpid()))).string();
  for (const std::string a : {" --steps -3", " --threads -3", " --steps ' -3'"}) {
    EXPECT_EQ(sh(bin + " run " + quick + a + " --out " + d.string()), 2) << a;
    EXPECT_FALSE(fs::exists(d)) << a;
    // sh() sends both streams to /dev/null; the inner shell keeps stderr.
    EXPECT_EQ(sh("sh -c \"" + bin + " resume " + r.string() + a + " 2> " + err + "\""), 2) << a;
    EXPECT_NE(read(err).find("must be >= 0"), std::string::npos) << a << ": " << read(err);
    EXPECT_EQ(read(r / "run.log"), log) << a;  // the run folder untouched
  }
  fs::remove(err);
  fs::remove_all(r);
  for (const std::string t : {"x", "0", "1,-2", "2x"})
    EXPECT_EQ(sh(bin + " bench --scene quick --steps 10 --repeat 1 --threads " + t), 2) << t;
}

// An output folder that cannot be created (a path through a file, a name over the file
// system's limit) is bad input, exit 2, with the system's reason -- not a raw filesystem_error
// with exit 1.
TEST(Cli, AnOutputFolderThatCannotBeCreatedIsRefusedWithTheReason) {
  const fs::path d = tmpdir("outdir");
  fs::create_directories(d);
  std::ofstream(d / "afile") << "x";
  const std::string log = (d / "out.txt").string();
  // sh() sends both streams to /dev/null; the inner shell keeps stderr.
  EXPECT_EQ(sh("sh -c '" + bin + " run " + quick + " --steps 10 --out " + (d / "afile" / "sub").string() + " 2> " + log + "'"), 2);
  EXPECT_NE(read(log).find("cannot create or open it: Not a directory"), std::string::npos) << read(log);
  EXPECT_EQ(sh("sh -c '" + bin + " run " + quick + " --steps 10 --out " + (d / std::string(300, 'x')).string() + " 2> " + log + "'"), 2);
  EXPECT_NE(read(log).find("File name too long"), std::string::npos) << read(log);
  fs::remove_all(d);
}
