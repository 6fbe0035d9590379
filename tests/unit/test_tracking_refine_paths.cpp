// Refinement and detection paths (issue 17): the centroid option's false detections on a polydisperse
// packing (discs cut by the image border), the disc template's response noise at the image border.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iostream>
#include <vector>

#include <opencv2/core.hpp>

#include "IndependentImages.hpp"
#include "IndependentTruth.hpp"
#include "TestSupport.hpp"
#include "granflow/schema/TrajectoryReader.hpp"
#include "granflow/tracking/PeakFinder.hpp"
#include "granflow/tracking/Tracker.hpp"
#include "granflow/tracking/TruthScore.hpp"

using namespace granflow::tracking;
namespace ind = granflow::independent;

namespace {

constexpr double kPpd = 20;
constexpr int kRows = 480, kCols = 512;

// The scene's frames imaged by the independent generator, in [0, 1] (grey: one grey level).
std::vector<cv::Mat> render_frames(const std::vector<ind::Truth>& scene, const ind::Optics& o, double grey) {
  std::vector<cv::Mat> frames;
  for (std::size_t k = 0; k < scene.size(); ++k) {
    cv::Mat f;
    ind::render(scene[k], o, static_cast<std::int64_t>(k)).convertTo(f, CV_32F, grey);
    frames.push_back(f);
  }
  return frames;
}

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
    const std::vector<cv::Mat> frames = render_frames(scene, o, grey);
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

// Warm start (RefineOptions::warm_start, Refiner.hpp "Warm start"): the independent generator's packing at
// SNR 20 (8-bit), drifting 0.2 and 8 px per frame down the rows, tracked with the user's settings twice, with
// each fit started from the previous frame's (the default) and from the centroids (warm_start false). The
// first frame is the same either way (nothing to start from: single-image tracking is unchanged); after it
// nearly every detection starts warm at both drifts (the drift is estimated per frame, so 8 px per frame is
// followed), the least-squares fits per frame fall (measured 0.57x and 0.61x), and the accuracy stays: RMS,
// recall and precision as the cold start's. In a shear flow the one drift per frame is wrong at the sides:
// the fits that move from their start by more than their noise are refitted with their neighbours, so the
// accuracy stays there too (without that rule, and with the drift left out, the RMS at 0.2 px per frame rose
// from 0.0242 to 0.0265 px).
TEST(WarmStart, FewerFitsSameAccuracyAtSlowAndFastDrift) {
  ind::Optics o;
  o.look = ind::Look::DarkDisc;
  o.rows = kRows, o.cols = kCols;
  o.psf_sigma = 0.8, o.vignetting = 0.1, o.snr = 20, o.prnu = 0.01, o.bit_depth = 8, o.seed = 5;
  const double grey = 1.0 / 255;
  // Uniform drift at 0.2 and 8 px per frame, and a shear flow (0.2 px per frame in the middle, -0.3 to +0.7
  // across the columns: one drift per frame is up to 0.5 px wrong at the sides).
  struct Flow {
    double v, shear;
  };
  for (const Flow fl : {Flow{0.2, 0}, Flow{8, 0}, Flow{0.2, 0.002}}) {
    const double v = fl.v;
    ind::DriftSpec drift;
    drift.frames = 8, drift.v_row = v, drift.shear = fl.shear, drift.seed = 13;
    const auto scene = ind::drift_scene(o, ind::Population{}, drift);
    const std::vector<cv::Mat> frames = render_frames(scene, o, grey);
    struct Run {
      TruthScore score;
      std::vector<Detections> det;
      RefineTimes times;  // frames after the first
    };
    auto run = [&](bool warm) {
      TrackingConfig cfg = parse_tracking_config(
          "calibration: {px_per_d: 20, tau_seconds: 0.01, frame_interval_tau: 1}\n"
          "particle: {model: dark_disc, diameter_range_px: [18, 22]}\n",
          "test");
      cfg.refine.warm_start = warm;
      FrameTracker ft(cfg);
      ft.background().prepare(frames);
      ft.set_grey_step(grey);
      TruthScorer scorer(kPpd, kRows, kCols);
      Run r;
      for (std::size_t k = 0; k < frames.size(); ++k) {
        ft.refiner().set_profiling(k > 0);
        r.det.push_back(ft.process(frames[k]));
        scorer.add(static_cast<std::int64_t>(k), ind::to_sheet_truth(scene[k], kPpd), r.det.back());
      }
      r.score = scorer.score();
      r.times = ft.refiner().times();
      return r;
    };
    const Run cold = run(false), warm = run(true);
    const double fits = static_cast<double>(warm.times.fits) / static_cast<double>(cold.times.fits);
    const double warm_share = static_cast<double>(warm.times.warm) /
                              static_cast<double>(warm.times.warm + warm.times.cold);
    std::cout << "[ measured ] " << v << " px per frame, shear " << fl.shear << ": fits warm / cold " << fits << ", started warm "
              << warm_share << ", rms " << warm.score.rms_total << " (cold " << cold.score.rms_total
              << ") px, recall " << warm.score.recall() << " (" << cold.score.recall() << "), precision "
              << warm.score.precision() << " (" << cold.score.precision() << ")\n";
    ASSERT_EQ(warm.det[0].size(), cold.det[0].size());
    for (std::size_t i = 0; i < warm.det[0].size(); ++i) {
      EXPECT_EQ(warm.det[0][i].row, cold.det[0][i].row);
      EXPECT_EQ(warm.det[0][i].col, cold.det[0][i].col);
      EXPECT_EQ(warm.det[0][i].sigma_row, cold.det[0][i].sigma_row);
    }
    EXPECT_EQ(cold.times.warm, 0u);
    EXPECT_GT(warm_share, 0.9) << v << " px per frame";
    // In the shear flow most warm fits move by more than their noise from the one drift's prediction and
    // are refitted with their neighbours (accuracy kept, little saved: measured 0.97x).
    EXPECT_LT(fits, fl.shear == 0 ? 0.75 : 1.0) << v << " px per frame";
    EXPECT_LE(warm.score.rms_total, 1.05 * cold.score.rms_total) << v << " px per frame";
    EXPECT_GE(warm.score.recall(), cold.score.recall()) << v << " px per frame";
    EXPECT_GE(warm.score.precision(), cold.score.precision()) << v << " px per frame";
  }
}

// The warm start in a whole run (track_sequence): fits start from the previous frame's within blocks of
// kWarmBlock frames, each block's first frame and the frame after a gap cold, so that one thread and three
// give the same file value for value (each block goes to one worker) -- here 40 frames (blocks at 0, 16, 32)
// with an unreadable frame at 21 (a gap inside the second block). And the warm start is in use: the run
// differs from one with warm_start false except in the frames that start cold (measured 35 of 39 differ;
// with every frame started cold, none).
TEST(WarmStart, WholeRunIsTheSameOnOneThreadAndOnThree) {
  ind::Optics o;
  o.look = ind::Look::DarkDisc;
  o.rows = 200, o.cols = 240;
  o.psf_sigma = 0.8, o.vignetting = 0.1, o.snr = 20, o.prnu = 0.01, o.bit_depth = 8, o.seed = 9;
  ind::DriftSpec drift;
  drift.frames = 40, drift.v_row = 0.5, drift.seed = 17;
  granflow::test::ScratchDir dir;
  ind::write_sequence(dir.path().string(), ind::drift_scene(o, ind::Population{}, drift), o);
  {
    std::ofstream bad(dir.file("frame_00021.png"), std::ios::binary | std::ios::trunc);
    bad << "not a png";
  }
  const std::string yaml =
      "calibration: {px_per_d: 20, tau_seconds: 0.01, frame_interval_tau: 1}\n"
      "particle: {model: dark_disc, diameter_range_px: [18, 22]}\n";
  const TrackingConfig warm = parse_tracking_config(yaml, "test");
  TrackingConfig cold = warm;
  cold.refine.warm_start = false;
  const std::string images = dir.file("frame_%05d.png");
  const TrackSummary s1 = track_sequence(images, warm, dir.file("one.h5"), {}, 1);
  const TrackSummary s3 = track_sequence(images, warm, dir.file("three.h5"), {}, 3);
  track_sequence(images, cold, dir.file("cold.h5"), {}, 1);
  EXPECT_EQ(s1.unreadable_frames, 1);
  EXPECT_EQ(s3.threads, 3);
  granflow::schema::TrajectoryReader a(dir.file("one.h5")), b(dir.file("three.h5")), c(dir.file("cold.h5"));
  ASSERT_EQ(a.frame_count(), 39u);
  ASSERT_EQ(b.frame_count(), a.frame_count());
  ASSERT_EQ(c.frame_count(), a.frame_count());
  std::size_t differ_cold = 0;
  for (std::size_t k = 0; k < a.frame_count(); ++k) {
    const granflow::schema::Frame fa = a.read_frame(k), fb = b.read_frame(k), fc = c.read_frame(k);
    EXPECT_EQ(fa.id, fb.id) << "frame " << k;
    EXPECT_EQ(fa.position, fb.position) << "frame " << k;
    EXPECT_EQ(fa.uncertainty, fb.uncertainty) << "frame " << k;
    differ_cold += fa.position != fc.position;
  }
  // Frames 0, 16, 22 (after the gap) and 32 start cold: the same as the cold run there (before linking).
  std::cout << "[ measured ] frames differing from the cold run: " << differ_cold << " of " << a.frame_count()
            << "\n";
  EXPECT_GT(differ_cold, a.frame_count() / 2);
}
