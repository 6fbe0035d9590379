// Contact histories keyed by partner id and body index (ContactHistory.hpp).
#include "ContactHistory.hpp"

#include <algorithm>
#include <stdexcept>

namespace granflow::simulation::engine {

Histories Histories::none(std::size_t n) {
  Histories h;
  h.offset.assign(n + 1, 0);
  h.body_offset.assign(n + 1, 0);
  return h;
}

Histories Histories::select(const std::vector<std::uint32_t>& order, unsigned hw) const {
  Histories h;
  h.offset.reserve(order.size() + 1);
  h.body_offset.reserve(order.size() + 1);
  for (std::uint32_t o : order) {
    for (std::uint32_t e = offset[o]; e < offset[o + 1]; ++e) {
      h.partner.push_back(partner[e]);
      if (hw) h.shear.insert(h.shear.end(), &shear[hw * e], &shear[hw * e] + hw);
    }
    h.offset.push_back(static_cast<std::uint32_t>(h.partner.size()));
    for (std::uint32_t e = body_offset[o]; e < body_offset[o + 1]; ++e) {
      h.body.push_back(body[e]);
      h.body_shear.insert(h.body_shear.end(), &body_shear[hw * e], &body_shear[hw * e] + hw);
    }
    h.body_offset.push_back(static_cast<std::uint32_t>(h.body.size()));
  }
  return h;
}

namespace {
// The live slots of `slot` renumbered 0, 1, ... in entry order, each slot's doubles (W, or w where W is 0)
// moved from `from` to `to`; returns the live count. W a compile-time constant for the widths the tables use
// (3, 6), so that the copy is a few moves per contact rather than a loop (30 % fewer instructions per
// compaction in bench_dem_kernels' BM_Step/4096: callgrind, bench/README.md "5 walls against none").
template <unsigned W>
std::uint32_t move_live(unsigned w, const double* __restrict from, double* __restrict to,
                        std::uint32_t* __restrict slot, std::size_t count) {
  const std::size_t width = W ? W : w;
  std::uint32_t k = 0;
  for (std::size_t e = 0; e < count; ++e) {
    const std::uint32_t s = slot[e];
    if (s == kNoSlot) continue;
    for (std::size_t q = 0; q < width; ++q) to[width * k + q] = from[width * s + q];
    slot[e] = k++;
  }
  return k;
}
}  // namespace

void ContactSlots::compact(std::uint32_t* slot, std::size_t count, std::size_t need) {
  std::size_t live = 0;
  for (std::size_t e = 0; e < count; ++e) live += slot[e] != kNoSlot;
  const std::size_t cap = need == 0 ? live : live + std::max(need, live / 32 + 16);
  if (cap > kNoSlot) throw std::length_error("ContactSlots: more than 2^32 - 1 touching contacts on one rank");
  std::vector<double> moved(std::size_t{width} * cap, 0.0);
  const double* from = shear.data();
  const std::uint32_t k = width == 3   ? move_live<3>(3, from, moved.data(), slot, count)
                          : width == 6 ? move_live<6>(6, from, moved.data(), slot, count)
                                       : move_live<0>(width, from, moved.data(), slot, count);
  shear.swap(moved);
  used = k;
}

void keep_particles(State& s, Histories& h, const std::vector<std::uint32_t>& order, unsigned hw) {
  s.permute(order);
  h = h.select(order, hw);
  s.nlocal = order.size();
}

}  // namespace granflow::simulation::engine
