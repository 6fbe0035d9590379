// Contact histories keyed by partner id, and wall/block histories (ContactHistory.hpp).
#include "ContactHistory.hpp"

namespace granflow::simulation::engine {

Histories Histories::select(const std::vector<std::uint32_t>& order, bool friction) const {
  Histories h;
  h.offset.reserve(order.size() + 1);
  for (std::uint32_t o : order) {
    for (std::uint32_t e = offset[o]; e < offset[o + 1]; ++e) {
      h.partner.push_back(partner[e]);
      if (friction) h.shear.insert(h.shear.end(), {shear[3 * e], shear[3 * e + 1], shear[3 * e + 2]});
    }
    h.offset.push_back(static_cast<std::uint32_t>(h.partner.size()));
  }
  return h;
}

void BodyHistories::resize(bool friction, std::size_t walls, std::size_t blocks, std::size_t nlocal) {
  if (!friction) return;
  wall_shear.resize(walls);
  block_shear.resize(blocks);
  for (auto* set : {&wall_shear, &block_shear})
    for (auto& ws : *set) ws.resize(3 * nlocal, 0.0);
}

void BodyHistories::select(const std::vector<std::uint32_t>& order) {
  for (auto* set : {&wall_shear, &block_shear})
    for (auto& ws : *set) {
      std::vector<double> tmp(3 * order.size());
      for (std::size_t k = 0; k < order.size(); ++k)
        for (int q = 0; q < 3; ++q) tmp[3 * k + q] = ws[3 * order[k] + q];
      ws.swap(tmp);
    }
}

std::size_t BodyHistories::bytes() const {
  std::size_t b = 0;
  for (const auto& w : wall_shear) b += w.capacity() * sizeof(double);
  for (const auto& w : block_shear) b += w.capacity() * sizeof(double);
  return b;
}

void keep_particles(State& s, BodyHistories& bodies, Histories& h, const std::vector<std::uint32_t>& order,
                    bool friction) {
  s.p.permute(order);
  bodies.select(order);
  h = h.select(order, friction);
  s.nlocal = order.size();
}

}  // namespace granflow::simulation::engine
