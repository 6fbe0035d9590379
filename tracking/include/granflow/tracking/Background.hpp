// Background (flat-field) correction: from a raw frame to a "feature image" in which particles are bright
// (about their contrast, ~1) on a background of ~0, whatever the illumination does across the image.
//
// Dark particles on a bright, unevenly lit fluid (the paper's laser sheet): feature = 1 - I / B, with B the
// brightness of the lit fluid at each pixel. Since I = L (b - (b - p) occupancy), this is (1 - p/b)
// occupancy: the illumination L cancels. Bright particles on a dark background: feature = I - B, B the dark
// level.
//
// The background B is estimated either
//   - temporally: per pixel, a high percentile (dark-on-bright; low for bright-on-dark) of a sample of frames
//     spread over the sequence, then a grey-level closing (opening) with a disc larger than a particle: where
//     the flow uncovers a pixel in some sampled frames the percentile is the fluid's brightness; where it
//     never does (a slow or static region, a short sequence) the closing fills the particle-shaped hole from
//     the fluid around it. Background features smaller than a particle (dust) are smoothed away with the
//     holes. Cheap per frame (one multiply per pixel).
//   - spatially, per frame: a grey-level closing (dark-on-bright) or opening with a disc larger than a
//     particle picks the fluid between particles, smoothed; works for static packings and single frames.
//   - from a file (a frame of the empty cell), or not at all (images already normalised).
#pragma once

#include <optional>
#include <string>

#include <opencv2/core.hpp>

#include "granflow/tracking/ImageModel.hpp"

namespace granflow::tracking {

class ImageSequence;

enum class BackgroundMethod { Temporal, Spatial, File, None };

const char* to_string(Polarity p);
const char* to_string(BackgroundMethod m);
// The inverse of to_string(BackgroundMethod); std::nullopt for an unknown name.
std::optional<BackgroundMethod> background_method_from_string(const std::string& s);

struct BackgroundOptions {
  BackgroundMethod method = BackgroundMethod::Temporal;
  double percentile =
      90;  // temporal: percentile of the sampled frames (dark-on-bright; 100 - it for bright-on-dark)
  int samples = 64;      // temporal: frames sampled evenly over the sequence (all if fewer)
  double radius_px = 0;  // temporal and spatial: closing radius, px (0: 0.75 particle diameters)
  std::string file;      // file: the background image
};

class Background {
 public:
  // Throws InputError for impossible options or an unreadable/differently sized background file.
  Background(BackgroundOptions options, Polarity polarity, double diameter_px);

  // Temporal: estimates B from the sequence (reads up to options.samples frames). File: reads it.
  void prepare(const ImageSequence& sequence);
  // Temporal from frames already in memory (CV_32F), e.g. in tests.
  void prepare(const std::vector<cv::Mat>& frames);

  // The feature image of a CV_32F frame in [0, 1] (out: CV_32F, same size).
  void feature(const cv::Mat& frame, cv::Mat& out) const;

  const cv::Mat& background() const { return background_; }  // CV_32F; empty for spatial and none
  // Change of the feature per unit change of the frame near the background: 1 for subtraction (none,
  // bright-on-dark), the mean of 1 / B for division by a prepared background (dark-on-bright temporal or
  // file), 1 for the spatial division (B is per frame; B <= 1, so 1 understates it). Used to turn a grey
  // level of the images into feature units (the noise estimate's quantisation step).
  double feature_gain() const;
  const BackgroundOptions& options() const { return options_; }
  Polarity polarity() const { return polarity_; }

 private:
  void spatial(const cv::Mat& frame, cv::Mat& b) const;
  BackgroundOptions options_;
  Polarity polarity_;
  double diameter_px_;
  cv::Mat background_, inverse_;
};

}  // namespace granflow::tracking
