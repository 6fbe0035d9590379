// What the MPI engine tests compare: every rank's local particles gathered on every rank, matched by id, and
// the largest difference in position (d) and velocity/spin (d/tau) between two such states.
#pragma once

#include <gtest/gtest.h>
#include <mpi.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <map>
#include <vector>

#include "granflow/simulation/Engine.hpp"

namespace granflow::test {

inline int world_rank() {
  int r = 0;
  MPI_Comm_rank(MPI_COMM_WORLD, &r);
  return r;
}
inline int world_size() {
  int s = 1;
  MPI_Comm_size(MPI_COMM_WORLD, &s);
  return s;
}

using State = std::map<std::int64_t, std::array<double, 9>>;

// Every rank's local particles, on every rank, as id -> (x, y, z, vx, vy, vz, wx, wy, wz). A serial engine
// (ranks() == 1) gives its own particles without communicating.
inline State gather_state(const simulation::Engine& e) {
  const simulation::Particles& p = e.particles();
  std::vector<double> mine;
  for (std::size_t i = 0; i < e.local_count(); ++i)
    mine.insert(mine.end(), {static_cast<double>(p.id[i]), p.x[i], p.y[i], p.z[i], p.vx[i], p.vy[i], p.vz[i],
                             p.wx[i], p.wy[i], p.wz[i]});
  std::vector<double> all = mine;
  if (e.ranks() > 1) {
    int n = static_cast<int>(mine.size());
    std::vector<int> counts(static_cast<std::size_t>(world_size())), displ(counts.size());
    MPI_Allgather(&n, 1, MPI_INT, counts.data(), 1, MPI_INT, MPI_COMM_WORLD);
    int total = 0;
    for (std::size_t r = 0; r < counts.size(); ++r) displ[r] = total, total += counts[r];
    all.resize(static_cast<std::size_t>(total));
    MPI_Allgatherv(mine.data(), n, MPI_DOUBLE, all.data(), counts.data(), displ.data(), MPI_DOUBLE,
                   MPI_COMM_WORLD);
  }
  State out;
  for (std::size_t k = 0; k + 10 <= all.size(); k += 10) {
    std::array<double, 9> v;
    std::copy(all.begin() + static_cast<std::ptrdiff_t>(k) + 1,
              all.begin() + static_cast<std::ptrdiff_t>(k) + 10, v.begin());
    EXPECT_TRUE(out.emplace(static_cast<std::int64_t>(all[k]), v).second) << "particle on two ranks";
  }
  return out;
}

struct Difference {
  double position = 0, velocity = 0;  // largest |a - b| over particles and components (d, d/tau)
  bool same_ids = true;
};
inline Difference compare(const State& a, const State& b) {
  Difference d;
  if (a.size() != b.size()) d.same_ids = false;
  for (const auto& [id, va] : a) {
    auto it = b.find(id);
    if (it == b.end()) {
      d.same_ids = false;
      continue;
    }
    for (int k = 0; k < 3; ++k) d.position = std::max(d.position, std::fabs(va[k] - it->second[k]));
    for (int k = 3; k < 9; ++k) d.velocity = std::max(d.velocity, std::fabs(va[k] - it->second[k]));
  }
  return d;
}

}  // namespace granflow::test
