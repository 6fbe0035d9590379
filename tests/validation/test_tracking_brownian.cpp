// Diffusion constants of Brownian particles through the whole image pipeline (issue 17: "for Brownian spots:
// D within 3 % of the truth"), on both generators: bright spots from the independent generator, dark discs
// from granflow render, tracked with the colloid configuration of tracking/README.md only (calibration and
// `particle: {model, diameter_px: 11}`). Scene, images and estimators: tests/support/BrownianTracking.hpp;
// the asserted D(m) subtracts the localisation noise by the covariance of successive steps, the same
// estimator on the true positions.
// A reduced case (256 x 256 px, 30 frames, SNR 20); the whole grid is bench_tracking_brownian (the slow
// test slow.tracking_brownian_grid, bench/README.md).
#include <gtest/gtest.h>

#include <iostream>
#include <string>

#include "BrownianTracking.hpp"

namespace bw = granflow::brownian;

namespace {

bw::Result run_case(double phi, double step, bw::Generator g, const std::string& extra = "") {
  SCOPED_TRACE(std::string(bw::to_string(g)) + ", phi " + std::to_string(phi) + ", step " + std::to_string(step));
  bw::Case c;
  c.area_fraction = phi, c.rms_step = step, c.snr = 20, c.frames = 30, c.rows = c.cols = 256;
  const bw::Result r = bw::run(c, g, extra);
  std::cout << "[ measured ] " << bw::to_string(g) << ", phi " << phi << ", rms step " << step << " px"
            << (extra.empty() ? "" : ", " + extra.substr(0, extra.size() - 1)) << ": D / D_truth at lags 1, 2, 5, 10 ";
  for (int k = 0; k < 4; ++k) std::cout << r.D_lag[k] / r.D_truth_lag[k] << (k < 3 ? " " : "");
  std::cout << " (reported sigma subtracted: ";
  for (int k = 0; k < 4; ++k) std::cout << r.D_rep_lag[k] / r.D_truth_plain[k] << (k < 3 ? " " : ")");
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
// displacements: D 5-8 % high on the independent generator's spots (measured: 1.0475-1.0562 at phi 0.05,
// 1.0728-1.0766 at phi 0.3; the same before the default changed to spatial).
TEST(TrackingBrownian, TemporalBackgroundBiasesSlowSpotsHigh) {
  for (double phi : {0.05, 0.3}) {
    const bw::Result r = run_case(phi, 2, bw::Generator::Independent, "background: {method: temporal}\n");
    EXPECT_GT(r.worst(), 0.03) << "phi " << phi;
    EXPECT_GT(r.D_lag[3] / r.D_truth_lag[3], 1.03) << "phi " << phi;
  }
}

// Steps beyond 0.25 diameters (rms 3 px for spots of 11 px): without diffusion_px2 the search range starts at
// 0.5 d (5.5 px), which cuts ~5 % of the steps off (P(|dr| > R) = exp(-R^2 / s^2)) and read D 7-11 % low at
// every lag before the range followed the measured steps (`adapt_search: false` below, the old default;
// measured at phi 0.05, 256 px, 30 frames: D / D_truth 0.8861-0.9310 on the independent spots, 0.8945-0.9388
// on render's discs); with it (the default) D is within 3 %. The laser sheet's flow linking (own-velocity
// predictor, search 0.5 d, penalty 0.35 d) on the same movie is off by more (1.10-1.15 at lags 1 and 10).
TEST(TrackingBrownian, LargeStepsFollowedByTheAdaptiveSearchRange) {
  for (bw::Generator g : {bw::Generator::Independent, bw::Generator::Render}) {
    const bw::Result r = run_case(0.05, 3, g);
    for (int k = 0; k < 4; ++k)
      EXPECT_NEAR(r.D_lag[k] / r.D_truth_lag[k], 1, 0.03) << bw::to_string(g) << ", lag " << bw::kLags[k];
    EXPECT_GT(run_case(0.05, 3, g, "link: {adapt_search: false}\n").worst(), 0.05) << bw::to_string(g);
    EXPECT_GT(run_case(0.05, 3, g, "link: {motion: flow}\n").worst(), 0.05) << bw::to_string(g);
  }
}
