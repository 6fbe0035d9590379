// DEM kernels on dense packings (Google Benchmark): one full step (contacts, walls, gravity, integration,
// rebuild when due), the neighbour-list build, and a size sweep from 1k to 100k particles showing whether the
// cost per particle-step stays flat (no hidden O(N^2)). Memory per particle is reported from the engine's own
// arrays (state, neighbour list, histories).
// Run: build/bench/bench_dem_kernels [--benchmark_filter=...]
#include <benchmark/benchmark.h>

#include <cmath>

#include "FccColumn.hpp"
#include "granflow/simulation/Engine.hpp"

using namespace granflow::simulation;

namespace {

// A dense packing: FccColumn.hpp's face-centred cubic column, loaded by gravity: each
// sphere rests on the four below it (~4 contacts per particle, packing fraction 0.74 as in a crystallised
// region of a settled packing). 14 d x 10 d cross-section with floor and side walls, paper model B contact
// law with friction and history (or the law of `cfg`). Height grows with n.
Engine dense_packing(std::size_t n, EngineConfig cfg = {}) {
  Particles p = granflow::bench::fcc_column(n);
  cfg.walls = {PlaneWall{0, 0, true}, PlaneWall{1, 0, true}, PlaneWall{1, 14, false}, PlaneWall{2, 0, true},
               PlaneWall{2, 10, false}};
  Engine e(std::move(p), cfg);
  e.run(2000);  // gravity loads the contacts
  return e;
}

// One full step; the counters split it into the contact loop (pairs, walls, gravity), the integration and the
// neighbour rebuilds (EngineTimings), per particle-step.
void step(benchmark::State& st, const EngineConfig& cfg) {
  const auto n = static_cast<std::size_t>(st.range(0));
  Engine e = dense_packing(n, cfg);
  const EngineTimings before = e.timings();
  for (auto _ : st) e.run(10);
  st.SetItemsProcessed(st.iterations() * 10 * static_cast<std::int64_t>(n));  // particle-steps
  const double ps = static_cast<double>(st.iterations()) * 10 * static_cast<double>(n);
  const EngineTimings& after = e.timings();
  st.counters["ns_contacts"] = 1e9 * (after.forces - before.forces) / ps;
  st.counters["ns_integrate"] = 1e9 * (after.integrate - before.integrate) / ps;
  st.counters["ns_neighbor"] = 1e9 * (after.neighbor - before.neighbor) / ps;
  st.counters["contacts_per_particle"] = static_cast<double>(e.contact_count()) / static_cast<double>(n);
  st.counters["bytes_per_particle"] = static_cast<double>(e.memory_bytes()) / static_cast<double>(n);
  st.counters["ns_per_particle_step"] =
      benchmark::Counter(static_cast<double>(st.iterations()) * 10 * static_cast<double>(n),
                         benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
}
void BM_Step(benchmark::State& st) {
  step(st, EngineConfig{});
}
BENCHMARK(BM_Step)->RangeMultiplier(4)->Range(1024, 131072)->Unit(benchmark::kMillisecond)->UseRealTime();

// The same packing with the Hertz laws (both with friction and history, as the SIMD pair kernels cover them):
// `hertz`, the paper's Hertz law with BM_Step's coefficients (contact.law hertz); `hertz_material`,
// Hertz-Mindlin from material constants (contact.law hertz_material) with E = 1e6 m g / d^2, nu = 0.25,
// e = 0.5, mu = 0.5: the overlap under the column's weight ~1e-3 d, a contact time well above dt = 1e-4 tau.
void BM_StepLaw(benchmark::State& st, NormalLaw law) {
  EngineConfig cfg;
  cfg.law = law;
  cfg.material.youngs_modulus = 1e6, cfg.material.poisson_ratio = 0.25;
  cfg.material.restitution = 0.5, cfg.material.mu = 0.5;
  step(st, cfg);
}
BENCHMARK_CAPTURE(BM_StepLaw, hertz, NormalLaw::Hertz)->Arg(1024)->Arg(16384)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_StepLaw, hertz_material, NormalLaw::HertzMaterial)
    ->Arg(1024)
    ->Arg(16384)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void BM_NeighborBuild(benchmark::State& st) {
  const auto n = static_cast<std::size_t>(st.range(0));
  Engine e = dense_packing(n);
  const double t0 = e.timings().neighbor;
  for (auto _ : st) {
    e.invalidate();
    e.run(1);  // one step with a forced rebuild; the step itself is measured by BM_Step
  }
  st.SetItemsProcessed(st.iterations() * static_cast<std::int64_t>(n));
  // The build alone (binning, list, histories carried over), per particle.
  st.counters["ns_build_per_particle"] =
      1e9 * (e.timings().neighbor - t0) / (static_cast<double>(st.iterations()) * static_cast<double>(n));
}
BENCHMARK(BM_NeighborBuild)->Arg(16384)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
