// The slit orifice as a solid body (two blocks): its faces act as walls, its edges give line contacts with
// the normal from the edge to the centre, particles drain through the slit, and the restriction region
// enforces its velocity.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "DemSupport.hpp"
#include "TestSupport.hpp"
#include "granflow/schema/TrajectoryReader.hpp"
#include "granflow/simulation/Scene.hpp"
#include "granflow/simulation/SceneRun.hpp"
#include "granflow/simulation/Stability.hpp"

using namespace granflow;
using namespace granflow::simulation;

namespace {
Block slab(double x0, double x1, double z0, double z1) {
  Block b;
  b.lo[0] = x0, b.hi[0] = x1, b.lo[1] = -100, b.hi[1] = 100, b.lo[2] = z0, b.hi[2] = z1;
  return b;
}
}  // namespace

TEST(Orifice, BlockFaceActsExactlyAsAPlaneWall) {
  EngineConfig wall_cfg, block_cfg;
  wall_cfg.contact.mu = block_cfg.contact.mu = 0.3;
  wall_cfg.walls = {PlaneWall{0, 0.0, true}};
  block_cfg.blocks = {slab(-5, 0, -100, 100)};
  Particles p;
  p.add(1, 0.6, 0, 0, 1.0);
  p.vx[0] = -1, p.vz[0] = 0.7, p.wy[0] = 2;  // lands sliding and spinning
  Engine a(p, wall_cfg), b(p, block_cfg);
  a.run(3000);
  b.run(3000);
  EXPECT_EQ(a.particles().x[0], b.particles().x[0]);
  EXPECT_EQ(a.particles().vz[0], b.particles().vz[0]);
  EXPECT_EQ(a.particles().wy[0], b.particles().wy[0]);
  EXPECT_GT(a.particles().x[0], 0.4);  // it landed and stayed on top
}

TEST(Orifice, EdgeContactReflectsAlongTheEdgeNormal) {
  // Edge of the left slab at x = 0, z = 27 (slab z < 27). A sphere falling straight down with its centre at
  // z = 27 + r sin 45 meets the edge with normal n = (cos 45, 0, sin 45). Elastic, frictionless: the normal
  // velocity component reverses: (-1, 0, 0) -> (0, 0, 1). With damping it is scaled by e (sphere-on-body
  // law). The normal turns while the sphere slides past the edge during the contact, by ~ v_t t_c / r: a
  // stiff contact (k_n = 2e7, t_c = 5e-4 tau) keeps that below 1e-3.
  for (double gamma : {0.0, 50.0}) {
    EngineConfig cfg;
    cfg.gravity = 0;
    cfg.contact.kn = 2e7;
    cfg.contact.mu = 0;
    cfg.contact.gamma_n = gamma;
    cfg.dt = 1e-6;
    cfg.blocks = {slab(-5, 0, 0, 27)};
    Particles p;
    const double s = std::sqrt(0.5);
    p.add(1, 0.5 * s + 0.02, 0, 27 + 0.5 * s, 1.0);
    p.vx[0] = -1;
    Engine e(std::move(p), cfg);
    e.run(30000);
    const auto& q = e.particles();
    const double e_n = gamma == 0 ? 1.0 : linear_contact(2e7, gamma, std::numbers::pi / 6).restitution;
    // v' = v_t + e |v_n| n with v_t = (-1/2, 0, 1/2), |v_n| = 1/sqrt(2)
    EXPECT_NEAR(q.vx[0], -0.5 + 0.5 * e_n, 1.5e-3) << "gamma " << gamma;
    EXPECT_NEAR(q.vz[0], 0.5 + 0.5 * e_n, 1.5e-3) << "gamma " << gamma;
    EXPECT_NEAR(q.vy[0], 0.0, 1e-12);
  }
}

TEST(Orifice, SlitSideWallAndDrainage) {
  // Paper geometry in miniature: a base -5 < x < 0 with a 6 d slit at z = 30 in a 60 d wide, 4 d deep cell;
  // a block of spheres above it drains through the slit and is removed below x = -10.
  const char* scene = R"(scene: slit
timestep: 1.0e-4
duration: 6.0
contact: {law: hooke, kn: 2.0e5, mu: 0.3}
particles:
  lattice: {region: {x: [0.1, 6], y: [0, 4], z: [24, 36]}, spacing: 1.1, jitter: 0.04, velocity_rms: 0.05}
walls:
  - {axis: y, position: 0, side: above}
  - {axis: y, position: 4, side: below}
  - {axis: z, position: 0, side: above}
  - {axis: z, position: 60, side: below}
orifice: {x: [-5, 0], y: [0, 4], z: [0, 60], slit_center: 30, slit_width: 6}
removal: {below_x: -10}
output: {every: 5000, fields: [velocity]}
)";
  Scene s = parse_scene(scene, "slit.yaml");
  ASSERT_EQ(s.engine.blocks.size(), 2u);
  EXPECT_EQ(s.engine.blocks[0].hi[2], 27.0);
  EXPECT_EQ(s.engine.blocks[1].lo[2], 33.0);
  test::ScratchDir dir;
  auto sum = run_scene(s, dir.file("slit.h5"));
  EXPECT_GT(sum.removed, s.particles.size() / 3) << "drained through the slit";
  // Nobody went through the solid base: every remaining centre is outside both blocks by about a radius.
  schema::TrajectoryReader r(dir.file("slit.h5"));
  for (std::size_t f = 0; f < r.frame_count(); ++f) {
    schema::Frame fr = r.read_frame(f);
    for (std::size_t i = 0; i < fr.size(); ++i) {
      const double x = fr.position[3 * i], z = fr.position[3 * i + 2];
      if (x < 0 && x > -5) {
        EXPECT_TRUE(z > 27 + 0.45 && z < 33 - 0.45) << "frame " << f << " id " << fr.id[i] << " z " << z;
      }
      if (z < 27 || z > 33) {
        EXPECT_TRUE(x > 0.45 || x < -5) << "frame " << f << " id " << fr.id[i];
      }
    }
  }
}

TEST(Orifice, RestrictionEnforcesItsVelocity) {
  EngineConfig cfg;
  cfg.restriction = std::array<std::array<double, 2>, 3>{{{-5.0, -1.0}, {-10.0, 10.0}, {-10.0, 10.0}}};
  cfg.restriction_velocity = {-0.2, 0, 0};
  Particles p;
  p.add(1, 0, 0, 0, 1.0);  // falls freely into the region, then moves at -0.2
  Engine e(std::move(p), cfg);
  e.run(20000);  // 2 tau: reaches x = -1 at t = 1.41 tau, then -0.2 d/tau
  EXPECT_DOUBLE_EQ(e.particles().vx[0], -0.2);
  EXPECT_NEAR(e.particles().x[0], -1.0 - 0.2 * (2.0 - std::sqrt(2.0)), 0.01);
}
