#pragma once
// Observers of a run (architecture.md step 7): the run loop calls them after every step;
// they record, decide when a run ends (e.g. silo empty, jammed), add to summary.json, and hand
// their state to checkpoints as named arrays so a resumed run records exactly as a straight one.
#include <string>
#include <vector>

#include "engine/simulation.hpp"
#include "io/json.hpp"

namespace granaria::io {

struct NamedArray {
  std::string name, unit;
  std::vector<double> values;
};

class Recorder {
 public:
  virtual ~Recorder() = default;
  virtual std::string name() const = 0;
  // Once before the first step of a fresh run (not on resume).
  virtual void on_start(Simulation&) {}
  // After every step; return false to end the run with stop_reason().
  virtual bool on_step(Simulation&) { return true; }
  virtual std::string stop_reason() const { return "completed"; }
  // The run already ended by this recorder's stop condition (its state, restored from the
  // run's final checkpoint, says so): a resume has no step left to run.
  virtual bool ended() const { return false; }
  // The run was stopped by a signal, before its end: called before on_finish, which then
  // writes no output of an end the run did not reach (a resume goes on from the checkpoint).
  virtual void on_interrupted() {}
  // At the end of the run (also after a resume): write output files, add summary keys.
  virtual void on_finish(Simulation&, JsonObject&) {}
  // Complete state for a bit-exact continuation, and its restoration on resume.
  virtual std::vector<NamedArray> state() const { return {}; }
  virtual void restore(const std::vector<NamedArray>&) {}
};

}  // namespace granaria::io
