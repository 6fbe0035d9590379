// Helpers for DEM tests: tiny scenes and measurements of single collisions.
#pragma once

#include <cmath>
#include <limits>

#include "granflow/simulation/Engine.hpp"

namespace granflow::test {

struct Collision {
  double contact_time = 0;  // tau, from overlap start to end, crossing times interpolated linearly
  double restitution = 0;   // |relative normal velocity after| / |before|
  double max_overlap = 0;   // d
  bool separated = false;
};

// Head-on collision along x of particle 0 with particle 1 (two_bodies) or with the wall at x = 0 (one
// body). Runs until separation (or max_steps). Overlap from positions: r_0 + r_1 - |x_0 - x_1| or r_0 - x_0.
inline Collision measure_collision(simulation::Engine& e, bool two_bodies, std::int64_t max_steps) {
  auto overlap = [&] {
    const auto& p = e.particles();
    if (!two_bodies) return p.radius[0] - p.x[0];
    const double dx = p.x[0] - p.x[1], dy = p.y[0] - p.y[1], dz = p.z[0] - p.z[1];
    return p.radius[0] + p.radius[1] - std::sqrt(dx * dx + dy * dy + dz * dz);
  };
  auto vrel = [&] {
    const auto& p = e.particles();
    return two_bodies ? p.vx[0] - p.vx[1] : p.vx[0];
  };
  Collision c;
  const double v_before = vrel();
  const double dt = e.config().dt;
  double prev = overlap(), t_start = -1;
  for (std::int64_t s = 0; s < max_steps; ++s) {
    e.run(1);
    const double now = overlap();
    c.max_overlap = std::max(c.max_overlap, now);
    if (t_start < 0 && prev <= 0 && now > 0) t_start = e.time() - dt * now / (now - prev);
    if (t_start >= 0 && prev > 0 && now <= 0) {
      const double t_end = e.time() - dt * (-now) / (prev - now);
      c.contact_time = t_end - t_start;
      c.separated = true;
      e.run(2);  // velocities are constant once apart (no gravity)
      c.restitution = std::fabs(vrel() / v_before);
      return c;
    }
    prev = now;
  }
  c.restitution = std::fabs(vrel() / v_before);
  return c;
}

// Two spheres approaching along x at relative speed v0 (no gravity, no walls), `gap` apart. With gap = 0 the
// contact starts exactly at t = 0 for every dt, so timestep errors are smooth in dt (convergence studies).
inline simulation::Engine two_spheres(simulation::EngineConfig cfg, double v0, double gap = 0.01,
                                      double d0 = 1.0, double d1 = 1.0) {
  simulation::Particles p;
  p.add(1, 0.5 * (d0 + d1) + gap, 0, 0, d0);
  p.add(2, 0, 0, 0, d1);
  p.vx[0] = -v0;
  cfg.gravity = 0;
  cfg.reorder_every = 0;  // measurements refer to particles 0 and 1 by index
  return simulation::Engine(std::move(p), cfg);
}

// One unit sphere moving onto the wall x = 0 at speed v0 (no gravity), `gap` away.
inline simulation::Engine sphere_on_wall(simulation::EngineConfig cfg, double v0, double gap = 0.01) {
  simulation::Particles p;
  p.add(1, 0.5 + gap, 0, 0, 1.0);
  p.vx[0] = -v0;
  cfg.gravity = 0;
  cfg.walls = {simulation::PlaneWall{0, 0.0, true}};
  return simulation::Engine(std::move(p), cfg);
}

}  // namespace granflow::test

#include <random>

namespace granflow::test {

// A jittered simple-cubic block of spheres, the first centre at dmax/2 + jitter + 0.01 on each axis (clear of
// walls at 0) and the next ones `spacing` apart,
// diameters uniform in [dmin, dmax], random velocities of rms `vrms` per component. Deterministic by seed.
inline simulation::Particles lattice_block(int nx, int ny, int nz, double spacing, double dmin, double dmax,
                                           double vrms, unsigned seed, double jitter = 0.02) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1), diam(dmin, dmax);
  std::normal_distribution<double> g(0, vrms);
  simulation::Particles p;
  std::int64_t id = 1;
  for (int a = 0; a < nx; ++a)
    for (int b = 0; b < ny; ++b)
      for (int c = 0; c < nz; ++c) {
        const double o = 0.5 * dmax + jitter + 0.01;
        p.add(id++, o + a * spacing + jitter * u(rng), o + b * spacing + jitter * u(rng),
              o + c * spacing + jitter * u(rng), dmin == dmax ? dmin : diam(rng));
        const std::size_t i = p.size() - 1;
        p.vx[i] = g(rng), p.vy[i] = g(rng), p.vz[i] = g(rng);
      }
  return p;
}

// Box walls enclosing [0, Lx] x [0, Ly] x [0, Lz].
inline std::vector<simulation::PlaneWall> box_walls(double lx, double ly, double lz) {
  using simulation::PlaneWall;
  return {PlaneWall{0, 0, true},   PlaneWall{0, lx, false}, PlaneWall{1, 0, true},
          PlaneWall{1, ly, false}, PlaneWall{2, 0, true},   PlaneWall{2, lz, false}};
}

}  // namespace granflow::test
