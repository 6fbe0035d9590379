// Velocity autocorrelations over the R_s/R_c ensemble (paper section V B, Figs. 15, 16).
//
// Velocities on a scale of n frames (paper: 10 frames of 0.01 d of drop, i.e. on 0.1 d):
//   v_k = (x_{k+n} - x_k - advect(x_k, k, k+n)) / (t_{k+n} - t_k),  d/tau, per measured axis,
// defined where both samples are present in the same run (so both lie in R_c). A pair of velocities
// (v_i, v_f), f = i + m, counts when v_i's first sample lies in R_s and both velocities belong to one run
// (every sample from x_i to x_{f+n} in R_c). At each lag the product-moment correlation coefficient over the
// ensemble of pairs:
//   r(m) = (S_if/n - S_i S_f/n^2) / sqrt((S_ii/n - (S_i/n)^2) (S_ff/n - (S_f/n)^2)),
// with n = sum w_i q_f, S_i = sum w_i q_f v_i, S_f = sum w_i q_f v_f, S_ii, S_ff, S_if likewise (w = start
// weights, q = velocity presence). The six sums are FFT correlations of each run's sequences
// (corr(w, q), corr(wv, q), corr(w, qv), corr(wv^2, q), corr(w, qv^2), corr(wv, qv)), split by the bootstrap
// block of the pair's start time exactly as the MSD sums (Msd.hpp).
//
// Decay length: r(drop) = exp(-drop / lambda) fitted (least squares on log r through r(0) = 1) over the
// initial decay, the lags 1..m_end before r first falls below `fit_until`; lambda in d and lambda / |V| in
// tau, errors from the bootstrap (the fit range is fixed from the full data, the fit redone per resample).
// For an Ornstein-Uhlenbeck velocity with correlation time T, averaged over h = n dt, the expected r is
//   r(t) = [F(t + h) + F(t - h) - 2 F(t)] / [2 F(h) - 2 F(0)],  F(u) = T^2 exp(-|u|/T) + T |u|,
// (the double integral of the exponential covariance over the two averaging windows), which is
// exp(-t/T) 2 sinh^2(h/2T) / (h/T - 1 + exp(-h/T)) for t >= h and tends to exp(-t/T) as h/T -> 0
// (tests/validation/test_compare_diffusion.cpp checks both).
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include "granflow/compare/Bootstrap.hpp"
#include "granflow/compare/Correlation.hpp"
#include "granflow/compare/Dataset.hpp"
#include "granflow/compare/Ensemble.hpp"
#include "granflow/compare/MeanFlow.hpp"
#include "granflow/schema/StatsFile.hpp"

namespace granflow::compare {

struct AutocorrelationOptions {
  int scale_frames = 10;    // n
  double max_drop = 3;      // d: lags up to this drop (infinity: all)
  double fit_until = 0.2;   // the exponential is fitted until r first falls below this
  int lags_per_decade = 0;  // table rows (0: every lag; the paper plots them on linear axes)
};

// Sums per lag m = 0..max_lag and block: [n, then per measured axis (S_i, S_f, S_ii, S_ff, S_if)], index
// m * width + q. Keeps a pointer to the ensemble, which must outlive it.
class AutocorrelationSums {
 public:
  AutocorrelationSums(const Ensemble& ensemble, int scale_frames, std::size_t max_lag);
  void add(const Run& run);         // by FFT
  void add_direct(const Run& run);  // O(L M) reference, velocities from MeanFlow::advect
  const BlockSums& sums() const { return sums_; }
  std::size_t max_lag() const { return max_lag_; }
  std::size_t width() const { return width_; }
  int scale_frames() const { return n_; }
  std::size_t longest() const { return longest_; }  // longest velocity sequence of a run
  double runs() const { return runs_; }
  const Ensemble& ensemble() const { return *ensemble_; }

 private:
  // q_k and v_k of a run (k < L - n); from advect when `literal`.
  std::size_t velocities(const Run& run, bool literal);
  const Ensemble* ensemble_;
  std::vector<int> axes_;
  int n_;
  std::size_t max_lag_, width_;
  BlockSums sums_;
  std::size_t longest_ = 0;
  double runs_ = 0;
  FftCorrelator fft_;
  std::vector<std::uint8_t> q_, w_;
  std::vector<double> v_, buf_;
};

// Throws InputError for bad options; 0 lags possible returns 0 (the result is then unavailable).
std::size_t autocorrelation_max_lag(const Ensemble& ensemble, const AutocorrelationOptions& options);

struct AutocorrelationAxis {
  int axis = 0;
  std::vector<double> r, r_err;  // [lags]
  Estimate length;               // lambda, d of drop
  Estimate length_tau;           // lambda / |V|, tau
  std::size_t fit_lags = 0;      // lags 1..fit_lags fitted
  double fit_to_drop = 0;        // d
};

struct AutocorrelationResult {
  EnsembleInfo info;
  bool available = true;
  std::string unavailable_reason;
  int scale_frames = 0;
  double scale_tau = 0, scale_drop = 0;  // n dt, |V| n dt
  double fit_until = 0;
  std::vector<double> lag, drop, count;  // [lags] m = 0..M: tau, d, pairs
  std::vector<std::size_t> table_rows;
  std::vector<AutocorrelationAxis> axes;
  double runs = 0;
};

AutocorrelationResult autocorrelation_result(const AutocorrelationSums& sums,
                                             const AutocorrelationOptions& options);
AutocorrelationResult compute_autocorrelation(const Dataset& data, const MeanFlow& flow,
                                              const EnsembleOptions& ensemble,
                                              const AutocorrelationOptions& options);
// Columns (data-schemas/stats.md "autocorrelation") lag (tau), drop (d), count, c<axis>, c<axis>_err (1);
// numbers decay_<axis> (lambda, d of drop), decay_tau_<axis> (tau), each with _err; text velocity_scale.
schema::StatsTable to_table(const AutocorrelationResult& acf, const std::string& path);

}  // namespace granflow::compare
