// Uncertainties of every statistic: a block bootstrap over time (docs/architecture.md). The analysis window is cut into
// B contiguous blocks of equal duration; every contribution (a displacement, a pair of positions, a density
// count) is credited to the block of its start time as additive sums. A statistic is a function of the summed
// sums; its uncertainty is the standard deviation of that function over R resamples that draw B blocks with
// replacement. Blocks much longer than the flow's correlation time give independent blocks; the default (20
// blocks over the window) is chosen for windows of hundreds of tau. Single-snapshot data (one frame) cannot
// be resampled in time: callers then use spatial blocks and name that method in the stats file.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

namespace granflow::compare {

// A number and its one-sigma uncertainty (NaN error when it could not be estimated).
struct Estimate {
  double value = 0;
  double error = 0;
};

struct BootstrapOptions {
  int blocks = 20;
  int resamples = 200;
  std::uint64_t seed = 20090301;
};

// Maps a time (tau) to its block: [t0, t1] cut into `count` equal blocks, the last one closed.
struct TimeBlocks {
  double t0 = 0, t1 = 1;
  int count = 1;
  int of(double t) const {
    if (count <= 1 || !(t1 > t0)) return 0;
    int b = static_cast<int>((t - t0) / (t1 - t0) * count);
    return b < 0 ? 0 : (b >= count ? count - 1 : b);
  }
};

// Additive sums per block: sums[b * width + k].
class BlockSums {
 public:
  BlockSums() = default;
  BlockSums(int blocks, std::size_t width) : blocks_(blocks), width_(width), sums_(blocks * width, 0.0) {}
  int blocks() const { return blocks_; }
  std::size_t width() const { return width_; }
  double* block(int b) { return sums_.data() + static_cast<std::size_t>(b) * width_; }
  const double* block(int b) const { return sums_.data() + static_cast<std::size_t>(b) * width_; }
  void add(int b, std::size_t k, double v) { sums_[static_cast<std::size_t>(b) * width_ + k] += v; }
  std::vector<double> total() const;
  BlockSums& operator+=(const BlockSums& o);  // same shape

 private:
  int blocks_ = 0;
  std::size_t width_ = 0;
  std::vector<double> sums_;
};

struct BootstrapResult {
  std::vector<double> value;  // statistic of the total sums
  std::vector<double>
      error;       // standard deviation over resamples (NaN where fewer than 2 resamples define it)
  int blocks = 0;  // blocks with any contribution
  int resamples = 0;
};

// `statistic` maps summed sums (width values) to the outputs; it may return NaN for undefined outputs (empty
// bins) and must return the same number of outputs every time.
using Statistic = std::function<std::vector<double>(const std::vector<double>& sums)>;
BootstrapResult block_bootstrap(const BlockSums& sums, const Statistic& statistic,
                                const BootstrapOptions& options);

// Two-way bootstrap over time blocks and groups of particles (spatial strips, or particles by id): `cells`
// holds time_blocks * groups blocks, cell (b, g) at block index b * groups + g. A time-block bootstrap alone
// cannot see the sampling noise of particles that sit in every block (a static or slowly moving packing:
// every block holds the same centres, so every resample gives the same n(y)); a bootstrap over particle
// groups alone cannot see a fluctuation the whole packing shares in time. For a statistic of sums over a
// crossed (time x group) array the variance is var_T + var_G + var_E / (B G) (random effects of the blocks,
// of the groups, and of the cells); resampling blocks estimates var_T + var_E / G (per B), resampling groups
// var_G + var_E / B (per G), resampling cells iid var_E / (B G) + ..., so
//   variance = var(blocks) + var(groups) - var(cells)
// is unbiased for it to first order (the variance-component combination: P. McCullagh, Bernoulli 6 (2000)
// 285, "Resampling and exchangeable arrays"; A. B. Owen, Ann. Appl. Stat. 1 (2007) 386, who notes that
// resampling both factors at once, the "pigeonhole" bootstrap, overestimates it by up to var_E twice). It is
// floored at the larger one-way variance (each one-way bootstrap is a lower bound). R resamples each (3 R
// statistic evaluations). With one group it is the time-block bootstrap, with one block the group bootstrap.
BootstrapResult two_way_bootstrap(const BlockSums& cells, int time_blocks, int groups,
                                  const Statistic& statistic, const BootstrapOptions& options);

// The group of a particle id among `groups` (a fixed pseudo-random assignment, splitmix64 of the id).
int particle_group(std::int64_t id, int groups);

// The method string stored with every table, e.g. "block bootstrap over time: 20 blocks of 30 tau, 200
// resamples".
std::string describe_bootstrap(const BootstrapOptions& options, double block_length_tau);

}  // namespace granflow::compare
