// Fourier spectrum of a background-velocity series (paper section IV, Fig. 9).
//
// Normalisation (the paper's, unnormalised): for the series v_n, n = 0..N-1, of one component,
//   V_k = sum_{n=0}^{N-1} v_n exp(-2 pi i k n / N),     |V_k| in d/tau (a sum of N velocities),
// computed with FFTW (r2c, double), k = 0..K (default K = 400, Fig. 9; capped at N/2). Mode k has frequency
// f_k = k / (N dt) (1/tau) and period N dt / k (tau). Conventions: |V_0| = N |mean of v|; a sinusoid
// v_n = A sin(2 pi k0 n / N + phi) with integer 0 < k0 < N/2 gives |V_k0| = N A / 2, i.e. amplitude
// A = 2 |V_k| / N; white noise of standard deviation s gives E|V_k|^2 = N s^2 for every 0 < k < N/2.
//
// The series must be uniformly spaced in time (every interval within `spacing_tolerance` of the median):
// otherwise the spectrum is unavailable and the reason names the first gap. Intervals without any particle
// (NaN) are filled by linear interpolation between their neighbours (at the ends: the nearest value) and
// counted; the spectrum is unavailable when more than `max_filled_fraction` of the series is filled. Why fill
// rather than refuse: a sheet's field of view is occasionally empty for a frame, and refusing would discard
// the whole series for one frame; dropping the point instead would break the uniform spacing and shift every
// later phase. Interpolation is a low-pass over the filled points only, so it changes |V_k| by at most about
// (filled / N) of the series' power, concentrated at high k; the count is reported next to the result.
//
// Uncertainty: one DFT of one series has no error bar (|V_k| of noise fluctuates by ~50 % from mode to mode).
// The segment-averaged (Bartlett) magnitude spectrum cuts the series into S consecutive segments of
// L = floor(N / S) points (the last N - S L points are dropped), takes the same unnormalised DFT of each at
// its own resolution (mode j at frequency j / (L dt)), and gives the mean of |V_j| over the segments with its
// standard error (std over segments / sqrt(S)). A sinusoid on the segment grid gives L A / 2 there.
//
// Wave band ratio (the headline number of Fig. 9): the mean of the segment-averaged |V_j| over the modes of a
// wave band divided by its mean over a reference band, per component, both bands given in frequency:
// default wave band band_lo..band_hi = 0.1..0.5 /tau (the paper's modes 10-50 of N = 10,000 at 0.01 tau,
// periods 2-10 tau: the velocity waves, present in x, absent in y and z) and reference (noise) band
// noise_lo..noise_hi = 1.5..4 /tau (modes 150-400, the top of Fig. 9's range, where the
// three components have the same noise). White noise gives 1; a wave gives >> 1. Its error is a bootstrap
// over the segments (block_bootstrap with the segments as blocks, sums of |V_j| over each band per segment),
// times sqrt(S/(S-1)): with so few blocks the bootstrap's plug-in variance is noticeably low.
// The same ratio from the single full-length DFT is given too, without error.
#pragma once

#include <array>
#include <cstddef>
#include <limits>
#include <string>
#include <vector>

#include "granflow/compare/Background.hpp"
#include "granflow/compare/Bootstrap.hpp"
#include "granflow/schema/StatsFile.hpp"

namespace granflow::compare {

struct SpectrumOptions {
  int modes = 400;   // K: modes 0..K of the full series (capped at N/2)
  int segments = 8;  // S of the segment-averaged spectrum (>= 2)
  // Intervals of the series used: t0 <= start and end <= t1 (tau).
  double t0 = -std::numeric_limits<double>::infinity();
  double t1 = std::numeric_limits<double>::infinity();
  double band_lo = 0.1, band_hi = 0.5;    // wave band, 1/tau (inclusive)
  double noise_lo = 1.5, noise_hi = 4.0;  // reference (noise) band, 1/tau (inclusive); the upper limit keeps
                                          // the elastic timescale (~30 /tau) out of the reference
  double spacing_tolerance = 1e-4;        // relative to the median interval
  double max_filled_fraction = 0.05;      // empty intervals filled by interpolation, at most this fraction
  BootstrapOptions bootstrap;             // resamples and seed of the band-ratio error (blocks = segments)
};

struct Spectrum {
  std::string label;
  Layer layer;
  SpectrumOptions options;  // as used
  bool available = true;
  std::string unavailable_reason;
  std::array<bool, 3> measured{};
  std::array<std::string, 3> axis_reason;

  std::size_t n = 0;     // N, points of the series used
  double dt = 0;         // tau
  double t_start = 0;    // start of the first interval used, tau
  int filled = 0;        // empty intervals filled by linear interpolation
  int longest_fill = 0;  // longest run of them

  // Full-length DFT, k = 0..K.
  std::vector<double> mode;
  std::vector<double> frequency;                 // 1/tau
  std::vector<double> period;                    // tau (infinity for k = 0)
  std::array<std::vector<double>, 3> magnitude;  // |V_k|, d/tau; NaN for unmeasured axes

  // Segment-averaged spectrum, j = 0..L/2.
  int segments = 0;
  std::size_t segment_length = 0;  // L
  std::vector<double> segment_mode;
  std::vector<double> segment_frequency;
  std::vector<double> segment_period;
  std::array<std::vector<double>, 3> segment_magnitude;      // mean over segments of |V_j|
  std::array<std::vector<double>, 3> segment_magnitude_err;  // std over segments / sqrt(S)

  // Wave band ratio per component (segment-averaged, with bootstrap error) and from the full DFT.
  // Inclusive mode ranges of the two bands at the segments' resolution ({1, 0} when a band holds no mode).
  std::array<int, 2> wave_modes{1, 0};
  std::array<int, 2> noise_modes{1, 0};
  std::array<Estimate, 3> band_ratio;
  std::array<double, 3> band_ratio_full{};  // same bands on the full-length DFT, no error
  std::string band_note;                    // why the ratio is NaN, when it is (a band without modes)
  std::string method;
};

// Unnormalised DFT magnitudes |V_k|, k = 0..min(modes, N/2), of a real series (FFTW r2c). Throws
// InputError for a NaN value or modes < 0.
std::vector<double> dft_magnitudes(const std::vector<double>& v, int modes);

// Spectrum of each measured component of the series. Throws InputError for bad options (modes < 0,
// segments < 2, bands not 0 <= lo <= hi, tolerance or fraction outside (0, 1)); returns an unavailable
// spectrum (with the reason) for an unavailable series, non-uniform spacing, too many empty intervals or a
// series too short for the segments.
Spectrum velocity_spectrum(const BackgroundSeries& series, const SpectrumOptions& options = {});

// Full-length spectrum at `path` (stats.md: inputs/<label>/layer<i>/spectrum): columns "mode", "frequency"
// (1/tau), "period" (tau, +infinity for mode 0), "vx", "vy", "vz" (d/tau, measured axes only); numbers "n",
// "dt", "t_start", "filled", "longest_fill", "band_lo", "band_hi", "noise_lo", "noise_hi",
// "band_ratio_full_x", ...; text "normalisation", "filling", "method", "unavailable_axes".
schema::StatsTable to_table(const Spectrum& spectrum, const std::string& path);
// Segment-averaged spectrum at `path` (stats.md: .../spectrum_averaged): columns "mode", "frequency",
// "period", "vx", "vx_err", ...; numbers as above plus "segments", "segment_length" (tau), "segment_points",
// "band_ratio_x", "band_ratio_x_err", ..., "wave_mode_lo/hi", "noise_mode_lo/hi" (segment modes used).
schema::StatsTable to_segmented_table(const Spectrum& spectrum, const std::string& path);

}  // namespace granflow::compare
