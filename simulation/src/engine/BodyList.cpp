// The sparse list of wall and block contacts (BodyList.hpp).
#include "BodyList.hpp"

#include <algorithm>

namespace granflow::simulation::engine {

void BodyList::build(const State& s, const EngineConfig& c, const Histories& h, double skin, bool history) {
  const Particles& p = s.p;
  const std::size_t n = s.nlocal, nw = c.walls.size(), nb = c.blocks.size();
  offset.assign(1, 0);
  particle.clear();
  for (std::size_t k = 0; k < nw + nb; ++k) {
    for (std::size_t i = 0; i < n; ++i) {
      if (p.frozen[i]) continue;
      const double reach = p.radius[i] + skin;
      bool near;
      if (k < nw) {
        near = wall_distance(c.walls[k], p.x[i], p.y[i], p.z[i]) <= reach;
      } else {
        near = block_distance_squared(c.blocks[k - nw], p.x[i], p.y[i], p.z[i]) <= reach * reach;
      }
      if (near) particle.push_back(static_cast<std::uint32_t>(i));
    }
    offset.push_back(static_cast<std::uint32_t>(particle.size()));
  }
  shear.assign(history ? 3 * particle.size() : 0, 0.0);
  if (!history || !h.covers(n) || h.body.empty()) return;
  for (std::size_t k = 0; k < nw + nb; ++k)
    for (std::uint32_t e = offset[k]; e < offset[k + 1]; ++e) {
      const std::uint32_t i = particle[e];
      for (std::uint32_t q = h.body_offset[i]; q < h.body_offset[i + 1]; ++q)
        if (h.body[q] == k) {
          for (int a = 0; a < 3; ++a) shear[3 * e + a] = h.body_shear[3 * q + a];
          break;
        }
    }
}

void BodyList::collect(std::size_t nlocal, bool history, Histories& h) const {
  h.body_offset.assign(nlocal + 1, 0);
  h.body.clear(), h.body_shear.clear();
  if (!history) return;
  auto carried = [&](std::uint32_t e) {
    return shear[3 * e] != 0.0 || shear[3 * e + 1] != 0.0 || shear[3 * e + 2] != 0.0;
  };
  for (std::uint32_t e = 0; e < particle.size(); ++e)
    if (carried(e) && particle[e] < nlocal) ++h.body_offset[particle[e] + 1];
  for (std::size_t i = 0; i < nlocal; ++i) h.body_offset[i + 1] += h.body_offset[i];
  h.body.resize(h.body_offset[nlocal]);
  h.body_shear.resize(3 * h.body_offset[nlocal]);
  std::vector<std::uint32_t> fill(h.body_offset.begin(), h.body_offset.end() - 1);
  for (std::size_t k = 0; k + 1 < offset.size(); ++k)  // bodies in order: each particle's entries by body
    for (std::uint32_t e = offset[k]; e < offset[k + 1]; ++e) {
      if (!carried(e) || particle[e] >= nlocal) continue;
      const std::uint32_t q = fill[particle[e]]++;
      h.body[q] = static_cast<std::uint32_t>(k);
      for (int a = 0; a < 3; ++a) h.body_shear[3 * q + a] = shear[3 * e + a];
    }
}

std::size_t BodyList::bytes() const {
  return offset.capacity() * sizeof(std::uint32_t) + particle.capacity() * sizeof(std::uint32_t) +
         shear.capacity() * sizeof(double);
}

}  // namespace granflow::simulation::engine
