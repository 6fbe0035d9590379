// Stiff and extreme cases: coincident centres, large overlaps, a particle crossing the skin in one step,
// polydispersity 0.5-1.5 d against the reference, very large friction, NaN input; solid walls and blocks,
// the impact criterion, initial overlaps, frozen particles' velocity, a failed run's kept files (issue 16).
#include <gtest/gtest.h>

#include <fmt/format.h>

#include <cmath>
#include <cstdio>
#include <numbers>

#include <filesystem>
#include <limits>

#include "DemSupport.hpp"
#include "TestSupport.hpp"
#include "granflow/schema/TrajectoryReader.hpp"
#include "granflow/simulation/ReferenceEngine.hpp"
#include "granflow/simulation/Scene.hpp"
#include "granflow/simulation/SceneRun.hpp"

using namespace granflow;
using namespace granflow::simulation;

TEST(DemExtremes, CoincidentCentresSeparateWithoutNaN) {
  for (double mu : {0.0, 0.3}) {
    Particles p;
    p.add(1, 5, 5, 5, 1.0);
    p.add(2, 5, 5, 5, 1.0);
    p.wy[0] = 3;  // spin must not turn the undefined normal into NaN
    EngineConfig cfg;
    cfg.gravity = 0;
    cfg.contact.mu = mu;
    cfg.dt = 1e-5;
    cfg.allow_overlap = true;  // a 100 % overlap on purpose
    Engine e(std::move(p), cfg);
    e.run(2000);
    const auto& q = e.particles();
    for (std::size_t i = 0; i < 2; ++i)
      for (double v : {q.x[i], q.y[i], q.z[i], q.vx[i], q.wx[i], q.wy[i]}) ASSERT_TRUE(std::isfinite(v));
    EXPECT_GT(std::fabs(q.x[0] - q.x[1]), 1.0) << "pushed apart along x (the defined direction)";
    EXPECT_NEAR(q.vx[0] + q.vx[1], 0.0, 1e-9) << "momentum conserved";
  }
}

TEST(DemExtremes, LargeOverlapResolvesWithoutNaN) {
  Particles p;
  p.add(1, 0.0, 0, 0, 1.0);
  p.add(2, 0.5, 0, 0, 1.0);  // overlapping by half a diameter
  EngineConfig cfg;
  cfg.gravity = 0;
  cfg.dt = 1e-5;
  cfg.allow_overlap = true;  // the 50 % overlap is the point
  Engine e(std::move(p), cfg);
  const double e0 = e.energies().total();
  e.run(5000);
  const auto& q = e.particles();
  EXPECT_GT(std::fabs(q.x[1] - q.x[0]), 1.0);
  EXPECT_LT(e.energies().total(), e0);  // damped: energy only lost
  EXPECT_TRUE(std::isfinite(q.vx[0]));
}

TEST(DemExtremes, SkinCrossingInOneStepIsDetected) {
  Particles p;
  p.add(7, 0, 0, 0, 1.0);
  p.add(8, 3, 0, 0, 1.0);
  p.vx[0] = 2500;  // 0.25 d per step at dt = 1e-4, more than skin/2 = 0.1 d
  EngineConfig cfg;
  cfg.gravity = 0;
  Engine e(std::move(p), cfg);
  try {
    e.run(10);
    ADD_FAILURE() << "not detected";
  } catch (const RuntimeFailure& err) {
    const std::string w = err.what();
    EXPECT_NE(w.find("particle id 7"), std::string::npos) << w;
    EXPECT_NE(w.find("half the neighbour skin"), std::string::npos) << w;
    EXPECT_NE(w.find("Reduce dt"), std::string::npos) << w;
  }
}

TEST(DemExtremes, NonFiniteInputRefused) {
  Particles p;
  p.add(1, 0, 0, std::nan(""), 1.0);
  test::expect_input_error([&] { Engine e(p, EngineConfig{}); },
                           {"particle id 1 state (z)", "nan", "finite"});
  EngineConfig bad;
  bad.contact.kn = -1;
  Particles ok;
  ok.add(1, 0, 0, 0, 1);
  test::expect_input_error([&] { Engine e(ok, bad); }, {"contact.kn", "-1", "> 0"});
}

TEST(DemExtremes, WidePolydispersityMatchesReference) {
  EngineConfig cfg;
  cfg.reorder_every = 0;  // compared index by index
  cfg.walls = test::box_walls(50, 7.6, 7.6);
  auto p = test::lattice_block(5, 5, 5, 1.52, 0.5, 1.5, 1.0, 17);  // diameters 0.5-1.5 d
  Engine fast(p, cfg);
  ReferenceEngine ref(p, cfg);
  fast.run(2000);
  ref.run(2000);
  double worst = 0;
  for (std::size_t i = 0; i < p.size(); ++i)
    worst = std::max({worst, std::fabs(fast.particles().x[i] - ref.particles().x[i]),
                      std::fabs(fast.particles().y[i] - ref.particles().y[i]),
                      std::fabs(fast.particles().z[i] - ref.particles().z[i])});
  EXPECT_LT(worst, 1e-12);
}

TEST(DemExtremes, VeryLargeFrictionRollsAtOnce) {
  EngineConfig cfg;
  cfg.contact.mu = 1e6;
  cfg.walls = {PlaneWall{0, 0.0, true}};
  Particles p;
  p.add(1, 0.5 - std::numbers::pi / 6 / 2e5, 0, 0, 1.0);
  p.vz[0] = 1.0;
  Engine e(std::move(p), cfg);
  e.run(3000);
  double vz = 0;
  for (int s = 0; s < 2000; ++s) {
    e.run(1);
    vz += e.particles().vz[0] / 2000;
  }
  // No sliding phase: the tangential spring alone brings the contact point to rest; the mean velocity is the
  // rolling one, 5/7 v0 (angular momentum about the contact point is conserved whatever the friction).
  EXPECT_NEAR(vz, 5.0 / 7.0, 0.01);
  EXPECT_TRUE(std::isfinite(e.particles().wy[0]));
}

TEST(DemRemoval, RemovingParticlesKeepsTheOthersContactHistories) {
  // A frictional cluster colliding in free fall, with stray particles interleaved in index order that start
  // below the removal plane. Removing the strays shifts every index; the cluster must evolve exactly as it
  // does when the strays never existed (same contacts, same histories, same summation order).
  EngineConfig cfg;
  cfg.contact.mu = 0.5;
  cfg.reorder_every = 0;  // compared index by index
  auto cluster = test::lattice_block(4, 4, 4, 1.105, 0.9, 1.1, 1.5, 3);
  Particles with;
  std::int64_t stray_id = 1000;
  for (std::size_t i = 0; i < cluster.size(); ++i) {
    with.add(cluster.id[i], cluster.x[i], cluster.y[i], cluster.z[i], 2 * cluster.radius[i]);
    const std::size_t k = with.size() - 1;
    with.vx[k] = cluster.vx[i], with.vy[k] = cluster.vy[i], with.vz[k] = cluster.vz[i];
    if (i % 7 == 3) with.add(stray_id++, -20.0 - static_cast<double>(i), 2, 2, 1.0);  // far below
  }
  Engine a(cluster, cfg), b(with, cfg);
  a.run(400);
  b.run(200);
  Particles gone = b.remove_below_x(-10);
  EXPECT_EQ(gone.size(), static_cast<std::size_t>(stray_id - 1000));
  EXPECT_EQ(gone.id[0], 1000);
  b.run(200);
  ASSERT_EQ(a.particles().size(), b.particles().size());
  for (std::size_t i = 0; i < a.particles().size(); ++i) {
    ASSERT_EQ(a.particles().id[i], b.particles().id[i]);
    EXPECT_EQ(a.particles().x[i], b.particles().x[i]) << "id " << a.particles().id[i];
    EXPECT_EQ(a.particles().wz[i], b.particles().wz[i]) << "id " << a.particles().id[i];
  }
  EXPECT_GT(a.contact_count(), 0u);
}

// ---------------------------------------------------------------------------------------------------------
// Solid walls and blocks (issue 16): a centre behind a wall or inside a block is refused at set-up and ends
// a run that takes it there. On the old engine a sphere placed at x = -0.2 behind the floor x = 0 was pulled
// in (x -> -0.49 after 0.1 tau), and a sphere at 350-400 d/tau ended trapped behind the wall.

namespace {
Block base_block() {  // the slit orifice's left half: -5 < x < 0, |y| < 100, z < 27
  Block b;
  b.lo[0] = -5, b.hi[0] = 0, b.lo[1] = -100, b.hi[1] = 100, b.lo[2] = -100, b.hi[2] = 27;
  return b;
}
}  // namespace

TEST(SolidBodies, CentreBehindAWallOrInsideABlockIsRefusedAtSetUp) {
  EngineConfig walls;
  walls.walls = {PlaneWall{0, 0.0, true}, PlaneWall{1, 4.0, false}};
  for (double y : {4.2, 4.0}) {  // behind the upper wall y = 4, and exactly on its plane
    Particles p;
    p.add(1, 2, 2, 0, 1.0);
    p.add(5, 2, y, 0, 1.0);
    test::expect_input_error([&] { Engine e(p, walls); },
                             {"initial particles", "particle id 5 position",
                              "behind the wall y = 4 (particles below)", "y < 4", "solid half-spaces"});
    test::expect_input_error([&] { ReferenceEngine e(p, walls); }, {"particle id 5 position"});
  }
  EngineConfig block;
  block.blocks = {base_block()};
  Particles in;
  in.add(3, -0.2, 0, 10, 1.0);  // inside the base
  test::expect_input_error(
      [&] { Engine e(in, block); },
      {"particle id 3 position", "(-0.2, 0, 10) d is inside block 0", "outside every block"});
  test::expect_input_error([&] { ReferenceEngine e(in, block); }, {"particle id 3 position"});
  // Pouring into the block is refused the same way (add_particles), naming the added particle.
  Particles ok;
  ok.add(1, 2, 0, 10, 1.0);
  Engine e(ok, block);
  test::expect_input_error([&] { e.add_particles(in); },
                           {"added particles", "particle id 3 position", "inside block 0"});
  EXPECT_EQ(e.particles().size(), 1u);
}

TEST(SolidBodies, ACentreDrivenIntoAWallEndsTheRun) {
  // The restriction region imposes v = (-20, 0, 0) on a sphere resting on the floor after every step: an
  // impact too slow for the impact criterion (0.1 r), but it drives the centre through the plane x = 0. The
  // old engine let it through silently.
  EngineConfig cfg;
  cfg.gravity = 0;
  cfg.walls = {PlaneWall{0, 0.0, true}};
  cfg.restriction = std::array<std::array<double, 2>, 3>{{{-1.0, 2.0}, {-1.0, 1.0}, {-1.0, 1.0}}};
  cfg.restriction_velocity = {-20, 0, 0};
  Particles p;
  p.add(4, 0.5, 0, 0, 1.0);
  Engine e(std::move(p), cfg);
  try {
    e.run(2000);
    ADD_FAILURE() << "not detected; x = " << e.particles().x[0];
  } catch (const RuntimeFailure& err) {
    const std::string w = err.what();
    for (const char* part :
         {"step 342: particle id 4 (radius 0.5 d) crossed into the wall x = 0 (particles above)",
          "moving at (-10.43", "contact.kn", "reduce the timestep"})
      EXPECT_NE(w.find(part), std::string::npos) << part << "\n" << w;
    EXPECT_EQ(e.step(), 341);  // the failing step did not complete
  }
  // The reference engine stops at the same step.
  Particles q;
  q.add(4, 0.5, 0, 0, 1.0);
  ReferenceEngine ref(q, cfg);
  try {
    ref.run(2000);
    ADD_FAILURE() << "reference: not detected";
  } catch (const RuntimeFailure& err) {
    EXPECT_NE(std::string(err.what()).find("step 342: particle id 4 crossed"), std::string::npos)
        << err.what();
  }
}

TEST(SolidBodies, BlocksInTheReferenceEngineMatchTheFastEngine) {
  // A block of spheres falling onto the slit orifice (two blocks) through a frozen rough wall, Hooke and
  // Hertz with friction: the fast engine against the all-pairs reference (which had no blocks before).
  for (auto law : {NormalLaw::Hooke, NormalLaw::Hertz}) {
    EngineConfig cfg;
    cfg.law = law;
    cfg.reorder_every = 0;
    cfg.contact.gamma_t = law == NormalLaw::Hertz ? 50 : 0;
    Block left = base_block(), right = base_block();
    left.hi[2] = 2.0, right.lo[2] = 4.0, right.hi[2] = 100;  // a 2 d slit at 2 < z < 4
    cfg.blocks = {left, right};
    auto p = test::lattice_block(4, 4, 5, 1.12, 0.8, 1.2, 0.5, 29);
    for (std::size_t i = 0; i < p.size(); ++i) p.x[i] += 0.3, p.vx[i] -= 3;
    p.frozen[0] = p.frozen[5] = 1;
    Engine fast(p, cfg);
    ReferenceEngine ref(p, cfg);
    fast.run(6000);
    ref.run(6000);
    double worst = 0;
    std::size_t below = 0;
    for (std::size_t i = 0; i < p.size(); ++i) {
      worst = std::max({worst, std::fabs(fast.particles().x[i] - ref.particles().x[i]),
                        std::fabs(fast.particles().z[i] - ref.particles().z[i])});
      below += fast.particles().x[i] < 0;
    }
    EXPECT_LT(worst, 1e-12) << (law == NormalLaw::Hertz ? "Hertz" : "Hooke");
    EXPECT_GT(below, 0u) << "some fell into the slit";
  }
}

// ---------------------------------------------------------------------------------------------------------
// The impact criterion (Stability.hpp): the depth a contact reaches at its closing speed. The old engine let
// two unit spheres at +-500 d/tau pass through each other (x: 1.01, 0 -> -8.26, 9.27 after 200 steps, no
// word) and a sphere at 350-400 d/tau onto a wall end up behind it.

TEST(ImpactCriterion, HeadOnAt500StopsInsteadOfPassingThrough) {
  Particles p;
  p.add(1, 1.01, 0, 0, 1.0);
  p.add(2, 0, 0, 0, 1.0);
  p.vx[0] = -500, p.vx[1] = 500;
  EngineConfig cfg;  // k_n = 2e5, dt = 1e-4
  cfg.gravity = 0;
  Engine e(p, cfg);
  try {
    e.run(200);
    ADD_FAILURE() << "passed through silently: x = " << e.particles().x[0] << ", " << e.particles().x[1];
  } catch (const RuntimeFailure& err) {
    const std::string w = err.what();
    // Undamped from first touch: 1000 sqrt((pi/12) / 2e5) = 1.144 d, plus one step's approach 0.1 d.
    for (const char* part : {"step 1: particle id 1 and particle id 2 close at 1000 d/tau",
                             "would reach an overlap of 1.24 d = 249 % of the smaller radius 0.5 d",
                             "stop above 50 %", "contact.kn >= 2.62e+07 m g/d"})
      EXPECT_NE(w.find(part), std::string::npos) << part << "\n" << w;
  }
  // A scene with these velocities is refused before it starts (exit 3), naming both and what would do.
  const char* scene = R"(scene: head-on
timestep: 1.0e-4
steps: 100
gravity: 0
contact: {law: hooke, kn: 2.0e5, mu: 0}
particles:
  list:
    - {id: 1, position: [1.01, 0, 0], velocity: [-500, 0, 0]}
    - {id: 2, position: [0, 0, 0], velocity: [500, 0, 0]}
output: {every: 100}
)";
  Scene s = parse_scene(scene, "head-on.yaml");
  test::ScratchDir dir;
  test::expect_input_error([&] { run_scene(s, dir.file("out.h5")); },
                           {"head-on.yaml", "particle id 1 moves at 500 d/tau and particle id 2 at 500 d/tau",
                            "meeting head-on (at 1000 d/tau)", "refused above 50 %", "contact.kn >="});
  EXPECT_FALSE(std::filesystem::exists(dir.file("out.h5.partial")));
}

TEST(ImpactCriterion, FastImpactOntoAWallStops) {
  EngineConfig cfg;
  auto e = test::sphere_on_wall(cfg, 400.0);
  try {
    e.run(300);
    ADD_FAILURE() << "not stopped: x = " << e.particles().x[0];
  } catch (const RuntimeFailure& err) {
    const std::string w = err.what();
    // 400 sqrt((pi/6) / 2e5) + 400 * 1e-4 = 0.687 d = 137 % of the radius.
    for (const char* part : {"particle id 1 and the wall x = 0 (particles above) close at 400 d/tau",
                             "overlap of 0.687 d = 137 % of the smaller radius", "m_eff = 0.5236 m"})
      EXPECT_NE(w.find(part), std::string::npos) << part << "\n" << w;
  }
}

TEST(ImpactCriterion, ModerateImpactWarnsOnceOrdinaryOnesNotAtAll) {
  // 100 d/tau onto a wall: 0.162 + 0.01 d = 34 % of the radius: one warning, the sphere bounces.
  {
    auto e = test::sphere_on_wall(EngineConfig{}, 100.0);
    e.run(400);
    const auto w = e.take_warnings();
    ASSERT_EQ(w.size(), 1u);
    EXPECT_NE(w[0].find("close at 100 d/tau"), std::string::npos) << w[0];
    EXPECT_NE(w[0].find("= 34 % of the smaller radius"), std::string::npos) << w[0];
    EXPECT_GT(e.particles().vx[0], 50.0) << "bounced";
    EXPECT_TRUE(e.take_warnings().empty());
  }
  // The paper's pour: ~20 d/tau onto the base after a fall of 200 d (0.07 r). Not warned.
  {
    auto e = test::sphere_on_wall(EngineConfig{}, 20.0);
    e.run(400);
    EXPECT_TRUE(e.take_warnings().empty());
    EXPECT_GT(e.particles().vx[0], 15.0);
  }
  // A polydisperse block collapsing under gravity onto the floor between walls (3 tau): not warned.
  {
    EngineConfig cfg;
    cfg.walls = test::box_walls(100, 7.6, 7.6);
    Engine e(test::lattice_block(6, 6, 6, 1.105, 0.9, 1.1, 0.3, 3), cfg);
    e.run(30000);
    EXPECT_TRUE(e.take_warnings().empty());
    double top = 0;
    for (double x : e.particles().x) top = std::max(top, x);
    EXPECT_LT(top, 5.5) << "the top layer came down from 6.2 d";
  }
}

// ---------------------------------------------------------------------------------------------------------
// Initial overlaps (issue 16): reported, warned above 2 % of the smaller diameter, refused above 10 % unless
// allow_overlap. The old engine started a 50 % overlap without a word.

TEST(InitialOverlap, ReportedWarnedAndRefusedAboveTheLimit) {
  auto pair = [](double overlap) {
    Particles p;
    p.add(1, 0, 0, 0, 1.0);
    p.add(2, 1.0 - overlap, 0, 0, 1.0);
    p.add(3, 5, 5, 5, 1.0);
    return p;
  };
  EngineConfig cfg;
  cfg.gravity = 0;
  test::expect_input_error([&] { Engine e(pair(0.5), cfg); },
                           {"initial particles", "overlap", "0.5 d between particle id 1 and particle id 2",
                            "(50 % of the smaller diameter)", "at most 10 %", "allow_overlap"});
  {
    Engine e(pair(0.005), cfg);  // a settled packing's overlap: reported, not warned
    EXPECT_NEAR(e.initial_overlap().fraction, 0.005, 1e-12);
    EXPECT_NE(
        e.initial_overlap().summary.find("deepest overlap 0.005 d between particle id 1 and particle id 2"),
        std::string::npos)
        << e.initial_overlap().summary;
    EXPECT_TRUE(e.take_warnings().empty());
  }
  {
    Engine e(pair(0.05), cfg);
    const auto w = e.take_warnings();
    ASSERT_EQ(w.size(), 1u);
    EXPECT_NE(
        w[0].find(
            "0.05 d between particle id 1 and particle id 2 (5 % of the smaller diameter) is above 2 %"),
        std::string::npos)
        << w[0];
  }
  {
    EngineConfig allowed = cfg;
    allowed.allow_overlap = true;
    Engine e(pair(0.5), allowed);
    const auto w = e.take_warnings();
    ASSERT_EQ(w.size(), 1u);
    EXPECT_NE(w[0].find("allowed (allow_overlap) but above 10 %"), std::string::npos) << w[0];
  }
  {
    Particles p;
    p.add(1, 0.5, 0, 0, 1.0);
    p.add(7, 0.35, 3, 0, 1.0);  // 15 % of its diameter into the floor
    EngineConfig floor = cfg;
    floor.walls = {PlaneWall{0, 0.0, true}};
    test::expect_input_error([&] { Engine e(p, floor); },
                             {"0.15 d between particle id 7 and the wall x = 0 (particles above)", "15 %"});
    Engine none(Particles{}, floor);
    EXPECT_EQ(none.initial_overlap().summary, "initial particles: no overlaps");
  }
}

TEST(InitialOverlap, SceneKeyAllowOverlapAndTheLogLines) {
  auto scene = [](bool allow) {
    return fmt::format(R"(scene: overlap
timestep: 1.0e-4
steps: 10
gravity: 0
contact: {{law: hooke, kn: 2.0e5, mu: 0.3}}
particles:
  allow_overlap: {}
  list:
    - {{id: 1, position: [0, 0, 0]}}
    - {{id: 2, position: [0.7, 0, 0]}}
output: {{every: 10}}
)",
                       allow ? "true" : "false");
  };
  test::ScratchDir dir;
  test::expect_input_error(
      [&] { run_scene(parse_scene(scene(false), "o.yaml"), dir.file("a.h5")); },
      {"o.yaml: particles: overlap: 0.3 d between particle id 1 and particle id 2", "allow_overlap"});
  const Scene s = parse_scene(scene(true), "o.yaml");
  EXPECT_TRUE(s.engine.allow_overlap);
  std::vector<std::string> info, warn;
  RunOptions opt;
  opt.info = [&](const std::string& m) { info.push_back(m); };
  opt.warn = [&](const std::string& m) { warn.push_back(m); };
  run_scene(s, dir.file("b.h5"), opt);
  ASSERT_EQ(info.size(), 1u);
  EXPECT_EQ(info[0],
            "initial particles: deepest overlap 0.3 d between particle id 1 and particle id 2 (30 % of the "
            "smaller diameter)");
  ASSERT_EQ(warn.size(), 1u);
  EXPECT_NE(warn[0].find("allowed (allow_overlap) but above 10 %"), std::string::npos) << warn[0];
}

// ---------------------------------------------------------------------------------------------------------
// Frozen particles carry no velocity (issue 16): the old engine kept a frozen list particle's velocity,
// wrote it in frame 0 and used it in the first force evaluation (the moving neighbour's vy after one step
// was -1.89818 instead of -1.90565).

// Frozen particles are held by their inverse mass 0 (engine/State.hpp), not by a branch: a velocity given to one
// by hand after set-up (mutable_particles, invalidate) must not move it, and a mass changed by hand must enter
// the next kicks.
TEST(Frozen, HeldAfterChangesByHandAndNewMassesEnterTheKicks) {
  EngineConfig cfg;
  cfg.reorder_every = 0;
  Particles p;
  p.add(1, 3.0, 2.0, 2.0, 1.0);
  p.add(2, 0.5, 2.0, 2.0, 1.0);
  p.frozen[1] = 1;
  Engine e(p, cfg);
  e.run(10);
  e.mutable_particles().vx[1] = 3, e.mutable_particles().wz[1] = 2;
  e.invalidate();
  e.run(10);
  EXPECT_EQ(e.particles().x[1], 0.5) << "the frozen particle moved";
  EXPECT_EQ(e.particles().vx[1], 0.0);
  EXPECT_EQ(e.particles().wz[1], 0.0);
  // A mass changed by hand after set-up enters the next kicks, the first half kick included (it runs
  // before the rebuild the change asks for): the same contact force changes a twice heavier sphere's
  // velocity half as much.
  auto kick = [&](double mass) {
    Particles q;
    q.add(1, 3.0, 2.0, 2.0, 1.0);
    q.add(2, 3.0, 2.95, 2.0, 1.0);  // overlapping by 0.05 d: a repulsive contact along y
    EngineConfig k;
    k.gravity = 0, k.allow_overlap = true;
    Engine f(q, k);
    f.run(1);
    f.mutable_particles().mass[0] = mass;
    f.invalidate();
    const double before = f.particles().vy[0];
    f.run(1);
    return f.particles().vy[0] - before;
  };
  const double light = kick(std::numbers::pi / 6), heavy = kick(2 * std::numbers::pi / 6);
  EXPECT_LT(light, 0.0);
  EXPECT_NEAR(heavy / light, 0.5, 0.02) << "the kick did not use the mass set by hand";
}

TEST(Frozen, VelocityIsZeroedAndDoesNotEnterTheFirstForces) {
  EngineConfig cfg;
  cfg.gravity = 0;
  cfg.reorder_every = 0;
  Particles p;
  p.add(1, 0.5, 0, 0, 1.0);
  p.add(2, 0.5, 0.95, 0, 1.0);
  p.frozen[1] = 1;
  Particles moving = p;
  p.vy[1] = 3, p.wz[1] = 2;
  Engine a(p, cfg), b(moving, cfg);
  EXPECT_EQ(a.particles().vy[1], 0.0);
  EXPECT_EQ(a.particles().wz[1], 0.0);
  a.run(1), b.run(1);
  EXPECT_EQ(a.particles().vy[0], b.particles().vy[0]);
  EXPECT_EQ(a.particles().wz[0], b.particles().wz[0]);
  // Added later (pouring) the same.
  Engine c(Particles{}, cfg);
  c.add_particles(p);
  EXPECT_EQ(c.particles().vy[1], 0.0);
  ReferenceEngine ref(p, cfg);
  EXPECT_EQ(ref.particles().vy[1], 0.0);

  // A scene's frame 0.
  const char* scene = R"(scene: frozen
timestep: 1.0e-4
steps: 10
gravity: 0
contact: {law: hooke, kn: 2.0e5, mu: 0.3}
particles:
  list:
    - {id: 1, position: [0.5, 0, 0]}
    - {id: 2, position: [0.5, 0.95, 0], velocity: [0, 3, 0], angular_velocity: [0, 0, 2], frozen: true}
output: {every: 10, fields: [velocity, angular_velocity, flags]}
)";
  test::ScratchDir dir;
  run_scene(parse_scene(scene, "frozen.yaml"), dir.file("f.h5"));
  schema::TrajectoryReader r(dir.file("f.h5"));
  const schema::Frame f0 = r.read_frame(0);
  for (std::size_t i = 0; i < f0.size(); ++i)
    if (f0.id[i] == 2) {
      EXPECT_EQ(f0.velocity[3 * i + 1], 0.0);
      EXPECT_EQ(f0.angular_velocity[3 * i + 2], 0.0);
    }
}

TEST(NonFinite, RadiusMassOrVelocityRefusedByParticle) {
  Particles p;
  p.add(1, 0, 0, 0, 1.0);
  p.add(3, 2, 0, 0, 1.0);
  Particles r = p, m = p, v = p;
  r.radius[1] = std::nan("");
  m.mass[1] = std::nan("");
  v.vx[1] = std::numeric_limits<double>::infinity();
  test::expect_input_error([&] { Engine e(r, EngineConfig{}); },
                           {"particle id 3 diameter", "nan", "> 0 and finite"});
  test::expect_input_error([&] { Engine e(m, EngineConfig{}); }, {"particle id 3 mass", "nan"});
  test::expect_input_error([&] { Engine e(v, EngineConfig{}); }, {"particle id 3 state (vx)", "inf"});
  // A scene's pour and restriction velocities are checked as the particles' are.
  for (const char* bad :
       {"pour: {region: {x: [5, 8], y: [0, 4], z: [0, 4]}, rate: 10, count: 5, velocity: [.nan, 0, 0]}",
        "restriction: {region: {x: [-1, 1], y: [0, 4], z: [0, 4]}, velocity: [0, .inf, 0]}"}) {
    const std::string scene = std::string(
                                  "scene: nan\ntimestep: 1.0e-4\nsteps: 10\ncontact: {law: hooke, kn: 2.0e5, "
                                  "mu: 0}\nparticles: {list: [{id: 1, position: [1, 1, 1]}]}\n") +
                              bad + "\noutput: {every: 10}\n";
    test::expect_input_error([&] { parse_scene(scene, "nan.yaml"); }, {"nan.yaml", "velocity", "finite"});
  }
  Engine ok(p, EngineConfig{});
  Particles more;
  more.add(9, 5, 0, 0, 1.0);
  more.mass[0] = -1;
  test::expect_input_error([&] { ok.add_particles(more); }, {"added particles", "particle id 9 mass", "-1"});
}

// ---------------------------------------------------------------------------------------------------------
// A run that fails keeps what it has (issue 16: "a clear message and a checkpoint"): the trajectory so far
// as OUT.partial and the last periodic checkpoint, and says so. The old engine never failed here (the
// sphere went through the floor), and a failure deleted OUT.partial.

TEST(FailedRun, KeepsThePartialTrajectoryAndTheLastCheckpoint) {
  const char* scene = R"(scene: through-the-floor
timestep: 1.0e-4
steps: 3000
gravity: 0
contact: {law: hooke, kn: 2.0e5, mu: 0.3}
particles:
  list:
    - {id: 4, position: [0.5, 0, 0]}
    - {id: 5, position: [0.5, 3, 0]}
walls:
  - {axis: x, position: 0, side: above}
restriction: {region: {x: [-1, 2], y: [-1, 1], z: [-1, 1]}, velocity: [-20, 0, 0]}
output: {every: 200, fields: [velocity]}
)";
  test::ScratchDir dir;
  RunOptions opt;
  opt.checkpoint_path = dir.file("out.h5.checkpoint");
  opt.checkpoint_every = 300;
  try {
    run_scene(parse_scene(scene, "floor.yaml"), dir.file("out.h5"), opt);
    ADD_FAILURE() << "not detected";
  } catch (const RuntimeFailure& err) {
    const std::string w = err.what();
    for (const std::string& part :
         {std::string("step 342: particle id 4 (radius 0.5 d) crossed into the wall x = 0"),
          "Kept " + dir.file("out.h5") + ".partial (2 frames, readable with granflow info --partial)",
          "and the checkpoint " + dir.file("out.h5.checkpoint") + " of step 300",
          std::string("resuming it with the same scene repeats this failure")})
      EXPECT_NE(w.find(part), std::string::npos) << part << "\n" << w;
  }
  EXPECT_TRUE(std::filesystem::exists(dir.file("out.h5.partial")));
  EXPECT_TRUE(std::filesystem::exists(dir.file("out.h5.checkpoint")));
  EXPECT_FALSE(std::filesystem::exists(dir.file("out.h5")));
  schema::ReaderOptions ro;
  ro.allow_partial = true;
  schema::TrajectoryReader r(dir.file("out.h5.partial"), ro);
  EXPECT_EQ(r.frame_count(), 2u);  // steps 0 and 200
  // Without a checkpoint nothing is left behind (as for any failed run), and the message says so.
  try {
    run_scene(parse_scene(scene, "floor.yaml"), dir.file("bare.h5"));
    ADD_FAILURE() << "not detected";
  } catch (const RuntimeFailure& err) {
    EXPECT_NE(std::string(err.what()).find("Nothing was kept (no checkpoint was due yet"), std::string::npos)
        << err.what();
  }
  EXPECT_FALSE(std::filesystem::exists(dir.file("bare.h5.partial")));
  EXPECT_FALSE(std::filesystem::exists(dir.file("bare.h5")));
}
