// Engine::Impl: the parts the engine is composed of (State, Domain, NeighborList, BodyList) and the
// counters of a run. It holds no physics: the forces are in Forces.cpp / ForceKernels.hpp, the time stepping
// in Integrator.cpp, the checks in Safeguards.cpp, the energies in Diagnostics.cpp, the checkpoint in
// EngineCheckpoint.cpp. Private to the library (Engine.cpp and EngineCheckpoint.cpp).
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <unordered_set>
#include <vector>

#include "BodyList.hpp"
#include "ContactHistory.hpp"
#include "Domain.hpp"
#include "Integrator.hpp"
#include "NeighborList.hpp"
#include "Safeguards.hpp"
#include "State.hpp"
#include "granflow/simulation/Engine.hpp"

namespace granflow::simulation {

struct Engine::Impl {
  EngineConfig c;
  // doubles of history per contact (contact_history_width): 0, 3 (the tangential spring: mu > 0 and k_t > 0
  // for the paper's laws), 6 (and the rolling displacement: contact.rolling)
  unsigned hw = 0;
  engine::State s;
  engine::Domain domain;
  engine::NeighborList list;
  engine::BodyList bodies;  // the sparse wall and block contacts

  double t = 0;
  std::int64_t steps = 0;
  bool set_up = false, dirty = true;
  std::size_t rebuilds = 0, reorders = 0;
  EngineTimings timings;
  std::size_t contacts2 = 0;          // twice the touching contacts this rank sees
  OverlapReport overlap0;             // the initial state's deepest overlap
  std::vector<std::string> warnings;  // not yet taken
  bool impact_warned = false;         // one impact warning per engine
  bool bodies_clear = false;  // Safeguards.hpp: no centre can reach a wall or block before the rebuild
  // The largest radius over every rank's particles (the ghost cutoff 2 r_max + skin), kept exact where the
  // particles change, each a point where every rank knows it without a reduction at rebuilds: set-up and
  // restore (every rank holds every particle), add_particles (every rank passes the same ones),
  // remove_below_x (reduced with the removal's own reduction).
  double rmax = 0;

  engine::Histories collect_histories() const {
    engine::Histories h = list.collect(s, hw);
    bodies.collect(s.nlocal, hw, h);
    return h;
  }
  // A neighbour rebuild: (rebalance,) migrate, (reorder,) ghosts, list; displacements measured from here.
  void rebuild() { rebuild_with(collect_histories()); }
  void rebuild_with(engine::Histories h);
  // After a restore: ghosts and list from the current positions without counting a rebuild
  // (EngineCheckpoint).
  void restore_build(const engine::Histories& h, bool keep_reference);
  // Newton on across ranks for this run (several ranks, the half list).
  bool newton() const { return c.domain.newton && domain.parallel(); }
  // Forces of the current state; with newton on the ghosts' parts sent back to their owners (collective).
  void compute_forces(bool update_history);
  // The flags of the step whose drift is `drift` (just made): 1 rebuild due, 2 error (its message into
  // `error`), 4 stop requested, 8 impact check due. Local, not collective.
  int step_flags(const engine::Drift& drift, const std::function<bool()>& stop, std::string& error);
  void check_overlaps(const std::unordered_set<std::int64_t>* only, const char* source);
};

}  // namespace granflow::simulation
