// Diffusion constants of Brownian particles through the whole image pipeline (issue 17: "for Brownian spots:
// D within 3 % of the truth", on both generators). Used by tests/validation/test_tracking_brownian.cpp (a
// reduced case) and bench/bench_tracking_brownian.cpp (the grid and its table).
//
// Scene: the independent generator's hard-core Brownian motion (IndependentImages.hpp brownian_scene: a
// periodic box larger than the image, Monte Carlo sweeps with overlapping moves rejected), particles of
// image diameter 11 px +- 10 % (uniform in [9.9, 12.1] px), at a target area fraction, free diffusion
// constant D = s^2 / 4 px^2 per frame for an rms 2-D step s px per frame.
//
// Images, two generators of the same scene:
//   - independent: bright Gaussian spots (Look::BrightSpot, sigma = a / 2, so the spot's 1/e^2 diameter
//     4 sigma is the particle's diameter 2a) on a dim background (0.1 of full scale, contrast 0.5), 10 %
//     cos^4 vignetting, 1 % PRNU, Poisson + read noise at the given SNR, 8 bit;
//   - granflow render (VirtualSheet.hpp render_sheet, which draws only the paper's dark discs in a laser
//     sheet): the same positions as spheres centred in the sheet (cross-section = radius a), dark flat discs
//     on the lit fluid, its own PSF, noise and quantisation at the given SNR, 8 bit. render_sheet images
//     whatever positions it is given; a Brownian trajectory is one.
// Tracking: what a user gives for colloids under a microscope, nothing else (tracking/README.md "Example:
// Brownian colloids"): the calibration (2.85 px per um, 30 fps) and `particle: {model: bright_spot,
// diameter_px: 11}` (dark_disc for the render's images); FrameTracker + Linker as `granflow track` runs them
// (the background prepared from the tracked frames, the grey step of 8-bit images). `extra` adds YAML lines
// to the configuration (a test's biased pipeline: "link: {motion: flow}").
//
// Estimators. MSD(m) over every pair of one trajectory's positions m frame numbers apart (the true lag:
// links across gaps count at their own lag) whose first position lies at least `margin` px inside the image
// (a pair must not be conditioned on its end being in view: near a border that favours short steps and
// biases D low); the truth's MSD is the same statistic of the exact positions over the truth's ids, so the
// two share the finite sample's noise. Localisation noise of sigma px per axis, independent between frames,
// adds 4 sigma^2 to the 2-D MSD at every lag (Michalet 2010, PRE 82, 041914, eq. 4 without motion blur: the
// generators image instants). Three estimators of D (px^2 per frame), each computed on tracked and true
// positions alike and compared as a ratio:
//   - per lag, the steps' covariance (the default, `worst()`): D(m) = (MSD(m) + 2 C) / (4 m), C = <dr_n .
//     dr_{n+1}> over consecutive one-frame steps (2-D). For free diffusion with localisation noise C = -2
//     sigma^2 (Vestergaard, Blainey & Flyvbjerg 2014, PRE 89, 022726: the covariance-based estimator), so
//     this subtracts the noise the trajectories themselves show, whatever the tracker reports. Hard cores
//     also anticorrelate successive true steps (C < 0 for the truth at phi 0.3); the truth's D(m) takes its
//     own C, so the ratio compares like with like.
//   - per lag, the reported uncertainties (`worst_reported()`): D(m) = (MSD(m) - 4 sigma^2) / (4 m), sigma^2
//     the mean of the tracker's reported variances (sigma_row^2 + sigma_col^2) / 2 below 1 px^2 over the
//     pairs' positions (the truth: MSD_true(m) / (4 m)). It needs the reported uncertainties to be honest: a
//     relative error e in sigma^2 moves D(m) by e sigma^2 / (m D), largest at lag 1, slow steps and low SNR.
//   - slope: least squares of MSD(m) = 4 D m + c over m = 1 .. 10 (every lag): the offset c absorbs the
//     localisation noise whatever it is, at the price of a larger statistical error (Michalet 2010: the
//     optimal number of fitted lags grows with x = sigma^2 / D). Where hard cores cage the particles the
//     truth's own MSD is concave and its slope is below D(1); the comparison is with the truth's slope.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <stdexcept>
#include <map>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "IndependentImages.hpp"
#include "granflow/tracking/Linker.hpp"
#include "granflow/tracking/Tracker.hpp"
#include "granflow/tracking/VirtualSheet.hpp"

namespace granflow::brownian {

enum class Generator { Independent, Render };
inline const char* to_string(Generator g) { return g == Generator::Independent ? "independent" : "granflow render"; }

struct Case {
  double area_fraction = 0.05;
  double rms_step = 2;  // px per frame, 2-D: D = rms_step^2 / 4
  double snr = 20;
  int frames = 40;
  int rows = 256, cols = 256;
  double diameter = 11;  // nominal image diameter, px (+- 10 %)
  std::uint64_t seed = 1;
  double D() const { return rms_step * rms_step / 4; }
};

constexpr int kLags[] = {1, 2, 5, 10};
constexpr int kMaxLag = 10;

struct Result {
  double D_set = 0;
  double D_lag[4] = {}, D_truth_lag[4] = {};  // per lag of kLags, px^2 per frame: the steps' covariance
  double D_rep_lag[4] = {}, D_truth_plain[4] = {};  // the reported variances subtracted; MSD_true / (4 m)
  double D_slope = 0, D_truth_slope = 0;      // slope over lags 1 .. 10
  double sigma = 0;      // rms reported uncertainty per axis, px (the pairs' positions)
  // sqrt((C_truth - C) / 2), px per axis: the localisation error the tracked steps show, their covariance
  // beyond the truth's (a diagnostic of the reported sigma's honesty; 0 where sampling makes it negative).
  double sigma_cov = 0;
  double visible = 0;                         // particles in view per frame (truth)
  double detections = 0;                      // per frame
  std::int64_t pairs_lag1 = 0, truth_pairs_lag1 = 0;
  double worst() const {  // largest |D / D_truth - 1| over the lags, the steps' covariance subtracted
    double w = 0;
    for (int k = 0; k < 4; ++k) w = std::max(w, std::abs(D_lag[k] / D_truth_lag[k] - 1));
    return w;
  }
  double worst_reported() const {  // ... the reported variances subtracted
    double w = 0;
    for (int k = 0; k < 4; ++k) w = std::max(w, std::abs(D_rep_lag[k] / D_truth_plain[k] - 1));
    return w;
  }
};

// Positions of one trajectory per frame number, with the reported variance per axis.
struct Point {
  double row = 0, col = 0, var = 0;
};
using Tracks = std::map<std::int64_t, std::map<std::int64_t, Point>>;

// MSD(m) for m = 1 .. kMaxLag over pairs whose first point is `margin` px inside the rows x cols image; the
// mean variance per axis of the pairs' points; the pairs at lag 1.
struct Msd {
  std::vector<double> msd;
  double var = 0;
  double cov = 0;  // <dr_n . dr_{n+1}> over consecutive one-frame steps, px^2 (2-D)
  std::int64_t pairs1 = 0;
};
inline Msd msd(const Tracks& tracks, int rows, int cols, double margin) {
  Msd out;
  std::vector<double> vars;
  for (int m = 1; m <= kMaxLag; ++m) {
    double s = 0;
    std::int64_t n = 0;
    for (const auto& [id, pts] : tracks)
      for (const auto& [t, p] : pts) {
        if (std::min({p.row, p.col, rows - 1 - p.row, cols - 1 - p.col}) < margin) continue;
        const auto it = pts.find(t + m);
        if (it == pts.end()) continue;
        s += std::pow(it->second.row - p.row, 2) + std::pow(it->second.col - p.col, 2), ++n;
        if (m == 1) vars.push_back(p.var), vars.push_back(it->second.var);
      }
    out.msd.push_back(n > 0 ? s / static_cast<double>(n) : std::numeric_limits<double>::quiet_NaN());
    if (m == 1) out.pairs1 = n;
  }
  double c = 0;
  std::int64_t nc = 0;
  for (const auto& [id, pts] : tracks)
    for (const auto& [t, p] : pts) {
      if (std::min({p.row, p.col, rows - 1 - p.row, cols - 1 - p.col}) < margin) continue;
      const auto a = pts.find(t + 1), b = pts.find(t + 2);
      if (a == pts.end() || b == pts.end()) continue;
      c += (a->second.row - p.row) * (b->second.row - a->second.row) +
           (a->second.col - p.col) * (b->second.col - a->second.col);
      ++nc;
    }
  out.cov = nc > 0 ? c / static_cast<double>(nc) : 0;
  if (!vars.empty()) {
    // Mean of the variances below 1 px^2: a failed fit reports 0.25 d, which would dominate a plain mean
    // (before 203eaac also a few fits per thousand at SNR 5 reported sigma of 7 to 5000 px where their
    // errors were 0.1-0.8 px: fits started at N ~ 0, SpotRefiner.cpp initial_brightness).
    double sum = 0;
    std::int64_t n = 0;
    for (double v : vars)
      if (v < 1) sum += v, ++n;
    out.var = n > 0 ? sum / static_cast<double>(n) : 0;
  }
  return out;
}

// Least-squares slope of MSD(m) against m over m = 1 .. kMaxLag, / 4.
inline double slope_D(const std::vector<double>& msd) {
  double sm = 0, sy = 0, smm = 0, smy = 0;
  const double n = static_cast<double>(msd.size());
  for (std::size_t k = 0; k < msd.size(); ++k) {
    const double m = static_cast<double>(k + 1);
    sm += m, sy += msd[k], smm += m * m, smy += m * msd[k];
  }
  return (n * smy - sm * sy) / (n * smm - sm * sm) / 4;
}

inline cv::Mat to_float(const cv::Mat& img) {
  cv::Mat f;
  img.convertTo(f, CV_32F, 1.0 / 255.0);
  return f;
}

inline independent::Optics spot_optics(const Case& c) {
  independent::Optics o;
  o.look = independent::Look::BrightSpot;
  o.rows = c.rows, o.cols = c.cols;
  o.background = 0.1, o.contrast = 0.5;
  o.spot_sigma = 0.5;  // sigma = a / 2: 1/e^2 diameter 4 sigma = 2 a
  o.vignetting = 0.1;
  o.snr = c.snr;
  o.prnu = 0.01;
  o.bit_depth = 8;
  o.seed = c.seed + 100;
  return o;
}

// granflow render's camera for the render images: 20 px per d, an xz sheet at y = 0, 0.05 d thick.
inline tracking::SheetImaging render_imaging(const Case& c) {
  tracking::SheetImaging im;
  im.camera.px_per_d = 20;
  im.camera.plane = schema::Axes::XZ;
  im.camera.sheet = {0.0, 0.05};
  im.camera.origin_row = 0, im.camera.origin_col = 0;
  im.camera.x_at_origin = c.rows / 20.0, im.camera.h_at_origin = 0;
  im.camera.frame_interval_tau = 1;
  im.camera.tau_seconds = 0.01;
  im.rows = c.rows, im.cols = c.cols;
  im.snr = c.snr;
  im.bit_depth = 8;
  im.seed = c.seed + 200;
  return im;
}

// The colloid configuration of tracking/README.md, with the particle's model and `extra` (YAML lines, "" for
// none).
inline tracking::TrackingConfig colloid_config(Generator g, double diameter, const std::string& extra = "") {
  std::string yaml =
      "calibration: {px_per_unit: 2.85, unit: um, fps: 30, time_unit: s}\n"
      "particle: {model: " +
      std::string(g == Generator::Independent ? "bright_spot" : "dark_disc") +
      ", diameter_px: " + std::to_string(diameter) + "}\n";
  yaml += extra;
  return tracking::parse_tracking_config(yaml, "colloid.yaml");
}

// A movie as bench/trackpy_brownian.sh reads it: dir/frame_00000.png ... (the 8-bit images tracked) and
// dir/truth.csv (frame,id,row,col,radius_px,x,y: every particle of the scene in that frame, px; x = col, y =
// row as trackpy names them).
inline void write_movie(const std::string& dir, const std::vector<cv::Mat>& images,
                        const std::vector<independent::Truth>& scene) {
  std::filesystem::create_directories(dir);
  for (std::size_t k = 0; k < images.size(); ++k) {
    char name[32];
    std::snprintf(name, sizeof name, "/frame_%05zu.png", k);
    if (!cv::imwrite(dir + name, images[k])) throw std::runtime_error(dir + name + ": cannot write the image");
  }
  std::ofstream csv(dir + "/truth.csv");
  csv << "frame,id,row,col,radius_px,x,y\n";
  char line[160];
  for (std::size_t k = 0; k < scene.size(); ++k)
    for (const independent::Disc& d : scene[k]) {
      std::snprintf(line, sizeof line, "%zu,%lld,%.6f,%.6f,%.6f,%.6f,%.6f\n", k, static_cast<long long>(d.id), d.row,
                    d.col, d.radius, d.col, d.row);
      csv << line;
    }
  csv.close();
  if (!csv) throw std::runtime_error(dir + "/truth.csv: cannot write");
}

// `write_dir` (not empty): the movie is also written there (write_movie).
inline Result run(const Case& c, Generator g, const std::string& extra = "", const std::string& write_dir = "") {
  const independent::Optics optics = spot_optics(c);
  independent::Population pop;
  pop.diameter = c.diameter, pop.spread = 0.1, pop.gap = 0.5;
  independent::BrownianSpec spec;
  spec.frames = c.frames, spec.D = c.D(), spec.area_fraction = c.area_fraction, spec.seed = c.seed;
  const auto scene = independent::brownian_scene(optics, pop, spec);

  std::vector<cv::Mat> frames, images;
  const tracking::SheetImaging im = render_imaging(c);
  for (std::size_t k = 0; k < scene.size(); ++k) {
    if (g == Generator::Independent) {
      images.push_back(independent::render(scene[k], optics, static_cast<std::int64_t>(k)));
    } else {
      std::vector<tracking::SheetParticle> p;
      for (const independent::Disc& d : scene[k]) {
        const auto xz = im.camera.to_physical(d.row, d.col);
        p.push_back({d.id, xz[0], im.camera.sheet.position, xz[1], d.radius / im.camera.px_per_d});
      }
      images.push_back(tracking::render_sheet(p, im, static_cast<std::int64_t>(k)));
    }
    frames.push_back(to_float(images.back()));
  }
  if (!write_dir.empty()) write_movie(write_dir, images, scene);

  const tracking::TrackingConfig cfg = colloid_config(g, c.diameter, extra);
  tracking::FrameTracker ft(cfg);
  ft.background().prepare(frames);
  ft.set_grey_step(1.0 / 255.0);
  tracking::Linker linker(cfg.link);
  Tracks tracked, truth;
  Result r;
  r.D_set = c.D();
  for (std::size_t k = 0; k < frames.size(); ++k) {
    const auto t = static_cast<std::int64_t>(k);
    const tracking::Detections det = ft.process(frames[k]);
    const std::vector<std::int64_t> ids = linker.push(t, det);
    for (std::size_t j = 0; j < det.size(); ++j)
      tracked[ids[j]][t] = {det[j].row, det[j].col,
                            (det[j].sigma_row * det[j].sigma_row + det[j].sigma_col * det[j].sigma_col) / 2};
    for (const independent::Disc& d : scene[k])
      if (d.row >= -0.5 && d.col >= -0.5 && d.row <= c.rows - 0.5 && d.col <= c.cols - 0.5)
        truth[d.id][t] = {d.row, d.col, 0}, r.visible += 1;
    r.detections += static_cast<double>(det.size());
  }
  r.visible /= static_cast<double>(frames.size());
  r.detections /= static_cast<double>(frames.size());

  const double margin = 2 * c.diameter;
  const Msd a = msd(tracked, c.rows, c.cols, margin), b = msd(truth, c.rows, c.cols, margin);
  for (int k = 0; k < 4; ++k) {
    const int m = kLags[k];
    r.D_rep_lag[k] = (a.msd[m - 1] - 4 * a.var) / (4 * m);
    r.D_truth_plain[k] = b.msd[m - 1] / (4 * m);
    r.D_lag[k] = (a.msd[m - 1] + 2 * a.cov) / (4 * m);
    r.D_truth_lag[k] = (b.msd[m - 1] + 2 * b.cov) / (4 * m);
  }
  r.D_slope = slope_D(a.msd), r.D_truth_slope = slope_D(b.msd);
  r.sigma = std::sqrt(a.var);
  r.sigma_cov = std::sqrt(std::max(0.0, (b.cov - a.cov) / 2));
  r.pairs_lag1 = a.pairs1, r.truth_pairs_lag1 = b.pairs1;
  return r;
}

}  // namespace granflow::brownian
