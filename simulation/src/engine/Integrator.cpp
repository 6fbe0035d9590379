// Velocity-Verlet time integration (Integrator.hpp).
#include "Integrator.hpp"

#include <cmath>

#include "CpuDispatch.hpp"

namespace granflow::simulation::engine {

namespace {
// The spin kick per unit torque, dt/2 / I with I = 2/5 m r^2, from the force kick per unit force
// dtfm = dt/2 / m (State::inv_mass: 0 for a frozen particle, which then neither moves nor turns).
inline double kick_spin(double dtfm, double r) {
  return 2.5 * dtfm / (r * r);
}
}  // namespace

GRANFLOW_HOT_LOOP Drift initial_integrate(State& s, double dt) {
  Particles& p = s.p;
  const double half = 0.5 * dt;
  Drift d;
  const double* im = s.inv_mass.data();
  for (std::size_t i = 0; i < s.nlocal; ++i) {
    const double dtfm = half * im[i], dtir = kick_spin(dtfm, p.radius[i]);  // 0 for a frozen particle
    p.vx[i] += dtfm * p.fx[i], p.vy[i] += dtfm * p.fy[i], p.vz[i] += dtfm * p.fz[i];
    const double sx = dt * p.vx[i], sy = dt * p.vy[i], sz = dt * p.vz[i];
    p.x[i] += sx, p.y[i] += sy, p.z[i] += sz;
    p.wx[i] += dtir * p.tx[i], p.wy[i] += dtir * p.ty[i], p.wz[i] += dtir * p.tz[i];
    const double s2 = sx * sx + sy * sy + sz * sz;
    // NaN-safe: a NaN step becomes the worst and stays it (no later step compares larger than NaN)
    if (!(s2 <= d.worst_s2) && !std::isnan(d.worst_s2)) d.worst_s2 = s2, d.worst_i = i;
  }
  return d;
}

GRANFLOW_HOT_LOOP void final_integrate(State& s, const EngineConfig& c) {
  Particles& p = s.p;
  const std::size_t nlocal = s.nlocal;
  const double half = 0.5 * c.dt;
  const double* im = s.inv_mass.data();
  for (std::size_t i = 0; i < nlocal; ++i) {
    const double dtfm = half * im[i], dtir = kick_spin(dtfm, p.radius[i]);  // 0 for a frozen particle
    p.vx[i] += dtfm * p.fx[i], p.vy[i] += dtfm * p.fy[i], p.vz[i] += dtfm * p.fz[i];
    p.wx[i] += dtir * p.tx[i], p.wy[i] += dtir * p.ty[i], p.wz[i] += dtir * p.tz[i];
  }
  if (c.restriction) {  // enforced velocity in the restriction region (paper: -5 d < x < -d, v = (-0.2, 0,
                        // 0))
    const auto& r = *c.restriction;
    for (std::size_t i = 0; i < nlocal; ++i)
      if (im[i] != 0.0 && p.x[i] > r[0][0] && p.x[i] < r[0][1] && p.y[i] > r[1][0] && p.y[i] < r[1][1] &&
          p.z[i] > r[2][0] && p.z[i] < r[2][1])
        p.vx[i] = c.restriction_velocity[0], p.vy[i] = c.restriction_velocity[1],
        p.vz[i] = c.restriction_velocity[2];
  }
}

}  // namespace granflow::simulation::engine
