// Google Benchmark microbenchmarks (issue 6): every contact-law kernel on a fixed set of
// quasi-2D and 3D contact states, and the engine's cell sort and detection phases on the
// paper's settled 5000-sphere silo. Not a test: `build/granaria_microbench` prints ns per item.
#include <benchmark/benchmark.h>
#include <omp.h>

#include <random>
#include <vector>

#include "engine/simulation.hpp"
#include "io/config.hpp"
#include "physics/registry.hpp"

using namespace granaria;
using namespace granaria::physics;

namespace {

// 4096 contacts of Table 2 sizes with random small overlaps and tangential velocities.
std::vector<ContactGeom> geometries(bool planar) {
  std::mt19937_64 rng(42);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<ContactGeom> g(4096);
  for (auto& c : g) {
    const double phi = 2 * M_PI * u(rng), tz = planar ? 0.0 : 0.5 * (u(rng) - 0.5);
    c.n = Vec3(std::cos(phi), std::sin(phi), tz).normalized();
    c.overlap = 1e-8 + 2e-7 * u(rng);
    c.Rstar = 1e-4 + 2e-4 * u(rng);
    c.mstar = 1e-7;
    const Vec3 t = Vec3(-c.n[1], c.n[0], 0.0).normalized();
    c.vt = (u(rng) - 0.5) * 0.1 * t;
    c.vn = (u(rng) - 0.5) * 0.1;
    c.dt = 1.6e-7;
    c.planar = planar;
  }
  return g;
}

template <class Law>
void law_kernel(benchmark::State& state) {
  const bool planar = state.range(0) == 1;
  Material m;
  m.density = 2650, m.youngs_modulus = 7e10, m.poisson_ratio = 0.25, m.surface_energy = 0.01;
  const auto P = Law::Params::from(mix(m, m, 0.35, Law::adhesive ? 0.01 : 0.0));
  auto g = geometries(planar);
  std::vector<typename Law::History> h(g.size());
  for (size_t k = 0; k < g.size(); ++k) Law::compute(P, g[k], h[k]);  // contacts exist
  size_t k = 0;
  for (auto _ : state) {
    // A small overlap drift so every call is a genuine step of a loaded contact.
    g[k].overlap *= 1.0 + 1e-9;
    benchmark::DoNotOptimize(Law::compute(P, g[k], h[k]));
    k = (k + 1) & 4095;
  }
  state.SetItemsProcessed(state.iterations());
}

// The silo's engine phases, per particle-step, from the engine's own phase clocks.
void engine_phases(benchmark::State& state) {
  omp_set_num_threads(int(state.range(0)));
  const auto rc = io::load_config(std::string(GRANARIA_SOURCE_DIR) + "/configs/hard.toml");
  auto sim = make_simulation(rc.scene);
  sim->run(20, {});  // past the packing import
  const PhaseTimes t0 = sim->phase_times();
  const uint64_t s0 = sim->step();
  for (auto _ : state) sim->run(1, {});
  const PhaseTimes t1 = sim->phase_times();
  const double ps = double(sim->step() - s0) * double(sim->particles().size());
  state.counters["sort_ns"] = 1e9 * (t1.sort - t0.sort) / ps;
  state.counters["detect_ns"] = 1e9 * (t1.detect - t0.detect) / ps;
  state.counters["forces_ns"] = 1e9 * (t1.forces - t0.forces) / ps;
  state.counters["gather_ns"] = 1e9 * (t1.gather - t0.gather) / ps;
  state.counters["integrate_ns"] = 1e9 * (t1.integrate - t0.integrate) / ps;
  state.SetItemsProcessed(int64_t(ps));
}

}  // namespace

// Arg 1: quasi-2D (planar scalar forms), 0: 3D vector forms.
BENCHMARK(law_kernel<ContactLaw<HertzNormal, MindlinDeresiewicz>>)->Arg(1)->Arg(0);
BENCHMARK(law_kernel<ContactLaw<HertzNormal, MindlinNoSlip>>)->Arg(1)->Arg(0);
BENCHMARK(law_kernel<ContactLaw<HertzNormal, NoTangential>>)->Arg(1)->Arg(0);
BENCHMARK(law_kernel<ContactLaw<LinearSpringDashpot, MindlinNoSlip>>)->Arg(1)->Arg(0);
BENCHMARK(law_kernel<ContactLaw<JkrNormal, ThorntonAdhesiveTangential>>)->Arg(1)->Arg(0);
BENCHMARK(law_kernel<ContactLaw<JkrNormal, MindlinNoSlip>>)->Arg(1)->Arg(0);
// Arg: threads. Items = particle-steps; counters give ns per particle-step per phase.
BENCHMARK(engine_phases)->Arg(1)->Arg(2)->Iterations(2000)->Unit(benchmark::kMicrosecond);

BENCHMARK_MAIN();
