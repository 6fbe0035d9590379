// Trajectory ensembles with a start region R_s and a continuing region R_c (paper section V A), and the
// displacement PDFs built on them (Figs. 11, 12).
//
// The rule (paper V A): a particle starts a trajectory when it is in R_s and continues it while it stays
// within R_c; a pair (x_i, x_f) separated by a lag counts when x_i lies in R_s and every sample from x_i to
// x_f lies in R_c. With R_s = R_c this is "trajectories wholly inside the region of interest"; a larger R_c
// keeps the mobile particles that would leave a small box (which would otherwise bias the MSD low).
//
// Here: frames sit on a uniform grid (slot = round((t - t_0) / dt), dt the frame interval, every frame within
// `time_tolerance` dt of its slot; missing frames are empty slots). A run is one particle's maximal sequence
// of samples in R_c, cut where a sample leaves R_c or where the particle is missing from more than `max_gap`
// consecutive slots (a tracker's gap; 0: any missing slot ends the run; bridged slots carry no sample and are
// in no pair). Runs begin at their first sample in R_s (earlier samples start nothing and end nothing). A
// start sample must lie in R_s and in R_c (R_s is meant to lie inside R_c). Frozen particles are left out
// unless asked for.
//
// Displacement of a pair (paper V A: the initial point is advected by the background flow for the lag):
//   dx = x_f - x_i - flow.advect(x_i, i, f, time)
//      = x_f - x_i - spatial(x_i) (t_f - t_i) - (C_f - C_i),  C_k = sum_{j<k} temporal[j] (t_{j+1} - t_j),
// in d; the field is taken at the start point so that the pair sums are correlations (MeanFlow.hpp).
// The lag m counts slots (lag time m dt, tau); the "mean distance dropped" after lag m is |V| m dt (d), V the
// layer's mean x velocity over the window: measured from the successive-frame displacements whose first
// position lies in R_s (v = (x_{k+1} - x_k) / (t_{k+1} - t_k), d/tau; with its block-bootstrap sums), or
// given. Every contribution is credited to the bootstrap time block of its pair's start time (Bootstrap.hpp),
// or on request to its particle's group (BootstrapUnit below).
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <limits>
#include <span>
#include <string>
#include <vector>

#include "granflow/compare/Bootstrap.hpp"
#include "granflow/compare/Dataset.hpp"
#include "granflow/compare/MeanFlow.hpp"
#include "granflow/compare/Region.hpp"
#include "granflow/schema/StatsFile.hpp"

namespace granflow::compare {

// What a bootstrap block groups. StartTime (the default, Bootstrap.hpp): a pair belongs to the time block of
// its start; honest while the lags are short against the blocks (pairs straddling a boundary tie neighbouring
// blocks together). Particle: a pair belongs to its particle's group (particle index mod blocks); honest for
// any lag when particles move independently, blind to motions common to all particles at one time (velocity
// waves), so name it when used.
enum class BootstrapUnit { StartTime, Particle };

struct EnsembleOptions {
  Region start;       // R_s
  Region continuing;  // R_c
  int max_gap = 0;    // missing slots bridged inside a run (>= 0)
  // Frame times may lie this many frame intervals off the uniform grid (0 < tolerance < 0.5).
  double time_tolerance = 0.1;
  // The layer's mean x velocity V (d/tau); NaN: measured from the dataset.
  double mean_velocity = std::numeric_limits<double>::quiet_NaN();
  bool include_frozen = false;
  BootstrapOptions bootstrap;
  BootstrapUnit bootstrap_unit = BootstrapUnit::StartTime;
};

inline constexpr std::uint32_t kMissingSample = std::numeric_limits<std::uint32_t>::max();

// One run: slot-indexed samples of one particle, sample 0 its first start.
struct Run {
  std::uint32_t particle = 0;   // index into Dataset::particle (or the caller's numbering)
  std::int64_t first_slot = 0;  // grid slot of sample 0
  // [L] dataset frame of slot first_slot + k; kMissingSample in a bridged gap.
  std::vector<std::uint32_t> frame;
  std::vector<Vec3> position;       // [L] d (undefined where missing)
  std::vector<std::uint8_t> start;  // [L] 1 where present, in R_s and in R_c
  std::size_t length() const { return frame.size(); }
  bool present(std::size_t k) const { return frame[k] != kMissingSample; }
};

// What every table built on an ensemble states about it.
struct EnsembleInfo {
  std::string label;
  std::string file;
  std::array<bool, 3> measured{};
  std::array<std::string, 3> unavailable;  // reasons for unmeasured axes ("" when measured)
  std::string start, continuing;           // region descriptions
  std::string flow;                        // background flow subtracted
  int max_gap = 0;
  double frame_interval = 0;  // dt, tau
  double t0 = 0, t1 = 0;      // window, tau
  Estimate mean_velocity;     // V, d/tau
  std::string velocity_source;
  BootstrapOptions bootstrap_options;
  BootstrapUnit bootstrap_unit = BootstrapUnit::StartTime;
  std::string bootstrap;  // the method, in words
  // Empty when the ensemble can carry statistics, else why not (no frame interval, V zero or undefined).
  std::string unusable;
};

class Ensemble {
 public:
  // From a dataset (V measured unless options.mean_velocity is given). Throws InputError for bad options or
  // frame times off a uniform grid.
  Ensemble(const Dataset& data, MeanFlow flow, EnsembleOptions options);
  // For tracks streamed by the caller (no Dataset in memory): frame times (tau, increasing), the measured
  // axes, the flow on these frames, and V given (d/tau; its uncertainty is then taken as 0).
  Ensemble(std::vector<double> time, std::array<bool, 3> measured, MeanFlow flow, double mean_velocity,
           EnsembleOptions options, std::string label = "");

  // Runs of one particle from its samples in frame order: dataset frames (strictly increasing), positions
  // and (optionally, else empty) frozen flags. Appends to `out`.
  void split(std::uint32_t particle, std::span<const std::uint32_t> frames, std::span<const Vec3> positions,
             std::span<const std::uint8_t> frozen, std::vector<Run>& out) const;
  // Every run of the dataset, particle by particle (one particle's runs in memory at a time).
  void for_each_run(const Dataset& data, const std::function<void(const Run&)>& f) const;
  std::vector<Run> runs(const Dataset& data) const;

  const EnsembleInfo& info() const { return info_; }
  const EnsembleOptions& options() const { return options_; }
  const MeanFlow& flow() const { return flow_; }
  const std::vector<double>& time() const { return time_; }
  std::vector<int> axes() const;  // measured axes
  bool usable() const { return info_.unusable.empty(); }
  double frame_interval() const { return dt_; }
  double mean_velocity() const { return info_.mean_velocity.value; }
  double drop_per_frame() const;  // |V| dt, d
  // The lag (slots, >= 1) whose drop |V| m dt is nearest `drop` (d); 0 when the ensemble is unusable.
  std::size_t lag_for_drop(double drop) const;
  std::int64_t slots() const { return slots_; }  // last slot + 1
  std::int64_t slot(std::size_t frame) const { return slot_[frame]; }
  const TimeBlocks& blocks() const { return blocks_; }
  int block(std::size_t frame) const { return blocks_.of(time_[frame]); }  // time block of a frame
  // Bootstrap block of a contribution starting at sample k of `run` (see BootstrapUnit).
  int block(const Run& run, std::size_t k) const {
    return options_.bootstrap_unit == BootstrapUnit::Particle ? static_cast<int>(run.particle % blocks_.count)
                                                              : blocks_.of(time_[run.frame[k]]);
  }
  // Per bootstrap block: (number of velocities, sum of v_x) behind V; 0 blocks when V was given.
  const BlockSums& velocity_sums() const { return velocity_sums_; }
  // C_k, d (see the header comment).
  const Vec3& cumulative_background(std::size_t frame) const { return cumulative_[frame]; }
  // dx of a pair (start x_i in dataset frame fi, end x_f in frame ff >= fi), d.
  Vec3 displacement(const Vec3& xi, std::size_t fi, const Vec3& xf, std::size_t ff) const;

 private:
  void setup(const std::string& file);
  std::vector<double> time_;
  MeanFlow flow_;
  EnsembleOptions options_;
  EnsembleInfo info_;
  double dt_ = 0;
  std::int64_t slots_ = 0;
  std::vector<std::int64_t> slot_;
  std::vector<Vec3> cumulative_;
  TimeBlocks blocks_;
  BlockSums velocity_sums_;
};

// One pair of an ensemble at a given lag.
struct EnsemblePair {
  std::uint32_t particle = 0;
  std::uint32_t frame_i = 0, frame_f = 0;  // dataset frames
  Vec3 dx{};                               // d
};
// Every pair (x_i, x_f) of the runs at lag `lag` slots, in run order.
std::vector<EnsemblePair> pairs_at_lag(const Ensemble& ensemble, const std::vector<Run>& runs,
                                       std::size_t lag);

// Building block of the FFT sums: the start indices of a sequence cut by bootstrap block. start_block[k] is
// the block of a start at index k, or -1. For each block with starts: its starts lie in [lo, hi) and its
// pairs end in [lo, end), end = min(end_length, hi + max_lag).
struct StartWindow {
  std::size_t lo = 0, hi = 0, end = 0;
  int block = 0;
};
std::vector<StartWindow> start_windows(std::span<const int> start_block, std::size_t end_length,
                                       std::size_t max_lag);

// Lags first..last (inclusive) spaced evenly in log: round(10^(j / per_decade)), distinct, plus `last`;
// per_decade <= 0 gives every lag.
std::vector<std::size_t> log_spaced_lags(std::size_t first, std::size_t last, int per_decade);

// Attributes every ensemble table carries (regions, flow, V, frame interval, bootstrap, unavailable axes).
void add_ensemble_attributes(schema::StatsTable& table, const EnsembleInfo& info);
// A pair is credited to the block of its start time, so pairs longer than a block tie neighbouring blocks
// together and the bootstrap then underestimates errors. Empty when the blocks are at least 4 times the
// longest lag (tau), else a warning for the table's "bootstrap_note".
std::string bootstrap_overlap_note(const EnsembleInfo& info, double longest_lag);

// ---- Displacement PDFs after a given mean drop (paper Figs. 11, 12) ----

struct DisplacementPdfOptions {
  std::vector<double> drops{1.0, 8.0};  // d of mean drop
  int bins = 81;                        // odd: a bin centred on dx = 0
  // Histogram range -half_range..half_range (d); 0: automatic, 5 times the largest standard deviation of dx
  // over the measured axes rounded up to 1, 2, 2.5 or 5 x 10^k (give it to compare datasets bin for bin).
  double half_range = 0;
};

struct DisplacementPdfAxis {
  int axis = 0;
  std::vector<double> pdf, pdf_err;  // [bins] 1/d: count / (pairs * bin width)
  std::vector<double> count;         // [bins]
  Estimate mean, variance;           // of dx over all pairs, d and d^2
};

struct DisplacementPdf {
  EnsembleInfo info;
  bool available = true;
  std::string unavailable_reason;
  double drop_requested = 0;              // d
  std::size_t lag_slots = 0;              // lag nearest drop / (|V| dt)
  double lag = 0;                         // tau
  double drop = 0;                        // d: |V| lag
  double pairs = 0;                       // pairs at that lag (all of them, also those outside the range)
  double bin_width = 0, half_range = 0;   // d
  std::vector<double> centre;             // [bins] d
  std::vector<DisplacementPdfAxis> axes;  // measured axes
};

// One PDF per requested drop. Throws InputError for bad options.
std::vector<DisplacementPdf> displacement_pdfs(const Dataset& data, const MeanFlow& flow,
                                               const EnsembleOptions& ensemble,
                                               const DisplacementPdfOptions& options);
std::vector<DisplacementPdf> displacement_pdfs(const Ensemble& ensemble, const std::vector<Run>& runs,
                                               const DisplacementPdfOptions& options);
// Columns (data-schemas/stats.md "pdf_drop<D>"): displacement (d), p<axis>, p<axis>_err (1/d), count_<axis>;
// numbers drop (d), lag (tau), pairs, bin_width, var_<axis> (d^2), ... .
schema::StatsTable to_table(const DisplacementPdf& pdf, const std::string& path);

}  // namespace granflow::compare
