// The independent image generator itself (tests/support/IndependentImages.hpp), not the tracker: the exact
// pixel coverage, the integrated darkness or brightness of a particle, the noise against the requested SNR,
// the vignetting, the motion's truth (no overlaps, exact drift, Brownian MSD) and reproducibility; and the
// adapter that lets TruthScorer score against that truth (IndependentTruth.hpp).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <numbers>
#include <vector>

#include "IndependentImages.hpp"
#include "IndependentTruth.hpp"
#include "TestSupport.hpp"
#include "granflow/tracking/TruthScore.hpp"

using namespace granflow::independent;
using granflow::test::expect_input_error;

namespace {

constexpr double kPi = std::numbers::pi;

// Sum over the image of (background - value) (dark) or (value - background) (bright), fraction of full scale.
double integrated(const cv::Mat& L, double background, double sign) {
  double s = 0;
  for (int r = 0; r < L.rows; ++r)
    for (int c = 0; c < L.cols; ++c) s += sign * (L.at<double>(r, c) - background);
  return s;
}

double smallest_gap(const Truth& t) {
  double g = 1e300;
  for (std::size_t i = 0; i < t.size(); ++i)
    for (std::size_t j = i + 1; j < t.size(); ++j)
      g = std::min(g, std::hypot(t[i].row - t[j].row, t[i].col - t[j].col) - t[i].radius - t[j].radius);
  return g;
}

}  // namespace

TEST(IndependentImages, DiscRectangleAreaIsExact) {
  const double a = 3.7;
  EXPECT_NEAR(disc_rectangle_area(a, -10, 10, -10, 10), kPi * a * a, 1e-12);
  EXPECT_NEAR(disc_rectangle_area(a, 0, 10, 0, 10), kPi * a * a / 4, 1e-12);
  EXPECT_NEAR(disc_rectangle_area(a, -10, 0, -10, 10), kPi * a * a / 2, 1e-12);
  EXPECT_NEAR(disc_rectangle_area(a, -1, 1, -1, 1), 4.0, 1e-12);  // inside
  EXPECT_EQ(disc_rectangle_area(a, 3, 4, 3, 4), 0.0);             // outside (corner at 4.24 > a)
  // Cut pixels against a 4000 x 4000 midpoint grid of each pixel (error ~ perimeter / 4000^2).
  const double px[][2] = {{3.2, -0.4}, {2.6, 2.1}, {-0.5, -3.9}, {-3.4, 1.3}};
  for (const auto& p : px) {
    const int n = 4000;
    std::int64_t in = 0;
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < n; ++j) {
        const double x = p[0] + (i + 0.5) / n, y = p[1] + (j + 0.5) / n;
        in += x * x + y * y <= a * a;
      }
    EXPECT_NEAR(disc_rectangle_area(a, p[0], p[0] + 1, p[1], p[1] + 1), double(in) / n / n, 2e-5)
        << p[0] << ", " << p[1];
  }
}

TEST(IndependentImages, IntegratedDarknessOfAnIsolatedDiscIsContrastTimesItsArea) {
  Optics o;
  o.rows = 80, o.cols = 90;
  o.psf_sigma = 0.8;
  const Truth one = {{1, 40.3, 44.7, 10.37}};
  const double area = kPi * 10.37 * 10.37;
  // The scene light: exact (analytic coverage, kernel normalised to 1).
  const cv::Mat L = scene_light(one, o);
  EXPECT_NEAR(integrated(L, o.background, -1) / (o.contrast * area) - 1, 0, 1e-9);
  // Flat inside: the centre pixel is the particle's level; the edge spans a few px.
  EXPECT_NEAR(L.at<double>(40, 45), o.background - o.contrast, 1e-9);
  EXPECT_NEAR(L.at<double>(40, 10), o.background, 1e-12);
  // The recorded 16-bit image, noise-free: to 1e-3 (quantisation).
  o.bit_depth = 16;
  const cv::Mat img = render(one, o, 0);
  double s = 0;
  const double bg = img.at<std::uint16_t>(2, 2);
  for (int r = 0; r < img.rows; ++r)
    for (int c = 0; c < img.cols; ++c) s += bg - img.at<std::uint16_t>(r, c);
  EXPECT_NEAR(s / 65535 / (o.contrast * area), 1, 1e-3);
  EXPECT_NEAR(bg / 65535, o.background + o.dark_offset, 1e-5);

  // Bright discs: the same integral, the other sign; without PSF, the same.
  o.look = Look::BrightDisc;
  o.background = 0.05;
  o.psf_sigma = 0;
  EXPECT_NEAR(integrated(scene_light(one, o), o.background, 1) / (o.contrast * area) - 1, 0, 1e-9);
  // Bright spots: a Gaussian of sigma 0.4 a integrated over the pixels: contrast * 2 pi s^2.
  o.look = Look::BrightSpot;
  const double sg = 0.4 * 10.37;
  EXPECT_NEAR(integrated(scene_light(one, o), o.background, 1) / (o.contrast * 2 * kPi * sg * sg) - 1, 0,
              1e-5);
  // With a flat-top core of 0.5 a: contrast * pi (0.5 a)^2.
  o.spot_core = 0.5;
  const cv::Mat core = scene_light(one, o);
  EXPECT_NEAR(integrated(core, o.background, 1) / (o.contrast * kPi * 0.25 * 10.37 * 10.37) - 1, 0, 1e-9);
}

TEST(IndependentImages, MeasuredNoiseAtTheBackgroundGivesTheRequestedSnr) {
  for (double snr : {20.0, 5.0}) {
    Optics o;
    o.rows = o.cols = 256;
    o.snr = snr;
    o.prnu = 0.01;  // fixed in time: the difference of two frames removes it
    const cv::Mat a = render({}, o, 0), b = render({}, o, 1);
    double s = 0, s2 = 0, mean = 0;
    const double n = double(o.rows) * o.cols;
    for (int r = 0; r < o.rows; ++r)
      for (int c = 0; c < o.cols; ++c) {
        const double d = (double(a.at<std::uint8_t>(r, c)) - b.at<std::uint8_t>(r, c)) / 255;
        s += d, s2 += d * d, mean += a.at<std::uint8_t>(r, c) / 255.0 / n;
      }
    const double sigma = std::sqrt((s2 / n - (s / n) * (s / n)) / 2);
    EXPECT_NEAR(o.contrast / sigma / snr, 1, 0.03) << "snr " << snr << ": measured " << o.contrast / sigma;
    EXPECT_NEAR(sigma / o.background_noise(), 1, 0.03);
    EXPECT_NEAR(mean, o.background + o.dark_offset, 0.003);
  }
  // Beyond what the quantisation allows: refused, naming the key.
  Optics o;
  o.snr = 2000;
  expect_input_error([&] { o.check("test"); }, {"snr", "2000", "quantisation"});
  o.snr = 0, o.bit_depth = 12;
  expect_input_error([&] { o.check("test"); }, {"bit_depth", "12", "8 or 16"});
}

TEST(IndependentImages, VignettingFollowsTheCos4Law) {
  Optics o;
  o.rows = 100, o.cols = 120;
  o.vignetting = 0.2;
  const cv::Mat L = scene_light({}, o);
  double lo = 1, hi = 0;
  for (int r = 0; r < o.rows; ++r)
    for (int c = 0; c < o.cols; ++c)
      lo = std::min(lo, L.at<double>(r, c)), hi = std::max(hi, L.at<double>(r, c));
  EXPECT_NEAR(hi, o.background, 1e-4);               // V = 1 at the optical centre (0.55, 0.42)
  EXPECT_NEAR(lo, o.background * (1 - 0.2), 1e-12);  // the farthest corner: (0, 119)
  EXPECT_NEAR(L.at<double>(0, 119), lo, 1e-12);
}

TEST(IndependentImages, DriftKeepsThePackingAndMovesExactly) {
  Optics o;
  Population pop;  // d = 20 px +- 10 %
  for (double v : {0.2, 8.0}) {
    DriftSpec s;
    s.frames = 12;
    s.v_row = v;
    s.shear = v > 1 ? 0.002 : 0;
    const auto truth = drift_scene(o, pop, s);
    ASSERT_EQ(truth.size(), 12u);
    std::map<std::int64_t, std::vector<int>> seen;
    double rmin = 1e9, rmax = 0, covered = 0;
    for (int t = 0; t < s.frames; ++t) {
      EXPECT_GE(smallest_gap(truth[t]), pop.gap - 1e-9) << "frame " << t;
      for (const Disc& d : truth[t]) {
        seen[d.id].push_back(t);
        rmin = std::min(rmin, d.radius), rmax = std::max(rmax, d.radius);
        if (t == 0 && d.row > d.radius && d.row < o.rows - d.radius && d.col > d.radius &&
            d.col < o.cols - d.radius)
          covered += kPi * d.radius * d.radius;
      }
    }
    EXPECT_GE(rmin, 9.0);  // polydisperse: both smaller and larger than the nominal 10 px
    EXPECT_LE(rmax, 11.0);
    EXPECT_LT(rmin, 9.2);
    EXPECT_GT(rmax, 10.8);
    EXPECT_GT(covered / (o.rows * o.cols), 0.35) << "dense: area fraction of whole discs in the image";
    EXPECT_GT(truth[0].size(), 250u);
    // Exact displacement between frames; particles enter and leave at 8 px per frame.
    int entered = 0, left = 0;
    for (int t = 1; t < s.frames; ++t) {
      std::map<std::int64_t, Disc> prev;
      for (const Disc& d : truth[t - 1]) prev[d.id] = d;
      for (const Disc& d : truth[t]) {
        auto it = prev.find(d.id);
        if (it == prev.end()) {
          ++entered;
          continue;
        }
        EXPECT_NEAR(d.row - it->second.row, v + s.shear * (it->second.col - 0.5 * o.cols), 1e-9);
        EXPECT_NEAR(d.col - it->second.col, 0, 1e-12);
        EXPECT_EQ(d.radius, it->second.radius);
        prev.erase(it);
      }
      left += static_cast<int>(prev.size());
    }
    if (v > 1) {
      EXPECT_GT(entered, 50);  // ~6.5 per frame through a 512 px border at 8 px per frame
      EXPECT_GT(left, 50);
    }
  }
}

TEST(IndependentImages, BrownianTruthGivesItsDiffusionConstant) {
  Optics o;
  o.rows = o.cols = 1000;  // only the truth is made, no image
  Population pop;
  pop.diameter = 6, pop.spread = 0.1, pop.gap = 0;
  BrownianSpec s;
  s.frames = 40;
  s.D = 0.8;                // px^2 / frame
  s.area_fraction = 0.005;  // dilute: collisions (rejected moves) lower D by ~2 phi
  const auto truth = brownian_scene(o, pop, s);
  // D from the lag-1 MSD: <dr^2 + dc^2> = 4 D; standard error D / sqrt(M) for M Gaussian steps.
  double sum = 0, sum_r = 0;
  std::int64_t M = 0;
  for (int t = 1; t < s.frames; ++t) {
    std::map<std::int64_t, Disc> prev;
    for (const Disc& d : truth[t - 1]) prev[d.id] = d;
    for (const Disc& d : truth[t]) {
      auto it = prev.find(d.id);
      // Steps from well inside only (10 px, > 7 steps' sd): conditioning on both ends being in the image
      // would favour short steps near the border and bias D low by ~1.5 %.
      if (it == prev.end() ||
          std::min({it->second.row, it->second.col, o.rows - it->second.row, o.cols - it->second.col}) < 10)
        continue;
      const double dr = d.row - it->second.row, dc = d.col - it->second.col;
      sum += dr * dr + dc * dc, sum_r += dr, ++M;
    }
    EXPECT_GE(smallest_gap(truth[t]), 0.0);
  }
  std::cout << "[ measured ] Brownian: " << truth[0].size() << " particles in frame 0\n";
  ASSERT_GT(M, 4000);  // measured 6542
  const double D = sum / M / 4, err = s.D / std::sqrt(double(M));
  std::cout << "[ measured ] Brownian truth: D " << D << " px^2/frame (set " << s.D << ", +- " << err << ", "
            << M << " steps)\n";
  EXPECT_NEAR(D, s.D, 3 * err);
  EXPECT_NEAR(sum_r / M, 0, 3 * std::sqrt(2 * s.D / M));  // no drift

  // Dense (40 %): still no overlap ever, and collisions lower the short-time MSD.
  o.rows = o.cols = 300;
  s.area_fraction = 0.4;
  s.frames = 6;
  const auto dense = brownian_scene(o, pop, s);
  double dsum = 0;
  std::int64_t dm = 0;
  for (int t = 0; t < s.frames; ++t) {
    EXPECT_GE(smallest_gap(dense[t]), 0.0) << "frame " << t;
    if (t == 0) continue;
    std::map<std::int64_t, Disc> prev;
    for (const Disc& d : dense[t - 1]) prev[d.id] = d;
    for (const Disc& d : dense[t])
      if (auto it = prev.find(d.id); it != prev.end())
        dsum += std::pow(d.row - it->second.row, 2) + std::pow(d.col - it->second.col, 2), ++dm;
  }
  EXPECT_GT(dense[0].size(), 900u);  // 40 % of 300 x 300 px in discs of ~3 px radius: ~1270 (measured 1343)
  EXPECT_LT(dsum / dm / 4, 0.95 * s.D);
}

TEST(IndependentImages, IdenticalSeedsGiveIdenticalImages) {
  Optics o;
  o.rows = 120, o.cols = 130;
  o.snr = 10, o.prnu = 0.01, o.vignetting = 0.1;
  DriftSpec s;
  s.frames = 3;
  const auto t1 = drift_scene(o, Population{}, s), t2 = drift_scene(o, Population{}, s);
  ASSERT_EQ(t1[2].size(), t2[2].size());
  for (std::size_t k = 0; k < t1[2].size(); ++k) EXPECT_EQ(t1[2][k].row, t2[2][k].row);
  const cv::Mat a = render(t1[2], o, 2), b = render(t2[2], o, 2), c = render(t1[2], o, 1);
  EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0);
  EXPECT_GT(cv::norm(a, c, cv::NORM_INF), 0.0);  // another frame: another noise realisation
  Optics o2 = o;
  o2.seed = 2;
  EXPECT_GT(cv::norm(a, render(t1[2], o2, 2), cv::NORM_INF), 0.0);
  s.seed = 2;
  EXPECT_NE(drift_scene(o, Population{}, s)[0][0].row, t1[0][0].row);
}

TEST(IndependentImages, TruthScorerReadsTheIndependentTruth) {
  Optics o;
  o.rows = 200, o.cols = 220;
  DriftSpec s;
  s.frames = 4;
  s.v_row = 8;
  const auto truth = drift_scene(o, Population{}, s);
  // Detections at the truth itself, one track per particle: everything found and linked; a twin 0.3 px away
  // on every particle, in tracks of its own, halves precision and correct links.
  granflow::tracking::TruthScorer exact(20, o.rows, o.cols), doubled(20, o.rows, o.cols);
  std::int64_t inside = 0;
  for (int t = 0; t < s.frames; ++t) {
    const auto st = to_sheet_truth(truth[t], 20);
    granflow::tracking::Detections det, det2;
    std::vector<std::int64_t> ids, ids2;
    for (const Disc& d : truth[t]) {
      det.push_back({d.row, d.col, d.radius, 0.01, 0.01, 50});
      ids.push_back(d.id);
      det2.push_back(det.back()), ids2.push_back(d.id);
      det2.push_back({d.row + 0.3, d.col, d.radius, 0.01, 0.01, 50}), ids2.push_back(-d.id);
      inside += d.row - d.radius >= -0.5 && d.row + d.radius <= o.rows - 0.5 && d.col - d.radius >= -0.5 &&
                d.col + d.radius <= o.cols - 0.5;
    }
    exact.add(t, st, det, ids);
    doubled.add(t, st, det2, ids2);
  }
  const auto a = exact.score(), b = doubled.score();
  EXPECT_EQ(a.well_cut, inside);  // radius a px = a / 20 d >= 0.4 d: every disc inside the image is well cut
  EXPECT_DOUBLE_EQ(a.recall(), 1);
  EXPECT_DOUBLE_EQ(a.precision(), 1);
  EXPECT_EQ(a.rms_total, 0);
  EXPECT_GT(a.links, 3 * 50);
  EXPECT_EQ(a.correct_links, a.links);
  EXPECT_DOUBLE_EQ(b.precision(), 0.5);
  EXPECT_EQ(b.links, 2 * a.links);
  EXPECT_EQ(b.correct_links, a.links);
}
