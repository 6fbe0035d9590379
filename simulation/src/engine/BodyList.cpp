// The sparse list of wall and block contacts (BodyList.hpp).
#include "BodyList.hpp"

#include <algorithm>

namespace granflow::simulation::engine {

void BodyList::build(const State& s, const EngineConfig& c, const Histories& h, double skin, unsigned width) {
  hw = width;
  const Particles& p = s.p;
  const std::size_t n = s.nlocal, nw = c.walls.size(), nb = c.blocks.size();
  offset.assign(1, 0);
  particle.clear();
  const double* __restrict im = s.inv_mass.data();  // 0: frozen (held fixed, no wall or block contacts)
  const double* __restrict R = p.radius.data();
  // One pass per body over the local particles, the moving ones within reach (distance to the body <= r_i +
  // skin) in ascending index; the wall's axis and side chosen once per wall, not per particle.
  for (std::size_t k = 0; k < nw; ++k) {
    const PlaneWall& w = c.walls[k];
    const double* __restrict q = w.axis == 0 ? p.x.data() : w.axis == 1 ? p.y.data() : p.z.data();
    const double sign = w.particles_above ? 1.0 : -1.0, at = w.position;
    for (std::size_t i = 0; i < n;
         ++i)  // wall_distance as sign (q - at): the same double (fl(a-b) = -fl(b-a))
      if (sign * (q[i] - at) <= R[i] + skin && im[i] != 0.0) particle.push_back(static_cast<std::uint32_t>(i));
    offset.push_back(static_cast<std::uint32_t>(particle.size()));
  }
  for (std::size_t k = 0; k < nb; ++k) {
    const Block& b = c.blocks[k];
    for (std::size_t i = 0; i < n; ++i) {
      const double reach = R[i] + skin;
      if (block_distance_squared(b, p.x[i], p.y[i], p.z[i]) <= reach * reach && im[i] != 0.0)
        particle.push_back(static_cast<std::uint32_t>(i));
    }
    offset.push_back(static_cast<std::uint32_t>(particle.size()));
  }
  // What the list holds between rebuilds is exactly its entries (bytes() counts capacity): the growth slack
  // of push_back, and what a larger list of an earlier build left, given back.
  particle.shrink_to_fit();
  offset.shrink_to_fit();
  shear.assign(hw * particle.size(), 0.0);
  shear.shrink_to_fit();
  if (!hw || !h.covers(n) || h.body.empty()) return;
  for (std::size_t k = 0; k < nw + nb; ++k)
    for (std::uint32_t e = offset[k]; e < offset[k + 1]; ++e) {
      const std::uint32_t i = particle[e];
      for (std::uint32_t q = h.body_offset[i]; q < h.body_offset[i + 1]; ++q)
        if (h.body[q] == k) {
          for (unsigned a = 0; a < hw; ++a) shear[hw * e + a] = h.body_shear[hw * q + a];
          break;
        }
    }
}

void BodyList::collect(std::size_t nlocal, unsigned width, Histories& h) const {
  const unsigned hw = width;
  h.body_offset.assign(nlocal + 1, 0);
  h.body.clear(), h.body_shear.clear();
  if (!hw) return;
  auto carried = [&](std::uint32_t e) {
    for (unsigned a = 0; a < hw; ++a)
      if (shear[hw * e + a] != 0.0) return true;
    return false;
  };
  for (std::uint32_t e = 0; e < particle.size(); ++e)
    if (carried(e) && particle[e] < nlocal) ++h.body_offset[particle[e] + 1];
  for (std::size_t i = 0; i < nlocal; ++i) h.body_offset[i + 1] += h.body_offset[i];
  h.body.resize(h.body_offset[nlocal]);
  h.body_shear.resize(hw * h.body_offset[nlocal]);
  std::vector<std::uint32_t> fill(h.body_offset.begin(), h.body_offset.end() - 1);
  for (std::size_t k = 0; k + 1 < offset.size(); ++k)  // bodies in order: each particle's entries by body
    for (std::uint32_t e = offset[k]; e < offset[k + 1]; ++e) {
      if (!carried(e) || particle[e] >= nlocal) continue;
      const std::uint32_t q = fill[particle[e]]++;
      h.body[q] = static_cast<std::uint32_t>(k);
      for (unsigned a = 0; a < hw; ++a) h.body_shear[hw * q + a] = shear[hw * e + a];
    }
}

std::size_t BodyList::bytes() const {
  return offset.capacity() * sizeof(std::uint32_t) + particle.capacity() * sizeof(std::uint32_t) +
         shear.capacity() * sizeof(double);
}

}  // namespace granflow::simulation::engine
