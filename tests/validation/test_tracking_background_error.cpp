// The temporal background's own error and its share of the least-squares uncertainty (issue 17: honest
// uncertainties on images from a generator other than the one the model was fitted to). At slow drift the
// pixels between touching discs are seldom seen clear, their background is read from samples that a disc
// edge still darkens, and that error moves the fitted centres; Background.cpp step 4 measures it per pixel
// from the pixel's coverage and Refiner.hpp "Uncertainty" (V_b) adds it to each centre's variance.
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <vector>

#include <opencv2/core.hpp>

#include "IndependentImages.hpp"
#include "IndependentTruth.hpp"
#include "granflow/tracking/Background.hpp"
#include "granflow/tracking/Linker.hpp"
#include "granflow/tracking/Tracker.hpp"
#include "granflow/tracking/TruthScore.hpp"
#include "granflow/tracking/VirtualSheet.hpp"

using namespace granflow;
using namespace granflow::tracking;
namespace ind = granflow::independent;

namespace {

// bench_tracking_independent's clean case: dark discs d = 20 px +- 10 % (RSA packing), 512 x 480 px, PSF
// 0.8 px, 10 % vignetting, 16-bit, no noise, drifting 0.2 px per frame.
ind::Optics clean_optics() {
  ind::Optics o;
  o.look = ind::Look::DarkDisc;
  o.rows = 480, o.cols = 512;
  o.psf_sigma = 0.8;
  o.vignetting = 0.1;
  o.bit_depth = 16;
  o.seed = 3;
  return o;
}

std::vector<cv::Mat> frames_of(const std::vector<ind::Truth>& scene, const ind::Optics& o) {
  std::vector<cv::Mat> out;
  for (std::size_t k = 0; k < scene.size(); ++k) {
    cv::Mat f;
    ind::render(scene[k], o, static_cast<std::int64_t>(k)).convertTo(f, CV_32F, 1.0 / 65535);
    out.push_back(f);
  }
  return out;
}

std::vector<ind::Truth> slow_drift(const ind::Optics& o, int frames) {
  ind::DriftSpec s;
  s.frames = frames, s.v_row = 0.2, s.seed = 11;
  return ind::drift_scene(o, ind::Population{}, s);
}

// Default settings, as bench_tracking_independent: the calibration (20 px per d) and the particle's image.
TrackingConfig default_config() {
  SheetImaging im;
  im.camera.px_per_d = 20;
  im.camera.plane = schema::Axes::XZ;
  im.camera.sheet = {0.0, 0.05};
  im.camera.origin_row = 0, im.camera.origin_col = 0;
  im.camera.x_at_origin = 480 / 20.0, im.camera.h_at_origin = 0;
  im.camera.frame_interval_tau = 1;
  im.camera.tau_seconds = 0.01;
  return parse_tracking_config(
      im.camera.describe() + "particle: {model: dark_disc, diameter_range_px: [18, 22]}\n", "test");
}

}  // namespace

// The error the background reports, per coverage, against its true error (the generator's empty frame): the
// rms over the pixels seen clear in m of the 40 frames agrees within 30 % where it matters (m = 2 to 9,
// errors of 0.3-1 % of the background; measured 0.91-0.96 of the truth), and the pixels that take the
// spatial estimate report their neighbours' error (measured 0.0014 true, 0.0013 reported).
TEST(BackgroundError, ReportedErrorMatchesTheTrueErrorByCoverage) {
  const ind::Optics o = clean_optics();
  const auto frames = frames_of(slow_drift(o, 40), o);
  Background bg(BackgroundOptions{}, Polarity::DarkOnBright, 22);
  bg.prepare(frames);
  cv::Mat truth;
  ind::render({}, o, 0).convertTo(truth, CV_32F, 1.0 / 65535);
  const cv::Mat &B = bg.background(), &n = bg.clear_count(), &e = bg.relative_error();
  ASSERT_EQ(e.size(), B.size());
  struct Bin {
    int lo, hi;
    double err2 = 0, rep2 = 0;
    long count = 0;
  };
  std::vector<Bin> bins = {{0, 2}, {2, 4}, {4, 6}, {6, 10}};
  for (int r = 0; r < B.rows; ++r)
    for (int c = 0; c < B.cols; ++c)
      for (Bin& b : bins) {
        const float m = n.at<float>(r, c);
        if (m < b.lo || m >= b.hi) continue;
        const double err = (B.at<float>(r, c) - truth.at<float>(r, c)) / truth.at<float>(r, c);
        b.err2 += err * err, b.rep2 += std::pow(e.at<float>(r, c), 2), ++b.count;
      }
  for (const Bin& b : bins) {
    ASSERT_GT(b.count, 2000) << "coverage " << b.lo << "-" << b.hi - 1;
    const double err = std::sqrt(b.err2 / b.count), rep = std::sqrt(b.rep2 / b.count);
    std::cout << "[ measured ] clear in " << b.lo << "-" << b.hi - 1 << " of 40 frames: " << b.count
              << " px, true error rms " << err << " of B, reported " << rep << "\n";
    EXPECT_GT(err, 5e-4);  // the error is there to be found
    EXPECT_GT(rep, 0.7 * err);
    EXPECT_LT(rep, 1.3 * err);
  }
  // Spatial and no background: no error map, the uncertainty is the fit's alone.
  for (BackgroundMethod m : {BackgroundMethod::Spatial, BackgroundMethod::None}) {
    BackgroundOptions opt;
    opt.method = m;
    Background other(opt, Polarity::DarkOnBright, 22);
    other.prepare(frames);
    cv::Mat fe;
    other.feature_error(frames[0], fe);
    EXPECT_TRUE(fe.empty()) << to_string(m);
  }
}

// The tracker's least-squares pull (error / reported sigma per axis, rms) on the clean slow drift over 40
// frames, default settings: 1.44 without the background's share (the goal is 0.8-1.25), 1.18 with it.
TEST(BackgroundError, PullIsHonestOnSlowCleanDrift) {
  const ind::Optics o = clean_optics();
  const auto scene = slow_drift(o, 40);
  const auto frames = frames_of(scene, o);
  const TrackingConfig cfg = default_config();
  FrameTracker ft(cfg);
  ft.background().prepare(frames);
  ft.set_grey_step(1.0 / 65535);
  Linker linker(cfg.link);
  TruthScorer scorer(20, o.rows, o.cols);
  for (std::size_t k = 0; k < frames.size(); ++k) {
    const Detections det = ft.process(frames[k]);
    scorer.add(static_cast<std::int64_t>(k), ind::to_sheet_truth(scene[k], 20), det,
               linker.push(static_cast<std::int64_t>(k), det));
  }
  const TruthScore s = scorer.score();
  std::cout << "[ measured ] clean, 40 frames at 0.2 px per frame: pull rms " << s.pull_rms << ", RMS "
            << s.rms_total << " px, recall " << s.recall() << "\n";
  EXPECT_GE(s.recall(), 0.99);
  EXPECT_GE(s.pull_rms, 0.8);
  EXPECT_LE(s.pull_rms, 1.25);
}
