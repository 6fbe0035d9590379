// One force evaluation of the whole system: clears forces, runs the pair, wall and block kernels
// (ForceKernels.hpp) with the contact model the configuration selects, and adds gravity.
#pragma once

#include <cstddef>

#include "BodyList.hpp"
#include "Domain.hpp"
#include "NeighborList.hpp"
#include "State.hpp"
#include "granflow/simulation/Engine.hpp"

namespace granflow::simulation::engine {

// Returns twice the touching contacts this rank sees (ForceKernels.hpp). `update_history` false on the
// set-up evaluation (as LAMMPS's setupflag). With a newton list (NeighborList::newton) collective: the
// ghosts' pair forces go back to their owners after the pair loop (Domain::reverse_forces).
std::size_t compute_forces(const EngineConfig& c, State& s, NeighborList& list, BodyList& bodies,
                           Domain& domain, bool update_history);

}  // namespace granflow::simulation::engine
