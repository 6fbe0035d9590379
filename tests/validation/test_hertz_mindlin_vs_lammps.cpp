// Hertz-Mindlin from material constants (contact/HertzMindlinMaterial.hpp, run by ReferenceEngine) against
// LAMMPS (Debian `lammps` 29 Sep 2021, pair_style granular hertz/material + damping tsuji + tangential
// mindlin, bench/lammps/hertz_mindlin.in) on the same initial state, and against the analytic Hertz results:
// - two unit spheres head-on and oblique (with spins, sticking and sliding), 1000 steps: positions,
// velocities
//   and spins agree with LAMMPS to 1e-10;
// - 64 polydisperse spheres under gravity on a floor between side walls, some frozen, 1000 steps: positions
//   agree to 1e-10 d;
// - the elastic limit (e = 1) lasts the Hertz contact time t_c = 2.868 (m_eff^2 / (R E*^2 v))^(1/5), and
//   restitution e gives back e v whatever the impact speed (alpha = sqrt(2) Tsuji's fit; LAMMPS 2021 gets the
//   same law from its tsuji damping with the argument lammps_tsuji_argument(e)).
// With rolling resistance (contact/RollingSds.hpp, LAMMPS rolling sds on pairs and fix wall/gran granular
// walls), the fast engine (the reference engine has no rolling model) against the same LAMMPS runs:
// - the two spinning spheres, mu_roll 0.5 and 0.02: positions, velocities and spins to 1e-10;
// - the 64-sphere packing on a floor between side walls, some frozen: positions and spins to 1e-10 d
//   (rad/tau), the half and the full neighbour list, and reordered at every other rebuild of a thin skin;
// and the analytic case: a sphere rolling without slip on a floor decelerates at (5/7) mu_roll g (a rolling
// torque at its cap r mu_roll m g), and rolls on without the rolling model.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <numbers>
#include <string>

#include "DemSupport.hpp"
#include "TestSupport.hpp"
#include "granflow/schema/Error.hpp"
#include "granflow/simulation/ReferenceEngine.hpp"

#ifndef GRANFLOW_LMP
#error "GRANFLOW_LMP must be defined by the build"
#endif
#ifndef GRANFLOW_HM_LAMMPS_IN
#error "GRANFLOW_HM_LAMMPS_IN must be defined by the build"
#endif

using namespace granflow;
using namespace granflow::simulation;

namespace {

using State = std::map<std::int64_t, std::array<double, 9>>;  // id -> x y z vx vy vz wx wy wz

void write_data_file(const std::string& path, const Particles& p, double lo, double hi) {
  std::ofstream o(path);
  o.precision(17);
  o << "granflow test state\n\n" << p.size() << " atoms\n2 atom types\n\n";
  for (const char* a : {"x", "y", "z"}) o << lo << " " << hi << " " << a << "lo " << a << "hi\n";
  o << "\nAtoms # sphere\n\n";
  for (std::size_t i = 0; i < p.size(); ++i)  // type 2: frozen (fix freeze)
    o << p.id[i] << " " << (p.frozen[i] ? 2 : 1) << " " << 2 * p.radius[i] << " 1.0 " << p.x[i] << " "
      << p.y[i] << " " << p.z[i] << "\n";
  o << "\nVelocities\n\n";
  for (std::size_t i = 0; i < p.size(); ++i)
    o << p.id[i] << " " << p.vx[i] << " " << p.vy[i] << " " << p.vz[i] << " " << p.wx[i] << " " << p.wy[i]
      << " " << p.wz[i] << "\n";
}

std::string num(double v) {
  char b[64];
  std::snprintf(b, sizeof b, "%.17g", v);
  return b;
}

// LAMMPS 2021's tsuji argument for granflow's restitution e: e' with tsuji_alpha(e') = sqrt(2) tsuji_alpha(e)
// (contact/HertzMindlinMaterial.hpp; tsuji_alpha falls monotonically on [0, 1]), by bisection.
double lammps_tsuji_argument(double e) {
  const double want = std::sqrt(2.0) * tsuji_alpha(e);
  double lo = 0, hi = 1;
  for (int k = 0; k < 200; ++k) {
    const double mid = 0.5 * (lo + hi);
    if (mid == lo || mid == hi) break;
    (tsuji_alpha(mid) > want ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

// Runs bench/lammps/hertz_mindlin.in on `p` for `steps`; walls: floor x = 0, y = 0 and ly, z = 0 and lz.
State run_lammps(const Particles& p, const EngineConfig& c, int steps, bool walls, double ly = 0,
                 double lz = 0) {
  test::ScratchDir dir;
  write_data_file(dir.file("state.data"), p, -20, 20);
  const auto& m = c.material;
  const double E = m.youngs_modulus, nu = m.poisson_ratio;
  std::string vars = " -var data state.data -var out final.txt -var E " + num(E) + " -var e " +
                     num(lammps_tsuji_argument(m.restitution)) + " -var nu " + num(nu) + " -var mu " +
                     num(m.mu) + " -var xgt " + num(m.tangential_damping) + " -var dt " + num(c.dt) +
                     " -var steps " + std::to_string(steps) + " -var grav " + num(c.gravity) +
                     " -var walls " + (walls ? "1" : "0");
  // the wall as the particles' material, through LAMMPS 2021's wall formulas (bench/lammps/hertz_mindlin.in)
  vars += " -var Ew " + num(E / (1 + nu)) + " -var ktw " + num(hertz_mindlin_wall(m).kt_per_a) + " -var ly " +
          num(ly) + " -var lz " + num(lz);
  if (c.rolling.on)  // rolling sds on pairs and walls (contact/RollingSds.hpp)
    vars += " -var kr " + num(c.rolling.k_roll) + " -var gr " + num(c.rolling.gamma_roll) + " -var mur " +
            num(c.rolling.mu_roll);
  const std::string cmd = "cd '" + dir.path().string() +
                          "' && '" GRANFLOW_LMP "' -in '" GRANFLOW_HM_LAMMPS_IN "' -log none -screen none" +
                          vars;
  EXPECT_EQ(std::system(cmd.c_str()), 0) << cmd;
  State out;
  std::ifstream f(dir.file("final.txt"));
  std::string line;
  for (int k = 0; k < 9 && std::getline(f, line); ++k) {
  }
  std::int64_t id;
  std::array<double, 9> s;
  while (f >> id >> s[0] >> s[1] >> s[2] >> s[3] >> s[4] >> s[5] >> s[6] >> s[7] >> s[8]) out[id] = s;
  return out;
}

struct Difference {
  double position = 0, velocity = 0, spin = 0;
};

Difference compare(const Particles& q, const State& l) {
  Difference d;
  EXPECT_EQ(l.size(), q.size());
  for (std::size_t i = 0; i < q.size(); ++i) {
    const auto it = l.find(q.id[i]);
    if (it == l.end()) {
      ADD_FAILURE() << "LAMMPS lost particle " << q.id[i];
      continue;
    }
    const auto& s = it->second;
    d.position =
        std::max({d.position, std::fabs(q.x[i] - s[0]), std::fabs(q.y[i] - s[1]), std::fabs(q.z[i] - s[2])});
    d.velocity = std::max(
        {d.velocity, std::fabs(q.vx[i] - s[3]), std::fabs(q.vy[i] - s[4]), std::fabs(q.vz[i] - s[5])});
    d.spin =
        std::max({d.spin, std::fabs(q.wx[i] - s[6]), std::fabs(q.wy[i] - s[7]), std::fabs(q.wz[i] - s[8])});
  }
  return d;
}

EngineConfig material_config(double E, double nu, double e, double mu, double dt) {
  EngineConfig c;
  c.law = NormalLaw::HertzMaterial;
  c.material.youngs_modulus = E;
  c.material.poisson_ratio = nu;
  c.material.restitution = e;
  c.material.mu = mu;
  c.dt = dt;
  c.gravity = 0;
  return c;
}

// Two unit spheres along x, 1.02 d apart, closing at `v` each (relative 2 v), the second one offset by `b`
// along y (impact parameter) and both spinning when `spin`.
Particles two_spheres(double v, double b, bool spin) {
  Particles p;
  p.add(1, 0, 0, 0, 1.0);
  p.add(2, 1.02, b, 0, 1.0);
  p.vx[0] = v, p.vx[1] = -v;
  if (spin) p.wz[0] = 3, p.wy[1] = -2, p.wx[1] = 1.5, p.vz[0] = 0.2;
  return p;
}

TEST(HertzMindlinVsLammps, HeadOnCollisionAgreesAfter1000Steps) {
  const EngineConfig c = material_config(1e5, 0.3, 0.8, 0.3, 1e-4);
  const Particles p = two_spheres(1.0, 0, false);
  ReferenceEngine r(p, c);
  r.run(1000);
  Engine fast(p, c);
  fast.run(1000);
  const State lammps = run_lammps(p, c, 1000, false);
  const Difference d = compare(r.particles(), lammps), df = compare(fast.particles(), lammps);
  std::printf(
      "head-on, e = 0.8: max |dx| %.3g d, |dv| %.3g d/tau after 1000 steps (fast engine %.3g d, %.3g d/tau); "
      "v after %.6f d/tau\n",
      d.position, d.velocity, df.position, df.velocity, r.particles().vx[1]);
  EXPECT_LT(d.position, 1e-10);
  EXPECT_LT(d.velocity, 1e-10);
  EXPECT_LT(df.position, 1e-10);
  EXPECT_LT(df.velocity, 1e-10);
  EXPECT_GT(r.particles().vx[1], 0.7);  // it bounced (0.8 of 1 d/tau back)
}

TEST(HertzMindlinVsLammps, ObliqueCollisionWithSpinsAgreesAfter1000Steps) {
  for (const double mu : {0.05, 0.5}) {  // sliding through most of the contact / sticking for most of it
    const EngineConfig c = material_config(1e5, 0.3, 0.6, mu, 1e-4);
    const Particles p = two_spheres(1.0, 0.5, true);
    ReferenceEngine r(p, c);
    r.run(1000);
    Engine fast(p, c);
    fast.run(1000);
    const State lammps = run_lammps(p, c, 1000, false);
    const Difference d = compare(r.particles(), lammps), df = compare(fast.particles(), lammps);
    const auto& q = r.particles();
    std::printf(
        "oblique, mu = %g: max |dx| %.3g d, |dv| %.3g d/tau, |dw| %.3g rad/tau after 1000 steps (fast engine "
        "%.3g d, %.3g d/tau, %.3g rad/tau); spins of sphere 1 %.4f %.4f %.4f\n",
        mu, d.position, d.velocity, d.spin, df.position, df.velocity, df.spin, q.wx[0], q.wy[0], q.wz[0]);
    EXPECT_LT(d.position, 1e-10);
    EXPECT_LT(d.velocity, 1e-10);
    EXPECT_LT(d.spin, 1e-10);
    EXPECT_LT(df.position, 1e-10);
    EXPECT_LT(df.velocity, 1e-10);
    EXPECT_LT(df.spin, 1e-10);
    EXPECT_GT(std::fabs(q.wx[0]) + std::fabs(q.wy[0]), 0.1);  // the tangential force turned the spins
  }
}

TEST(HertzMindlinVsLammps, PackingWithWallsAndFrozenAgreesAfter1000Steps) {
  const double ly = 5, lz = 5;
  EngineConfig c = material_config(1e5, 0.25, 0.7, 0.4, 1e-4);
  c.gravity = 1;
  c.walls = {PlaneWall{0, 0, true}, PlaneWall{1, 0, true}, PlaneWall{1, ly, false}, PlaneWall{2, 0, true},
             PlaneWall{2, lz, false}};
  auto p = test::lattice_block(4, 4, 4, 1.105, 0.9, 1.1, 1.0, 31);
  int frozen = 0;
  for (std::size_t i = 0; i < p.size(); i += 13) {
    p.frozen[i] = 1, p.vx[i] = p.vy[i] = p.vz[i] = 0;
    ++frozen;
  }
  ReferenceEngine r(p, c);
  r.run(1000);
  Engine fast(p, c);
  fast.run(1000);
  const State lammps = run_lammps(p, c, 1000, true, ly, lz);
  const Difference d = compare(r.particles(), lammps), df = compare(fast.particles(), lammps);
  double moved = 0;
  for (std::size_t i = 0; i < p.size(); ++i)
    moved = std::max(moved, std::hypot(r.particles().x[i] - p.x[i], r.particles().y[i] - p.y[i],
                                       r.particles().z[i] - p.z[i]));
  std::printf(
      "packing, 64 spheres 0.9-1.1 d, %d frozen, 5 walls: max |dx| %.3g d after 1000 steps (fast engine "
      "%.3g d); moved %.3g d\n",
      frozen, d.position, df.position, moved);
  EXPECT_LT(d.position, 1e-10);
  EXPECT_LT(df.position, 1e-10);
  EXPECT_GT(moved, 0.05);
}

// Steps two spheres head-on at relative speed 2 v until they separate; returns (contact time, speed after /
// speed before).
std::pair<double, double> collide(const EngineConfig& c, double v) {
  Particles p;
  p.add(1, 0, 0, 0, 1.0);
  p.add(2, 1.0 + 1e-9, 0, 0, 1.0);  // touching at the first step
  p.vx[0] = v, p.vx[1] = -v;
  ReferenceEngine r(p, c);
  std::int64_t steps = 0;
  bool touched = false;
  while (steps < 10'000'000) {
    r.run(1);
    ++steps;
    const auto& q = r.particles();
    const bool touching = q.x[1] - q.x[0] < 1.0;
    if (touching) touched = true;
    if (touched && !touching) break;
  }
  const auto& q = r.particles();
  return {static_cast<double>(steps) * c.dt, (q.vx[1] - q.vx[0]) / (2 * v)};
}

TEST(HertzMindlinAnalytic, ElasticContactTimeIsHertz) {
  const double E = 1e5, nu = 0.3;
  const EngineConfig c = material_config(E, nu, 1.0, 0.0, 1e-6);
  for (const double v : {0.5, 2.0}) {
    const auto [tc, ratio] = collide(c, v);
    const double meff = std::numbers::pi / 12, R = 0.25, Es = E / (2 * (1 - nu * nu));
    const double hertz = 2.868 * std::pow(meff * meff / (R * Es * Es * 2 * v), 0.2);
    std::printf("e = 1, v_rel = %g d/tau: contact %.6f tau, Hertz %.6f tau (ratio %.5f), restitution %.5f\n",
                2 * v, tc, hertz, tc / hertz, ratio);
    EXPECT_NEAR(tc / hertz, 1.0, 2e-3);
    EXPECT_NEAR(ratio, 1.0, 2e-3);  // alpha = sqrt(2) 3e-4: all but elastic
  }
}

TEST(HertzMindlinAnalytic, RestitutionIsTheRequestedOneAtEverySpeed) {
  for (const double e : {0.3, 0.6, 0.9}) {
    const EngineConfig c = material_config(1e5, 0.3, e, 0.0, 1e-6);
    const double slow = collide(c, 0.25).second, fast = collide(c, 2.0).second;
    std::printf("e = %g: measured %.5f at v_rel 0.5 d/tau, %.5f at 4 d/tau\n", e, slow, fast);
    EXPECT_NEAR(slow, e, 1e-3);     // LAMMPS 2021's own tsuji (no sqrt(2)) gives 0.440, 0.699, 0.928
    EXPECT_NEAR(fast, slow, 1e-3);  // the damping ~ delta^(1/4): restitution independent of speed
  }
}

TEST(HertzMindlinMaterial, CoefficientsAreLammpsFormulas) {
  HertzMaterialParameters m;
  m.youngs_modulus = 1e5, m.poisson_ratio = 0.3, m.restitution = 0.5, m.mu = 0.4;
  const auto k = hertz_mindlin_pair(m);
  EXPECT_DOUBLE_EQ(k.kn_per_a, 4.0 / 3.0 * 1e5 / (2 * (1 - 0.09)));
  EXPECT_DOUBLE_EQ(k.kt_per_a, 2 * 1e5 / (1.7 * 1.3));
  EXPECT_NEAR(k.alpha / std::sqrt(2.0),
              1.2728 - 4.2783 * 0.5 + 11.087 * 0.25 - 22.348 * 0.125 + 27.467 * 0.0625 - 18.022 * 0.03125 +
                  4.8218 * 0.015625,
              1e-15);
  EXPECT_NEAR(tsuji_alpha(1.0), 3e-4, 1e-12);
  const double e1 = lammps_tsuji_argument(0.6);  // what LAMMPS 2021 must be given for e = 0.6
  EXPECT_NEAR(tsuji_alpha(e1), std::sqrt(2.0) * tsuji_alpha(0.6), 1e-14);
  EXPECT_LT(e1, 0.6);
}

// The contact-table model's energy is the work of its normal force: Simpson's rule over the force the
// evaluator gives for a pair pressed to overlap delta (no velocity), R = 0.3 (radii 0.5 and 0.75).
TEST(HertzMindlinMaterial, NormalEnergyIsTheWorkOfTheForce) {
  HertzMaterialParameters m;
  m.youngs_modulus = 1e5, m.poisson_ratio = 0.3, m.restitution = 0.5, m.mu = 0.4;
  const HertzMindlinMaterialModel<true> model{hertz_mindlin_pair(m)};
  const double ri = 0.5, rj = 0.75, delta = 0.02;
  auto force = [&](double d) {
    ContactInput in{};
    in.del[0] = ri + rj - d, in.rsq = in.del[0] * in.del[0], in.radsum = ri + rj;
    in.meff = 1, in.reff = ri * rj / (ri + rj), in.dt = 1e-4, in.update_history = false;
    double shear[3] = {0, 0, 0};
    ContactOutput out{};
    model.evaluate(in, shear, out);
    EXPECT_NEAR(out.arm_shift, 0.5 * d, 1e-15);  // delta / 2, from |del| (round-off)
    return out.force[0];
  };
  const int n = 2000;  // even
  double work = force(0) + force(delta);
  for (int k = 1; k < n; ++k) work += (k % 2 ? 4 : 2) * force(delta * k / n);
  work *= delta / n / 3;
  double u = 0;
  const double shear[3] = {1e-3, -2e-3, 0};
  model.add_energy(u, delta, ri * rj / (ri + rj), shear);
  const double tangential = 0.5 * model.c.kt_per_a * std::sqrt(delta * 0.3) * 5e-6;
  EXPECT_NEAR((u - tangential) / work, 1.0, 1e-7);
  EXPECT_NEAR(u - tangential, 8.0 / 15.0 * 1e5 / (2 * 0.91) * std::sqrt(0.3) * std::pow(delta, 2.5), 1e-12);
  EXPECT_FALSE(HertzMindlinMaterialModel<false>::kHistory);
  EXPECT_STREQ(HertzMindlinMaterialModel<true>::kKey, "hertz_material");
}

TEST(HertzMindlinMaterial, ReferenceEngineRefusesConstantsOutsideTheirRanges) {
  Particles p = two_spheres(1, 0, false);
  auto expect = [&](EngineConfig c, const std::string& message) {
    try {
      ReferenceEngine r(p, c);
      ADD_FAILURE() << "accepted " << message;
    } catch (const InputError& e) {
      EXPECT_EQ(std::string(e.what()), message);
    }
  };
  EngineConfig c = material_config(1e5, 0.3, 0.8, 0.3, 1e-4);
  c.material.youngs_modulus = 0;
  expect(c, "reference engine: contact.youngs_modulus: 0 (allowed: > 0 (m g / d^2))");
  c = material_config(1e5, 0.6, 0.8, 0.3, 1e-4);
  expect(c, "reference engine: contact.poisson_ratio: 0.6 (allowed: -1 < nu <= 0.5)");
  c = material_config(1e5, 0.3, 0.0, 0.3, 1e-4);
  expect(c, "reference engine: contact.restitution: 0 (allowed: 0 < e <= 1)");
}

TEST(HertzMindlinMaterial, FastEngineRefusesConstantsOutsideTheirRanges) {
  EngineConfig c = material_config(1e5, 0.3, 0.8, 0.3, 1e-4);
  c.material.poisson_ratio = 0.6;
  try {
    Engine e(two_spheres(1, 0, false), c);
    ADD_FAILURE() << "Engine accepted poisson_ratio 0.6";
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()), "engine configuration: contact.poisson_ratio: 0.6 (allowed: -1 < nu <= 0.5)");
  }
}

// The fast engine's energies follow the law's (hertz_mindlin_energy): two spheres pressed together at rest
// have the closed-form Hertz energy 8/15 E* sqrt(R) delta^(5/2).
TEST(HertzMindlinMaterial, FastEngineElasticEnergyIsHertz) {
  const EngineConfig c = material_config(1e5, 0.3, 0.8, 0.3, 1e-4);
  Particles p;
  p.add(1, 0, 0, 0, 1.0);
  p.add(2, 0.99, 0, 0, 1.0);
  Engine e(p, c);
  e.run(0);
  const double delta = 0.01, R = 0.25, Estar = hertz_effective_modulus(1e5, 0.3);
  EXPECT_NEAR(e.energies().elastic, 8.0 / 15.0 * Estar * std::sqrt(R) * std::pow(delta, 2.5), 1e-12);
}

}  // namespace

namespace {

EngineConfig rolling_config(double mu, double k_roll, double gamma_roll, double mu_roll) {
  EngineConfig c = material_config(1e5, 0.3, 0.6, mu, 1e-4);
  c.rolling.on = true;
  c.rolling.k_roll = k_roll, c.rolling.gamma_roll = gamma_roll, c.rolling.mu_roll = mu_roll;
  return c;
}

// The particles after `steps` steps of the fast engine.
Particles stepped(const Particles& p, const EngineConfig& c, int steps) {
  Engine e(p, c);
  e.run(steps);
  return e.particles();
}

// Largest |difference| of the spins of two runs (rad/tau): how much the rolling torque changed them.
double spin_change(const Particles& a, const Particles& b) {
  double d = 0;
  for (std::size_t i = 0; i < a.size(); ++i)
    d = std::max(
        {d, std::fabs(a.wx[i] - b.wx[i]), std::fabs(a.wy[i] - b.wy[i]), std::fabs(a.wz[i] - b.wz[i])});
  return d;
}

}  // namespace

TEST(RollingSdsVsLammps, ObliqueCollisionWithSpinsAgreesAfter1000Steps) {
  // k_roll 2000 m g / d against k_n ~ 1400 m g / d at this overlap: the rolling torque is of the order of
  // the tangential one. mu_roll 0.5 and 0.02 (a cap 25 times lower).
  for (const double mu_roll : {0.5, 0.02}) {
    const EngineConfig c = rolling_config(0.5, 2000, 0.5, mu_roll);
    const Particles p = two_spheres(1.0, 0.5, true);
    EngineConfig off = c;
    off.rolling.on = false;
    const Particles fast = stepped(p, c, 1000), without = stepped(p, off, 1000);
    const State lammps = run_lammps(p, c, 1000, false);
    const Difference d = compare(fast, lammps);
    const double changed = spin_change(fast, without);
    std::printf(
        "rolling sds, mu_roll = %g: max |dx| %.3g d, |dv| %.3g d/tau, |dw| %.3g rad/tau after 1000 steps; "
        "the "
        "rolling torque changed the spins by up to %.4f rad/tau\n",
        mu_roll, d.position, d.velocity, d.spin, changed);
    EXPECT_LT(d.position, 1e-10);
    EXPECT_LT(d.velocity, 1e-10);
    EXPECT_LT(d.spin, 1e-10);
    EXPECT_GT(changed, 0.05);
  }
}

TEST(RollingSdsVsLammps, PackingWithWallsAndFrozenAgreesAfter1000Steps) {
  const double ly = 5, lz = 5;
  EngineConfig c = material_config(1e5, 0.25, 0.7, 0.4, 1e-4);
  c.rolling.on = true;
  c.rolling.k_roll = 1000, c.rolling.gamma_roll = 0.2, c.rolling.mu_roll = 0.1;
  c.gravity = 1;
  c.walls = {PlaneWall{0, 0, true}, PlaneWall{1, 0, true}, PlaneWall{1, ly, false}, PlaneWall{2, 0, true},
             PlaneWall{2, lz, false}};
  auto p = test::lattice_block(4, 4, 4, 1.105, 0.9, 1.1, 1.0, 31);
  for (std::size_t i = 0; i < p.size(); i += 13) p.frozen[i] = 1, p.vx[i] = p.vy[i] = p.vz[i] = 0;
  for (std::size_t i = 0; i < p.size(); ++i)  // spins, so that the rolling springs load from the start
    if (!p.frozen[i])
      p.wx[i] = 0.5 * std::sin(1.0 * i), p.wy[i] = std::cos(0.7 * i), p.wz[i] = 0.8 * std::sin(0.3 * i);
  EngineConfig full = c;
  full.neighbor_list = EngineConfig::NeighborListKind::Full;
  // Reordered at every other rebuild of a thin skin: pairs change rows and sides, their histories carried by
  // partner id (the rolling displacement unnegated from j's side, RollingSds.hpp).
  EngineConfig shuffled = c;
  shuffled.reorder_every = 2, shuffled.skin = 0.02;
  Engine fast_shuffled(p, shuffled);
  fast_shuffled.run(1000);
  EngineConfig off = c;
  off.rolling.on = false;
  const Particles fast = stepped(p, c, 1000), fast_full = stepped(p, full, 1000),
                  without = stepped(p, off, 1000);
  const State lammps = run_lammps(p, c, 1000, true, ly, lz);
  const Difference d = compare(fast, lammps), df = compare(fast_full, lammps);
  const Difference ds = compare(fast_shuffled.particles(), lammps);
  std::printf("reordered at every other of %zu rebuilds (%zu reorders): max |dx| %.3g d, |dw| %.3g rad/tau\n",
              fast_shuffled.neighbor_rebuilds(), fast_shuffled.reorders(), ds.position, ds.spin);
  EXPECT_LT(ds.position, 1e-10);
  EXPECT_LT(ds.spin, 1e-10);
  EXPECT_GT(fast_shuffled.reorders(), 5u);
  const double changed = spin_change(fast, without);
  std::printf(
      "rolling sds packing, 64 spheres, 5 walls: max |dx| %.3g d, |dw| %.3g rad/tau after 1000 steps (full "
      "list %.3g d, %.3g rad/tau); the rolling torque changed the spins by up to %.4f rad/tau\n",
      d.position, d.spin, df.position, df.spin, changed);
  EXPECT_LT(d.position, 1e-10);
  EXPECT_LT(d.spin, 1e-10);
  EXPECT_LT(df.position, 1e-10);
  EXPECT_LT(df.spin, 1e-10);
  EXPECT_GT(changed, 0.05);
}

// A sphere (d = 1) rolling without slip along y on the floor x = 0 under gravity: the rolling torque at its
// cap, M = r mu_roll m g (R = r against a wall), with the friction force that keeps v = w r, gives
//   (I + m r^2) dw/dt = -M,   I = 2/5 m r^2   =>   dv/dt = r dw/dt = -(5/7) mu_roll g
// until it stops. Without the rolling model (the same law, no rolling torque) it rolls on at v0.
TEST(RollingSdsAnalytic, SphereRollingOnAFloorDeceleratesAtFiveSeventhsMuRollG) {
  const double r = 0.5, v0 = 0.5, mu_roll = 0.05, T = 2.0;
  EngineConfig c = rolling_config(0.5, 2000, 0.5, mu_roll);
  c.gravity = 1;
  c.dt = 1e-4;
  c.walls = {PlaneWall{0, 0, true}};
  Particles p;
  // resting on the floor: overlap of the Hertz weight m g = (4/3 E*) sqrt(r) delta^(3/2)
  const double m = std::numbers::pi / 6, Estar = hertz_effective_modulus(1e5, 0.3);
  const double delta = std::pow(m / (4.0 / 3.0 * Estar * std::sqrt(r)), 2.0 / 3.0);
  p.add(1, r - delta, 0, 0, 2 * r);
  p.vy[0] = v0, p.wz[0] = v0 / r;  // no slip: v_y - r w_z = 0 at the contact point (below the centre)
  auto speed_after = [&](const EngineConfig& cfg) {
    Engine e(p, cfg);
    e.run(static_cast<std::int64_t>(std::llround(T / cfg.dt)));
    return std::pair{e.particles().vy[0], e.particles().wz[0]};
  };
  const auto [v, w] = speed_after(c);
  EngineConfig off = c;
  off.rolling.on = false;
  const auto [v_off, w_off] = speed_after(off);
  const double decel = (v0 - v) / T, expected = 5.0 / 7.0 * mu_roll * c.gravity;
  std::printf(
      "sphere rolling on a floor, mu_roll %g: deceleration %.6f d/tau^2 over %g tau, (5/7) mu_roll g = %.6f "
      "(ratio %.5f), v / (w r) %.6f; without rolling resistance v %.6f of %.6f d/tau\n",
      mu_roll, decel, T, expected, decel / expected, v / (w * r), v_off, v0);
  EXPECT_NEAR(decel / expected, 1.0, 1e-2);
  EXPECT_NEAR(v / (w * r), 1.0, 1e-3);  // still rolling without slip
  EXPECT_NEAR(v_off, v0, 1e-3 * v0);    // no rolling torque: rolls on
  EXPECT_NEAR(w_off * r, v0, 1e-3 * v0);
}
