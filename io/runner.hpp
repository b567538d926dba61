#pragma once
// `granaria run`: output folder, logging, progress, summary.json.
#include <cstdint>
#include <exception>
#include <string>

#include <memory>
#include <spdlog/logger.h>

#include "engine/simulation.hpp"
#include "io/config.hpp"
#include "io/recorder.hpp"

namespace granaria::io {

struct RunOptions {
  std::string out;      // output folder; empty = config's run.output_dir
  int threads = -1;     // -1 = config's run.threads
  int64_t steps = -1;   // -1 = config's run.steps; else end at this step
  bool force = false;   // allow writing into an existing, non-empty folder
  bool console = true;  // log to the console as well as run.log
};

// Exit codes of the granaria command (docs/cli.md).
enum ExitCode : int { kOk = 0, kError = 1, kInputError = 2, kBlowUp = 3, kInterrupted = 4 };

struct RunOutcome {
  int exit_code = kOk;
  std::string exit_reason;  // "completed", "step_limit", "blow_up"
  std::string state_digest;
  uint64_t steps = 0;
  double wall_s = 0, particle_steps_per_s = 0;
  std::string out_dir;
  std::string diagnostic_checkpoint;  // after a blow-up: the state it left (may be empty)
};

// Throws InputError for a bad output folder; a blow-up is reported in the outcome.
RunOutcome run_simulation(const RunConfig& rc, const RunOptions& opt);

// The recorders a config asks for (scene recorders such as the silo's discharge log).
std::vector<std::unique_ptr<Recorder>> make_recorders(const RunConfig& rc,
                                                      const std::string& out_dir);

// Everything a run needs once the simulation exists (fresh or resumed): the loop with progress
// lines and recorders, then summary.json. `total` = the step to end at.
struct RunContext {
  const RunConfig& rc;
  const RunOptions& opt;
  std::string dir;
  std::shared_ptr<spdlog::logger> log;
  Simulation& sim;
  std::vector<std::unique_ptr<Recorder>>& recorders;
  uint64_t total = 0;
  int threads = 1;
  bool resumed = false;  // from a checkpoint (resume_run)
};
RunOutcome drive(RunContext& ctx);

// Seconds per step phase as a JSON object (summary.json "phases", bench JSON rows).
std::string phase_times_json(const PhaseTimes& p, int indent);

std::shared_ptr<spdlog::logger> make_logger(const std::string& file, bool console);
// Writes text to path via a temporary file and a rename (never a half-written file).
void write_file_atomic(const std::string& path, const std::string& text);

// Runs f; the message of a std::exception it throws is added to `failed` ("; " between) instead:
// a recorder's on_finish writes its other files and summary keys, then throws them all.
template <class F>
void collect_failure(std::string& failed, F&& f) {
  try {
    f();
  } catch (const std::exception& e) {
    failed += (failed.empty() ? "" : "; ") + std::string(e.what());
  }
}

}  // namespace granaria::io
