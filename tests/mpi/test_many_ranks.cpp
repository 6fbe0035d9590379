// The DEM engine on many MPI ranks (run under mpiexec -n 4 and -n 8, oversubscribed) against the same engine
// on one: slabs and 3-D grids follow the 1-rank trajectory of a silo that is poured into, drains through a
// slit orifice and loses its particles below a removal plane, to <= 1e-9 d; ranks that hold no particle at
// the start, and ranks that a falling cloud leaves empty, follow it too; a checkpoint written on many ranks
// resumes bit for bit on the same grid and to round-off on another grid or on one rank.
#include <gtest/gtest.h>
#include <mpi.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "DemSupport.hpp"
#include "EngineState.hpp"
#include "granflow/schema/Checkpoint.hpp"
#include "granflow/simulation/Engine.hpp"

using namespace granflow;
using namespace granflow::simulation;
using granflow::test::compare;
using granflow::test::Difference;
using granflow::test::gather_state;
using granflow::test::State;
using granflow::test::world_size;

namespace {

// Timestep of every scenario here: t_c / 18 for the unit spheres (omega dt = 0.19, stable), twice the
// paper's, so that 8 oversubscribed ranks get through the pour and the drainage in a few seconds; what is
// tested is the agreement between rank counts, which does not depend on it.
constexpr double kDt = 2e-4;

// The grids each rank count is tested on: slabs along x (the default) and grids cutting two or three axes
// (through the rough wall at y < 1 and the slit in z).
std::vector<std::array<int, 3>> grids(int n) {
  if (n == 4) return {{4, 1, 1}, {2, 2, 1}, {1, 2, 2}};
  if (n == 8) return {{8, 1, 1}, {2, 2, 2}};
  return {{n, 1, 1}, {1, 1, n}};
}

std::string name(const std::array<int, 3>& g) {
  return std::to_string(g[0]) + "x" + std::to_string(g[1]) + "x" + std::to_string(g[2]);
}

// Newton across ranks for every engine on several ranks here (DomainConfig::newton): --newton=on|off.
bool g_newton = false;

EngineConfig on_world(EngineConfig c, std::array<int, 3> grid) {
  c.domain.comm = MPI_COMM_WORLD;
  c.domain.grid = grid;
  c.domain.newton = g_newton;
  return c;
}

std::uint64_t global_sum(const Engine& e, std::uint64_t mine) {
  if (e.ranks() > 1) MPI_Allreduce(MPI_IN_PLACE, &mine, 1, MPI_UINT64_T, MPI_SUM, MPI_COMM_WORLD);
  return mine;
}

// Ranks (of this engine) holding no particle.
std::uint64_t empty_ranks(const Engine& e) {
  return global_sum(e, e.local_count() == 0 ? 1 : 0);
}

// A silo in miniature (360 particles): a lattice packing whose lowest three layers stand in a slit orifice
// (two blocks, x in [-3, 0], slit z in [1.9, 6.4]), a rough wall of frozen particles at y < 1 above the
// orifice, smooth side walls. Everything starts moving down at 2 d/tau, so the slit empties below the
// removal plane x = -3.2 within ~0.35 tau while the packing lands on the blocks.
struct Silo {
  Particles particles;
  EngineConfig config;
};
Silo silo() {
  Silo s;
  const Particles lattice = test::lattice_block(9, 6, 8, 1.02, 0.95, 1.0, 0.3, 11, 0.01);
  for (std::size_t i = 0; i < lattice.size(); ++i) {
    const double x = lattice.x[i] - 3.0, r = lattice.radius[i], z = lattice.z[i];
    const bool in_slit = z - r > 1.9 && z + r < 6.4;
    if (x - r < 0 && !in_slit) continue;  // would be inside a block
    s.particles.add(lattice.id[i], x, lattice.y[i], z, 2 * r);
    const std::size_t k = s.particles.size() - 1;
    s.particles.vx[k] = lattice.vx[i] - 2.0, s.particles.vy[k] = lattice.vy[i];
    s.particles.vz[k] = lattice.vz[i];
    if (lattice.y[i] < 1.0 && x > 0) s.particles.frozen[k] = 1;
  }
  auto& c = s.config;
  c.dt = kDt;
  c.contact.mu = 0.3;
  c.contact.kt = 2.0 / 7.0 * c.contact.kn;
  c.walls = {PlaneWall{1, 0, true}, PlaneWall{1, 6.3, false}, PlaneWall{2, 0, true},
             PlaneWall{2, 8.3, false}};
  Block left, right;
  left.lo[0] = -3, left.hi[0] = 0, left.lo[1] = -1, left.hi[1] = 8, left.lo[2] = -1, left.hi[2] = 1.9;
  right = left, right.lo[2] = 6.4, right.hi[2] = 10;
  c.blocks = {left, right};
  return s;
}

// Pours a batch on top: a layer of sites at x = 8 (5 x 8 in y, z), each taken when no particle is within
// 1.05 d of it (gather_in_box: collective), moving down at 2 d/tau. Returns how many were added.
std::size_t pour(Engine& e, std::int64_t& next_id) {
  const Particles near = e.gather_in_box({6.5, -1, -1}, {9.5, 8, 10});
  Particles batch;
  for (int b = 0; b < 5; ++b)
    for (int c = 0; c < 8; ++c) {
      const double y = 1.55 + 1.02 * b, z = 0.55 + 1.02 * c;
      bool free = true;
      for (std::size_t k = 0; k < near.size() && free; ++k) {
        const double dx = near.x[k] - 8.0, dy = near.y[k] - y, dz = near.z[k] - z;
        free = dx * dx + dy * dy + dz * dz > 1.05 * 1.05;
      }
      if (!free) continue;
      batch.add(next_id, 8.0, y, z, 0.95 + 0.005 * static_cast<double>(next_id % 10));
      batch.vx.back() = -2.0;
      ++next_id;
    }
  e.add_particles(batch);
  return batch.size();
}

// The scenario: 16 chunks of 250 steps (0.8 tau); after each chunk the particles below x = -3.2 are removed,
// after every fourth a batch is poured; the state after each chunk is kept.
constexpr int kChunks = 16, kChunkSteps = 250;
struct Trace {
  std::vector<State> states;
  std::vector<std::size_t> rebuilds;  // neighbour rebuilds so far, after each chunk
  std::vector<std::size_t> contacts;  // touching contacts of the last force evaluation, after each chunk
  std::uint64_t removed = 0, poured = 0;
};
Trace run_silo(Engine& e) {
  Trace t;
  std::int64_t next_id = 100000;
  for (int chunk = 1; chunk <= kChunks; ++chunk) {
    e.run(kChunkSteps);
    t.removed += global_sum(e, e.remove_below_x(-3.2).size());
    if (chunk % 4 == 1) t.poured += pour(e, next_id);
    t.states.push_back(gather_state(e));
    t.rebuilds.push_back(e.neighbor_rebuilds());
    t.contacts.push_back(e.contact_count());
  }
  return t;
}

// Compares a run with the 1-rank one chunk by chunk (the same particles, positions to <= 1e-9 d, velocities
// to <= 1e-6 d/tau); returns the largest position difference.
double expect_follows(const Trace& ref, const Trace& t) {
  // Each touching pair counted once over the ranks (with newton a pair across ranks is seen by one rank).
  EXPECT_EQ(t.contacts, ref.contacts);
  double worst = 0;
  for (std::size_t k = 0; k < t.states.size(); ++k) {
    const Difference d = compare(ref.states[k], t.states[k]);
    EXPECT_TRUE(d.same_ids) << "after chunk " << k + 1;
    worst = std::max(worst, d.position);
    EXPECT_LE(d.position, 1e-9) << "after chunk " << k + 1;
    EXPECT_LE(d.velocity, 1e-6) << "after chunk " << k + 1;
  }
  return worst;
}

// The 1-rank run, once per process.
const Trace& serial_silo() {
  static const Trace t = [] {
    Silo s = silo();
    Engine e(s.particles, s.config);
    return run_silo(e);
  }();
  return t;
}

}  // namespace

// The acceptance test of issue 18 ("many ranks"): slabs and 3-D grids give the 1-rank trajectory of the
// poured, draining silo to <= 1e-9 d, chunk by chunk, with the same particles poured and removed.
TEST(ManyRanks, PouredDrainingSiloFollowsOneRank) {
  const int n = world_size();
  ASSERT_GE(n, 4) << "run under mpiexec -n 4 or more";
  const Trace& ref = serial_silo();
  EXPECT_GT(ref.removed, 20u);  // it drained through the slit
  EXPECT_GT(ref.poured, 60u);   // and was poured into
  for (const auto& grid : grids(n)) {
    SCOPED_TRACE("grid " + name(grid));
    Silo s = silo();
    Engine par(s.particles, on_world(s.config, grid));
    ASSERT_EQ(par.ranks(), n);
    std::set<std::int64_t> owned_first;
    for (std::size_t i = 0; i < par.local_count(); ++i) owned_first.insert(par.particles().id[i]);
    const Trace t = run_silo(par);
    EXPECT_EQ(t.removed, ref.removed);
    EXPECT_EQ(t.poured, ref.poured);
    // The same rebuilds as on one rank: several ranks agree on each rank's flags (reduced while the ghosts
    // are forwarded, Engine::run); the rebuild steps must be one rank's.
    EXPECT_EQ(t.rebuilds, ref.rebuilds);
    const double worst = expect_follows(ref, t);
    RecordProperty("worst_position_" + name(grid), std::to_string(worst));
    if (test::world_rank() == 0)
      std::printf("grid %s: %llu poured, %llu removed, largest position difference %g d\n",
                  name(grid).c_str(), static_cast<unsigned long long>(t.poured),
                  static_cast<unsigned long long>(t.removed), worst);
    // Particles changed owner on the way (migration with their histories).
    std::uint64_t moved = 0;
    for (std::size_t i = 0; i < par.local_count(); ++i)
      moved += owned_first.count(par.particles().id[i]) == 0;
    EXPECT_GT(global_sum(par, moved), 50u);
  }
}

// The silo with the law hertz_material and rolling resistance (contact/RollingSds.hpp: 6 doubles of history
// per contact, migrated with the particles, each side of a pair across ranks integrating its own copy of the
// rolling displacement, unnegated), every particle spinning at the start: the 3-D grid follows the 1-rank
// run to <= 1e-9 d.
TEST(ManyRanks, SiloWithRollingResistanceFollowsOneRank) {
  const int n = world_size();
  ASSERT_GE(n, 4) << "run under mpiexec -n 4 or more";
  Silo s = silo();
  auto& c = s.config;
  c.law = NormalLaw::HertzMaterial;
  c.material.youngs_modulus = 1e5, c.material.poisson_ratio = 0.3, c.material.restitution = 0.6;
  c.material.mu = 0.3;
  c.rolling.on = true;
  c.rolling.k_roll = 1000, c.rolling.gamma_roll = 0.2, c.rolling.mu_roll = 0.1;
  for (std::size_t i = 0; i < s.particles.size(); ++i)
    if (!s.particles.frozen[i])
      s.particles.wy[i] = 2 * std::sin(0.9 * static_cast<double>(i)),
      s.particles.wz[i] = std::cos(0.4 * static_cast<double>(i));
  Trace ref;
  {
    Engine one(s.particles, c);
    ref = run_silo(one);
  }
  EXPECT_GT(ref.removed, 20u);
  {  // the 3-D grid of each rank count (1 x 2 x 2, 2 x 2 x 2): every kind of boundary (the slabs are the
     // silo test's)
    const auto grid = grids(n).back();
    SCOPED_TRACE("grid " + name(grid));
    Engine par(s.particles, on_world(c, grid));
    const Trace t = run_silo(par);
    EXPECT_EQ(t.removed, ref.removed);
    EXPECT_EQ(t.rebuilds, ref.rebuilds);
    const double worst = expect_follows(ref, t);
    if (test::world_rank() == 0)
      std::printf("rolling sds, grid %s: %llu removed, largest position difference %g d\n",
                  name(grid).c_str(), static_cast<unsigned long long>(t.removed), worst);
  }
}

// More ranks than the particles need: three spheres on n ranks (n - 3 or more boxes empty from the start);
// thrown down onto a floor, they collide and bounce across the cuts, as on one rank.
TEST(ManyRanks, RanksWithoutParticlesFromTheStart) {
  const int n = world_size();
  Particles p;
  p.add(1, 3.0, 0.7, 0.7, 1.0);
  p.add(2, 1.2, 0.7, 0.72, 1.0);
  p.add(3, 2.1, 1.5, 1.3, 0.9);
  p.vx[0] = -3.0, p.vx[1] = -1.0, p.vx[2] = -2.0, p.vy[2] = -0.5;  // 2 hits the floor, 1 hits 2
  EngineConfig c;
  c.dt = kDt;
  c.contact.mu = 0.3;
  c.walls = {PlaneWall{0, 0, true}};
  Engine serial(p, c);
  const double e0 = serial.energies().total();
  serial.run(3000);
  EXPECT_LT(serial.energies().total(), 0.9 * e0);  // the impacts dissipated energy: they happened
  const State ref = gather_state(serial);
  for (const auto& grid : grids(n)) {
    SCOPED_TRACE("grid " + name(grid));
    Engine par(p, on_world(c, grid));
    EXPECT_GE(empty_ranks(par), static_cast<std::uint64_t>(n - 3));
    EXPECT_EQ(par.global_count(), 3u);
    par.run(3000);
    EXPECT_EQ(par.global_count(), 3u);
    const Difference d = compare(ref, gather_state(par));
    EXPECT_TRUE(d.same_ids);
    EXPECT_LE(d.position, 1e-9);
    EXPECT_LE(d.velocity, 1e-6);
  }
}

// Ranks that end up empty: a cloud of 90 spheres falls at 20 d/tau with the cuts held where they started
// (balance_every = 0), leaving every box above the lowest x cut; those ranks keep stepping with nothing, and
// the trajectory stays the 1-rank one.
TEST(ManyRanks, RanksLeftEmptyByAFallingCloud) {
  const int n = world_size();
  Particles p = test::lattice_block(10, 3, 3, 1.02, 0.95, 1.0, 0.05, 17, 0.01);
  for (auto& v : p.vx) v -= 20.0;
  EngineConfig c;
  c.dt = kDt;
  c.contact.mu = 0.3;
  c.walls = {PlaneWall{1, 0, true}, PlaneWall{1, 3.2, false}, PlaneWall{2, 0, true},
             PlaneWall{2, 3.2, false}};
  Engine serial(p, c);
  serial.run(2250);
  const State mid = gather_state(serial);
  serial.run(750);
  const State end = gather_state(serial);
  for (const auto& grid : grids(n)) {
    SCOPED_TRACE("grid " + name(grid));
    EngineConfig cg = on_world(c, grid);
    cg.domain.balance_every = 0;
    Engine par(p, cg);
    const double lowest_cut = par.cuts()[0].size() > 2 ? par.cuts()[0][1] : -1e300;
    // Ranks above the lowest x cut: n - n / grid[0] of them.
    const auto above = static_cast<std::uint64_t>(n - n / grid[0]);
    EXPECT_LT(empty_ranks(par), static_cast<std::uint64_t>(n));
    par.run(2250);
    // Every particle is below the lowest cut now.
    double top = -1e300;
    for (std::size_t i = 0; i < par.local_count(); ++i) top = std::max(top, par.particles().x[i]);
    MPI_Allreduce(MPI_IN_PLACE, &top, 1, MPI_DOUBLE, MPI_MAX, MPI_COMM_WORLD);
    if (grid[0] > 1) {
      EXPECT_LT(top, lowest_cut);
    }
    EXPECT_GE(empty_ranks(par), above);
    Difference d = compare(mid, gather_state(par));
    EXPECT_TRUE(d.same_ids);
    EXPECT_LE(d.position, 1e-9);
    par.run(750);  // with the empty ranks
    EXPECT_GE(empty_ranks(par), above);
    d = compare(end, gather_state(par));
    EXPECT_TRUE(d.same_ids);
    EXPECT_LE(d.position, 1e-9);
    EXPECT_LE(d.velocity, 1e-6);
    EXPECT_EQ(par.global_count(), p.size());
  }
}

// A checkpoint written on n ranks (the last grid, 3-D where n allows) during the drainage resumes on the
// same grid bit for bit, and on slabs and on one rank to <= 1e-9 d (the 1-rank trajectory, as above).
TEST(ManyRanks, CheckpointResumesOnAnotherGridAndOnOneRank) {
  const int n = world_size(), rank = test::world_rank();
  std::string dir;
  if (rank == 0) {
    dir = (std::filesystem::temp_directory_path() / ("granflow-many-ck-" + std::to_string(::getpid())))
              .string();
    std::filesystem::create_directories(dir);
  }
  int len = static_cast<int>(dir.size());
  MPI_Bcast(&len, 1, MPI_INT, 0, MPI_COMM_WORLD);
  dir.resize(static_cast<std::size_t>(len));
  MPI_Bcast(dir.data(), len, MPI_CHAR, 0, MPI_COMM_WORLD);
  const std::string file = dir + "/many.checkpoint";

  Silo s = silo();
  const std::array<int, 3> grid = grids(n).back();
  EngineConfig c = on_world(s.config, grid);
  c.domain.balance_every = 2;
  Engine straight(s.particles, c), first(s.particles, c);
  straight.run(600);
  first.run(600);
  straight.remove_below_x(-3.2);
  first.remove_below_x(-3.2);
  {
    std::optional<schema::CheckpointWriter> w;
    if (rank == 0) w.emplace(file, "test");
    first.save(w ? &*w : nullptr);
    if (w) w->commit();
  }
  MPI_Barrier(MPI_COMM_WORLD);
  straight.run(600);
  const State want = gather_state(straight);
  // The same grid: bit for bit.
  Engine again = Engine::restore(schema::CheckpointReader(file), c);
  again.run(600);
  const State got = gather_state(again);
  ASSERT_EQ(got.size(), want.size());
  bool bitwise = true;
  for (const auto& [id, v] : want) bitwise = bitwise && got.count(id) && got.at(id) == v;
  EXPECT_TRUE(bitwise) << "grid " << name(grid);
  EXPECT_EQ(again.neighbor_rebuilds(), straight.neighbor_rebuilds());
  // Slabs on the same ranks, and one rank: the stored state cut afresh.
  for (std::optional<std::array<int, 3>> other :
       {std::optional<std::array<int, 3>>{std::array<int, 3>{n, 1, 1}},
        std::optional<std::array<int, 3>>{}}) {
    Engine resumed =
        Engine::restore(schema::CheckpointReader(file), other ? on_world(s.config, *other) : s.config);
    EXPECT_EQ(resumed.ranks(), other ? n : 1);
    resumed.run(600);
    const Difference d = compare(want, gather_state(resumed));
    EXPECT_TRUE(d.same_ids);
    EXPECT_LE(d.position, 1e-9) << (other ? "slabs" : "one rank");
  }
  // Slabs with the other newton setting: a newton checkpoint holds a spring across ranks once (the smaller
  // id's), which the restore mirrors for the partner; without newton each side's copy is there.
  {
    EngineConfig flipped = on_world(s.config, {n, 1, 1});
    flipped.domain.newton = !g_newton;
    Engine resumed = Engine::restore(schema::CheckpointReader(file), flipped);
    resumed.run(600);
    const Difference d = compare(want, gather_state(resumed));
    EXPECT_TRUE(d.same_ids);
    EXPECT_LE(d.position, 1e-9) << "slabs, newton " << (flipped.domain.newton ? "on" : "off");
  }
  MPI_Barrier(MPI_COMM_WORLD);
  if (rank == 0) std::filesystem::remove_all(dir);
}

int main(int argc, char** argv) {
  MPI_Init(&argc, &argv);
  ::testing::InitGoogleTest(&argc, argv);
  for (int a = 1; a < argc; ++a) {
    const std::string arg = argv[a];
    if (arg == "--newton=on" || arg == "--newton=off") {
      g_newton = arg == "--newton=on";
    } else {
      std::fprintf(stderr, "test_many_ranks: unknown argument '%s' (allowed: --newton=on|off)\n", argv[a]);
      MPI_Abort(MPI_COMM_WORLD, 3);
    }
  }
  if (granflow::test::world_rank() != 0) {  // one report, from rank 0
    auto& listeners = ::testing::UnitTest::GetInstance()->listeners();
    delete listeners.Release(listeners.default_result_printer());
  }
  int rc = RUN_ALL_TESTS();
  int worst = 0;
  MPI_Allreduce(&rc, &worst, 1, MPI_INT, MPI_MAX, MPI_COMM_WORLD);
  MPI_Finalize();
  return worst;
}
