// Scene loading: a complete scene parses to the engine configuration it states; every kind of bad input is
// refused naming the file, the line, the key, the value and what is allowed.
#include <gtest/gtest.h>

#include "TestSupport.hpp"
#include "granflow/schema/TrajectoryReader.hpp"
#include "granflow/simulation/Scene.hpp"
#include "granflow/simulation/SceneRun.hpp"

using namespace granflow;
using namespace granflow::simulation;
using granflow::test::expect_input_error;

namespace {
const char* kScene = R"(scene: t
seed: 3
timestep: 1.0e-4
steps: 200
contact: {law: hertz, kn: 2.0e5, mu: 0.3}
particles:
  list:
    - {id: 5, position: [0.6, 1, 1], velocity: [-1, 0, 0]}
    - {id: 9, position: [2.0, 1, 1], diameter: 0.9, frozen: true}
walls:
  - {axis: x, position: 0, side: above}
output: {every: 50, fields: [velocity, flags]}
)";

std::string with(const std::string& from, const std::string& to) {
  std::string s = kScene;
  auto k = s.find(from);
  EXPECT_NE(k, std::string::npos) << from;
  return s.replace(k, from.size(), to);
}
}  // namespace

TEST(Scene, ParsesEverythingItStates) {
  Scene s = parse_scene(kScene, "t.yaml");
  EXPECT_EQ(s.name, "t");
  EXPECT_EQ(s.steps, 200);
  EXPECT_EQ(s.engine.law, NormalLaw::Hertz);
  EXPECT_DOUBLE_EQ(s.engine.contact.kt, 2.0 / 7.0 * 2e5);  // default 2/7 kn
  EXPECT_DOUBLE_EQ(s.engine.contact.gamma_n, 50);
  EXPECT_DOUBLE_EQ(s.engine.contact.gamma_t, 50);  // Hertz default: gamma_t = gamma_n
  ASSERT_EQ(s.particles.size(), 2u);
  EXPECT_EQ(s.particles.id[1], 9);
  EXPECT_EQ(s.particles.frozen[1], 1);
  EXPECT_DOUBLE_EQ(s.particles.radius[1], 0.45);
  EXPECT_DOUBLE_EQ(s.particles.vx[0], -1);
  ASSERT_EQ(s.engine.walls.size(), 1u);
  EXPECT_TRUE(s.output.fields.velocity && s.output.fields.flags && !s.output.fields.diameter);
  Scene h = parse_scene(with("law: hertz", "law: hooke"), "t.yaml");
  EXPECT_DOUBLE_EQ(h.engine.contact.gamma_t, 0);  // Hooke default
}

TEST(Scene, LatticeFillIsDeterministicBySeed) {
  const char* lat = R"(scene: l
timestep: 1.0e-4
duration: 0.01
contact: {law: hooke, kn: 2.0e5, mu: 0.0}
particles:
  lattice: {region: {x: [0, 5], y: [0, 4], z: [0, 3]}, spacing: 1.0, diameter: {uniform: [0.9, 1.0]}, velocity_rms: 0.1}
output: {every: 10}
)";
  Scene a = parse_scene(lat, "l.yaml"), b = parse_scene(lat, "l.yaml");
  EXPECT_EQ(a.particles.size(), 5u * 4u * 3u);
  EXPECT_EQ(a.steps, 100);
  EXPECT_EQ(a.particles.x, b.particles.x);
  EXPECT_EQ(a.particles.radius, b.particles.radius);
  for (double r : a.particles.radius) EXPECT_TRUE(r >= 0.45 && r <= 0.5);
}

TEST(Scene, RefusesBadInputWithKeyAndLine) {
  expect_input_error([] { parse_scene(with("seed: 3", "seed: 3\ncolour: blue"), "s.yaml"); },
                     {"s.yaml", "line 3, colour", "not a known key", "allowed"});
  expect_input_error([] { parse_scene(with("kn: 2.0e5", "kn: -5"), "s.yaml"); },
                     {"line 5, contact.kn", "-5", "> 0"});
  expect_input_error([] { parse_scene(with("mu: 0.3", "mu: -0.1"), "s.yaml"); },
                     {"contact.mu", "-0.1", ">= 0"});
  expect_input_error([] { parse_scene(with("mu: 0.3", "mu: lots"), "s.yaml"); },
                     {"line 5, contact.mu", "'lots' is not a number (wrong type)"});
  expect_input_error([] { parse_scene(with("contact: {law: hertz, kn: 2.0e5, mu: 0.3}\n", ""), "s.yaml"); },
                     {"s.yaml: contact: the key is missing"});
  expect_input_error([] { parse_scene(with("law: hertz", "law: springy"), "s.yaml"); },
                     {"contact.law", "springy", "hooke or hertz"});
  expect_input_error([] { parse_scene(with("timestep: 1.0e-4", "timestep: 0"), "s.yaml"); },
                     {"timestep", "> 0"});
  expect_input_error([] { parse_scene(with("steps: 200", "steps: 200\nduration: 1"), "s.yaml"); },
                     {"both given"});
  expect_input_error([] { parse_scene(with("axis: x", "axis: w"), "s.yaml"); },
                     {"line 11, walls[0].axis", "'w'", "x, y or z"});
  expect_input_error(
      [] {
        parse_scene(with("  - {axis: x, position: 0, side: above}",
                         "  - {axis: x, position: 0, side: above}\n  - {axis: x, position: -1, side: below}"),
                    "s.yaml");
      },
      {"walls[1].position", "overlaps the opposite wall"});
  expect_input_error([] { parse_scene(with("id: 9", "id: 5"), "s.yaml"); },
                     {"particles.list[1].id", "5", "unique"});
  expect_input_error([] { parse_scene(with("position: [2.0, 1, 1]", "position: [2.0, 1]"), "s.yaml"); },
                     {"particles.list[1].position", "2 values", "[x, y, z]"});
  expect_input_error(
      [] { parse_scene(with("fields: [velocity, flags]", "fields: [temperature]"), "s.yaml"); },
      {"output.fields", "temperature"});
  expect_input_error([] { parse_scene("scene: [unclosed", "y.yaml"); }, {"y.yaml", "not valid YAML"});
  expect_input_error([] { parse_scene("", "e.yaml"); }, {"e.yaml", "is empty"});
  expect_input_error([] { load_scene("/no/such/scene.yaml"); }, {"/no/such/scene.yaml", "cannot be opened"});
}

TEST(Scene, UnstableTimestepRefusedWithRecommendation) {
  Scene s = parse_scene(with("timestep: 1.0e-4", "timestep: 5.0e-3"), "u.yaml");
  test::ScratchDir dir;
  expect_input_error([&] { run_scene(s, dir.file("u.h5")); },
                     {"u.yaml", "timestep", "unstable", "recommended"});
  EXPECT_FALSE(std::filesystem::exists(dir.file("u.h5")));
  std::string warned;
  RunOptions o;
  o.warn = [&](const std::string& w) { warned = w; };
  Scene inaccurate = parse_scene(with("timestep: 1.0e-4", "timestep: 3.0e-4"), "i.yaml");
  auto sum = run_scene(inaccurate, dir.file("i.h5"), o);
  EXPECT_NE(warned.find("t_c/30"), std::string::npos) << warned;
  EXPECT_EQ(sum.frames, 5u);  // steps 0, 50, 100, 150, 200
}

TEST(Scene, RemovalFreezeAndRestartFromAnotherRun) {
  test::ScratchDir dir;
  const std::string first = R"(scene: fall
timestep: 1.0e-4
duration: 2.0
contact: {law: hooke, kn: 2.0e5, mu: 0.3}
particles:
  list:
    - {id: 1, position: [0, 0, 0]}
    - {id: 2, position: [5, 0, 0]}
    - {id: 3, position: [10, 0.2, 0]}
freeze: {region: {x: [9, 11], y: [0, 1], z: [-1, 1]}}
removal: {below_x: -1}
output: {every: 5000, fields: [velocity, angular_velocity, diameter]}
)";
  Scene s = parse_scene(first, "fall.yaml");
  EXPECT_EQ(s.particles.frozen, (std::vector<std::uint8_t>{0, 0, 1}));
  EXPECT_TRUE(s.output.fields.flags);  // switched on by removal
  auto sum = run_scene(s, dir.file("fall.h5"));
  EXPECT_EQ(sum.removed, 1u);  // particle 1 falls 1 d in sqrt(2) tau; particle 2 needs sqrt(12) tau
  schema::validate_trajectories(dir.file("fall.h5"));
  schema::TrajectoryReader r(dir.file("fall.h5"));
  schema::Track t1 = r.read_particle(1);
  ASSERT_EQ(t1.frame.size(), 4u);  // t = 0, 0.5, 1.0; crosses x = -1 at 1.41 tau: recorded removed at 1.5
  EXPECT_EQ(t1.rows.flags.back(), schema::kRemoved);
  EXPECT_EQ(t1.time.back(), 1.5);
  EXPECT_LT(t1.rows.position[3 * 3], -1.0);
  EXPECT_GT(t1.rows.position[3 * 3], -1.2);  // removed within 0.1 tau of crossing (checked every 1000 steps)
  schema::Track t3 = r.read_particle(3);
  EXPECT_EQ(t3.rows.flags.back(), schema::kFrozen);
  EXPECT_EQ(t3.rows.position[3 * (t3.frame.size() - 1)], 10.0);  // frozen: never moved
  EXPECT_EQ(r.read_particle(2).frame.size(), 5u);

  // A second scene starts from the first one's last frame.
  const std::string second =
      "scene: more\ntimestep: 1.0e-4\nsteps: 10\ncontact: {law: hooke, kn: 2.0e5, mu: 0.3}\n"
      "particles: {from: " +
      dir.file("fall.h5") + "}\noutput: {every: 10}\n";
  Scene s2 = parse_scene(second, "more.yaml");
  ASSERT_EQ(s2.particles.size(), 2u);  // the removed particle is not carried over
  EXPECT_EQ(s2.particles.id[0], 2);
  EXPECT_NEAR(s2.particles.vx[0], -2.0, 1e-9);  // v = -g t after 2 tau of free fall
  EXPECT_EQ(s2.particles.frozen[1], 1);

  // The same start turned by 180 degrees about the line y = 3, z = 4 along x (the paper's second packing).
  const std::string turned =
      "scene: turned\ntimestep: 1.0e-4\nsteps: 10\ncontact: {law: hooke, kn: 2.0e5, mu: 0.3}\n"
      "particles: {from: " +
      dir.file("fall.h5") + ", rotate_about_x: {y: 3, z: 4}}\noutput: {every: 10}\n";
  Scene s3 = parse_scene(turned, "turned.yaml");
  ASSERT_EQ(s3.particles.size(), 2u);
  for (std::size_t i = 0; i < 2; ++i) {
    EXPECT_EQ(s3.particles.id[i], s2.particles.id[i]);
    EXPECT_EQ(s3.particles.x[i], s2.particles.x[i]);
    EXPECT_DOUBLE_EQ(s3.particles.y[i], 6.0 - s2.particles.y[i]);
    EXPECT_DOUBLE_EQ(s3.particles.z[i], 8.0 - s2.particles.z[i]);
    EXPECT_EQ(s3.particles.vx[i], s2.particles.vx[i]);
    EXPECT_EQ(s3.particles.vy[i], -s2.particles.vy[i]);
    EXPECT_EQ(s3.particles.vz[i], -s2.particles.vz[i]);
    EXPECT_EQ(s3.particles.wx[i], s2.particles.wx[i]);
    EXPECT_EQ(s3.particles.wy[i], -s2.particles.wy[i]);
    EXPECT_EQ(s3.particles.frozen[i], s2.particles.frozen[i]);
  }
  try {  // only with from
    parse_scene(
        "scene: bad\ntimestep: 1.0e-4\nsteps: 10\ncontact: {law: hooke, kn: 2.0e5, mu: 0.3}\n"
        "particles: {lattice: {region: {x: [0, 2], y: [0, 2], z: [0, 2]}, spacing: 1.1}, "
        "rotate_about_x: {y: 1, z: 1}}\noutput: {every: 10}\n",
        "bad.yaml");
    FAIL() << "rotate_about_x without from was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("particles.rotate_about_x"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("only with from"), std::string::npos) << e.what();
  }
}

TEST(Scene, PouringInsertsAtTheRateWithoutOverlaps) {
  test::ScratchDir dir;
  const char* text = R"(scene: pour
timestep: 1.0e-4
duration: 2.5
contact: {law: hooke, kn: 2.0e5, mu: 0.3}
pour:
  region: {x: [6, 20], y: [0, 6], z: [0, 6]}
  rate: 200
  count: 300
  diameter: {uniform: [0.9, 1.1]}
  velocity: [-2, 0, 0]
walls:
  - {axis: x, position: 0, side: above}
  - {axis: y, position: 0, side: above}
  - {axis: y, position: 6, side: below}
  - {axis: z, position: 0, side: above}
  - {axis: z, position: 6, side: below}
output: {every: 2500, fields: [velocity, diameter]}
)";
  Scene s = parse_scene(text, "pour.yaml");
  EXPECT_EQ(s.particles.size(), 0u);
  auto sum = run_scene(s, dir.file("pour.h5"));
  EXPECT_EQ(sum.poured, 300u);
  schema::validate_trajectories(dir.file("pour.h5"));
  schema::TrajectoryReader r(dir.file("pour.h5"));
  // 200 per tau in batches every 0.1 tau: 50 by t = 0.25, 100 by t = 0.5, ... all 300 by 1.5 tau.
  const auto& off = r.row_offsets();
  EXPECT_EQ(off[1] - off[0], 0u);
  EXPECT_EQ(off[2] - off[1], 40u);   // t = 0.25: batches at 0.1 and 0.2
  EXPECT_EQ(off[3] - off[2], 100u);  // t = 0.5
  EXPECT_EQ(r.read_frame(r.frame_count() - 1).size(), 300u);
  // No insertion overlapped: overlaps stay those of resting contacts.
  for (std::size_t f = 0; f < r.frame_count(); ++f) {
    schema::Frame fr = r.read_frame(f);
    double worst = 0;
    for (std::size_t i = 0; i < fr.size(); ++i)
      for (std::size_t j = i + 1; j < fr.size(); ++j) {
        const double dx = fr.position[3 * i] - fr.position[3 * j],
                     dy = fr.position[3 * i + 1] - fr.position[3 * j + 1],
                     dz = fr.position[3 * i + 2] - fr.position[3 * j + 2];
        worst =
            std::max(worst, 0.5 * (fr.diameter[i] + fr.diameter[j]) - std::sqrt(dx * dx + dy * dy + dz * dz));
      }
    EXPECT_LT(worst, 0.02) << "frame " << f;
  }
}

TEST(Scene, StopsWhenAtRest) {
  test::ScratchDir dir;
  const char* text = R"(scene: rest
timestep: 1.0e-4
duration: 50
contact: {law: hooke, kn: 2.0e5, mu: 0.3}
particles:
  list:
    - {id: 1, position: [0.6, 1, 1], velocity: [-0.5, 0, 0]}
walls:
  - {axis: x, position: 0, side: above}
stop_when: {kinetic_energy_per_particle: 1.0e-8}
output: {every: 100000}
)";
  auto sum = run_scene(parse_scene(text, "rest.yaml"), dir.file("rest.h5"));
  EXPECT_TRUE(sum.stopped_at_rest);
  // Bounces with e = 0.88 last sum 2 v_n / g = 2 v0 / (g (1 - e)) ~ 8 tau: at rest after ~10 tau, not 50.
  EXPECT_GT(sum.last.time, 7.0);
  EXPECT_LT(sum.last.time, 15.0);
  schema::TrajectoryReader r(dir.file("rest.h5"));
  EXPECT_DOUBLE_EQ(r.times().back(), sum.last.time);  // the state at rest is the last frame
  EXPECT_NEAR(r.read_frame(r.frame_count() - 1).position[0], 0.5, 1e-4);
}
