// The granaria command line (CLI11): run, resume, info, validate. Exit codes: docs/cli.md.
#include <omp.h>
#include <sched.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <sstream>
#include <vector>

#include "engine/errors.hpp"
#include "engine/validation.hpp"
#include "io/checkpoint.hpp"
#include "io/bench.hpp"
#include "io/config.hpp"
#include "io/json.hpp"
#include "io/runner.hpp"

using namespace granaria;

namespace {

int cmd_validate(const std::string& json_path) {
  const auto rows = run_validation();
  bool ok = true;
  std::printf("%-34s %-28s %14s %14s %10s %9s  %s\n", "case", "quantity", "expected", "obtained",
              "rel_error", "tolerance", "pass");
  std::string js = "[\n";
  for (size_t i = 0; i < rows.size(); ++i) {
    const auto& r = rows[i];
    ok = ok && (r.pass || !r.gated);
    std::printf("%-34s %-28s %14.6g %14.6g %10.3g %9.3g  %s\n", r.case_name.c_str(),
                r.quantity.c_str(), r.expected, r.obtained, r.rel_error, r.tolerance,
                r.pass ? "yes" : (r.gated ? "NO" : "no (not gated)"));
    io::JsonObject o;
    o.str("case", r.case_name).str("quantity", r.quantity).num("expected", r.expected)
        .num("obtained", r.obtained).num("rel_error", r.rel_error).num("tolerance", r.tolerance)
        .boolean("pass", r.pass).boolean("gated", r.gated);
    js += o.dump(4) + (i + 1 < rows.size() ? ",\n" : "\n");
  }
  js += "]\n";
  size_t ungated = 0;
  for (const auto& r : rows) ungated += !r.gated;
  std::printf("%zu rows (%zu measured but not gated, see docs/validation.md), %s\n", rows.size(),
              ungated, ok ? "all gated rows pass" : "FAILURES");
  if (!json_path.empty()) {
    std::ofstream f(json_path);
    f << js;
    if (!f) {
      std::fprintf(stderr, "granaria: cannot write %s\n", json_path.c_str());
      return io::kError;
    }
  }
  return ok ? io::kOk : io::kError;
}

}  // namespace

int main(int argc, char** argv) {
  // OpenMP waiting (docs/performance.md): a thread that sleeps at a barrier costs a futex wake
  // (~50-100 us on this VM kind; OMP_WAIT_POLICY=passive ran the 5000-sphere silo 3x and the
  // quick scene 20x slower at 2 threads), one that spins forever starves a partner another
  // process has descheduled (two concurrent 2-thread runs: 13x slower). Spinning for 3e6
  // iterations (a few ms) and then sleeping measured as fast as pure spinning when the cores
  // are free and 3x faster than it when two runs share them. Read when the runtime loads, so
  // set and re-execute once, unless the user chose either variable.
  if (!std::getenv("OMP_WAIT_POLICY") && !std::getenv("GOMP_SPINCOUNT")) {
    setenv("OMP_WAIT_POLICY", "active", 1);
    setenv("GOMP_SPINCOUNT", "3000000", 1);
    // With OMP_PROC_BIND / OMP_PLACES the runtime has bound this thread to the first place, and
    // execv keeps that mask: the new process would put every thread on that one place (both
    // threads on one core, 3x slower). Give it every place's CPUs back first.
    if (const int np = omp_get_num_places(); np > 0) {
      cpu_set_t all;
      CPU_ZERO(&all);
      for (int pl = 0; pl < np; ++pl) {
        std::vector<int> ids(size_t(omp_get_place_num_procs(pl)));
        omp_get_place_proc_ids(pl, ids.data());
        for (int id : ids)
          if (id >= 0 && id < CPU_SETSIZE) CPU_SET(id, &all);
      }
      sched_setaffinity(0, sizeof all, &all);
    }
    execv("/proc/self/exe", argv);  // returns only on failure: carry on with the default
  }
  CLI::App app{"Granaria: DEM engine for granular flow (Thornton contact models)"};
  app.require_subcommand(1);

  auto* run = app.add_subcommand("run", "run a simulation from a TOML config");
  std::string config;
  io::RunOptions opt;
  std::vector<std::string> sets;
  run->add_option("config", config, "config file (TOML)")->required();
  run->add_option("--out", opt.out, "output folder (default: run.output_dir = runs/<name>)");
  // Negative values would read as "not given" (-1): refused by the parser instead (exit 2).
  const CLI::Validator non_negative(
      [](std::string& v) {
        try {
          return std::stod(v) < 0 ? "must be >= 0, not " + v : std::string();  // " -3" too
        } catch (const std::exception&) {
          return std::string();  // not a number: the conversion reports it
        }
      },
      ">= 0");
  run->add_option("--threads", opt.threads, "OpenMP threads (default: run.threads)")->check(non_negative);
  run->add_option("--steps", opt.steps, "end the run at this step")->check(non_negative);
  run->add_option("--set", sets, "override a config key: KEY=VALUE (repeatable)");
  run->add_flag("--force", opt.force, "write into an existing, non-empty output folder");

  auto* res = app.add_subcommand("resume", "continue a run from its newest verified checkpoint");
  std::string resume_dir;
  io::ResumeOptions ropt;
  res->add_option("dir", resume_dir, "run folder (holds config.toml and checkpoints/)")->required();
  res->add_option("--threads", ropt.threads, "OpenMP threads (default: run.threads)")->check(non_negative);
  res->add_option("--steps", ropt.steps, "end the run at this step (default: where the run was to end, docs/cli.md)")
      ->check(non_negative);

  auto* info = app.add_subcommand("info", "describe a checkpoint file and verify its checksums");
  std::string info_file;
  info->add_option("file", info_file, "checkpoint file (.h5)")->required();

  auto* bench = app.add_subcommand("bench", "throughput and phase breakdown of named scenes");
  io::BenchOptions bopt;
  std::string bscenes = "quick", bthreads = "1,2";
  bench->add_option("--scene", bscenes, "scenes, comma separated: quick, hard, hard-noslip, hard-lsd, hard-frictionless, soft, adhe, adhe-noslip, hard3d");
  bench->add_option("--threads", bthreads, "thread counts, comma separated (default 1,2)");
  bench->add_option("--steps", bopt.steps, "steps per run (default 2000)");
  bench->add_option("--repeat", bopt.repeat, "runs per point; the median is reported (default 3)");
  bench->add_option("--json", bopt.json, "also write the results as JSON");
  bench->add_option("--configs", bopt.configs_dir, "folder of the scene configs (default ./configs)");
  bench->add_option("--set", bopt.sets, "override a config key of every scene: KEY=VALUE (repeatable)");
  bench->add_flag("--cpu-capacity", bopt.cpu_capacity,
                  "each round also runs 1 thread pinned to each CPU the team uses; rates against their sum");

  auto* val = app.add_subcommand("validate", "run the contact-physics validation suite");
  std::string json;
  val->add_option("--json", json, "also write the rows as JSON to this file");

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : io::kInputError;
  }
  try {
    if (*run) {
      const auto rc = io::load_config(config, sets);
      const auto res = io::run_simulation(rc, opt);
      std::printf("state_digest %s\n", res.state_digest.c_str());
      return res.exit_code;
    }
    if (*res) {
      const auto r = io::resume_run(resume_dir, ropt);
      std::printf("state_digest %s\n", r.state_digest.c_str());
      return r.exit_code;
    }
    if (*info) {
      bool ok = false;
      std::fputs(io::checkpoint_info(info_file, &ok).c_str(), stdout);
      return ok ? io::kOk : io::kInputError;
    }
    if (*val) return cmd_validate(json);
    if (*bench) {
      auto split = [](const std::string& s) {
        std::vector<std::string> out;
        std::stringstream ss(s);
        for (std::string x; std::getline(ss, x, ',');)
          if (!x.empty()) out.push_back(x);
        return out;
      };
      bopt.scenes = split(bscenes);
      bopt.threads.clear();
      for (const auto& t : split(bthreads)) {
        size_t used = 0;
        int v = 0;
        try {
          v = std::stoi(t, &used);
        } catch (const std::exception&) {
          used = 0;
        }
        if (used != t.size() || v < 1)
          throw InputError("bench: --threads takes positive thread counts, comma separated (e.g. 1,2), not '" +
                           bthreads + "'");
        bopt.threads.push_back(v);
      }
      return io::run_bench(bopt);
    }
  } catch (const InputError& e) {
    std::fprintf(stderr, "granaria: error: %s\n", e.what());
    return io::kInputError;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "granaria: error: %s\n", e.what());
    return io::kError;
  }
  return io::kOk;
}
