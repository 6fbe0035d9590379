#include "granflow/simulation/Packing.hpp"

#include <algorithm>
#include <cmath>
#include <fmt/format.h>
#include <numbers>
#include <random>
#include <vector>

#include "granflow/schema/Error.hpp"

namespace granflow::simulation {

Particles random_packing(const Box& box, std::size_t count, double dmin, double dmax, std::uint64_t seed) {
  if (!(dmin > 0) || !(dmin <= dmax))
    throw InputError("random packing", "diameter", fmt::format("[{}, {}]", dmin, dmax), "0 < min <= max (d)");
  double volume = 1;
  for (int a = 0; a < 3; ++a) volume *= box.hi[static_cast<std::size_t>(a)] - box.lo[static_cast<std::size_t>(a)] - dmax;
  const double fraction = static_cast<double>(count) * std::numbers::pi / 6 * dmax * dmax * dmax / std::max(volume, 1e-300);
  if (!(volume > 0) || fraction > 0.35)
    throw InputError("random packing", "count", fmt::format("{} spheres in the region (packing fraction {:.2f})", count, fraction),
                     "at most a packing fraction of 0.35 for random insertion: enlarge the region");
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u01(0, 1), du(dmin, dmax);
  const double cell = dmax;
  int n[3];
  for (int a = 0; a < 3; ++a)
    n[a] = std::max(1, static_cast<int>((box.hi[static_cast<std::size_t>(a)] - box.lo[static_cast<std::size_t>(a)]) / cell));
  std::vector<std::vector<std::uint32_t>> cells(static_cast<std::size_t>(n[0]) * n[1] * n[2]);
  auto index = [&](double v, int a) {
    const auto k = static_cast<int>((v - box.lo[static_cast<std::size_t>(a)]) / cell);
    return std::clamp(k, 0, n[a] - 1);
  };
  Particles p;
  const std::size_t max_tries = 1000 * count + 1000;
  std::size_t tries = 0;
  while (p.size() < count) {
    if (++tries > max_tries)
      throw InputError("random packing", "count", fmt::format("only {} of {} spheres fit after {} tries", p.size(), count, tries),
                       "fewer spheres or a larger region");
    const double d = dmin == dmax ? dmin : du(rng), r = 0.5 * d;
    double c[3];
    for (int a = 0; a < 3; ++a) {
      const auto A = static_cast<std::size_t>(a);
      c[a] = box.lo[A] + r + (box.hi[A] - box.lo[A] - d) * u01(rng);
    }
    const int ia = index(c[0], 0), ib = index(c[1], 1), ic = index(c[2], 2);
    bool free = true;
    for (int a = std::max(ia - 1, 0); free && a <= std::min(ia + 1, n[0] - 1); ++a)
      for (int b = std::max(ib - 1, 0); free && b <= std::min(ib + 1, n[1] - 1); ++b)
        for (int k = std::max(ic - 1, 0); free && k <= std::min(ic + 1, n[2] - 1); ++k)
          for (std::uint32_t j : cells[(static_cast<std::size_t>(a) * n[1] + b) * n[2] + k]) {
            const double dx = c[0] - p.x[j], dy = c[1] - p.y[j], dz = c[2] - p.z[j], s = r + p.radius[j];
            if (dx * dx + dy * dy + dz * dz < s * s) {
              free = false;
              break;
            }
          }
    if (!free) continue;
    cells[(static_cast<std::size_t>(ia) * n[1] + ib) * n[2] + ic].push_back(static_cast<std::uint32_t>(p.size()));
    p.add(static_cast<std::int64_t>(p.size() + 1), c[0], c[1], c[2], d);
  }
  return p;
}

double settle(Engine& engine, double ke_per_particle, double max_time) {
  const double t_end = engine.time() + max_time;
  double ke = 0;
  do {
    engine.run(1000);
    const auto e = engine.energies();
    ke = (e.translational + e.rotational) / static_cast<double>(std::max<std::size_t>(engine.particles().size(), 1));
  } while (ke > ke_per_particle && engine.time() < t_end);
  return ke;
}

}  // namespace granflow::simulation
