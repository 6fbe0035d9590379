// Detection and refinement on images the tracker did not make (issue 17): flat dark discs on a bright
// background, drawn here from the physics of the image and sharing no code with granflow's renderer or the
// refiner's model. Each pixel's transmitted light is 1 - (the exact area fraction of the pixel inside the
// disc, by 32 x 32 supersampling of the pixels the rim crosses) x the disc's opacity; the light is blurred by
// a Gaussian PSF (cv::GaussianBlur, sigma 0.8 px: not the renderer's 0.6 px, and a Gaussian-convolved area
// coverage, not the refiner's logistic edge); then shot-like noise whose variance is proportional to the
// light (Gaussian, sigma = sigma_bg sqrt(I / I_bg)) is added and the image quantised to 8 bits. The feature
// image is the ideal background correction 1 - I / I_bg, so these tests see detection and refinement only.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <iostream>
#include <random>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "granflow/tracking/Detection.hpp"
#include "granflow/tracking/PeakFinder.hpp"
#include "granflow/tracking/Refiner.hpp"

using namespace granflow::tracking;

namespace {

struct Disc {
  double row, col, radius;  // px
};

struct ImageSpec {
  int rows = 480, cols = 512;
  double background = 200;  // grey levels of the bright background (8-bit)
  double dark = 40;         // grey level inside a disc, before blur
  double blur = 0.8;        // Gaussian PSF sigma, px
  double snr = 20;          // (background - dark) / noise sigma at the background; 0: no noise
  unsigned seed = 1;
};

// Adds `value` x the area fraction of each pixel inside the disc (32 x 32 supersampling on the rim).
void add_coverage(cv::Mat& light, const Disc& d, double value) {
  const int r0 = std::max(0, static_cast<int>(std::floor(d.row - d.radius - 1)));
  const int r1 = std::min(light.rows - 1, static_cast<int>(std::ceil(d.row + d.radius + 1)));
  const int c0 = std::max(0, static_cast<int>(std::floor(d.col - d.radius - 1)));
  const int c1 = std::min(light.cols - 1, static_cast<int>(std::ceil(d.col + d.radius + 1)));
  constexpr int n = 32;
  const double R2 = d.radius * d.radius;
  for (int r = r0; r <= r1; ++r)
    for (int c = c0; c <= c1; ++c) {
      const double rho = std::hypot(r - d.row, c - d.col);
      double cover;
      if (rho + 0.7072 <= d.radius)
        cover = 1;
      else if (rho - 0.7072 >= d.radius)
        continue;
      else {
        int in = 0;
        for (int i = 0; i < n; ++i)
          for (int j = 0; j < n; ++j) {
            const double a = r - 0.5 + (i + 0.5) / n - d.row, b = c - 0.5 + (j + 0.5) / n - d.col;
            in += a * a + b * b <= R2;
          }
        cover = static_cast<double>(in) / (n * n);
      }
      light.at<double>(r, c) += value * cover;
    }
}

// The 8-bit image of the discs, as CV_32F feature image 1 - I / I_bg (the ideal background correction).
cv::Mat feature_image(const std::vector<Disc>& discs, const ImageSpec& s) {
  cv::Mat light(s.rows, s.cols, CV_64F, cv::Scalar(s.background));
  for (const Disc& d : discs) add_coverage(light, d, s.dark - s.background);
  cv::Mat blurred;
  cv::GaussianBlur(light, blurred, cv::Size(0, 0), s.blur, s.blur, cv::BORDER_REFLECT);
  std::mt19937_64 rng(s.seed);
  std::normal_distribution<double> g(0, 1);
  const double sigma_bg = s.snr > 0 ? (s.background - s.dark) / s.snr : 0;
  cv::Mat f(s.rows, s.cols, CV_32F);
  for (int r = 0; r < s.rows; ++r)
    for (int c = 0; c < s.cols; ++c) {
      const double I = blurred.at<double>(r, c);
      const double noisy = I + sigma_bg * std::sqrt(std::max(0.0, I) / s.background) * g(rng);
      const double q = std::clamp(std::round(noisy), 0.0, 255.0);
      f.at<float>(r, c) = static_cast<float>(1.0 - q / s.background);
    }
  return f;
}

// Random sequential addition of non-overlapping discs (gap >= 0.5 px), radius uniform in [rmin, rmax], every
// disc at least its radius + 2 px inside the image.
std::vector<Disc> place(int rows, int cols, double rmin, double rmax, int count, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<Disc> out;
  for (int tries = 0; tries < 200 * count && static_cast<int>(out.size()) < count; ++tries) {
    const double R = rmin + (rmax - rmin) * u(rng);
    const Disc d{R + 2 + (rows - 2 * R - 4) * u(rng), R + 2 + (cols - 2 * R - 4) * u(rng), R};
    bool ok = true;
    for (const Disc& e : out)
      if (std::hypot(d.row - e.row, d.col - e.col) < d.radius + e.radius + 0.5) {
        ok = false;
        break;
      }
    if (ok) out.push_back(d);
  }
  return out;
}

struct Score {
  int truth = 0, detections = 0, matched = 0, close_pairs = 0;
  double recall = 0, precision = 0, rms = 0, pull_rms = 0, median_sigma = 0;
};

// Each detection matched to the nearest disc within half its radius, one detection per disc; close_pairs:
// pairs of detections closer than 0.3 d.
Score score(const std::vector<Disc>& truth, const Detections& det, double d_px) {
  Score s;
  s.truth = static_cast<int>(truth.size()), s.detections = static_cast<int>(det.size());
  std::vector<int> owner(truth.size(), -1);
  std::vector<double> best(truth.size(), 1e300);
  for (std::size_t k = 0; k < det.size(); ++k) {
    int j = -1;
    double b = 1e300;
    for (std::size_t i = 0; i < truth.size(); ++i) {
      const double e = std::hypot(det[k].row - truth[i].row, det[k].col - truth[i].col);
      if (e < b) b = e, j = static_cast<int>(i);
    }
    if (j >= 0 && b < 0.5 * truth[j].radius && b < best[j]) best[j] = b, owner[j] = static_cast<int>(k);
  }
  double e2 = 0, p2 = 0;
  std::vector<double> sig;
  for (std::size_t i = 0; i < truth.size(); ++i) {
    if (owner[i] < 0) continue;
    const Detection& x = det[owner[i]];
    const double er = x.row - truth[i].row, ec = x.col - truth[i].col;
    e2 += er * er + ec * ec;
    p2 += er * er / (x.sigma_row * x.sigma_row) + ec * ec / (x.sigma_col * x.sigma_col);
    sig.push_back(0.5 * (x.sigma_row + x.sigma_col));
    ++s.matched;
  }
  for (std::size_t a = 0; a < det.size(); ++a)
    for (std::size_t b = a + 1; b < det.size(); ++b)
      if (std::hypot(det[a].row - det[b].row, det[a].col - det[b].col) < 0.3 * d_px) ++s.close_pairs;
  s.recall = s.truth ? static_cast<double>(s.matched) / s.truth : 0;
  s.precision = s.detections ? static_cast<double>(s.matched) / s.detections : 0;
  s.rms = s.matched ? std::sqrt(e2 / (2 * s.matched)) : 0;
  s.pull_rms = s.matched ? std::sqrt(p2 / (2 * s.matched)) : 0;
  if (!sig.empty()) {
    std::nth_element(sig.begin(), sig.begin() + sig.size() / 2, sig.end());
    s.median_sigma = sig[sig.size() / 2];
  }
  return s;
}

// Detection and refinement of one image with the default options for nominal diameter d_px.
Detections track(const cv::Mat& f, double d_px, const ImageSpec& s, PeakOptions po = {},
                 RefineOptions ro = {}) {
  po.diameter_px = d_px, ro.diameter_px = d_px;
  PeakFinder pf(po);
  pf.set_grey_step(1.0 / s.background);
  const std::vector<Peak> peaks = pf.find(f);
  Refiner refiner(ro);
  return refiner.refine(f, peaks, pf.pixel_noise());
}

std::string label(double snr) {
  return snr > 0 ? "snr " + std::to_string(static_cast<int>(snr)) : "clean";
}

}  // namespace

// Issue 17, double detections: discs of radius 9 to 12 px (diameters 18 to 24 px, up to 20 % larger than the
// nominal 20 px) give a plateau of template response with two or three maxima farther apart than
// min_separation; each was refined onto the same disc, ~0.3 px from its twin (before the fix: 10 to 25 such
// pairs per frame, precision 0.91 to 0.96, and for r up to 12 px fits that failed with errors of ~0.5 px).
TEST(IndependentImages, DiscsLargerThanNominalAreDetectedOnce) {
  for (double snr : {20.0, 5.0}) {
    ImageSpec s;
    s.snr = snr, s.seed = 7;
    const std::vector<Disc> discs = place(s.rows, s.cols, 9, 12, 260, 7);
    ASSERT_EQ(discs.size(), 260u);
    const Score q = score(discs, track(feature_image(discs, s), 20, s), 20);
    std::cout << "[ measured ] r 9..12 px at d 20 px, " << label(snr) << ": " << q.detections
              << " detections of " << q.truth << ", recall " << q.recall << ", precision " << q.precision
              << ", pairs closer than 0.3 d " << q.close_pairs << ", rms " << q.rms << " px, pull rms "
              << q.pull_rms << "\n";
    EXPECT_EQ(q.close_pairs, 0);
    EXPECT_GE(q.recall, 0.99);
    EXPECT_GE(q.precision, 0.995);
    // Goals of issue 17: rms <= 0.05 px at snr 20, <= 0.12 px at snr 5 (measured 0.012 and 0.047).
    EXPECT_LE(q.rms, snr >= 20 ? 0.05 : 0.12);
  }
}

// The diameter range widens the refiner's radius bounds: isolated discs of radius 15 px at a nominal 20 px,
// refined from starts 0.86 px off their centres. Without a range the radius bound is 0.7 x 20 = 14 px (the
// fits fail and keep the centroid, whose radius is clamped at 0.6 x 20 = 12 px); with diameter_max_px 32 the
// bound is 22.4 px. (Detection of discs that much larger than the template is the peak finder's concern: here
// the starts are given.)
TEST(IndependentImages, DiameterRangeWidensTheRadiusBounds) {
  ImageSpec s;
  s.snr = 20, s.seed = 8;
  std::vector<Disc> discs;
  std::vector<Peak> starts;
  for (int i = 0; i < 5; ++i)
    for (int j = 0; j < 6; ++j) {
      discs.push_back({40.3 + 95 * i + 0.13 * j, 42.7 + 85 * j + 0.21 * i, 15});
      starts.push_back({discs.back().row + 0.7, discs.back().col - 0.5, 1, 50});
    }
  const cv::Mat f = feature_image(discs, s);
  const double noise = robust_pixel_noise(f, 1.0 / s.background);
  for (double d_max : {0.0, 32.0}) {
    RefineOptions ro;
    ro.diameter_max_px = d_max;
    Refiner refiner(ro);
    const Detections det = refiner.refine(f, starts, noise);
    const Score q = score(discs, det, 20);
    double radius = 0;
    for (const Detection& x : det) radius += x.radius / static_cast<double>(det.size());
    std::cout << "[ measured ] r 15 px at d 20 px, diameter_max_px " << d_max << ": rms " << q.rms
              << " px, mean radius " << radius << " px\n";
    ASSERT_EQ(q.matched, 30);
    if (d_max > 0) {
      EXPECT_LE(q.rms, 0.03);
      EXPECT_NEAR(radius, 15, 0.2);
    } else {
      EXPECT_GT(q.rms, 0.03);  // the centroid's
      EXPECT_LT(radius, 13);
    }
  }
}

// Issue 17, slice mode: a laser sheet cuts spheres off-centre, so small discs lie among full-size ones. With
// min_fraction 0.2 relative to a disc filling the template's core (radius 0.4 d) a disc of radius a passes
// only if (a / 0.4 d)^2 > 0.2 after blur and the reduction. With a diameter range the reference is the
// smallest disc of the range: here diameter_min_px 8 (radius 4 px, 0.2 d). Measured without the range (the
// old behaviour): recall of the small discs 0.975 at snr 20, 0.983 at snr 5; with it 1 and 1.
TEST(IndependentImages, SmallCrossSectionsAmongFullOnesAreFound) {
  for (double snr : {20.0, 5.0}) {
    ImageSpec s;
    s.snr = snr, s.seed = 9;
    std::vector<Disc> discs = place(s.rows, s.cols, 9.5, 10, 160, 9);
    // Small discs in the gaps left, at least 3 px from any other disc: radius 4 to 5 px. (Two small discs
    // that touch give one peak between them, and one touching a full disc can lie in its template's negative
    // ring: the template has one size; not tested here.)
    std::mt19937_64 rng(10);
    std::uniform_real_distribution<double> u(0, 1);
    int added = 0;
    for (int tries = 0; tries < 20000 && added < 120; ++tries) {
      const double R = 4 + u(rng);
      const Disc d{R + 2 + (s.rows - 2 * R - 4) * u(rng), R + 2 + (s.cols - 2 * R - 4) * u(rng), R};
      bool ok = true;
      for (const Disc& e : discs)
        if (std::hypot(d.row - e.row, d.col - e.col) < d.radius + e.radius + 3) {
          ok = false;
          break;
        }
      if (ok) discs.push_back(d), ++added;
    }
    ASSERT_GE(added, 100);
    const cv::Mat f = feature_image(discs, s);
    PeakOptions po;
    po.diameter_min_px = 8;
    const Detections det = track(f, 20, s, po);
    const Score all = score(discs, det, 20);
    int found_small = 0, n_small = 0;
    for (const Disc& d : discs) {
      if (d.radius > 5) continue;
      ++n_small;
      for (const Detection& x : det)
        if (std::hypot(x.row - d.row, x.col - d.col) < 0.5 * d.radius) {
          ++found_small;
          break;
        }
    }
    const double recall_small = static_cast<double>(found_small) / n_small;
    std::cout << "[ measured ] " << n_small << " discs of r 4..5 px among " << all.truth - n_small
              << " of r 9.5..10 px, " << label(snr) << ": small recall " << recall_small << ", recall "
              << all.recall << ", precision " << all.precision << ", rms " << all.rms << " px\n";
    EXPECT_GE(recall_small, 0.99);
    EXPECT_GE(all.recall, 0.99);
    EXPECT_GE(all.precision, 0.995);
  }
}

// Issue 17, honest uncertainties: the pull rms (error / reported sigma, per axis) on images whose edge is an
// exact area coverage blurred by a Gaussian PSF (not the refiner's logistic edge), with two blurs, at snr 5,
// 20 and clean (8-bit quantisation the only noise). Before the merge of near-coincident detections the
// twins, each fitted with the other's disc subtracted, had errors of ~0.1 px with sigmas of ~0.002 px: pull
// rms 1.3 to 2.2 on clean images of r 9..11 px and ~600 with r up to 12 px.
TEST(IndependentImages, ReportedUncertaintiesAreHonest) {
  for (double blur : {0.8, 1.5})
    for (double snr : {0.0, 20.0, 5.0}) {
      ImageSpec s;
      s.snr = snr, s.blur = blur, s.seed = 11;
      const std::vector<Disc> discs = place(s.rows, s.cols, 9, 12, 260, 11);
      const Score q = score(discs, track(feature_image(discs, s), 20, s), 20);
      std::cout << "[ measured ] blur " << blur << " px, " << label(snr) << ": rms " << q.rms
                << " px, median sigma " << q.median_sigma << " px, pull rms " << q.pull_rms << ", recall "
                << q.recall << ", precision " << q.precision << "\n";
      EXPECT_GE(q.pull_rms, 0.8);
      EXPECT_LE(q.pull_rms, 1.25);
      EXPECT_GE(q.recall, 0.99);
      EXPECT_GE(q.precision, 0.995);
      EXPECT_LE(q.rms, snr == 5 ? 0.12 : 0.05);
    }
}

namespace {

// Full discs of r 9.5..10 px (RSA) and, in the gaps, pairs of touching small discs (each r 5..6.5 px, 0.3 px
// apart, at least 3 px from any other disc), as a laser sheet cutting two touching spheres far off-centre
// makes them. Returns the pairs' discs after the full ones; *n_small their number.
std::vector<Disc> pairs_among_full(const ImageSpec& s, unsigned seed, int pairs, int* n_small) {
  std::vector<Disc> discs = place(s.rows, s.cols, 9.5, 10, 150, seed);
  std::mt19937_64 rng(seed + 1);
  std::uniform_real_distribution<double> u(0, 1);
  int added = 0;
  for (int tries = 0; tries < 40000 && added < pairs; ++tries) {
    const double Ra = 5 + 1.5 * u(rng), Rb = 5 + 1.5 * u(rng), th = 3.14159265358979 * u(rng);
    const double cr = 15 + (s.rows - 30) * u(rng), cc = 15 + (s.cols - 30) * u(rng);
    const double sep = Ra + Rb + 0.3;
    const Disc a{cr + 0.5 * sep * std::cos(th), cc + 0.5 * sep * std::sin(th), Ra};
    const Disc b{cr - 0.5 * sep * std::cos(th), cc - 0.5 * sep * std::sin(th), Rb};
    bool ok = true;
    for (const Disc& e : discs)
      for (const Disc* x : {&a, &b})
        if (std::hypot(x->row - e.row, x->col - e.col) < x->radius + e.radius + 3) ok = false;
    if (ok) discs.push_back(a), discs.push_back(b), ++added;
  }
  *n_small = 2 * added;
  return discs;
}

}  // namespace

// Issue 17, DEM silo benchmark: two touching cross-sections smaller than the template's core (r < 0.4 d) give
// one template peak at their contact, and the least-squares fit from it one disc of about their joint size
// over both: a detection 5-7 px from either particle (151 in 100 frames of bench/tracking_bench.sh at SNR 20,
// links 0.99696). A fit whose interior is more than 15 % darker than half its contrast is split along the
// principal axis of its bright pixels and refitted (Refiner::split_pairs).
TEST(IndependentImages, TouchingSmallCrossSectionsAreTwoDetections) {
  for (double snr : {20.0, 5.0}) {
    ImageSpec s;
    s.snr = snr, s.seed = 12;
    int n_small = 0;
    const std::vector<Disc> discs = pairs_among_full(s, 12, 60, &n_small);
    ASSERT_GE(n_small, 80);
    const Detections det = track(feature_image(discs, s), 20, s);
    const Score all = score(discs, det, 20);
    int found_small = 0, between = 0;
    for (std::size_t i = discs.size() - static_cast<std::size_t>(n_small); i < discs.size(); ++i)
      for (const Detection& x : det)
        if (std::hypot(x.row - discs[i].row, x.col - discs[i].col) < 0.5 * discs[i].radius) {
          ++found_small;
          break;
        }
    for (const Detection& x : det) {
      double nearest = 1e300;
      for (const Disc& d : discs) nearest = std::min(nearest, std::hypot(x.row - d.row, x.col - d.col));
      between += nearest > 3;
    }
    const double recall_small = static_cast<double>(found_small) / n_small;
    std::cout << "[ measured ] " << n_small / 2 << " touching pairs of r 5..6.5 px among "
              << all.truth - n_small << " of r 9.5..10 px, " << label(snr) << ": small recall "
              << recall_small << ", detections > 3 px from every disc " << between << ", recall "
              << all.recall << ", precision " << all.precision << ", rms " << all.rms << " px\n";
    // Measured 1 / 1 (snr 20 / 5) with the bank of smaller templates (PeakFinder.hpp "Small cross-sections"),
    // which starts a fit on the smaller disc outside its partner's, and on a small disc beside a peak at the
    // pair's contact (0.991667 / 0.991667 before that); 0.925 / 0.933 with the nominal template alone: the
    // misses were discs of r ~5 px whose partner (r ~6 px) took the pair's peak.
    EXPECT_GE(recall_small, 0.98);
    EXPECT_EQ(between, 0);
    EXPECT_GE(all.precision, 0.995);
    EXPECT_LE(all.rms, snr >= 20 ? 0.05 : 0.12);
  }
}
