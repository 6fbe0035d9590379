// The dense packing the DEM benchmarks step (bench_dem_kernels, bench_walls): face-centred cubic, (100) layers
// stacked along x (square layers of unit spheres 1 d apart, alternate layers shifted by half a diameter, 0.707 d
// apart), touching exactly, in a 14 d x 10 d cross-section (0 < y < 14, 0 < z < 10), n spheres, the height
// growing with n. Each benchmark then loads it by gravity inside its walls.
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>

#include "granflow/simulation/Particles.hpp"

namespace granflow::bench {

inline simulation::Particles fcc_column(std::size_t n) {
  simulation::Particles p;
  std::int64_t id = 1;
  for (int k = 0; p.size() < n; ++k) {
    const double off = 0.5 * (k % 2), x = 0.5 + std::sqrt(0.5) * k;
    for (double y = 0.5 + off; y <= 13.5 + 1e-9 && p.size() < n; y += 1.0)
      for (double z = 0.5 + off; z <= 9.5 + 1e-9 && p.size() < n; z += 1.0) p.add(id++, x, y, z, 1.0);
  }
  return p;
}

}  // namespace granflow::bench
