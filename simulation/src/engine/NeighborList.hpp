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
// build), stored as 16-bit fixed-point numbers: they only feed the test "some particle moved more than
// skin / 2", which is made conservative against their rounding, so a rebuild is never later than with the
// exact positions (6 bytes a particle instead of 24 as doubles or 12 as floats).
//
// The quantum q is the smallest power of two with skin / q <= kSpanQuanta = 31744 (so q < skin / 15872). A
// coordinate x (d) is kept as r mod 2^16 with r = round(x / q) (x / q exact: q is a power of two), hence
//   |x_ref - q r| <= q / 2 per coordinate, and the stored point is within slack = sqrt(3) q / 2 of x_ref.
// The test reads a coordinate x back as D = d - 2^16 round(d / 2^16), d = x / q - (r mod 2^16), which is
// x / q - r exactly up to the rounding of d (<= 2^-53 |d| <= es = 2^-53 (max_i |r_i| + 2^17) + 2^-1074),
// provided |x / q - r| < 2^15 - 1 (wrap-safety). That holds at every check: the last check passed, so the
// particle was within skin / 2 + slack of x_ref, and one step moves it at most kMaxStepOverSkin skin (the
// per-step limit check_drift enforces: a larger step stops the run), so |x / q - r| <= (1/2 +
// kMaxStepOverSkin) skin / q + 1 <= 31745 (static_assert in NeighborList.cpp). By the triangle inequality
// |x - x_ref| <= q |D| + q sqrt(3) (1/2 + es), so the test "|D|^2 > lim^2" with
//   lim = (skin / 2q) (1 - 2^-40) - sqrt(3) (1/2 + es)          (in quanta)
// fires whenever a particle moved more than skin / 2 (the 2^-40 relative margin covers the double rounding
// of |D|^2 and of lim^2, a few 2^-53). It may fire earlier than the exact test by at most 2 slack = sqrt(3) q
// of motion (< 1.1e-4 skin). Where |x / q| would exceed 2^50 (beyond ~10^10 d for skin 0.2 d; also for a
// non-finite coordinate) the positions are kept as doubles instead (the threshold is skin / 2, as ever).
// Which of the two, r mod 2^16 and the threshold are functions of the positions given to set() through r
// only: a checkpoint stores positions() (q r exactly, or the doubles) and set() on those gives back the same
// reference and threshold, so a resumed run rebuilds at the same steps.
//
// The per-particle test is skipped while a bound on every particle's motion since set() shows that it would
// come out false (exceeded_after): the sum over the steps of the largest step of any particle (the drift's
// worst_s2), each inflated by its rounding (below), against skip = q (lim - sqrt(3) (1/2 + es)) (1 - 2^-40):
// a particle that moved T <= skip reads back |D| <= T / q + sqrt(3) (1/2 + es) <= lim (1 - 2^-40), which the
// test cannot find beyond lim. A skipped test is one that would have said no: the rebuild steps are those
// of the test on every step. The bound starts at 0 only where set() was given the current positions.
class RebuildReference {
 public:
  // The largest motion (in skins) of a particle in one step that check_drift lets a run go on with.
  static constexpr double kMaxStepOverSkin = 0.5;
  // skin / q is at most this many quanta (and more than half of it).
  static constexpr double kSpanQuanta = 31744;

  // With `here`, (x, y, z) are the particles' current positions: the motion bound starts at 0 (else it is
  // unknown, and every check tests every particle until the next set()).
  void set(const double* x, const double* y, const double* z, std::size_t n, double skin, bool here = false);
  // Some particle i < n moved more than skin / 2 (the skin given to set()) from its reference position;
  // (x, y, z) within the step limit of the last check (above).
  bool exceeded(const double* x, const double* y, const double* z, std::size_t n) const;
  // exceeded() after a step whose largest squared displacement of a particle was `worst_s2` (d^2, the
  // drift's), skipped while the motion bound shows it false (above).
  bool exceeded_after(double worst_s2, const double* x, const double* y, const double* z, std::size_t n);
  // The bound (d) on any particle's motion since set(), and the bound below which the test is skipped.
  double moved_bound() const { return moved_; }
  double skip_bound() const { return skip_; }
  std::size_t size() const { return wide_ ? xd_.size() : xq_.size(); }
  // The stored reference positions (d) of particles 0..n-1: q r, exact, recovered from the 16 bits and the
  // current positions (x, y, z), each within the step limit of the last check as for exceeded() (or the
  // doubles kept).
  void positions(const double* x, const double* y, const double* z, std::size_t n, double* rx, double* ry,
                 double* rz) const;
  // The stored reference point is at most this far (d) from the exact position given to set() (0 when kept
  // as doubles).
  double slack() const { return slack_; }
  // The quantum q (d); 0 when kept as doubles.
  double quantum() const { return wide_ ? 0.0 : q_; }
  bool wide() const { return wide_; }
  std::size_t bytes() const;

 private:
  std::vector<std::uint16_t> xq_, yq_, zq_;  // r mod 2^16
  std::vector<double> xd_, yd_, zd_;         // only where 16 bits would not do
  double q_ = 1, inv_q_ = 1;                 // the quantum (d) and 1 / q, powers of two
  double slack_ = 0, lim2_ = 0;              // lim2_: the squared threshold (quanta^2, or d^2 when wide)
  double moved_ = 0, skip_ = -1;             // the motion bound and where it stops skipping (d)
  double step_err_ = 0;                      // bound (d) on the rounding of x + s a step, here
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
  RebuildReference reference;       // positions of local particles at the last build (16-bit fixed point)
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
    reference.set(s.p.x.data(), s.p.y.data(), s.p.z.data(), s.nlocal, skin, true);
  }
  // Some local particle moved more than skin / 2 (set_reference's skin) since the reference positions, after
  // a step whose largest squared displacement was `worst_s2` (Drift).
  bool needs_rebuild(const State& s, double worst_s2) {
    return reference.exceeded_after(worst_s2, s.p.x.data(), s.p.y.data(), s.p.z.data(), s.nlocal);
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
