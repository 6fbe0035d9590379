// Contact histories that outlive the neighbour list: the pair histories of each local particle keyed by the
// partner's id (what survives a rebuild, a migration, a reorder, a removal and a checkpoint: the list itself
// is rebuilt from positions), and the wall and block histories (3 doubles per particle and body, only with
// a history-carrying tangential law). The live pair histories are stored in the list (NeighborList.hpp).
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "State.hpp"

namespace granflow::simulation::engine {

// The touching contacts of each local particle, seen from it (the shear spring of the pair (i, j) as i's
// list would hold it), keyed by the partner's id.
struct Histories {
  std::vector<std::uint32_t> offset{0};  // CSR over local particles
  std::vector<std::int64_t> partner;
  std::vector<double> shear;  // 3 per entry, only with friction

  std::size_t of(std::size_t i) const { return offset[i + 1] - offset[i]; }
  // Keeps (and reorders to) the particles `order` (old index of each new one).
  Histories select(const std::vector<std::uint32_t>& order, bool friction) const;
  void add_empty(std::size_t n) { offset.insert(offset.end(), n, offset.back()); }
};

// Wall and block contact histories: per body, 3 doubles per local particle (empty without friction).
struct BodyHistories {
  std::vector<std::vector<double>> wall_shear;
  std::vector<std::vector<double>> block_shear;

  // Sized for `nlocal` particles (new entries zero) with friction; nothing otherwise.
  void resize(bool friction, std::size_t walls, std::size_t blocks, std::size_t nlocal);
  // Keeps (and reorders to) the particles `order`.
  void select(const std::vector<std::uint32_t>& order);
  std::size_t bytes() const;
};

// Keeps (and reorders to) the local particles `order` (old index of each new one), with their wall, block and
// pair histories. Ghosts must have been stripped.
void keep_particles(State& s, BodyHistories& bodies, Histories& h, const std::vector<std::uint32_t>& order,
                    bool friction);

}  // namespace granflow::simulation::engine
