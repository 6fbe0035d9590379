// Velocity-Verlet time integration of spheres, as LAMMPS fix nve/sphere: half kick of v and w with the
// current force and torque, drift of x by dt v (initial_integrate), then after the new forces another half
// kick (final_integrate). Frozen particles are held (v = w = 0, not moved) by their inverse mass 0 (State::inv_mass), without a branch. The restricted-outflow region
// (EngineConfig::restriction) has its velocity imposed after the second half kick. Moment of inertia of a
// solid sphere 2/5 m r^2. Units: d, m, tau; forces in m g.
#pragma once

#include <cstddef>

#include "State.hpp"
#include "granflow/simulation/Engine.hpp"

namespace granflow::simulation::engine {

// The largest squared displacement of a local particle in the drift, and which (NaN-safe: a NaN step is
// the worst).
struct Drift {
  double worst_s2 = 0;
  std::size_t worst_i = 0;
};

Drift initial_integrate(State& s, double dt);
void final_integrate(State& s, const EngineConfig& c);

}  // namespace granflow::simulation::engine
