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

std::string describe_bootstrap(const BootstrapOptions& options, double block_length_tau) {
  return fmt::format("block bootstrap over time: {} blocks of {:.4g} tau, {} resamples, seed {}",
                     options.blocks, block_length_tau, options.resamples, options.seed);
}

}  // namespace granflow::compare
