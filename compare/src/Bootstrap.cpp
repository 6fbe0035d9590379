#include "granflow/compare/Bootstrap.hpp"

#include <fmt/format.h>

#include <cmath>
#include <random>
#include <stdexcept>

namespace granflow::compare {

std::vector<double> BlockSums::total() const {
  std::vector<double> t(width_, 0.0);
  for (int b = 0; b < blocks_; ++b) {
    const double* s = block(b);
    for (std::size_t k = 0; k < width_; ++k) t[k] += s[k];
  }
  return t;
}

BlockSums& BlockSums::operator+=(const BlockSums& o) {
  if (o.blocks_ != blocks_ || o.width_ != width_) throw std::logic_error("BlockSums: shapes differ");
  for (std::size_t i = 0; i < sums_.size(); ++i) sums_[i] += o.sums_[i];
  return *this;
}

BootstrapResult block_bootstrap(const BlockSums& sums, const Statistic& statistic,
                                const BootstrapOptions& options) {
  BootstrapResult out;
  out.value = statistic(sums.total());
  const std::size_t M = out.value.size();
  const int B = sums.blocks();
  for (int b = 0; b < B; ++b) {
    const double* s = sums.block(b);
    for (std::size_t k = 0; k < sums.width(); ++k)
      if (s[k] != 0) {
        ++out.blocks;
        break;
      }
  }
  out.error.assign(M, std::nan(""));
  if (B < 2 || options.resamples < 2) return out;
  std::mt19937_64 rng(options.seed);
  std::uniform_int_distribution<int> pick(0, B - 1);
  std::vector<double> mean(M, 0.0), m2(M, 0.0);
  std::vector<int> n(M, 0);
  std::vector<double> resampled(sums.width());
  for (int r = 0; r < options.resamples; ++r) {
    std::fill(resampled.begin(), resampled.end(), 0.0);
    for (int i = 0; i < B; ++i) {
      const double* s = sums.block(pick(rng));
      for (std::size_t k = 0; k < sums.width(); ++k) resampled[k] += s[k];
    }
    const std::vector<double> v = statistic(resampled);
    if (v.size() != M) throw std::logic_error("block_bootstrap: statistic changed its number of outputs");
    for (std::size_t m = 0; m < M; ++m) {
      if (!std::isfinite(v[m])) continue;
      ++n[m];  // Welford
      const double d = v[m] - mean[m];
      mean[m] += d / n[m];
      m2[m] += d * (v[m] - mean[m]);
    }
  }
  out.resamples = options.resamples;
  for (std::size_t m = 0; m < M; ++m)
    if (n[m] >= 2) out.error[m] = std::sqrt(m2[m] / (n[m] - 1));
  return out;
}

namespace {

// Welford accumulators of M outputs over resamples.
struct Spread {
  std::vector<double> mean, m2;
  std::vector<int> n;
  explicit Spread(std::size_t M) : mean(M, 0.0), m2(M, 0.0), n(M, 0) {}
  void add(const std::vector<double>& v) {
    if (v.size() != mean.size())
      throw std::logic_error("two_way_bootstrap: statistic changed its number of outputs");
    for (std::size_t m = 0; m < v.size(); ++m) {
      if (!std::isfinite(v[m])) continue;
      ++n[m];
      const double d = v[m] - mean[m];
      mean[m] += d / n[m];
      m2[m] += d * (v[m] - mean[m]);
    }
  }
  double variance(std::size_t m) const { return n[m] >= 2 ? m2[m] / (n[m] - 1) : std::nan(""); }
};

}  // namespace

BootstrapResult two_way_bootstrap(const BlockSums& cells, int time_blocks, int groups,
                                  const Statistic& statistic, const BootstrapOptions& options) {
  const int B = time_blocks, G = groups;
  if (B < 1 || G < 1 || cells.blocks() != B * G)
    throw std::logic_error("two_way_bootstrap: cells are not time_blocks x groups");
  const std::size_t W = cells.width();
  BootstrapResult out;
  out.value = statistic(cells.total());
  const std::size_t M = out.value.size();
  // Row (time block) and column (group) sums.
  std::vector<double> row(static_cast<std::size_t>(B) * W, 0.0), col(static_cast<std::size_t>(G) * W, 0.0);
  for (int b = 0; b < B; ++b) {
    bool any = false;
    for (int g = 0; g < G; ++g) {
      const double* s = cells.block(b * G + g);
      for (std::size_t k = 0; k < W; ++k) {
        row[b * W + k] += s[k];
        col[g * W + k] += s[k];
        any = any || s[k] != 0;
      }
    }
    out.blocks += any ? 1 : 0;
  }
  out.error.assign(M, std::nan(""));
  if (B * G < 2 || options.resamples < 2) return out;
  std::vector<double> resampled(W);
  auto run = [&](std::uint64_t seed, int draws, int pool, const double* base, bool cell_pool) {
    Spread spread(M);
    if (pool < 2) return spread;  // one unit: every resample is the sample itself (variance 0)
    std::mt19937_64 rng(seed);
    std::uniform_int_distribution<int> pick(0, pool - 1);
    for (int r = 0; r < options.resamples; ++r) {
      std::fill(resampled.begin(), resampled.end(), 0.0);
      for (int i = 0; i < draws; ++i) {
        const int u = pick(rng);
        const double* s = cell_pool ? cells.block(u) : base + static_cast<std::size_t>(u) * W;
        for (std::size_t k = 0; k < W; ++k) resampled[k] += s[k];
      }
      spread.add(statistic(resampled));
    }
    return spread;
  };
  const Spread by_time = run(options.seed, B, B, row.data(), false);
  const Spread by_group = run(options.seed + 1, G, G, col.data(), false);
  const Spread by_cell = run(options.seed + 2, B * G, B * G, nullptr, true);
  for (std::size_t m = 0; m < M; ++m) {
    if (!std::isfinite(out.value[m])) continue;
    const double vt = B >= 2 ? by_time.variance(m) : 0.0;
    const double vg = G >= 2 ? by_group.variance(m) : 0.0;
    const double vc = by_cell.variance(m);
    if (!std::isfinite(vt) || !std::isfinite(vg)) continue;
    double v = std::max(vt, vg);
    if (B >= 2 && G >= 2 && std::isfinite(vc)) v = std::max(v, vt + vg - vc);
    out.error[m] = std::sqrt(v);
  }
  out.resamples = 3 * options.resamples;
  return out;
}

int particle_group(std::int64_t id, int groups) {
  std::uint64_t z = static_cast<std::uint64_t>(id) + 0x9e3779b97f4a7c15ULL;  // splitmix64
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  z ^= z >> 31;
  return static_cast<int>(z % static_cast<std::uint64_t>(std::max(1, groups)));
}

std::string describe_bootstrap(const BootstrapOptions& options, double block_length_tau) {
  return fmt::format("block bootstrap over time: {} blocks of {:.4g} tau, {} resamples, seed {}",
                     options.blocks, block_length_tau, options.resamples, options.seed);
}

}  // namespace granflow::compare
