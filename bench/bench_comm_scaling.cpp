// MPI traffic of the DEM engine per rank and step against the rank count at a fixed number of particles per
// rank (weak scaling), counted by the PMPI interposition library (bench/mpicount) without touching the
// engine. The scene: a lattice of spheres (1.1 d apart, 0.95-1 d, friction with history) released with
// random velocities of 2 d/tau rms in a closed box, no gravity, so that every rank's box holds the same
// number of particles with the same dynamics at any rank count. The box grows with the ranks: slabs along x
// (`--grid slab`, ranks x 1 x 1) or a 3-D grid (`--grid 3d`, MPI_Dims_create), each rank's box holding
// A x B x C lattice sites (`--block A,B,C`, default 6,6,6: 216 particles). Each step is run alone
// (Engine::run(1), the same as run(n)) and its traffic is put in one of two phases by whether a neighbour
// rebuild happened in it (Engine::neighbor_rebuilds): plain steps and rebuild steps (migration, ghost
// exchange, balancing). Construction (the initial decomposition) is not counted.
//
// Output (rank 0), one line per phase and MPI function that was called, for bench/comm_scaling.sh:
//   row RANKS GRID PER_RANK STEPS PHASE_STEPS PHASE FUNCTION CALLS MESSAGES BYTES MAX_BYTES
// with CALLS, MESSAGES and BYTES per rank and per step of the phase (mean over ranks), MAX_BYTES the largest
// rank's bytes per step of the phase; PHASE is plain, rebuild or all (every step: the amortised cost).
// MESSAGES and BYTES as defined in bench/mpicount/MpiCount.hpp.
// Usage: mpiexec -n P bench_comm_scaling [--grid slab|3d] [--block A,B,C] [--steps N] [--newton on|off]
// (--newton: DomainConfig::newton, default off: with on, the ghosts' forces go back every step)
#include <mpi.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <random>
#include <string>
#include <vector>

#include "granflow/schema/Error.hpp"
#include "granflow/simulation/Engine.hpp"
#include "mpicount/MpiCount.hpp"

using namespace granflow::simulation;
namespace mc = granflow::mpicount;

namespace {

struct Options {
  bool slab = true;
  std::array<int, 3> block{6, 6, 6};
  long steps = 1000;
  bool newton = false;
};

[[noreturn]] void usage(const std::string& why) {
  std::fprintf(
      stderr,
      "bench_comm_scaling: %s\nusage: mpiexec -n P bench_comm_scaling [--grid slab|3d] [--block A,B,C] "
      "[--steps N] [--newton on|off]\n",
      why.c_str());
  std::exit(2);
}

Options parse(int argc, char** argv) {
  Options o;
  for (int k = 1; k < argc; ++k) {
    const std::string a = argv[k];
    if (k + 1 >= argc) usage("option " + a + " needs a value");
    const std::string v = argv[++k];
    if (a == "--grid") {
      if (v != "slab" && v != "3d") usage("--grid " + v + ": slab or 3d");
      o.slab = v == "slab";
    } else if (a == "--block") {
      if (std::sscanf(v.c_str(), "%d,%d,%d", &o.block[0], &o.block[1], &o.block[2]) != 3 || o.block[0] < 1 ||
          o.block[1] < 1 || o.block[2] < 1)
        usage("--block " + v + ": three positive lattice counts A,B,C");
    } else if (a == "--newton") {
      if (v != "on" && v != "off") usage("--newton " + v + ": on or off");
      o.newton = v == "on";
    } else if (a == "--steps") {
      char* end = nullptr;
      o.steps = std::strtol(v.c_str(), &end, 10);
      if (*end != '\0' || o.steps < 1) usage("--steps " + v + ": a positive number of steps");
    } else {
      usage("unknown option " + a);
    }
  }
  return o;
}

constexpr double kSpacing = 1.1;  // d between lattice sites: no contact at the start

}  // namespace

int main(int argc, char** argv) {
  MPI_Init(&argc, &argv);
  int rank = 0, size = 1;
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  MPI_Comm_size(MPI_COMM_WORLD, &size);
  const Options o = parse(argc, argv);
  std::array<int, 3> dims{size, 1, 1};
  if (!o.slab) {
    dims = {0, 0, 0};
    MPI_Dims_create(size, 3, dims.data());
  }
  // Every rank builds the same particles (the engine keeps those in its box).
  std::array<int, 3> sites{};
  for (int a = 0; a < 3; ++a) sites[a] = dims[a] * o.block[a];
  Particles p;
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> diameter(0.95, 1.0);
  std::normal_distribution<double> speed(0, 2.0);
  std::int64_t id = 1;
  for (int a = 0; a < sites[0]; ++a)
    for (int b = 0; b < sites[1]; ++b)
      for (int c = 0; c < sites[2]; ++c) {
        p.add(id++, 0.6 + kSpacing * a, 0.6 + kSpacing * b, 0.6 + kSpacing * c, diameter(rng));
        p.vx.back() = speed(rng), p.vy.back() = speed(rng), p.vz.back() = speed(rng);
      }
  EngineConfig cfg;
  cfg.gravity = 0;
  cfg.contact.mu = 0.3;
  for (int a = 0; a < 3; ++a) {
    cfg.walls.push_back(PlaneWall{a, 0, true});
    cfg.walls.push_back(PlaneWall{a, 0.1 + kSpacing * sites[a], false});
  }
  cfg.domain.comm = MPI_COMM_WORLD;
  cfg.domain.grid = dims;
  cfg.domain.newton = o.newton;

  // Per phase (0 plain, 1 rebuild) this rank's traffic, summed over the phase's steps.
  std::array<mc::Counters, 2> phase{};
  std::array<long, 2> phase_steps{0, 0};
  try {
    Engine e(p, cfg);
    for (long s = 0; s < o.steps; ++s) {
      const std::size_t rebuilds = e.neighbor_rebuilds();
      const mc::Counters before = mc::snapshot();
      e.run(1);
      const mc::Counters d = mc::difference(mc::snapshot(), before);
      const int ph = e.neighbor_rebuilds() != rebuilds ? 1 : 0;
      ++phase_steps[static_cast<std::size_t>(ph)];
      for (std::size_t f = 0; f < d.size(); ++f) {
        auto& acc = phase[static_cast<std::size_t>(ph)][f];
        acc.calls += d[f].calls, acc.messages += d[f].messages, acc.bytes += d[f].bytes;
      }
    }
  } catch (const std::exception& ex) {
    std::fprintf(stderr, "bench_comm_scaling: rank %d: %s\n", rank, ex.what());
    MPI_Abort(MPI_COMM_WORLD, 1);
  }

  // Mean and largest over ranks (the counting is over; these reductions are not measured).
  const std::string grid =
      std::to_string(dims[0]) + "x" + std::to_string(dims[1]) + "x" + std::to_string(dims[2]);
  const int per_rank = o.block[0] * o.block[1] * o.block[2];
  for (int ph = 0; ph < 3; ++ph) {
    std::vector<unsigned long long> sum(3 * mc::kFunctions), most(mc::kFunctions);
    for (std::size_t f = 0; f < mc::kFunctions; ++f) {
      mc::Counter c;
      for (int q = 0; q < 2; ++q)
        if (ph == 2 || ph == q) {
          const auto& k = phase[static_cast<std::size_t>(q)][f];
          c.calls += k.calls, c.messages += k.messages, c.bytes += k.bytes;
        }
      sum[3 * f] = c.calls, sum[3 * f + 1] = c.messages, sum[3 * f + 2] = c.bytes;
      most[f] = c.bytes;
    }
    MPI_Allreduce(MPI_IN_PLACE, sum.data(), static_cast<int>(sum.size()), MPI_UNSIGNED_LONG_LONG, MPI_SUM,
                  MPI_COMM_WORLD);
    MPI_Allreduce(MPI_IN_PLACE, most.data(), static_cast<int>(most.size()), MPI_UNSIGNED_LONG_LONG, MPI_MAX,
                  MPI_COMM_WORLD);
    const long n = ph == 2 ? o.steps : phase_steps[static_cast<std::size_t>(ph)];
    if (rank != 0 || n == 0) continue;
    const char* phase_name = ph == 0 ? "plain" : ph == 1 ? "rebuild" : "all";
    const double per = 1.0 / (static_cast<double>(n) * size);
    for (std::size_t f = 0; f < mc::kFunctions; ++f) {
      if (sum[3 * f] == 0) continue;
      std::printf("row %d %s %d %ld %ld %s %s %.4g %.4g %.4g %.4g\n", size, grid.c_str(), per_rank, o.steps,
                  n, phase_name, mc::name(static_cast<mc::Function>(f)),
                  per * static_cast<double>(sum[3 * f]), per * static_cast<double>(sum[3 * f + 1]),
                  per * static_cast<double>(sum[3 * f + 2]),
                  static_cast<double>(most[f]) / static_cast<double>(n));
    }
  }
  MPI_Finalize();
  return 0;
}
