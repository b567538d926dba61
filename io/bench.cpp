#include "io/bench.hpp"

#include <omp.h>
#include <sched.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>

#include "engine/errors.hpp"
#include "engine/integrate.hpp"
#include "engine/simulation.hpp"
#include "io/config.hpp"
#include "io/json.hpp"
#include "io/runner.hpp"

namespace fs = std::filesystem;

namespace granaria::io {
namespace {

struct SceneDef {
  std::string file;
  std::vector<std::string> overrides;
};

const std::map<std::string, SceneDef>& scenes() {
  static const std::map<std::string, SceneDef> s = {
      {"quick", {"quick.toml", {}}},
      {"hard", {"hard.toml", {}}},
      {"hard-noslip", {"hard.toml", {"contact.tangential=\"mindlin_noslip\""}}},
      {"hard-lsd", {"hard.toml", {"contact.normal=\"linear_spring_dashpot\"",
                                  "contact.tangential=\"mindlin_noslip\""}}},
      {"hard-frictionless", {"hard.toml", {"contact.tangential=\"none\""}}},
      {"adhe-noslip", {"adhe.toml", {"contact.tangential=\"mindlin_noslip\""}}},
      {"soft", {"soft.toml", {}}},
      {"adhe", {"adhe.toml", {}}},
      {"hard3d", {"hard3d.toml", {}}},
  };
  return s;
}

struct Sample {
  double wall = 0, psps = 0;
  PhaseTimes phases;
  size_t particles = 0;
  double contact_steps = 0;  // active pair + wall contacts summed over the steps
  std::string digest;
};

std::string fixed(double v, int digits) {
  char b[64];
  std::snprintf(b, sizeof b, "%.*f", digits, v);
  return b;
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[v.size() / 2];
}

Sample run_once(const RunConfig& rc, int threads, uint64_t steps, const std::string& tmp) {
  omp_set_num_threads(threads);
  auto sim = make_simulation(rc.scene);
  auto recorders = make_recorders(rc, tmp);
  for (auto& r : recorders) r->on_start(*sim);
  Sample s;
  s.particles = sim->particles().size();
  const auto t0 = std::chrono::steady_clock::now();
  uint64_t particle_steps = 0;
  sim->run(steps, [&](const Simulation& cs) {
    auto& m = const_cast<Simulation&>(cs);
    particle_steps += m.particles().size();
    s.contact_steps += double(m.pair_contact_count() + m.wall_contact_count());
    for (auto& r : recorders)
      if (!r->on_step(m)) return false;
    return true;
  });
  s.wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  s.psps = double(particle_steps) / s.wall;
  s.phases = sim->phase_times();
  s.digest = state_digest(*sim);
  return s;
}

}  // namespace

std::string bench_digest_disagreement(const std::vector<std::string>& runs,
                                      const std::vector<std::vector<std::string>>& digests) {
  if (digests.empty() || digests[0].empty()) return "";
  const std::string& ref = digests[0][0];
  for (size_t k = 0; k < digests.size(); ++k)
    for (size_t r = 0; r < digests[k].size(); ++r)
      if (digests[k][r] != ref)
        return runs[k] + ", round " + std::to_string(r + 1) + ": " + digests[k][r] + " against " + runs[0] +
               ", round 1: " + ref;
  return "";
}

int run_bench(const BenchOptions& opt) {
  fs::path dir = opt.configs_dir;
  if (dir.empty()) dir = fs::exists("configs/quick.toml") ? fs::path("configs") : fs::path(GRANARIA_SOURCE_DIR) / "configs";
  for (const auto& name : opt.scenes)
    if (!scenes().count(name)) {
      std::string known;
      for (const auto& [k, v] : scenes()) known += (known.empty() ? "" : ", ") + k;
      std::fprintf(stderr, "granaria bench: unknown scene '%s' (known: %s)\n", name.c_str(), known.c_str());
      return 2;
    }
  if (opt.repeat < 1 || opt.steps < 1 || opt.threads.empty()) {
    std::fprintf(stderr, "granaria bench: --steps, --repeat and --threads must be positive\n");
    return 2;
  }
  const fs::path tmp = fs::temp_directory_path() / ("granaria_bench_" + std::to_string(::getpid()));
  std::string json_rows;
  std::vector<std::string> differing;  // scenes whose runs ended in different states
  std::string pinned_lines, capacity_lines, cpu_json;
  // --cpu-capacity: the CPUs this process may use, the first max(threads) of them.
  cpu_set_t all_cpus;
  CPU_ZERO(&all_cpus);
  std::vector<int> cpus;
  if (opt.cpu_capacity) {
    if (sched_getaffinity(0, sizeof all_cpus, &all_cpus) != 0) {
      std::fprintf(stderr, "granaria bench: --cpu-capacity: cannot read this process's CPU affinity\n");
      return 1;
    }
    const int want = *std::max_element(opt.threads.begin(), opt.threads.end());
    for (int c = 0; c < CPU_SETSIZE && int(cpus.size()) < want; ++c)
      if (CPU_ISSET(c, &all_cpus)) cpus.push_back(c);
    if (int(cpus.size()) < want)
      std::fprintf(stderr, "granaria bench: --cpu-capacity: %zu CPUs for up to %d threads; no capacity for "
                   "the larger teams\n", cpus.size(), want);
  }
  std::printf("%-17s %7s %7s %9s %14s %9s %8s %8s %10s | %6s %6s %6s %6s %6s %6s %6s %7s\n", "scene", "threads",
              "steps", "particles", "p-steps/s", "ns/p-step", "speedup", "effic.", "ns/contact",
              "sort%", "detect", "build%", "forces", "gather", "integ%", "hooks%", "nblist");
  for (const auto& name : opt.scenes) {
    const SceneDef& def = scenes().at(name);
    std::vector<std::string> ov = def.overrides;
    ov.insert(ov.end(), opt.sets.begin(), opt.sets.end());
    RunConfig rc = load_config(dir / def.file, ov);
    rc.scene.min_particles_per_thread = 0;  // the bench measures the thread counts it is given
    // Rounds of every thread count, in turn forward and backward (1, 2, then 2, 1): this VM's
    // speed drifts by 30% within a minute, and a thread count's repeats run back to back
    // would measure it at another speed than the next count's. The speed-up is the median,
    // over the rounds, of the rate against the first thread count's rate in the same round.
    // With --cpu-capacity a round also runs one thread pinned to each CPU in cpus, and the
    // order of all of a round's runs is reversed every other round.
    const size_t nt = opt.threads.size(), nc = cpus.size();
    std::vector<std::vector<Sample>> samples(nt), pinned(nc);
    for (int r = 0; r < opt.repeat; ++r)
      for (size_t k = 0; k < nt + nc; ++k) {
        const size_t job = r % 2 == 0 ? k : nt + nc - 1 - k;
        fs::remove_all(tmp);
        fs::create_directories(tmp);
        if (job < nt) {
          samples[job].push_back(run_once(rc, opt.threads[job], opt.steps, tmp.string()));
        } else {
          cpu_set_t one;
          CPU_ZERO(&one);
          CPU_SET(cpus[job - nt], &one);
          if (sched_setaffinity(0, sizeof one, &one) != 0) {
            std::fprintf(stderr, "granaria bench: --cpu-capacity: cannot pin a thread to CPU %d\n", cpus[job - nt]);
            fs::remove_all(tmp);
            return 1;
          }
          pinned[job - nt].push_back(run_once(rc, 1, opt.steps, tmp.string()));
          sched_setaffinity(0, sizeof all_cpus, &all_cpus);  // before any team starts its threads
        }
      }
    std::vector<std::vector<std::string>> digests(nt + nc);
    std::vector<std::string> labels;
    for (int t : opt.threads) labels.push_back("threads " + std::to_string(t));
    for (int c : cpus) labels.push_back("1 thread pinned to cpu " + std::to_string(c));
    for (size_t k = 0; k < nt + nc; ++k)
      for (const Sample& x : k < nt ? samples[k] : pinned[k - nt]) digests[k].push_back(x.digest);
    const std::string differ = bench_digest_disagreement(labels, digests);
    if (!differ.empty()) differing.push_back("scene '" + name + "': " + differ);
    double med0 = 0;
    for (size_t ti = 0; ti < nt; ++ti) {
      const int t = opt.threads[ti];
      std::vector<double> rates, ratios;
      for (int r = 0; r < opt.repeat; ++r)
        rates.push_back(samples[ti][size_t(r)].psps),
            ratios.push_back(samples[ti][size_t(r)].psps / samples[0][size_t(r)].psps);
      const double med = median(rates);
      if (ti == 0) med0 = med;
      const Sample& s = *std::min_element(samples[ti].begin(), samples[ti].end(), [&](const Sample& a, const Sample& b) {
        return std::abs(a.psps - med) < std::abs(b.psps - med);
      });
      const double speedup = median(ratios);
      // The rate against the summed rates of one thread pinned to each of the team's CPUs in
      // the same round (1 = the team runs as fast as its CPUs do apart).
      double capacity = 0;
      const bool has_capacity = nc > 0 && t >= 2 && size_t(t) <= nc;
      if (has_capacity) {
        std::vector<double> caps;
        for (int r = 0; r < opt.repeat; ++r) {
          double sum = 0;
          for (size_t c = 0; c < size_t(t); ++c) sum += pinned[c][size_t(r)].psps;
          caps.push_back(samples[ti][size_t(r)].psps / sum);
        }
        capacity = median(caps);
      }
      const double eff = speedup / (double(t) / opt.threads.front());
      const PhaseTimes& p = s.phases;
      const double tot = p.sort + p.detect + p.forces + p.gather + p.integrate + p.hooks + p.energy_check;
      auto pct = [&](double x) { return tot > 0 ? 100.0 * x / tot : 0.0; };
      // Forces phase (pair slots' range tests + laws, wall contacts) per active contact and step,
      // thread-seconds.
      const double ns_contact = s.contact_steps > 0 ? 1e9 * p.forces * t / s.contact_steps : 0.0;
      std::printf("%-17s %7d %7llu %9zu %14.4g %9.1f %8.2f %8.2f %10.1f | %6.1f %6.1f %6.1f %6.1f %6.1f %6.1f %6.1f %7llu\n",
                  name.c_str(), t, (unsigned long long)opt.steps, s.particles, med, 1e9 / med,
                  speedup, eff, ns_contact, pct(p.sort), pct(p.detect), pct(p.neighbour_build), pct(p.forces),
                  pct(p.gather), pct(p.integrate), pct(p.hooks), (unsigned long long)p.neighbour_builds);
      JsonObject row;
      row.str("scene", name).integer("threads", t).integer("steps", int64_t(opt.steps))
          .integer("particles", int64_t(s.particles)).num("particle_steps_per_s", med)
          .num("ns_per_particle_step", 1e9 / med).num("speedup", speedup).num("efficiency", eff)
          .num("speedup_of_medians", med / med0).raw("round_rates", json_numbers(rates))
          .num("ns_per_contact_forces", ns_contact)
          .raw("phases", phase_times_json(p, 6)).integer("integration_lanes", integration_lanes())
          .str("state_digest", s.digest).boolean("state_digests_agree", differ.empty());
      if (has_capacity) row.num("capacity_efficiency", capacity);
      json_rows += (json_rows.empty() ? "" : ",\n") + row.dump(4);
      if (has_capacity)
        capacity_lines += "  " + name + ", " + std::to_string(t) + " threads: " + fixed(capacity, 3) + "\n";
    }
    if (nc > 0) {
      std::string line = name + ", 1 thread pinned (median particle-steps/s):";
      JsonObject cpu_row;
      std::string by_cpu;
      for (size_t c = 0; c < nc; ++c) {
        std::vector<double> rates;
        for (const Sample& x : pinned[c]) rates.push_back(x.psps);
        line += " cpu " + std::to_string(cpus[c]) + " " + fixed(median(rates) / 1e6, 2) + " M";
        JsonObject one;
        one.integer("cpu", cpus[c]).num("particle_steps_per_s", median(rates)).raw("round_rates", json_numbers(rates));
        by_cpu += (by_cpu.empty() ? "" : ", ") + one.dump(0);
      }
      pinned_lines += line + "\n";
      cpu_row.str("scene", name).raw("pinned_one_thread", "[" + by_cpu + "]");
      cpu_json += (cpu_json.empty() ? "" : ",\n") + cpu_row.dump(4);
    }
  }
  fs::remove_all(tmp);
  if (!opt.json.empty()) {
    std::ofstream f(opt.json);
    f << "{\"results\": [\n" << json_rows << "\n]";
    if (!cpu_json.empty()) f << ",\n\"cpu_capacity\": [\n" << cpu_json << "\n]";
    f << "}\n";
    if (!f) {
      std::fprintf(stderr, "granaria bench: cannot write %s\n", opt.json.c_str());
      return 1;
    }
  }
  std::printf("phases (%% of the step): sort = cell sort + permutation; detect = neighbour-list builds (pair and wall "
              "slots) and the skin test; build = of detect, the builds, which carry each contact's history "
              "to its new slot (the history remap); forces = pair and wall range tests + contact laws "
              "(history in place); gather = each particle's contact forces summed; integ = integration and "
              "the next sort's cell scan; hooks = recorders and output (the energy guard's share is in the JSON, "
              "energy_check_s); "
              "ns/contact = forces phase x threads / active contact-steps; nblist = neighbour-list builds "
              "in the run (contact.neighbour_skin_fraction)\n");
  if (!pinned_lines.empty())
    std::printf("--cpu-capacity: one thread pinned to each CPU, in the same rounds:\n%s"
                "each thread count's rate against the summed rates of its CPUs (median of the rounds' ratios):\n%s",
                pinned_lines.c_str(), capacity_lines.c_str());
  if (differing.empty()) {
    std::printf("final states: the same bits at every thread count and in every round, in each scene\n");
    return 0;
  }
  for (const auto& d : differing)
    std::fprintf(stderr, "granaria bench: the final state differs between runs of %s -- the engine is not "
                 "deterministic here; please report it\n", d.c_str());
  return 1;
}

}  // namespace granaria::io
