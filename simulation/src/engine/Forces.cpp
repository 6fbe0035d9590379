// One force evaluation of the whole system (Forces.hpp): the kernels instantiated with the run's contact
// model (contact/ContactTable.hpp); pairs through the half list's kernel (an AVX-512F or AVX2 one for the laws
// that have one where the CPU has it: PairKernelSimd.hpp, kSimdPairLaw) or the full list's
// (FullListKernels.hpp), whichever list was built (EngineConfig::neighbor_list); with newton on across ranks
// the ghosts' pair forces sent back to their owners (Domain::reverse_forces).
#include "Forces.hpp"

#include "ForceKernels.hpp"
#include "FullListKernels.hpp"
#include "PairKernelSimd.hpp"
#include "granflow/simulation/contact/ContactTable.hpp"

namespace granflow::simulation::engine {

// F = -m g along -x (g in units of g: 1 for the paper), m = State::mass, a frozen particle's too (its force is
// not integrated, but reported). With unit-density masses m = unit_sphere_mass(2 r), the double the
// particle was given, from the radius (no mass array: State.hpp); the AVX2 clone does the same operations
// four at a time.
GRANFLOW_HOT_LOOP void gravity_forces(const ParticleView& v, double g) {
  if (g == 0.0) return;
  if (v.unit_density)
    for (std::size_t i = 0; i < v.nlocal; ++i) v.fx[i] -= unit_sphere_mass(2.0 * v.radius[i]) * g;
  else
    for (std::size_t i = 0; i < v.nlocal; ++i) v.fx[i] -= v.mass(i) * g;
}

namespace {

template <class Model>
std::size_t all_forces(const Model& model, const EngineConfig& c, State& s, NeighborList& list,
                       BodyList& bodies, Domain& domain, bool update_history) {
  const ParticleView v = view(s);
  clear_forces(v);
  // Pairs in passes: a pass stops at a new contact the spring pool has no slot for; room is made here,
  // outside the kernel, and the next pass resumes at that entry (KernelPass).
  std::size_t touching2 = 0;
  for (KernelPass from;;) {
    KernelPass pass = list.full ? pair_forces_full(model, v, list.view(), c.dt, update_history, from)
                                : pair_forces_dispatch(model, v, list.view(), c.dt, update_history, from);
    touching2 += pass.touching2;
    if (pass.row >= s.nlocal) break;
    list.make_room();
    from = pass;
    from.touching2 = 0;
  }
  // Newton on: the ghosts' pair forces to their owners now, before walls, blocks and gravity, so that every
  // particle sums its pair forces first as without newton (two pair forces sum the same in either order: the
  // 1-rank trajectory to the last bit wherever no particle has three pair contacts or more).
  if (list.newton) domain.reverse_forces(s);
  const std::size_t nw = c.walls.size();
  for (std::size_t w = 0; w < nw; ++w)
    touching2 += wall_forces(model, v, c.walls[w], bodies.view(w), c.dt, update_history);
  for (std::size_t b = 0; b < c.blocks.size(); ++b)
    touching2 += block_forces(model, v, c.blocks[b], bodies.view(nw + b), c.dt, update_history);
  gravity_forces(v, c.gravity);
  return touching2;
}

}  // namespace

std::size_t compute_forces(const EngineConfig& c, State& s, NeighborList& list, BodyList& bodies,
                           Domain& domain, bool update_history) {
  return with_contact_model(
      c, [&](const auto& model) { return all_forces(model, c, s, list, bodies, domain, update_history); });
}

}  // namespace granflow::simulation::engine
