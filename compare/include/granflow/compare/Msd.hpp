// Mean squared displacement Var(dx) versus lag and the diffusion constants (paper section V A, Figs. 13, 14).
//
// For each lag m (slots; t = m dt tau, drop |V| t d) and measured axis, over the R_s/R_c pairs of the
// ensemble (Ensemble.hpp):  Var(dx)(m) = S2/n - (S1/n)^2,  n = number of pairs, S1 = sum dx, S2 = sum dx^2,
// d^2.
//
// The sums by FFT, O(L log L) per run of L samples (instead of O(L M) for M lags): with presence p_k (a
// sample at slot k), start weight w_k (a sample in R_s), T_k the sample's time, Y_k = x_k - C_k (position
// less the cumulative temporal background) and s_k = spatial field at x_k, a pair's displacement is
//   dx = Y_f - Y_i - s_i (T_f - T_i) = Y_f - A_i - s_i T_f,   A_i = Y_i - s_i T_i,
// so that, with corr(u, v)(m) = sum_i u_i v_{i+m} (Correlation.hpp),
//   n  = corr(w, p)
//   S1 = corr(w, pY) - corr(wA, p) - corr(ws, pT)
//   S2 = corr(w, pY^2) + corr(wA^2, p) + corr(ws^2, pT^2) - 2 corr(wA, pY) - 2 corr(ws, pYT) + 2 corr(wsA,
//   pT)
// (the s terms only with a spatial field). Using the actual frame times T keeps this exact for slightly
// irregular frames. Per run, Y and s are shifted by constants (Y - s_bar T, s - s_bar; dx is unchanged) so
// the expanded squares lose no precision. The block bootstrap credits a pair to the block of its start time:
// each run's start weights are split by block, and the block's correlations are taken over its own window
// (starts in [lo, hi), ends in [lo, hi + M)), so a run costs ~ sum over its blocks of (L_b + M) log(L_b + M).
//
// Diffusion constant: least squares Var = 2 D t + c over the lags whose drop lies in [fit_from, fit_to] (the
// diffusive part; the paper's super- to normal-diffusive crossover is at ~1 d), D in d^2/tau, and D/|V| in d
// (rate independent: diffusion per distance dropped, paper V A / Choi et al.). Local exponent
// alpha = dlog Var / dlog t on the table lags (central differences), and the crossover drop where alpha
// first falls below alpha_threshold (interpolated in log drop). All of them are computed inside the bootstrap
// statistic, so their errors are bootstrap errors (D/|V| includes V's own uncertainty when V is measured).
#pragma once

#include <cstddef>
#include <limits>
#include <string>
#include <vector>

#include "granflow/compare/Bootstrap.hpp"
#include "granflow/compare/Correlation.hpp"
#include "granflow/compare/Dataset.hpp"
#include "granflow/compare/Ensemble.hpp"
#include "granflow/compare/MeanFlow.hpp"
#include "granflow/schema/StatsFile.hpp"

namespace granflow::compare {

struct MsdOptions {
  double max_drop = 10;  // d: lags up to this drop (or up to the longest run); infinity: all lags
  double fit_from = 2;   // d
  double fit_to = std::numeric_limits<double>::quiet_NaN();  // d; NaN: the largest lag
  double alpha_threshold = 1.1;
  int lags_per_decade = 20;  // rows of the table: log-spaced lags (0: every lag)
};

// The sums per lag m = 1..max_lag and block: [n, then per measured axis (S1, S2)], index (m - 1) * width + q.
// Keeps a pointer to the ensemble, which must outlive it.
class MsdSums {
 public:
  MsdSums(const Ensemble& ensemble, std::size_t max_lag);
  void add(const Run& run);         // by FFT
  void add_direct(const Run& run);  // O(L M) reference: every pair, dx from Ensemble::displacement
  const BlockSums& sums() const { return sums_; }
  std::size_t max_lag() const { return max_lag_; }
  std::size_t width() const { return width_; }  // values per lag
  std::size_t longest_run() const { return longest_; }
  double runs() const { return runs_; }
  double starts() const { return starts_; }
  const Ensemble& ensemble() const { return *ensemble_; }

 private:
  const Ensemble* ensemble_;
  std::vector<int> axes_;
  std::size_t max_lag_, width_;
  BlockSums sums_;
  std::size_t longest_ = 0;
  double runs_ = 0, starts_ = 0;
  FftCorrelator fft_;
  std::vector<double> buf_;  // scratch sequences
};

// Lags up to max_drop / (|V| dt), and no more than the window; 0 when the ensemble is unusable. Throws
// InputError for bad options.
std::size_t msd_max_lag(const Ensemble& ensemble, const MsdOptions& options);

struct MsdAxis {
  int axis = 0;                          // 0 x, 1 y, 2 z
  std::vector<double> var, var_err;      // [lags] d^2
  std::vector<double> alpha, alpha_err;  // [table rows] dlog Var / dlog t
  Estimate diffusion;                    // D, d^2/tau
  Estimate offset;                       // c, d^2
  Estimate diffusion_per_drop;           // D / |V|, d
  Estimate crossover_drop;               // d (NaN when alpha never falls below the threshold)
};

struct MsdResult {
  EnsembleInfo info;
  bool available = true;
  std::string unavailable_reason;
  std::vector<double> lag;              // [lags] tau: m dt, m = 1..M
  std::vector<double> drop;             // [lags] d: |V| m dt
  std::vector<double> count;            // [lags] pairs
  std::vector<std::size_t> table_rows;  // indices into lag: the log-spaced subset written to the table
  std::vector<MsdAxis> axes;            // measured axes
  double fit_from = 0, fit_to = 0;      // d, the drops actually fitted
  std::size_t fit_lags = 0;
  double alpha_threshold = 0;
  double runs = 0, starts = 0;
};

// Var, D, alpha and their bootstrap errors from accumulated sums.
MsdResult msd_result(const MsdSums& sums, const MsdOptions& options);
// The whole computation on a dataset, particle by particle. Throws InputError for bad options.
MsdResult compute_msd(const Dataset& data, const MeanFlow& flow, const EnsembleOptions& ensemble,
                      const MsdOptions& options);
// Columns lag (tau), drop (d), count, var_<axis>, var_<axis>_err (d^2), alpha_<axis>, alpha_<axis>_err;
// numbers D_<axis> (d^2/tau), offset_<axis> (d^2), D_per_drop_<axis> (d), crossover_drop_<axis> (d), each
// with _err (data-schemas/stats.md "msd"; the layers table's Dx comes from MsdAxis::diffusion).
schema::StatsTable to_table(const MsdResult& msd, const std::string& path);

}  // namespace granflow::compare
