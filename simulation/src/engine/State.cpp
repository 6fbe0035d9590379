// The engine's particle state (State.hpp): whole-particle moves and the kernels' plain view.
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

void resize_particles(Particles& p, std::size_t n) {
  p.id.resize(n), p.radius.resize(n), p.mass.resize(n), p.frozen.resize(n);
  for (auto* v : dynamic_arrays(p)) v->resize(n);
}

void append_particle(Particles& to, const Particles& from, std::size_t i) {
  to.id.push_back(from.id[i]), to.radius.push_back(from.radius[i]), to.mass.push_back(from.mass[i]);
  to.frozen.push_back(from.frozen[i]);
  auto dst = dynamic_arrays(to);
  const auto src = dynamic_arrays(from);
  for (std::size_t k = 0; k < dst.size(); ++k) dst[k]->push_back((*src[k])[i]);
}

void zero_frozen(Particles& p, std::size_t from) {
  for (std::size_t i = from; i < p.size(); ++i)
    if (p.frozen[i]) p.vx[i] = p.vy[i] = p.vz[i] = p.wx[i] = p.wy[i] = p.wz[i] = 0.0;
}

void State::refresh_inverse_masses() {
  inv_mass.resize(p.size());
  for (std::size_t i = 0; i < p.size(); ++i) inv_mass[i] = p.frozen[i] ? 0.0 : 1.0 / p.mass[i];
}

std::size_t State::bytes() const {
  auto b = [](const auto& v) { return v.capacity() * sizeof(v[0]); };
  std::size_t total = b(p.id) + b(p.frozen) + b(p.radius) + b(p.mass) + b(inv_mass);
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
  v.radius = p.radius.data(), v.mass = p.mass.data(), v.frozen = p.frozen.data();
  v.inv_mass = s.inv_mass.data();
  v.fx = p.fx.data(), v.fy = p.fy.data(), v.fz = p.fz.data();
  v.tx = p.tx.data(), v.ty = p.ty.data(), v.tz = p.tz.data();
  return v;
}

}  // namespace granflow::simulation::engine
