// Refinement and detection paths (issue 17): the centroid option's false detections on a polydisperse
// packing (discs cut by the image border), the disc template's response noise at the image border.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <iostream>
#include <vector>

#include <opencv2/core.hpp>

#include "IndependentImages.hpp"
#include "IndependentTruth.hpp"
#include "granflow/tracking/PeakFinder.hpp"
#include "granflow/tracking/Tracker.hpp"
#include "granflow/tracking/TruthScore.hpp"

using namespace granflow::tracking;
namespace ind = granflow::independent;

namespace {

constexpr double kPpd = 20;
constexpr int kRows = 480, kCols = 512;

}  // namespace

// The independent generator's polydisperse packing (d = 20 px +- 10 %, dark discs,
// bench_tracking_independent's optics), 3 frames at 0.2 px per frame (clean 16-bit and SNR 5 8-bit), tracked
// with the centroid option and the user's settings (20 px per d, diameter_range_px [18, 22]). Discs whose
// centre lies outside the image, or just inside it, show a cap; the cap's centroid lies inside the image with
// a small radius, so it passed the edge_margin test and was a detection 5-6 px from the disc's centre: 13
// (clean) and 17 (SNR 5) false detections in the 3 frames before, all within 5 px of the border, 0 now, with
// every disc inside the image still found.
TEST(CentroidRefinement, DiscsCutByTheBorderMakeNoFalseDetections) {
  for (const double snr : {0.0, 5.0}) {
    ind::Optics o;
    o.look = ind::Look::DarkDisc;
    o.rows = kRows, o.cols = kCols;
    o.psf_sigma = 0.8, o.vignetting = 0.1, o.snr = snr, o.prnu = snr > 0 ? 0.01 : 0;
    o.bit_depth = snr > 0 ? 8 : 16, o.seed = 3;
    const double grey = 1.0 / (snr > 0 ? 255 : 65535);
    ind::DriftSpec drift;
    drift.frames = 3, drift.v_row = 0.2, drift.seed = 11;
    const auto scene = ind::drift_scene(o, ind::Population{}, drift);
    std::vector<cv::Mat> frames;
    for (std::size_t k = 0; k < scene.size(); ++k) {
      cv::Mat f;
      ind::render(scene[k], o, static_cast<std::int64_t>(k)).convertTo(f, CV_32F, grey);
      frames.push_back(f);
    }
    // A laser sheet's defaults (temporal background), as bench_tracking_independent's: without the sheet
    // keys the configuration is an image plane, whose background is spatial by default.
    TrackingConfig cfg = parse_tracking_config(
        "calibration: {px_per_d: 20, tau_seconds: 0.01, frame_interval_tau: 1, sheet_plane: xz, sheet_y: 0, "
        "sheet_thickness: 0.05}\n"
        "particle: {model: dark_disc, diameter_range_px: [18, 22]}\n",
        "test");
    cfg.refine.method = Refinement::Centroid;
    FrameTracker ft(cfg);
    ft.background().prepare(frames);
    ft.set_grey_step(grey);
    TruthScorer scorer(kPpd, kRows, kCols);
    for (std::size_t k = 0; k < frames.size(); ++k)
      scorer.add(static_cast<std::int64_t>(k), ind::to_sheet_truth(scene[k], kPpd), ft.process(frames[k]));
    const TruthScore s = scorer.score();
    std::cout << "[ measured ] centroid, SNR " << snr << ": " << s.detections - s.true_detections
              << " false detections in " << s.frames << " frames, recall " << s.recall() << ", rms "
              << s.rms[0] << " / " << s.rms[1] << " px\n";
    EXPECT_EQ(s.detections - s.true_detections, 0) << "SNR " << snr;
    EXPECT_EQ(s.well_cut_found, s.well_cut) << "SNR " << snr;
  }
}

// The disc template (D = 20 px: reduced by 3, half-width h = 5 reduced px) on white noise, min_fraction 0 so
// that only min_snr decides: BORDER_REFLECT counts the pixels next to the border twice, and the response's
// noise on the outermost reduced row or column is 1.21 times the interior's (PeakFinder.cpp disc_fold). With
// the interior's threshold there, noise maxima above 3.5 sigma were far denser on the outermost reduced rows
// and columns than inside; with the folded template's noise they are about as dense (per reduced pixel).
TEST(DiscTemplate, BorderResponseNoiseIsThatOfTheFoldedTemplate) {
  PeakOptions o;
  o.diameter_px = 20, o.min_fraction = 0, o.min_snr = 3.5;
  double edge = 0, inside = 0, edge_px = 0, inside_px = 0;
  for (unsigned seed = 1; seed <= 30; ++seed) {
    cv::Mat f(480, 512, CV_32F);
    cv::RNG rng(seed);
    rng.fill(f, cv::RNG::NORMAL, 0, 0.02);
    PeakFinder pf(o);
    const std::vector<Peak> peaks = pf.find(f);
    ASSERT_EQ(pf.scale(), 3);
    const int s = pf.scale(), rows = pf.response().rows, cols = pf.response().cols, h = 5;
    for (const Peak& p : peaks) {
      // Reduced pixel (a peak on the outermost row or column has no interpolation across it).
      const int r = static_cast<int>(std::lround((p.row - 0.5 * (s - 1)) / s));
      const int c = static_cast<int>(std::lround((p.col - 0.5 * (s - 1)) / s));
      const int dist = std::min({r, rows - 1 - r, c, cols - 1 - c});
      if (dist == 0) edge += 1;
      if (dist > h + 1) inside += 1;
    }
    edge_px += 2.0 * (rows + cols) - 4;
    inside_px += static_cast<double>(rows - 2 * (h + 2)) * (cols - 2 * (h + 2));
  }
  const double ratio = (edge / edge_px) / (inside / inside_px);
  std::cout << "[ measured ] noise maxima above 3.5 sigma: " << edge << " on the outermost reduced rows and "
            << "columns, " << inside << " inside; density ratio " << ratio << "\n";
  EXPECT_GT(inside, 50);
  EXPECT_LT(ratio, 2.0);
}
