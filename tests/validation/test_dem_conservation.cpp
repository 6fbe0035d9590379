// Conservation laws and the slow reference: the fast engine against ReferenceEngine (all pairs, map
// histories) in a dense polydisperse packing with walls, gravity and friction; Newton's third law (momentum),
// angular momentum without walls; total energy without damping and friction (1000-sphere gas; single
// collisions).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <map>

#include "DemSupport.hpp"
#include "granflow/simulation/Packing.hpp"
#include "granflow/simulation/ReferenceEngine.hpp"

using namespace granflow;
using namespace granflow::simulation;

namespace {
// Largest difference of a per-particle quantity between two states, matched by particle id (the fast engine
// reorders particles for locality).
double max_abs_diff(const Particles& pa, const std::vector<double>& a, const Particles& pb,
                    const std::vector<double>& b) {
  std::map<std::int64_t, std::size_t> where;
  for (std::size_t i = 0; i < pb.size(); ++i) where[pb.id[i]] = i;
  double m = 0;
  for (std::size_t i = 0; i < pa.size(); ++i) m = std::max(m, std::fabs(a[i] - b[where.at(pa.id[i])]));
  return m;
}
}  // namespace

TEST(DemReference, FastEngineMatchesAllPairsReference) {
  // Without reordering the fast engine sums forces in the reference's order: agreement to round-off. With
  // reordering (the default) the summation order changes, so round-off differences grow chaotically (~1e-10 d
  // after 2000 steps here); a history lost or mis-signed in the reorder would show up as >1e-6 d at once.
  for (int reorder : {0, 5})
    for (auto law : {NormalLaw::Hooke, NormalLaw::Hertz}) {
      EngineConfig cfg;
      cfg.reorder_every = reorder;
      cfg.law = law;
      cfg.contact.gamma_t = law == NormalLaw::Hertz ? 50 : 0;
      cfg.walls = test::box_walls(100, 5.2, 5.2);
      // The block starts pressed up to 40 % of a diameter into the side walls: allowed, and overdamped
      // (critical gamma_n = 2 sqrt(k_n / m_eff) ~ 1750 / tau) so that the relaxation does not shoot spheres
      // into each other at ~200 d/tau (an impact the engine stops, Stability.hpp).
      cfg.allow_overlap = true;
      cfg.contact.gamma_n = 2000;
      // 5 x 5 x 5 block of 0.9-1.1 d spheres, 1.12 d apart, colliding at random velocities and settling.
      auto p = test::lattice_block(5, 5, 5, 1.12, 0.9, 1.1, 0.5, 11);
      std::size_t most_contacts = 0;
      p.frozen[0] = p.frozen[1] = 1;  // frozen particles take part (rough-wall rule m_eff = m_moving)
      Engine fast(p, cfg);
      ReferenceEngine ref(p, cfg);
      for (int chunk = 0; chunk < 4; ++chunk) {
        for (int s = 0; s < 50; ++s) {
          fast.run(10);
          most_contacts = std::max(most_contacts, fast.contact_count());
        }
        ref.run(500);
        const auto &a = fast.particles(), &b = ref.particles();
        const double dx = std::max(
            {max_abs_diff(a, a.x, b, b.x), max_abs_diff(a, a.y, b, b.y), max_abs_diff(a, a.z, b, b.z)});
        const double dw = std::max(
            {max_abs_diff(a, a.wx, b, b.wx), max_abs_diff(a, a.wy, b, b.wy), max_abs_diff(a, a.wz, b, b.wz)});
        std::printf("step %lld: max |dx| %.3g, max |dw| %.3g (%zu reorders)\n",
                    static_cast<long long>(fast.step()), dx, dw, fast.reorders());
        EXPECT_LT(dx, reorder ? 1e-8 : 1e-12)
            << "step " << fast.step() << (law == NormalLaw::Hertz ? " Hertz" : " Hooke");
        EXPECT_LT(dw, reorder ? 1e-6 : 1e-10) << "step " << fast.step();
      }
      EXPECT_GT(most_contacts, 20u);  // many contacts at once
      EXPECT_GT(fast.neighbor_rebuilds(), 1u);
      if (reorder) {
        EXPECT_GT(fast.reorders(), 3u);
      }
    }
}

TEST(DemConservation, MomentumAndAngularMomentumWithoutWalls) {
  for (double mu : {0.0, 0.3}) {
    EngineConfig cfg;
    cfg.gravity = 0;
    cfg.contact.mu = mu;
    auto p = test::lattice_block(6, 6, 6, 1.11, 0.9, 1.1, 1.0, 5);
    Engine e(p, cfg);
    std::size_t most_contacts = 0;
    auto totals = [&](double* P, double* L) {
      const auto& q = e.particles();
      P[0] = P[1] = P[2] = L[0] = L[1] = L[2] = 0;
      for (std::size_t i = 0; i < q.size(); ++i) {
        const double m = q.mass[i], I = q.inertia(i);
        P[0] += m * q.vx[i], P[1] += m * q.vy[i], P[2] += m * q.vz[i];
        L[0] += m * (q.y[i] * q.vz[i] - q.z[i] * q.vy[i]) + I * q.wx[i];
        L[1] += m * (q.z[i] * q.vx[i] - q.x[i] * q.vz[i]) + I * q.wy[i];
        L[2] += m * (q.x[i] * q.vy[i] - q.y[i] * q.vx[i]) + I * q.wz[i];
      }
    };
    double P0[3], L0[3], P1[3], L1[3];
    totals(P0, L0);
    double scale = 0;
    for (std::size_t i = 0; i < p.size(); ++i) scale += p.mass[i] * 0.5;  // sum m v_rms
    for (int s = 0; s < 300; ++s) {
      e.run(10);
      most_contacts = std::max(most_contacts, e.contact_count());
    }
    totals(P1, L1);
    EXPECT_GT(most_contacts, 5u);
    std::printf("mu %g: |dP| %.3g |dL| %.3g %.3g %.3g (scale %.3g)\n", mu, std::fabs(P1[0] - P0[0]),
                L1[0] - L0[0], L1[1] - L0[1], L1[2] - L0[2], scale);
    for (int c = 0; c < 3; ++c) EXPECT_NEAR(P1[c], P0[c], 1e-12 * scale) << "momentum, mu " << mu;
    // Central forces conserve L exactly. With friction, LAMMPS's torque arms (r_i and r_j, which add up to
    // |x_i - x_j| + delta) leave an O(delta) torque per contact: L drifts by a small, bounded amount.
    const double lscale = scale * 6.0;  // |r| ~ system size
    for (int c = 0; c < 3; ++c)
      EXPECT_NEAR(L1[c], L0[c], (mu == 0 ? 1e-11 : 2e-5) * lscale) << "angular momentum, mu " << mu;
  }
}

namespace {
// 1000 elastic spheres (no damping, no friction, no gravity) in a closed box: relative total-energy error.
struct EnergyRun {
  double max_rel_error;  // over the run
  double drift;          // relative change between the mean of the first and last tenth
};
EnergyRun energy_run(double dt, std::int64_t steps) {
  EngineConfig cfg;
  cfg.contact.gamma_n = 0;
  cfg.contact.mu = 0;
  cfg.gravity = 0;
  cfg.dt = dt;
  cfg.walls = test::box_walls(11.0, 11.0, 11.0);
  // 1.05 d apart and 0.03 d off the walls: no initial overlaps; v_rms = 0.5 d/tau.
  Engine e(test::lattice_block(10, 10, 10, 1.05, 1.0, 1.0, 0.5, 3, 0.02), cfg);
  const double e0 = e.energies().total();
  const int samples = 200;
  double worst = 0, first = 0, last = 0;
  std::size_t most = 0;
  for (int s = 0; s < samples; ++s) {
    e.run(steps / samples);
    most = std::max(most, e.contact_count());
    const double err = (e.energies().total() - e0) / e0;
    worst = std::max(worst, std::fabs(err));
    if (s < samples / 10) first += err / (samples / 10);
    if (s >= samples - samples / 10) last += err / (samples / 10);
  }
  EXPECT_GT(most, 10u) << "the gas collides";
  return {worst, last - first};
}
}  // namespace

TEST(DemConservation, ElasticGasEnergyError) {
  // 1000 elastic spheres, 1e5 steps at dt = 5e-5 (5 tau; omega dt = 0.044 for pair contacts at k_n = 2e5),
  // and the same 5 tau at dt = 1e-4. The error is a random walk of per-collision errors (see the
  // single-collision test below); at dt = 1e-4 it also drifts upwards by ~1.2e-5 of the energy per tau
  // (LAMMPS integrates the same way and behaves the same).
  const auto fine = energy_run(5e-5, 100000);
  const auto coarse = energy_run(1e-4, 50000);
  std::printf("gas energy: dt=5e-5 max rel error %.3g (drift %.3g); dt=1e-4 max %.3g (drift %.3g)\n",
              fine.max_rel_error, fine.drift, coarse.max_rel_error, coarse.drift);
  EXPECT_LT(fine.max_rel_error, 1e-4);
  EXPECT_LT(coarse.max_rel_error, 2e-4);
  EXPECT_GT(coarse.max_rel_error / fine.max_rel_error, 2.0) << "the error falls at least linearly with dt";
}

TEST(DemConservation, SingleCollisionEnergyErrorConverges) {
  // Worst case over the phase at which the contact starts between two steps: the force has a kink at
  // delta = 0, so velocity Verlet's energy error per collision is not the smooth O(dt^2) of a smooth force.
  // Measured order ~1.3 at omega dt ~ 0.1, approaching 2 as omega dt -> 0; the mean over phases is ~0 (no
  // bias).
  std::vector<double> worst;
  for (double dt : {1e-4, 5e-5, 2.5e-5, 1.25e-5}) {
    double w = 0, mean = 0;
    int n = 0;
    for (double gap = 1e-4; gap < 0.01; gap += 1.37e-4, ++n) {
      EngineConfig cfg;
      cfg.contact.gamma_n = 0;
      cfg.contact.mu = 0;
      cfg.dt = dt;
      auto e = test::two_spheres(cfg, 1.0, gap);
      const double e0 = e.energies().total();
      e.run(static_cast<std::int64_t>(0.02 / dt));
      const double err = (e.energies().total() - e0) / e0;
      w = std::max(w, std::fabs(err));
      mean += err;
    }
    std::printf("collision energy: dt=%g worst %.3g mean %.3g\n", dt, w, mean / n);
    EXPECT_LT(std::fabs(mean / n), 0.05 * w) << "no systematic gain or loss";
    worst.push_back(w);
  }
  EXPECT_LT(worst[0], 3e-4);  // at the paper's dt
  for (std::size_t k = 0; k + 1 < worst.size(); ++k) EXPECT_GT(std::log2(worst[k] / worst[k + 1]), 1.1);
  EXPECT_GT(std::log2(worst[2] / worst[3]), 1.4);
}

TEST(DemConservation, NewtonsThirdLawInADenseRandomPacking) {
  // A random (RSI) packing of 0.9-1.1 d spheres squeezed towards its centre by a factor 0.62, so every sphere
  // overlaps several neighbours, with spins, friction, and no walls or gravity: the contact forces must sum
  // to zero at every step (each pair adds +F and -F).
  Particles p = random_packing(Box{{0, 0, 0}, {9, 9, 9}}, 200, 0.9, 1.1, 8);
  for (std::size_t i = 0; i < p.size(); ++i) {
    p.x[i] = 4.5 + 0.62 * (p.x[i] - 4.5), p.y[i] = 4.5 + 0.62 * (p.y[i] - 4.5),
    p.z[i] = 4.5 + 0.62 * (p.z[i] - 4.5);
    p.wx[i] = 0.3 * static_cast<double>(i % 7) - 1.0, p.wz[i] = 0.1 * static_cast<double>(i % 5);
  }
  EngineConfig cfg;
  cfg.gravity = 0;
  cfg.contact.mu = 0.4;
  cfg.allow_overlap = true;  // squeezed on purpose: overlaps of up to ~40 % of a diameter
  // Overdamped (critical gamma_n = 2 sqrt(k_n / m_eff) ~ 1750 / tau): the overlaps relax without shooting the
  // spheres into each other at ~200 d/tau (an impact the engine stops, Stability.hpp).
  cfg.contact.gamma_n = 5000;
  Engine e(std::move(p), cfg);
  std::size_t most = 0;
  double worst_force = 0, scale = 0;
  for (int s = 0; s < 200; ++s) {
    e.run(1);
    const auto& q = e.particles();
    double F[3] = {0, 0, 0};
    for (std::size_t i = 0; i < q.size(); ++i) {
      F[0] += q.fx[i], F[1] += q.fy[i], F[2] += q.fz[i];
      scale = std::max(scale, std::fabs(q.fx[i]));
    }
    worst_force = std::max({worst_force, std::fabs(F[0]), std::fabs(F[1]), std::fabs(F[2])});
    most = std::max(most, e.contact_count());
  }
  std::printf("dense packing: up to %zu contacts, |sum F| <= %.3g (largest single force %.3g)\n", most,
              worst_force, scale);
  EXPECT_GT(most, 400u);  // ~4+ contacts per sphere: dense
  EXPECT_LT(worst_force, 1e-12 * scale * 200);
}
