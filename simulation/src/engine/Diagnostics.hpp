// What the engine reports about itself without changing anything: the energies (kinetic, rotational,
// gravitational, elastic in the contacts' springs) and the wall-clock timers of run()'s phases.
#pragma once

#include <chrono>

#include "BodyList.hpp"
#include "Domain.hpp"
#include "NeighborList.hpp"
#include "State.hpp"
#include "granflow/simulation/Engine.hpp"

namespace granflow::simulation::engine {

// Energies in m g d, summed over all ranks (collective).
Energies energies(const State& s, const NeighborList& list, const BodyList& bodies, const EngineConfig& c,
                  const Domain& domain);

// Seconds since the last lap, for EngineTimings.
class PhaseClock {
 public:
  PhaseClock() : t0_(std::chrono::steady_clock::now()) {}
  double lap() {
    const auto t1 = std::chrono::steady_clock::now();
    const double s = std::chrono::duration<double>(t1 - t0_).count();
    t0_ = t1;
    return s;
  }

 private:
  std::chrono::steady_clock::time_point t0_;
};

}  // namespace granflow::simulation::engine
