#include "granflow/compare/Ensemble.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <set>
#include <utility>

#include "granflow/schema/Error.hpp"

namespace granflow::compare {

namespace {

constexpr const char* kAxisName[3] = {"x", "y", "z"};

std::string options_file(const std::string& file) {
  return file.empty() ? std::string("(compare options)") : file;
}

std::string describe_flow(const MeanFlow& flow) {
  switch (flow.kind) {
    case MeanFlowKind::None:
      return "none";
    case MeanFlowKind::Homogeneous:
      return "homogeneous: the mean velocity of each frame interval";
    case MeanFlowKind::Spatial:
      return fmt::format(
          "spatial: {} x {} boxes of {:.3g} d ({}) x {:.3g} d ({}), bilinear between box centres, plus a "
          "per-frame temporal correction",
          flow.n0, flow.n1, flow.spacing0, kAxisName[flow.a0], flow.spacing1, kAxisName[flow.a1]);
  }
  return "unknown";
}

// 1, 2, 2.5, 5 x 10^k at or above x.
double nice_ceiling(double x) {
  if (!(x > 0) || !std::isfinite(x)) return 1.0;
  const double e = std::pow(10.0, std::floor(std::log10(x)));
  for (double m : {1.0, 2.0, 2.5, 5.0, 10.0})
    if (m * e >= x * (1 - 1e-12)) return m * e;
  return 10 * e;
}

}  // namespace

// ---------------------------------------------------------------------------------------------------------
// Ensemble

Ensemble::Ensemble(const Dataset& data, MeanFlow flow, EnsembleOptions options)
    : time_(data.time), flow_(std::move(flow)), options_(std::move(options)) {
  info_.label = data.label;
  info_.file = data.path;
  info_.measured = data.measured;
  for (int a = 0; a < 3; ++a) info_.unavailable[a] = data.unavailable_reason(a);
  setup(data.path);

  if (std::isfinite(options_.mean_velocity)) {
    info_.mean_velocity = {options_.mean_velocity, 0.0};
    info_.velocity_source = "given";
  } else if (!data.measured[0]) {
    throw InputError(options_file(data.path), "mean_velocity", "not given, and the file does not measure x",
                     "the layer's mean x velocity V (d/tau), which sets the mean drop |V| t of every lag");
  } else {
    // V = mean over successive-frame displacements whose first position lies in R_s (paper section III B:
    // velocities from displacements between successive snapshots), v = (x_{k+1} - x_k) / (t_{k+1} - t_k).
    velocity_sums_ = BlockSums(blocks_.count, 2);
    for (std::uint64_t r = 0; r < data.rows(); ++r) {
      const std::uint64_t s = data.next_row[r];
      if (s == kNoRow || (!options_.include_frozen && data.frozen[r])) continue;
      if (!options_.start.contains(data.position[r])) continue;
      const std::size_t k = data.row_frame[r];
      const double v = (data.position[s][0] - data.position[r][0]) / (time_[k + 1] - time_[k]);
      const int b = options_.bootstrap_unit == BootstrapUnit::Particle
                        ? static_cast<int>(data.row_particle[r] % static_cast<std::uint32_t>(blocks_.count))
                        : block(k);
      velocity_sums_.add(b, 0, 1.0);
      velocity_sums_.add(b, 1, v);
    }
    const auto stat = [](const std::vector<double>& s) {
      return std::vector<double>{s[0] > 0 ? s[1] / s[0] : std::nan("")};
    };
    const BootstrapResult br = block_bootstrap(velocity_sums_, stat, options_.bootstrap);
    info_.mean_velocity = {br.value[0], br.error[0]};
    info_.velocity_source = fmt::format(
        "measured: mean x velocity of the {:.0f} successive-frame displacements whose first position lies in "
        "R_s",
        velocity_sums_.total()[0]);
  }
  if (info_.unusable.empty()) {
    if (!std::isfinite(info_.mean_velocity.value))
      info_.unusable =
          "no successive-frame displacement starts in R_s, so the layer's mean velocity V (and the "
          "drop |V| t of a lag) is undefined";
    else if (info_.mean_velocity.value == 0)
      info_.unusable = "the layer's mean velocity V is zero, so the drop |V| t of a lag is undefined";
  }
}

Ensemble::Ensemble(std::vector<double> time, std::array<bool, 3> measured, MeanFlow flow,
                   double mean_velocity, EnsembleOptions options, std::string label)
    : time_(std::move(time)), flow_(std::move(flow)), options_(std::move(options)) {
  info_.label = std::move(label);
  info_.measured = measured;
  for (int a = 0; a < 3; ++a)
    if (!measured[a]) info_.unavailable[a] = fmt::format("{} is not measured", kAxisName[a]);
  setup("");
  if (!std::isfinite(mean_velocity))
    throw InputError(options_file(""), "mean_velocity", fmt::format("{}", mean_velocity),
                     "a finite mean x velocity V (d/tau)");
  info_.mean_velocity = {mean_velocity, 0.0};
  info_.velocity_source = "given";
  if (info_.unusable.empty() && mean_velocity == 0)
    info_.unusable = "the layer's mean velocity V is zero, so the drop |V| t of a lag is undefined";
}

void Ensemble::setup(const std::string& file) {
  const std::string where = options_file(file);
  if (options_.max_gap < 0)
    throw InputError(where, "max_gap", fmt::format("{}", options_.max_gap),
                     "0 (a missing frame ends a run) or more missing frames bridged");
  if (!(options_.time_tolerance > 0 && options_.time_tolerance < 0.5))
    throw InputError(where, "time_tolerance", fmt::format("{}", options_.time_tolerance),
                     "a fraction of the frame interval in (0, 0.5)");
  if (options_.bootstrap.blocks < 1)
    throw InputError(where, "bootstrap.blocks", fmt::format("{}", options_.bootstrap.blocks), "at least 1");
  const std::size_t F = time_.size();
  for (std::size_t k = 1; k < F; ++k)
    if (!(time_[k] > time_[k - 1]))
      throw InputError(
          options_file(file), "/frames/time",
          fmt::format("frame {} at {} tau after frame {} at {} tau", k, time_[k], k - 1, time_[k - 1]),
          "strictly increasing frame times");
  info_.start = options_.start.describe();
  info_.continuing = options_.continuing.describe();
  info_.flow = describe_flow(flow_);
  info_.max_gap = options_.max_gap;
  info_.bootstrap_options = options_.bootstrap;
  info_.bootstrap_unit = options_.bootstrap_unit;
  slot_.assign(F, 0);
  if (F == 0) {
    info_.unusable = "no frames";
    return;
  }
  info_.t0 = time_.front();
  info_.t1 = time_.back();
  blocks_ = TimeBlocks{time_.front(), time_.back(), options_.bootstrap.blocks};
  info_.bootstrap =
      options_.bootstrap_unit == BootstrapUnit::Particle
          ? fmt::format(
                "block bootstrap over particles: {} groups (particle index mod {}), {} resamples, seed {}",
                options_.bootstrap.blocks, options_.bootstrap.blocks, options_.bootstrap.resamples,
                options_.bootstrap.seed)
          : describe_bootstrap(options_.bootstrap,
                               (time_.back() - time_.front()) / options_.bootstrap.blocks);
  cumulative_.assign(F, Vec3{0, 0, 0});
  for (std::size_t k = 0; k + 1 < F; ++k)
    for (int a = 0; a < 3; ++a)
      cumulative_[k + 1][a] =
          cumulative_[k][a] +
          (k < flow_.temporal.size() ? flow_.temporal[k][a] * (time_[k + 1] - time_[k]) : 0.0);
  if (F < 2) {
    slots_ = 1;
    info_.unusable = "a single frame: no lag can be formed";
    return;
  }
  // Uniform grid: start from the median interval, then fit dt = (t_last - t_0) / slot_last so that a slightly
  // different true interval does not accumulate over many frames.
  std::vector<double> d(F - 1);
  for (std::size_t k = 0; k + 1 < F; ++k) d[k] = time_[k + 1] - time_[k];
  std::nth_element(d.begin(), d.begin() + d.size() / 2, d.end());
  double dt = d[d.size() / 2];
  const double last = std::llround((time_.back() - time_.front()) / dt);
  if (last > 0) dt = (time_.back() - time_.front()) / last;
  for (std::size_t k = 0; k < F; ++k) {
    const double u = (time_[k] - time_.front()) / dt;
    slot_[k] = std::llround(u);
    if (std::abs(u - slot_[k]) > options_.time_tolerance || (k > 0 && slot_[k] <= slot_[k - 1]))
      throw InputError(
          options_file(file), "/frames/time",
          fmt::format(
              "frame {} at t = {:.6g} tau lies {:.3f} frame intervals off the uniform grid of {:.6g} tau", k,
              time_[k], u - static_cast<double>(slot_[k]), dt),
          fmt::format(
              "frames uniformly spaced to within {} of the frame interval (missing frames are allowed; "
              "analyse one uniformly sampled stretch at a time)",
              options_.time_tolerance));
  }
  dt_ = dt;
  info_.frame_interval = dt;
  slots_ = slot_.back() + 1;
}

std::vector<int> Ensemble::axes() const {
  std::vector<int> a;
  for (int i = 0; i < 3; ++i)
    if (info_.measured[i]) a.push_back(i);
  return a;
}

double Ensemble::drop_per_frame() const {
  return std::abs(info_.mean_velocity.value) * dt_;
}

std::size_t Ensemble::lag_for_drop(double drop) const {
  if (!usable()) return 0;
  const double m = std::llround(drop / drop_per_frame());
  return static_cast<std::size_t>(std::max(1.0, m));
}

Vec3 Ensemble::displacement(const Vec3& xi, std::size_t fi, const Vec3& xf, std::size_t ff) const {
  // dx = x_f - x_i - spatial(x_i) (t_f - t_i) - (C_f - C_i)  (= x_f - x_i - flow.advect(x_i, fi, ff, time)).
  const Vec3 s = flow_.spatial(xi);
  const double span = time_[ff] - time_[fi];
  Vec3 dx;
  for (int a = 0; a < 3; ++a) dx[a] = xf[a] - xi[a] - s[a] * span - (cumulative_[ff][a] - cumulative_[fi][a]);
  return dx;
}

void Ensemble::split(std::uint32_t particle, std::span<const std::uint32_t> frames,
                     std::span<const Vec3> positions, std::span<const std::uint8_t> frozen,
                     std::vector<Run>& out) const {
  if (frames.size() != positions.size() || (!frozen.empty() && frozen.size() != frames.size()))
    throw InputError(options_file(info_.file), "track",
                     fmt::format("particle {}: sample arrays of unequal length", particle),
                     "one frame, one position (and one frozen flag) per sample");
  Run* run = nullptr;
  std::int64_t last = 0;
  for (std::size_t j = 0; j < frames.size(); ++j) {
    const std::uint32_t k = frames[j];
    if (k >= time_.size() || (j > 0 && k <= frames[j - 1]))
      throw InputError(
          options_file(info_.file), "track",
          fmt::format("particle {}: frame {} after frame {}", particle, k, j > 0 ? frames[j - 1] : 0),
          fmt::format("strictly increasing frames below {}", time_.size()));
    const Vec3& p = positions[j];
    const bool in_c =
        options_.continuing.contains(p) && (options_.include_frozen || frozen.empty() || !frozen[j]);
    const std::int64_t s = slot_[k];
    if (run && (!in_c || s - last - 1 > options_.max_gap)) run = nullptr;  // the run ends here
    if (!in_c) continue;
    const bool is_start = options_.start.contains(p);
    if (!run) {
      if (!is_start) continue;  // R_c samples before the first start start nothing and end nothing
      out.emplace_back();
      run = &out.back();
      run->particle = particle;
      run->first_slot = s;
    } else {
      for (std::int64_t g = last + 1; g < s; ++g) {  // bridged gap: slots without a sample
        run->frame.push_back(kMissingSample);
        run->position.push_back(Vec3{0, 0, 0});
        run->start.push_back(0);
      }
    }
    run->frame.push_back(k);
    run->position.push_back(p);
    run->start.push_back(is_start ? 1 : 0);
    last = s;
  }
}

void Ensemble::for_each_run(const Dataset& data, const std::function<void(const Run&)>& f) const {
  std::vector<std::uint32_t> frames;
  std::vector<Vec3> positions;
  std::vector<std::uint8_t> frozen;
  std::vector<Run> runs;
  for (std::size_t p = 0; p < data.particles(); ++p) {
    frames.clear();
    positions.clear();
    frozen.clear();
    for (std::uint64_t i = data.track_offset[p]; i < data.track_offset[p + 1]; ++i) {
      const std::uint64_t r = data.track_row[i];
      frames.push_back(data.row_frame[r]);
      positions.push_back(data.position[r]);
      frozen.push_back(data.frozen[r]);
    }
    runs.clear();
    split(static_cast<std::uint32_t>(p), frames, positions, frozen, runs);
    for (const Run& run : runs) f(run);
  }
}

std::vector<Run> Ensemble::runs(const Dataset& data) const {
  std::vector<Run> out;
  for_each_run(data, [&](const Run& r) { out.push_back(r); });
  return out;
}

std::vector<EnsemblePair> pairs_at_lag(const Ensemble& ensemble, const std::vector<Run>& runs,
                                       std::size_t lag) {
  std::vector<EnsemblePair> out;
  for (const Run& run : runs)
    for (std::size_t i = 0; i + lag < run.length(); ++i) {
      if (!run.start[i] || !run.present(i + lag)) continue;
      const std::size_t f = i + lag;
      out.push_back({run.particle, run.frame[i], run.frame[f],
                     ensemble.displacement(run.position[i], run.frame[i], run.position[f], run.frame[f])});
    }
  return out;
}

std::vector<StartWindow> start_windows(std::span<const int> start_block, std::size_t end_length,
                                       std::size_t max_lag) {
  std::vector<StartWindow> out;
  for (std::size_t k = 0; k < start_block.size(); ++k) {
    const int b = start_block[k];
    if (b < 0) continue;
    if (out.empty() || out.back().block != b)
      out.push_back({k, k + 1, 0, b});
    else
      out.back().hi = k + 1;
  }
  for (StartWindow& w : out) w.end = std::min(end_length, w.hi + max_lag);
  return out;
}

std::vector<std::size_t> log_spaced_lags(std::size_t first, std::size_t last, int per_decade) {
  std::vector<std::size_t> out;
  if (last < first) return out;
  if (per_decade <= 0) {
    for (std::size_t m = first; m <= last; ++m) out.push_back(m);
    return out;
  }
  std::set<std::size_t> s{first, last};
  for (int j = 0;; ++j) {
    const double v = std::round(std::pow(10.0, static_cast<double>(j) / per_decade));
    if (v > static_cast<double>(last)) break;
    if (v >= static_cast<double>(first)) s.insert(static_cast<std::size_t>(v));
  }
  return {s.begin(), s.end()};
}

void add_ensemble_attributes(schema::StatsTable& table, const EnsembleInfo& info) {
  table.text["label"] = info.label;
  table.text["region"] = "R_s: " + info.start + "; R_c: " + info.continuing;
  table.text["start_region"] = info.start;
  table.text["continuing_region"] = info.continuing;
  table.text["ensemble"] =
      "pairs (x_i, x_f) with x_i in the start region R_s and every sample from x_i to x_f in the continuing "
      "region R_c (paper section V A); a particle missing from more than max_gap frames ends its run";
  table.text["mean_flow"] = info.flow;
  table.text["displacement"] =
      "dx = x_f - x_i - advect(x_i): the start point advected by the background flow (field at the start "
      "point)";
  table.text["mean_velocity_source"] = info.velocity_source;
  table.text["bootstrap"] = info.bootstrap;
  std::string reasons;
  for (int a = 0; a < 3; ++a)
    if (!info.measured[a]) reasons += (reasons.empty() ? "" : "; ") + info.unavailable[a];
  if (!reasons.empty()) table.text["unavailable_axes"] = reasons;
  table.numbers["frame_interval"] = info.frame_interval;
  table.numbers["mean_velocity"] = info.mean_velocity.value;
  table.numbers["mean_velocity_err"] = info.mean_velocity.error;
  table.numbers["max_gap"] = info.max_gap;
  table.numbers["t0"] = info.t0;
  table.numbers["t1"] = info.t1;
  table.numbers["bootstrap_blocks"] = info.bootstrap_options.blocks;
  table.numbers["bootstrap_resamples"] = info.bootstrap_options.resamples;
}

std::string bootstrap_overlap_note(const EnsembleInfo& info, double longest_lag) {
  const double block = (info.t1 - info.t0) / std::max(1, info.bootstrap_options.blocks);
  if (info.bootstrap_unit == BootstrapUnit::Particle || info.bootstrap_options.blocks <= 1 ||
      block >= 4 * longest_lag)
    return "";
  return fmt::format(
      "the bootstrap blocks ({:.4g} tau) are shorter than 4 times the longest lag ({:.4g} tau): pairs "
      "straddling "
      "block boundaries tie neighbouring blocks together, so the errors of the longest lags and of fitted "
      "constants are underestimated (by ~15 % with blocks of twice the longest lag in "
      "tests/validation/test_compare_diffusion.cpp, more with shorter blocks); use fewer, longer blocks",
      block, longest_lag);
}

// ---------------------------------------------------------------------------------------------------------
// Displacement PDFs

namespace {

using RunSource = std::function<void(const std::function<void(const Run&)>&)>;

std::vector<DisplacementPdf> pdfs_from(const Ensemble& e, const RunSource& source,
                                       const DisplacementPdfOptions& options) {
  const std::string where = options_file(e.info().file);
  if (options.bins < 1 || options.bins > 100000)
    throw InputError(where, "pdf.bins", fmt::format("{}", options.bins), "1 to 100000 bins");
  if (!(options.half_range >= 0) || !std::isfinite(options.half_range))
    throw InputError(where, "pdf.half_range", fmt::format("{}", options.half_range),
                     "a histogram half range in d (> 0), or 0 for automatic");
  for (double d : options.drops)
    if (!(d > 0) || !std::isfinite(d))
      throw InputError(where, "pdf.drops", fmt::format("{}", d), "mean drops in d, each > 0");
  const std::vector<int> axes = e.axes();
  const std::size_t A = axes.size(), D = options.drops.size();
  std::vector<DisplacementPdf> out(D);
  std::vector<std::size_t> lag(D, 0);
  for (std::size_t q = 0; q < D; ++q) {
    DisplacementPdf& p = out[q];
    p.info = e.info();
    p.drop_requested = options.drops[q];
    if (!e.usable()) {
      p.available = false;
      p.unavailable_reason = e.info().unusable;
      continue;
    }
    lag[q] = e.lag_for_drop(options.drops[q]);
    p.lag_slots = lag[q];
    p.lag = static_cast<double>(lag[q]) * e.frame_interval();
    p.drop = static_cast<double>(lag[q]) * e.drop_per_frame();
    if (static_cast<std::int64_t>(lag[q]) >= e.slots()) {
      p.available = false;
      p.unavailable_reason =
          fmt::format("a drop of {:g} d takes {} frames, more than the {} frames of the window",
                      p.drop_requested, lag[q], e.slots());
    }
  }
  // Calls f(q, the pair's bootstrap block, dx) for every pair of every available drop.
  auto each_pair = [&](const std::function<void(std::size_t, int, const Vec3&)>& f) {
    source([&](const Run& run) {
      for (std::size_t q = 0; q < D; ++q) {
        if (!out[q].available) continue;
        const std::size_t m = lag[q];
        for (std::size_t i = 0; i + m < run.length(); ++i) {
          if (!run.start[i] || !run.present(i + m)) continue;
          f(q, e.block(run, i),
            e.displacement(run.position[i], run.frame[i], run.position[i + m], run.frame[i + m]));
        }
      }
    });
  };
  // Range: given, or 5 standard deviations of the widest axis (a first pass over the pairs).
  std::vector<double> half(D, options.half_range);
  if (options.half_range == 0) {
    std::vector<std::vector<double>> s(D, std::vector<double>(1 + 2 * A, 0.0));
    each_pair([&](std::size_t q, int, const Vec3& dx) {
      s[q][0] += 1;
      for (std::size_t j = 0; j < A; ++j) {
        s[q][1 + 2 * j] += dx[axes[j]];
        s[q][2 + 2 * j] += dx[axes[j]] * dx[axes[j]];
      }
    });
    for (std::size_t q = 0; q < D; ++q) {
      double sd = 0;
      for (std::size_t j = 0; j < A && s[q][0] > 0; ++j) {
        const double mean = s[q][1 + 2 * j] / s[q][0];
        sd = std::max(sd, std::sqrt(std::max(0.0, s[q][2 + 2 * j] / s[q][0] - mean * mean)));
      }
      half[q] = nice_ceiling(5 * sd);
    }
  }
  // Sums per block of the pair's start time: [pairs, per axis: bins counts, sum dx, sum dx^2].
  const std::size_t nb = static_cast<std::size_t>(options.bins);
  const std::size_t W = 1 + A * (nb + 2);
  std::vector<BlockSums> sums(D, BlockSums(e.blocks().count, W));
  each_pair([&](std::size_t q, int b, const Vec3& dx) {
    double* s = sums[q].block(b);
    s[0] += 1;
    const double width = 2 * half[q] / static_cast<double>(nb);
    for (std::size_t j = 0; j < A; ++j) {
      const double v = dx[axes[j]];
      double* sa = s + 1 + j * (nb + 2);
      const double u = std::floor((v + half[q]) / width);
      if (u >= 0 && u < static_cast<double>(nb)) sa[static_cast<std::size_t>(u)] += 1;
      sa[nb] += v;
      sa[nb + 1] += v * v;
    }
  });
  for (std::size_t q = 0; q < D; ++q) {
    DisplacementPdf& p = out[q];
    if (!p.available) continue;
    p.half_range = half[q];
    p.bin_width = 2 * half[q] / static_cast<double>(nb);
    p.centre.resize(nb);
    for (std::size_t k = 0; k < nb; ++k)
      p.centre[k] = -half[q] + (static_cast<double>(k) + 0.5) * p.bin_width;
    const std::vector<double> total = sums[q].total();
    p.pairs = total[0];
    if (p.pairs == 0) {
      p.available = false;
      p.unavailable_reason =
          fmt::format("no pair of the ensemble is {} frames ({:.4g} d of drop) long", lag[q], p.drop);
      continue;
    }
    // pdf_k = count_k / (pairs * bin width) (1/d): a probability density over all pairs (paper Figs. 11, 12).
    const double width = p.bin_width;
    const Statistic stat = [&](const std::vector<double>& s) {
      std::vector<double> v;
      v.reserve(A * (nb + 2));
      const double n = s[0];
      for (std::size_t j = 0; j < A; ++j) {
        const double* sa = s.data() + 1 + j * (nb + 2);
        for (std::size_t k = 0; k < nb; ++k) v.push_back(n > 0 ? sa[k] / (n * width) : std::nan(""));
        const double mean = n > 0 ? sa[nb] / n : std::nan("");
        v.push_back(mean);
        v.push_back(n > 1 ? sa[nb + 1] / n - mean * mean : std::nan(""));
      }
      return v;
    };
    const BootstrapResult br = block_bootstrap(sums[q], stat, e.options().bootstrap);
    for (std::size_t j = 0; j < A; ++j) {
      DisplacementPdfAxis ax;
      ax.axis = axes[j];
      const std::size_t o = j * (nb + 2);
      ax.pdf.assign(br.value.begin() + o, br.value.begin() + o + nb);
      ax.pdf_err.assign(br.error.begin() + o, br.error.begin() + o + nb);
      ax.count.assign(total.begin() + 1 + o, total.begin() + 1 + o + nb);
      ax.mean = {br.value[o + nb], br.error[o + nb]};
      ax.variance = {br.value[o + nb + 1], br.error[o + nb + 1]};
      p.axes.push_back(std::move(ax));
    }
  }
  return out;
}

}  // namespace

std::vector<DisplacementPdf> displacement_pdfs(const Dataset& data, const MeanFlow& flow,
                                               const EnsembleOptions& ensemble,
                                               const DisplacementPdfOptions& options) {
  const Ensemble e(data, flow, ensemble);
  return pdfs_from(
      e, [&](const std::function<void(const Run&)>& f) { e.for_each_run(data, f); }, options);
}

std::vector<DisplacementPdf> displacement_pdfs(const Ensemble& ensemble, const std::vector<Run>& runs,
                                               const DisplacementPdfOptions& options) {
  return pdfs_from(
      ensemble,
      [&](const std::function<void(const Run&)>& f) {
        for (const Run& r : runs) f(r);
      },
      options);
}

schema::StatsTable to_table(const DisplacementPdf& pdf, const std::string& path) {
  schema::StatsTable t;
  t.path = path;
  t.description = fmt::format(
      "PDF of the displacements dx after {:.3g} d of mean drop ({:.4g} tau, {} frames) over the R_s/R_c pair "
      "ensemble, background flow subtracted; errors by the block bootstrap named in the attribute bootstrap",
      pdf.drop, pdf.lag, pdf.lag_slots);
  add_ensemble_attributes(t, pdf.info);
  t.numbers["drop_requested"] = pdf.drop_requested;
  if (!pdf.available) {
    t.available = false;
    t.unavailable_reason = pdf.unavailable_reason;
    return t;
  }
  t.text["method"] =
      "pairs at the lag nearest drop / (|V| dt) histogrammed per axis; errors by the block bootstrap named "
      "in "
      "the attribute bootstrap (time blocks of the pairs' start times, or particle groups)";
  t.text["normalisation"] =
      "pdf = count / (pairs x bin width), pairs counting every pair at the lag (also those outside the "
      "range), so "
      "the integral over the range is at most 1";
  if (const std::string note = bootstrap_overlap_note(pdf.info, pdf.lag); !note.empty())
    t.text["bootstrap_note"] = note;
  t.numbers["drop"] = pdf.drop;
  t.numbers["lag"] = pdf.lag;
  t.numbers["lag_frames"] = static_cast<double>(pdf.lag_slots);
  t.numbers["pairs"] = pdf.pairs;
  t.numbers["bin_width"] = pdf.bin_width;
  t.numbers["half_range"] = pdf.half_range;
  t.add("displacement", "d", pdf.centre);
  for (const DisplacementPdfAxis& ax : pdf.axes) {
    const std::string n = kAxisName[ax.axis];
    t.add("p" + n, "1/d", ax.pdf);
    t.add("p" + n + "_err", "1/d", ax.pdf_err);
    t.add("count_" + n, "1", ax.count);
    t.numbers["mean_" + n] = ax.mean.value;
    t.numbers["mean_" + n + "_err"] = ax.mean.error;
    t.numbers["var_" + n] = ax.variance.value;
    t.numbers["var_" + n + "_err"] = ax.variance.error;
  }
  return t;
}

}  // namespace granflow::compare
