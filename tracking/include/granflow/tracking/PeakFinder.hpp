// Particle detection: convolution of the feature image with a particle template, then local maxima
// (Tsai & Gollub 2004, PRE 70, 031303: correlating the image with a particle template turns each particle
// into a sharp peak even in a dense packing where particles touch).
//
// Template: a disc of radius r_in = 0.4 d minus a ring out to r_out = 0.55 d, weighted to zero mean. A flat
// disc of any cross-section radius up to ~0.5 d gives its highest response at its centre, a uniform
// background gives zero, and the neighbours of a particle, which touch its rim, fall in the negative ring and
// sharpen the peak. The convolution runs on the feature image reduced by an integer factor (area averaging)
// so that r_in is about 2.5 px there: the template stays small and detection costs well under a millisecond
// per 512 x 480 frame; the sub-pixel position comes from the refinement at full resolution.
//
// A local maximum is a detection when its response exceeds both min_snr times the response's noise (from the
// pixel noise, estimated robustly per frame) and min_fraction of the response of a full-contrast disc (full
// contrast: the 90 % quantile of the reduced feature image) of radius r_ref = min(r_in, diameter_min_px / 2),
// r_in without a diameter range; of two maxima closer than min_separation the weaker is dropped. (Issue 17:
// with r_ref = r_in = 0.4 d, min_fraction 0.2 drops cross-sections under ~0.2 d; a sheet cutting spheres
// off-centre makes them, and `particle: diameter_range_px: [lo, hi]` now finds them down to lo / 2.)
#pragma once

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
  int scale = 0;              // reduction factor; 0: automatic (r_in about 2.5 px after reduction)
};

struct Peak {
  double row = 0, col = 0;  // px, full resolution (to within about one reduced pixel)
  double response = 0;      // template response (feature units x reduced px^2)
  double snr = 0;           // response / its noise
};

class PeakFinder {
 public:
  // Throws InputError for impossible options.
  explicit PeakFinder(PeakOptions options);

  // Peaks of a CV_32F feature image (particles bright), strongest first.
  std::vector<Peak> find(const cv::Mat& feature);

  double pixel_noise() const { return pixel_noise_; }  // robust sigma of the feature image, last frame
  double contrast() const { return contrast_; }        // particle level of the feature image, last frame
  int scale() const { return scale_; }
  const PeakOptions& options() const { return options_; }
  const cv::Mat& response() const { return response_; }  // reduced resolution, last frame
  // The feature value of one grey level of the images (0: continuous, the default): the noise estimate is
  // then the estimated from the fraction of differences below a class boundary and is at least step /
  // sqrt(12) (robust_pixel_noise).
  void set_grey_step(double step) { grey_step_ = step; }
  double grey_step() const { return grey_step_; }

 private:
  PeakOptions options_;
  int scale_ = 1;
  cv::Mat kernel_;
  double kernel_norm_ = 0, kernel_positive_ = 0;
  cv::Mat small_, response_, dilated_;
  double pixel_noise_ = 0, contrast_ = 0;
  double grey_step_ = 0;
};

// Robust noise of an image: 1.4826 MAD of horizontal neighbour differences / sqrt(2), from a sample of rows.
// step > 0: the image is quantised to that step (one grey level in the image's units); sigma is then solved
// from the fraction F of differences below the class boundary b nearest the median, F = erf(b / (2 sigma)),
// and is at least step / sqrt(12), so that it is never 0 on low-noise 8-bit images whose neighbour
// differences are mostly 0 (PeakFinder.cpp).
double robust_pixel_noise(const cv::Mat& image, double step = 0);

}  // namespace granflow::tracking
