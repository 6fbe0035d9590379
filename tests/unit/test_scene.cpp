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

// kScene with the contact line `contact`, in which `from` is replaced by `to`.
std::string with_contact(std::string contact, const std::string& from, const std::string& to) {
  contact.replace(contact.find(from), from.size(), to);
  return with("contact: {law: hertz, kn: 2.0e5, mu: 0.3}", contact);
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

// Hertz-Mindlin from material constants (contact/HertzMindlinMaterial.hpp): its keys, their ranges and the
// other law's keys refused by name.
TEST(Scene, ParsesTheHertzMaterialLawAndRefusesWhatItDoesNotTake) {
  const std::string hm =
      "contact: {law: hertz_material, youngs_modulus: 9.5e8, poisson_ratio: 0.22, "
      "restitution: 0.9, mu: 0.3}";
  Scene s = parse_scene(with("contact: {law: hertz, kn: 2.0e5, mu: 0.3}", hm), "t.yaml");
  EXPECT_EQ(s.engine.law, NormalLaw::HertzMaterial);
  EXPECT_DOUBLE_EQ(s.engine.material.youngs_modulus, 9.5e8);
  EXPECT_DOUBLE_EQ(s.engine.material.poisson_ratio, 0.22);
  EXPECT_DOUBLE_EQ(s.engine.material.restitution, 0.9);
  EXPECT_DOUBLE_EQ(s.engine.material.mu, 0.3);
  EXPECT_DOUBLE_EQ(s.engine.material.tangential_damping, 1.0);  // default: LAMMPS's x_gamma,t = 1
  auto bad = [&](const std::string& from, const std::string& to) { return with_contact(hm, from, to); };
  expect_input_error([&] { parse_scene(bad("youngs_modulus: 9.5e8", "youngs_modulus: -1"), "s.yaml"); },
                     {"s.yaml: line 5, contact.youngs_modulus: -1 (allowed: > 0 (m g / d^2))"});
  expect_input_error([&] { parse_scene(bad("poisson_ratio: 0.22", "poisson_ratio: 0.7"), "s.yaml"); },
                     {"s.yaml: line 5, contact.poisson_ratio: 0.7 (allowed: -1 < nu <= 0.5)"});
  expect_input_error([&] { parse_scene(bad("restitution: 0.9", "restitution: 1.2"), "s.yaml"); },
                     {"s.yaml: line 5, contact.restitution: 1.2 (allowed: 0 < e <= 1)"});
  expect_input_error([&] { parse_scene(bad("restitution: 0.9, ", ""), "s.yaml"); },
                     {"s.yaml: line 5, contact.restitution: the key is missing from contact"});
  expect_input_error(
      [&] { parse_scene(bad("mu: 0.3", "mu: 0.3, kn: 2e5"), "s.yaml"); },
      {"s.yaml: line 5, contact.kn: is a key of law hooke and hertz (allowed: with law "
       "hertz_material: youngs_modulus, poisson_ratio, restitution, mu, tangential_damping, rolling)"});
  expect_input_error(
      [] { parse_scene(with("mu: 0.3", "mu: 0.3, restitution: 0.5"), "s.yaml"); },
      {"s.yaml: line 5, contact.restitution: is a key of law hertz_material (allowed: with law "
       "hertz: kn, mu, kt, gamma_n, gamma_t)"});
  expect_input_error([&] { parse_scene(bad("mu: 0.3", "mu: 0.3, tangential_damping: -2"), "s.yaml"); },
                     {"contact.tangential_damping: -2 (allowed: >= 0)"});
}

// Rolling resistance (contact/RollingSds.hpp): contact.rolling {model: sds, k_roll, gamma_roll, mu_roll} with
// law hertz_material, or {model: none}; refused with the paper's laws, and every value checked by key.
TEST(Scene, ParsesRollingResistanceAndRefusesWhatItDoesNotTake) {
  const std::string hm =
      "contact: {law: hertz_material, youngs_modulus: 9.5e8, poisson_ratio: 0.22, restitution: 0.9, mu: 0.3, "
      "rolling: {model: sds, k_roll: 1000, gamma_roll: 0.2, mu_roll: 0.1}}";
  const std::string paper = "contact: {law: hertz, kn: 2.0e5, mu: 0.3}";
  Scene s = parse_scene(with(paper, hm), "t.yaml");
  EXPECT_TRUE(s.engine.rolling.on);
  EXPECT_DOUBLE_EQ(s.engine.rolling.k_roll, 1000);
  EXPECT_DOUBLE_EQ(s.engine.rolling.gamma_roll, 0.2);
  EXPECT_DOUBLE_EQ(s.engine.rolling.mu_roll, 0.1);
  auto bad = [&](const std::string& from, const std::string& to) { return with_contact(hm, from, to); };
  EXPECT_FALSE(
      parse_scene(bad("model: sds, k_roll: 1000, gamma_roll: 0.2, mu_roll: 0.1", "model: none"), "t.yaml")
          .engine.rolling.on);
  EXPECT_FALSE(parse_scene(with(paper,
                                "contact: {law: hertz_material, youngs_modulus: 9.5e8, poisson_ratio: "
                                "0.22, restitution: 0.9, mu: 0.3}"),
                           "t.yaml")
                   .engine.rolling.on);  // the default: none
  expect_input_error([&] { parse_scene(bad("k_roll: 1000", "k_roll: 0"), "s.yaml"); },
                     {"s.yaml: line 5, contact.rolling.k_roll: 0 (allowed: > 0 (m g / d))"});
  expect_input_error([&] { parse_scene(bad("gamma_roll: 0.2", "gamma_roll: -1"), "s.yaml"); },
                     {"s.yaml: line 5, contact.rolling.gamma_roll: -1 (allowed: >= 0 (m / tau))"});
  expect_input_error([&] { parse_scene(bad("mu_roll: 0.1", "mu_roll: .nan"), "s.yaml"); },
                     {"s.yaml: line 5, contact.rolling.mu_roll"});
  expect_input_error([&] { parse_scene(bad(", mu_roll: 0.1", ""), "s.yaml"); },
                     {"s.yaml: line 5, contact.rolling.mu_roll: the key is missing from contact.rolling"});
  expect_input_error([&] { parse_scene(bad("model: sds", "model: sdss"), "s.yaml"); },
                     {"s.yaml: line 5, contact.rolling.model: 'sdss' (allowed: none or sds)"});
  expect_input_error([&] { parse_scene(bad("mu_roll: 0.1", "mu_roll: 0.1, k_twist: 3"), "s.yaml"); },
                     {"s.yaml: line 5, contact.rolling.k_twist: is not a known key"});
  expect_input_error(
      [] {
        parse_scene(with("mu: 0.3}", "mu: 0.3, rolling: {model: sds, k_roll: 1, gamma_roll: 0, mu_roll: 0}}"),
                    "s.yaml");
      },
      {"s.yaml: line 5, contact.rolling: is a key of law hertz_material (allowed: no rolling with law hertz "
       "(rolling resistance needs law hertz_material))"});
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
                     {"contact.law", "springy", "hooke, hertz or hertz_material"});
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

// Issue 16 (hardening): hostile scenes. Every refusal names the file, the line (where the key is present),
// the key, the value found and what is allowed.
namespace {
// kScene's lines: 1 scene, 2 seed, 3 timestep, 4 steps, 5 contact, 6 particles, 7 list, 8-9 items,
// 10 walls, 11 the wall, 12 output.
const char* kPour = R"(scene: p
timestep: 1.0e-4
duration: 0.2
contact: {law: hooke, kn: 2.0e5, mu: 0.3}
pour:
  region: {x: [0, 10], y: [0, 10], z: [0, 10]}
  rate: 100
  count: 50
output: {every: 500}
)";
std::string pour_with(const std::string& from, const std::string& to) {
  std::string s = kPour;
  auto k = s.find(from);
  EXPECT_NE(k, std::string::npos) << from;
  return s.replace(k, from.size(), to);
}
}  // namespace

TEST(SceneHostile, NoParticleEverIsRefused) {
  // An empty list and no pour: before, a valid file of 0 particles.
  expect_input_error(
      [] {
        parse_scene(with("  list:\n    - {id: 5, position: [0.6, 1, 1], velocity: [-1, 0, 0]}\n"
                         "    - {id: 9, position: [2.0, 1, 1], diameter: 0.9, frozen: true}\n",
                         "  list: []\n"),
                    "s.yaml");
      },
      {"s.yaml: particles.list: holds no particle, and there is no pour", "at least one particle"});
  // A start from a run whose every particle was removed (its last frame: one row, flagged removed).
  test::ScratchDir dir;
  const std::string gone = R"(scene: gone
timestep: 1.0e-4
duration: 1.2
contact: {law: hooke, kn: 2.0e5, mu: 0.3}
particles:
  list:
    - {id: 1, position: [0, 0, 0]}
removal: {below_x: -0.5}
output: {every: 12000, fields: [velocity, angular_velocity, diameter]}
)";
  EXPECT_EQ(run_scene(parse_scene(gone, "gone.yaml"), dir.file("gone.h5")).removed, 1u);
  expect_input_error(
      [&] {
        parse_scene(
            "scene: more\ntimestep: 1.0e-4\nsteps: 10\ncontact: {law: hooke, kn: 2.0e5, mu: 0.3}\n"
            "particles: {from: " +
                dir.file("gone.h5") + "}\noutput: {every: 10}\n",
            "more.yaml");
      },
      {"more.yaml: particles.from: the file's last frame holds no particle, and there is no pour"});
  // A pour that cannot insert one before the end: 0.001 per tau for 0.2 tau (the first at 1000 tau).
  expect_input_error([] { parse_scene(pour_with("rate: 100", "rate: 0.001"), "p.yaml"); },
                     {"p.yaml: line 7, pour.rate", "inserts no particle in the run's 0.2 tau",
                      "first would be inserted at 1000 tau"});
  // A pour region thinner than a particle.
  expect_input_error(
      [] { parse_scene(pour_with("y: [0, 10]", "y: [0, 0.5]"), "p.yaml"); },
      {"p.yaml: line 6, pour.region", "y range [0, 0.5] is not wider than the largest diameter, 1 d"});
  // The scene's own length pours; an override of 0 steps would leave the run without a particle.
  Scene s = parse_scene(kPour, "p.yaml");
  RunOptions o;
  o.steps = 0;
  expect_input_error([&] { run_scene(s, dir.file("p.h5"), o); },
                     {"p.yaml: pour.rate", "inserts no particle in the 0 steps"});
  EXPECT_FALSE(std::filesystem::exists(dir.file("p.h5")));
}

TEST(SceneHostile, StepCountsAreFiniteAndBounded) {
  // duration / timestep beyond int64 (before: a negative or zero step count, exit 0).
  expect_input_error([] { parse_scene(with("steps: 200", "duration: 1e300"), "s.yaml"); },
                     {"s.yaml: line 4, duration", "1e+300 tau at timestep 0.0001 tau is 1e+304 steps",
                      "at most 1e+12 timesteps"});
  expect_input_error(
      [] { parse_scene(with("timestep: 1.0e-4\nsteps: 200", "timestep: 1e-300\nduration: 1"), "s.yaml"); },
      {"line 4, duration", "timestep 1e-300 tau is 1e+300 steps"});
  // A positive duration that rounds to no step at all.
  expect_input_error([] { parse_scene(with("steps: 200", "duration: 1e-9"), "s.yaml"); },
                     {"line 4, duration", "is 1e-05 steps", "at least half a timestep"});
  expect_input_error([] { parse_scene(with("steps: 200", "steps: 2000000000000"), "s.yaml"); },
                     {"line 4, steps", "2000000000000", "0 to 1e+12"});
  expect_input_error([] { parse_scene(with("steps: 200", "steps: 1.5"), "s.yaml"); },
                     {"line 4, steps", "'1.5' is not a whole number"});
}

TEST(SceneHostile, CountsAreCheckedBeforeAllocating) {
  // A lattice of 1e6^3 d: before, it allocated until bad_alloc.
  const char* lat = R"(scene: l
timestep: 1.0e-4
steps: 10
contact: {law: hooke, kn: 2.0e5, mu: 0.0}
particles:
  lattice: {region: {x: [0, 1e6], y: [0, 1e6], z: [0, 1e6]}, spacing: 1.0}
output: {every: 10}
)";
  expect_input_error([&] { parse_scene(lat, "l.yaml"); },
                     {"l.yaml: line 6, particles.lattice.region", "fills the lattice with 1e+18 particles",
                      "would need 5.35e+11 GB (535 bytes each)", "at most", "Engine::memory_bytes"});
  EXPECT_LE(particle_limit(), kMaxParticles);
  // Random insertion of 1e9 spheres into a region that would take them (before: a grid of 1e12 cells).
  const std::string big = R"(scene: r
timestep: 1.0e-4
steps: 10
contact: {law: hooke, kn: 2.0e5, mu: 0.0}
particles:
  random: {region: {x: [0, 1e4], y: [0, 1e4], z: [0, 1e4]}, count: 1000000000}
output: {every: 10}
)";
  expect_input_error([&] { parse_scene(big, "r.yaml"); },
                     {"r.yaml: line 6, particles.random.count", "asks for 1e+09 particles", "535 bytes"});
  // A few spheres in a huge region: the insertion grid is bounded (before: 1e18 cells, bad_alloc).
  std::string few = big;
  few.replace(few.find("1000000000"), 10, "10");
  few.replace(few.find("1e4], y: [0, 1e4], z: [0, 1e4]"), 30, "1e6], y: [0, 1e6], z: [0, 1e6]");
  Scene s = parse_scene(few, "r.yaml");
  ASSERT_EQ(s.particles.size(), 10u);
  for (std::size_t i = 0; i < 10; ++i) EXPECT_TRUE(s.particles.x[i] >= 0.5 && s.particles.x[i] <= 1e6 - 0.5);
  // Two sides thinner than a sphere (before: their negative widths multiplied into a positive volume).
  std::string thin = big;
  thin.replace(thin.find("{x: [0, 1e4], y: [0, 1e4]"), 25, "{x: [0, 0.5], y: [0, 0.5]");
  thin.replace(thin.find("1000000000"), 10, "1");
  expect_input_error([&] { parse_scene(thin, "r.yaml"); },
                     {"line 6, particles.random.count", "1 spheres of up to 1 d do not fit", "at most 0"});
  // A pour whose batches overflow the region (before: rate 1e300 overflowed the cast and poured nothing).
  expect_input_error([] { parse_scene(pour_with("rate: 100", "rate: 1e300"), "p.yaml"); },
                     {"p.yaml: line 7, pour.rate", "asks for 1e+299 particles in each batch",
                      "at most 487, what the pour region holds"});
  expect_input_error([] { parse_scene(pour_with("count: 50", "count: 1000000000000"), "p.yaml"); },
                     {"line 8, pour.count", "pours 1e+12 particles", "at most"});
}

// neighbor.list selects the full neighbour list (engine/FullListKernels.hpp); the half list is the default;
// anything else is refused, naming the key and what is allowed.
TEST(Scene, NeighborListKind) {
  EXPECT_EQ(parse_scene(with("walls:", "walls:"), "s.yaml").engine.neighbor_list,
            EngineConfig::NeighborListKind::Half);
  EXPECT_EQ(parse_scene(with("walls:", "neighbor: {skin: 0.3, list: full}\nwalls:"), "s.yaml").engine.neighbor_list,
            EngineConfig::NeighborListKind::Full);
  EXPECT_EQ(parse_scene(with("walls:", "neighbor: {list: half}\nwalls:"), "s.yaml").engine.neighbor_list,
            EngineConfig::NeighborListKind::Half);
  expect_input_error([] { parse_scene(with("walls:", "neighbor: {list: fulll}\nwalls:"), "s.yaml"); },
                     {"s.yaml: line 10, neighbor.list", "'fulll'", "half (the default) or full"});
}

// neighbor.newton: off (the default) or on (DomainConfig::newton); anything else is refused, naming the key.
TEST(Scene, NeighborNewton) {
  EXPECT_FALSE(parse_scene(with("walls:", "walls:"), "s.yaml").engine.domain.newton);
  EXPECT_TRUE(parse_scene(with("walls:", "neighbor: {newton: on}\nwalls:"), "s.yaml").engine.domain.newton);
  EXPECT_FALSE(parse_scene(with("walls:", "neighbor: {newton: off}\nwalls:"), "s.yaml").engine.domain.newton);
  expect_input_error([] { parse_scene(with("walls:", "neighbor: {newton: yes}\nwalls:"), "s.yaml"); },
                     {"s.yaml: line 10, neighbor.newton", "'yes'", "on or off"});
}

TEST(SceneHostile, EveryNumberIsFiniteAndInRange) {
  // A NaN position: before, "position: 3 values".
  expect_input_error([] { parse_scene(with("position: [2.0, 1, 1]", "position: [.nan, 1, 1]"), "s.yaml"); },
                     {"s.yaml: line 9, particles.list[1].position",
                      "'[.nan, 1, 1]' is not finite (value 1 is nan)", "3 finite numbers"});
  expect_input_error([] { parse_scene(with("velocity: [-1, 0, 0]", "velocity: [-1, .inf, 0]"), "s.yaml"); },
                     {"line 8, particles.list[0].velocity", "value 2 is inf"});
  expect_input_error([] { parse_scene(with("diameter: 0.9", "diameter: 1e300"), "s.yaml"); },
                     {"line 9, particles.list[1].diameter", "1e+300", "0.001 to 1000 d"});
  expect_input_error([] { parse_scene(with("position: 0, side", "position: 1e300, side"), "s.yaml"); },
                     {"line 11, walls[0].position", "1e+300", "within +-1e+09 d"});
  expect_input_error([] { parse_scene(with("walls:", "neighbor: {skin: 1e300}\nwalls:"), "s.yaml"); },
                     {"line 10, neighbor.skin", "1e+300", "at most 10"});
  expect_input_error([] { parse_scene(pour_with("x: [0, 10]", "x: [10, 0]"), "p.yaml"); },
                     {"line 6, pour.region.x", "[10, 0] is inverted or empty"});
  expect_input_error(
      [] { parse_scene(pour_with("rate: 100", "rate: 100\n  velocity: [.nan, 0, 0]"), "p.yaml"); },
      {"line 8, pour.velocity", "is not finite"});
  expect_input_error(
      [] {
        parse_scene(with("walls:",
                         "orifice: {x: [-.inf, 0], y: [0, 2], z: [0, 10], slit_center: 5, "
                         "slit_width: 2}\nwalls:"),
                    "s.yaml");
      },
      {"line 10, orifice.x", "is not finite"});
  expect_input_error(
      [] {
        parse_scene(with("walls:",
                         "restriction: {region: {x: [0, 1], y: [0, 1], z: [0, 1]}, "
                         "velocity: [.inf, 0, 0]}\nwalls:"),
                    "s.yaml");
      },
      {"line 10, restriction.velocity", "is not finite"});
  expect_input_error([] { parse_scene(with("walls:", "removal: {below_x: -1e300}\nwalls:"), "s.yaml"); },
                     {"line 10, removal.below_x", "-1e+300", "within +-1e+09 d"});
  expect_input_error([] { parse_scene(with("seed: 3", "seed: -1"), "s.yaml"); },
                     {"line 2, seed", "'-1' is not a whole number >= 0"});
}

TEST(SceneHostile, YamlDuplicatesTypesAndMissingKeys) {
  // A duplicate key: before, the first value was silently kept.
  expect_input_error(
      [] {
        parse_scene(with("contact: {law: hertz, kn: 2.0e5, mu: 0.3}",
                         "contact:\n  law: hertz\n  kn: 2.0e5\n  mu: 0.3\n  mu: 5"),
                    "s.yaml");
      },
      {"s.yaml: line 9, contact.mu", "is given twice, on line 8 ('0.3') and on line 9 ('5')",
       "each key once"});
  expect_input_error([] { parse_scene(with("steps: 200", "steps: 200\nsteps: 300"), "s.yaml"); },
                     {"line 5, steps", "on line 4 ('200') and on line 5 ('300')"});
  expect_input_error(
      [] { parse_scene(with("diameter: 0.9,", "diameter: 0.9, diameter: 2,"), "s.yaml"); },
      {"line 9, particles.list[1].diameter", "given twice, on line 9 column", "('0.9')", "('2')"});
  // A key that is not a name: before, yaml-cpp's "bad conversion" (exit 1, no file).
  expect_input_error([] { parse_scene(with("seed: 3", "seed: 3\n[1, 2]: x"), "s.yaml"); },
                     {"s.yaml: line 3", "has a key that is not a name: '[1, 2]'"});
  // Wrong types: the value and the expected type.
  expect_input_error([] { parse_scene(with("mu: 0.3", "mu: [1, 2]"), "s.yaml"); },
                     {"s.yaml: line 5, contact.mu", "'[1, 2]' is not a number"});
  expect_input_error([] { parse_scene(with("steps: 200", "duration: abc"), "s.yaml"); },
                     {"s.yaml: line 4, duration", "'abc' is not a number"});
  // A missing block: before, "line 0, particles: is not a mapping".
  expect_input_error(
      [] {
        parse_scene(with("particles:\n  list:\n    - {id: 5, position: [0.6, 1, 1], velocity: [-1, 0, 0]}\n"
                         "    - {id: 9, position: [2.0, 1, 1], diameter: 0.9, frozen: true}\n",
                         ""),
                    "s.yaml");
      },
      {"s.yaml: particles: the key is missing", "one of lattice, list, random or from", "pour block"});
  try {
    parse_scene(with("contact: {law: hertz, kn: 2.0e5, mu: 0.3}", "contact: {law: hertz, kn: 2.0e5}"),
                "s.yaml");
    ADD_FAILURE() << "a contact block without mu was accepted";
  } catch (const InputError& e) {
    EXPECT_STREQ(e.what(),
                 "s.yaml: line 5, contact.mu: the key is missing from contact (allowed: Coulomb friction "
                 "coefficient >= 0 (the paper: 0.2, 0.3, 0.4))");
  }
  expect_input_error([] { parse_scene(with("mu: 0.3", "mu:"), "s.yaml"); },
                     {"s.yaml: line 5, contact.mu: has no value"});
  expect_input_error([] { parse_scene(with("steps: 200\n", ""), "s.yaml"); },
                     {"s.yaml: steps: the key is missing (allowed: one of steps (count) or duration (tau))"});
  expect_input_error(
      [] { parse_scene(with("contact: {law: hertz, kn: 2.0e5, mu: 0.3}", "contact: 3"), "s.yaml"); },
      {"s.yaml: line 5, contact: is not a mapping: '3'"});
  // Nesting deeper than any configuration needs (an alias to itself recurses without end).
  expect_input_error(
      [] {
        parse_scene(with("seed: 3", "seed: 3\nx: " + std::string(70, '[') + std::string(70, ']')), "s.yaml");
      },
      {"s.yaml", "nested more than 64 levels deep"});
}
