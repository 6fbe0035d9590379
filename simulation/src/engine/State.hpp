// The engine's particle state: the particles (structure of arrays, Particles.hpp) with this rank's own
// particles first ([0, nlocal)) and ghost copies of other ranks' particles after them, the helpers every part
// uses to move whole particles around (resize, append, the 15 dynamic arrays in their fixed order), and the
// plain view (pointers + counts) the kernels read and write. Per particle (docs/architecture.md, "Memory per
// particle"): id 8 B, the 15 dynamic doubles 120 B, radius 8 B, inverse mass 8 B: 144 B; no mass and no
// frozen flag (derived: State::mass, State::frozen). Units: d, m, tau (Particles.hpp).
#pragma once

#include <array>
#include <bit>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "granflow/simulation/Particles.hpp"

namespace granflow::simulation::engine {

// Integers travel through MPI's double buffers and checkpoints bit-exactly.
inline double pack_id(std::int64_t v) {
  return std::bit_cast<double>(v);
}
inline std::int64_t unpack_id(double v) {
  return std::bit_cast<std::int64_t>(v);
}

// The 15 double arrays of a particle's dynamic state, in a fixed order (migration, checkpoints).
std::array<std::vector<double>*, 15> dynamic_arrays(Particles& p);
std::array<const std::vector<double>*, 15> dynamic_arrays(const Particles& p);
inline constexpr const char* kDynamicNames[15] = {"x",  "y",  "z",  "vx", "vy", "vz", "wx", "wy",
                                                  "wz", "fx", "fy", "fz", "tx", "ty", "tz"};

// Frozen particles are held fixed: no velocity, no spin (whatever the input gave them), from index `from` on
// (a Particles given from outside, with its frozen flags; State::zero_frozen for the engine's own).
void zero_frozen(Particles& p, std::size_t from = 0);
// Whether every moving particle of `p` from index `from` on has the mass of a unit-density sphere of its
// radius (unit_sphere_mass(2 r), Particles::add's): State::unit_density.
bool unit_density_masses(const Particles& p, std::size_t from = 0);

// The mass of a particle from what the state keeps (State::mass).
inline double state_mass(bool unit_density, double radius, double inv_mass) {
  return unit_density || inv_mass == 0.0 ? unit_sphere_mass(2.0 * radius) : 1.0 / inv_mass;
}

struct State {
  // Local particles [0, nlocal), then ghosts. `p.mass` and `p.frozen` are left empty: the engine keeps the
  // inverse mass only (issue 18: 9 bytes per particle less). They are filled on demand for the public view
  // (public_view(): Engine::particles(), mutable_particles()) and emptied again where particles change.
  Particles p;
  std::size_t nlocal = 0;  // particles this rank owns
  // 1/m (1/m) of every local and ghost particle, 0 for a frozen one (held fixed), the only mass field the
  // engine keeps: it travels with the particle (migration, ghosts, reordering, checkpoints). The pair
  // loop's m_eff = 1 / (1/m_i + 1/m_j) and the integrator's kicks take frozen particles without a branch.
  std::vector<double> inv_mass;
  // Every moving particle has the mass of a unit-density sphere of its radius (Particles::add's; a scene's
  // particles): then mass(i) is that, the same double as the one given, computed from the radius. Otherwise
  // (masses set by hand) mass(i) = 1 / inv_mass, within an ulp of the mass given (the same double for
  // most: 1/(1/m) = m for 86 % of random masses). The same on every rank: it is decided on what every rank
  // sees alike (the particles given to the constructor, to add_particles, a checkpoint, serial hand edits).
  bool unit_density = true;
  // Set by Engine::mutable_particles(): the public view may hold masses and frozen flags changed by hand,
  // taken into inv_mass by take_edits().
  bool edited = false;

  bool frozen(std::size_t i) const { return inv_mass[i] == 0.0; }
  // m (m). A frozen particle's mass is not kept (it acts nowhere: held fixed, an infinite mass in its
  // contacts, no wall contacts): reported as the unit-density sphere's.
  double mass(std::size_t i) const { return state_mass(unit_density, p.radius[i], inv_mass[i]); }

  // Whole-particle moves (every kept array; the public view is dropped): the first n, the particles
  // `order` (new index k holds old particle order[k]), one particle of a public Particles appended (its
  // inverse mass from its mass and frozen flag; unit_density is the caller's), one of ours appended to a
  // public Particles (with its mass and frozen flag).
  void resize(std::size_t n);
  void strip_ghosts() { resize(nlocal); }
  void permute(const std::vector<std::uint32_t>& order);
  void append(const Particles& from, std::size_t k);
  void append_to(Particles& to, std::size_t i) const;
  // The state takes `given` (with its masses and frozen flags) as its particles; `unit` is
  // unit_density_masses over every particle every rank was given.
  void adopt(Particles given, bool unit);
  // The same with p itself, filled from outside with masses and frozen flags (a test's state).
  void adopt_own() {
    const bool unit = unit_density_masses(p);
    adopt(std::move(p), unit);
  }
  // Frozen particles of the state held fixed (zero_frozen), from index `from` on.
  void zero_frozen(std::size_t from = 0);

  // p with p.mass and p.frozen filled (mass(i), frozen(i)) for every local and ghost particle.
  const Particles& public_view();
  void drop_view();
  // After hand edits (edited): inv_mass and unit_density from the view's masses and frozen flags (an
  // untouched particle keeps its inverse mass bit for bit), then the view is dropped. Serial only.
  void take_edits();
  std::size_t bytes() const;
};
// What a kernel sees of the state: raw arrays and counts, nothing that allocates (a GPU backend gets the
// same view of device arrays). Indices [0, nlocal) are local particles, [nlocal, n) ghosts.
struct ParticleView {
  std::size_t nlocal = 0, n = 0;
  const double *x, *y, *z, *vx, *vy, *vz, *wx, *wy, *wz, *radius;
  const double* inv_mass;  // State::inv_mass: 0 for frozen particles
  bool unit_density;       // State::unit_density: mass(i) from the radius
  double mass(std::size_t i) const { return state_mass(unit_density, radius[i], inv_mass[i]); }
  double *fx, *fy, *fz, *tx, *ty, *tz;
};
ParticleView view(State& s);

}  // namespace granflow::simulation::engine
