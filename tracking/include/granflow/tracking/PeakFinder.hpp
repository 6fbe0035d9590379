// Particle detection: convolution of the feature image with a particle template, then local maxima
// (Tsai & Gollub 2004, PRE 70, 031303: correlating the image with a particle template turns each particle
// into a sharp peak even in a dense packing where particles touch).
//
// Template: a disc of radius r_in = 0.4 d minus a ring out to r_out = 0.55 min(max(d, d_max), 1.15 d) (d_max
// = diameter_max_px: the ring reaches the rim of discs up to 15 % larger than nominal), weighted to zero mean.
// A flat disc of any cross-section radius up to r_out gives its highest response at its centre, a uniform
// background gives zero, and the neighbours of a particle, which touch its rim, fall in the negative ring and
// sharpen the peak. The convolution runs on the feature image reduced by an integer factor (area averaging)
// so that r_in is about 2.5 px there: the template stays small and detection costs well under a millisecond
// per 512 x 480 frame; the sub-pixel position comes from the refinement at full resolution.
//
// A local maximum is a detection when its response exceeds both min_snr times the response's noise (from the
// pixel noise, estimated robustly per frame) and min_fraction of the response of a full-contrast disc (full
// contrast: the 90 % quantile of the reduced feature image) of radius r_ref = min(r_in, d_min / 2), d_min =
// diameter_min_px or, without a range, 0.4 d (slice mode: chords down to ~0.2 d with the defaults; issue 17:
// with r_ref = r_in, min_fraction 0.2 dropped chords under ~0.25 d); and when the feature image at the
// (interpolated) maximum is at least half the particle level: a maximum off every disc -- in a narrow gap
// whose two rims fill the core, or beside a disc cut by the border -- is no particle's centre. Of two maxima
// closer than min_separation the weaker is dropped.
// Within h (the template's half-width, reduced px) of the image's edge the reflected border counts pixels
// twice, so the noise term of the threshold and the SNR use the folded template's norm at that pixel (1.21 x
// the interior's on the outermost reduced row or column for D = 20 px, 1.46 in a corner, 0.85-0.94 just
// inside; PeakFinder.cpp disc_fold), as for spots below.
//
// Small cross-sections (issue 17; discs, `detect: small_templates`, on by default): a laser sheet cuts every
// sphere at a random height, so its chords have radii from 0 to d / 2, and a polydisperse range may reach
// far below the nominal diameter; the nominal template misses small discs beside large ones (their rims fill
// its core and ring: chords of r 0.2-0.25 d 0.80 found, discs of r 5-10 px in a [10, 40] px range 0.66). A
// bank of smaller templates, one per octave of diameter below D, D_k = D 2^-k, down to d_min (diameter_min_px,
// or 0.4 d without a range; the last D_k within half an octave below it; none when d_min >= 0.7 D), each the
// same core-minus-ring at 0.4 and 0.55 D_k on the image reduced by floor(0.4 D_k / 2) (core ~2 px there;
// D = 20 px: one template, D_1 = 10 px, reduction 2, core 4 px and ring 5.5 px at full resolution, matched
// to chords of r 4-5.5 px), looks for what the nominal one left: the local maxima of each (largest first,
// window 0.3 D_k) above min_snr x its own noise (its folded norm at the border) and min_fraction x the
// response of a full-contrast disc of radius min(0.4 D_k, d_min / 2), on a disc (feature >= half the
// particle level), are kept when
//   - they lie outside the disc of every bank peak kept before and of every nominal maximum above the
//     thresholds (those min_separation drops included): farther than that peak's rim radius (seen from it:
//     the median of 16 rays' distances to the first pixel below half the particle level) + 0.2 D_k, and at
//     least min_separation (a cross-section touching a disc lies its own radius, >= 0.4 D_k, outside it).
//     Inside the disc of a nominal maximum that is not at the centre of a round disc (its rays' quartiles
//     differ by more than half its rim radius + 1 px: a maximum at the contact of two touching small
//     cross-sections, or on the edge of a larger disc, issue 17 "chords2") a peak is kept unless that
//     maximum lies within half the peak's own rim radius + 1 px of it (then both are on the same disc), or
//     the peak's disc reaches the border (it may be the visible part of a cut disc);
//   - they are on a small disc: the upper quartile (12th of 16) of their own rim rays is below the next
//     larger template's core radius (0.4 D_{k-1}); from a maximum on the inner edge of a larger disc more
//     than a quarter of the rays run on across it (such maxima are the bank's false peaks on large discs);
//   - they are at least half their rim radius + 1 px inside the image (the reflected border makes a cut
//     disc's sliver a lens centred on the edge, a small disc to this template).
// A nominal peak within a kept bank peak's rim radius + 0.5 px (on that small disc's rim: the contact of a
// pair, from which the fit was one disc over both) is dropped: the bank's peak takes its place. The other
// nominal peaks keep their order and values, the bank's follow them, strongest first within a scale; the
// refinement takes them all (Refiner.hpp: merged starts, overlap rules). Measured
// (tests/validation/test_tracking_sections.cpp): chords of r 4-5 px among full discs 1.00 (was 0.80); in a
// [10, 40] px range discs of r 5-10 px 0.995 (was 0.66); 20 sheets through a packing (slow
// `Sections.DISABLED_ManySheetsBothGenerators`), every chord-radius bin >= 0.2 d at least 0.9957 on both
// generators at SNR 20 and 5 (r 4-5 px 0.9902-0.9945 before the pair and edge rule); full discs (d 20 px
// +- 10 %) the same detections. Cost: `Sections.SmallTemplatesCost`, `Sections.DISABLED_DetectionInstructions`.
// Where its peaks could be kept (fpsB, "the partial bank", PeakFinder.cpp bank_open_pixels): only on a pixel
// of at least half the particle level outside every round nominal maximum's covered disc; each template
// filters, tests maxima and walks rays only around such pixels, and is skipped on a frame without any (on
// bench/track_io.sh's full-disc frames the bank found ~517 maxima a frame and kept none: 3.20 -> 1.87 M
// instructions a frame, bench/README.md "Detection and background (fpsB)"). The same peaks.
//
// Spots (shape Spot, image model bright_spot): the template is the matched filter of a Gaussian spot of
// sigma_0 = D / 4 (D = diameter_px, the spot's 1/e^2 diameter; SpotRefiner.hpp), made zero-mean over its
// square window of half-width h = ceil(3 sigma_0):
//   K(i, j) = g(i) g(j) - (sum_k g(k))^2 / (2 h + 1)^2,   g(k) = exp(-k^2 / (2 sigma_0^2)),  |i|, |j| <= h,
// computed as a separable Gaussian filter minus a box filter (cost independent of D's square). It is
// Crocker & Grier's bandpass (1996, J. Colloid Interface Sci. 179, 298, section 2: Gaussian smoothing minus a
// boxcar average, as in trackpy's `locate`) with the smoothing Gaussian widened from the noise's ~1 px to the
// spot's own sigma, which makes it the matched filter, the linear filter of largest signal-to-noise ratio for
// a known spot in white noise (Turin 1960, IRE Trans. Inf. Theory 6, 311). A uniform background gives zero.
// Maxima at least min_separation apart (0: 0.5 D = 2 sigma_0, below which two spots' filtered images merge)
// whose response exceeds min_snr times the response's noise are kept, and then only those whose response is
// at least min_fraction of the median response of all kept maxima (a relative mass threshold, as trackpy's
// `minmass` but independent of the exposure): dim out-of-focus spots and noise peaks on a spot's flank go.
// No reduction (scale 1) unless sigma_0 >= 4 px (D >= 16): then scale = floor(sigma_0 / 2). Within h of the
// image's edge the reflected border counts pixels twice, so the response's noise there is that of the folded
// template (its norm, per pixel; up to ~1.4 x the interior's) and so are the threshold and the SNR. On white
// noise a smoothed field has ~0.04 maxima above 5 sigma per 512 x 480 frame (Adler 1981, ch. 6).
#pragma once

#include <array>
#include <cstddef>
#include <vector>

#include <opencv2/core.hpp>

#include "granflow/tracking/ImageModel.hpp"

namespace granflow::tracking {

struct PeakOptions {
  double diameter_px = 20;  // nominal particle image diameter in px (`particle: diameter_px`)
  // The range of image diameters, px (`particle: diameter_range_px`); 0: diameter_px. Polydisperse particles
  // and discs cut off-centre by the sheet give images between these.
  double diameter_min_px = 0, diameter_max_px = 0;
  ParticleShape shape = ParticleShape::Disc;  // from the image model (ImageModel.hpp)
  double min_separation = 0;  // px; 0: 0.3 d (two touching cross-sections of radius 0.15 d stay apart)
  double min_snr = 5;         // response / its noise
  double min_fraction = 0.2;  // response / that of a full-contrast disc of radius min(0.4 d, d_min / 2)
                              // (d_min: diameter_min_px, or 0.4 d without a range)
  int scale = 0;              // reduction factor; 0: automatic (r_in about 2.5 px after reduction)
  // Discs: the bank of smaller templates for small cross-sections (`detect: small_templates`; "Small
  // cross-sections" above); false: the nominal template only, as before issue 17's bank.
  bool small_templates = true;
};

struct Peak {
  double row = 0, col = 0;  // px, full resolution (to within about one reduced pixel)
  double response = 0;      // template response (feature units x reduced px^2)
  double snr = 0;           // response / its noise
};

// Where the detection's time goes (seconds, summed over the frames found while profiling is on;
// bench_tracking_speed --breakdown).
struct DetectTimes {
  double noise = 0;     // robust_pixel_noise
  double reduce = 0;    // area reduction by scale
  double convolve = 0;  // the template (and the spots' box filter)
  double level = 0;     // the particle level (90 % quantile)
  double maxima = 0;    // dilation, the local maxima above the threshold, sub-pixel interpolation
  double separate = 0;  // spots' mass threshold, sorting, minimum separation
  double bank = 0;      // discs: the smaller templates of the bank (small cross-sections)
  std::size_t frames = 0, peaks = 0;
};

class PeakFinder {
 public:
  // Throws InputError for impossible options.
  explicit PeakFinder(PeakOptions options);

  // Peaks of a CV_32F feature image (particles bright), strongest first.
  std::vector<Peak> find(const cv::Mat& feature);

  double pixel_noise() const { return pixel_noise_; }  // robust sigma of the feature image, last frame
  // Particle level of the feature image, last frame (spots: the median peak amplitude of the maxima kept).
  double contrast() const { return contrast_; }
  int scale() const { return scale_; }
  const PeakOptions& options() const { return options_; }
  const cv::Mat& response() const { return response_; }  // reduced resolution, last frame
  // The feature value of one grey level of the images (0: continuous, the default): the noise estimate is
  // then the estimated from the fraction of differences below a class boundary and is at least step /
  // sqrt(12) (robust_pixel_noise).
  void set_grey_step(double step) { grey_step_ = step; }
  double grey_step() const { return grey_step_; }
  void set_profiling(bool on) { profile_ = on; }
  // The fast paths (PeakFinder.cpp, fpsB; the same peaks): the local maxima tested only where the response
  // exceeds the lowest threshold, and the discs' bank computing each template's response only where a peak
  // it finds could be kept (bank_open_pixels, "the partial bank"), none on a frame where nowhere. Off: the
  // straightforward paths (cv::dilate of the whole response; every template on the whole image on every
  // frame), which tests compare them with. bank_skipped(): templates skipped so far; bank_partial(): run in
  // part, on bank_area() reduced px in all.
  void set_fast_paths(bool on) { fast_ = on; }
  std::size_t bank_skipped() const { return bank_skipped_; }
  std::size_t bank_partial() const { return bank_partial_; }
  std::size_t bank_area() const { return bank_area_; }
  const DetectTimes& times() const { return times_; }

 private:
  void spot_template();  // the spot's matched filter (above), PeakFinder.cpp
  double spot_noise_factor(int r, int c) const;
  double spot_fold_factor(int dr, int dc) const;  // at distances dr, dc <= h from the edges, not both h
  void disc_fold();  // the disc template folded at the border (PeakFinder.cpp)
  double disc_noise_factor(int r, int c) const;
  std::array<double, 16> rim_rays(const cv::Mat& f, double row, double col, double level, int reach,
                                  int give_up = 0, int first = 0) const;
  void small_sections(const cv::Mat& feature, std::vector<Peak> cover, std::vector<Peak>& kept);
  std::size_t bank_open_pixels(const cv::Mat& feature, double level, const std::vector<Peak>& cover,
                               const std::vector<double>& radius, const std::vector<char>& round,
                               std::size_t n_nominal, double margin, double cell);
  // One smaller template of the bank (PeakFinder.cpp): its diameter (full-resolution px), reduction, kernel,
  // norm, min_fraction reference, matched-disc response (core sum), border fold and work images.
  struct Scale {
    double diameter = 0;
    int scale = 1;
    cv::Mat kernel;
    double norm = 0, positive = 0, matched = 0;
    std::vector<double> nf;
    int h = 0;
    cv::Mat small, response, dilated;
  };
  static constexpr int kBankPerOctave = 1;    // templates per octave of diameter
  static constexpr double kBankBelow = 0.7;  // a bank only when d_min < kBankBelow D
  std::vector<Scale> bank_;
  bool fast_ = true;
  std::size_t bank_skipped_ = 0, bank_partial_ = 0, bank_area_ = 0;
  // bank_open_pixels: pixels inside a round nominal maximum's disc; the open pixels; the candidate reduced
  // pixels of the partial bank.
  std::vector<unsigned char> mask_, cand_;
  unsigned char stamp_ = 0;
  std::vector<std::array<int, 2>> unc_;
  std::vector<std::array<int, 4>> bands_;
  std::vector<std::array<int, 2>> ray_;  // the rim rays' pixel offsets, 16 x ray_reach_ (rim_rays)
  int ray_reach_ = 0;
  double matched_ = 0;  // the nominal template's core sum
  PeakOptions options_;
  int scale_ = 1;
  cv::Mat kernel_;
  double kernel_norm_ = 0, kernel_positive_ = 0;
  cv::Mat small_, response_, dilated_;
  // Spots: the separable Gaussian g and the box filter's coefficient (sum g)^2 / (2 h + 1)^2.
  cv::Mat spot_g_, box_;
  double spot_box_ = 0;
  int spot_h_ = 0;
  std::vector<std::array<double, 3>> spot_fold_;  // the template folded at the border (PeakFinder.cpp)
  std::vector<double> disc_nf_;  // discs: the folded template's norm / the interior's, (h + 1)^2 distances
  int disc_h_ = 0;
  double min_nf_ = 1;  // the smallest noise factor (disc_noise_factor or spot_noise_factor) anywhere
  double pixel_noise_ = 0, contrast_ = 0;
  double grey_step_ = 0;
  bool profile_ = false;
  DetectTimes times_;
};

// Robust noise of an image: 1.4826 MAD of horizontal neighbour differences / sqrt(2), from a sample of rows.
// step > 0: the image is quantised to that step (one grey level in the image's units); sigma is then solved
// from the fraction F of differences below the class boundary b nearest the median, F = erf(b / (2 sigma)),
// and is at least step / sqrt(12), so that it is never 0 on low-noise 8-bit images whose neighbour
// differences are mostly 0 (PeakFinder.cpp).
double robust_pixel_noise(const cv::Mat& image, double step = 0);

}  // namespace granflow::tracking
