// A settled random packing next to a flat wall is layered: the number density of centres n(y) peaks at
// y = 0.5 d (spheres touching the wall), dips, and peaks again near y ~ 1.4 d (paper Fig. 4: layers of
// centres next to a boundary). The packing is made by random sequential insertion, so no layering is put in
// by hand.
#include <gtest/gtest.h>

#include <cstdio>
#include <numeric>

#include "granflow/simulation/Packing.hpp"

using namespace granflow;
using namespace granflow::simulation;

TEST(PackingLayers, DensityPeaksAtHalfADiameterFromTheWall) {
  Box region{{0.0, 0.0, 0.0}, {22.0, 10.0, 8.0}};
  Particles p = random_packing(region, 500, 1.0, 1.0, 42);
  // The RSI input has no layering: few centres near y = 0.5 compared with the bulk.
  EngineConfig cfg;
  cfg.contact.mu = 0.3;
  cfg.walls = {PlaneWall{0, 0, true}, PlaneWall{1, 0, true}, PlaneWall{1, 10, false}, PlaneWall{2, 0, true},
               PlaneWall{2, 8, false}};
  Engine e(std::move(p), cfg);
  const double ke = settle(e, 1e-5, 30.0);
  std::printf("settled after %.1f tau, kinetic energy per particle %.2g m g d\n", e.time(), ke);
  EXPECT_LT(ke, 1e-5);
  // n(y) with 0.05 d bins over the bottom part (well inside the packing), both walls y = 0 and y = 10 folded.
  const double bin = 0.05;
  std::vector<double> n(40, 0.0);  // y in [0, 2)
  const auto& q = e.particles();
  double top = 0;
  for (double x : q.x) top = std::max(top, x);
  for (std::size_t i = 0; i < q.size(); ++i) {
    if (q.x[i] > top - 1.5) continue;  // not the free surface
    for (double y : {q.y[i], 10.0 - q.y[i]}) {
      const auto k = static_cast<std::size_t>(y / bin);
      if (k < n.size()) n[k] += 1;
    }
  }
  const auto peak1 = static_cast<std::size_t>(std::max_element(n.begin(), n.begin() + 20) - n.begin());
  const double y1 = (static_cast<double>(peak1) + 0.5) * bin;
  const auto dip = static_cast<std::size_t>(std::min_element(n.begin() + 12, n.begin() + 22) - n.begin());
  const auto peak2 = static_cast<std::size_t>(std::max_element(n.begin() + 22, n.begin() + 36) - n.begin());
  const double mean = std::accumulate(n.begin() + 10, n.begin() + 40, 0.0) / 30;
  std::printf(
      "n(y): first peak %.3f d (%.0f), dip %.3f d (%.0f), second peak %.3f d (%.0f), mean beyond 0.5 d "
      "%.1f\n",
      y1, n[peak1], (dip + 0.5) * bin, n[dip], (peak2 + 0.5) * bin, n[peak2], mean);
  EXPECT_NEAR(y1, 0.5, 0.05);
  EXPECT_GT(n[peak1], 3 * mean);      // a sharp wall layer
  EXPECT_LT(n[dip], 0.5 * n[peak2]);  // a depleted gap, then a second layer
  EXPECT_GT((peak2 + 0.5) * bin, 1.2);
  EXPECT_LT((peak2 + 0.5) * bin, 1.6);
}
