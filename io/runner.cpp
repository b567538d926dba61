#include "io/runner.hpp"

#include <omp.h>
#include <spdlog/sinks/basic_file_sink.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <type_traits>

#include "engine/errors.hpp"
#include "engine/integrate.hpp"
#include "engine/simulation.hpp"
#include "io/checkpoint.hpp"
#include "io/json.hpp"

namespace fs = std::filesystem;

namespace granaria::io {

std::shared_ptr<spdlog::logger> make_logger(const std::string& file, bool console) {
  std::vector<spdlog::sink_ptr> sinks;
  sinks.push_back(std::make_shared<spdlog::sinks::basic_file_sink_mt>(file, false));
  if (console) sinks.push_back(std::make_shared<spdlog::sinks::stdout_color_sink_mt>());
  auto log = std::make_shared<spdlog::logger>("granaria", sinks.begin(), sinks.end());
  log->set_pattern("[%Y-%m-%d %H:%M:%S.%e] [%l] %v");
  log->flush_on(spdlog::level::info);
  return log;
}

namespace {
std::string hms(double s) {
  if (!std::isfinite(s) || s < 0) return "?";
  const long t = long(s + 0.5);
  return fmt::format("{}:{:02d}:{:02d}", t / 3600, int(t / 60 % 60), int(t % 60));
}

// The end a checkpoint records for resume (its end_step): the run's end when --steps set it
// apart from run.steps, else 0 (resume then ends at run.steps, which may be edited).
uint64_t end_step(const RunContext& ctx) { return ctx.total != ctx.rc.steps ? ctx.total : 0; }

}  // namespace

void write_file_atomic(const std::string& path, const std::string& text) {
  const fs::path p(path);
  const fs::path tmp = p.string() + ".tmp";
  {
    std::ofstream o(tmp, std::ios::trunc);
    if (!o) throw std::runtime_error("cannot write " + tmp.string() + ": " + std::strerror(errno));
    o << text;
    o.close();  // a full disk fails here, when the buffer is written
    if (!o) {
      const std::string why = std::strerror(errno);
      std::error_code ec;
      fs::remove(tmp, ec);
      throw std::runtime_error("cannot write " + tmp.string() + ": " + why);  // I/O: exit 1
    }
  }
  fs::rename(tmp, p);
}


RunOutcome run_simulation(const RunConfig& rc, const RunOptions& opt) {
  const fs::path dir = opt.out.empty() ? fs::path(rc.output_dir) : fs::path(opt.out);
  // A folder that cannot be used is bad input (exit 2), named with the system's reason.
  try {
    if (fs::exists(dir) && !fs::is_directory(dir))
      throw InputError("output folder " + dir.string() + " exists and is not a folder");
    if (fs::exists(dir) && !fs::is_empty(dir) && !opt.force)
      throw InputError("output folder " + dir.string() +
                       " exists and is not empty; choose another with --out or pass --force");
    fs::create_directories(dir);
    if (::access(dir.c_str(), W_OK | X_OK) != 0)
      throw InputError("output folder " + dir.string() + ": cannot write into it: " + std::strerror(errno));
  } catch (const fs::filesystem_error& e) {
    throw InputError("output folder " + dir.string() + ": cannot create or open it: " + e.code().message());
  }
  // A fresh run (--force into an old folder) must not mix with an earlier run's checkpoints:
  // resume would pick the old newest one, and pruning would delete the new ones. Nor may its
  // summary stay as this run's if this one fails before writing its own. Both kept aside.
  std::vector<std::string> moved;
  if (fs::exists(dir / "checkpoints") || fs::exists(dir / "summary.json")) {
    // Unique even for two forced runs within one second (seen in the test suite).
    const std::string stamp = "replaced-" + std::to_string(std::time(nullptr));
    std::string tag = stamp;
    for (int k = 1; fs::exists(dir / ("checkpoints." + tag)) || fs::exists(dir / ("summary." + tag + ".json")); ++k)
      tag = stamp + "-" + std::to_string(k);
    for (const auto& [from, to] : {std::pair{std::string("checkpoints"), "checkpoints." + tag},
                                   std::pair{std::string("summary.json"), "summary." + tag + ".json"}})
      if (fs::exists(dir / from)) fs::rename(dir / from, dir / to), moved.push_back((dir / to).string());
  }
  write_file_atomic((dir / "config.toml").string(), rc.resolved_toml);
  auto log = make_logger((dir / "run.log").string(), opt.console);
  for (const auto& m : moved) log->warn("an earlier run's {} was moved to {}", fs::path(m).stem().stem().string(), m);
  for (auto& w : rc.warnings) log->warn("{}", w);

  const int threads = opt.threads >= 0 ? opt.threads : rc.threads;
  if (threads > 0) omp_set_num_threads(threads);
  auto sim = make_simulation(rc.scene);
  auto recorders = make_recorders(rc, dir.string());
  log->info("granaria {} run '{}' from {}", GRANARIA_VERSION, rc.name, rc.source.string());
  for (auto& r : recorders) {
    try {
      r->on_start(*sim);
    } catch (const std::exception& e) {  // in run.log too, not only on stderr
      log->error("{} at step 0: {}", r->name(), e.what());
      throw;
    }
  }
  RunContext ctx{rc, opt, dir.string(), log, *sim, recorders,
                 opt.steps >= 0 ? uint64_t(opt.steps) : rc.steps, omp_get_max_threads()};
  return drive(ctx);
}

// After a blow-up: the engine has left the last completed step (or, for the energy guard,
// the step that showed the gain). Saved as DIR/blowup/checkpoints/ckpt_<step>.h5 -- outside
// DIR/checkpoints, so `resume` never starts from it -- unless some value is not finite.
static std::string write_diagnostic(RunContext& ctx, const Simulation& sim) {
  bool finite = true;
  sim.particles().for_each_field([&](std::string_view, const auto& v) {
    using T = typename std::decay_t<decltype(v)>::value_type;
    if constexpr (std::is_floating_point_v<T>)
      for (T x : v) finite = finite && std::isfinite(x);
  });
  for (bool walls : {false, true})
    for (const auto& c : sim.export_contacts(walls).columns)
      for (double x : c.values) finite = finite && std::isfinite(x);
  if (!finite) {
    ctx.log->error("no diagnostic checkpoint: the state holds non-finite values");
    return "";
  }
  if (!sim.last_step_history_kept()) {
    ctx.log->error("no diagnostic checkpoint: the failed step had already advanced the contacts' "
                   "history in place (a non-finite force on a step the overlap bound cleared)");
    return "";
  }
  try {
    const std::string path =
        write_checkpoint((fs::path(ctx.dir) / "blowup").string(), sim, ctx.rc, ctx.recorders, 1, end_step(ctx));
    ctx.log->error("diagnostic checkpoint of step {} (the last completed step): {}  "
                   "(inspect with `granaria info`; not used by resume)",
                   sim.step(), path);
    return path;
  } catch (const std::exception& e) {
    ctx.log->error("diagnostic checkpoint not written: {}", e.what());
    return "";
  }
}

std::string phase_times_json(const PhaseTimes& p, int indent) {
  JsonObject ph;
  ph.num("sort_s", p.sort).num("detect_s", p.detect).num("forces_s", p.forces)
      .num("gather_s", p.gather).num("integrate_s", p.integrate)
      .num("gather_and_integrate_s", p.gather + p.integrate).num("recorders_s", p.hooks)
      .num("energy_check_s", p.energy_check)
      .num("neighbour_list_build_s", p.neighbour_build)
      .integer("neighbour_list_builds", int64_t(p.neighbour_builds))
      .integer("fewer_thread_steps", int64_t(p.fewer_thread_steps))
      .integer("counting_sorts", int64_t(p.counting_sorts))
      .integer("few_mover_sorts", int64_t(p.few_mover_sorts))
      .integer("history_copies", int64_t(p.history_copies));
  return ph.dump(indent);
}

RunOutcome drive(RunContext& ctx) {
  const RunConfig& rc = ctx.rc;
  Simulation& sim = ctx.sim;
  auto& log = ctx.log;
  const fs::path dir(ctx.dir);
  const uint64_t total = ctx.total;
  RunOutcome out;
  out.out_dir = ctx.dir;
  const auto& P = sim.particles();
  log->info("{} particles, {}D, contact law {}, {} thread(s), integration {} particles at a time", P.size(),
            rc.scene.dim, sim.law_name(), ctx.threads, integration_lanes());
  log->info("dt = {:.6g} s = {:.5f} x Rayleigh critical step {:.6g} s", rc.scene.dt,
            rc.dt_fraction, rc.rayleigh_dt);
  // Resuming a run that already ended -- its recorders ended it (empty, jammed, settled) or it
  // is at its end step -- steps no further and writes no checkpoint (one more step would change
  // its state and outputs; a run of no steps would replace its summary's timings). If its
  // summary.json is that state's, nothing is written at all.
  std::string ended_by;
  for (const auto& r : ctx.recorders)
    if (ended_by.empty() && r->ended()) ended_by = r->stop_reason();
  if (ended_by.empty() && ctx.resumed && sim.step() >= total)
    ended_by = total != rc.steps ? "step_limit" : "completed";
  if (!ended_by.empty()) {
    const std::string digest = state_digest(sim);
    std::ifstream in(dir / "summary.json");
    const std::string summary((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    log->info("the run ended at step {} (exit_reason {}): no step left to run", sim.step(), ended_by);
    // (A summary that names outputs not written is not: this resume writes them again.)
    if (summary.find("\"state_digest\": \"" + digest + "\"") != std::string::npos &&
        summary.find("\"output_errors\"") == std::string::npos) {
      log->info("summary.json is this state's: nothing written");
      log->info("state_digest {}", digest);
      log->flush();
      RunOutcome out;
      out.out_dir = ctx.dir, out.exit_reason = ended_by, out.steps = sim.step(), out.state_digest = digest;
      return out;
    }
  } else {
    log->info("running from step {} to step {} ({:.6g} s simulated) into {}", sim.step(), total,
              double(total) * rc.scene.dt, dir.string());
  }

  using Clock = std::chrono::steady_clock;
  const auto t0 = Clock::now();
  const uint64_t step0 = sim.step();
  auto last = t0;
  const double interval = rc.progress_interval_s;
  std::string stop_reason;
  // Checkpoints by the config's cadence and at the end; SIGINT/SIGTERM finish the step,
  // checkpoint and exit with kInterrupted (io/checkpoint.hpp).
  StopSignals signals;
  CheckpointCadence checkpoints(rc, ctx.dir, log, ctx.recorders, end_step(ctx));
  bool interrupted = false;
  // Particle-steps actually computed: the count changes when recorders remove particles.
  double particle_steps = 0;
  const size_t n_start = P.size();
  const Recorder* failing = nullptr;  // the recorder in on_step (one that throws: its output failed)
  auto hook = [&](Simulation& s) {
    particle_steps += double(s.particles().size());
    for (auto& r : ctx.recorders) {
      failing = r.get();
      const bool go_on = r->on_step(s);
      failing = nullptr;
      if (!go_on) {
        stop_reason = r->stop_reason();
        return false;
      }
    }
    checkpoints.after_step(s);
    if (StopSignals::requested()) {
      interrupted = true;
      return false;
    }
    const auto now = Clock::now();
    if (std::chrono::duration<double>(now - last).count() >= interval) {
      last = now;
      const double el = std::chrono::duration<double>(now - t0).count();
      const double rate = double(s.step() - step0) / el;
      log->info("step {}/{} ({:.1f}%) t = {:.6g} s, {:.0f} steps/s, {} contacts, ETA {}",
                s.step(), total, 100.0 * double(s.step()) / double(std::max<uint64_t>(total, 1)),
                s.time(), rate, s.pair_contact_count() + s.wall_contact_count(),
                hms(double(total - s.step()) / rate));
    }
    return true;
  };
  std::string error;
  bool stopped_by_output = false;
  // The hints' resume and rerun keep --steps: without it resume would go on to run.steps (from a
  // checkpoint at an earlier run's end, or an ended run's).
  const std::string steps = total != rc.steps ? fmt::format(" --steps {}", total) : "";
  out.exit_reason = total != rc.steps ? "step_limit" : "completed";
  try {
    if (!ended_by.empty())
      stop_reason = ended_by;
    else
      sim.run(total - std::min(total, sim.step()),
              [&](const Simulation& s) { return hook(const_cast<Simulation&>(s)); });
    if (!stop_reason.empty()) out.exit_reason = stop_reason;
  } catch (const RunError& e) {
    error = e.what();
    out.exit_reason = "blow_up";
    out.exit_code = kBlowUp;
    log->error("{}", error);
    if (e.step_related())
      log->error("suggested dt: at most {:.3g} x the Rayleigh step (now {:.3g})",
                 std::min(0.5, 0.5 * rc.dt_fraction), rc.dt_fraction);
    out.diagnostic_checkpoint = write_diagnostic(ctx, sim);
  } catch (const std::exception& e) {
    if (!failing) throw;  // not a recorder's: as before (exit 1, the message)
    // A recorder's output failed after a completed step (a full disk, a folder gone). Its
    // state may hold half of the step's record, so no checkpoint now: resume goes on from the
    // newest one, and writes again what this run wrote after it.
    error = fmt::format("after step {}: {}: {}", sim.step(), failing->name(), e.what());
    out.exit_reason = "output_error";
    out.exit_code = kError;
    stopped_by_output = true;
    const auto ck = list_checkpoints(ctx.dir);
    log->error("{}", error);
    log->error("the run stops here; {}", ck.empty()
        ? fmt::format("no checkpoint to resume from: once the cause is fixed, run it again with --force{} "
                      "(it replaces this folder's outputs)", steps)
        : fmt::format("once the cause is fixed, resume from {} with: granaria resume {}{}", ck.front(), dir.string(), steps));
  }
  // Always at the end of a run, unless it blew up (a non-physical state is no restart point) or
  // an output failed mid-step. (An ended run resumed: the checkpoint it resumed from is this state's.)
  const std::string last_ckpt =
      out.exit_code != kBlowUp && !stopped_by_output && ended_by.empty() ? checkpoints.write_now(sim) : "";
  if (interrupted) {
    out.exit_reason = "interrupted";
    out.exit_code = kInterrupted;
    log->warn("interrupted by signal {} after step {}; checkpoint {}; resume with: granaria resume {}",
              StopSignals::signal_number(), sim.step(),
              last_ckpt.empty() ? "NOT written (see the error above)" : last_ckpt, dir.string());
  }
  out.wall_s = std::chrono::duration<double>(Clock::now() - t0).count();
  out.steps = sim.step();
  out.particle_steps_per_s = particle_steps / out.wall_s;
  out.state_digest = state_digest(sim);

  JsonObject j;
  j.integer("steps", int64_t(out.steps))
      .num("sim_time_s", sim.time())
      .num("wall_s", out.wall_s)
      .integer("particle_count", int64_t(n_start))
      .integer("final_particle_count", int64_t(P.size()))
      .num("particle_steps_per_s", out.particle_steps_per_s)
      .integer("threads", ctx.threads)
      .num("dt_s", rc.scene.dt)
      .num("dt_fraction_of_rayleigh", rc.dt_fraction)
      .num("rayleigh_dt_s", rc.rayleigh_dt)
      .str("contact_law", sim.law_name())
      .str("cell_order", sim.cell_order())
      .integer("dimension", rc.scene.dim)
      .integer("pair_contacts", int64_t(sim.pair_contact_count()))
      .integer("wall_contacts", int64_t(sim.wall_contact_count()))
      .num("kinetic_energy_J", sim.kinetic_energy());
  j.raw("phases", phase_times_json(sim.phase_times(), 4)).integer("integration_lanes", integration_lanes());
  j.integer("checkpoints_written", checkpoints.writes())
      .num("checkpoint_write_s", checkpoints.write_seconds());
  // Every recorder writes its files even when one before it fails; each failure is named, and
  // the run exits 1. (After a failure mid-run the recorders write nothing: their resume does.)
  std::vector<std::string> output_errors;
  for (auto& r : ctx.recorders) {
    if (stopped_by_output) break;
    if (interrupted) r->on_interrupted();
    try {
      r->on_finish(sim, j);
    } catch (const std::exception& e) {
      output_errors.push_back(r->name() + ": " + e.what());
      log->error("output of {} not written: {}", r->name(), e.what());
    }
  }
  j.str("state_digest", out.state_digest).str("exit_reason", out.exit_reason);
  std::string not_written;
  for (const auto& e : output_errors) not_written += (not_written.empty() ? "" : "; ") + e;
  if (!not_written.empty()) j.str("output_errors", not_written);
  if (!error.empty()) j.str("error", error);
  if (!out.diagnostic_checkpoint.empty()) j.str("diagnostic_checkpoint", out.diagnostic_checkpoint);
  bool summary_written = true;
  try {
    write_file_atomic((dir / "summary.json").string(), j.dump() + "\n");
  } catch (const std::exception& e) {
    output_errors.push_back(e.what());
    summary_written = false;
    log->error("summary not written: {}", e.what());
  }
  if (!output_errors.empty()) {
    if (out.exit_code == kOk) out.exit_code = kError;
    // resume of an ended run whose summary is not its state's writes the outputs again. Not
    // after a blow-up: it would run into it.
    const auto ck = list_checkpoints(ctx.dir);
    const size_t nf = output_errors.size();
    if (out.exit_code == kBlowUp)
      log->error("{} failure(s) writing the outputs (above)", nf);
    else if (ck.empty())
      log->error("{} failure(s) writing the outputs (above), and no checkpoint to write them from: once "
                 "the cause is fixed, run again with --force{} (it replaces this folder's outputs)", nf, steps);
    else
      log->error("{} failure(s) writing the outputs (above); once the cause is fixed, `granaria resume {}{}` "
                 "writes them again from {}{}", nf, dir.string(), steps, ck.front(),
                 last_ckpt.empty() && ended_by.empty() ? " (the end's checkpoint was not written: it runs on from there)" : "");
  }
  log->info("done: {} steps in {:.3f} s, {:.4g} particle-steps/s, exit_reason {}", out.steps,
            out.wall_s, out.particle_steps_per_s, out.exit_reason);
  log->info("state_digest {}", out.state_digest);
  if (summary_written) log->info("figures in {} (keys: docs/cli.md)", (dir / "summary.json").string());
  log->flush();
  return out;
}

}  // namespace granaria::io
