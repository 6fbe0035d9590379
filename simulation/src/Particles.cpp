#include "granflow/simulation/Particles.hpp"

namespace granflow::simulation {

namespace {
template <class T>
void apply(std::vector<T>& v, const std::vector<std::uint32_t>& order, std::vector<T>& tmp) {
  if (v.empty() && !order.empty()) return;  // an array not kept (mass, frozen in the engine's state)
  tmp.resize(order.size());
  for (std::size_t k = 0; k < order.size(); ++k) tmp[k] = v[order[k]];
  v.swap(tmp);
}
}  // namespace

void Particles::permute(const std::vector<std::uint32_t>& order) {
  std::vector<double> td;
  std::vector<std::int64_t> ti;
  std::vector<std::uint8_t> tu;
  apply(id, order, ti);
  for (auto* v : {&x, &y, &z, &vx, &vy, &vz, &wx, &wy, &wz, &fx, &fy, &fz, &tx, &ty, &tz, &radius, &mass})
    apply(*v, order, td);
  apply(frozen, order, tu);
}

}  // namespace granflow::simulation
