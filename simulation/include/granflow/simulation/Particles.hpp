// Particle state, structure of arrays (docs/architecture.md): one contiguous vector per component, so loops vectorise
// and the same layout can later move to a GPU or be partitioned across MPI ranks. Units: d, m, tau.
#pragma once

#include <cstdint>
#include <numbers>
#include <vector>

namespace granflow::simulation {

// Mass of a sphere of diameter d at unit density (rho = 1): m = rho pi d^3 / 6, in m (the mass of a unit
// sphere d = 1 is pi / 6). The one expression Particles::add and the engine's masses (engine/State.hpp) use,
// so that a mass derived from the radius is the same double as the one add() stored.
inline double unit_sphere_mass(double diameter) {
  return std::numbers::pi / 6.0 * diameter * diameter * diameter;
}

struct Particles {
  std::vector<std::int64_t> id;
  std::vector<double> x, y, z;       // position, d
  std::vector<double> vx, vy, vz;    // velocity, d/tau
  std::vector<double> wx, wy, wz;    // angular velocity, rad/tau
  std::vector<double> fx, fy, fz;    // force, m g
  std::vector<double> tx, ty, tz;    // torque, m g d
  std::vector<double> radius;        // d
  std::vector<double> mass;          // m: rho pi (2r)^3 / 6 with rho = 1
  std::vector<std::uint8_t> frozen;  // held fixed (rough wall): v = w = 0, not integrated

  std::size_t size() const { return id.size(); }

  // Adds a sphere of diameter `diameter` at rest (unit density: mass = pi d^3 / 6).
  void add(std::int64_t pid, double px, double py, double pz, double diameter) {
    id.push_back(pid);
    x.push_back(px), y.push_back(py), z.push_back(pz);
    for (auto* v : {&vx, &vy, &vz, &wx, &wy, &wz, &fx, &fy, &fz, &tx, &ty, &tz}) v->push_back(0.0);
    radius.push_back(0.5 * diameter);
    mass.push_back(unit_sphere_mass(diameter));
    frozen.push_back(0);
  }

  // Moment of inertia of a solid sphere: 2/5 m r^2.
  double inertia(std::size_t i) const { return 0.4 * mass[i] * radius[i] * radius[i]; }

  // Reorders (or, with fewer entries, selects): new index k holds old particle order[k]. An empty `mass` or
  // `frozen` (the engine's own state keeps neither: engine/State.hpp) stays empty.
  void permute(const std::vector<std::uint32_t>& order);
};

}  // namespace granflow::simulation
