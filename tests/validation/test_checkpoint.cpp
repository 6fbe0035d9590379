// Exact restart: 2N steps in one go equal N steps, a checkpoint written to disk, a restored engine and N more
// steps, bit for bit (positions, velocities, spins, histories through reorders, walls and blocks; with the
// rolling-resistance history too).
// Checkpoints are written atomically and refused when damaged or written for another configuration.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>

#include "DemSupport.hpp"
#include "TestSupport.hpp"
#include "granflow/schema/Checkpoint.hpp"
#include "granflow/schema/TrajectoryReader.hpp"
#include "granflow/simulation/Scene.hpp"
#include "granflow/simulation/SceneRun.hpp"

using namespace granflow;
using namespace granflow::simulation;

namespace {
EngineConfig config() {
  EngineConfig cfg;
  cfg.contact.mu = 0.4;
  cfg.reorder_every = 2;  // reorder often, so histories cross several reorders
  // A closed box (the block is the z ceiling): the colliding gas stays dense.
  cfg.walls = {PlaneWall{0, 0, true}, PlaneWall{0, 7.2, false}, PlaneWall{1, 0, true}, PlaneWall{1, 7, false},
               PlaneWall{2, 0, true}};
  Block b;
  b.lo[0] = -5, b.hi[0] = 30, b.lo[1] = -1, b.hi[1] = 8, b.lo[2] = 7.2, b.hi[2] = 9;
  cfg.blocks = {b};
  return cfg;
}

// Writes e's checkpoint to `path` (atomically: committed).
void save_to(const Engine& e, const std::string& path) {
  schema::CheckpointWriter w(path, "test");
  e.save(w);
  w.commit();
}

// 4000 steps in one go against 2000, a checkpoint on disk, a restore and 2000 more: bit for bit.
void expect_resume_bit_for_bit(const Particles& p, const EngineConfig& cfg) {
  test::ScratchDir dir;
  Engine a(p, cfg), b(p, cfg);
  std::size_t most = 0;
  for (int s = 0; s < 40; ++s) {
    a.run(100);
    most = std::max(most, a.contact_count());
  }
  b.run(2000);
  save_to(b, dir.file("c.h5"));
  EXPECT_FALSE(std::filesystem::exists(dir.file("c.h5.partial")));
  Engine c = Engine::restore(schema::CheckpointReader(dir.file("c.h5")), cfg);
  EXPECT_EQ(c.step(), 2000);
  c.run(2000);
  EXPECT_EQ(c.step(), a.step());
  EXPECT_EQ(c.neighbor_rebuilds(), a.neighbor_rebuilds());
  EXPECT_EQ(c.reorders(), a.reorders());
  EXPECT_GT(a.reorders(), 3u);
  const auto &pa = a.particles(), &pc = c.particles();
  ASSERT_EQ(pa.id, pc.id);
  EXPECT_EQ(pa.x, pc.x);
  EXPECT_EQ(pa.y, pc.y);
  EXPECT_EQ(pa.z, pc.z);
  EXPECT_EQ(pa.vx, pc.vx);
  EXPECT_EQ(pa.wx, pc.wx);
  EXPECT_EQ(pa.wy, pc.wy);
  EXPECT_EQ(pa.wz, pc.wz);
  EXPECT_GT(most, 10u);  // a colliding, frictional packing with live histories at the checkpoint
}

// The law hertz_material with rolling resistance (contact/RollingSds.hpp): 6 doubles of history per pair,
// wall and block contact, the rolling displacement included in the checkpoint.
EngineConfig rolling_config() {
  EngineConfig cfg = config();
  cfg.law = NormalLaw::HertzMaterial;
  cfg.material.youngs_modulus = 1e5, cfg.material.poisson_ratio = 0.3, cfg.material.restitution = 0.7;
  cfg.material.mu = 0.4;
  cfg.rolling.on = true;
  cfg.rolling.k_roll = 1000, cfg.rolling.gamma_roll = 0.2, cfg.rolling.mu_roll = 0.1;
  return cfg;
}
}  // namespace

TEST(Checkpoint, ResumeIsBitForBit) {
  expect_resume_bit_for_bit(test::lattice_block(6, 6, 6, 1.105, 0.9, 1.1, 1.5, 13), config());
}

TEST(Checkpoint, ResumeWithRollingResistanceIsBitForBit) {
  auto p = test::lattice_block(6, 6, 6, 1.105, 0.9, 1.1, 1.5, 13);
  for (std::size_t i = 0; i < p.size(); ++i)  // spins: the rolling springs load at once
    p.wx[i] = std::sin(1.3 * i), p.wy[i] = std::cos(0.7 * i), p.wz[i] = std::sin(0.4 * i);
  expect_resume_bit_for_bit(p, rolling_config());
}

// Masses set by hand (the engine keeps only their inverses, State.hpp: 1 / inv_mass is not always the mass
// given) and frozen particles: the checkpoint holds the inverse masses as the run kept them and that the
// masses are not all unit-density spheres, so the resumed run is bit for bit (it is not when the restore
// takes the masses from the radii), and reports the masses and frozen flags of the uninterrupted run.
TEST(Checkpoint, ResumeWithMassesSetByHandIsBitForBit) {
  auto p = test::lattice_block(6, 6, 6, 1.105, 0.9, 1.1, 1.5, 13);
  int changed = 0;
  for (std::size_t i = 0; i < p.size(); ++i) {
    if (i % 3 == 0) p.mass[i] *= 2.5;  // density 2.5
    if (i % 3 == 0) changed += 1.0 / (1.0 / p.mass[i]) != p.mass[i];
    if (i % 17 == 4) p.frozen[i] = 1;
  }
  ASSERT_GT(changed, 0);  // masses whose inverse does not give them back
  expect_resume_bit_for_bit(p, config());
  Engine a(p, config());
  a.run(300);
  test::ScratchDir dir;
  save_to(a, dir.file("m.h5"));
  Engine c = Engine::restore(schema::CheckpointReader(dir.file("m.h5")), config());
  const Particles &pa = a.particles(), &pc = c.particles();
  EXPECT_EQ(pa.mass, pc.mass);
  EXPECT_EQ(pa.frozen, pc.frozen);
  for (std::size_t i = 0; i < pa.size(); ++i) {
    const auto k = static_cast<std::size_t>(pa.id[i] - p.id[0]);  // lattice ids are consecutive
    ASSERT_EQ(pa.frozen[i], p.frozen[k]);
    if (p.frozen[k]) continue;
    ASSERT_LE(std::abs(pa.mass[i] - p.mass[k]), std::nextafter(p.mass[k], 1e9) - p.mass[k]);
  }
}

TEST(Checkpoint, RefusesAnotherConfigurationOrADamagedFile) {
  test::ScratchDir dir;
  Engine e(test::lattice_block(3, 3, 3, 1.2, 1.0, 1.0, 0.5, 2), config());
  e.run(10);
  save_to(e, dir.file("c.h5"));
  EngineConfig other = config();
  other.contact.mu = 0.2;
  test::expect_input_error([&] { Engine::restore(schema::CheckpointReader(dir.file("c.h5")), other); },
                           {"c.h5", "engine configuration", "mu=0.4", "mu=0.2"});
  std::filesystem::copy_file(dir.file("c.h5"), dir.file("cut.h5"));
  std::filesystem::resize_file(dir.file("cut.h5"), std::filesystem::file_size(dir.file("c.h5")) / 2);
  test::expect_input_error([&] { schema::CheckpointReader r(dir.file("cut.h5")); }, {"cut.h5"});
  std::ofstream(dir.file("text.h5")) << "not a checkpoint";
  test::expect_input_error([&] { schema::CheckpointReader r(dir.file("text.h5")); },
                           {"text.h5", "not an HDF5 file"});
  {  // an abandoned checkpoint leaves the previous one intact and no .partial
    schema::CheckpointWriter w(dir.file("c.h5"), "test");
    w.put("x", std::vector<double>{1, 2, 3});
  }
  EXPECT_FALSE(std::filesystem::exists(dir.file("c.h5.partial")));
  EXPECT_EQ(Engine::restore(schema::CheckpointReader(dir.file("c.h5")), config()).step(), 10);
  // a checkpoint with rolling resistance resumes only with the same rolling model and constants
  Engine r(test::lattice_block(3, 3, 3, 1.2, 1.0, 1.0, 0.5, 2), rolling_config());
  r.run(10);
  save_to(r, dir.file("r.h5"));
  EngineConfig no_rolling = rolling_config();
  no_rolling.rolling.on = false;
  test::expect_input_error([&] { Engine::restore(schema::CheckpointReader(dir.file("r.h5")), no_rolling); },
                           {"r.h5", "engine configuration", "law=hertz_material+rolling_sds", "k_roll=1000"});
  EngineConfig stiffer = rolling_config();
  stiffer.rolling.k_roll = 2000;
  test::expect_input_error([&] { Engine::restore(schema::CheckpointReader(dir.file("r.h5")), stiffer); },
                           {"r.h5", "k_roll=1000", "k_roll=2000"});
  EXPECT_EQ(Engine::restore(schema::CheckpointReader(dir.file("r.h5")), rolling_config()).step(), 10);
}

TEST(Checkpoint, InterruptedSceneResumesToTheSameTrajectoryFile) {
  // A small silo being poured into and draining through its slit (pour, removal, orifice, friction): run it
  // straight through, and again interrupted after step 9500 (a checkpoint every 4000 steps and one at the
  // interruption) then resumed. The two trajectory files must be identical frame by frame.
  const char* text = R"(scene: resume
seed: 4
timestep: 1.0e-4
steps: 20000
contact: {law: hooke, kn: 2.0e5, mu: 0.3}
particles:
  lattice: {region: {x: [0.2, 4], y: [0, 4], z: [0, 8]}, spacing: 1.1, jitter: 0.03, velocity_rms: 0.3}
pour: {region: {x: [6, 9], y: [0, 4], z: [0, 8]}, rate: 100, count: 30, velocity: [-1, 0, 0]}
walls:
  - {axis: y, position: 0, side: above}
  - {axis: y, position: 4, side: below}
  - {axis: z, position: 0, side: above}
  - {axis: z, position: 8, side: below}
orifice: {x: [-5, 0], y: [0, 4], z: [0, 8], slit_center: 4, slit_width: 3}
removal: {below_x: -1}
output: {every: 1000, fields: [velocity, angular_velocity, diameter]}
)";
  test::ScratchDir dir;
  const Scene scene = parse_scene(text, "resume.yaml");
  const auto straight = run_scene(scene, dir.file("a.h5"));
  RunOptions first;
  first.checkpoint_path = dir.file("run.ckpt");
  first.checkpoint_every = 4000;
  first.interrupt = [](std::int64_t step) { return step >= 9500; };
  const auto part = run_scene(scene, dir.file("c.h5"), first);
  EXPECT_TRUE(part.interrupted);
  // Polled every step: the run ends after the step during which the request came, inside a snapshot
  // interval, and the resumed run must still meet the same snapshot, removal and pour steps.
  EXPECT_EQ(part.last.step, 9501);
  EXPECT_EQ(part.checkpoints, 3u);  // at 4000, 8000 and at the interruption
  EXPECT_FALSE(std::filesystem::exists(dir.file("c.h5")));
  EXPECT_TRUE(std::filesystem::exists(dir.file("c.h5.partial")));
  RunOptions second;
  second.resume_from = dir.file("run.ckpt");
  const auto rest = run_scene(scene, dir.file("c.h5"), second);
  EXPECT_EQ(rest.last.step, 20000);
  EXPECT_EQ(rest.removed, straight.removed);
  EXPECT_GT(straight.removed, 0u);
  EXPECT_EQ(straight.poured, 30u);
  schema::validate_trajectories(dir.file("c.h5"));
  schema::TrajectoryReader a(dir.file("a.h5")), c(dir.file("c.h5"));
  ASSERT_EQ(a.frame_count(), c.frame_count());
  EXPECT_EQ(a.times(), c.times());
  for (std::size_t k = 0; k < a.frame_count(); ++k) test::expect_same_rows(a.read_frame(k), c.read_frame(k));
}
