// The engine's particle state: the particles (structure of arrays, Particles.hpp) with this rank's own
// particles first ([0, nlocal)) and ghost copies of other ranks' particles after them, the helpers every part
// uses to move whole particles around (resize, append, the 15 dynamic arrays in their fixed order), and the
// plain view (pointers + counts) the kernels read and write. Units: d, m, tau (Particles.hpp).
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

void resize_particles(Particles& p, std::size_t n);
// Appends particle i of `from` to `to` (every array).
void append_particle(Particles& to, const Particles& from, std::size_t i);
// Frozen particles are held fixed: no velocity, no spin (whatever the input gave them), from index `from` on.
void zero_frozen(Particles& p, std::size_t from = 0);

struct State {
  Particles p;             // local particles [0, nlocal), then ghosts
  std::size_t nlocal = 0;  // particles this rank owns
  // 1/m (1/m) of every local and ghost particle, 0 for a frozen one (held fixed): the pair loop's
  // m_eff = 1 / (1/m_i + 1/m_j) and the integrator's kicks take frozen particles without a branch. Masses
  // are constant, so it is refreshed only where particles change: at every neighbour rebuild (after the
  // ghosts), after a restore, and when a run starts on particles changed by hand (invalidate()).
  std::vector<double> inv_mass;

  void strip_ghosts() { resize_particles(p, nlocal); }
  void refresh_inverse_masses();
  std::size_t bytes() const;
};

// What a kernel sees of the state: raw arrays and counts, nothing that allocates (a GPU backend gets the
// same view of device arrays). Indices [0, nlocal) are local particles, [nlocal, n) ghosts.
struct ParticleView {
  std::size_t nlocal = 0, n = 0;
  const double *x, *y, *z, *vx, *vy, *vz, *wx, *wy, *wz, *radius, *mass;
  const double* inv_mass;  // State::inv_mass: 0 for frozen particles
  const std::uint8_t* frozen;
  double *fx, *fy, *fz, *tx, *ty, *tz;
};
ParticleView view(State& s);

}  // namespace granflow::simulation::engine
