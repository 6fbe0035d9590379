// Wall and block contacts from a sparse list built at neighbour rebuilds: per body (the walls in
// configuration order, then the blocks), the local moving particles whose centre was within r_i + skin of it
// at the build, in ascending index, each with its live tangential spring (3 doubles, only with a
// history-carrying contact model). A particle not in the list cannot reach the body before the next rebuild
// (it moves at most skin / 2 from its reference position before one is triggered), so a scene pays for its
// walls only with the particles near them, and keeps springs only there. Frozen particles do not touch bodies
// and are never in it.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "ContactHistory.hpp"
#include "State.hpp"
#include "granflow/simulation/Engine.hpp"

namespace granflow::simulation::engine {

// What the wall and block kernels read of one body's entries (plain arrays).
struct BodyListView {
  const std::uint32_t* particle;
  std::size_t count;
  double* shear;  // hw (3 or 6) per entry; nullptr without history
};

class BodyList {
 public:
  std::vector<std::uint32_t> offset{0};  // per body: entries [offset[k], offset[k + 1])
  std::vector<std::uint32_t> particle;
  std::vector<double> shear;  // hw per entry (contact_history_width: 3 or 6), only with history
  unsigned hw = 0;

  // The list from the current local positions, with the springs of `h`'s body entries.
  void build(const State& s, const EngineConfig& c, const Histories& h, double skin, unsigned hw);
  // Adds the entries with a nonzero spring to `h`'s body part (which must cover the local particles and be
  // empty): what a rebuild, a migration or a checkpoint carries over.
  void collect(std::size_t nlocal, unsigned hw, Histories& h) const;
  std::size_t bodies() const { return offset.size() - 1; }
  BodyListView view(std::size_t k) {
    return {particle.data() + offset[k], offset[k + 1] - offset[k],
            shear.empty() ? nullptr : shear.data() + std::size_t{hw} * offset[k]};
  }
  std::size_t bytes() const;
};

}  // namespace granflow::simulation::engine
