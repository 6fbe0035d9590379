// Stiff and extreme cases: coincident centres, large overlaps, a particle crossing the skin in one step,
// polydispersity 0.5-1.5 d against the reference, very large friction, NaN input.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "DemSupport.hpp"
#include "TestSupport.hpp"
#include "granflow/simulation/ReferenceEngine.hpp"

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
  test::expect_input_error([&] { Engine e(p, EngineConfig{}); }, {"particle id 1 state (z)", "nan", "finite"});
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
