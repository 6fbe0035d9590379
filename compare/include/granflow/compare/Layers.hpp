// Layer positions from the number density n(y) (paper section III B, Fig. 4): Gaussians fitted locally to
// the first peaks of n(y) beyond the frozen wall peak. Paper: flowing 1.41, 2.30, 3.18, 4.03 d (mean
// separation 0.87 d), static 1.35, 2.18, 3.00, 3.80 d (0.82 d).
#pragma once

#include <limits>
#include <string>
#include <vector>

#include "granflow/compare/Bootstrap.hpp"
#include "granflow/compare/Layer.hpp"
#include "granflow/compare/Profiles.hpp"
#include "granflow/schema/StatsFile.hpp"

namespace granflow::compare {

struct LayerFitOptions {
  int count = 4;  // layers sought (ignored when guesses are given)
  // Initial positions of the peaks, d; empty = found automatically: maxima of n(y) smoothed by a Gaussian of
  // 0.04 d that are the highest point within +-min_separation/2, beyond `search_from`, and rise above the
  // lowest smoothed value on each side within +-min_separation by > 5 % and > 4 standard errors; the first
  // `count` in increasing y.
  std::vector<double> guesses;
  // Peaks are sought at y > search_from; NaN = automatic: the frozen centres' mean y + 0.5 d when the profile
  // counted frozen particles (skips the wall peak at 0.5 d), else the start of the profile.
  double search_from = std::numeric_limits<double>::quiet_NaN();
  double min_separation = 0.5;  // d
  double window = 0.2;          // d, the fit uses the bins whose centre lies within +-window of the peak
  bool baseline = false;        // fit A exp(-(y-mu)^2/(2 s^2)) + c instead of without c
  double half_width = 0.3;      // d, half width of the returned layers (paper: 0.3 d)
};

struct FittedLayer {
  Layer layer;         // number (1 = next to the wall), centre = fitted mu, half_width from the options
  Estimate centre;     // mu, d
  Estimate width;      // s (standard deviation of the Gaussian), d
  Estimate amplitude;  // A, 1/d^3
  Estimate baseline;   // c, 1/d^3 (0 +- 0 without a baseline)
  Interval window;     // y range of the fitted bins, d
  // Peak contrast: mean n(y) within window/2 of the peak minus the mean over window < |y - peak| <=
  // min(2 window, 0.8 min_separation), 1/d^3 (the layer is kept only when it exceeds 3 times its error:
  // LayerFit::criterion).
  Estimate contrast;
};

struct LayerFit {
  bool available = true;
  std::string unavailable_reason;
  // Those found, in increasing y (fewer than asked when n(y) has fewer peaks).
  std::vector<FittedLayer> layers;
  Estimate separation;       // (y_N - y_1) / (N - 1), the mean of successive separations, d
  bool baseline = false;     // fitted with a constant baseline
  std::string method, note;  // note: why fewer layers than asked were found ("" otherwise)
  std::string criterion;     // the test a layer passed to be kept (resolved above the noise)
  std::vector<Layer> as_layers() const;
};

// Fit over the bins within the window around each peak (the window is centred once more on the first fit's
// mu, then kept for the resamples): a count-weighted log-parabola ln n = a + b y + c y^2 gives the start, a
// Levenberg-Marquardt least-squares fit of the Gaussian (+ c) the result. Errors: the fits are repeated in
// every bootstrap resample of the density sums (two-way: time blocks x strips). A peak is kept only when it
// stands above the noise: its contrast (FittedLayer::contrast) exceeds 3 bootstrap errors; when none does,
// available = false with "no layer resolved: ..." (a flat n(y)). Throws InputError for invalid options.
LayerFit fit_layers(const DensityProfile& density, const LayerFitOptions& options = {});

// Columns "layer", "y", "y_err", "width", "width_err", "amplitude", "amplitude_err", "half_width"
// (+ "baseline", "baseline_err"); numeric attributes separation, separation_err; text method, note.
schema::StatsTable to_table(const LayerFit& fit, const std::string& path);

}  // namespace granflow::compare
