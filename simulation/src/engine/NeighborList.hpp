// The neighbour list with the live contact histories: a half Verlet list over the local particles (pairs
// within r_i + r_j + skin, binned in cells of at least the largest cutoff), or on request a full one (every
// partner of every local particle, EngineConfig::NeighborListKind::Full), CSR, each particle's partners
// sorted by partner id (so the order forces are summed in does not depend on where ghosts are stored), with
// per entry a slot (kNoSlot when the pair does not touch) into the per-contact histories of the touching
// contacts (ContactSlots: the 3-component shear spring, and with a rolling model the 3-component rolling
// displacement after it, 6 doubles a slot). Also the reference positions the rebuild criterion measures
// displacements from, and the cell sort that reorders particles.
#pragma once

#include <cstddef>
#include <cstdint>
#include <utility>
#include <vector>

#include "ContactHistory.hpp"
#include "State.hpp"

namespace granflow::simulation::engine {

// The positions the rebuild criterion measures displacements from (those of the local particles at the last
// build), stored as floats: they only feed the test "some particle moved more than skin / 2", which is made
// conservative against their rounding, so a rebuild is never later than with the exact positions (12 bytes a
// particle instead of 24). Rounding to nearest float: |x - fl(x)| <= 2^-24 |fl(x)| for a normal float and
// <= 2^-150 for a subnormal or zero one, so the stored point is within
//   slack = 2^-24 max_i (|fx_i| + |fy_i| + |fz_i|) + 2^-147
// (1-norm >= 2-norm) of the exact one, and |x - x_ref| <= |x - fl(x_ref)| + slack: the test moves the
// threshold from skin / 2 to skin / 2 - slack, less a further 2^-40 skin / 2 that covers the double rounding
// of the test's own arithmetic (a few 2^-53 relative). Where coordinates are so large that slack would exceed
// skin / 16 (|x| ~ 10^5 d for skin 0.2 d) or do not fit a float, the positions are kept as doubles instead
// (and the threshold is skin / 2, as ever). Which of the two, and the floats, are a function of the positions
// given to set(): a checkpoint stores position(i) (a float widened exactly, or the double) and set() on those
// gives back the same floats, slack and threshold, so a resumed run rebuilds at the same steps.
class RebuildReference {
 public:
  void set(const double* x, const double* y, const double* z, std::size_t n, double skin);
  // Some particle i < n moved more than skin / 2 (the skin given to set()) from its reference position.
  bool exceeded(const double* x, const double* y, const double* z, std::size_t n) const;
  std::size_t size() const { return wide_ ? xd_.size() : xf_.size(); }
  // The stored reference position of particle i (d): what the test measures from.
  double x(std::size_t i) const { return wide_ ? xd_[i] : double{xf_[i]}; }
  double y(std::size_t i) const { return wide_ ? yd_[i] : double{yf_[i]}; }
  double z(std::size_t i) const { return wide_ ? zd_[i] : double{zf_[i]}; }
  // At most this far (d) from the exact positions given to set() (0 when kept as doubles).
  double slack() const { return slack_; }
  bool wide() const { return wide_; }
  // f(x, y, z) on the stored arrays (const float* or, where floats would not do, const double*).
  template <class F>
  decltype(auto) visit(F&& f) const {
    return wide_ ? f(xd_.data(), yd_.data(), zd_.data()) : f(xf_.data(), yf_.data(), zf_.data());
  }
  std::size_t bytes() const;

 private:
  std::vector<float> xf_, yf_, zf_;
  std::vector<double> xd_, yd_, zd_;  // only where floats would not do
  double slack_ = 0, lim2_ = 0;       // lim2_: the squared threshold
  bool wide_ = false;
};

// What the pair kernel reads of the list (plain arrays).
struct PairListView {
  const std::uint32_t* offset;  // nlocal + 1
  const std::uint32_t* j;
  std::uint32_t* slot;     // per entry: kNoSlot, or the touching contact's slot (0 without history: no pool)
  double* shear;           // hw (3 or 6) per slot; nullptr without history
  std::uint32_t* used;     // ContactSlots::used: slots handed out
  std::uint32_t capacity;  // slots shear holds
  bool newton;             // the half list holds a pair with a ghost only on one rank (DomainConfig::newton)
};

class NeighborList {
 public:
  // Half list: partners j > i among local particles, every ghost partner (j >= nlocal). Full list: every
  // partner j != i, local or ghost; the pair (i, j) of two local particles is in both rows, each entry with
  // the spring as its row's particle sees it (j's is minus i's). A partner's id is s.p.id[j]: ghost slots keep
  // their particles from one rebuild to the next (Domain::forward_ghosts moves only positions and
  // velocities), so the list stores no ids.
  bool full = false;
  // Half list with newton on across ranks: a ghost partner is listed only when its id is larger than the
  // local particle's (the owner of the smaller id computes the pair, DomainConfig::newton).
  bool newton = false;
  std::vector<std::uint32_t> offset, j;
  std::vector<std::uint32_t> slot;  // per entry: kNoSlot when not touching (ContactHistory.hpp)
  ContactSlots springs;             // the touching contacts' histories (hw per slot), only with history
  RebuildReference reference;  // positions of local particles at the last build (rounded to float)
  // Over local and ghost particles at the last build: bounds for the impact trigger (Safeguards.hpp).
  double rmin_seen = 0.5, mmax_seen = 0;

  bool built(std::size_t nlocal) const { return offset.size() == nlocal + 1; }

  // The list (half, or full with `full_list`) from the current local and ghost positions, with each touching
  // contact's history found by partner id in `h`; with `newton` (half list) ghost partners of smaller id are
  // left out, and a local pair's history held only by its second particle (a pair that was across ranks,
  // whose history lived with the smaller id) is found there (the spring negated).
  void build(const State& s, const Histories& h, double skin, unsigned hw, bool full_list = false,
             bool newton = false);
  // Every touching contact of the current list (the pair part of a Histories; its body part empty), entered
  // for i as stored and, when j is local too, for j with the spring seen from j (negated: del = x_j - x_i; a
  // full list holds that entry itself). A pair with a ghost is entered for the local side only; the owner of
  // the ghost holds its own (identical, mirrored) copy.
  Histories collect(const State& s, unsigned hw) const;
  // Displacements are measured from the current local positions.
  void set_reference(const State& s, double skin) {
    reference.set(s.p.x.data(), s.p.y.data(), s.p.z.data(), s.nlocal, skin);
  }
  // Some local particle moved more than skin / 2 (set_reference's skin) since the reference positions.
  bool needs_rebuild(const State& s) const {
    return reference.exceeded(s.p.x.data(), s.p.y.data(), s.p.z.data(), s.nlocal);
  }
  PairListView view() {
    return {offset.data(), j.data(), slot.data(), springs.shear.empty() ? nullptr : springs.shear.data(),
            &springs.used, static_cast<std::uint32_t>(springs.capacity()), newton};
  }
  // The touching contact of entry e: its history (springs.width doubles: the spring, then a rolling
  // displacement), or nullptr when it does not touch or without history.
  const double* spring(std::size_t e) const {
    return slot[e] == kNoSlot || springs.shear.empty() ? nullptr
                                                       : &springs.shear[std::size_t{springs.width} * slot[e]];
  }
  // Before a pair kernel resumes (KernelPass): the pool compacted and grown (ContactSlots::compact).
  void make_room() { springs.compact(slot.data(), slot.size(), 1); }
  std::size_t bytes() const;

 private:
  // Cell binning scratch, held only during a build (given back at its end).
  std::vector<std::uint32_t> cell_start_, cell_items_, cell_of_;
  std::vector<std::pair<std::int64_t, std::uint32_t>> scratch_pairs_;
};

// The order that sorts the local particles by the cell (of 2 r_max + skin, x-major) they are in, stable:
// neighbours close in memory.
std::vector<std::uint32_t> cell_order(const State& s, double skin);

}  // namespace granflow::simulation::engine
