#include "granflow/simulation/Packing.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <random>
#include <vector>

#include "granflow/schema/Error.hpp"

namespace granflow::simulation {

namespace {

// Cell grid over a box for overlap tests of spheres no larger than `dmax`.
struct InsertionGrid {
  Box box;
  double cell;
  int n[3];
  std::vector<std::vector<std::uint32_t>> cells;
  std::vector<double> x, y, z, r;

  // Cells of at least `dmax` (the overlap search looks two cells out), and no more than `max_cells`: a huge,
  // sparsely filled region gets coarser cells instead of an allocation of volume / dmax^3 cells (a
  // 1e6^3 d region would ask for 1e18). The cell size changes only the speed, never the result.
  InsertionGrid(const Box& b, double dmax, double max_cells) : box(b), cell(dmax) {
    auto cells_along = [&](int a, double c) {
      return std::max(
          1.0, std::floor((b.hi[static_cast<std::size_t>(a)] - b.lo[static_cast<std::size_t>(a)]) / c));
    };
    while (cells_along(0, cell) * cells_along(1, cell) * cells_along(2, cell) > max_cells) cell *= 1.26;
    for (int a = 0; a < 3; ++a) n[a] = static_cast<int>(cells_along(a, cell));
    cells.resize(static_cast<std::size_t>(n[0]) * n[1] * n[2]);
  }
  int index(double v, int a) const {
    return std::clamp(static_cast<int>(std::floor((v - box.lo[static_cast<std::size_t>(a)]) / cell)), 0,
                      n[a] - 1);
  }
  std::size_t at(int a, int b, int c) const { return (static_cast<std::size_t>(a) * n[1] + b) * n[2] + c; }
  // Spheres up to `reach` outside the box still count (they may overlap spheres inside).
  void add(double px, double py, double pz, double pr) {
    x.push_back(px), y.push_back(py), z.push_back(pz), r.push_back(pr);
    cells[at(index(px, 0), index(py, 1), index(pz, 2))].push_back(static_cast<std::uint32_t>(x.size() - 1));
  }
  bool free(double px, double py, double pz, double pr) const {
    const int ia = index(px, 0), ib = index(py, 1), ic = index(pz, 2);
    // Existing spheres up to 1.5 d_max away may reach the candidate: search two cells out.
    for (int a = std::max(ia - 2, 0); a <= std::min(ia + 2, n[0] - 1); ++a)
      for (int b = std::max(ib - 2, 0); b <= std::min(ib + 2, n[1] - 1); ++b)
        for (int k = std::max(ic - 2, 0); k <= std::min(ic + 2, n[2] - 1); ++k)
          for (std::uint32_t j : cells[at(a, b, k)]) {
            const double dx = px - x[j], dy = py - y[j], dz = pz - z[j], s = pr + r[j];
            if (dx * dx + dy * dy + dz * dz < s * s) return false;
          }
    return true;
  }
};

void check_diameters(double dmin, double dmax) {
  if (!(dmin > 0) || !(dmin <= dmax))
    throw InputError("random packing", "diameter", fmt::format("[{}, {}]", dmin, dmax), "0 < min <= max (d)");
}

// One random centre for a sphere of diameter d inside the box (at least a radius from its faces).
void random_centre(const Box& box, double d, std::mt19937_64& rng, double c[3]) {
  std::uniform_real_distribution<double> u01(0, 1);
  for (int a = 0; a < 3; ++a) {
    const auto A = static_cast<std::size_t>(a);
    c[a] = box.lo[A] + 0.5 * d + (box.hi[A] - box.lo[A] - d) * u01(rng);
  }
}

}  // namespace

double random_capacity(const Box& box, double dmax) {
  double volume = 1;  // of the centres' box: a radius in from every face
  for (int a = 0; a < 3; ++a) {
    const double side = box.hi[static_cast<std::size_t>(a)] - box.lo[static_cast<std::size_t>(a)] - dmax;
    if (!(side > 0)) return 0;  // a side not wider than one sphere (before: two such sides gave volume > 0)
    volume *= side;
  }
  return std::floor(kRandomInsertionFraction * volume / (std::numbers::pi / 6 * dmax * dmax * dmax));
}

Particles random_packing(const Box& box, std::size_t count, double dmin, double dmax, std::uint64_t seed) {
  check_diameters(dmin, dmax);
  const double capacity = random_capacity(box, dmax);
  const double fraction = capacity > 0 ? kRandomInsertionFraction * static_cast<double>(count) / capacity
                                       : std::numeric_limits<double>::infinity();
  if (static_cast<double>(count) > capacity)
    throw InputError("random packing", "count",
                     fmt::format("{} spheres in the region (packing fraction {:.2f})", count, fraction),
                     "at most a packing fraction of 0.35 for random insertion: enlarge the region");
  std::mt19937_64 rng(seed);
  Particles none;
  Particles p = random_insert(box, count, dmin, dmax, rng, none, 1, 1000);
  if (p.size() < count)
    throw InputError("random packing", "count", fmt::format("only {} of {} spheres fit", p.size(), count),
                     "fewer spheres or a larger region");
  return p;
}

Particles random_insert(const Box& box, std::size_t count, double dmin, double dmax, std::mt19937_64& rng,
                        const Particles& existing, std::int64_t first_id, std::size_t tries_per_sphere) {
  check_diameters(dmin, dmax);
  std::uniform_real_distribution<double> du(dmin, dmax);
  InsertionGrid grid(box, dmax,
                     std::max(double(1 << 20), 4.0 * static_cast<double>(count + existing.size())));
  double rmax_existing = 0;
  for (double r : existing.radius) rmax_existing = std::max(rmax_existing, r);
  const double reach = rmax_existing;
  for (std::size_t i = 0; i < existing.size(); ++i) {
    const double px = existing.x[i], py = existing.y[i], pz = existing.z[i];
    if (px < box.lo[0] - reach || px > box.hi[0] + reach || py < box.lo[1] - reach ||
        py > box.hi[1] + reach || pz < box.lo[2] - reach || pz > box.hi[2] + reach)
      continue;
    grid.add(px, py, pz, existing.radius[i]);
  }
  Particles out;
  for (std::size_t k = 0; k < count; ++k) {
    const double d = dmin == dmax ? dmin : du(rng);
    bool placed = false;
    for (std::size_t t = 0; t < tries_per_sphere && !placed; ++t) {
      double c[3];
      random_centre(box, d, rng, c);
      if (!grid.free(c[0], c[1], c[2], 0.5 * d)) continue;
      grid.add(c[0], c[1], c[2], 0.5 * d);
      out.add(first_id + static_cast<std::int64_t>(out.size()), c[0], c[1], c[2], d);
      placed = true;
    }
    if (!placed) break;
  }
  return out;
}

double settle(Engine& engine, double ke_per_particle, double max_time) {
  const double t_end = engine.time() + max_time;
  double ke = 0;
  do {
    engine.run(1000);
    const auto e = engine.energies();
    ke = (e.translational + e.rotational) /
         static_cast<double>(std::max<std::size_t>(engine.global_count(), 1));
  } while (ke > ke_per_particle && engine.time() < t_end);
  return ke;
}

}  // namespace granflow::simulation
