// A slow, obviously correct reference of the DEM step (docs/architecture.md): every pair tested every step (O(N^2)),
// contact histories in a map keyed by the pair of ids, the same contact law (ContactLaw.hpp), walls, blocks
// and integrator sequence (and restriction region) as Engine but none of its machinery (no neighbour list, no
// skin, no cells). Tests hold Engine against it. Like Engine, it refuses a centre behind a wall or inside a
// block at construction (InputError), throws RuntimeFailure when one gets there, and holds frozen particles
// at zero velocity. It also runs the law Engine does not have yet, Hertz-Mindlin from material constants
// (NormalLaw::HertzMaterial, contact/HertzMindlinMaterial.hpp), refusing constants outside its ranges.
#pragma once

#include <array>
#include <map>
#include <utility>

#include "granflow/simulation/Engine.hpp"

namespace granflow::simulation {

class ReferenceEngine {
 public:
  ReferenceEngine(Particles particles, EngineConfig config);
  void run(std::int64_t n);
  const Particles& particles() const { return p_; }
  double time() const { return static_cast<double>(steps_) * c_.dt; }

 private:
  void forces(bool update_history);
  Particles p_;
  EngineConfig c_;
  std::int64_t steps_ = 0;
  bool set_up_ = false;
  std::map<std::pair<std::int64_t, std::int64_t>, std::array<double, 3>> pair_shear_;
  // (wall, particle id); blocks follow the walls: (walls + block, particle id)
  std::map<std::pair<std::size_t, std::int64_t>, std::array<double, 3>> wall_shear_;
};

}  // namespace granflow::simulation
