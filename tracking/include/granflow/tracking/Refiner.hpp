// Sub-pixel refinement of detected particles, on the feature image (particles bright on ~0).
//
// Centroid (Crocker & Grier 1996, J. Colloid Interface Sci. 179, 298, section 3): the brightness-weighted
// mean position inside a circular mask, the mask re-centred on the result until it moves less than
// `tolerance`. The mask's edge is anti-aliased (a pixel's weight is the fraction of it inside the mask), so
// the mask moves continuously with the sub-pixel centre and does not lock the result to the pixel grid. After
// convergence the mask radius is set to the particle's own disc radius (from the second moment: <rho^2> = R^2
// / 2 for a flat disc) plus `mask_margin`, and the centroid converges again. Uncertainty: the pixel noise
// propagated through the centroid formula, sigma_r^2 = sigma^2 sum w^2 (r - r_c)^2 / (sum w f)^2.
//   In a dense packing the mask, which must contain the disc's rim to see where the disc is, also contains
//   the rims of touching neighbours: the centroid is pulled towards them by a fraction of a pixel, a
//   systematic error that more signal does not reduce.
//
// Least squares (this project; the model of the virtual sheet, VirtualSheet.hpp): every particle is a flat
// disc, f(p) = B + A E((R - |p - c|) / s) with E the logistic step 1 / (1 + exp(-1.702 u)) (a Gaussian CDF to
// 1 %), s the edge width (blur and pixel integration; one value per sequence, fitted on the first frame
// unless given). Each particle's centre c, radius R, contrast A and local background B are fitted by
// Levenberg–Marquardt to the pixels of an annulus around its rim, with the discs of its neighbours (at their
// current estimates) in the model: the neighbours' rims are explained instead of pulling the centre, which
// removes the dense-packing bias. Sweeps over all particles (Gauss–Seidel: later particles see the updated
// earlier ones) repeat `sweeps` times. Uncertainty, per axis u (centre row, column): the larger of
//   the white-noise variance  V_w = s_res^2 [(J^T J)^-1]_uu,  s_res^2 = rss / (m - 5) over the m fitted
//   pixels, and the sector-robust (cluster sandwich) variance  V_s = [H^-1 M H^-1]_uu [H^-1]_uu / [H^-1 C
//   H^-1]_uu, H = J^T J, M = sum_b g_b g_b^T, g_b = sum over the pixels of sector b of J_k r_k, C = H - sum_b
//   H_b H^-1 H_b (H_b = J^T J over sector b), the annulus cut into sectors of ~3 px of rim (at least 8).
// V_w assumes independent residuals; the residual of a model that does not have the image's edge profile is
// not independent: it is correlated along the rim (the pixel phase of the edge, a neighbour's misfit or the
// background's error near a contact), so clean images came out over-confident (pull rms 1.3-1.5). V_s is the
// covariance of the estimator when residuals are correlated within a sector and independent between sectors
// (Liang & Zeger 1986; White 1980 for single pixels); a misfit that is the same all around the rim
// (symmetric: it moves no centre) is absorbed by the radius and contrast within every sector and adds
// nothing. Its normalisation makes it unbiased for white noise: the fit's own parameters take up part of each
// sector's score, so the plain sandwich reads ~20 % low at ~20 sectors, and C (the white-noise expectation of
// M / s^2) says how much. With ~20 sectors V_s is itself noisy (a few degrees of freedom per particle), so
// the white-noise V_w is kept as a floor: on noisy images the two agree and V_w is the stable one. Measured
// (bench_tracking_independent --frames 12 --fast-frames 8, the test TrackingGoals.BothGenerators): pull rms
// 0.98-1.14 at clean, SNR 20 and SNR 5 on granflow render's and the independent generator's images (before
// 1.04-1.31; over 40 frames render 0.98-1.11, independent 1.11-1.42, tracking/README.md), with V_b (below)
// 0.92-1.09 (over 40 frames render 0.98-1.06, independent 1.10-1.18); exact area coverage
// with a Gaussian PSF of 0.8 or 1.5 px 0.94-1.04 (tests/validation/test_tracking_refine_independent.cpp).
//   The background's own error is added to that: V_u = max(V_w, V_s) + V_b. A temporal background at slow
// drift reads the pixels between touching discs (rarely seen clear) from samples a disc edge still darkens;
// that error is the same in every frame and the fit takes it as signal, and its share along J is absorbed
// into the centre, so no residual shows it (V_w and V_s miss it). With sb_k the standard error of the
// feature at pixel k from the background (set_background_error; Background::feature_error: (1 - f) dB / B for
// dark-on-bright, dB for bright-on-dark, with dB / B measured per pixel from its coverage, Background.cpp
// step 4) and z_k = (H^-1 J_k)_u the centre's linear response to pixel k's target, the centre moves by sum_k
// z_k e_k; the background's error is smooth on the scale of a sector (neighbouring pixels in a gap are
// darkened by the same edges), so it is taken as fully correlated within a sector and independent between
// sectors:
//   V_b = sum_b (sum over the pixels k of sector b of z_k sb_k)^2.
// Its white part (the percentile's noise) is left out of sb: it is in the residuals, so in V_w. No map
// (spatial, file or no background): V_b = 0, the variance as before. bench_tracking_independent
// --background-frames separates the background's error from the fit's. A fit
// that fails (moves by more than 0.3 d, a radius outside 0.05 d_min to 0.7 d_max, a non-positive contrast)
// keeps the centroid; d_min, d_max are the smallest and largest image diameters
// (RefineOptions::diameter_min_px, diameter_max_px; 0: diameter_px), and starting radii are clamped to 0.1
// d_min to 0.6 d_max.
//
// One particle, one detection (issue 17): a disc larger than the template's core gives a plateau of response
// with several maxima farther apart than min_separation. Two discs that do not overlap are at least the sum
// of their radii apart, so peaks closer than 0.4 (R_i + R_j) (R from the rays of initial_radius) are merged
// into one start at their quality-weighted mean; after the fits, a detection whose centre lies inside
// another's disc (closer than the larger radius) is dropped, the smaller of the two, and the fits are
// repeated (at most three times).
//
// Cross-sections of many sizes (issue 17): a fit whose interior (rho <= R - 1.5 px) is more than 15 % below
// half its contrast (f < B + A / 2) is not one flat disc -- one template peak at the contact of two touching
// cross-sections smaller than the template's core, fitted by one disc over both -- and is split along the
// principal axis of its bright pixels into two starts, which are refitted with their neighbours (kept if
// both are full discs and apart, else the single fit is restored; split_pairs). Two fits whose centres are
// closer than 0.8 (R_i + R_j) overlap (cross-sections of non-overlapping spheres do not): the one of lower
// peak SNR goes and the fits repeat. Discs cut by the border whose fit failed are dropped before the last
// fits, and their neighbours refitted without them.
//
// Refits. By default (RefineOptions::refit_all) every particle is refitted (`sweeps` sweeps) after each round
// of dropped fits. With refit_all false (refit_chain) only the fits whose model changed are repeated: each
// particle keeps a tally of how far (centre or radius, px) the discs in its model moved since its own last
// fit; one whose tally exceeds kChainMove = 0.02 px is refitted in the next pass (and one whose fit stopped at
// the iteration limit before converging), and so on until nothing moves (at most kChainPasses passes); the
// `sweeps` sweeps, the neighbours of a dropped fit and those of a kept split all run this way. Two sweeps are
// not converged (on the DEM silo the median move falls 0.23 -> 0.035 -> 0.005 -> 0.0008 px over sweeps 1-4):
// the full refits converge them, and refitting only a dropped fit's neighbours lost accuracy (SNR 20 rms
// 0.0237 / 0.0230 px against 0.0220 / 0.0217). The chain keeps it (0.0219 / 0.0218) but costs 14 % more
// instructions than the full refits (bench/README.md "Refits that follow the moved neighbours").
//
// Warm start (RefineOptions::warm_start, least squares, default on; bench/README.md "Warm start"). In a
// sequence a particle moves little between frames (0.2-8 px), and its previous fit, moved by the flow, is a
// start nearer than a centroid's (the first cold sweep moves fits by 0.23 px median). The refiner keeps each
// frame's converged fits (centre, radius, contrast A, background B). In the next frame the drift is the
// median, per axis, of the displacements from each detection to its nearest previous fit within 0.5 d; the
// peaks are good to about a reduced pixel, so where the previous frame's own drift (its fits against the ones
// before, sub-pixel) agrees with it within 0.1 d, that one is used. Each detection takes the previous fit
// nearest to its prediction (previous centre + drift) within kWarmReach = 0.25 d (centres of non-overlapping
// discs are >= ~0.9 d apart: no other particle is that near), one to one, nearest pairs first, and starts
// there with the previous radius, A and B; it skips the centroid passes. The others (new particles, peaks of
// discs cut by the border) start cold, from two centroid passes. Sweeps: one over every detection; then the
// remaining `sweeps - 1` over the cold detections, the warm ones whose fit moved from its start by more than
// kWarmMove = 0.01 px and 3 sigma (sqrt(sigma_row^2 + sigma_col^2): a local motion other than the one drift;
// noise alone moves a refit by ~1.4 sigma per axis), and every detection within reach of either (R_i + R_j +
// reach_margin()). The dropped-fit merges, splits and border refits that follow are unchanged. A frame with
// no previous fits (the first, or after forget()), another size, or fewer than max(8, n / 4) detections with a
// previous fit within 0.5 d starts every fit cold, exactly as with warm_start false: single images give the
// same fits. Measured (bench_tracking_independent, both generators, 40 frames at 0.2 px per frame and 20 at
// 8): every RMS, p99, recall, precision, pull and link number equal or better; 0.57x the fits per frame at
// 0.2 px per frame, 0.61x at 8 (test WarmStart.FewerFitsSameAccuracyAtSlowAndFastDrift), 0.97x in a shear
// flow whose one drift is up to 0.5 px wrong (the moved fits are refitted, accuracy kept). Not thread-safe
// state: track_sequence starts every 16th frame cold (kWarmBlock) so that its output does not depend on the
// thread count.
#pragma once

#include <algorithm>
#include <array>
#include <cstddef>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "granflow/tracking/Detection.hpp"
#include "granflow/tracking/PeakFinder.hpp"

namespace granflow::tracking {

enum class Refinement { Centroid, LeastSquares };
const char* to_string(Refinement r);
// The inverse of to_string; std::nullopt for an unknown name.
std::optional<Refinement> refinement_from_string(const std::string& s);

struct RefineOptions {
  Refinement method = Refinement::LeastSquares;
  double diameter_px = 20;  // nominal particle image diameter, px (`particle: diameter_px`)
  double diameter_min_px = 0, diameter_max_px = 0;  // range of image diameters, px; 0: diameter_px
  ParticleShape shape = ParticleShape::Disc;        // from the image model (ImageModel.hpp)
  int centroid_iterations = 10;  // at most (a least-squares refinement starts after at most 2)
  double tolerance = 0.005;      // px: centroid converged when the mask moves less
  double mask_margin = 1.5;      // px beyond the disc radius
  int sweeps = 2;                // least squares: passes over all particles
  int iterations = 6;  // least squares: at most this many Levenberg–Marquardt steps per particle per sweep
  double edge_width = 0;  // px; 0: fitted on the first frame refined
  // Particles whose centre is less than edge_margin x their radius inside the image are dropped (cut by the
  // border: unreliable). 0 keeps everything whose centre is inside; negative values keep centres outside.
  double edge_margin = 0.5;
  // After the sweeps and after a fit is dropped (merged, split, cut by the border), refit every particle
  // (default) or only the fits whose model changed, until they stop moving (false: refit_chain, Refiner.hpp
  // "Refits"; as accurate on the DEM silo, but 14 % more instructions per frame; bench_tracking_speed
  // --refit-chain; not a configuration key).
  bool refit_all = true;
  // Least squares in a sequence: start each fit from the previous frame's converged fit of the same particle,
  // moved by the frame's drift, instead of from the centroid (Refiner.hpp "Warm start"; `refine: warm_start`).
  // The first frame, and every detection without a previous fit near its prediction, start cold.
  bool warm_start = true;
};

// Where the refinement's time goes (seconds and counts, summed over the frames refined while profiling is on;
// bench_tracking_speed --breakdown). The least-squares split (pixels, neighbours, fit) covers every sweep,
// the refits' and the edge-width search's included.
struct RefineTimes {
  double radii = 0;          // first radii along the rays and the merge of the peaks
  double centroid = 0;       // centroid passes: the power diagram painted and the steps
  double edge_width = 0;     // the first frame's edge-width search (its fits too)
  double sweeps = 0;         // the least-squares sweeps
  double refits = 0;         // coincident fits merged and the sweeps repeated
  double drop = 0;           // border-cut detections dropped
  double ls_pixels = 0;      // least squares: the neighbour search and each annulus's pixels gathered
  double ls_neighbours = 0;  // the neighbours' discs subtracted from the annulus
  double ls_fit = 0;         // the Levenberg-Marquardt steps (normal equations, solves) and the covariance
  std::size_t frames = 0, fits = 0, pixels = 0, neighbours = 0, evaluations = 0, rejected = 0;
  std::size_t warm = 0, cold = 0;  // detections started from the previous frame's fits, and from centroids
};

// The frame a spot feature image came from (bright-on-dark: feature = frame - B, so frame - feature is the
// background light B; SpotRefiner.hpp "Illumination"). frame: CV_32F, the feature's size, or nullptr (none).
// spatial: B is the per-frame spatial background (Background.hpp), whose leakage term is then in the sigma.
struct SpotLight {
  const cv::Mat* frame = nullptr;
  bool spatial = false;
};

class Refiner {
 public:
  struct Fit;  // Refiner.cpp
  // Throws InputError for impossible options.
  explicit Refiner(RefineOptions options);

  // Refines the peaks of one feature image; pixel_noise is its noise (PeakFinder::pixel_noise()).
  Detections refine(const cv::Mat& feature, const std::vector<Peak>& peaks, double pixel_noise);

  double edge_width() const { return edge_width_; }  // px, after the first least-squares frame
  const RefineOptions& options() const { return options_; }
  // The background's standard error per pixel of the feature images to come (CV_32F, feature units,
  // Background::feature_error; the "Uncertainty" V_b). nullptr or an empty or other-sized map: none (the
  // variance as without it). The map must outlive the refine() calls that use it.
  void set_background_error(const cv::Mat* e) { bg_error_ = e; }
  // Spots (ParticleShape::Spot): the frame the feature images to come are computed from and whether their
  // background is the per-frame spatial one (SpotRefiner.hpp SpotLight, "Illumination"); nullptr: none. The
  // frame must outlive the refine() calls that use it.
  void set_light(const cv::Mat* frame, bool spatial) { light_ = {frame, spatial}; }
  // Stage timers (RefineTimes); off by default (they cost ~1 % of the least-squares time).
  void set_profiling(bool on) { profile_ = on; }
  const RefineTimes& times() const { return times_; }
  // The next frame starts cold (RefineOptions::warm_start): call it when the next frame does not follow the
  // last one refined (a gap, another sequence). refine() keeps each frame's fits for the next.
  void forget() { prev_.clear(), prev_drift_ok_ = false; }

 private:
  double initial_radius(const cv::Mat& f, double row, double col) const;
  std::size_t warm_from_previous(Detections& det, std::vector<char>& warm, std::vector<double>& contrast,
                                 std::vector<double>& background, int rows, int cols);
  void warm_sweeps(const cv::Mat& f, Detections& det, std::vector<double>& contrast,
                   std::vector<double>& background, const std::vector<char>& warm) const;
  bool cut_by_border(const Detection& d, int rows, int cols) const;
  Detections drop_cut(Detections& d, int rows, int cols) const;
  std::size_t merge_coincident(Detections& d, double factor, bool average,
                               std::vector<double>* contrast = nullptr,
                               std::vector<double>* background = nullptr, Detections* gone = nullptr) const;
  void refit_chain(const cv::Mat& f, Detections& d, std::vector<double>& contrast,
                   std::vector<double>& background, const std::vector<char>& seeds, int min_passes) const;
  void refit_around(const cv::Mat& f, Detections& d, std::vector<double>& contrast,
                    std::vector<double>& background, const Detections& gone, int min_passes) const;
  // px: a particle within R_i + R_j + reach_margin() of another has it in its fitted model (least_squares).
  double reach_margin() const { return std::max(6.0, 5.5 * edge_width_ + 2.0); }
  void paint(const Detections& d, int rows, int cols, const std::vector<char>* only = nullptr);
  void centroid_step(const cv::Mat& f, int i, double noise, Detection& d) const;
  void least_squares(const cv::Mat& f, Detections& d, std::vector<double>& contrast,
                     std::vector<double>& background, double s, int sweeps, double* rss_out,
                     double band_px = 0, const std::vector<char>* active = nullptr) const;
  double hollow_fraction(const cv::Mat& f, const Detection& d, double contrast, double background) const;
  double edge_along(const cv::Mat& f, double row, double col, double dr, double dc, float half) const;
  std::size_t split_pairs(const cv::Mat& f, Detections& d, std::vector<double>& contrast,
                          std::vector<double>& background) const;
  RefineOptions options_;
  // Radius bounds, px: a fit outside [r_lo_, r_fail_] fails; starts and centroids are clamped to
  // [r_start_lo_, r_hi_] (r_lo_ for the centroid).
  double r_lo_ = 0, r_start_lo_ = 0, r_hi_ = 0, r_fail_ = 0;
  double edge_width_ = 0;
  cv::Mat labels_, power_;  // pixel owners (power diagram of the current estimates)
  bool profile_ = false;
  mutable RefineTimes times_;
  // Whether each detection's last least-squares fit succeeded (least_squares; indices of its last call).
  mutable std::vector<char> fit_ok_;
  const cv::Mat* bg_error_ = nullptr;  // set_background_error
  SpotLight light_;                    // set_light
  // Whether each detection's last fit stopped at the iteration limit before converging (refit_chain).
  mutable std::vector<char> fit_open_;
  // Whether each detection's fit in the last least_squares call computed the sector-robust variance, and the
  // move (px) above which a fit skips it (refit_chain; infinite otherwise).
  mutable std::vector<char> fit_robust_;
  mutable double robust_below_ = std::numeric_limits<double>::infinity();
  // The previous frame's converged fits (their fit succeeded), with their contrast and background, and its
  // size (warm_start).
  struct PreviousFit {
    Detection d;
    double contrast, background;
  };
  std::vector<PreviousFit> prev_;
  int prev_rows_ = 0, prev_cols_ = 0;
  // The drift (row, col, px per frame) the last warm frame started from, and that frame's fits against the
  // ones before (prev_drift_ok_: measured).
  std::array<double, 2> start_drift_{}, prev_drift_{};
  bool prev_drift_ok_ = false;
  static constexpr double kChainMove = 0.02;  // px (refit_chain)
  static constexpr int kChainPasses = 8;
  static constexpr double kWarmReach = 0.25;  // d: a detection this far from a prediction starts cold
  static constexpr double kWarmAgree = 0.1;   // d: the peaks' drift and the fits' agree
  static constexpr double kWarmMove = 0.01;   // px: a warm fit that moved more (and > 2 sigma) is refitted
};

}  // namespace granflow::tracking
