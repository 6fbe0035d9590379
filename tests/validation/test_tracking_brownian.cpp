// Diffusion constants of Brownian particles through the whole image pipeline (issue 17: "for Brownian spots:
// D within 3 % of the truth"), on both generators: bright spots from the independent generator, dark discs
// from granflow render, tracked with the colloid configuration of tracking/README.md only (calibration and
// `particle: {model, diameter_px: 11}`). Scene, images and estimators: tests/support/BrownianTracking.hpp.
// A reduced case (256 x 256 px, 30 frames, SNR 20); the whole grid is bench_tracking_brownian (the slow
// test slow.tracking_brownian_grid, bench/README.md).
#include <gtest/gtest.h>

#include <iostream>
#include <string>

#include "BrownianTracking.hpp"

namespace bw = granflow::brownian;

namespace {

bw::Result run_case(double phi, double step, bw::Generator g, const std::string& extra = "") {
  bw::Case c;
  c.area_fraction = phi, c.rms_step = step, c.snr = 20, c.frames = 30, c.rows = c.cols = 256;
  const bw::Result r = bw::run(c, g, extra);
  std::cout << "[ measured ] " << bw::to_string(g) << ", phi " << phi << ", rms step " << step << " px"
            << (extra.empty() ? "" : ", " + extra.substr(0, extra.size() - 1)) << ": D / D_truth at lags 1, 2, 5, 10 ";
  for (int k = 0; k < 4; ++k) std::cout << r.D_lag[k] / r.D_truth_lag[k] << (k < 3 ? " " : "");
  std::cout << "; slope " << r.D_slope / r.D_truth_slope << "; sigma " << r.sigma << " px; "
            << r.truth_pairs_lag1 << " true pairs at lag 1, " << r.pairs_lag1 << " linked\n";
  return r;
}

}  // namespace

// The default configuration: D within 3 % of the truth's at every lag, dilute and at phi 0.3 (where the
// truth's own D(1) is 17 % below the free D: collisions), on both generators.
TEST(TrackingBrownian, DiffusionConstantWithinThreePercentOnBothGenerators) {
  for (bw::Generator g : {bw::Generator::Independent, bw::Generator::Render})
    for (double phi : {0.05, 0.3}) {
      const bw::Result r = run_case(phi, 2, g);
      EXPECT_GT(r.pairs_lag1, 0.9 * static_cast<double>(r.truth_pairs_lag1));
      for (int k = 0; k < 4; ++k)
        EXPECT_NEAR(r.D_lag[k] / r.D_truth_lag[k], 1, 0.03)
            << bw::to_string(g) << ", phi " << phi << ", lag " << bw::kLags[k];
    }
}

// The check sees a biased pipeline. A temporal background (the laser sheet's default, and the colloids'
// before) keeps a faint copy of each slowly diffusing spot at its mean position and magnifies the
// displacements: D 5-8 % high on the independent generator's spots (measured before the default changed:
// 1.0478-1.0561 at phi 0.05, 1.0726-1.0758 at phi 0.3).
TEST(TrackingBrownian, TemporalBackgroundBiasesSlowSpotsHigh) {
  for (double phi : {0.05, 0.3}) {
    const bw::Result r = run_case(phi, 2, bw::Generator::Independent, "background: {method: temporal}\n");
    EXPECT_GT(r.worst(), 0.03) << "phi " << phi;
    EXPECT_GT(r.D_lag[3] / r.D_truth_lag[3], 1.03) << "phi " << phi;
  }
}
