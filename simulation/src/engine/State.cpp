// The engine's particle state (State.hpp): whole-particle moves, the public view and the kernels' plain view.
#include "State.hpp"

namespace granflow::simulation::engine {

std::array<std::vector<double>*, 15> dynamic_arrays(Particles& p) {
  return {&p.x,  &p.y,  &p.z,  &p.vx, &p.vy, &p.vz, &p.wx, &p.wy,
          &p.wz, &p.fx, &p.fy, &p.fz, &p.tx, &p.ty, &p.tz};
}
std::array<const std::vector<double>*, 15> dynamic_arrays(const Particles& p) {
  return {&p.x,  &p.y,  &p.z,  &p.vx, &p.vy, &p.vz, &p.wx, &p.wy,
          &p.wz, &p.fx, &p.fy, &p.fz, &p.tx, &p.ty, &p.tz};
}

void zero_frozen(Particles& p, std::size_t from) {
  for (std::size_t i = from; i < p.size(); ++i)
    if (p.frozen[i]) p.vx[i] = p.vy[i] = p.vz[i] = p.wx[i] = p.wy[i] = p.wz[i] = 0.0;
}

bool unit_density_masses(const Particles& p, std::size_t from) {
  for (std::size_t i = from; i < p.size(); ++i)
    if (!p.frozen[i] && p.mass[i] != unit_sphere_mass(2.0 * p.radius[i])) return false;
  return true;
}

void State::zero_frozen(std::size_t from) {
  for (std::size_t i = from; i < p.size(); ++i)
    if (frozen(i)) p.vx[i] = p.vy[i] = p.vz[i] = p.wx[i] = p.wy[i] = p.wz[i] = 0.0;
}

void State::resize(std::size_t n) {
  drop_view();
  p.id.resize(n), p.radius.resize(n), inv_mass.resize(n);
  for (auto* v : dynamic_arrays(p)) v->resize(n);
}

void State::permute(const std::vector<std::uint32_t>& order) {
  drop_view();
  p.permute(order);
  std::vector<double> im(order.size());
  for (std::size_t k = 0; k < order.size(); ++k) im[k] = inv_mass[order[k]];
  inv_mass.swap(im);
}

void State::append(const Particles& from, std::size_t k) {
  drop_view();
  p.id.push_back(from.id[k]), p.radius.push_back(from.radius[k]);
  inv_mass.push_back(from.frozen[k] ? 0.0 : 1.0 / from.mass[k]);
  auto dst = dynamic_arrays(p);
  const auto src = dynamic_arrays(from);
  for (std::size_t q = 0; q < dst.size(); ++q) dst[q]->push_back((*src[q])[k]);
}

void State::append_to(Particles& to, std::size_t i) const {
  to.id.push_back(p.id[i]), to.radius.push_back(p.radius[i]), to.mass.push_back(mass(i));
  to.frozen.push_back(frozen(i) ? 1 : 0);
  auto dst = dynamic_arrays(to);
  const auto src = dynamic_arrays(p);
  for (std::size_t q = 0; q < dst.size(); ++q) dst[q]->push_back((*src[q])[i]);
}

void State::adopt(Particles given, bool unit) {
  p = std::move(given);
  inv_mass.resize(p.size());
  for (std::size_t i = 0; i < p.size(); ++i) inv_mass[i] = p.frozen[i] ? 0.0 : 1.0 / p.mass[i];
  unit_density = unit;
  edited = false;
  drop_view();
}

const Particles& State::public_view() {
  const std::size_t n = p.size();
  if (p.mass.size() != n || p.frozen.size() != n) {
    p.mass.resize(n), p.frozen.resize(n);
    for (std::size_t i = 0; i < n; ++i) p.mass[i] = mass(i), p.frozen[i] = frozen(i) ? 1 : 0;
  }
  return p;
}

void State::drop_view() {
  if (p.mass.capacity() == 0 && p.frozen.capacity() == 0) return;
  std::vector<double>().swap(p.mass);
  std::vector<std::uint8_t>().swap(p.frozen);
}

void State::take_edits() {
  if (edited && p.mass.size() == p.size() && p.frozen.size() == p.size()) {
    // The view held mass(i) = unit_sphere_mass(2 r) (unit density: 1 / that is inv_mass) or 1 / inv_mass:
    // an unchanged mass keeps its inverse bit for bit.
    for (std::size_t i = 0; i < p.size(); ++i)
      if (p.frozen[i])
        inv_mass[i] = 0.0;
      else if (!(inv_mass[i] != 0.0 && p.mass[i] == 1.0 / inv_mass[i]))
        inv_mass[i] = 1.0 / p.mass[i];
    unit_density = unit_density_masses(p);
  }
  edited = false;
  drop_view();
}

std::size_t State::bytes() const {
  auto b = [](const auto& v) { return v.capacity() * sizeof(v[0]); };
  // p.mass and p.frozen: 0 but while the public view is out
  std::size_t total = b(p.id) + b(p.radius) + b(inv_mass) + b(p.mass) + b(p.frozen);
  for (const auto* v : dynamic_arrays(p)) total += b(*v);
  return total;
}

ParticleView view(State& s) {
  Particles& p = s.p;
  ParticleView v;
  v.nlocal = s.nlocal, v.n = p.size();
  v.x = p.x.data(), v.y = p.y.data(), v.z = p.z.data();
  v.vx = p.vx.data(), v.vy = p.vy.data(), v.vz = p.vz.data();
  v.wx = p.wx.data(), v.wy = p.wy.data(), v.wz = p.wz.data();
  v.radius = p.radius.data();
  v.inv_mass = s.inv_mass.data(), v.unit_density = s.unit_density;
  v.fx = p.fx.data(), v.fy = p.fy.data(), v.fz = p.fz.data();
  v.tx = p.tx.data(), v.ty = p.ty.data(), v.tz = p.tz.data();
  return v;
}

}  // namespace granflow::simulation::engine
