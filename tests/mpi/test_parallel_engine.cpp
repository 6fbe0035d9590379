// The DEM engine on 2 MPI ranks against the same engine on one: the same trajectory to round-off while the
// dynamics has not amplified it, the same statistics afterwards; histories, walls, the orifice and frozen
// particles across the cut; load balancing; empty ranks; checkpoints written on 2 ranks resumed on 2 (bit for
// bit) and on 1 (round-off). Run under mpiexec -n 2.
#include <gtest/gtest.h>
#include <mpi.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <numeric>
#include <optional>
#include <set>

#include <fmt/format.h>

#include "DemSupport.hpp"
#include "EngineState.hpp"
#include "granflow/schema/Checkpoint.hpp"
#include "granflow/schema/Error.hpp"
#include "granflow/simulation/Engine.hpp"

using namespace granflow;
using namespace granflow::simulation;
using granflow::test::compare;
using granflow::test::Difference;
using granflow::test::gather_state;
using granflow::test::world_rank;
using granflow::test::world_size;

namespace {

// A draining silo in miniature: a dense frictional packing on a slit orifice (two blocks), a rough wall of
// frozen particles at y < 1, smooth side walls; particles flow down through the x cuts between ranks.
struct Silo {
  Particles particles;
  EngineConfig config;
};
Silo silo(double mu = 0.3, NormalLaw law = NormalLaw::Hooke) {
  Silo s;
  s.particles = test::lattice_block(7, 6, 8, 1.02, 0.95, 1.0, 0.3, 5, 0.01);
  for (std::size_t i = 0; i < s.particles.size(); ++i)
    if (s.particles.y[i] < 1.0) s.particles.frozen[i] = 1;
  auto& c = s.config;
  c.law = law;
  c.contact.mu = mu;
  c.contact.kt = mu > 0 ? 2.0 / 7.0 * c.contact.kn : 0;
  c.walls = {PlaneWall{1, 0, true}, PlaneWall{1, 6.3, false}, PlaneWall{2, 0, true},
             PlaneWall{2, 8.3, false}};
  Block left, right;  // slit of width 4.5 at z in [1.9, 6.4]
  left.lo[0] = -3, left.hi[0] = 0, left.lo[1] = -1, left.hi[1] = 8, left.lo[2] = -1, left.hi[2] = 1.9;
  right = left, right.lo[2] = 6.4, right.hi[2] = 10;
  c.blocks = {left, right};
  return s;
}

EngineConfig on_world(EngineConfig c, std::array<int, 3> grid = {0, 1, 1}) {
  c.domain.comm = MPI_COMM_WORLD;
  c.domain.grid = grid;
  return c;
}

std::size_t global_ghosts(const Engine& e) {
  std::uint64_t g = e.particles().size() - e.local_count();
  MPI_Allreduce(MPI_IN_PLACE, &g, 1, MPI_UINT64_T, MPI_SUM, MPI_COMM_WORLD);
  return g;
}

}  // namespace

// The acceptance test of the issue: 1 rank and 2 ranks give the same trajectory to round-off over the first
// few thousand steps of a draining, frictional silo (3000 steps: particles cross the cut, contacts with
// ghosts form and break, histories migrate).
TEST(ParallelEngine, TwoRanksFollowOneRankToRoundOff) {
  ASSERT_EQ(world_size(), 2) << "run under mpiexec -n 2";
  Silo s = silo();
  Engine serial(s.particles, s.config);
  Engine par(s.particles, on_world(s.config));
  EXPECT_EQ(par.ranks(), 2);
  EXPECT_GT(par.local_count(), 0u);
  EXPECT_EQ(par.global_count(), s.particles.size());
  const auto cuts = par.cuts();
  ASSERT_EQ(cuts[0].size(), 3u);
  EXPECT_GT(cuts[0][1], 1.0);  // a cut through the packing
  EXPECT_LT(cuts[0][1], 7.0);
  std::size_t most_ghosts = 0;
  std::set<std::int64_t> owned_first;
  for (std::size_t i = 0; i < par.local_count(); ++i) owned_first.insert(par.particles().id[i]);
  for (int chunk = 0; chunk < 30; ++chunk) {
    serial.run(100);
    par.run(100);
    most_ghosts = std::max(most_ghosts, global_ghosts(par));
    EXPECT_EQ(par.contact_count(), serial.contact_count()) << "step " << serial.step();
  }
  const Difference d = compare(gather_state(serial), gather_state(par));
  EXPECT_TRUE(d.same_ids);
  EXPECT_LT(d.position, 1e-10);
  EXPECT_LT(d.velocity, 1e-7);
  EXPECT_GT(most_ghosts, 50u);
  // Particles changed owner (migration with their histories).
  std::size_t moved = 0;
  for (std::size_t i = 0; i < par.local_count(); ++i) moved += owned_first.count(par.particles().id[i]) == 0;
  std::uint64_t m = moved;
  MPI_Allreduce(MPI_IN_PLACE, &m, 1, MPI_UINT64_T, MPI_SUM, MPI_COMM_WORLD);
  EXPECT_GT(m, 0u);
  const Energies es = serial.energies(), ep = par.energies();
  EXPECT_NEAR(ep.elastic, es.elastic, 1e-9 * std::max(1.0, es.elastic));
  EXPECT_NEAR(ep.translational, es.translational, 1e-9);
}

// Hertz with tangential damping, and grids cut across y (through the rough wall) and across z (through the
// slit): the same trajectory to round-off.
TEST(ParallelEngine, OtherLawsAndGridsFollowOneRank) {
  for (const std::array<int, 3> grid : {std::array<int, 3>{1, 2, 1}, std::array<int, 3>{1, 1, 2}}) {
    Silo s = silo(0.4, NormalLaw::Hertz);
    s.config.contact.gamma_t = s.config.contact.gamma_n;
    Engine serial(s.particles, s.config);
    Engine par(s.particles, on_world(s.config, grid));
    serial.run(2000);
    par.run(2000);
    const Difference d = compare(gather_state(serial), gather_state(par));
    EXPECT_TRUE(d.same_ids);
    EXPECT_LT(d.position, 1e-10) << "grid " << grid[0] << grid[1] << grid[2];
    EXPECT_LT(d.velocity, 1e-7);
    EXPECT_GT(global_ghosts(par), 20u);
  }
}

// The full neighbour list (EngineConfig::NeighborListKind::Full) on 2 ranks: every particle sums its own
// partners in ascending id on whichever rank owns it, with ghosts as exact copies, so the 2-rank run is the
// 1-rank full-list run bit for bit (particles cross the cut, histories migrate), and both follow the half
// list to round-off. The silo's lattice packed dense (1 d apart, d in [1, 1.004]: lattice neighbours
// touch), so that hundreds of frictional contacts live across the cut.
TEST(ParallelEngine, FullListOnTwoRanksIsTheOneRankRunBitForBit) {
  Silo s = silo();
  s.particles = test::lattice_block(7, 6, 8, 1.0, 1.0, 1.004, 0.3, 5, 0.002);
  for (std::size_t i = 0; i < s.particles.size(); ++i)
    if (s.particles.y[i] < 1.0) s.particles.frozen[i] = 1;
  EngineConfig full = s.config;
  full.neighbor_list = EngineConfig::NeighborListKind::Full;
  Engine half(s.particles, s.config), serial(s.particles, full), par(s.particles, on_world(full));
  std::size_t most = 0;
  for (int chunk = 0; chunk < 20; ++chunk) {
    half.run(100), serial.run(100), par.run(100);
    EXPECT_EQ(par.contact_count(), serial.contact_count()) << "step " << serial.step();
    most = std::max(most, par.contact_count());
  }
  const Difference d = compare(gather_state(serial), gather_state(par));
  EXPECT_TRUE(d.same_ids);
  EXPECT_EQ(d.position, 0.0);
  EXPECT_EQ(d.velocity, 0.0);
  const Difference h = compare(gather_state(half), gather_state(par));
  EXPECT_LT(h.position, 1e-10);
  EXPECT_LT(h.velocity, 1e-7);
  EXPECT_GT(global_ghosts(par), 50u);
  EXPECT_GT(most, 150u) << "contacts, at most";  // 198 measured
  EXPECT_NEAR(par.energies().elastic, half.energies().elastic, 1e-9 * std::max(1.0, half.energies().elastic));
}

// Later the trajectories part (chaos amplifies round-off) but the statistics agree: how many particles left
// through the slit and the kinetic energy of the flow.
TEST(ParallelEngine, SameStatisticsAfterTheTrajectoriesPart) {
  Silo s = silo();
  Engine serial(s.particles, s.config);
  Engine par(s.particles, on_world(s.config));
  std::size_t gone_serial = 0, gone_par = 0;
  double ke_serial = 0, ke_par = 0;
  for (int chunk = 0; chunk < 100; ++chunk) {
    serial.run(500);
    par.run(500);
    gone_serial += serial.remove_below_x(-3.5).size();
    std::uint64_t g = par.remove_below_x(-3.5).size();
    MPI_Allreduce(MPI_IN_PLACE, &g, 1, MPI_UINT64_T, MPI_SUM, MPI_COMM_WORLD);
    gone_par += g;
    ke_serial += serial.energies().translational;
    ke_par += par.energies().translational;
  }
  EXPECT_GT(gone_serial, 30u);  // it drained
  EXPECT_NEAR(static_cast<double>(gone_par), static_cast<double>(gone_serial), 0.15 * gone_serial + 4);
  EXPECT_NEAR(ke_par, ke_serial, 0.1 * ke_serial);
  EXPECT_EQ(par.global_count(), s.particles.size() - gone_par);
}

// The silo drains: without rebalancing the lower slab empties; with it the cuts follow the particles.
TEST(ParallelEngine, RebalancesAsTheSiloDrains) {
  Silo s = silo(0.3);
  EngineConfig c = on_world(s.config);
  c.domain.balance_every = 1;
  Engine par(s.particles, c);
  const double cut0 = par.cuts()[0][1];
  for (int chunk = 0; chunk < 20; ++chunk) {
    par.run(500);
    par.remove_below_x(-4);
  }
  EXPECT_GT(par.rebalances(), 0u);
  EXPECT_NE(par.cuts()[0][1], cut0);
  std::uint64_t n = par.local_count(), most = n, sum = n;
  MPI_Allreduce(MPI_IN_PLACE, &most, 1, MPI_UINT64_T, MPI_MAX, MPI_COMM_WORLD);
  MPI_Allreduce(MPI_IN_PLACE, &sum, 1, MPI_UINT64_T, MPI_SUM, MPI_COMM_WORLD);
  // Balanced to within the threshold plus what moved since the last rebuild.
  EXPECT_LT(static_cast<double>(most), 1.15 * static_cast<double>(sum) / 2);
}

// One particle on two ranks: one rank is empty and the run still follows the serial one (a bouncing sphere
// with a wall; the ghost crosses the cut).
TEST(ParallelEngine, EmptyRanksAreAllowed) {
  Particles p;
  p.add(1, 3.0, 0.7, 0.7, 1.0);
  p.add(2, 1.2, 0.7, 0.72, 1.0);
  EngineConfig c;
  c.contact.mu = 0.3;
  c.walls = {PlaneWall{0, 0, true}};
  Engine serial(p, c);
  Engine par(p, on_world(c));
  serial.run(5000);
  par.run(5000);
  const Difference d = compare(gather_state(serial), gather_state(par));
  EXPECT_TRUE(d.same_ids);
  EXPECT_LT(d.position, 1e-12);
  Particles one;
  one.add(7, 2.0, 0.5, 0.5, 1.0);
  Engine lonely(one, on_world(c)), alone(one, c);
  std::uint64_t empty = lonely.local_count() == 0;
  MPI_Allreduce(MPI_IN_PLACE, &empty, 1, MPI_UINT64_T, MPI_SUM, MPI_COMM_WORLD);
  EXPECT_EQ(empty, 1u);
  lonely.run(100000);  // falls onto the wall and bounces to rest
  alone.run(100000);
  EXPECT_EQ(lonely.global_count(), 1u);
  EXPECT_LT(compare(gather_state(lonely), gather_state(alone)).position, 1e-12);
  EXPECT_LT(lonely.energies().total(), 0.8 * 2.0 * std::numbers::pi / 6);  // bounced, losing energy
}

// Pouring on two ranks: every rank passes the same batch, each keeps what falls in its box.
TEST(ParallelEngine, AddedParticlesGoToTheirOwners) {
  Silo s = silo();
  Engine par(s.particles, on_world(s.config));
  Particles more;
  for (int k = 0; k < 10; ++k) more.add(10000 + k, 9.0 + 1.1 * (k % 2), 2.0, 0.7 + 0.8 * k, 1.0);
  par.add_particles(more);
  EXPECT_EQ(par.global_count(), s.particles.size() + 10);
  const Particles near = par.gather_in_box({8.5, 0, 0}, {20, 10, 10});
  EXPECT_EQ(near.size(), 10u);
  par.run(500);
  EXPECT_EQ(par.global_count(), s.particles.size() + 10);
}

// A checkpoint written by 2 ranks resumes on 2 ranks bit for bit and on 1 rank to round-off.
TEST(ParallelEngine, CheckpointResumesOnTheSameOrAnotherRankCount) {
  const int rank = world_rank();
  std::string dir;
  if (rank == 0) {
    dir =
        (std::filesystem::temp_directory_path() / ("granflow-mpi-ck-" + std::to_string(::getpid()))).string();
    std::filesystem::create_directories(dir);
  }
  int len = static_cast<int>(dir.size());
  MPI_Bcast(&len, 1, MPI_INT, 0, MPI_COMM_WORLD);
  dir.resize(static_cast<std::size_t>(len));
  MPI_Bcast(dir.data(), len, MPI_CHAR, 0, MPI_COMM_WORLD);
  const std::string file = dir + "/par.checkpoint";

  Silo s = silo(0.4);
  s.config.reorder_every = 3;
  EngineConfig c = on_world(s.config);
  c.domain.balance_every = 2;
  Engine straight(s.particles, c), first(s.particles, c);
  straight.run(1500);
  first.run(1500);
  first.remove_below_x(-4);
  straight.remove_below_x(-4);
  {
    std::optional<schema::CheckpointWriter> w;
    if (rank == 0) w.emplace(file, "test");
    first.save(w ? &*w : nullptr);
    if (w) w->commit();
  }
  MPI_Barrier(MPI_COMM_WORLD);
  straight.run(1500);
  // Same rank count: bit for bit.
  Engine again = Engine::restore(schema::CheckpointReader(file), c);
  EXPECT_EQ(again.step(), 1500);
  again.run(1500);
  const auto a = gather_state(straight), b = gather_state(again);
  ASSERT_EQ(a.size(), b.size());
  bool bitwise = true;
  for (const auto& [id, v] : a) bitwise = bitwise && b.count(id) && b.at(id) == v;
  EXPECT_TRUE(bitwise);
  EXPECT_EQ(again.neighbor_rebuilds(), straight.neighbor_rebuilds());
  EXPECT_EQ(again.rebalances(), straight.rebalances());
  // One rank (each rank alone, serially): the same physics to round-off.
  Engine alone = Engine::restore(schema::CheckpointReader(file), s.config);
  EXPECT_EQ(alone.ranks(), 1);
  alone.run(1500);
  const Difference d = compare(a, gather_state(alone));
  EXPECT_TRUE(d.same_ids);
  EXPECT_LT(d.position, 1e-9);
  MPI_Barrier(MPI_COMM_WORLD);
  if (rank == 0) std::filesystem::remove_all(dir);
}

// A failure on one rank (a particle shot through the skin) is reported by every rank with the same message
// instead of leaving the other waiting.
TEST(ParallelEngine, AFailureOnOneRankStopsEveryRank) {
  Silo s = silo();
  // The highest particle (rank 1's slab) gets a speed that crosses half the skin in one step.
  const auto top = std::max_element(s.particles.x.begin(), s.particles.x.end()) - s.particles.x.begin();
  s.particles.vz[static_cast<std::size_t>(top)] = 5000;
  Engine par(s.particles, on_world(s.config));
  try {
    par.run(10);
    ADD_FAILURE() << "no failure";
  } catch (const RuntimeFailure& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("rank 1 of 2"), std::string::npos) << what;
    EXPECT_NE(what.find(fmt::format("particle id {}", s.particles.id[static_cast<std::size_t>(top)])),
              std::string::npos)
        << what;
  }
}

// The impact criterion across ranks: a deep impact on rank 1 stops every rank with the same message, a
// moderate one warns every rank once, with the same text.
TEST(ParallelEngine, ImpactCriterionIsTheSameOnEveryRank) {
  for (double speed : {300.0, 100.0}) {
    Silo s = silo();
    // The highest particle (rank 1's slab) is shot down onto the one below it.
    const auto top = static_cast<std::size_t>(std::max_element(s.particles.x.begin(), s.particles.x.end()) -
                                              s.particles.x.begin());
    s.particles.vx[top] = -speed;
    s.config.gravity = 0;
    Engine par(s.particles, on_world(s.config));
    std::string what;
    try {
      par.run(40);
      const auto w = par.take_warnings();
      ASSERT_EQ(w.size(), 1u) << "speed " << speed;
      what = w[0];
    } catch (const RuntimeFailure& e) {
      EXPECT_EQ(speed, 300.0) << e.what();
      what = e.what();
    }
    EXPECT_NE(what.find(speed == 300 ? "stop above 50 %" : "warned once per run"), std::string::npos) << what;
    EXPECT_NE(what.find(fmt::format("particle id {}", s.particles.id[top])), std::string::npos) << what;
    // The same text on both ranks.
    int len = static_cast<int>(what.size()), other = 0;
    MPI_Allreduce(&len, &other, 1, MPI_INT, MPI_MAX, MPI_COMM_WORLD);
    EXPECT_EQ(len, other);
    std::string all(static_cast<std::size_t>(2 * other), '\0');
    what.resize(static_cast<std::size_t>(other));
    MPI_Allgather(what.data(), other, MPI_CHAR, all.data(), other, MPI_CHAR, MPI_COMM_WORLD);
    EXPECT_EQ(all.substr(0, static_cast<std::size_t>(other)), all.substr(static_cast<std::size_t>(other)));
  }
}

int main(int argc, char** argv) {
  MPI_Init(&argc, &argv);
  ::testing::InitGoogleTest(&argc, argv);
  if (world_rank() != 0) {  // one report, from rank 0
    auto& listeners = ::testing::UnitTest::GetInstance()->listeners();
    delete listeners.Release(listeners.default_result_printer());
  }
  int rc = RUN_ALL_TESTS();
  int worst = 0;
  MPI_Allreduce(&rc, &worst, 1, MPI_INT, MPI_MAX, MPI_COMM_WORLD);
  MPI_Finalize();
  return worst;
}
