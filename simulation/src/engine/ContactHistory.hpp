// Contact histories that outlive the neighbour list: the pair histories of each local particle keyed by the
// partner's id (what survives a rebuild, a migration, a reorder, a removal and a checkpoint: the list itself
// is rebuilt from positions), and the wall and block histories (hw doubles per particle and body, only with
// a history-carrying law: contact_history_width). The live pair histories are stored in the list
// (NeighborList.hpp).
#pragma once

#include <cstddef>
#include <cstdint>
#include <limits>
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

// A list entry's slot when the contact does not touch: no history is stored for it.
inline constexpr std::uint32_t kNoSlot = std::numeric_limits<std::uint32_t>::max();

// The live per-contact histories of a list's touching contacts, indexed by slot: a list entry that touches
// holds a slot (NeighborList::slot), one that does not holds kNoSlot and costs no history. Every per-contact
// history is `width` doubles a slot (contact_history_width: the tangential spring, 3 doubles, and with a
// rolling model the rolling displacement after it, 6 in all). Slots [0, used) have been handed out since the last compaction, live or released: a contact that
// starts touching takes slot `used` (in the kernel's sequential order, so the assignment is deterministic),
// one that separates releases its slot to nothing until the next compaction. Rebuilds compact (the live
// slots renumbered in list order, capacity exactly the live count); a kernel that would need more slots
// than capacity() stops at the contact that needs one, and the host compacts and grows the pool outside the
// kernel (NeighborList::make_room), then resumes it there (KernelPass, Forces.cpp).
struct ContactSlots {
  std::vector<double> shear;  // width per slot, capacity() slots; empty without a history-carrying law
  std::uint32_t used = 0;
  unsigned width = 3;  // doubles per slot: 3, or 6 with a rolling model

  std::size_t capacity() const { return shear.size() / width; }
  // Renumbers the live slots of `slot` (count entries, kNoSlot for the others) 0, 1, ... in entry order,
  // their histories moved with them, and leaves room for at least `need` more: capacity becomes the live
  // count when `need` is 0 (a rebuild's exact size), else live + max(need, live / 32 + 16) (a 3 % margin: a compaction copies the pool,
  // about 1 % of a step, so a few per rebuild interval cost less than the memory a larger margin holds).
  void compact(std::uint32_t* slot, std::size_t count, std::size_t need);
  std::size_t bytes() const { return shear.capacity() * sizeof(double); }
};

// Keeps (and reorders to) the local particles `order` (old index of each new one), with their histories.
// Ghosts must have been stripped.
void keep_particles(State& s, Histories& h, const std::vector<std::uint32_t>& order, unsigned hw);

}  // namespace granflow::simulation::engine
