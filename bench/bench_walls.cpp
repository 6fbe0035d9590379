// "5 walls vs none" (issue 18, "nothing a scene does not use"): the cost per particle-step of one dense
// packing stepped with its 5 walls, with the same 5 walls moved just out of reach, and with no walls, and the
// engine's bytes per particle in each. Every scene starts from the same settled state (the FCC packing of
// bench_dem_kernels, 14 d x 10 d cross-section, floor and 4 side walls, paper model B with friction history,
// settled under gravity inside its walls), rebuilt into a fresh engine that differs only in its walls, so the
// particles, pairs and pair contacts are the same; what differs is the wall work (wall contacts of the
// particles near a wall, the sparse body list built at rebuilds). Without its walls the loaded packing would
// unload within a contact time (~50 steps) and lose most of its contacts, so the measured steps use
// dt = 1e-9 tau: the state does not change (positions move by < 1e-9 d), every step does the arithmetic of
// a step of the settled packing (the integrator and the contact laws do the same operations whatever dt is),
// and every scene keeps the same pair contacts. The neighbour list and the body list are rebuilt every
// REBUILD_EVERY steps (Engine::invalidate), as a settling packing rebuilds them (~50 steps in
// bench_dem_kernels), so their build cost is included, amortised.
//
// Run: build/bench/bench_walls [N=16384] [STEPS=200] [SCENES=all] [REPEATS=5] [REBUILD_EVERY=50]
// SCENES: "all" (walls,far,none) or a comma-separated list of walls, far, none and full (the 5 walls with the
// full neighbour list, EngineConfig::NeighborListKind::Full). Prints one "scene" line per scene (ns per
// particle-step, median of REPEATS timed runs, the engine's bytes per particle, contacts), then the ratios
// to the last scene. Timings depend on the machine's load; for a
// load-independent count run it under callgrind with collection limited to measured_steps (bench/walls_vs_none.sh
// does that and prints instructions per particle-step of each scene).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "FccColumn.hpp"
#include "granflow/simulation/Engine.hpp"

using namespace granflow::simulation;

namespace {

// The floor (x = 0) and side walls (y = 0, 14; z = 0, 10) of the box, moved outwards by `out` d.
std::vector<PlaneWall> box_walls(double out) {
  return {PlaneWall{0, -out, true}, PlaneWall{1, -out, true}, PlaneWall{1, 14 + out, false},
          PlaneWall{2, -out, true}, PlaneWall{2, 10 + out, false}};
}

// bench_dem_kernels' dense packing: FCC, (100) layers along x, unit spheres touching, loaded by gravity for
// `settle` steps inside the 5 walls.
Particles settled_packing(std::size_t n, int settle) {
  Particles p = granflow::bench::fcc_column(n);
  EngineConfig cfg;
  cfg.walls = box_walls(0.0);
  Engine e(std::move(p), cfg);
  e.run(settle);
  return e.particles();
}

// The measured region (callgrind: --toggle-collect=*measured_steps*).
[[gnu::noinline]] void measured_steps(Engine& e, int steps, int rebuild_every) {
  for (int done = 0; done < steps; done += rebuild_every) {
    e.invalidate();  // a neighbour-list and body-list rebuild on the next step
    e.run(std::min(rebuild_every, steps - done));
  }
}

struct Result {
  std::vector<double> ns;
  double bytes = 0;
  std::size_t contacts = 0;
  double median() {
    std::sort(ns.begin(), ns.end());
    return ns[ns.size() / 2];
  }
};

// One timed run of `scene` from the settled state: a fresh engine, the set-up step, then `steps` measured.
void run_scene(const Particles& settled, const std::string& scene, int steps, int rebuild_every, Result& r) {
  EngineConfig cfg;
  cfg.dt = 1e-9;  // the settled state, unchanged (see the top of the file)
  if (scene == "walls") cfg.walls = box_walls(0.0);
  if (scene == "far") cfg.walls = box_walls(0.5);  // centres >= ~1 d away: beyond r + skin = 0.7 d
  if (scene == "full") {  // the 5 walls, pairs through the full neighbour list (engine/FullListKernels.hpp)
    cfg.walls = box_walls(0.0);
    cfg.neighbor_list = EngineConfig::NeighborListKind::Full;
  }
  Engine e(settled, cfg);
  e.run(1);  // the set-up force evaluation and the first step, outside the measured region
  const auto t0 = std::chrono::steady_clock::now();
  measured_steps(e, steps, rebuild_every);
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  r.ns.push_back(1e9 * s / (static_cast<double>(steps) * static_cast<double>(settled.size())));
  r.bytes = static_cast<double>(e.memory_bytes()) / static_cast<double>(settled.size());
  r.contacts = e.contact_count();
}

}  // namespace

int main(int argc, char** argv) {
  const std::size_t n = argc > 1 ? std::strtoull(argv[1], nullptr, 10) : 16384;
  const int steps = argc > 2 ? std::atoi(argv[2]) : 200;
  const std::string which = argc > 3 ? argv[3] : "all";
  const int repeats = argc > 4 ? std::atoi(argv[4]) : 5;
  const int rebuild_every = argc > 5 ? std::atoi(argv[5]) : 50;
  std::vector<std::string> scenes;  // "all" or a comma-separated list of walls, far, none, full
  for (std::size_t a = 0; a <= which.size();) {
    const std::size_t b = std::min(which.find(',', a), which.size());
    scenes.push_back(which.substr(a, b - a));
    a = b + 1;
  }
  if (which == "all") scenes = {"walls", "far", "none"};
  bool known = true;
  for (const auto& q : scenes) known = known && (q == "walls" || q == "far" || q == "none" || q == "full");
  if (n < 140 || steps < 1 || repeats < 1 || rebuild_every < 1 || !known) {
    std::fprintf(stderr,
                 "usage: bench_walls [N >= 140] [STEPS >= 1] [all|SCENE,SCENE,... of walls, far, none, full] "
                 "[REPEATS >= 1] [REBUILD_EVERY >= 1]\n");
    return 2;
  }
  const Particles settled = settled_packing(n, 1000);
  std::printf("# %zu particles, %d measured steps per run (a rebuild every %d), median of %d runs\n", n, steps,
              rebuild_every, repeats);
  std::printf("# scene  ns/particle-step  bytes/particle  contacts (pairs + wall contacts)\n");
  std::vector<Result> res(scenes.size());
  for (int k = 0; k < repeats; ++k)  // scenes alternate, so that a change of the machine's load hits all
    for (std::size_t q = 0; q < scenes.size(); ++q) run_scene(settled, scenes[q], steps, rebuild_every, res[q]);
  for (std::size_t q = 0; q < scenes.size(); ++q)
    std::printf("scene %-5s %10.1f %10.1f %10zu\n", scenes[q].c_str(), res[q].median(), res[q].bytes,
                res[q].contacts);
  for (std::size_t q = 0; q + 1 < scenes.size(); ++q)
    std::printf("ratio %s/%s %.4f (time, medians)\n", scenes[q].c_str(), scenes.back().c_str(),
                res[q].median() / res.back().median());
  return 0;
}
