#pragma once
// Restart checkpoints (issue 4; format: docs/checkpoint-format.md). A checkpoint holds
// everything a bit-exact continuation needs: every particle array in store order (the order
// fixes the sum order of contact forces), every per-contact history column of pair and wall
// contacts, wall enabled flags, step/time/dt, every recorder's state arrays, the resolved config
// text and its SHA-256, the contact law keyword, the format and program versions.
//
// Contracts that are easy to break:
//  - Written to a temporary file in the same folder, flushed, fsynced, renamed, folder fsynced:
//    a process killed at any moment leaves either the previous checkpoints or a complete new
//    one under a `ckpt_<step>.h5` name, never a half file.
//  - Two checksums: the HDF5 user block (first 512 bytes) records the file length and the
//    SHA-256 of every byte after it, verified BEFORE the HDF5 library parses anything (so a
//    truncated or bit-flipped file never reaches the parser); the root attribute
//    `checksum_sha256` is the SHA-256 over all datasets (sorted by path), verified after reading.
//  - Loading validates format version, presence, type and length of every dataset, and that the
//    state fits the scene; every failure is an InputError naming the file and the reason.
//  - Generic over ContactState columns and recorder arrays: a law or recorder with more state
//    is covered without touching this file.
#include <csignal>
#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <spdlog/logger.h>

#include "engine/particle_store.hpp"
#include "engine/simulation.hpp"
#include "io/config.hpp"
#include "io/recorder.hpp"
#include "io/runner.hpp"

namespace granaria::io {

inline constexpr int kCheckpointFormatVersion = 1;
inline constexpr const char* kCheckpointFormatName = "granaria-checkpoint";

// Everything one checkpoint file holds, after verification.
struct Checkpoint {
  std::string path;
  int format_version = 0;
  std::string program_version, law, config_text, config_sha256, created_utc, checksum_sha256;
  uint64_t step = 0;
  uint64_t end_step = 0;  // the step the run that wrote it was to end at (0: not recorded)
  double time = 0, dt = 0;
  uint64_t initial_particle_count = 0;  // of the scene (ids < this)
  double initial_mass_kg = 0;           // of the scene's particles (for the discharged fraction)
  ParticleStore particles;  // store order
  ContactState pairs, walls;
  std::vector<uint8_t> wall_enabled;
  std::vector<std::pair<std::string, std::vector<NamedArray>>> recorders;  // in run order
};

// DIR/checkpoints and the file name of the checkpoint of a step (zero-padded: sorts by name).
std::string checkpoint_dir(const std::string& run_dir);
std::string checkpoint_file_name(uint64_t step);
// Checkpoint files of a run folder (only complete `ckpt_<step>.h5` names), newest step first.
std::vector<std::string> list_checkpoints(const std::string& run_dir);

// Writes DIR/checkpoints/ckpt_<step>.h5 atomically and keeps the newest `keep`; returns the path.
// end_step: the step the run is to end at (`--steps`, else run.steps), for resume's default.
// Test hook: env GRANARIA_TEST_PAUSE_IN_CHECKPOINT_WRITE=<seconds> sleeps between the fsync of
// the temporary file and the rename.
std::string write_checkpoint(const std::string& run_dir, const Simulation& sim,
                             const RunConfig& rc,
                             const std::vector<std::unique_ptr<Recorder>>& recorders, int keep,
                             uint64_t end_step);

// Reads and verifies a checkpoint (header checksum, format, structure, dataset checksum).
// Throws InputError("<path>: <reason>").
Checkpoint read_checkpoint(const std::string& path);

// Keys whose values differ between two config texts, except those that do not change the
// physics (run.steps, run.threads, run.progress_interval_s, run.output_dir, run.name,
// checkpoint.*). `all` receives every differing key. Throws InputError on unparsable text.
std::vector<std::string> physics_config_differences(const std::string& a, const std::string& b,
                                                    std::vector<std::string>* all = nullptr);

// Refuses (InputError) a checkpoint that does not belong to this config and simulation:
// law mismatch, a config that differs in physics keys (listed), state that does not fit the
// scene. Returns the differing non-physics keys (empty when the configs hash equal).
std::vector<std::string> check_checkpoint_fits(const Checkpoint& ck, const RunConfig& rc,
                                               const Simulation& sim);

// Overwrites the simulation's store, contacts, walls and clock and every recorder's state.
void restore_checkpoint(const Checkpoint& ck, Simulation& sim,
                        std::vector<std::unique_ptr<Recorder>>& recorders);

// `granaria info FILE`: a human-readable description; never throws for a bad file (it says why).
std::string checkpoint_info(const std::string& path, bool* verifies = nullptr);

// Recomputes the user-block header of an HDF5 file edited in place (tests, repair tools).
void reseal_checkpoint(const std::string& path);

// `granaria resume DIR`.
struct ResumeOptions {
  int threads = -1;    // -1 = config's run.threads
  int64_t steps = -1;  // -1 = config's run.steps
  bool console = true;
};
RunOutcome resume_run(const std::string& run_dir, const ResumeOptions& opt);

// Periodic checkpoints of a run (config [checkpoint]): used by drive().
class CheckpointCadence {
 public:
  CheckpointCadence(const RunConfig& rc, std::string run_dir, std::shared_ptr<spdlog::logger> log,
                    const std::vector<std::unique_ptr<Recorder>>& recorders, uint64_t end_step);
  void after_step(const Simulation& sim);  // writes when due by steps or wall time
  // Writes now unless the last checkpoint is of this step; returns its path ("" on failure).
  std::string write_now(const Simulation& sim);
  double write_seconds() const { return write_s_; }
  int writes() const { return writes_; }

 private:
  const RunConfig& rc_;
  std::string dir_;
  std::shared_ptr<spdlog::logger> log_;
  const std::vector<std::unique_ptr<Recorder>>& recorders_;
  uint64_t end_step_;
  double last_wall_ = 0;
  uint64_t last_step_ = UINT64_MAX;
  uint64_t failed_step_ = UINT64_MAX;  // the step of the last failed write
  std::string last_path_;
  double write_s_ = 0;
  int writes_ = 0;
};

// SIGINT/SIGTERM while alive: the first one sets a flag the run loop checks after each step (a
// second one gets the default action). Restores the previous handlers on destruction.
class StopSignals {
 public:
  StopSignals();
  ~StopSignals();
  StopSignals(const StopSignals&) = delete;
  StopSignals& operator=(const StopSignals&) = delete;
  static bool requested();
  static int signal_number();

 private:
  struct sigaction old_int_{}, old_term_{};
};

}  // namespace granaria::io
