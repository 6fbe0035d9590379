// Energies of the system (Diagnostics.hpp).
#include "Diagnostics.hpp"

#include <algorithm>
#include <cmath>

#include "granflow/simulation/contact/ContactTable.hpp"

namespace granflow::simulation::engine {

Energies energies(const State& s, const NeighborList& list, const BodyList& bodies, const EngineConfig& c,
                  const Domain& domain) {
  const Particles& p = s.p;
  const std::size_t n = s.nlocal;
  const unsigned hw = contact_history_width(c);
  Energies e;
  for (std::size_t i = 0; i < n; ++i) {
    // m from the state (State::mass: a frozen particle's is the unit-density sphere's), I = 2/5 m r^2
    // (Particles::inertia)
    const double m = s.mass(i), inertia = 0.4 * m * p.radius[i] * p.radius[i];
    e.translational += 0.5 * m * (p.vx[i] * p.vx[i] + p.vy[i] * p.vy[i] + p.vz[i] * p.vz[i]);
    e.rotational += 0.5 * inertia * (p.wx[i] * p.wx[i] + p.wy[i] * p.wy[i] + p.wz[i] * p.wz[i]);
    e.gravitational += m * c.gravity * p.x[i];
  }
  // Elastic energy of the normal and tangential springs, as the run's contact model defines it (for the
  // paper's laws: Hooke k d^2 / 2, Hertz (2/5) k sqrt(s) d^(5/2) with s = R_eff / R_ref, and k_t f |s|^2 /
  // 2; with a rolling model its spring k_roll |xi_r|^2 / 2).
  // An entry that does not hold a slot (no contact at the last force evaluation) has a zero history.
  static constexpr double kZero[6] = {0, 0, 0, 0, 0, 0};
  auto spring_or_zero = [](const double* sp) { return sp ? sp : kZero; };
  with_contact_model(c, [&](const auto& model) {
    auto add = [&](double delta, double scale, const double* shear) {
      if (delta <= 0) return;
      model.add_energy(e.elastic, delta, scale, shear);
    };
    if (list.built(n))
      for (std::size_t i = 0; i < n; ++i)
        for (std::uint32_t k = list.offset[i]; k < list.offset[i + 1]; ++k) {
          const std::uint32_t j = list.j[k];
          // each pair once: a half list's pair across ranks, and a full list's every pair, by the smaller id
          if ((list.full || j >= n) && p.id[j] < p.id[i]) continue;
          const double dx = p.x[i] - p.x[j], dy = p.y[i] - p.y[j], dz = p.z[i] - p.z[j];
          const double ri = p.radius[i], rj = p.radius[j];
          add(ri + rj - std::sqrt(dx * dx + dy * dy + dz * dz),
              model.kReff ? ri * rj / (ri + rj) : hertz_scale_pair(ri, rj),
              hw ? spring_or_zero(list.spring(k)) : nullptr);
        }
    // Walls and blocks: the entries of the sparse body list (the particles within reach at the last build,
    // ascending: the others do not touch).
    const std::size_t nw = c.walls.size();
    for (std::size_t k = 0; k < bodies.bodies(); ++k)
      for (std::uint32_t e = bodies.offset[k]; e < bodies.offset[k + 1]; ++e) {
        const std::uint32_t i = bodies.particle[e];
        const double dist = k < nw ? wall_distance(c.walls[k], p.x[i], p.y[i], p.z[i])
                                   : std::sqrt(block_distance_squared(c.blocks[k - nw], p.x[i], p.y[i], p.z[i]));
        add(p.radius[i] - dist, model.kReff ? p.radius[i] : hertz_scale_wall(p.radius[i]),
            hw ? &bodies.shear[hw * e] : nullptr);
      }
  });
  if (domain.parallel()) {
    double v[4] = {e.translational, e.rotational, e.gravitational, e.elastic};
    MPI_Allreduce(MPI_IN_PLACE, v, 4, MPI_DOUBLE, MPI_SUM, domain.comm);
    e = Energies{v[0], v[1], v[2], v[3]};
  }
  return e;
}

}  // namespace granflow::simulation::engine
