// Single contacts against their analytic solutions (docs/architecture.md "The contact law"): contact time and
// restitution of the linear spring-dashpot for sphere-sphere and sphere-wall impacts, their first-order
// convergence in dt, the Hertz contact time, overdamped contacts, and a sliding sphere that reaches rolling
// at 5/7 v0.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <numbers>

#include "DemSupport.hpp"
#include "granflow/simulation/Stability.hpp"

using namespace granflow;
using namespace granflow::simulation;
using granflow::test::measure_collision;

namespace {

EngineConfig frictionless(double kn, double gamma_n, double dt) {
  EngineConfig c;
  c.contact.kn = kn;
  c.contact.kt = 2.0 / 7.0 * kn;
  c.contact.gamma_n = gamma_n;
  c.contact.mu = 0;
  c.dt = dt;
  return c;
}

constexpr double kPairMeff = std::numbers::pi / 12;  // two unit spheres
constexpr double kWallMeff = std::numbers::pi / 6;   // a unit sphere on a wall

struct Measured {
  double dt, tc, e;
};

std::vector<Measured> sweep(bool pair, double kn, double dt0) {
  std::vector<Measured> out;
  for (double dt : {dt0, dt0 / 2, dt0 / 4}) {
    // Touching at t = 0: the contact starts on a step boundary for every dt.
    auto e = pair ? test::two_spheres(frictionless(kn, 50, dt), 1.0, 0.0)
                  : test::sphere_on_wall(frictionless(kn, 50, dt), 1.0, 0.0);
    auto c = measure_collision(e, pair, 1000000);
    EXPECT_TRUE(c.separated);
    out.push_back({dt, c.contact_time, c.restitution});
    std::printf("%s k_n=%g dt=%g: t_c=%.6f e=%.6f\n", pair ? "pair" : "wall", kn, dt, c.contact_time,
                c.restitution);
  }
  return out;
}

// Observed order of convergence from errors at dt, dt/2, dt/4: log2(err(dt)/err(dt/2)) and the next pair.
void expect_first_order(const std::vector<Measured>& m, double exact, double Measured::*field,
                        const char* what) {
  const double e0 = std::fabs(m[0].*field - exact), e1 = std::fabs(m[1].*field - exact),
               e2 = std::fabs(m[2].*field - exact);
  const double p01 = std::log2(e0 / e1), p12 = std::log2(e1 / e2);
  SCOPED_TRACE(what);
  EXPECT_GT(p01, 0.8) << "errors " << e0 << " " << e1 << " " << e2;
  EXPECT_GT(p12, 0.8) << "errors " << e0 << " " << e1 << " " << e2;
  EXPECT_LT(p01, 2.3);
}

}  // namespace

TEST(AnalyticContact, FormulasGiveDesignValues) {
  auto pp = linear_contact(2e5, 50, kPairMeff);
  EXPECT_NEAR(pp.contact_time, 0.00360, 0.000005);
  EXPECT_NEAR(pp.restitution, 0.914, 0.0005);
  auto pw = linear_contact(2e5, 50, kWallMeff);
  EXPECT_NEAR(pw.contact_time, 0.00509, 0.000005);
  EXPECT_NEAR(pw.restitution, 0.881, 0.0005);
  auto dp = linear_contact(2e6, 50, kPairMeff);
  EXPECT_NEAR(dp.contact_time, 0.00114, 0.000005);
  EXPECT_NEAR(dp.restitution, 0.972, 0.0005);
  auto dw = linear_contact(2e6, 50, kWallMeff);
  EXPECT_NEAR(dw.contact_time, 0.00161, 0.000005);
  EXPECT_NEAR(dw.restitution, 0.961, 0.0005);
  EXPECT_TRUE(linear_contact(2e5, 2000, kPairMeff).overdamped);
}

TEST(AnalyticContact, SphereSphereHookeConvergesFirstOrder) {
  const auto exact = linear_contact(2e5, 50, kPairMeff);
  auto m = sweep(true, 2e5, 1e-4);
  // At the paper's dt the error is the first-order timestep error LAMMPS also shows (e = 0.9184 there).
  EXPECT_NEAR(m[0].e, 0.9184, 0.002);
  EXPECT_NEAR(m[0].tc, exact.contact_time, 0.02 * exact.contact_time);
  EXPECT_NEAR(m[2].e, exact.restitution, 0.002);
  expect_first_order(m, exact.restitution, &Measured::e, "restitution");
}

TEST(AnalyticContact, SphereWallHookeConvergesFirstOrder) {
  const auto exact = linear_contact(2e5, 50, kWallMeff);
  auto m = sweep(false, 2e5, 1e-4);
  EXPECT_NEAR(m[0].tc, exact.contact_time, 0.02 * exact.contact_time);
  EXPECT_NEAR(m[2].e, exact.restitution, 0.002);
  expect_first_order(m, exact.restitution, &Measured::e, "restitution");
}

TEST(AnalyticContact, StiffModelDAtRecommendedDt) {
  for (bool pair : {true, false}) {
    const auto exact = linear_contact(2e6, 50, pair ? kPairMeff : kWallMeff);
    EngineConfig cfg = frictionless(2e6, 50, 1e-4);
    const double dt = advise_timestep(cfg, test::two_spheres(cfg, 1.0).particles()).recommended_dt;
    auto e = pair ? test::two_spheres(frictionless(2e6, 50, dt), 1.0)
                  : test::sphere_on_wall(frictionless(2e6, 50, dt), 1.0);
    auto c = measure_collision(e, pair, 1000000);
    EXPECT_NEAR(c.contact_time, exact.contact_time, 0.02 * exact.contact_time) << (pair ? "pair" : "wall");
    EXPECT_NEAR(c.restitution, exact.restitution, 0.005) << (pair ? "pair" : "wall");
  }
}

TEST(AnalyticContact, RealisticGlassStiffness) {
  // k_n ~ 1e10 m g/d (glass): t_c ~ 1.6e-5 tau; with the recommended dt the impact is still resolved.
  EngineConfig cfg = frictionless(1e10, 50, 1e-4);
  auto adv = advise_timestep(cfg, test::two_spheres(cfg, 1.0).particles());
  EXPECT_FALSE(adv.stable);  // the paper's dt would blow up
  const auto exact = linear_contact(1e10, 50, kPairMeff);
  auto e = test::two_spheres(frictionless(1e10, 50, adv.recommended_dt), 1.0);
  auto c = measure_collision(e, true, 100000000);
  EXPECT_NEAR(c.contact_time, exact.contact_time, 0.02 * exact.contact_time);
  EXPECT_NEAR(c.restitution, exact.restitution, 0.002);
  EXPECT_LT(c.max_overlap, 1e-4);  // v0 / omega0 = 5e-6 d
}

TEST(AnalyticContact, HertzContactTime) {
  EngineConfig cfg = frictionless(2e5, 0, 1e-5);
  cfg.law = NormalLaw::Hertz;
  for (double v0 : {0.5, 2.0}) {
    auto e = test::two_spheres(cfg, v0);
    auto c = measure_collision(e, true, 1000000);
    const double tc = hertz_contact_time(2e5, kPairMeff, v0);
    EXPECT_NEAR(c.contact_time, tc, 0.005 * tc) << "v0 = " << v0;
    EXPECT_NEAR(c.max_overlap, hertz_max_overlap(2e5, kPairMeff, v0), 0.005 * c.max_overlap);
    EXPECT_NEAR(c.restitution, 1.0, 1e-3);  // undamped
  }
}

TEST(AnalyticContact, HertzWithTheEffectiveRadius) {
  // The Hertz convention (ContactLaw.hpp): F = k_n sqrt(delta R_eff / R_ref) delta. A 0.5 d sphere on a 1.5 d
  // one (R_eff = 0.1875 d, s = R_eff / (1/4) = 0.75) and a 2 d sphere on a wall (R_eff = 1 d, s = 2): the
  // measured deepest overlap and contact time against delta_max = (5 m_eff v0^2 / (4 k_n sqrt(s)))^(2/5)
  // and its t_c. The old law (s = 1 whatever the radii) misses delta_max by s^(-1/5): 6 % and 13 %.
  EngineConfig cfg = frictionless(2e5, 0, 1e-5);
  cfg.law = NormalLaw::Hertz;
  const double v0 = 1.5;
  {
    auto e = test::two_spheres(cfg, v0, 0.01, 0.5, 1.5);
    const double m0 = std::numbers::pi / 6 * 0.125, m1 = std::numbers::pi / 6 * 3.375;
    const double meff = m0 * m1 / (m0 + m1), s = hertz_scale_pair(0.25, 0.75);
    EXPECT_DOUBLE_EQ(s, 0.75);
    // Undamped and frictionless: the elastic energy (2/5) k_n sqrt(s) delta^(5/2) takes up the kinetic one.
    auto twin = test::two_spheres(cfg, v0, 0.01, 0.5, 1.5);
    const double e0 = twin.energies().total();
    double drift = 0;
    for (int k = 0; k < 300; ++k) {
      twin.run(10);
      drift = std::max(drift, std::fabs(twin.energies().total() - e0) / e0);
    }
    EXPECT_LT(drift, 1e-4) << "energy with the effective radius";
    auto c = measure_collision(e, true, 1000000);
    EXPECT_NEAR(c.max_overlap, hertz_max_overlap(2e5, meff, v0, s), 0.002 * c.max_overlap);
    EXPECT_NEAR(c.contact_time, hertz_contact_time(2e5, meff, v0, s), 0.005 * c.contact_time);
    // The impact criterion's prediction (from first touch, minus its one-step allowance) is the same.
    EXPECT_NEAR(impact_overlap(NormalLaw::Hertz, 2e5, meff, v0, s, 0.0, 1e-5) - v0 * 1e-5, c.max_overlap,
                0.002 * c.max_overlap);
    std::printf("Hertz 0.5 d on 1.5 d at %g d/tau: max overlap %.6f d (formula %.6f, old law %.6f)\n", v0,
                c.max_overlap, hertz_max_overlap(2e5, meff, v0, s), hertz_max_overlap(2e5, meff, v0, 1.0));
  }
  {
    simulation::Particles p;
    p.add(1, 1.01, 0, 0, 2.0);
    p.vx[0] = -v0;
    EngineConfig w = cfg;
    w.gravity = 0;
    w.walls = {PlaneWall{0, 0.0, true}};
    Engine e(std::move(p), w);
    auto c = measure_collision(e, false, 1000000);
    const double m = std::numbers::pi / 6 * 8;
    EXPECT_NEAR(c.max_overlap, hertz_max_overlap(2e5, m, v0, 2.0), 0.002 * c.max_overlap);
    EXPECT_NEAR(c.contact_time, hertz_contact_time(2e5, m, v0, 2.0), 0.005 * c.contact_time);
  }
}

TEST(AnalyticContact, HookeImpactDepthIsTheImpactCriterionsPrediction) {
  // Undamped Hooke: delta_max = v0 sqrt(m_eff / k_n), what the impact criterion uses (Stability.hpp).
  for (double v0 : {1.0, 30.0}) {
    auto e = test::two_spheres(frictionless(2e5, 0, 1e-5), v0);
    auto c = measure_collision(e, true, 1000000);
    EXPECT_NEAR(impact_overlap(NormalLaw::Hooke, 2e5, kPairMeff, v0, 1.0, 0.0, 0.0), c.max_overlap,
                0.002 * c.max_overlap)
        << v0;
  }
}

TEST(AnalyticContact, OverdampedContactHasNoBounceAndNoNaN) {
  for (double gamma : {2000.0, 1e5}) {
    EngineConfig cfg = frictionless(2e5, gamma, 1e-5);
    auto e = test::two_spheres(cfg, 1.0);
    double last_v = e.particles().vx[0] - e.particles().vx[1];
    int sign_changes = 0;
    for (int s = 0; s < 20000; ++s) {
      e.run(1);
      const auto& p = e.particles();
      const double v = p.vx[0] - p.vx[1];
      ASSERT_TRUE(std::isfinite(p.x[0]) && std::isfinite(v));
      if ((v > 1e-12 && last_v < -1e-12) || (v < -1e-12 && last_v > 1e-12)) ++sign_changes;
      if (std::fabs(v) > 1e-12) last_v = v;
    }
    EXPECT_LE(sign_changes, 1) << "gamma " << gamma;  // at most one reversal: no oscillation
    const auto& p = e.particles();
    EXPECT_LT(std::fabs(p.vx[0] - p.vx[1]), 0.05) << "e -> 0";
  }
}

TEST(AnalyticContact, SlidingSphereReachesRollingAtFiveSevenths) {
  for (double mu : {0.2, 0.5}) {
    EngineConfig cfg;
    cfg.contact.mu = mu;
    cfg.dt = 1e-4;
    cfg.walls = {PlaneWall{0, 0.0, true}};
    Particles p;
    const double rest = std::numbers::pi / 6 / 2e5;  // static overlap m g / k_n
    p.add(1, 0.5 - rest, 0, 0, 1.0);
    p.vz[0] = 1.0;  // sliding along z, no spin
    Engine e(std::move(p), cfg);
    e.run(static_cast<std::int64_t>(std::ceil(2.0 / (7.0 * mu) / 1e-4)) +
          5000);  // sliding lasts 2 v0 / (7 mu g)
    double vz = 0, wy = 0;
    const int avg = 2000;
    for (int s = 0; s < avg; ++s) {
      e.run(1);
      vz += e.particles().vz[0] / avg, wy += e.particles().wy[0] / avg;
    }
    EXPECT_NEAR(vz, 5.0 / 7.0, 0.005) << "mu " << mu;
    EXPECT_NEAR(wy, -vz / 0.5, 0.01) << "rolling without slip: v_z = -r w_y";
  }
}
