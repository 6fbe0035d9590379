#include "granflow/compare/Background.hpp"

#include <fmt/format.h>

#include <cmath>

#include "granflow/schema/Error.hpp"

namespace granflow::compare {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr const char* kAxis = "xyz";

void add_column(schema::StatsTable& t, std::string name, std::string unit, std::vector<double> values) {
  t.columns.push_back({std::move(name), std::move(unit), std::move(values)});
}

// The region as the particles of `data` can satisfy it: an axis the file does not measure holds the sheet
// position, so its interval is met by the sheet (Dataset::sheet_within) or by nothing.
struct Selection {
  Region region;
  bool available = true;
  std::string reason;
};

Selection select(const Dataset& data, const Region& region, const std::string& what) {
  Selection sel{region, true, ""};
  for (int a = 0; a < 3; ++a) {
    if (data.measured[a]) continue;
    if (!data.sheet_within(a, region.axis[a])) {
      sel.available = false;
      sel.reason =
          data.metadata.sheet
              ? fmt::format("{} measures {} only: its laser sheet at {} = {:.3g} d lies outside {} ({})",
                            data.label, data.measured_axes(), kAxis[a], data.metadata.sheet->position, what,
                            region.describe())
              : fmt::format(
                    "{} does not measure {} and gives no sheet position, so it cannot be placed in "
                    "{} ({})",
                    data.label, kAxis[a], what, region.describe());
    }
    sel.region.axis[a] = Interval{};  // met by the sheet itself
  }
  return sel;
}

// Per frame interval k of one bin: count and running mean / M2 of v per component (Welford, so the spread
// of nearly equal velocities is not lost to cancellation).
struct IntervalSums {
  std::vector<double> n;
  std::vector<Vec3> mean, m2;
  explicit IntervalSums(std::size_t K) : n(K, 0.0), mean(K, Vec3{0, 0, 0}), m2(K, Vec3{0, 0, 0}) {}
};

// One pass over the rows: successive-frame velocities of the particles whose midpoint lies in `coarse`,
// binned along `axis` into bins [lo + b w, lo + (b+1) w] (open) when axis >= 0, else one bin.
void accumulate(const Dataset& data, const Region& coarse, int axis, double lo, double width, int bins,
                bool include_frozen, std::vector<IntervalSums>& out) {
  const std::size_t K = data.frames() > 0 ? data.frames() - 1 : 0;
  out.assign(static_cast<std::size_t>(bins), IntervalSums(K));
  for (std::size_t k = 0; k < K; ++k) {
    const double dt = data.time[k + 1] - data.time[k];
    for (std::uint64_t r = data.frame_offset[k]; r < data.frame_offset[k + 1]; ++r) {
      const std::uint64_t s = data.next_row[r];
      if (s == kNoRow || (!include_frozen && data.frozen[r])) continue;
      const Vec3& p = data.position[r];
      const Vec3& q = data.position[s];
      const Vec3 mid{0.5 * (p[0] + q[0]), 0.5 * (p[1] + q[1]), 0.5 * (p[2] + q[2])};
      if (!coarse.contains(mid)) continue;
      int b = 0;
      if (axis >= 0) {
        b = static_cast<int>(std::floor((mid[axis] - lo) / width));
        if (b < 0 || b >= bins) continue;
        const Interval strip{lo + b * width, lo + (b + 1) * width};
        if (!strip.contains(mid[axis])) continue;  // exactly on a strip edge: open intervals, like Region
      }
      IntervalSums& S = out[static_cast<std::size_t>(b)];
      S.n[k] += 1;
      for (int a = 0; a < 3; ++a) {
        if (!data.measured[a]) continue;
        const double v = (q[a] - p[a]) / dt;  // d/tau, successive-frame displacement velocity
        const double d = v - S.mean[k][a];
        S.mean[k][a] += d / S.n[k];
        S.m2[k][a] += d * (v - S.mean[k][a]);
      }
    }
  }
}

void check_window(const Dataset& data, const BackgroundOptions& o) {
  if (std::isnan(o.t0) || std::isnan(o.t1) || o.t0 > o.t1)
    throw InputError(data.path, "background window t0, t1", fmt::format("{:g}, {:g} tau", o.t0, o.t1),
                     "t0 <= t1 (tau)");
  if (o.bootstrap.blocks < 1 || o.bootstrap.resamples < 0)
    throw InputError(data.path, "bootstrap blocks, resamples",
                     fmt::format("{}, {}", o.bootstrap.blocks, o.bootstrap.resamples),
                     "blocks >= 1, resamples >= 0");
}

BackgroundSeries make_series(const Dataset& data, const Layer& layer, const Region& region,
                             const Selection& sel, const IntervalSums& sums, const BackgroundOptions& o) {
  BackgroundSeries s;
  s.label = data.label;
  s.source = data.path;
  s.layer = layer;
  s.region = region;
  s.measured = data.measured;
  for (int a = 0; a < 3; ++a) s.axis_reason[a] = data.unavailable_reason(a);
  for (int a = 0; a < 3; ++a) s.mean[a] = s.mean_particle[a] = {kNaN, kNaN};
  if (!sel.available) {
    s.available = false;
    s.unavailable_reason = sel.reason;
    return s;
  }
  if (data.frames() < 2) {  // no frame interval: no velocity (a strip would be 0 rows of NaN means)
    s.available = false;
    s.unavailable_reason = fmt::format(
        "{} has {} frame in the window: a velocity needs two successive frames", data.label, data.frames());
    return s;
  }
  const std::size_t K = sums.n.size();
  s.time.resize(K);
  s.dt.resize(K);
  s.velocity.assign(K, Vec3{kNaN, kNaN, kNaN});
  s.velocity_err.assign(K, Vec3{kNaN, kNaN, kNaN});
  s.count = sums.n;
  for (std::size_t k = 0; k < K; ++k) {
    s.time[k] = 0.5 * (data.time[k] + data.time[k + 1]);
    s.dt[k] = data.time[k + 1] - data.time[k];
    const double n = sums.n[k];
    for (int a = 0; a < 3; ++a) {
      if (!data.measured[a] || n <= 0) continue;
      s.velocity[k][a] = sums.mean[k][a];
      if (n >= 2) s.velocity_err[k][a] = std::sqrt(sums.m2[k][a] / (n - 1) / n);
    }
  }

  // Overall mean over the window (see the header): intervals with t0 <= t_k, t_{k+1} <= t1 and a particle.
  std::vector<std::size_t> used;
  for (std::size_t k = 0; k < K; ++k)
    if (sums.n[k] > 0 && data.time[k] >= o.t0 && data.time[k + 1] <= o.t1) used.push_back(k);
  const BootstrapOptions& bo = o.bootstrap;
  if (used.empty()) {
    s.method = "no frame interval with a particle in the window: no overall mean";
    return s;
  }
  s.window_t0 = data.time[used.front()];
  s.window_t1 = data.time[used.back() + 1];
  s.intervals_used = static_cast<int>(used.size());
  const TimeBlocks blocks{s.window_t0, s.window_t1, bo.blocks};
  // Sums per block: [0] sum dt, [1..3] sum dt vbar_a, [4] count, [5..7] sum v_a over particles.
  BlockSums bs(bo.blocks, 8);
  for (std::size_t k : used) {
    const int b = blocks.of(data.time[k]);  // credited to the block of the interval's start
    const double n = sums.n[k];
    bs.add(b, 0, s.dt[k]);
    bs.add(b, 4, n);
    for (int a = 0; a < 3; ++a) {
      if (!data.measured[a]) continue;
      bs.add(b, 1 + a, s.dt[k] * sums.mean[k][a]);
      bs.add(b, 5 + a, n * sums.mean[k][a]);
    }
    s.velocities_used += n;
  }
  const std::array<bool, 3> measured = data.measured;
  const Statistic stat = [measured](const std::vector<double>& x) {
    std::vector<double> out(6, kNaN);
    for (int a = 0; a < 3; ++a) {
      if (!measured[a]) continue;
      if (x[0] > 0) out[a] = x[1 + a] / x[0];      // time-weighted mean of the per-interval means
      if (x[4] > 0) out[3 + a] = x[5 + a] / x[4];  // particle-weighted mean
    }
    return out;
  };
  const BootstrapResult r = block_bootstrap(bs, stat, bo);
  for (int a = 0; a < 3; ++a) {
    if (!data.measured[a]) continue;
    s.mean[a] = {r.value[a], r.error[a]};
    s.mean_particle[a] = {r.value[3 + a], r.error[3 + a]};
  }

  // Errors: the two-way bootstrap over time blocks and groups of particles (two_way_bootstrap). The same
  // particles stay in a layer for hundreds of tau (a test region 20 d tall at 0.05 d/tau), so time blocks
  // alone miss the particle-to-particle scatter that every block shares. The means are resampled through
  // their linear influences (first-order delta method): contribution i of interval k (particle group g,
  // time block b) adds dt_k (v_i - vbar_k) / (n_k D) to cell (b, g), and interval k adds
  // dt_k (vbar_k - mean) / (G D) to each cell of its block (D = sum dt_k); the particle-weighted mean adds
  // (v_i - mean_p) / N. Summing drawn cells resamples the mean to first order.
  const int G = std::max(1, bo.blocks);
  BlockSums cells(bo.blocks * G, 6);
  std::vector<char> in_window(K, 0);
  for (std::size_t k : used) in_window[k] = 1;
  const double D = bs.total()[0], N = bs.total()[4];
  for (std::size_t k : used) {
    const int b = blocks.of(data.time[k]);
    for (int a = 0; a < 3; ++a) {
      if (!data.measured[a] || !std::isfinite(s.mean[a].value)) continue;
      const double share = s.dt[k] * (sums.mean[k][a] - s.mean[a].value) / (G * D);
      for (int g = 0; g < G; ++g) cells.add(b * G + g, a, share);
    }
  }
  for (std::size_t k = 0; k < K; ++k) {
    if (!in_window[k]) continue;
    const int b = blocks.of(data.time[k]);
    const double dt = s.dt[k];
    for (std::uint64_t row = data.frame_offset[k]; row < data.frame_offset[k + 1]; ++row) {
      const std::uint64_t nx = data.next_row[row];
      if (nx == kNoRow || (!o.include_frozen && data.frozen[row])) continue;
      const Vec3& p = data.position[row];
      const Vec3& q = data.position[nx];
      const Vec3 mid{0.5 * (p[0] + q[0]), 0.5 * (p[1] + q[1]), 0.5 * (p[2] + q[2])};
      if (!sel.region.contains(mid)) continue;
      const int cell = b * G + particle_group(data.id[row], G);
      for (int a = 0; a < 3; ++a) {
        if (!data.measured[a]) continue;
        const double v = (q[a] - p[a]) / dt;
        cells.add(cell, a, dt * (v - sums.mean[k][a]) / (sums.n[k] * D));
        if (std::isfinite(s.mean_particle[a].value))
          cells.add(cell, 3 + a, (v - s.mean_particle[a].value) / N);
      }
    }
  }
  const Statistic identity = [](const std::vector<double>& x) { return x; };
  const BootstrapResult two = two_way_bootstrap(cells, bo.blocks, G, identity, bo);
  for (int a = 0; a < 3; ++a) {
    if (!data.measured[a]) continue;
    // At least the time-block bootstrap of the ratio itself (equal to first order).
    s.mean[a].error = std::fmax(two.error[a], r.error[a]);
    s.mean_particle[a].error = std::fmax(two.error[3 + a], r.error[3 + a]);
  }
  s.method = fmt::format(
      "two-way bootstrap over time and particles: {} time blocks of {:.4g} tau (each frame interval credited "
      "to the block of its start time) x {} groups of particles (by id), variance = var(time blocks) + "
      "var(groups) - var(cells), at least the larger of the first two (McCullagh 2000), of the means' "
      "first-order influences, at least the time-block bootstrap of the means, {} resamples each, seed {}",
      bo.blocks, (s.window_t1 - s.window_t0) / std::max(bo.blocks, 1), G, bo.resamples, bo.seed);
  return s;
}

std::string layer_text(const Layer& layer) {
  return fmt::format("layer {} (|y - {:.3g} d| < {:.3g} d)", layer.number, layer.centre, layer.half_width);
}

}  // namespace

BackgroundSeries background_velocity(const Dataset& data, const Layer& layer,
                                     const BackgroundOptions& options) {
  check_window(data, options);
  const Region region = options.region.with_layer(layer.centre, layer.half_width);
  const Selection sel = select(data, region, layer_text(layer));
  std::vector<IntervalSums> sums;
  if (sel.available)
    accumulate(data, sel.region, -1, 0, 1, 1, options.include_frozen, sums);
  else
    sums.assign(1, IntervalSums(0));
  return make_series(data, layer, region, sel, sums[0], options);
}

StripBackground strip_background_velocity(const Dataset& data, const Layer& layer,
                                          const BackgroundOptions& options, const StripOptions& strips) {
  check_window(data, options);
  if (strips.axis < 0 || strips.axis > 2)
    throw InputError(data.path, "strips.axis", fmt::format("{}", strips.axis), "0 (x), 1 (y) or 2 (z)");
  if (!std::isfinite(strips.lo) || !std::isfinite(strips.hi) || !std::isfinite(strips.width) ||
      !(strips.width > 0) || strips.hi - strips.lo < strips.width * (1 - 1e-9))
    throw InputError(data.path, "strips.lo, strips.hi, strips.width",
                     fmt::format("{:g}, {:g}, {:g} d", strips.lo, strips.hi, strips.width),
                     "finite values with width > 0 and hi - lo >= width");
  const int n = static_cast<int>(std::floor((strips.hi - strips.lo) / strips.width + 1e-9));
  StripBackground out;
  out.strips = strips;
  const Region base = options.region.with_layer(layer.centre, layer.half_width);
  // Coarse region: the base region with the strip axis covering all strips; a sheet axis is met by the
  // sheet (checked per strip below).
  Region coarse = base;
  coarse.axis[strips.axis] = {strips.lo, strips.lo + n * strips.width};
  const Selection coarse_sel = select(data, coarse, layer_text(layer));
  std::vector<IntervalSums> sums;
  accumulate(data, coarse_sel.region, strips.axis, strips.lo, strips.width, n, options.include_frozen, sums);
  for (int i = 0; i < n; ++i) {
    const Interval iv{strips.lo + i * strips.width, strips.lo + (i + 1) * strips.width};
    Region region = base;
    region.axis[strips.axis] = iv;
    const Selection sel = select(data, region, fmt::format("strip {} of {}", i, layer_text(layer)));
    out.interval.push_back(iv);
    out.series.push_back(make_series(data, layer, region, sel, sums[static_cast<std::size_t>(i)], options));
  }
  return out;
}

schema::StatsTable to_table(const BackgroundSeries& s, const std::string& path) {
  schema::StatsTable t;
  t.path = path;
  t.description = fmt::format(
      "Background velocity per frame interval of {} in {}, {}: mean over the non-frozen particles whose "
      "midpoint "
      "lies there of (x_(k+1) - x_k)/(t_(k+1) - t_k), t = the interval's midpoint (t_k + t_(k+1))/2 (paper "
      "section III B, "
      "Fig. 5); v*_err = particle spread / sqrt(count) (independent-particle sampling error, a lower bound); "
      "the "
      "overall mean over the window carries a two-way (time blocks x particle groups) bootstrap error",
      s.label, layer_text(s.layer), s.region.describe());
  t.text["region"] = s.region.describe();
  t.numbers["layer"] = s.layer.number;
  t.numbers["layer_centre"] = s.layer.centre;
  t.numbers["half_width"] = s.layer.half_width;
  if (!s.available) {
    t.available = false;
    t.unavailable_reason = s.unavailable_reason;
    return t;
  }
  std::string unavailable;
  for (int a = 0; a < 3; ++a)
    if (!s.measured[a]) unavailable += (unavailable.empty() ? "" : "; ") + s.axis_reason[a];
  if (!unavailable.empty()) t.text["unavailable_axes"] = unavailable;
  t.text["method"] = s.method;
  t.text["mean_weighting"] =
      "mean_v*: time average of the per-interval means, sum dt_k vbar_k / sum dt_k over the intervals in the "
      "window holding a particle (the paper's overall layer velocity); mean_particle_weighted_v*: sum v / "
      "count over all particle velocities of those intervals";
  add_column(t, "t", "tau", s.time);
  for (int a = 0; a < 3; ++a) {
    if (!s.measured[a]) continue;
    std::vector<double> v(s.velocity.size()), e(s.velocity.size());
    for (std::size_t k = 0; k < v.size(); ++k) {
      v[k] = s.velocity[k][a];
      e[k] = s.velocity_err[k][a];
    }
    const std::string name = std::string("v") + kAxis[a];
    add_column(t, name, "d/tau", std::move(v));
    add_column(t, name + "_err", "d/tau", std::move(e));
    t.numbers["mean_" + name] = s.mean[a].value;
    t.numbers["mean_" + name + "_err"] = s.mean[a].error;
    t.numbers["mean_particle_weighted_" + name] = s.mean_particle[a].value;
    t.numbers["mean_particle_weighted_" + name + "_err"] = s.mean_particle[a].error;
  }
  add_column(t, "count", "1", s.count);
  t.numbers["window_t0"] = s.window_t0;
  t.numbers["window_t1"] = s.window_t1;
  t.numbers["intervals"] = s.intervals_used;
  t.numbers["velocities"] = s.velocities_used;
  return t;
}

std::vector<schema::StatsTable> to_tables(const StripBackground& strips, const std::string& path) {
  std::vector<schema::StatsTable> out;
  for (std::size_t i = 0; i < strips.series.size(); ++i) {
    // stats.md: strips/strip<j>, j = 1, 2, ... from the low end, numbers x_lo, x_hi (named by the strip
    // axis).
    schema::StatsTable t = to_table(strips.series[i], fmt::format("{}/strip{}", path, i + 1));
    const std::string axis(1, kAxis[strips.strips.axis]);
    t.numbers["strip_axis"] = strips.strips.axis;
    t.numbers[axis + "_lo"] = strips.interval[i].lo;
    t.numbers[axis + "_hi"] = strips.interval[i].hi;
    t.description += fmt::format(" (strip {} of {}: {:g} < {} < {:g} d; paper Fig. 8(b))", i + 1,
                                 strips.series.size(), strips.interval[i].lo, axis, strips.interval[i].hi);
    out.push_back(std::move(t));
  }
  return out;
}

}  // namespace granflow::compare
