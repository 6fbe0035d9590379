// The laser-sheet tracker's stages one by one, against known answers: the virtual sheet's image geometry and
// noise (render_sheet), background correction, template peak finding, sub-pixel refinement, and the tracking
// and render configurations. Images are rendered or drawn here with exactly known particle positions, so
// every test compares with ground truth and can fail. Pixel (r, c) has its centre at (r, c) (Detection.hpp).
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <numbers>
#include <random>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include <fmt/format.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "TestSupport.hpp"
#include "granflow/schema/Error.hpp"
#include "granflow/schema/TrajectoryReader.hpp"
#include "granflow/schema/TrajectoryWriter.hpp"
#include "granflow/tracking/Background.hpp"
#include "granflow/tracking/Calibration.hpp"
#include "granflow/tracking/Detection.hpp"
#include "granflow/tracking/ImageSequence.hpp"
#include "granflow/tracking/PeakFinder.hpp"
#include "granflow/tracking/Refiner.hpp"
#include "granflow/tracking/Tracker.hpp"
#include "granflow/tracking/VirtualSheet.hpp"

using namespace granflow;
using namespace granflow::tracking;
using granflow::test::expect_input_error;
using granflow::test::ScratchDir;

namespace {

constexpr double kPpd = 20;  // px per d of every camera here

// A camera of kPpd px per d looking at an xz sheet at y = 0 of thickness 0.05 d; pixel (0, 0) is at x =
// x_top, z = 0 (rows grow downwards, against x). Noise-free, 16-bit, PSF blur 0.6 px unless changed.
SheetImaging imaging(int rows, int cols) {
  SheetImaging im;
  im.camera.px_per_d = kPpd;
  im.camera.plane = schema::Axes::XZ;
  im.camera.sheet = {0.0, 0.05};
  im.camera.origin_row = 0, im.camera.origin_col = 0;
  im.camera.x_at_origin = rows / kPpd, im.camera.h_at_origin = 0;
  im.camera.frame_interval_tau = 1;
  im.camera.tau_seconds = 0.01;
  im.rows = rows, im.cols = cols;
  im.snr = 0;
  im.bit_depth = 16;
  return im;
}

// A sphere of radius r (d) whose centre is seen at pixel (row, col), at h (d) from the sheet's mid-plane.
SheetParticle at_pixel(const SheetImaging& im, std::int64_t id, double row, double col, double h,
                       double r = 0.5) {
  const auto xz = im.camera.to_physical(row, col);
  return {id, xz[0], im.camera.sheet.position + h, xz[1], r};
}

// The rendered image in units of full scale (CV_64F), so sums are exact.
cv::Mat full_scale(const cv::Mat& img) {
  cv::Mat f;
  img.convertTo(f, CV_64F, 1.0 / (img.depth() == CV_16U ? 65535.0 : 255.0));
  return f;
}

// The ideal feature image of a rendered frame with uniform illumination: 1 - I / background (what a perfect
// background correction gives: (1 - particle / background) x occupancy), CV_32F.
cv::Mat ideal_feature(const cv::Mat& img, const SheetImaging& im) {
  cv::Mat f;
  img.convertTo(f, CV_32F, -1.0 / ((img.depth() == CV_16U ? 65535.0 : 255.0) * im.background), 1.0);
  return f;
}

// Adds `value` x (the fraction of each pixel inside the disc of radius R centred at (row, col)) to f
// (CV_32F), by 16 x 16 supersampling of the pixels the edge crosses.
void add_disc(cv::Mat& f, double row, double col, double R, double value) {
  const int r0 = std::max(0, static_cast<int>(std::floor(row - R - 1)));
  const int r1 = std::min(f.rows - 1, static_cast<int>(std::ceil(row + R + 1)));
  const int c0 = std::max(0, static_cast<int>(std::floor(col - R - 1)));
  const int c1 = std::min(f.cols - 1, static_cast<int>(std::ceil(col + R + 1)));
  constexpr int n = 16;
  for (int r = r0; r <= r1; ++r)
    for (int c = c0; c <= c1; ++c) {
      const double d = std::hypot(r - row, c - col);
      double cover;
      if (d + 0.71 <= R)
        cover = 1;
      else if (d - 0.71 >= R)
        continue;
      else {
        int in = 0;
        for (int i = 0; i < n; ++i)
          for (int j = 0; j < n; ++j) {
            const double a = r - 0.5 + (i + 0.5) / n - row, b = c - 0.5 + (j + 0.5) / n - col;
            in += a * a + b * b <= R * R;
          }
        cover = static_cast<double>(in) / (n * n);
      }
      f.at<float>(r, c) += static_cast<float>(value * cover);
    }
}

cv::Mat gaussian_noise(int rows, int cols, double sigma, unsigned seed) {
  cv::Mat n(rows, cols, CV_32F);
  cv::RNG rng(seed);
  rng.fill(n, cv::RNG::NORMAL, 0.0, sigma);
  return n;
}

// Mean of f (CV_32F) over the pixels whose centres are within [rin, rout) of (row, col).
double ring_mean(const cv::Mat& f, double row, double col, double rin, double rout) {
  double s = 0;
  int n = 0;
  for (int r = 0; r < f.rows; ++r)
    for (int c = 0; c < f.cols; ++c) {
      const double d = std::hypot(r - row, c - col);
      if (d >= rin && d < rout) s += f.at<float>(r, c), ++n;
    }
  return n ? s / n : std::nan("");
}

// The detection nearest to (row, col), or nullptr.
const Detection* nearest(const Detections& d, double row, double col) {
  const Detection* best = nullptr;
  double b = 1e300;
  for (const Detection& x : d) {
    const double e = std::hypot(x.row - row, x.col - col);
    if (e < b) b = e, best = &x;
  }
  return best;
}

std::vector<Peak> peaks_near(const std::vector<SheetTruth>& truth, double offset, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-offset, offset);
  std::vector<Peak> p;
  for (const SheetTruth& t : truth) p.push_back({t.row + u(rng), t.col + u(rng), 1, 100});
  return p;
}

}  // namespace

// ---------------------------------------------------------------------------------------------------------
// The virtual sheet's image formation (VirtualSheet.hpp).

TEST(RenderSheet, DiscAreaCentroidAndTruthOfOneSphere) {
  SheetImaging im = imaging(64, 72);
  im.blur = 0;
  const double r = 0.5, h = 0.2, t = im.camera.sheet.thickness;
  const double row = 30.37, col = 35.81;
  std::vector<SheetTruth> truth;
  const cv::Mat img = render_sheet({at_pixel(im, 7, row, col, h, r)}, im, 0, &truth);
  ASSERT_EQ(img.type(), CV_16U);
  const cv::Mat f = full_scale(img);
  double area = 0, sr = 0, sc = 0;
  for (int y = 0; y < f.rows; ++y)
    for (int x = 0; x < f.cols; ++x) {
      const double w = (im.background - f.at<double>(y, x)) / (im.background - im.particle);
      area += w, sr += w * y, sc += w * x;
    }
  // The occupancy integrates to pi (r^2 - h^2 - t^2/12) over the plane (the chord averaged over the slab);
  // t^2/12 is 0.1 % of r^2 - h^2 here, below the tolerance on the plain disc area pi (r^2 - h^2).
  const double disc = std::numbers::pi * (r * r - h * h) * kPpd * kPpd;
  const double exact = std::numbers::pi * (r * r - h * h - t * t / 12) * kPpd * kPpd;
  std::cout << "[ measured ] one sphere: area / exact " << area / exact << ", centroid error "
            << sr / area - row << ", " << sc / area - col << " px\n";
  EXPECT_NEAR(area / disc, 1.0, 0.01);
  EXPECT_NEAR(area / exact, 1.0, 0.002);  // measured: 1 - 7e-6
  EXPECT_NEAR(sr / area, row, 0.002);     // measured: 3e-4 px
  EXPECT_NEAR(sc / area, col, 0.002);
  ASSERT_EQ(truth.size(), 1u);
  EXPECT_EQ(truth[0].id, 7);
  EXPECT_NEAR(truth[0].row, row, 1e-9);
  EXPECT_NEAR(truth[0].col, col, 1e-9);
  EXPECT_NEAR(truth[0].section_radius, std::sqrt(r * r - h * h), 1e-12);
  EXPECT_DOUBLE_EQ(truth[0].radius, r);
  // Far from the disc the image is the background exactly, inside it the particle level (full block).
  EXPECT_NEAR(f.at<double>(2, 2), im.background, 1e-4);
  EXPECT_NEAR(f.at<double>(30, 36), im.particle, 1e-4);
}

TEST(RenderSheet, SphereBeyondTheSlabIsInvisibleAndAbsentFromTheTruth) {
  SheetImaging im = imaging(64, 64);
  const double t = im.camera.sheet.thickness;
  // |h| > r + t/2: misses the slab; r < |h| < r + t/2: misses the mid-plane but cuts the slab.
  std::vector<SheetTruth> truth;
  const cv::Mat far = render_sheet(
      {at_pixel(im, 1, 32, 32, 0.5 + 0.5 * t + 0.01), at_pixel(im, 2, 32, 32, -(0.5 + 0.5 * t + 0.01))}, im,
      0, &truth);
  EXPECT_TRUE(truth.empty());
  double lo, hi;
  cv::minMaxLoc(full_scale(far), &lo, &hi);
  EXPECT_NEAR(lo, im.background, 1e-4);
  EXPECT_NEAR(hi, im.background, 1e-4);

  truth.clear();
  const cv::Mat graze = render_sheet({at_pixel(im, 3, 32, 32, 0.51)}, im, 0, &truth);
  ASSERT_EQ(truth.size(), 1u);
  EXPECT_EQ(truth[0].id, 3);
  EXPECT_EQ(truth[0].section_radius, 0.0);
  cv::minMaxLoc(full_scale(graze), &lo, &hi);
  EXPECT_LT(lo, im.background - 0.01);  // a faint cap: the slab is cut, the mid-plane is not

  // A sphere whose disc lies wholly outside the image is not in the truth either.
  truth.clear();
  render_sheet({at_pixel(im, 4, -12, 32, 0.0), at_pixel(im, 5, 32, 64 + 11, 0.0)}, im, 0, &truth);
  EXPECT_TRUE(truth.empty());
  // ... but one whose edge reaches into the image is.
  render_sheet({at_pixel(im, 6, -9, 32, 0.0)}, im, 0, &truth);
  ASSERT_EQ(truth.size(), 1u);
  EXPECT_EQ(truth[0].id, 6);
}

TEST(RenderSheet, ThickSheetShowsTheFullRadius) {
  SheetImaging im = imaging(64, 64);
  im.blur = 0;
  im.camera.sheet.thickness = 0.5;
  const double h = 0.1;  // inside the slab [-0.25, 0.25]: every chord through the disc of radius r reaches it
  std::vector<SheetTruth> truth;
  const cv::Mat f = full_scale(render_sheet({at_pixel(im, 1, 31.6, 32.3, h)}, im, 0, &truth));
  ASSERT_EQ(truth.size(), 1u);
  EXPECT_NEAR(truth[0].section_radius, std::sqrt(0.25 - h * h), 1e-12);
  // Support: dark wherever a pixel lies inside the full radius 0.5 d = 10 px, background beyond it.
  int inside_not_dark = 0, outside_dark = 0;
  double rmax = 0;
  for (int y = 0; y < f.rows; ++y)
    for (int x = 0; x < f.cols; ++x) {
      const double d = std::hypot(y - 31.6, x - 32.3), v = f.at<double>(y, x);
      if (d < 10 - 0.71 && !(v < im.background - 1e-3)) ++inside_not_dark;
      if (d > 10 + 0.71 && std::abs(v - im.background) > 1e-4) ++outside_dark;
      if (v < im.background - 1e-4) rmax = std::max(rmax, d);
    }
  EXPECT_EQ(inside_not_dark, 0);
  EXPECT_EQ(outside_dark, 0);
  EXPECT_GT(rmax, 10 - 0.71);  // a thin sheet would give 9.8 px (sqrt(0.25 - h^2) d)
  // The area is the integral of the occupancy: (1/t) int_slab pi (r^2 - (y - h)^2) dy.
  const double t = 0.5, r = 0.5;
  double area = 0;
  for (int y = 0; y < f.rows; ++y)
    for (int x = 0; x < f.cols; ++x)
      area += (im.background - f.at<double>(y, x)) / (im.background - im.particle);
  EXPECT_NEAR(area / (std::numbers::pi * (r * r - h * h - t * t / 12) * kPpd * kPpd), 1.0, 0.003);
}

TEST(RenderSheet, SameSeedSameImageOtherSeedOrFrameOtherNoise) {
  SheetImaging im = imaging(48, 56);
  im.snr = 10;
  im.bit_depth = 8;
  const std::vector<SheetParticle> p = {at_pixel(im, 1, 20.3, 25.2, 0.1)};
  const cv::Mat a = render_sheet(p, im, 3), b = render_sheet(p, im, 3);
  EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0);
  const cv::Mat other_frame = render_sheet(p, im, 4);
  SheetImaging im2 = im;
  im2.seed = 2;
  const cv::Mat other_seed = render_sheet(p, im2, 3);
  // Different noise realisations: most pixels differ, but the same scene (means agree).
  auto differing = [](const cv::Mat& x, const cv::Mat& y) {
    cv::Mat d;
    cv::compare(x, y, d, cv::CMP_NE);
    return cv::countNonZero(d) / static_cast<double>(x.total());
  };
  EXPECT_GT(differing(a, other_frame), 0.5);
  EXPECT_GT(differing(a, other_seed), 0.5);
  EXPECT_NEAR(cv::mean(a)[0], cv::mean(other_seed)[0], 1.0);
  // Noise-free images do not depend on the frame.
  SheetImaging clean = imaging(48, 56);
  EXPECT_EQ(cv::norm(render_sheet(p, clean, 0), render_sheet(p, clean, 9), cv::NORM_INF), 0.0);
}

TEST(RenderSheet, SnrSetsTheNoiseAtTheBackgroundLevel) {
  for (double snr : {5.0, 20.0, 50.0}) {
    SheetImaging im = imaging(160, 200);
    im.blur = 0;  // white noise
    im.snr = snr;
    // At snr 5 and background 0.8 the noise (0.14 of full scale) saturates 8 % of the pixels at full scale,
    // which lowers the measured std by 8 %: a background of 0.5 keeps the test free of clipping (and puts it
    // in the Poisson branch, under 50 electrons).
    if (snr == 5) im.background = 0.5;
    const cv::Mat f = full_scale(render_sheet({}, im, 0));
    cv::Scalar mean, sd;
    cv::meanStdDev(f, mean, sd);
    const double ratio = sd[0] / (im.background - im.particle) * snr;
    std::cout << "[ measured ] snr " << snr << ": noise std x snr / contrast = " << ratio << "\n";
    EXPECT_NEAR(ratio, 1.0, 0.1);                    // measured 1.001 .. 1.008
    EXPECT_NEAR(mean[0], im.background, 0.2 / snr);  // shot noise is unbiased
  }
  // With read noise, the full well is raised so that the total noise still gives the snr.
  SheetImaging im = imaging(160, 200);
  im.blur = 0;
  im.snr = 20;
  im.read_noise = 30;
  cv::Scalar mean, sd;
  cv::meanStdDev(full_scale(render_sheet({}, im, 0)), mean, sd);
  EXPECT_NEAR(sd[0] / (im.background - im.particle) * im.snr, 1.0, 0.1);
  EXPECT_GT(im.effective_full_well(), [&] {
    SheetImaging q = im;
    q.read_noise = 0;
    return q.effective_full_well();
  }());
}

TEST(RenderSheet, BitDepthSetsTheImageType) {
  SheetImaging im = imaging(20, 24);
  im.bit_depth = 16;
  EXPECT_EQ(render_sheet({}, im, 0).type(), CV_16U);
  im.bit_depth = 8;
  const cv::Mat m = render_sheet({}, im, 0);
  EXPECT_EQ(m.type(), CV_8U);
  EXPECT_EQ(m.rows, 20);
  EXPECT_EQ(m.cols, 24);
  EXPECT_EQ(m.at<std::uint8_t>(5, 5), static_cast<std::uint8_t>(std::lround(im.background * 255)));
}

TEST(RenderSheet, CheckRefusesImpossibleImaging) {
  const SheetImaging good = imaging(20, 24);
  EXPECT_NO_THROW(good.check("test"));
  auto refuses = [&](auto change, const char* field) {
    SheetImaging im = good;
    change(im);
    expect_input_error([&] { im.check("render options"); }, {"render options", field});
  };
  refuses([](SheetImaging& m) { m.snr = -1; }, "imaging.snr");
  refuses([](SheetImaging& m) { m.bit_depth = 12; }, "imaging.bit_depth");
  refuses([](SheetImaging& m) { m.rows = 0; }, "imaging.rows");
  refuses([](SheetImaging& m) { m.cols = 70000; }, "imaging.cols");
  refuses([](SheetImaging& m) { m.background = 0; }, "imaging.background");
  refuses([](SheetImaging& m) { m.particle = m.background; }, "imaging.particle");
  refuses([](SheetImaging& m) { m.blur = -0.1; }, "imaging.blur");
  refuses([](SheetImaging& m) { m.illumination = 1; }, "imaging.illumination");
  refuses([](SheetImaging& m) { m.spots = -1; }, "imaging.spots");
  refuses([](SheetImaging& m) { m.spot_radius = 0; }, "imaging.spot_radius");
  refuses([](SheetImaging& m) { m.supersample = 0; }, "imaging.supersample");
  refuses([](SheetImaging& m) { m.full_well = std::nan(""); }, "imaging.full_well");
  refuses([](SheetImaging& m) { m.read_noise = 5; }, "imaging.full_well");  // read noise needs a full well
  refuses([](SheetImaging& m) { m.camera.px_per_d = 0; }, "px_per_d");
  refuses([](SheetImaging& m) { m.camera.sheet.thickness = 0; }, "sheet thickness");
}

// ---------------------------------------------------------------------------------------------------------
// Background correction (Background.hpp): dark particles (b = 0.8, p = 0.1, feature contrast 1 - p/b =
// 0.875) under an illumination that rises 2.5-fold from the left edge to the right.

namespace {

constexpr double kB = 0.8, kP = 0.1, kContrast = 1 - kP / kB;

double light(int col, int cols) {
  return 0.4 + 0.6 * col / (cols - 1.0);
}

// Raw frame (CV_32F) with dark discs of radius R at the given centres under the gradient illumination.
cv::Mat lit_frame(int rows, int cols, const std::vector<std::array<double, 2>>& centres, double R,
                  bool gradient = true) {
  cv::Mat occ(rows, cols, CV_32F, cv::Scalar(0));
  for (const auto& c : centres) add_disc(occ, c[0], c[1], R, 1.0);
  cv::Mat f(rows, cols, CV_32F);
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c)
      f.at<float>(r, c) = static_cast<float>((gradient ? light(c, cols) : 1.0) *
                                             (kB - (kB - kP) * std::min(1.0f, occ.at<float>(r, c))));
  return f;
}

}  // namespace

// Issue 17 (I/O speed): the temporal background hands its sampled frames on (the tracking pass takes them
// instead of decoding them again). They must be the frames the sequence's indices name, exactly as
// ImageSequence::read gives them, with an unreadable sample left out (a gap), and the background the same as
// without handing them on. 20 frames, 6 samples: indices 0, 3, 7, 11, 15, 19; frame 7 is damaged.
TEST(BackgroundCorrection, SampledFramesAreHandedOnExactlyAsRead) {
  ScratchDir dir;
  const int n = 20;
  for (int k = 0; k < n; ++k) {
    cv::Mat grey;
    lit_frame(40, 90, {{20.2, 10.0 + 3.5 * k}}, 8).convertTo(grey, CV_16U, 65535.0);
    write_image_atomic(dir.file(fmt::format("img_{:02d}.png", k)), grey);
  }
  {
    std::ofstream bad(dir.file("img_07.png"), std::ios::binary | std::ios::trunc);
    bad << "not a png";
  }
  const ImageSequence seq(dir.file("img_%02d.png"));
  BackgroundOptions opts;
  opts.samples = 6;
  Background handing(opts, Polarity::DarkOnBright, 16), keeping(opts, Polarity::DarkOnBright, 16);
  std::vector<std::pair<std::size_t, cv::Mat>> decoded;
  handing.prepare(seq, &decoded);
  keeping.prepare(seq);
  std::vector<std::size_t> index;
  for (const auto& [k, frame] : decoded) {
    index.push_back(k);
    const cv::Mat again = seq.read(k);
    ASSERT_EQ(frame.type(), CV_32F);
    ASSERT_EQ(frame.size(), again.size());
    EXPECT_EQ(cv::norm(frame, again, cv::NORM_INF), 0.0) << "frame " << k;
  }
  EXPECT_EQ(index, (std::vector<std::size_t>{0, 3, 11, 15, 19}));
  ASSERT_EQ(handing.background().size(), keeping.background().size());
  EXPECT_EQ(cv::norm(handing.background(), keeping.background(), cv::NORM_INF), 0.0);
}

TEST(BackgroundCorrection, TemporalRemovesAStrongIlluminationGradient) {
  const int rows = 60, cols = 200, n = 12;
  const double R = 8;
  std::vector<cv::Mat> frames;
  std::vector<double> at;
  for (int k = 0; k < n; ++k) {
    at.push_back(40 + 120.0 * k / (n - 1));
    frames.push_back(lit_frame(rows, cols, {{30.3, at.back()}}, R));
  }
  Background bg({}, Polarity::DarkOnBright, 20);
  bg.prepare(frames);
  ASSERT_EQ(bg.background().size(), frames[0].size());
  // The estimate is the lit fluid itself, b L(col) (the disc never stays), away from the left border: there
  // the closing (radius 15 px) sees the reflected, falling illumination and overestimates it (see the report
  // in BackgroundCorrection.ClosingBiasAtTheDimBorder).
  double worst = 0;
  for (int r = 0; r < rows; ++r)
    for (int c = 16; c < cols; ++c)
      worst = std::max(worst, std::abs(bg.background().at<float>(r, c) / (kB * light(c, cols)) - 1));
  EXPECT_LT(worst, 1e-4);  // measured 1e-7
  cv::Mat left, right;
  bg.feature(frames.front(), left);
  bg.feature(frames.back(), right);
  ASSERT_EQ(left.type(), CV_32F);
  const double in_left = ring_mean(left, 30.3, at.front(), 0, R - 1.5);
  const double in_right = ring_mean(right, 30.3, at.back(), 0, R - 1.5);
  EXPECT_NEAR(in_left, kContrast, 0.01);
  EXPECT_NEAR(in_right, kContrast, 0.01);
  EXPECT_NEAR(in_left / in_right, 1.0, 0.02);  // the raw disc is 1.7 times darker on the right
  const cv::Rect interior(16, 0, cols - 16, rows);
  EXPECT_NEAR(ring_mean(left(interior), 30.3, at.front() - 16, R + 1.5, 1e9), 0.0, 1e-4);
  EXPECT_NEAR(ring_mean(right(interior), 30.3, at.back() - 16, R + 1.5, 1e9), 0.0, 1e-4);
  // The feature is proportional to occupancy: its sum is the contrast times the disc area.
  EXPECT_NEAR(cv::sum(left(interior))[0] / (kContrast * std::numbers::pi * R * R), 1.0, 0.01);
}

// Suspicious behaviour, measured (not a failure): a closing with cv::BORDER_REPLICATE reads an illumination
// that falls towards an image border as a valley and overestimates it within one closing radius of that
// border. The temporal background's clear-pixel test uses such a closing as its reference, so near the dim
// border (here 2.5-fold over the image) no sample is clear and the spatial fill, from the brighter pixels
// inside, is ~11 % too bright (the fluid there reads as feature ~0.1). The test pins the size of the effect
// (a change either way is worth a look) and that it stays within the closing radius.
TEST(BackgroundCorrection, ClosingBiasAtTheDimBorder) {
  const int rows = 40, cols = 200, n = 6;
  std::vector<cv::Mat> frames;
  for (int k = 0; k < n; ++k) frames.push_back(lit_frame(rows, cols, {{20, 60 + 20.0 * k}}, 8));
  Background bg({}, Polarity::DarkOnBright, 20);
  bg.prepare(frames);
  const double at_border = bg.background().at<float>(20, 0) / (kB * light(0, cols)) - 1;
  const double inside = bg.background().at<float>(20, 16) / (kB * light(16, cols)) - 1;
  std::cout << "[ measured ] temporal background at the dim border: " << at_border << " (relative), at 16 px "
            << inside << "\n";
  EXPECT_LT(at_border, 0.15);  // measured +0.11 (before the clear-pixel test: +0.113)
  EXPECT_LT(std::abs(inside), 1e-4);
}

// A dense packing drifting slowly (issue 17: 0.2 px per frame): over 100 frames it moves by about one
// spacing, so many pixels are clear (no disc on them) in only a few percent of the frames. A high percentile
// of all samples was then a disc-edge value at ~16 % of the pixels. The background is now each pixel's clear
// samples (those within noise of the frame's own closing), and pixels clear in fewer than 5 % of the samples
// take a spatial estimate from the well-covered background around them; the coverage is reported.
TEST(BackgroundCorrection, SlowDriftDensePackingPixelsRarelyUncovered) {
  const int rows = 120, cols = 160, n = 100;
  const double R = 9, spacing = 20.4;  // area fraction of the discs 0.71
  std::mt19937_64 rng(5);
  std::normal_distribution<double> gauss(0, 1);
  const double noise = (kB - kP) / 20;  // SNR 20 at the background level
  std::vector<cv::Mat> frames;
  for (int k = 0; k < n; ++k) {
    std::vector<std::array<double, 2>> centres;
    for (int j = -2; j * spacing * 0.866 < rows + 2 * spacing; ++j)
      for (int i = -2; i * spacing < cols + 2 * spacing; ++i)
        centres.push_back({j * spacing * 0.866 + 0.2 * k, i * spacing + (j % 2 ? spacing / 2 : 0) + 0.03 * k});
    cv::Mat f = lit_frame(rows, cols, centres, R);
    for (int r = 0; r < rows; ++r)
      for (int c = 0; c < cols; ++c) f.at<float>(r, c) += static_cast<float>(noise * gauss(rng));
    frames.push_back(f);
  }
  Background bg({}, Polarity::DarkOnBright, 20);
  bg.prepare(frames);
  // The 90th percentile of a pixel's fluid samples is the fluid plus 1.28 noise sigmas, everywhere (a
  // uniform offset, harmless: the refinement fits each particle's local background). Errors are measured
  // from that, in units of the noise.
  std::vector<double> err;
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c)
      err.push_back(std::abs(bg.background().at<float>(r, c) - kB * light(c, cols) - 1.2816 * noise) / noise);
  std::sort(err.begin(), err.end());
  const double p50 = err[err.size() / 2], p99 = err[err.size() * 99 / 100], worst = err.back();
  const BackgroundCoverage& cov = bg.coverage();
  std::cout << "[ measured ] slow drift, 100 frames: |B - B_true - 1.28 sigma| / sigma median " << p50
            << ", p99 " << p99 << ", max " << worst << "; " << cov.describe() << "\n";
  // Before (the 90th percentile of all samples, then a closing's hole filling): median 0.64, p99 3.41,
  // max 6.33 sigma. What remains is the statistical error of a percentile of ~20 clear samples.
  EXPECT_LT(p99, 2.0);    // measured 1.23-1.29
  EXPECT_LT(worst, 4.0);  // measured 2.06
  EXPECT_EQ(cov.samples, n);
  EXPECT_GT(cov.median_clear_fraction, 0.1);  // 29 % of the area is fluid; edges and noise take some
  EXPECT_LT(cov.median_clear_fraction, 0.35);
  EXPECT_LT(cov.filled_fraction, 0.05);
  EXPECT_NE(cov.describe().find("spatial estimate"), std::string::npos);
}

TEST(BackgroundCorrection, TemporalClosingRecoversAStaticParticle) {
  const int rows = 60, cols = 200, n = 10;
  const double R = 9.5;  // below the closing radius 0.75 d = 15 px
  std::vector<cv::Mat> frames;
  for (int k = 0; k < n; ++k) frames.push_back(lit_frame(rows, cols, {{30, 60.4}, {30, 100 + 8.0 * k}}, R));
  Background bg({}, Polarity::DarkOnBright, 20);
  bg.prepare(frames);
  cv::Mat f;
  bg.feature(frames[0], f);
  // The static disc is covered in every frame: only the closing gives the fluid's brightness there.
  std::cout << "[ measured ] static disc through the closing: feature " << ring_mean(f, 30, 60.4, 0, R - 1.5)
            << " (contrast " << kContrast << ")\n";
  EXPECT_NEAR(ring_mean(f, 30, 60.4, 0, R - 1.5), kContrast, 0.03);
  EXPECT_NEAR(ring_mean(f, 30, 60.4, R + 1.5, R + 6), 0.0, 0.01);
  // The static disc's pixels are never clear: they take the spatial estimate, and the coverage says so
  // (with the disc's rim and the dim left border, see ClosingBiasAtTheDimBorder: measured 3.0 disc areas).
  const double disc_fraction = std::numbers::pi * R * R / (rows * cols);
  EXPECT_GT(bg.coverage().filled_fraction, 0.8 * disc_fraction);
  EXPECT_LT(bg.coverage().filled_fraction, 4.0 * disc_fraction);
  // Without the closing (radius 1 px) the static disc would vanish from the feature image.
  BackgroundOptions no_close;
  no_close.radius_px = 1;
  Background bare(no_close, Polarity::DarkOnBright, 20);
  bare.prepare(frames);
  bare.feature(frames[0], f);
  EXPECT_LT(ring_mean(f, 30, 60.4, 0, R - 1.5), 0.1);
}

TEST(BackgroundCorrection, SpatialClosingWorksOnASingleFrame) {
  const int rows = 80, cols = 200;
  const double R = 9.5;
  const std::vector<std::array<double, 2>> discs = {{40.2, 40.7}, {40.2, 60.9}, {35.5, 120.1}, {45, 160.3}};
  const cv::Mat frame = lit_frame(rows, cols, discs, R);
  BackgroundOptions o;
  o.method = BackgroundMethod::Spatial;
  Background bg(o, Polarity::DarkOnBright, 20);
  bg.prepare(std::vector<cv::Mat>{});  // nothing to prepare for a spatial background
  cv::Mat f;
  bg.feature(frame, f);
  for (const auto& d : discs) EXPECT_NEAR(ring_mean(f, d[0], d[1], 0, R - 1.5), kContrast, 0.03);
  // Background away from the discs and from the left border (the closing and then its box blur, 15 px each,
  // see the falling illumination reflected there: BackgroundCorrection.ClosingBiasAtTheDimBorder).
  double worst = 0, mean = 0;
  int n = 0, wr = 0, wc = 0;
  for (int r = 0; r < rows; ++r)
    for (int c = 32; c < cols; ++c) {
      bool near_disc = false;
      for (const auto& d : discs) near_disc |= std::hypot(r - d[0], c - d[1]) < R + 2;
      if (near_disc) continue;
      const double v = f.at<float>(r, c);
      mean += v, ++n;
      if (std::abs(v) > worst) worst = std::abs(v), wr = r, wc = c;
    }
  std::cout << "[ measured ] spatial background: worst |feature| on the fluid " << worst << " at (" << wr
            << ", " << wc << "), mean " << mean / n << "\n";
  EXPECT_LT(worst, 0.03);  // measured 0.022
  EXPECT_LT(std::abs(mean / n), 0.005);
}

TEST(BackgroundCorrection, BrightOnDarkPolarity) {
  // Bright particles (0.7) on a dark background (0.1): feature = I - B = 0.6 inside, 0 outside.
  const int rows = 60, cols = 160, n = 10;
  const double R = 8;
  std::vector<cv::Mat> frames;
  for (int k = 0; k < n; ++k) {
    cv::Mat f(rows, cols, CV_32F, cv::Scalar(0.1));
    add_disc(f, 30.4, 20 + 12.0 * k, R, 0.6);
    frames.push_back(f);
  }
  Background temporal({}, Polarity::BrightOnDark, 20);
  temporal.prepare(frames);
  EXPECT_NEAR(cv::mean(temporal.background())[0], 0.1, 1e-5);
  cv::Mat f;
  temporal.feature(frames[3], f);
  EXPECT_NEAR(ring_mean(f, 30.4, 56, 0, R - 1.5), 0.6, 0.005);
  EXPECT_NEAR(ring_mean(f, 30.4, 56, R + 1.5, 1e9), 0.0, 1e-4);
  BackgroundOptions o;
  o.method = BackgroundMethod::Spatial;
  Background spatial(o, Polarity::BrightOnDark, 20);
  spatial.feature(frames[3], f);
  EXPECT_NEAR(ring_mean(f, 30.4, 56, 0, R - 1.5), 0.6, 0.01);
  EXPECT_NEAR(ring_mean(f, 30.4, 56, R + 1.5, 40), 0.0, 0.01);
  // None: the frame itself (bright-on-dark) or its complement (dark-on-bright).
  o.method = BackgroundMethod::None;
  Background none(o, Polarity::BrightOnDark, 20);
  none.feature(frames[3], f);
  EXPECT_EQ(cv::norm(f, frames[3], cv::NORM_INF), 0.0);
  Background none_dark(o, Polarity::DarkOnBright, 20);
  none_dark.feature(frames[3], f);
  EXPECT_NEAR(f.at<float>(0, 0), 0.9, 1e-6);
}

TEST(BackgroundCorrection, RefusesImpossibleOptionsAndMismatchedFrames) {
  auto refuses = [](BackgroundOptions o, double d, const char* field) {
    expect_input_error([&] { Background(o, Polarity::DarkOnBright, d); }, {field});
  };
  BackgroundOptions o;
  o.percentile = 40;
  refuses(o, 20, "background.percentile");
  o = {};
  o.percentile = 100.5;
  refuses(o, 20, "background.percentile");
  o = {};
  o.samples = 2;
  refuses(o, 20, "background.samples");
  o = {};
  o.radius_px = -1;
  refuses(o, 20, "background.radius_px");
  o = {};
  refuses(o, 0, "px_per_d");
  o.method = BackgroundMethod::File;
  refuses(o, 20, "background.file");

  Background bg({}, Polarity::DarkOnBright, 20);
  expect_input_error([&] { bg.prepare(std::vector<cv::Mat>{}); }, {"frames"});
  cv::Mat out;
  EXPECT_THROW(bg.feature(cv::Mat(10, 10, CV_32F, cv::Scalar(0.5)), out), std::logic_error);  // no prepare
  bg.prepare(std::vector<cv::Mat>(3, cv::Mat(10, 12, CV_32F, cv::Scalar(0.5))));
  expect_input_error([&] { bg.feature(cv::Mat(10, 10, CV_32F, cv::Scalar(0.5)), out); }, {"frame size"});
}

// ---------------------------------------------------------------------------------------------------------
// Peak finding (PeakFinder.hpp), on feature images drawn here: flat discs of contrast 0.875 on 0.

TEST(PeakFinding, IsolatedDiscsOfEverySizeAreFoundOnce) {
  const int rows = 200, cols = 240;
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-0.5, 0.5);
  for (double noise : {0.0, 0.05}) {
    cv::Mat f = noise > 0 ? gaussian_noise(rows, cols, noise, 3) : cv::Mat(rows, cols, CV_32F, cv::Scalar(0));
    std::vector<std::array<double, 2>> at;
    int k = 0;
    for (int i = 0; i < 4; ++i)
      for (int j = 0; j < 5; ++j, ++k) {
        at.push_back({30 + 45.0 * i + 3 * u(rng), 28 + 46.0 * j + 3 * u(rng)});
        add_disc(f, at.back()[0], at.back()[1], 6 + (k % 5), kContrast);  // radius 6..10 px (0.3..0.5 d)
      }
    PeakFinder pf({});
    const std::vector<Peak> peaks = pf.find(f);
    EXPECT_EQ(peaks.size(), at.size()) << "noise " << noise;
    std::vector<int> hits(at.size(), 0);
    double worst = 0;
    for (const Peak& p : peaks) {
      int best = -1;
      double b = 1e9;
      for (std::size_t i = 0; i < at.size(); ++i) {
        const double d = std::hypot(p.row - at[i][0], p.col - at[i][1]);
        if (d < b) b = d, best = static_cast<int>(i);
      }
      hits[best] += 1;
      worst = std::max(worst, b);
      EXPECT_GT(p.snr, noise > 0 ? 5.0 : 1e6);
    }
    for (std::size_t i = 0; i < at.size(); ++i) EXPECT_EQ(hits[i], 1) << "disc " << i << " noise " << noise;
    std::cout << "[ measured ] peaks at noise " << noise << ": worst distance to the centre " << worst
              << " px (scale " << pf.scale() << ")\n";
    EXPECT_LT(worst, pf.scale());  // within one reduced pixel (3 px); measured 2.0 px (noise-free), 1.7 px
    // Strongest first.
    for (std::size_t i = 1; i < peaks.size(); ++i) EXPECT_GE(peaks[i - 1].response, peaks[i].response);
  }
}

TEST(PeakFinding, PureNoiseGivesNoPeaks) {
  for (unsigned seed = 1; seed <= 3; ++seed) {
    PeakFinder pf({});
    const cv::Mat f = gaussian_noise(200, 240, 0.05, seed);
    EXPECT_EQ(pf.find(f).size(), 0u) << "seed " << seed;
    EXPECT_NEAR(pf.pixel_noise() / 0.05, 1.0, 0.05);
  }
  PeakFinder pf({});
  EXPECT_EQ(pf.find(cv::Mat(120, 140, CV_32F, cv::Scalar(0))).size(), 0u);      // empty
  EXPECT_EQ(pf.find(cv::Mat(120, 140, CV_32F, cv::Scalar(0.875))).size(), 0u);  // flat
}

TEST(PeakFinding, TouchingDiscsGiveTwoPeaksAndMinSeparationMergesThem) {
  for (double angle : {0.0, 0.5, 1.2}) {
    cv::Mat f = gaussian_noise(100, 120, 0.02, 5);
    const double r0 = 50.3, c0 = 45.6, r1 = r0 + 20 * std::sin(angle), c1 = c0 + 20 * std::cos(angle);
    add_disc(f, r0, c0, 10, kContrast);
    add_disc(f, r1, c1, 10, kContrast);  // 20 px apart: the discs touch
    PeakFinder pf({});
    const auto peaks = pf.find(f);
    ASSERT_EQ(peaks.size(), 2u) << "angle " << angle;
    const bool straight = std::hypot(peaks[0].row - r0, peaks[0].col - c0) < 3;
    const Peak& a = straight ? peaks[0] : peaks[1];
    const Peak& b = straight ? peaks[1] : peaks[0];
    EXPECT_LT(std::hypot(a.row - r0, a.col - c0), 3.0);
    EXPECT_LT(std::hypot(b.row - r1, b.col - c1), 3.0);
    PeakOptions wide;
    wide.min_separation = 25;
    PeakFinder merged(wide);
    EXPECT_EQ(merged.find(f).size(), 1u) << "angle " << angle;
  }
}

TEST(PeakFinding, RobustPixelNoise) {
  for (double sigma : {0.01, 0.05}) {
    cv::Mat f = gaussian_noise(200, 240, sigma, 17);
    EXPECT_NEAR(robust_pixel_noise(f) / sigma, 1.0, 0.05);  // measured 0.99, 1.00
    // Robust to a few particles: the same noise with 20 isolated discs.
    cv::Mat sparse = f.clone();
    for (int i = 0; i < 4; ++i)
      for (int j = 0; j < 5; ++j) add_disc(sparse, 30 + 45.0 * i, 28 + 46.0 * j, 9, kContrast);
    const double s_sparse = robust_pixel_noise(sparse) / sigma;
    // A dense field of touching discs: every row crosses ~22 anti-aliased disc edges, whose differences are
    // outliers to the median. The estimate is then too high: measured x1.31 at sigma 0.01 (snr 90), x1.23 at
    // sigma 0.05 (snr 18). Pinned here (it sets the peak threshold and the centroid's sigma).
    cv::Mat dense = f.clone();
    for (int i = 0; i < 9; ++i)
      for (int j = 0; j < 11; ++j) add_disc(dense, 12 + 21.0 * i, 12 + 21.0 * j, 10, kContrast);
    const double s_dense = robust_pixel_noise(dense) / sigma;
    std::cout << "[ measured ] robust_pixel_noise / sigma at sigma " << sigma << ": isolated discs "
              << s_sparse << ", dense discs " << s_dense << "\n";
    EXPECT_NEAR(s_sparse, 1.0, 0.08);
    EXPECT_GT(s_dense, 0.95);
    EXPECT_LT(s_dense, 1.45);
  }
}

TEST(PeakFinding, RefusesImpossibleOptions) {
  auto refuses = [](auto change, const char* field) {
    PeakOptions o;
    change(o);
    expect_input_error([&] { PeakFinder p(o); }, {"tracking configuration", field});
  };
  refuses([](PeakOptions& o) { o.diameter_px = 3; }, "px_per_d");
  refuses([](PeakOptions& o) { o.min_separation = -1; }, "detect.min_separation");
  refuses([](PeakOptions& o) { o.min_snr = -1; }, "detect.min_snr");
  refuses([](PeakOptions& o) { o.min_fraction = 1; }, "detect.min_fraction");
  refuses([](PeakOptions& o) { o.scale = 17; }, "detect.scale");
}

// ---------------------------------------------------------------------------------------------------------
// Sub-pixel refinement (Refiner.hpp), on rendered discs (PSF blur 0.6 px) with the ideal feature image.

namespace {

RefineOptions refine_options(Refinement m) {
  RefineOptions o;
  o.method = m;
  o.diameter_px = kPpd;
  return o;
}

struct Errors {
  double rms = 0, worst = 0;
  int n = 0;
};

// Errors of the detections nearest each truth (the first `count` truth entries if count >= 0).
Errors errors(const Detections& d, const std::vector<SheetTruth>& truth, std::size_t count = SIZE_MAX) {
  Errors e;
  double s2 = 0;
  for (std::size_t i = 0; i < std::min(count, truth.size()); ++i) {
    const Detection* x = nearest(d, truth[i].row, truth[i].col);
    if (!x) continue;
    const double er = x->row - truth[i].row, ec = x->col - truth[i].col;
    s2 += er * er + ec * ec;
    e.worst = std::max({e.worst, std::abs(er), std::abs(ec)});
    ++e.n;
  }
  e.rms = e.n ? std::sqrt(s2 / (2 * e.n)) : 0;
  return e;
}

}  // namespace

TEST(Refinement, IsolatedDiscAtSubPixelPositions) {
  SheetImaging im = imaging(180, 220);
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(0, 1), hh(-0.35, 0.35);
  std::vector<SheetParticle> p;
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 5; ++j)
      p.push_back(at_pixel(im, 5 * i + j, 25 + 42 * i + u(rng), 25 + 42 * j + u(rng), hh(rng)));
  std::vector<SheetTruth> truth;
  const cv::Mat f = ideal_feature(render_sheet(p, im, 0, &truth), im);
  ASSERT_EQ(truth.size(), p.size());
  const std::vector<Peak> peaks = peaks_near(truth, 1.0, 9);  // start up to 1 px off, as peak finding does
  Refiner centroid(refine_options(Refinement::Centroid)), ls(refine_options(Refinement::LeastSquares));
  const Detections dc = centroid.refine(f, peaks, 0), dl = ls.refine(f, peaks, 0);
  ASSERT_EQ(dc.size(), peaks.size());
  ASSERT_EQ(dl.size(), peaks.size());
  const Errors ec = errors(dc, truth), el = errors(dl, truth);
  std::cout << "[ measured ] isolated, noise-free: centroid worst " << ec.worst << " px, least squares worst "
            << el.worst << " px; edge width " << ls.edge_width() << " px\n";
  EXPECT_LT(ec.worst, 0.02);  // measured 0.003 px
  EXPECT_LT(el.worst, 0.01);  // measured 0.003 px
  // The fitted radius is the cross-section radius; the edge width is that of the PSF (0.6 px blur and the
  // pixel: sqrt(0.6^2 + 1/12) = 0.66 px for a Gaussian edge).
  for (const SheetTruth& t : truth) {
    const Detection* x = nearest(dl, t.row, t.col);
    EXPECT_NEAR(x->radius, t.section_radius * kPpd, 0.1);
    EXPECT_NEAR(nearest(dc, t.row, t.col)->radius, t.section_radius * kPpd, 0.5);
  }
  EXPECT_NEAR(ls.edge_width(), 0.66, 0.15);
}

TEST(Refinement, LeastSquaresRemovesTheBiasOfTouchingNeighbours) {
  // Six triplets: a centre disc touching two neighbours on one side (1.02 d apart, 60 degrees apart), each
  // triplet turned and shifted by a sub-pixel amount.
  SheetImaging im = imaging(170, 250);
  std::mt19937_64 rng(21);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<SheetParticle> p;
  std::vector<std::array<double, 2>> centres;
  for (int k = 0; k < 6; ++k) {
    const double row = 50 + 75 * (k / 3) + u(rng), col = 50 + 80 * (k % 3) + u(rng);
    const double a = 2 * std::numbers::pi * k / 6 + 0.3 * u(rng), s = 1.02 * kPpd;
    centres.push_back({row, col});
    p.push_back(at_pixel(im, 3 * k, row, col, 0.0));
    p.push_back(at_pixel(im, 3 * k + 1, row + s * std::sin(a), col + s * std::cos(a), 0.05));
    p.push_back(at_pixel(im, 3 * k + 2, row + s * std::sin(a + std::numbers::pi / 3),
                         col + s * std::cos(a + std::numbers::pi / 3), -0.05));
  }
  std::vector<SheetTruth> truth;
  const cv::Mat f = ideal_feature(render_sheet(p, im, 0, &truth), im);
  ASSERT_EQ(truth.size(), p.size());
  std::vector<SheetTruth> centre_truth;
  for (const SheetTruth& t : truth)
    if (t.id % 3 == 0) centre_truth.push_back(t);
  const std::vector<Peak> peaks = peaks_near(truth, 1.0, 4);
  Refiner centroid(refine_options(Refinement::Centroid)), ls(refine_options(Refinement::LeastSquares));
  const Detections dc = centroid.refine(f, peaks, 0), dl = ls.refine(f, peaks, 0);
  const Errors ec = errors(dc, centre_truth), el = errors(dl, centre_truth);
  const Errors all_c = errors(dc, truth), all_l = errors(dl, truth);
  std::cout << "[ measured ] touching neighbours on one side, noise-free: centre disc centroid rms " << ec.rms
            << " worst " << ec.worst << " px; least squares rms " << el.rms << " worst " << el.worst
            << " px; all discs centroid worst " << all_c.worst << ", least squares worst " << all_l.worst
            << "\n";
  // Measured: centre discs centroid rms 0.010, worst 0.020 px; least squares rms 0.003, worst 0.005 px; over
  // all 18 discs centroid worst 0.032, least squares 0.005 px. The tolerance on least squares is below the
  // centroid's worst error, so a least squares that fell back to the centroid fails.
  EXPECT_LT(el.worst, 0.015);
  EXPECT_LT(all_l.worst, 0.015);
  // The power diagram keeps the neighbours' discs out of the centroid's mask, but their blurred rims and the
  // centre disc's own rim on their side still shift it: a systematic error that least squares removes.
  EXPECT_GT(ec.rms, 2 * el.rms);
  EXPECT_GT(all_c.worst, 0.015);
}

TEST(Refinement, RefitAfterADroppedFitStaysLocalAndMatchesTheFullRefit) {
  // A hexagonal packing of flat discs (R = 9.7 px, 23 px apart), the one nearest the image centre larger (R =
  // 11.5 px) and found as two peaks 0.5 R either side of its centre (a disc larger than the template's core:
  // two maxima on its plateau, farther apart than the pre-fit merge's 0.4 (R_i + R_j)). Both fits land on
  // that disc; the smaller is dropped after the fits (a centre inside the other's disc), and the particles
  // that had it in their model are refitted (Refiner::refit_chain). The refit reaches only the chain of
  // neighbours that the change moves: the same positions as refitting every particle
  // (RefineOptions::refit_all), for a fraction of the fits.
  cv::Mat f(200, 300, CV_32F, cv::Scalar(0));
  const double a = 23.0;
  struct Disc {
    double row, col, R;
  };
  std::vector<Disc> truth;
  std::mt19937_64 rng(17);
  std::uniform_real_distribution<double> u(-0.3, 0.3);
  for (int i = 0; i * a * std::sqrt(3.0) / 2 + 22 < 200; ++i)
    for (int j = 0; j * a + 22 < 300; ++j) {
      const double row = 11 + i * a * std::sqrt(3.0) / 2 + u(rng), col = 11 + j * a + (i % 2) * a / 2 + u(rng);
      if (col + 11 > 300) continue;
      truth.push_back({row, col, 9.7});
    }
  std::size_t mid = 0;  // the disc nearest the image centre is the large one
  for (std::size_t k = 0; k < truth.size(); ++k)
    if (std::hypot(truth[k].row - 100, truth[k].col - 150) <
        std::hypot(truth[mid].row - 100, truth[mid].col - 150))
      mid = k;
  truth[mid].R = 11.5;
  for (const Disc& t : truth) add_disc(f, t.row, t.col, t.R, 1.0);
  f += gaussian_noise(f.rows, f.cols, 0.02, 3);
  std::vector<Peak> peaks;
  std::uniform_real_distribution<double> off(-1, 1);
  for (std::size_t k = 0; k < truth.size(); ++k)
    if (k != mid) peaks.push_back({truth[k].row + off(rng), truth[k].col + off(rng), 1, 100});
  peaks.push_back({truth[mid].row, truth[mid].col - 6, 1, 100});
  peaks.push_back({truth[mid].row, truth[mid].col + 6, 1, 90});
  const std::size_t n = truth.size();
  RefineOptions o = refine_options(Refinement::LeastSquares);
  o.diameter_max_px = 26;
  o.edge_margin = 0;  // every disc lies inside the image
  RefineOptions o_full = o;
  o.refit_all = false;  // the chain
  o_full.refit_all = true;
  Refiner local(o), full(o_full);
  local.refine(f, peaks, 0.02), full.refine(f, peaks, 0.02);  // the edge width is fitted on a first frame
  local.set_profiling(true), full.set_profiling(true);
  const Detections dl = local.refine(f, peaks, 0.02), df = full.refine(f, peaks, 0.02);
  ASSERT_EQ(dl.size(), n);
  ASSERT_EQ(df.size(), n);
  double worst = 0, diff = 0;
  for (const Disc& t : truth) {
    const Detection* x = nearest(dl, t.row, t.col);
    const Detection* y = nearest(df, t.row, t.col);
    worst = std::max({worst, std::abs(x->row - t.row), std::abs(x->col - t.col)});
    diff = std::max({diff, std::abs(x->row - y->row), std::abs(x->col - y->col)});
  }
  const std::size_t fits_local = local.times().fits, fits_full = full.times().fits;
  std::cout << "[ measured ] " << n << " discs, one dropped fit: worst error " << worst
            << " px, largest difference to the full refit " << diff << " px; fits " << fits_local
            << " (local) against " << fits_full << " (full refit)\n";
  // Measured: worst error 0.017 px (the sharp edges of add_disc against the logistic model, noise 0.02),
  // largest difference 5e-5 px, 247 fits against 454.
  EXPECT_LT(worst, 0.03);
  EXPECT_LT(diff, 1e-3);
  // Both fit the n + 1 starts twice; the full refit then fits the n survivors twice more, the local one
  // the dropped fit's neighbours (and any fit whose neighbours moved by more than kChainMove).
  EXPECT_EQ(fits_full, 2 * (n + 1) + 2 * n);
  EXPECT_GT(fits_local, 2 * (n + 1));
  EXPECT_LT(fits_local, 2 * (n + 1) + n / 2);  // less than a quarter of the full refit's extra fits
}

TEST(Refinement, ReportedUncertaintyMatchesTheScatterOverNoiseRealisations) {
  SheetImaging im = imaging(130, 170);
  im.snr = 20;
  im.bit_depth = 8;
  std::mt19937_64 rng(8);
  std::uniform_real_distribution<double> u(0, 1), hh(-0.3, 0.3);
  std::vector<SheetParticle> p;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 4; ++j)
      p.push_back(at_pixel(im, 4 * i + j, 22 + 42 * i + u(rng), 22 + 42 * j + u(rng), hh(rng)));
  const int realisations = 40;
  for (Refinement m : {Refinement::LeastSquares, Refinement::Centroid}) {
    Refiner refiner(refine_options(m));
    std::vector<double> s1(2 * p.size(), 0), s2(2 * p.size(), 0), sig2(2 * p.size(), 0);
    std::vector<SheetTruth> truth;
    for (int k = 0; k < realisations; ++k) {
      truth.clear();
      const cv::Mat f = ideal_feature(render_sheet(p, im, k, &truth), im);
      ASSERT_EQ(truth.size(), p.size());
      const Detections d = refiner.refine(f, peaks_near(truth, 1.0, 100 + k), robust_pixel_noise(f));
      for (std::size_t i = 0; i < truth.size(); ++i) {
        const Detection* x = nearest(d, truth[i].row, truth[i].col);
        ASSERT_NE(x, nullptr);
        const double e[2] = {x->row - truth[i].row, x->col - truth[i].col};
        const double s[2] = {x->sigma_row, x->sigma_col};
        for (int a = 0; a < 2; ++a) {
          s1[2 * i + a] += e[a], s2[2 * i + a] += e[a] * e[a], sig2[2 * i + a] += s[a] * s[a];
          EXPECT_GT(s[a], 0);
        }
      }
    }
    // Pooled over discs and axes: the empirical variance about each disc's own mean, and the mean reported
    // variance.
    double var = 0, rep = 0;
    for (std::size_t i = 0; i < s1.size(); ++i) {
      const double mean = s1[i] / realisations;
      var += (s2[i] / realisations - mean * mean) * realisations / (realisations - 1.0);
      rep += sig2[i] / realisations;
    }
    const double ratio = std::sqrt(var / rep);
    std::cout << "[ measured ] " << to_string(m) << " at snr 20: empirical std " << std::sqrt(var / s1.size())
              << " px, reported " << std::sqrt(rep / s1.size()) << " px, ratio " << ratio << "\n";
    EXPECT_GT(ratio, 1 / 1.5);
    EXPECT_LT(ratio, 1.5);
  }
}

TEST(Refinement, RefusesImpossibleOptions) {
  auto refuses = [](auto change, const char* field) {
    RefineOptions o;
    change(o);
    expect_input_error([&] { Refiner r(o); }, {"tracking configuration", field});
  };
  refuses([](RefineOptions& o) { o.diameter_px = 2; }, "px_per_d");
  refuses([](RefineOptions& o) { o.centroid_iterations = 0; }, "refine.centroid_iterations");
  refuses([](RefineOptions& o) { o.tolerance = 0; }, "refine.tolerance");
  refuses([](RefineOptions& o) { o.mask_margin = -1; }, "refine.mask_margin");
  refuses([](RefineOptions& o) { o.sweeps = 0; }, "refine.sweeps");
  refuses([](RefineOptions& o) { o.iterations = 51; }, "refine.iterations");
  refuses([](RefineOptions& o) { o.edge_width = 6; }, "refine.edge_width");  // > D / 4
}

TEST(Refinement, NoPeaksNoDetections) {
  Refiner r(refine_options(Refinement::LeastSquares));
  EXPECT_TRUE(r.refine(cv::Mat(50, 50, CV_32F, cv::Scalar(0)), {}, 0.01).empty());
}

// ---------------------------------------------------------------------------------------------------------
// The tracking configuration (Tracker.hpp) and the render configuration (VirtualSheet.hpp).

namespace {

const char* kMinimal =
    "calibration:\n"
    "  px_per_d: 20\n"
    "  frame_interval_tau: 0.25\n"
    "  sheet_y: 1.4\n"
    "  sheet_thickness: 0.1\n"
    "  tau_seconds: 0.0129\n";

}  // namespace

TEST(TrackingConfig, MinimalConfigurationAndItsDefaults) {
  const TrackingConfig c = parse_tracking_config(kMinimal, "minimal.yaml");
  EXPECT_EQ(c.calibration.px_per_d, 20);
  EXPECT_EQ(c.calibration.frame_interval_tau, 0.25);
  EXPECT_EQ(c.calibration.plane, schema::Axes::XZ);
  EXPECT_EQ(c.calibration.sheet.position, 1.4);
  EXPECT_EQ(c.calibration.sheet.thickness, 0.1);
  EXPECT_EQ(c.calibration.tau_seconds, 0.0129);
  EXPECT_EQ(c.calibration.d_metres, 1e-3);
  EXPECT_EQ(c.calibration.time_origin, 0);
  EXPECT_TRUE(c.calibration.rows_downward);
  EXPECT_FALSE(c.calibration.columns_reversed);
  EXPECT_EQ(c.polarity, Polarity::DarkOnBright);
  EXPECT_EQ(c.background.method, BackgroundMethod::Temporal);
  EXPECT_EQ(c.refine.method, Refinement::LeastSquares);
  // Pixel options follow the calibration: diameters, and the linker's 0.5 d search and 0.35 d penalty.
  EXPECT_EQ(c.detect.diameter_px, 20);
  EXPECT_EQ(c.refine.diameter_px, 20);
  EXPECT_EQ(c.link.search_range, 10);
  EXPECT_EQ(c.link.unlinked_penalty, 7);
  EXPECT_EQ(c.text, kMinimal);
  // The calibration converts as documented: x = x0 - (row - row0) / ppd, h = h0 + (col - col0) / ppd.
  const auto xh = c.calibration.to_physical(40, 10);
  EXPECT_DOUBLE_EQ(xh[0], -2.0);
  EXPECT_DOUBLE_EQ(xh[1], 0.5);
  EXPECT_DOUBLE_EQ(c.calibration.time_of_frame(8), 2.0);
}

TEST(TrackingConfig, EveryKeyIsRead) {
  const std::string text =
      "calibration:\n"
      "  px_per_d: 16\n"
      "  frame_interval_tau: 0.5\n"
      "  time_origin: 3\n"
      "  sheet_plane: xy\n"
      "  sheet_z: 2.5\n"
      "  sheet_thickness: 0.2\n"
      "  origin_px: [10, 20]\n"
      "  origin_d: [30, 4]\n"
      "  rows_downward: false\n"
      "  columns_reversed: true\n"
      "  d_metres: 0.002\n"
      "  tau_seconds: 0.02\n"
      "polarity: bright_on_dark\n"
      "background: {method: spatial, percentile: 80, samples: 10, radius_px: 12}\n"
      "detect: {min_snr: 4, min_fraction: 0.3, min_separation: 9, scale: 2, small_templates: false}\n"
      "refine: {method: centroid, centroid_iterations: 7, tolerance: 0.01, mask_margin: 2, sweeps: 3,\n"
      "         iterations: 6, edge_width: 0.8}\n"
      "link: {search_range: 12, unlinked_penalty: 5, memory: 2, flow_cell: 30, initial_velocity: [1.5, -2],\n"
      "       estimate_initial_drift: false, predict: false}\n";
  const TrackingConfig c = parse_tracking_config(text, "all.yaml");
  const Calibration& k = c.calibration;
  EXPECT_EQ(k.px_per_d, 16);
  EXPECT_EQ(k.frame_interval_tau, 0.5);
  EXPECT_EQ(k.time_origin, 3);
  EXPECT_EQ(k.plane, schema::Axes::XY);
  EXPECT_EQ(k.sheet.position, 2.5);
  EXPECT_EQ(k.sheet.thickness, 0.2);
  EXPECT_EQ(k.origin_row, 10);
  EXPECT_EQ(k.origin_col, 20);
  EXPECT_EQ(k.x_at_origin, 30);
  EXPECT_EQ(k.h_at_origin, 4);
  EXPECT_FALSE(k.rows_downward);
  EXPECT_TRUE(k.columns_reversed);
  EXPECT_EQ(k.d_metres, 0.002);
  EXPECT_EQ(k.tau_seconds, 0.02);
  const auto xh = k.to_physical(26, 36);  // 1 d down (rows upward here) and 1 d across (reversed)
  EXPECT_DOUBLE_EQ(xh[0], 31);
  EXPECT_DOUBLE_EQ(xh[1], 3);
  EXPECT_EQ(c.polarity, Polarity::BrightOnDark);
  EXPECT_EQ(c.background.method, BackgroundMethod::Spatial);
  EXPECT_EQ(c.background.percentile, 80);
  EXPECT_EQ(c.background.samples, 10);
  EXPECT_EQ(c.background.radius_px, 12);
  EXPECT_EQ(c.detect.min_snr, 4);
  EXPECT_EQ(c.detect.min_fraction, 0.3);
  EXPECT_EQ(c.detect.min_separation, 9);
  EXPECT_EQ(c.detect.scale, 2);
  EXPECT_FALSE(c.detect.small_templates);
  EXPECT_EQ(c.detect.diameter_px, 16);
  EXPECT_EQ(c.refine.method, Refinement::Centroid);
  EXPECT_EQ(c.refine.centroid_iterations, 7);
  EXPECT_EQ(c.refine.tolerance, 0.01);
  EXPECT_EQ(c.refine.mask_margin, 2);
  EXPECT_EQ(c.refine.sweeps, 3);
  EXPECT_EQ(c.refine.iterations, 6);
  EXPECT_EQ(c.refine.edge_width, 0.8);
  EXPECT_EQ(c.link.search_range, 12);
  EXPECT_EQ(c.link.unlinked_penalty, 5);
  EXPECT_EQ(c.link.memory, 2);
  EXPECT_EQ(c.link.flow_cell, 30);
  EXPECT_EQ(c.link.initial_velocity[0], 1.5);
  EXPECT_EQ(c.link.initial_velocity[1], -2);
  EXPECT_FALSE(c.link.estimate_initial_drift);
  EXPECT_FALSE(c.link.predict);

  // describe() is complete: parsing it gives the same configuration, value for value.
  const TrackingConfig d = parse_tracking_config(c.describe(), "described.yaml");
  EXPECT_EQ(d.describe(), c.describe());
  const Calibration& m = d.calibration;
  EXPECT_EQ(m.px_per_d, k.px_per_d);
  EXPECT_EQ(m.frame_interval_tau, k.frame_interval_tau);
  EXPECT_EQ(m.time_origin, k.time_origin);
  EXPECT_EQ(m.plane, k.plane);
  EXPECT_EQ(m.sheet.position, k.sheet.position);
  EXPECT_EQ(m.sheet.thickness, k.sheet.thickness);
  EXPECT_EQ(m.origin_row, k.origin_row);
  EXPECT_EQ(m.origin_col, k.origin_col);
  EXPECT_EQ(m.x_at_origin, k.x_at_origin);
  EXPECT_EQ(m.h_at_origin, k.h_at_origin);
  EXPECT_EQ(m.rows_downward, k.rows_downward);
  EXPECT_EQ(m.columns_reversed, k.columns_reversed);
  EXPECT_EQ(m.d_metres, k.d_metres);
  EXPECT_EQ(m.tau_seconds, k.tau_seconds);
  EXPECT_EQ(d.polarity, c.polarity);
  EXPECT_EQ(d.background.method, c.background.method);
  EXPECT_EQ(d.background.percentile, c.background.percentile);
  EXPECT_EQ(d.background.samples, c.background.samples);
  EXPECT_EQ(d.background.radius_px, c.background.radius_px);
  EXPECT_EQ(d.detect.min_snr, c.detect.min_snr);
  EXPECT_EQ(d.detect.min_fraction, c.detect.min_fraction);
  EXPECT_EQ(d.detect.min_separation, c.detect.min_separation);
  EXPECT_EQ(d.detect.scale, c.detect.scale);
  EXPECT_EQ(d.detect.small_templates, c.detect.small_templates);
  EXPECT_EQ(d.refine.method, c.refine.method);
  EXPECT_EQ(d.refine.centroid_iterations, c.refine.centroid_iterations);
  EXPECT_EQ(d.refine.tolerance, c.refine.tolerance);
  EXPECT_EQ(d.refine.mask_margin, c.refine.mask_margin);
  EXPECT_EQ(d.refine.sweeps, c.refine.sweeps);
  EXPECT_EQ(d.refine.iterations, c.refine.iterations);
  EXPECT_EQ(d.refine.edge_width, c.refine.edge_width);
  EXPECT_EQ(d.link.search_range, c.link.search_range);
  EXPECT_EQ(d.link.unlinked_penalty, c.link.unlinked_penalty);
  EXPECT_EQ(d.link.memory, c.link.memory);
  EXPECT_EQ(d.link.flow_cell, c.link.flow_cell);
  EXPECT_EQ(d.link.initial_velocity, c.link.initial_velocity);
  EXPECT_EQ(d.link.estimate_initial_drift, c.link.estimate_initial_drift);
  EXPECT_EQ(d.link.predict, c.link.predict);

  // The defaults round-trip as well (values such as 1/3 need every digit).
  const TrackingConfig def = parse_tracking_config(
      std::string(kMinimal) + "link: {search_range: 0.3333333333333333}\n", "defaults.yaml");
  const TrackingConfig def2 = parse_tracking_config(def.describe(), "described.yaml");
  EXPECT_EQ(def2.describe(), def.describe());
  EXPECT_EQ(def2.link.search_range, 1.0 / 3.0);
  EXPECT_EQ(def2.calibration.tau_seconds, 0.0129);
}

TEST(TrackingConfig, TimeUnitFromFrameRateAndDensities) {
  // The paper's cell: d = 1 mm glass beads (2500 kg/m^3) in an index-matched fluid (1000 kg/m^3).
  const TrackingConfig c = parse_tracking_config(
      "calibration:\n  px_per_d: 20\n  fps: 250\n  sheet_y: 0\n  sheet_thickness: 0.1\n"
      "  d_metres: 0.001\n  g: 9.81\n  rho_fluid: 1000\n  rho_grain: 2500\n",
      "fps.yaml");
  const double tau = std::sqrt(1e-3 / (9.81 * (1 - 1000.0 / 2500.0)));
  EXPECT_NEAR(c.calibration.tau_seconds, tau, 1e-15);
  EXPECT_NEAR(c.calibration.tau_seconds, 0.0129, 0.0002);  // paper section II A: tau = 12.9 ms
  EXPECT_NEAR(c.calibration.frame_interval_tau, 1.0 / (250 * tau), 1e-12);
  // g defaults to 9.81 and rho_fluid to 0 (grains in air).
  const TrackingConfig air = parse_tracking_config(
      "calibration:\n  px_per_d: 20\n  fps: 100\n  sheet_y: 0\n  sheet_thickness: 0.1\n"
      "  d_metres: 0.002\n  rho_grain: 2500\n",
      "air.yaml");
  EXPECT_NEAR(air.calibration.tau_seconds, std::sqrt(0.002 / 9.81), 1e-15);
  EXPECT_NEAR(tau_seconds(1e-3, 9.81, 1000, 2500), tau, 1e-15);
  expect_input_error([] { tau_seconds(1e-3, 9.81, 2500, 2500); }, {"rho_fluid"});  // grains must sink
  expect_input_error(
      [] {
        parse_tracking_config(
            "calibration:\n  px_per_d: 20\n  fps: 100\n  sheet_y: 0\n  sheet_thickness: 0.1\n"
            "  rho_grain: 900\n  rho_fluid: 1000\n",
            "float.yaml");
      },
      {"rho_fluid"});
}

TEST(TrackingConfig, RefusesUnknownKeysMissingBlocksAndWrongTypes) {
  // Unknown key: named with its line.
  expect_input_error(
      [] {
        parse_tracking_config(std::string(kMinimal) + "detect:\n  min_snr: 4\n  min_snrr: 3\n", "a.yaml");
      },
      {"a.yaml", "line 9", "detect.min_snrr", "not a known key"});
  expect_input_error([] { parse_tracking_config(std::string(kMinimal) + "  frame_rate: 5\n", "b.yaml"); },
                     {"b.yaml", "line 7", "calibration.frame_rate"});
  expect_input_error([] { parse_tracking_config(std::string(kMinimal) + "tracker: 1\n", "c.yaml"); },
                     {"c.yaml", "line 7", "tracker"});
  // Missing blocks and keys.
  expect_input_error([] { parse_tracking_config("polarity: dark_on_bright\n", "d.yaml"); },
                     {"d.yaml", "calibration", "missing"});
  expect_input_error([] { parse_tracking_config("", "empty.yaml"); }, {"empty.yaml", "empty"});
  expect_input_error(
      [] {
        parse_tracking_config(
            "calibration:\n  frame_interval_tau: 1\n  sheet_y: 0\n  sheet_thickness: 0.1\n"
            "  tau_seconds: 0.01\n",
            "e.yaml");
      },
      {"e.yaml", "calibration.px_per_d", "missing"});
  expect_input_error(
      [] {
        parse_tracking_config(
            "calibration:\n  px_per_d: 20\n  sheet_y: 0\n  sheet_thickness: 0.1\n"
            "  tau_seconds: 0.01\n",
            "f.yaml");
      },
      {"f.yaml", "frame_interval_tau", "missing"});
  expect_input_error(
      [] {
        parse_tracking_config(
            "calibration:\n  px_per_d: 20\n  frame_interval_tau: 1\n  sheet_y: 0\n"
            "  sheet_thickness: 0.1\n",
            "g.yaml");
      },
      {"g.yaml", "tau_seconds", "missing"});
  expect_input_error(
      [] {
        parse_tracking_config(
            "calibration:\n  px_per_d: 20\n  frame_interval_tau: 1\n  sheet_plane: xy\n"
            "  sheet_y: 0\n  sheet_thickness: 0.1\n  tau_seconds: 0.01\n",
            "h.yaml");
      },
      {"h.yaml", "sheet_z", "missing"});
  // Wrong types and impossible values.
  expect_input_error(
      [] {
        parse_tracking_config(
            "calibration:\n  px_per_d: twenty\n  frame_interval_tau: 1\n  sheet_y: 0\n"
            "  sheet_thickness: 0.1\n  tau_seconds: 0.01\n",
            "i.yaml");
      },
      {"i.yaml", "line 2", "calibration.px_per_d", "wrong type"});
  expect_input_error([] { parse_tracking_config(std::string(kMinimal) + "link: {memory: 2.5}\n", "j.yaml"); },
                     {"j.yaml", "link.memory", "wrong type"});
  expect_input_error([] { parse_tracking_config(std::string(kMinimal) + "refine: [1, 2]\n", "k.yaml"); },
                     {"k.yaml", "refine", "not a mapping"});
  expect_input_error([] { parse_tracking_config(std::string(kMinimal) + "polarity: sideways\n", "l.yaml"); },
                     {"l.yaml", "polarity", "sideways"});
  expect_input_error(
      [] { parse_tracking_config(std::string(kMinimal) + "background: {method: median}\n", "m.yaml"); },
      {"m.yaml", "background.method", "median"});
  expect_input_error(
      [] { parse_tracking_config(std::string(kMinimal) + "refine: {method: gaussian}\n", "n.yaml"); },
      {"n.yaml", "refine.method", "gaussian"});
  expect_input_error(
      [] {
        parse_tracking_config(
            "calibration:\n  px_per_d: 20\n  frame_interval_tau: 1\n  sheet_y: 0\n"
            "  sheet_thickness: 0.1\n  tau_seconds: 0.01\n  origin_px: [1, 2, 3]\n",
            "o.yaml");
      },
      {"o.yaml", "calibration.origin_px", "3 values"});
  expect_input_error(
      [] { parse_tracking_config(std::string(kMinimal) + "link: {initial_velocity: [1]}\n", "p.yaml"); },
      {"p.yaml", "link.initial_velocity"});
  // Impossible stage values are refused, naming the key (the file: see ImpossibleStageValuesNameTheFile).
  expect_input_error(
      [] { parse_tracking_config(std::string(kMinimal) + "detect: {min_snr: -2}\n", "q.yaml"); },
      {"detect.min_snr", "-2"});
  expect_input_error(
      [] { parse_tracking_config(std::string(kMinimal) + "link: {search_range: 0}\n", "r.yaml"); },
      {"search_range"});
  expect_input_error(
      [] { parse_tracking_config(std::string(kMinimal) + "refine: {sweeps: 0}\n", "r2.yaml"); },
      {"refine.sweeps"});
  expect_input_error(
      [] { parse_tracking_config(std::string(kMinimal) + "background: {percentile: 20}\n", "r3.yaml"); },
      {"background.percentile"});
  expect_input_error(
      [] {
        parse_tracking_config(
            "calibration:\n  px_per_d: 20\n  frame_interval_tau: -1\n  sheet_y: 0\n"
            "  sheet_thickness: 0.1\n  tau_seconds: 0.01\n",
            "s.yaml");
      },
      {"s.yaml", "frame interval"});
  expect_input_error([] { parse_tracking_config("calibration: [\n", "t.yaml"); }, {"t.yaml", "YAML"});
  expect_input_error([] { load_tracking_config("/nonexistent/granflow/track.yaml"); },
                     {"/nonexistent/granflow/track.yaml", "cannot be opened"});
}

// Tracker.hpp: impossible stage values (checked by the Background, PeakFinder, Refiner and Linker
// constructors) are refused naming the configuration file and the key as written in it.
TEST(TrackingConfig, ImpossibleStageValuesNameTheFile) {
  expect_input_error(
      [] { parse_tracking_config(std::string(kMinimal) + "detect: {min_snr: -2}\n", "q.yaml"); },
      {"q.yaml", "detect.min_snr"});
  expect_input_error(
      [] { parse_tracking_config(std::string(kMinimal) + "link: {search_range: 0}\n", "r.yaml"); },
      {"r.yaml", "link.search_range"});
}

namespace {

// A small simulation file: four spheres near the sheet y = 0, dropping 0.5 d between frames 2 tau apart.
std::string simulation_file(const ScratchDir& dir) {
  schema::Metadata m;
  m.source = schema::Source::Simulation;
  m.axes = schema::Axes::XYZ;
  m.fields.diameter = true;
  m.d_metres = 1e-3;
  m.tau_seconds = 0.0101;
  m.producer = "granflow tests";
  m.configuration = "scene: {}\n";
  std::vector<schema::Frame> frames;
  for (int k = 0; k < 2; ++k) {
    schema::Frame f;
    f.time = 2.0 * k;
    f.index = k;
    for (int i = 0; i < 4; ++i) {
      f.id.push_back(10 + i);
      f.position.insert(f.position.end(), {2.0 + 0.3 * i - 0.5 * k, 0.1 * (i - 1.5), 0.7 + 1.1 * i});
      f.diameter.push_back(1.0);
    }
    frames.push_back(f);
  }
  const std::string path = dir.file("sim.h5");
  schema::write_trajectories(path, m, frames);
  return path;
}

}  // namespace

TEST(RenderConfig, RenderYamlIsATrackingConfigurationAndARenderConfiguration) {
  ScratchDir dir;
  const std::string sim = simulation_file(dir);
  SheetImaging im = imaging(80, 100);
  im.camera.x_at_origin = 3.5;
  im.camera.h_at_origin = 0.1;
  im.camera.sheet = {0.02, 0.07};
  im.snr = 25;
  im.blur = 0.7;
  im.bit_depth = 8;
  im.illumination = 0.2;
  im.spots = 1.5;
  im.seed = 1234;
  RenderTiming timing;
  timing.frames = 3;
  timing.interval_tau = 1.0;
  const std::string out = (dir.path() / "render").string();
  const RenderSummary s = render_sequence(sim, im, timing, out);
  EXPECT_EQ(s.images, 3);
  EXPECT_EQ(s.interval_tau, 1.0);
  EXPECT_NEAR(s.mean_drop_per_frame, 0.25, 1e-9);  // 0.5 d per 2 tau
  for (int k = 0; k < 3; ++k)
    EXPECT_TRUE(std::filesystem::exists(out + "/img_0000" + std::to_string(k) + ".png"));
  std::ifstream in(out + "/render.yaml");
  std::stringstream text;
  text << in.rdbuf();

  // granflow track reads it: the very camera that made the images, with the simulation's time unit.
  const TrackingConfig c = parse_tracking_config(text.str(), "render.yaml");
  EXPECT_EQ(c.calibration.px_per_d, kPpd);
  EXPECT_EQ(c.calibration.plane, schema::Axes::XZ);
  EXPECT_EQ(c.calibration.sheet.position, 0.02);
  EXPECT_EQ(c.calibration.sheet.thickness, 0.07);
  EXPECT_EQ(c.calibration.x_at_origin, 3.5);
  EXPECT_EQ(c.calibration.h_at_origin, 0.1);
  EXPECT_EQ(c.calibration.frame_interval_tau, 1.0);
  EXPECT_EQ(c.calibration.time_origin, 0.0);
  EXPECT_EQ(c.calibration.tau_seconds, 0.0101);

  // parse_render_config reads it back, imaging and timing value for value.
  const RenderConfig rc = parse_render_config(text.str(), "render.yaml");
  const SheetImaging& r = rc.imaging;
  EXPECT_EQ(r.rows, im.rows);
  EXPECT_EQ(r.cols, im.cols);
  EXPECT_EQ(r.background, im.background);
  EXPECT_EQ(r.particle, im.particle);
  EXPECT_EQ(r.blur, im.blur);
  EXPECT_EQ(r.illumination, im.illumination);
  EXPECT_EQ(r.spots, im.spots);
  EXPECT_EQ(r.spot_contrast, im.spot_contrast);
  EXPECT_EQ(r.spot_radius, im.spot_radius);
  EXPECT_EQ(r.snr, im.snr);
  EXPECT_EQ(r.bit_depth, im.bit_depth);
  EXPECT_EQ(r.supersample, im.supersample);
  EXPECT_EQ(r.seed, im.seed);
  EXPECT_EQ(r.camera.px_per_d, kPpd);
  EXPECT_EQ(r.camera.x_at_origin, 3.5);
  EXPECT_EQ(r.camera.sheet.thickness, 0.07);
  EXPECT_EQ(rc.timing.frames, 3);
  EXPECT_EQ(rc.timing.interval_tau, 1.0);
  EXPECT_EQ(rc.timing.start, 0.0);

  // The truth file holds the interpolated in-plane positions, the sheet and the cross-section radii.
  schema::TrajectoryReader truth(s.truth_path);
  EXPECT_EQ(truth.metadata().source, schema::Source::Rendered);
  EXPECT_EQ(truth.metadata().axes, schema::Axes::XZ);
  ASSERT_TRUE(truth.metadata().sheet.has_value());
  EXPECT_EQ(truth.metadata().sheet->position, 0.02);
  ASSERT_EQ(truth.frame_count(), 3u);
  for (std::size_t k = 0; k < 3; ++k) {
    const schema::Frame f = truth.read_frame(k);
    EXPECT_EQ(f.time, static_cast<double>(k));
    ASSERT_EQ(f.size(), 4u);
    for (std::size_t i = 0; i < 4; ++i) {
      EXPECT_EQ(f.id[i], static_cast<std::int64_t>(10 + i));
      EXPECT_NEAR(f.position[2 * i], 2.0 + 0.3 * i - 0.25 * k, 1e-9);  // x
      EXPECT_NEAR(f.position[2 * i + 1], 0.7 + 1.1 * i, 1e-9);         // z
      const double h = 0.1 * (i - 1.5) - 0.02;
      EXPECT_NEAR(f.quality[i], std::sqrt(0.25 - h * h), 1e-6);
    }
  }
  // The image is the one render_sheet makes from the same particles.
  SheetImaging again = r;
  std::vector<SheetParticle> p;
  for (int i = 0; i < 4; ++i)
    p.push_back({10 + i, 2.0 + 0.3 * i - 0.25, 0.1 * (i - 1.5), 0.7 + 1.1 * i, 0.5});
  const cv::Mat want = render_sheet(p, again, 1);
  const cv::Mat got = cv::imread(out + "/img_00001.png", cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(got.empty());
  EXPECT_EQ(cv::norm(want, got, cv::NORM_INF), 0.0);
}

TEST(RenderConfig, ValuesReadAndUnknownKeysRefused) {
  const RenderConfig rc = parse_render_config(
      "calibration:\n  px_per_d: 12\n  sheet_y: 0.5\n  sheet_thickness: 0.2\n"
      "imaging:\n  rows: 100\n  cols: 120\n  snr: 15\n  blur: 0.4\n  bit_depth: 16\n  seed: 99\n"
      "timing:\n  start: 2.5\n  frames: 7\n  interval_drop: 0.1\n",
      "r.yaml");
  EXPECT_EQ(rc.imaging.camera.px_per_d, 12);
  EXPECT_EQ(rc.imaging.camera.sheet.position, 0.5);
  EXPECT_EQ(rc.imaging.rows, 100);
  EXPECT_EQ(rc.imaging.cols, 120);
  EXPECT_EQ(rc.imaging.snr, 15);
  EXPECT_EQ(rc.imaging.blur, 0.4);
  EXPECT_EQ(rc.imaging.bit_depth, 16);
  EXPECT_EQ(rc.imaging.seed, 99u);
  EXPECT_EQ(rc.imaging.background, SheetImaging{}.background);  // defaults kept
  EXPECT_EQ(rc.timing.start, 2.5);
  EXPECT_EQ(rc.timing.frames, 7);
  EXPECT_EQ(rc.timing.interval_drop, 0.1);
  EXPECT_EQ(rc.timing.interval_tau, 0);
  const RenderConfig empty = parse_render_config("", "empty.yaml");
  EXPECT_EQ(empty.imaging.rows, SheetImaging{}.rows);

  expect_input_error([] { parse_render_config("imaging:\n  rows: 10\n  blurr: 1\n", "u.yaml"); },
                     {"u.yaml", "line 3", "imaging.blurr", "not a known key"});
  expect_input_error([] { parse_render_config("timing: {frames: 3, every: 2}\n", "v.yaml"); },
                     {"v.yaml", "timing.every"});
  expect_input_error([] { parse_render_config("render: {}\n", "w.yaml"); }, {"w.yaml", "render"});
  expect_input_error([] { parse_render_config("imaging: {rows: many}\n", "x.yaml"); },
                     {"x.yaml", "imaging.rows", "wrong type"});
}

namespace {

// An 8-bit frame (CV_32F in [0, 1], whole multiples of 1/255): dark discs of radius 9.5 px on a bright
// background with a gentle gradient (so that grey levels fall at every offset to the integer grid), plus
// Gaussian noise of sigma_dn grey levels, rounded to 8 bits.
cv::Mat quantised_frame(double sigma_dn, unsigned seed, std::vector<std::array<double, 2>>* centres) {
  constexpr int rows = 200, cols = 240;
  cv::Mat f = gaussian_noise(rows, cols, sigma_dn / 255.0, seed);
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c) f.at<float>(r, c) += static_cast<float>(0.70 + 0.10 * c / cols);
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 5; ++j) {
      const double r = 30 + 45.0 * i + 0.37 * j, c = 28 + 46.0 * j + 0.21 * i;
      add_disc(f, r, c, 9.5, -0.4);
      if (centres) centres->push_back({r, c});
    }
  cv::Mat q;
  f.convertTo(q, CV_8U, 255.0);  // rounds to the nearest grey level
  q.convertTo(f, CV_32F, 1.0 / 255.0);
  return f;
}

}  // namespace

// Issue 17: with noise of a fraction of a grey level most neighbour differences of an 8-bit image are 0, so
// the median was 0, the SNR infinite and min_snr off. The noise of the recorded image relative to the light
// is sqrt(sigma^2 + q^2 / 12) (the sensor's noise plus the rounding's, q = 1 grey level).
TEST(PeakFinding, NoiseOfQuantisedLowNoiseImagesIsFiniteAndNearTheTruth) {
  const double q = 1.0 / 255.0;
  for (double sigma_dn : {0.0, 0.2, 0.4, 1.0, 3.0}) {
    const cv::Mat f = quantised_frame(sigma_dn, 11, nullptr);
    const double truth = q * std::sqrt(sigma_dn * sigma_dn + 1.0 / 12.0);
    const double est = robust_pixel_noise(f, q);
    std::cout << "[ measured ] quantised noise: sigma " << sigma_dn << " grey levels, truth " << truth / q
              << ", estimate " << est / q << ", plain median " << robust_pixel_noise(f) / q
              << " (grey levels)\n";
    EXPECT_GT(est, 0);
    EXPECT_NEAR(est / truth, 1.0, 0.15) << "sigma " << sigma_dn;  // measured 1.00, 0.91, 0.97, 1.04, 1.05
  }
  // Continuous data (step 0) keep the plain estimate; coarse noise is unchanged by the interpolation.
  const cv::Mat g = gaussian_noise(200, 240, 0.05, 17);
  EXPECT_EQ(robust_pixel_noise(g, 0), robust_pixel_noise(g));
}

TEST(FrameTracking, TinyNoiseOnAnEightBitImageKeepsMinSnrAndTheDetections) {
  TrackingConfig c = parse_tracking_config(std::string(kMinimal) + "background: {method: none}\n", "m.yaml");
  std::vector<std::array<double, 2>> centres;
  const cv::Mat tiny = quantised_frame(0.2, 5, &centres), more = quantised_frame(1.5, 5, nullptr);
  FrameTracker a(c), b(c);
  a.set_grey_step(1.0 / 255.0), b.set_grey_step(1.0 / 255.0);
  const Detections da = a.process(tiny), db = b.process(more);
  double max_snr = 0;
  for (const Detection& d : da) max_snr = std::max(max_snr, d.quality);
  std::cout << "[ measured ] 8-bit, noise 0.2 / 1.5 grey levels: " << da.size() << " / " << db.size()
            << " detections, noise " << a.peaks().pixel_noise() * 255 << " / "
            << b.peaks().pixel_noise() * 255 << " grey levels, largest SNR " << max_snr << "\n";
  EXPECT_GT(a.peaks().pixel_noise(), 0.25 / 255);
  EXPECT_LT(max_snr, 1e6);  // finite: was infinite (reported as 1e30)
  EXPECT_EQ(da.size(), centres.size());
  EXPECT_EQ(db.size(), centres.size());
  // min_snr acts: a threshold above the tiny-noise frame's largest SNR leaves no detection.
  c.detect.min_snr = 2 * max_snr;
  FrameTracker strict(c);
  strict.set_grey_step(1.0 / 255.0);
  EXPECT_EQ(strict.process(tiny).size(), 0u);
}

// Issue 17 (frame rate, fpsB): the dark-on-bright feature 1 - I / B and its error max(0, 1 - f) e are one
// pass each over the frame (Background.cpp one_minus_product, error_of_feature, baseline and AVX2 clones).
// They must give the values of the OpenCV calls and the plain loop they replace, bit for bit, on random
// frames: widths that are no multiple of the vector width, a frame that is an ROI (rows not contiguous), and
// the output being the input.
TEST(BackgroundCorrection, FeatureAndItsErrorBitForBitAsTheStraightforwardLoops) {
  std::mt19937_64 rng(23);
  std::uniform_real_distribution<double> u(0, 1);
  for (const auto& [rows, cols] : std::vector<std::array<int, 2>>{{40, 97}, {33, 64}, {17, 131}}) {
    std::vector<cv::Mat> frames;
    for (int k = 0; k < 6; ++k) {
      std::vector<std::array<double, 2>> at;
      for (int i = 0; i < 3; ++i) at.push_back({rows * u(rng), cols * u(rng)});
      frames.push_back(lit_frame(rows, cols, at, 6, true));
    }
    Background bg({}, Polarity::DarkOnBright, 12);
    bg.prepare(frames);
    ASSERT_TRUE(bg.has_error());
    const cv::Mat inv = 1.0 / bg.background();
    cv::Mat big(rows + 4, cols + 7, CV_32F);
    cv::randu(big, 0.0, 1.2);
    for (const cv::Mat& frame : {frames[2], big(cv::Rect(3, 2, cols, rows))}) {
      cv::Mat expect, got;
      cv::multiply(frame, inv, expect);  // the calls feature() made before
      cv::subtract(1.0, expect, expect);
      bg.feature(frame, got);
      ASSERT_EQ(got.size(), frame.size());
      EXPECT_EQ(std::memcmp(got.data, expect.data, got.total() * sizeof(float)), 0) << rows << " x " << cols;
      cv::Mat err, in_place = got.clone();
      bg.feature_error(got, err);
      bg.feature_error(in_place, in_place);
      int differ = 0;
      for (int r = 0; r < rows; ++r)
        for (int c = 0; c < cols; ++c) {
          const float e = std::max(0.0f, 1.0f - got.at<float>(r, c)) * bg.relative_error().at<float>(r, c);
          differ += std::memcmp(&e, &err.at<float>(r, c), sizeof e) != 0;
          differ += std::memcmp(&e, &in_place.at<float>(r, c), sizeof e) != 0;
        }
      EXPECT_EQ(differ, 0) << rows << " x " << cols;
      cv::Mat same = frame.clone();
      bg.feature(same, same);  // in place
      EXPECT_EQ(std::memcmp(same.data, expect.data, same.total() * sizeof(float)), 0);
    }
  }
}

// Issue 17 (frame rate, fpsB): the bank of small templates computes its response only where a peak it finds
// could be kept (PeakFinder.cpp bank_open_pixels, "the partial bank"), or not at all. On random packings of
// full discs with small cross-sections among them, beside the border and in noise, every peak (position,
// response, SNR, order) must be the one of the whole bank on the whole image (set_fast_paths(false)), and
// the test must see the bank skipped, run in part and (a kernel OpenCV filters by DFT) run whole.
TEST(PeakFinding, PartialBankFindsExactlyWhatTheWholeBankFinds) {
  std::mt19937_64 rng(31);
  std::uniform_real_distribution<double> u(0, 1);
  std::size_t skipped = 0, partial = 0, frames = 0, bank_peaks = 0;
  struct Case {
    double d, d_min, d_max;
  };
  // d 20: bank D 10 on the image halved (9 x 9 kernel); d 19.8: D 9.9 at full resolution (13 x 13: OpenCV
  // filters it by DFT, so the whole image); a range [10, 40] px around 24: two templates.
  for (const Case& cs : {Case{20, 0, 0}, Case{19.8, 0, 0}, Case{24, 10, 40}}) {
    for (int trial = 0; trial < 12; ++trial) {
      const int rows = 120 + static_cast<int>(40 * u(rng)), cols = 130 + static_cast<int>(40 * u(rng));
      const double noise = trial % 3 == 0 ? 0.0 : 0.03 * (trial % 3);
      cv::Mat f = noise > 0 ? gaussian_noise(rows, cols, noise, 100 + trial)
                            : cv::Mat(rows, cols, CV_32F, cv::Scalar(0));
      // A jittered lattice, shifted so that discs are cut by the border; some replaced by small discs
      // (trials 0, 4, 8: apart, none cut and none small: every bright pixel lies on a nominal maximum's disc
      // and the bank is skipped).
      // Trials 1, 5, 9: apart too, each full disc with a small cross-section touching it (a bank peak just
      // outside the disc a round nominal maximum covers).
      const bool apart = trial % 4 == 0, pairs = trial % 4 == 1;
      const double R = 0.5 * cs.d, pitch = 2 * R + (apart ? 8 : pairs ? 2 * R : 1);
      const double small_share = apart || pairs ? 0.0 : 0.25;
      const double r_off = -R * u(rng), c_off = -R * u(rng);
      for (double r = r_off; r < rows + R; r += pitch)
        for (double c = c_off; c < cols + R; c += pitch) {
          const double rr = r + 0.6 * (u(rng) - 0.5), cc = c + 0.6 * (u(rng) - 0.5);
          if (apart && (rr < R + 2 || cc < R + 2 || rr > rows - R - 3 || cc > cols - R - 3))
            continue;  // nothing cut by the border either
          if (u(rng) < small_share) {
            // A small cross-section touching the lattice neighbour above-left, of radius 0.2-0.3 d.
            const double rs = cs.d * (0.2 + 0.1 * u(rng)), a = 2 * std::numbers::pi * u(rng);
            add_disc(f, rr + (R - rs) * std::sin(a), cc + (R - rs) * std::cos(a), rs, kContrast);
          } else if (pairs) {
            add_disc(f, rr, cc, R, kContrast);
            const double rs = cs.d * (0.2 + 0.1 * u(rng)), a = 2 * std::numbers::pi * u(rng);
            add_disc(f, rr + (R + rs) * std::sin(a), cc + (R + rs) * std::cos(a), rs, kContrast);
          } else if (apart || u(rng) < 0.9) {
            add_disc(f, rr, cc, R * (apart ? 1.0 : 0.9 + 0.2 * u(rng)), kContrast);
          }
        }
      PeakOptions o;
      o.diameter_px = cs.d, o.diameter_min_px = cs.d_min, o.diameter_max_px = cs.d_max;
      PeakFinder fast(o), whole(o);
      whole.set_fast_paths(false);
      const auto a = fast.find(f), b = whole.find(f);
      ++frames;
      skipped += fast.bank_skipped(), partial += fast.bank_partial();
      PeakOptions nominal = o;
      nominal.small_templates = false;
      const auto n = PeakFinder(nominal).find(f);
      for (const Peak& p : b)  // the bank's peaks: those the nominal template alone does not give
        bank_peaks += std::none_of(n.begin(), n.end(), [&](const Peak& q) { return q.row == p.row && q.col == p.col; });
      ASSERT_EQ(a.size(), b.size()) << "d " << cs.d << " trial " << trial;
      for (std::size_t i = 0; i < a.size(); ++i) {
        EXPECT_EQ(a[i].row, b[i].row) << "d " << cs.d << " trial " << trial << " peak " << i;
        EXPECT_EQ(a[i].col, b[i].col) << "d " << cs.d << " trial " << trial << " peak " << i;
        EXPECT_EQ(a[i].response, b[i].response) << "d " << cs.d << " trial " << trial << " peak " << i;
        EXPECT_EQ(a[i].snr, b[i].snr) << "d " << cs.d << " trial " << trial << " peak " << i;
      }
      EXPECT_EQ(whole.bank_skipped() + whole.bank_partial(), 0u);
    }
  }
  std::cout << "[ measured ] " << frames << " frames: bank templates skipped " << skipped << ", run in part "
            << partial << "; peaks from the bank " << bank_peaks << "\n";
  EXPECT_GT(skipped, 0u);
  EXPECT_GT(partial, 0u);
  EXPECT_GT(bank_peaks, 0u);
}

// Issue 17 (frame rate, fpsB): the local maxima are tested only where the response exceeds the lowest
// threshold (max(min_snr noise nf_min, min_fraction reference), nf_min the smallest border noise factor), and
// against their own 2 m + 1 square instead of cv::dilate of the whole response. On noise with discs or
// spots of random contrast, and thresholds from none to the defaults (many maxima near them, at the border
// too), the peaks must be those of the straightforward path (set_fast_paths(false)).
TEST(PeakFinding, FastLocalMaximaAsTheDilatedResponse) {
  std::mt19937_64 rng(41);
  std::uniform_real_distribution<double> u(0, 1);
  std::size_t compared = 0;
  for (const ParticleShape shape : {ParticleShape::Disc, ParticleShape::Spot}) {
    for (int trial = 0; trial < 12; ++trial) {
      const int rows = 90 + static_cast<int>(60 * u(rng)), cols = 95 + static_cast<int>(60 * u(rng));
      cv::Mat f = gaussian_noise(rows, cols, 0.05, 200 + trial);
      const double d = trial % 2 ? 20 : 12;
      for (int k = 0; k < 12; ++k) {
        const double r = rows * u(rng), c = cols * u(rng), a = kContrast * u(rng);
        if (shape == ParticleShape::Disc)
          add_disc(f, r, c, 0.5 * d * (0.5 + 0.5 * u(rng)), a);
        else
          for (int i = 0; i < rows; ++i)
            for (int j = 0; j < cols; ++j) {
              const double s = d / 4, q = ((i - r) * (i - r) + (j - c) * (j - c)) / (2 * s * s);
              if (q < 30) f.at<float>(i, j) += static_cast<float>(a * std::exp(-q));
            }
      }
      PeakOptions o;
      o.diameter_px = d, o.shape = shape;
      o.min_snr = std::array<double, 4>{0, 2, 3, 5}[trial % 4];
      o.min_fraction = trial % 3 == 0 ? 0.0 : 0.2;
      o.small_templates = trial % 4 < 2;
      // And pure noise (maxima everywhere, the border's included, near a low SNR threshold).
      const cv::Mat noise = gaussian_noise(rows, cols, 0.05, 300 + trial);
      for (const cv::Mat& image : {f, noise}) {
        PeakFinder fast(o), plain(o);
        plain.set_fast_paths(false);
        const auto a = fast.find(image), b = plain.find(image);
        ASSERT_EQ(a.size(), b.size()) << "shape " << static_cast<int>(shape) << " trial " << trial;
        for (std::size_t i = 0; i < a.size(); ++i) {
          EXPECT_EQ(a[i].row, b[i].row) << "trial " << trial << " peak " << i;
          EXPECT_EQ(a[i].col, b[i].col) << "trial " << trial << " peak " << i;
          EXPECT_EQ(a[i].response, b[i].response) << "trial " << trial << " peak " << i;
          EXPECT_EQ(a[i].snr, b[i].snr) << "trial " << trial << " peak " << i;
        }
        compared += a.size();
      }
    }
  }
  std::cout << "[ measured ] peaks compared: " << compared << "\n";
  EXPECT_GT(compared, 100u);
}
