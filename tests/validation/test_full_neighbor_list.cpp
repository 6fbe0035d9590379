// The full neighbour list (EngineConfig::NeighborListKind::Full, engine/FullListKernels.hpp): every particle
// sums its own partners' forces in ascending partner id. It follows the half list's trajectory to round-off
// on a frictional packing with walls, a block and frozen particles (the sums are in another order, so not
// bit for bit); its per-particle order is fixed, so reordering the particles in memory changes nothing, bit
// for bit; both directions of a pair hold springs that are exact negatives of each other; a checkpoint
// resumes bit for bit and is refused by a half-list configuration. On 2 ranks:
// tests/mpi/test_parallel_engine.cpp.
#include <gtest/gtest.h>

#include <cmath>
#include <array>
#include <cstdio>
#include <map>
#include <string>

#include "DemSupport.hpp"
#include "TestSupport.hpp"
#include "granflow/schema/Checkpoint.hpp"
#include "granflow/simulation/Engine.hpp"

using namespace granflow;
using namespace granflow::simulation;

namespace {

constexpr auto kFull = EngineConfig::NeighborListKind::Full;

// A dense, colliding frictional packing: 8 x 6 x 6 jittered spheres (d in [1, 1.004], 1 d apart: lattice
// neighbours overlap by up to ~0.4 % of d) with rms speed 0.3 d/tau under gravity, on a floor with 4 side
// walls ~0.01 d from the outer centres' surfaces, a ceiling block, and the bottom layer frozen. A reorder
// every other rebuild, rebuilds forced every 100 steps (run()): the particles' order in memory changes
// often, and with it the half list's summation order.
struct Packing {
  Particles particles;
  EngineConfig config;
};
Packing packing(NormalLaw law, double mu) {
  Packing s;
  s.particles = test::lattice_block(8, 6, 6, 1.0, 1.0, 1.004, 0.3, 7, 0.002);
  for (std::size_t i = 0; i < s.particles.size(); ++i)
    if (s.particles.x[i] < 1.0) s.particles.frozen[i] = 1;
  EngineConfig& c = s.config;
  c.law = law;
  c.contact.mu = mu;
  c.contact.kt = 2.0 / 7.0 * c.contact.kn;
  c.contact.gamma_t = law == NormalLaw::Hertz ? 0.5 * c.contact.gamma_n : 0;
  c.material.youngs_modulus = 1e5, c.material.poisson_ratio = 0.3, c.material.restitution = 0.7;  // HertzMaterial
  c.material.mu = mu;
  c.walls = {PlaneWall{0, 0, true}, PlaneWall{1, 0, true}, PlaneWall{1, 6.04, false}, PlaneWall{2, 0, true},
             PlaneWall{2, 6.04, false}};
  Block ceiling;
  ceiling.lo[0] = 8.3, ceiling.hi[0] = 10, ceiling.lo[1] = ceiling.lo[2] = -1, ceiling.hi[1] = ceiling.hi[2] = 8;
  c.blocks = {ceiling};
  c.reorder_every = 2;
  return s;
}

// n steps in chunks of 100, each chunk starting with a neighbour rebuild.
void run(Engine& e, int n) {
  for (int k = 0; k < n; k += 100) {
    e.invalidate();
    e.run(100);
  }
}

// Largest |a - b| of positions and of velocities and spins, matched by id.
std::pair<double, double> difference(const Engine& a, const Engine& b) {
  const Particles &pa = a.particles(), &pb = b.particles();
  std::map<std::int64_t, std::size_t> at;
  for (std::size_t i = 0; i < b.local_count(); ++i) at[pb.id[i]] = i;
  EXPECT_EQ(a.local_count(), b.local_count());
  double dx = 0, dv = 0;
  for (std::size_t i = 0; i < a.local_count(); ++i) {
    const std::size_t k = at.at(pa.id[i]);
    using Array = std::vector<double> Particles::*;
    for (Array v : {&Particles::x, &Particles::y, &Particles::z})
      dx = std::max(dx, std::fabs((pa.*v)[i] - (pb.*v)[k]));
    for (Array v : {&Particles::vx, &Particles::vy, &Particles::vz, &Particles::wx, &Particles::wy, &Particles::wz})
      dv = std::max(dv, std::fabs((pa.*v)[i] - (pb.*v)[k]));
  }
  return {dx, dv};
}

// The springs of a full-list engine, as its checkpoint stores them (each particle's own, keyed by partner id):
// every touching pair is there from both sides, with springs that are exact negatives of each other (both
// directions integrate the same spring). Returns the pairs with a nonzero spring.
std::size_t expect_mirrored_springs(const Engine& e, const std::string& path) {
  {
    schema::CheckpointWriter w(path, "test");
    e.save(w);
    w.commit();
  }
  const schema::CheckpointReader r(path);
  const auto id = r.int64s("id"), partner = r.int64s("history_partner");
  const auto count = r.uint32s("history_count");
  const auto shear = r.doubles("history_shear");
  std::map<std::pair<std::int64_t, std::int64_t>, std::array<double, 3>> spring;
  std::size_t k = 0;
  for (std::size_t i = 0; i < id.size(); ++i)
    for (std::uint32_t c = 0; c < count[i]; ++c, ++k)
      spring[{id[i], partner[k]}] = {shear[3 * k], shear[3 * k + 1], shear[3 * k + 2]};
  std::size_t nonzero = 0;
  for (const auto& [key, s] : spring) {
    const auto other = spring.find({key.second, key.first});
    if (other == spring.end()) {
      ADD_FAILURE() << "pair " << key.first << "-" << key.second << " held by one side only";
      continue;
    }
    for (int q = 0; q < 3; ++q) EXPECT_EQ(s[q], -other->second[q]) << key.first << "-" << key.second;
    nonzero += key.first < key.second && (s[0] != 0 || s[1] != 0 || s[2] != 0);
  }
  return nonzero;
}

}  // namespace

// The test: 1000 steps of the frictional packing with walls give the half list's trajectory to
// <= 1e-10 d, with the same contacts every 100 steps, for the Hooke, Hertz and Hertz-Mindlin-from-material
// rows of the contact table (the last with kReff: lever arms r - delta / 2).
TEST(FullNeighborList, FollowsTheHalfListToRoundOff) {
  for (auto [law, mu] : {std::pair{NormalLaw::Hooke, 0.5}, std::pair{NormalLaw::Hertz, 0.4},
                         std::pair{NormalLaw::HertzMaterial, 0.4}}) {
    Packing s = packing(law, mu);
    EngineConfig full_config = s.config;
    full_config.neighbor_list = kFull;
    Engine half(s.particles, s.config), full(s.particles, full_config);
    std::size_t most = 0;
    for (int k = 0; k < 10; ++k) {
      run(half, 100);
      run(full, 100);
      EXPECT_EQ(full.contact_count(), half.contact_count()) << "step " << half.step();
      most = std::max(most, half.contact_count());
    }
    const auto [dx, dv] = difference(half, full);
    EXPECT_LE(dx, 1e-10) << "law " << static_cast<int>(law);
    std::printf("law %d: dx %.3g dv %.3g most contacts %zu\n", static_cast<int>(law), dx, dv, most);
    EXPECT_LE(dv, 1e-7);
    EXPECT_GT(dx + dv, 0.0);  // another summation order: not the same bits (the list is really the full one)
    EXPECT_GT(most, 200u);    // contacts with friction history, walls and the block
    const Energies eh = half.energies(), ef = full.energies();
    EXPECT_NEAR(ef.elastic, eh.elastic, 1e-9 * std::max(1.0, eh.elastic));  // each pair counted once
    EXPECT_GT(eh.elastic, 0.0);
    EXPECT_GT(full.memory_bytes(), half.memory_bytes());  // both directions of every local pair
    test::ScratchDir dir;
    EXPECT_GT(expect_mirrored_springs(full, dir.file("c.h5")), 30u);  // 43 to 200+ measured
  }
}

// Each particle's forces are summed in ascending partner id whatever the particles' order in memory: the
// run that reorders by cell every rebuild and the one that never reorders are the same bits.
TEST(FullNeighborList, SummationOrderDoesNotDependOnStorage) {
  Packing s = packing(NormalLaw::Hooke, 0.5);
  s.config.neighbor_list = kFull;
  EngineConfig never = s.config, always = s.config;
  never.reorder_every = 0, always.reorder_every = 2;
  Engine a(s.particles, never), b(s.particles, always);
  run(a, 1000), run(b, 1000);
  EXPECT_GT(b.reorders(), 3u);
  const auto [dx, dv] = difference(a, b);
  EXPECT_EQ(dx, 0.0);
  EXPECT_EQ(dv, 0.0);
}

// A checkpoint of a full-list run resumes bit for bit (the springs of both directions carried by partner
// id through the file); a half-list configuration refuses it, naming the difference.
TEST(FullNeighborList, CheckpointResumesBitForBit) {
  test::ScratchDir dir;
  Packing s = packing(NormalLaw::Hooke, 0.5);
  s.config.neighbor_list = kFull;
  Engine a(s.particles, s.config), b(s.particles, s.config);
  run(a, 1600);
  run(b, 800);
  {
    schema::CheckpointWriter w(dir.file("c.h5"), "test");
    b.save(w);
    w.commit();
  }
  Engine c = Engine::restore(schema::CheckpointReader(dir.file("c.h5")), s.config);
  run(c, 800);
  ASSERT_EQ(c.step(), a.step());
  EXPECT_EQ(c.neighbor_rebuilds(), a.neighbor_rebuilds());
  const auto [dx, dv] = difference(a, c);
  EXPECT_EQ(dx, 0.0);
  EXPECT_EQ(dv, 0.0);
  EXPECT_GT(a.contact_count(), 30u);
  EngineConfig half = s.config;
  half.neighbor_list = EngineConfig::NeighborListKind::Half;
  test::expect_input_error([&] { Engine::restore(schema::CheckpointReader(dir.file("c.h5")), half); },
                           {"c.h5", "engine configuration", "neighbor_list=full"});
}
