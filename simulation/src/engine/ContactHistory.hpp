// Contact histories that outlive the neighbour list: the pair histories of each local particle keyed by the
// partner's id (what survives a rebuild, a migration, a reorder, a removal and a checkpoint: the list itself
// is rebuilt from positions), and the wall and block histories (hw doubles per particle and body, only with
// a history-carrying law: contact_history_width). The live pair histories are stored in the list
// (NeighborList.hpp).
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "State.hpp"

namespace granflow::simulation::engine {

// The touching contacts of each local particle, seen from it (the shear spring of the pair (i, j) as i's
// list would hold it), keyed by the partner's id; and its touching wall and block contacts (with a nonzero
// spring: a zero one is what a new contact starts with), keyed by the body's index (walls first, then
// blocks).
struct Histories {
  std::vector<std::uint32_t> offset{0};  // CSR over local particles
  std::vector<std::int64_t> partner;
  std::vector<double> shear;                  // hw (3 or 6) per entry, only with history
  std::vector<std::uint32_t> body_offset{0};  // CSR over local particles
  std::vector<std::uint32_t> body;
  std::vector<double> body_shear;  // hw per entry (body entries exist only with history)

  // No contacts for n particles.
  static Histories none(std::size_t n);
  std::size_t of(std::size_t i) const { return offset[i + 1] - offset[i]; }
  std::size_t bodies_of(std::size_t i) const { return body_offset[i + 1] - body_offset[i]; }
  bool covers(std::size_t n) const { return offset.size() == n + 1 && body_offset.size() == n + 1; }
  // Keeps (and reorders to) the particles `order` (old index of each new one).
  Histories select(const std::vector<std::uint32_t>& order, unsigned hw) const;
  void add_empty(std::size_t n) {
    offset.insert(offset.end(), n, offset.back());
    body_offset.insert(body_offset.end(), n, body_offset.back());
  }
};

// Keeps (and reorders to) the local particles `order` (old index of each new one), with their histories.
// Ghosts must have been stripped.
void keep_particles(State& s, Histories& h, const std::vector<std::uint32_t>& order, unsigned hw);

}  // namespace granflow::simulation::engine
