#include "granflow/compare/Profiles.hpp"

#include <fmt/format.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>

#include "granflow/schema/Error.hpp"

namespace granflow::compare {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();
const char* const kAxisName = "xyz";

std::string axis_name(int a) {
  return std::string(1, kAxisName[a]);
}

// Uniform bins over (lo, hi); the last bin is cut at hi when the range is not a whole number of bins.
struct Bins {
  double lo = 0, hi = 0, width = 1;
  int n = 0;
  int index(double v) const {
    if (!(v > lo && v < hi)) return -1;
    return std::min(static_cast<int>((v - lo) / width), n - 1);
  }
  double centre(int i) const { return 0.5 * (lo + i * width + std::min(lo + (i + 1) * width, hi)); }
};

Bins make_bins(double lo, double hi, double width) {
  Bins b;
  b.lo = lo;
  b.hi = hi;
  b.width = width;
  b.n = std::max(1, static_cast<int>(std::ceil((hi - lo) / width - 1e-9)));
  return b;
}

// Range of a binned coordinate, side by side: the option's side if finite, else the region's, else the data
// extreme rounded outwards to a whole bin. `lo_data`/`hi_data` are the extremes of the values to bin.
Interval resolve_range(const Interval& option, const Interval& region, double lo_data, double hi_data,
                       double bin) {
  Interval r;
  r.lo = std::isfinite(option.lo)   ? option.lo
         : std::isfinite(region.lo) ? region.lo
                                    : std::floor(lo_data / bin) * bin;
  r.hi = std::isfinite(option.hi)   ? option.hi
         : std::isfinite(region.hi) ? region.hi
                                    : (std::floor(hi_data / bin) + 1) * bin;
  return r;
}

void check_positive(const Dataset& data, const std::string& field, double v, const std::string& allowed) {
  if (!(std::isfinite(v) && v > 0)) throw InputError(data.path, field, fmt::format("{}", v), allowed);
}

void check_range(const Dataset& data, const std::string& field, const Interval& r) {
  if (std::isnan(r.lo) || std::isnan(r.hi) || (std::isfinite(r.lo) && std::isfinite(r.hi) && !(r.lo < r.hi)))
    throw InputError(data.path, field, fmt::format("({}, {})", r.lo, r.hi),
                     "lo < hi (a side may be unbounded)");
}

Vec3 midpoint(const Vec3& a, const Vec3& b) {
  return {0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1]), 0.5 * (a[2] + b[2])};
}

// Cells of a velocity statistic: a contribution is credited to the time block of its start frame and to the
// group of its particle (particle_group of the id: a fixed pseudo-random split of the particles into
// `groups`). The two-way bootstrap over both (two_way_bootstrap) sees the sampling noise of particles that
// stay in a bin through every block (a slow flow in which each keeps its own velocity), which time blocks
// alone cannot.
struct PairBlocks {
  TimeBlocks blocks;
  BootstrapOptions options;  // with the block count actually used (time blocks)
  int groups = 1;
  double length = 0;  // tau
  int cell(const Dataset& data, std::uint64_t r) const {
    return blocks.of(data.time[data.row_frame[r]]) * groups + particle_group(data.id[r], groups);
  }
  int cells() const { return options.blocks * groups; }
  std::string describe() const {
    return fmt::format(
        "two-way bootstrap over time and particles: {} time blocks of {:.4g} tau x {} groups of particles "
        "(by id), variance = var(time blocks) + var(groups) - var(cells), at least the larger of the first "
        "two "
        "(McCullagh 2000), {} resamples each, seed {}",
        options.blocks, length, groups, options.resamples, options.seed);
  }
};

PairBlocks pair_blocks(const Dataset& data, const BootstrapOptions& bootstrap) {
  PairBlocks p;
  p.options = bootstrap;
  const int intervals = static_cast<int>(data.frames()) - 1;
  p.options.blocks = std::max(1, std::min(bootstrap.blocks, intervals));
  p.groups = std::max(1, bootstrap.blocks);
  p.blocks = {data.time.front(), data.time.back(), p.options.blocks};
  p.length = (data.time.back() - data.time.front()) / p.options.blocks;
  return p;
}

BootstrapResult pair_bootstrap(const BlockSums& sums, const Statistic& statistic, const PairBlocks& pb) {
  return two_way_bootstrap(sums, pb.options.blocks, pb.groups, statistic, pb.options);
}

// Successive-frame displacements (row r -> data.next_row[r]) whose midpoint lies in `region`, skipping frozen
// particles unless asked. f(r, s, midpoint, dt) is called for each.
template <class F>
void for_each_pair(const Dataset& data, const Region& region, bool include_frozen, F&& f) {
  for (std::uint64_t r = 0; r < data.rows(); ++r) {
    const std::uint64_t s = data.next_row[r];
    if (s == kNoRow || (!include_frozen && data.frozen[r])) continue;
    const Vec3 m = midpoint(data.position[r], data.position[s]);
    if (!region.contains(m)) continue;
    const std::size_t k = data.row_frame[r];
    f(r, s, m, data.time[k + 1] - data.time[k]);
  }
}

// Per bin of `coordinate`: [3 i] = sum of v_component, [3 i + 1] = count, [3 i + 2] = sum of the midpoint's
// coordinate; `extra` more zero columns after them. v = (x_{k+1} - x_k) / (t_{k+1} - t_k), d/tau.
BlockSums bin_velocities(const Dataset& data, const Region& region, bool include_frozen, int coordinate,
                         int component, const Bins& bins, const PairBlocks& pb, std::size_t extra) {
  BlockSums sums(pb.cells(), 3 * static_cast<std::size_t>(bins.n) + extra);
  for_each_pair(data, region, include_frozen,
                [&](std::uint64_t r, std::uint64_t s, const Vec3& m, double dt) {
                  const int i = bins.index(m[coordinate]);
                  if (i < 0) return;
                  const int b = pb.cell(data, r);
                  sums.add(b, 3 * i, (data.position[s][component] - data.position[r][component]) / dt);
                  sums.add(b, 3 * i + 1, 1.0);
                  sums.add(b, 3 * i + 2, m[coordinate]);
                });
  return sums;
}

// The extent of the packing in `v`: from the median value outwards to the first gap of more than
// kPackingGap d that holds no value, in each direction (lo > hi when v is empty). A side of a binned range
// the configuration leaves unbounded ends there: a particle detached from the packing or escaped to 1e8 d
// lies beyond such a gap and is not binned (the bins would otherwise follow it: 1e8 d / 0.25 d bins is
// 4e8 bins). Nothing inside the packing is left out: its centres lie within ~1 d of each other.
constexpr double kPackingGap = 2.0;  // d
std::pair<double, double> packed_extent(std::vector<double> v) {
  v.erase(std::remove_if(v.begin(), v.end(), [](double x) { return !std::isfinite(x); }), v.end());
  if (v.empty()) return {kInf, -kInf};
  std::sort(v.begin(), v.end());
  std::size_t lo = v.size() / 2, hi = lo;
  while (lo > 0 && v[lo] - v[lo - 1] <= kPackingGap) --lo;
  while (hi + 1 < v.size() && v[hi + 1] - v[hi] <= kPackingGap) ++hi;
  return {v[lo], v[hi]};
}

// Extent of the midpoints' coordinate over the pairs in the region, the packing's only (packed_extent).
std::pair<double, double> pair_extent(const Dataset& data, const Region& region, bool include_frozen,
                                      int coordinate) {
  std::vector<double> v;
  for_each_pair(data, region, include_frozen,
                [&](std::uint64_t, std::uint64_t, const Vec3& m, double) { v.push_back(m[coordinate]); });
  return packed_extent(std::move(v));
}

schema::StatsColumn column(std::string name, std::string unit, std::vector<double> values) {
  return schema::StatsColumn{std::move(name), std::move(unit), std::move(values)};
}

schema::StatsTable unavailable_table(const std::string& path, const std::string& description,
                                     const std::string& reason) {
  schema::StatsTable t;
  t.path = path;
  t.description = description;
  t.available = false;
  t.unavailable_reason = reason;
  return t;
}

}  // namespace

const char* to_string(ProfileNormalisation n) {
  switch (n) {
    case ProfileNormalisation::None:
      return "none";
    case ProfileNormalisation::Bulk:
      return "bulk";
    case ProfileNormalisation::Max:
      return "max";
    case ProfileNormalisation::Value:
      return "value";
  }
  return "?";
}

const char* to_string(ShearMethod m) {
  switch (m) {
    case ShearMethod::Auto:
      return "auto";
    case ShearMethod::LocalLinear:
      return "local linear";
    case ShearMethod::Polynomial:
      return "polynomial";
  }
  return "?";
}

// ---------------------------------------------------------------------------------------------------------
// Velocity profile (paper III A, Fig. 3)

VelocityProfile velocity_profile(const Dataset& data, const ProfileOptions& options,
                                 const BootstrapOptions& bootstrap) {
  const int c = options.coordinate, v = options.component;
  if (c < 0 || c > 2)
    throw InputError(data.path, "profile.coordinate", std::to_string(c), "0 (x), 1 (y) or 2 (z)");
  if (v < 0 || v > 2)
    throw InputError(data.path, "profile.component", std::to_string(v), "0 (x), 1 (y) or 2 (z)");
  if (options.bin != 0)
    check_positive(data, "profile.bin", options.bin, "a bin width > 0 d (0 for the default)");
  check_range(data, "profile.range", options.range);
  if (options.normalisation == ProfileNormalisation::Bulk &&
      !(options.bulk.bounded() && options.bulk.lo < options.bulk.hi))
    throw InputError(data.path, "profile.bulk", fmt::format("({}, {})", options.bulk.lo, options.bulk.hi),
                     "a bounded range lo < hi of the profile's coordinate");
  if (options.normalisation == ProfileNormalisation::Value &&
      !(std::isfinite(options.value) && options.value != 0))
    throw InputError(data.path, "profile.value", fmt::format("{}", options.value),
                     "a finite, non-zero velocity");

  VelocityProfile p;
  p.coordinate = c;
  p.component = v;
  p.bin = options.bin != 0 ? options.bin : (c == 1 ? 0.25 : 0.5);
  p.normalisation = options.normalisation;
  p.region = options.region.describe();
  if (!data.measured[c] || !data.measured[v]) {
    p.available = false;
    p.unavailable_reason = data.unavailable_reason(data.measured[c] ? v : c);
    return p;
  }
  if (data.frames() < 2) {
    p.available = false;
    p.unavailable_reason =
        fmt::format("{} has {} frame: a velocity needs two successive frames", data.label, data.frames());
    return p;
  }
  const auto [lo, hi] = pair_extent(data, options.region, options.include_frozen, c);
  if (!(lo <= hi) && !(options.range.bounded() || options.region.axis[c].bounded())) {
    p.available = false;
    p.unavailable_reason = fmt::format("{} has no displacement in the region {}", data.label, p.region);
    return p;
  }
  p.range = resolve_range(options.range, options.region.axis[c], lo, hi, p.bin);
  const Bins bins = make_bins(p.range.lo, p.range.hi, p.bin);
  const std::size_t n = bins.n;
  const PairBlocks pb = pair_blocks(data, bootstrap);
  p.method = pb.describe();

  // Sums per block: the bins, then [3n] = sum of v and [3n + 1] = count over the bulk range (Bulk only).
  BlockSums sums = bin_velocities(data, options.region, options.include_frozen, c, v, bins, pb, 2);
  if (options.normalisation == ProfileNormalisation::Bulk) {
    Region bulk = options.region;
    bulk.axis[c].lo = std::max(bulk.axis[c].lo, options.bulk.lo);
    bulk.axis[c].hi = std::min(bulk.axis[c].hi, options.bulk.hi);
    for_each_pair(data, bulk, options.include_frozen,
                  [&](std::uint64_t r, std::uint64_t s, const Vec3&, double dt) {
                    const int b = pb.cell(data, r);
                    sums.add(b, 3 * n, (data.position[s][v] - data.position[r][v]) / dt);
                    sums.add(b, 3 * n + 1, 1.0);
                  });
  }
  const std::vector<double> total = sums.total();

  // Statistic: mean per bin <v>_i = sum v / count, divided by the scale of the normalisation computed from
  // the same (resampled) sums, so the normalised errors include the scale's noise. Output [n] = the scale.
  const ProfileNormalisation norm = options.normalisation;
  const double value = options.value;
  auto statistic = [n, norm, value](const std::vector<double>& s) {
    std::vector<double> out(n + 1, kNaN);
    double scale = 1;
    if (norm == ProfileNormalisation::Bulk) {
      scale = s[3 * n + 1] > 0 ? std::abs(s[3 * n] / s[3 * n + 1]) : kNaN;
    } else if (norm == ProfileNormalisation::Max) {
      scale = kNaN;
      for (std::size_t i = 0; i < n; ++i)
        if (s[3 * i + 1] > 0) {
          const double m = std::abs(s[3 * i] / s[3 * i + 1]);
          scale = std::isnan(scale) ? m : std::max(scale, m);
        }
    } else if (norm == ProfileNormalisation::Value) {
      scale = value;
    }
    if (!(scale != 0)) scale = kNaN;  // a zero scale cannot normalise
    for (std::size_t i = 0; i < n; ++i)
      if (s[3 * i + 1] > 0) out[i] = s[3 * i] / s[3 * i + 1] / scale;
    out[n] = scale;
    return out;
  };
  const BootstrapResult res = pair_bootstrap(sums, statistic, pb);
  p.blocks = res.blocks;

  const std::string unit_axis = axis_name(c);
  switch (norm) {
    case ProfileNormalisation::None:
      p.normalisation_text = "none (d/tau)";
      break;
    case ProfileNormalisation::Bulk:
      if (!(total[3 * n + 1] > 0) || !std::isfinite(res.value[n])) {
        p.available = false;
        p.unavailable_reason = fmt::format(
            "bulk normalisation: {} has no displacement with a non-zero mean in the bulk range {:g} < {} < "
            "{:g} of "
            "the region {}",
            data.label, options.bulk.lo, unit_axis, options.bulk.hi, p.region);
        return p;
      }
      p.normalisation_text = fmt::format("v / |<v>| over {:g} < {} < {:g} (= {:.4g} d/tau)", options.bulk.lo,
                                         unit_axis, options.bulk.hi, res.value[n]);
      break;
    case ProfileNormalisation::Max:
      p.normalisation_text = fmt::format("v / max |<v>| over the bins (= {:.4g} d/tau)", res.value[n]);
      break;
    case ProfileNormalisation::Value:
      p.normalisation_text = fmt::format("v / {:.6g} d/tau", value);
      break;
  }
  p.scale = {res.value[n],
             norm == ProfileNormalisation::None || norm == ProfileNormalisation::Value ? 0.0 : res.error[n]};
  p.centre.resize(n);
  p.value.assign(res.value.begin(), res.value.begin() + n);
  p.error.assign(res.error.begin(), res.error.begin() + n);
  p.count.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    p.centre[i] = bins.centre(static_cast<int>(i));
    p.count[i] = total[3 * i + 1];
    if (p.count[i] == 0) p.error[i] = kNaN;
  }
  return p;
}

schema::StatsTable to_table(const VelocityProfile& profile, const std::string& path) {
  const std::string coord = axis_name(profile.coordinate);
  const std::string name = fmt::format("v{}", kAxisName[profile.component]);
  const std::string description = fmt::format(
      "mean {} of successive-frame displacements binned along {} ({}), two-way (time blocks x particle "
      "groups) bootstrap errors",
      name, coord, to_string(profile.normalisation));
  if (!profile.available) return unavailable_table(path, description, profile.unavailable_reason);
  schema::StatsTable t;
  t.path = path;
  t.description = description;
  const std::string unit = profile.normalisation == ProfileNormalisation::None ? "d/tau" : "1";
  t.columns.push_back(column(coord, "d", profile.centre));
  t.columns.push_back(column(name, unit, profile.value));
  t.columns.push_back(column(name + "_err", unit, profile.error));
  t.columns.push_back(column("count", "1", profile.count));
  t.text["region"] = profile.region;
  t.text["normalisation"] = to_string(profile.normalisation);
  t.text["normalisation_detail"] = profile.normalisation_text;
  t.text["method"] = profile.method;
  t.numbers["bin"] = profile.bin;
  t.numbers["scale"] = profile.scale.value;
  t.numbers["scale_err"] = profile.scale.error;
  t.numbers["blocks"] = profile.blocks;
  return t;
}

// ---------------------------------------------------------------------------------------------------------
// Number density (paper III B, Fig. 4)

std::vector<double> density_from_sums(const DensityProfile& profile, const std::vector<double>& s) {
  // n_i = (sum of weights in bin i) / (exposure * bin), exposure = frames * area perpendicular to y (d^2).
  // The last bin is narrower when the range is not a whole number of bins.
  const std::size_t n = profile.centre.size();
  std::vector<double> out(n, kNaN);
  const double exposure = s[n];
  if (!(exposure > 0) || n == 0) return out;
  for (std::size_t i = 0; i < n; ++i) out[i] = s[i] / (exposure * profile.bin);
  const double last = profile.range.hi - (profile.range.lo + (n - 1) * profile.bin);
  if (last > 0 && last < profile.bin) out[n - 1] = s[n - 1] / (exposure * last);
  return out;
}

DensityProfile number_density(const Dataset& data, const DensityOptions& options,
                              const BootstrapOptions& bootstrap) {
  check_positive(data, "density.bin", options.bin, "a bin width > 0 d");
  check_range(data, "density.range", options.range);
  DensityProfile p;
  p.bin = options.bin;
  p.volume_weighted = options.volume_weighted;
  p.region = options.region.describe();
  p.bootstrap = bootstrap;
  p.frozen_y = kNaN;
  if (!data.measured[1]) {
    p.available = false;
    p.unavailable_reason = data.unavailable_reason(1);
    return p;
  }
  // Cross-section of the counted volume perpendicular to y: Lx * Lz, or Lx * thickness for an xy laser sheet
  // (the sheet holds the centres within its thickness).
  const Interval& rx = options.region.axis[0];
  const Interval& rz = options.region.axis[2];
  double Lz = 0;
  if (data.measured[2]) {
    if (!rx.bounded() || !rz.bounded())
      throw InputError(data.path, "density.region", p.region,
                       "a region bounded in x and z (the volume of a bin is bin * Lx * Lz)");
    Lz = rz.width();
  } else {
    if (!rx.bounded())
      throw InputError(data.path, "density.region", p.region,
                       "a region bounded in x (the volume of a bin is bin * Lx * sheet thickness)");
    if (!data.metadata.sheet || !(data.metadata.sheet->thickness > 0)) {
      p.available = false;
      p.unavailable_reason = fmt::format("{} measures {} without a sheet thickness: the volume is unknown",
                                         data.label, data.measured_axes());
      return p;
    }
    if (!rz.contains(data.metadata.sheet->position)) {
      p.available = false;
      p.unavailable_reason = fmt::format("the laser sheet of {} (z = {:.2f} d) lies outside the region {}",
                                         data.label, data.metadata.sheet->position, p.region);
      return p;
    }
    Lz = data.metadata.sheet->thickness;
  }
  const double area = rx.width() * Lz;  // d^2

  auto counted = [&](std::uint64_t r) {
    return (options.include_frozen || !data.frozen[r]) && options.region.contains(data.position[r]);
  };
  std::vector<double> ys;
  for (std::uint64_t r = 0; r < data.rows(); ++r)
    if (counted(r)) ys.push_back(data.position[r][1]);
  const auto [lo, hi] = packed_extent(std::move(ys));
  if (!(lo <= hi) && !(options.range.bounded() || options.region.axis[1].bounded())) {
    p.available = false;
    p.unavailable_reason = fmt::format("{} has no particle in the region {}", data.label, p.region);
    return p;
  }
  p.range = resolve_range(options.range, options.region.axis[1], lo, hi, p.bin);
  const Bins bins = make_bins(p.range.lo, p.range.hi, p.bin);
  const std::size_t n = bins.n;
  p.frames = static_cast<int>(data.frames());
  p.volume = p.bin * area;

  // Cells: time blocks of frames x strips of the region along z (along x for an xy sheet), each strip
  // exposed over its block's frames; the errors come from the two-way bootstrap over both
  // (two_way_bootstrap, Bootstrap.hpp). Time blocks alone see nothing of the sampling noise of particles that
  // sit in every block (a static or slowly moving packing gives the same n(y) in every block, hence an error
  // of 0); strips alone miss a fluctuation shared by the whole packing. A single frame has one time block.
  const int G = std::max(1, bootstrap.blocks);
  const int Bt = std::max(1, std::min(bootstrap.blocks, p.frames));
  p.spatial_blocks = Bt < 2 && G > 1;
  p.time_blocks = Bt;
  p.groups = G;
  p.bootstrap.blocks = Bt * G;
  const int strip_axis = data.measured[2] ? 2 : 0;
  const Interval strip = options.region.axis[strip_axis];
  const TimeBlocks tb{data.time.front(), data.time.back(), Bt};
  p.sums = BlockSums(Bt * G, n + 1);
  double frozen_sum = 0, frozen_n = 0;
  std::vector<double> count(n, 0.0);
  for (std::size_t k = 0; k < data.frames(); ++k) {
    const int bt = tb.of(data.time[k]);
    for (int g = 0; g < G; ++g) p.sums.add(bt * G + g, n, area / G);
    for (std::uint64_t r = data.frame_offset[k]; r < data.frame_offset[k + 1]; ++r) {
      if (!counted(r)) continue;
      const int i = bins.index(data.position[r][1]);
      if (i < 0) continue;
      const int g = std::clamp(
          static_cast<int>((data.position[r][strip_axis] - strip.lo) / strip.width() * G), 0, G - 1);
      // Weight 1, or the volume relative to a particle of diameter 1 d (Fig. 4, polydisperse).
      const double w = options.volume_weighted ? std::pow(data.diameter[r], 3) : 1.0;
      p.sums.add(bt * G + g, i, w);
      count[i] += 1;
      if (data.frozen[r]) {
        frozen_sum += data.position[r][1];
        frozen_n += 1;
      }
    }
  }
  if (frozen_n > 0) p.frozen_y = frozen_sum / frozen_n;
  p.centre.resize(n);
  for (std::size_t i = 0; i < n; ++i) p.centre[i] = bins.centre(static_cast<int>(i));
  const DensityProfile& cp = p;
  auto statistic = [&cp](const std::vector<double>& s) { return density_from_sums(cp, s); };
  const BootstrapResult res = density_bootstrap(p, statistic);
  p.value = res.value;
  p.error = res.error;
  p.count = count;
  p.blocks = res.blocks;
  if (p.spatial_blocks)
    p.method = fmt::format(
        "block bootstrap over space: {} strips of {:.4g} d along {} ({} frame{}: one time block), {} "
        "resamples, seed {}",
        G, strip.width() / G, kAxisName[strip_axis], p.frames, p.frames == 1 ? "" : "s", bootstrap.resamples,
        bootstrap.seed);
  else
    p.method = fmt::format(
        "two-way block bootstrap over time and space: {} time blocks of {:.4g} tau x {} strips of {:.4g} d "
        "along {}, variance = var(time blocks) + var(strips) - var(cells), at least the larger of the first "
        "two (McCullagh 2000), {} resamples each, seed {}",
        Bt, (data.time.back() - data.time.front()) / Bt, G, strip.width() / G, kAxisName[strip_axis],
        bootstrap.resamples, bootstrap.seed);
  return p;
}

BootstrapResult density_bootstrap(const DensityProfile& profile, const Statistic& statistic) {
  return two_way_bootstrap(profile.sums, profile.time_blocks, profile.groups, statistic, profile.bootstrap);
}

schema::StatsTable to_table(const DensityProfile& profile, const std::string& path) {
  const std::string description =
      "number density n(y): particle centres per unit volume in bins along y, averaged over frames" +
      std::string(profile.volume_weighted ? ", each weighted by (diameter / d)^3" : "") +
      "; two-way (time blocks x strips) bootstrap errors";
  if (!profile.available) return unavailable_table(path, description, profile.unavailable_reason);
  schema::StatsTable t;
  t.path = path;
  t.description = description;
  t.columns.push_back(column("y", "d", profile.centre));
  t.columns.push_back(column("n", "1/d^3", profile.value));
  t.columns.push_back(column("n_err", "1/d^3", profile.error));
  t.columns.push_back(column("count", "1", profile.count));
  t.text["region"] = profile.region;
  t.text["weighting"] =
      profile.volume_weighted ? "volume: (diameter / d)^3 per centre" : "number: 1 per centre";
  t.text["method"] = profile.method;
  t.numbers["bin"] = profile.bin;
  t.numbers["volume"] = profile.volume;
  t.numbers["frames"] = profile.frames;
  t.numbers["blocks"] = profile.blocks;
  t.numbers["spatial_blocks"] = profile.spatial_blocks ? 1 : 0;
  return t;
}

// ---------------------------------------------------------------------------------------------------------
// Shear rate per layer (paper V A, Fig. 14)

namespace {

// Weighted least-squares polynomial of `order` through (y_b, m_b) with weights w_b, in Chebyshev polynomials
// of u = (y - mid) / half on [lo, hi] (well conditioned for order 8); returns dp/dy at each of `at`, or NaN
// everywhere when fewer than order + 1 points carry weight.
std::vector<double> polynomial_derivative(const std::vector<double>& y, const std::vector<double>& m,
                                          const std::vector<double>& w, int order, double lo, double hi,
                                          const std::vector<double>& at) {
  std::vector<double> out(at.size(), kNaN);
  std::vector<int> use;
  for (std::size_t b = 0; b < y.size(); ++b)
    if (w[b] > 0 && std::isfinite(m[b])) use.push_back(static_cast<int>(b));
  if (static_cast<int>(use.size()) < order + 1) return out;
  const double mid = 0.5 * (lo + hi), half = 0.5 * (hi - lo);
  // T_0 = 1, T_1 = u, T_k = 2u T_{k-1} - T_{k-2}; dT_k/du = k U_{k-1}, U_0 = 1, U_1 = 2u,
  // U_k = 2u U_{k-1} - U_{k-2}.
  std::vector<double> T(order + 1), U(order + 1);
  auto chebyshev = [&](double u) {
    T[0] = 1;
    U[0] = 1;
    if (order >= 1) {
      T[1] = u;
      U[1] = 2 * u;
    }
    for (int k = 2; k <= order; ++k) {
      T[k] = 2 * u * T[k - 1] - T[k - 2];
      U[k] = 2 * u * U[k - 1] - U[k - 2];
    }
  };
  Eigen::MatrixXd A(use.size(), order + 1);
  Eigen::VectorXd rhs(use.size());
  for (std::size_t r = 0; r < use.size(); ++r) {
    const int b = use[r];
    const double sw = std::sqrt(w[b]);
    chebyshev((y[b] - mid) / half);
    for (int k = 0; k <= order; ++k) A(r, k) = sw * T[k];
    rhs(r) = sw * m[b];
  }
  const Eigen::VectorXd a = A.colPivHouseholderQr().solve(rhs);
  for (std::size_t j = 0; j < at.size(); ++j) {
    chebyshev((at[j] - mid) / half);
    double d = 0;
    for (int k = 1; k <= order; ++k) d += a(k) * k * U[k - 1];
    out[j] = d / half;  // dp/dy = dp/du / half
  }
  return out;
}

}  // namespace

ShearRates shear_rates(const Dataset& data, const std::vector<Layer>& layers, const ShearOptions& options,
                       const BootstrapOptions& bootstrap) {
  if (layers.empty()) throw InputError(data.path, "shear.layers", "none", "at least one layer");
  if (options.bin != 0)
    check_positive(data, "shear.bin", options.bin, "a bin width > 0 d (0 for the default)");
  check_positive(data, "shear.half_range", options.half_range, "a regression half range > 0 d");
  if (options.order < 1 || options.order > 20)
    throw InputError(data.path, "shear.order", std::to_string(options.order),
                     "a polynomial order from 1 to 20");
  check_range(data, "shear.range", options.range);
  for (const Layer& l : layers)
    if (!(std::isfinite(l.centre) && l.half_width > 0))
      throw InputError(data.path, "shear.layers",
                       fmt::format("layer {} at {} +- {}", l.number, l.centre, l.half_width),
                       "finite centres and half widths > 0");

  ShearRates out;
  out.method = options.method;
  if (out.method == ShearMethod::Auto)
    out.method = data.metadata.source == schema::Source::Simulation ? ShearMethod::LocalLinear
                                                                    : ShearMethod::Polynomial;
  out.bin = options.bin != 0 ? options.bin : (out.method == ShearMethod::LocalLinear ? 0.02 : 0.25);
  out.half_range = options.half_range;
  out.order = options.order;
  out.region = options.region.describe();
  out.method_text =
      out.method == ShearMethod::LocalLinear
          ? fmt::format(
                "dv_x/dy by a count-weighted linear regression of v_x(y) in bins of {:g} d over y +- {:g} "
                "d{}",
                out.bin, out.half_range, options.method == ShearMethod::Auto ? " (auto: simulation)" : "")
          : fmt::format(
                "dv_x/dy from a count-weighted polynomial of order {} fitted to v_x(y) in bins of {:g} d{}",
                out.order, out.bin, options.method == ShearMethod::Auto ? " (auto: experiment)" : "");
  for (int a = 0; a < 2; ++a)
    if (!data.measured[a]) {
      out.available = false;
      out.unavailable_reason = data.unavailable_reason(a);
      return out;
    }
  if (data.frames() < 2) {
    out.available = false;
    out.unavailable_reason =
        fmt::format("{} has {} frame: a velocity needs two successive frames", data.label, data.frames());
    return out;
  }
  const auto [lo, hi] = pair_extent(data, options.region, options.include_frozen, 1);
  if (!(lo <= hi)) {
    out.available = false;
    out.unavailable_reason = fmt::format("{} has no displacement in the region {}", data.label, out.region);
    return out;
  }
  const Interval range = resolve_range(options.range, options.region.axis[1], lo, hi, out.bin);
  const Bins bins = make_bins(range.lo, range.hi, out.bin);
  const std::size_t n = bins.n, L = layers.size();
  const PairBlocks pb = pair_blocks(data, bootstrap);
  out.bootstrap_method = pb.describe();
  // Coordinate 1 (y), component 0 (v_x).
  const BlockSums sums = bin_velocities(data, options.region, options.include_frozen, 1, 0, bins, pb, 0);
  const std::vector<double> total = sums.total();

  // Bins of each layer: centre inside |y - y_i| < half_width.
  std::vector<std::vector<int>> in_layer(L);
  for (std::size_t l = 0; l < L; ++l)
    for (std::size_t b = 0; b < n; ++b)
      if (layers[l].y().contains(bins.centre(static_cast<int>(b))))
        in_layer[l].push_back(static_cast<int>(b));
  const int h = static_cast<int>(std::lround(options.half_range / out.bin));
  const ShearMethod method = out.method;
  const int order = options.order;
  std::vector<double> centres(n);
  for (std::size_t b = 0; b < n; ++b) centres[b] = bins.centre(static_cast<int>(b));

  // Statistic: outputs [b] = gamma(y_b) = dv_x/dy at bin b, [n + l] = the count-weighted mean over layer l.
  auto statistic = [&](const std::vector<double>& s) {
    std::vector<double> res(n + L, kNaN), y(n), m(n, kNaN), w(n);
    for (std::size_t b = 0; b < n; ++b) {
      w[b] = s[3 * b + 1];
      y[b] = w[b] > 0 ? s[3 * b + 2] / w[b] : centres[b];  // mean midpoint y of the bin
      if (w[b] > 0) m[b] = s[3 * b] / w[b];
    }
    std::vector<double> layer_at(L);
    for (std::size_t l = 0; l < L; ++l) layer_at[l] = layers[l].centre;
    std::vector<double> at_layer(L, kNaN);
    if (method == ShearMethod::LocalLinear) {
      // gamma(y_b) = slope of the weighted regression m_j = a + gamma y_j over |j - b| <= h (bins within
      // half_range of bin b), weights w_j = counts (paper V A: "slope of v_x(y) over y +- 1 d").
      for (std::size_t b = 0; b < n; ++b) {
        if (!(w[b] > 0)) continue;
        double W = 0, Sy = 0, Sm = 0, Syy = 0, Sym = 0;
        int used = 0;
        const int j0 = std::max(0, static_cast<int>(b) - h),
                  j1 = std::min(static_cast<int>(n) - 1, static_cast<int>(b) + h);
        for (int j = j0; j <= j1; ++j) {
          if (!(w[j] > 0)) continue;
          const double dy = y[j] - y[b];  // centred for round-off
          W += w[j];
          Sy += w[j] * dy;
          Sm += w[j] * m[j];
          Syy += w[j] * dy * dy;
          Sym += w[j] * dy * m[j];
          ++used;
        }
        const double den = W * Syy - Sy * Sy;
        if (used >= 3 && den > 0) res[b] = (W * Sym - Sy * Sm) / den;
      }
    } else {
      std::vector<double> at(y);
      at.insert(at.end(), layer_at.begin(), layer_at.end());
      const std::vector<double> d = polynomial_derivative(y, m, w, order, range.lo, range.hi, at);
      for (std::size_t b = 0; b < n; ++b)
        if (w[b] > 0) res[b] = d[b];
      for (std::size_t l = 0; l < L; ++l) at_layer[l] = d[n + l];
    }
    // Layer: gamma_i = sum_b w_b gamma_b / sum_b w_b over the layer's bins (w_b ~ n(y_b)).
    for (std::size_t l = 0; l < L; ++l) {
      double sw = 0, sg = 0;
      for (int b : in_layer[l])
        if (w[b] > 0 && std::isfinite(res[b])) {
          sw += w[b];
          sg += w[b] * res[b];
        }
      res[n + l] = sw > 0 ? sg / sw : at_layer[l];
    }
    return res;
  };
  const BootstrapResult r = pair_bootstrap(sums, statistic, pb);

  for (std::size_t b = 0; b < n; ++b) {
    if (!(total[3 * b + 1] > 0)) continue;
    out.y.push_back(total[3 * b + 2] / total[3 * b + 1]);
    out.dvx_dy.push_back(r.value[b]);
    out.dvx_dy_err.push_back(r.error[b]);
    out.count.push_back(total[3 * b + 1]);
  }
  for (std::size_t l = 0; l < L; ++l) {
    LayerShear ls;
    ls.layer = layers[l];
    ls.dvx_dy = {r.value[n + l], r.error[n + l]};
    // The shear rate is reported as |dv_x/dy| (v_x < 0 grows in magnitude away from the rough wall, so
    // dv_x/dy < 0 there); its error is that of the signed mean (|.| inside the bootstrap would bias it).
    ls.shear_rate = {std::abs(r.value[n + l]), r.error[n + l]};
    for (int b : in_layer[l]) ls.count += total[3 * b + 1];
    out.layers.push_back(ls);
  }
  return out;
}

std::vector<schema::StatsTable> to_tables(const ShearRates& rates, const std::string& path) {
  const std::string d_layers =
      "shear rate |dv_x/dy| per layer: density-weighted mean of the local dv_x/dy over "
      "|y - y_i| < half width; two-way (time blocks x particle groups) bootstrap errors";
  const std::string d_profile = "local shear rate dv_x/dy (signed) at each bin of the v_x(y) profile";
  if (!rates.available)
    return {unavailable_table(path + "/layers", d_layers, rates.unavailable_reason),
            unavailable_table(path + "/profile", d_profile, rates.unavailable_reason)};
  schema::StatsTable t;
  t.path = path + "/layers";
  t.description = d_layers;
  std::vector<double> num, y, hw, g, ge, s, se, c;
  for (const LayerShear& l : rates.layers) {
    num.push_back(l.layer.number);
    y.push_back(l.layer.centre);
    hw.push_back(l.layer.half_width);
    g.push_back(l.shear_rate.value);
    ge.push_back(l.shear_rate.error);
    s.push_back(l.dvx_dy.value);
    se.push_back(l.dvx_dy.error);
    c.push_back(l.count);
  }
  t.columns.push_back(column("layer", "1", num));
  t.columns.push_back(column("y", "d", y));
  t.columns.push_back(column("half_width", "d", hw));
  t.columns.push_back(column("shear_rate", "1/tau", g));
  t.columns.push_back(column("shear_rate_err", "1/tau", ge));
  t.columns.push_back(column("dvx_dy", "1/tau", s));
  t.columns.push_back(column("dvx_dy_err", "1/tau", se));
  t.columns.push_back(column("count", "1", c));
  auto attributes = [&](schema::StatsTable& x) {
    x.text["region"] = rates.region;
    x.text["shear_method"] = rates.method_text;
    x.text["method"] = rates.bootstrap_method;
    x.text["sign"] =
        "shear_rate = |dv_x/dy|; dvx_dy signed (negative where |v_x| grows away from the rough wall)";
    x.numbers["bin"] = rates.bin;
    x.numbers["half_range"] = rates.half_range;
    if (rates.method == ShearMethod::Polynomial) x.numbers["order"] = rates.order;
  };
  attributes(t);
  schema::StatsTable p;
  p.path = path + "/profile";
  p.description = d_profile;
  p.columns.push_back(column("y", "d", rates.y));
  p.columns.push_back(column("dvx_dy", "1/tau", rates.dvx_dy));
  p.columns.push_back(column("dvx_dy_err", "1/tau", rates.dvx_dy_err));
  p.columns.push_back(column("count", "1", rates.count));
  attributes(p);
  return {t, p};
}

// ---------------------------------------------------------------------------------------------------------
// Top surface (paper III A)

namespace {

// x_top of one frame from the heights of its particles (see top_surface); NaN when the packing is too thin.
// Only the packing is binned: the particles within its extent (packed_extent: from the median height to
// the first gap of more than 2 d without a particle, both ways); one escaped to x = 1e9 d is left out (it
// used to size the histogram: 2e9 bins). The count histogram is sparse (its occupied bins only).
struct SurfaceLevel {
  double height = kNaN;  // x_top, d
  // The counts it rests on: A = N(x_ref <= x < x_end), L = N(x_ref - slab <= x < x_ref), so that
  // x_top = x_ref + A slab / L.
  double x_ref = kNaN, x_end = kNaN, slab = kNaN, above = 0, below = 0;
};

SurfaceLevel surface_level(std::vector<double>& x, const SurfaceOptions& o) {
  SurfaceLevel out;
  const auto [lo, hi] = packed_extent(x);
  x.erase(std::remove_if(x.begin(), x.end(), [lo = lo, hi = hi](double v) { return !(v >= lo && v <= hi); }),
          x.end());
  if (x.size() < 10) return out;
  std::sort(x.begin(), x.end());
  const double x0 = std::floor(x.front() / o.bin) * o.bin;
  // Occupied bins: (index, count); index = floor((x - x0) / bin), capped far beyond any packing (2^62).
  std::vector<std::pair<std::int64_t, double>> h;
  for (double v : x) {
    const double u = std::floor((v - x0) / o.bin);
    const std::int64_t k = u < 4.6e18 ? static_cast<std::int64_t>(u) : (std::int64_t{1} << 62);
    if (h.empty() || h.back().first != k)
      h.push_back({k, 1.0});
    else
      h.back().second += 1;
  }
  // Bulk reference: the median count of the occupied bins (most of a packing's height is bulk).
  std::vector<double> occ;
  for (const auto& b : h) occ.push_back(b.second);
  std::nth_element(occ.begin(), occ.begin() + occ.size() / 2, occ.end());
  const double half = 0.5 * occ[occ.size() / 2];
  // Highest crossing of half the bulk count, interpolated between bin centres (an unoccupied bin counts 0).
  int j = static_cast<int>(h.size()) - 1;
  while (j >= 0 && h[j].second < half) --j;
  if (j < 0) return out;
  const std::size_t J = static_cast<std::size_t>(j);
  const bool next = J + 1 < h.size() && h[J + 1].first == h[J].first + 1;
  const double above = next ? h[J + 1].second : 0.0;
  const double x_half = x0 + (static_cast<double>(h[J].first) + 0.5) * o.bin +
                        (h[J].second - half) / (h[J].second - above) * o.bin;
  // The surface ends at the first empty bin above x_half: particles detached from the packing (bouncing
  // above it, separated by at least one empty bin) are not part of it.
  std::size_t top = J;
  while (top + 1 < h.size() && h[top + 1].first == h[top].first + 1) ++top;
  const double x_end = x0 + (static_cast<double>(h[top].first) + 1) * o.bin;
  // Levelled height: x_top = x_ref + N(x_ref < x < x_end) / lambda, lambda = particles per unit height just
  // below x_ref.
  const double x_ref = x_half - o.margin;
  const double slab = std::min(o.slab, x_ref - x.front());
  if (!(slab >= 1)) return out;
  const auto below = std::lower_bound(x.begin(), x.end(), x_ref - slab);
  const auto ref = std::lower_bound(x.begin(), x.end(), x_ref);
  const auto end = std::lower_bound(x.begin(), x.end(), x_end);
  const double lambda = static_cast<double>(ref - below) / slab;  // 1/d
  if (!(lambda > 0)) return out;
  out.x_ref = x_ref;
  out.x_end = x_end;
  out.slab = slab;
  out.above = static_cast<double>(end - ref);
  out.below = static_cast<double>(ref - below);
  out.height = x_ref + out.above / lambda;
  return out;
}

}  // namespace

TopSurface top_surface(const Dataset& data, const SurfaceOptions& options,
                       const BootstrapOptions& bootstrap) {
  check_positive(data, "surface.bin", options.bin, "a bin width > 0 d");
  check_positive(data, "surface.slab", options.slab, "a slab thickness > 0 d");
  if (!(std::isfinite(options.margin) && options.margin >= 0))
    throw InputError(data.path, "surface.margin", fmt::format("{}", options.margin), "a margin >= 0 d");
  check_range(data, "surface.fit", options.fit);
  TopSurface out;
  out.fit = options.fit;
  out.definition = fmt::format(
      "x_top = x_ref + N(x > x_ref) / lambda: x_ref = {:g} d below the height where the count in {:g} d bins "
      "falls "
      "to half the median occupied bin, lambda = particles per unit height in the {:g} d below x_ref, "
      "particles "
      "above the first empty bin not counted (the height of the packing levelled at its bulk density)",
      options.margin, options.bin, options.slab);
  for (int a = 0; a < 3; ++a)
    if (!data.measured[a]) {
      out.available = false;
      out.unavailable_reason = "the top surface needs a file that sees the whole packing (all three axes): " +
                               data.unavailable_reason(a);
      return out;
    }
  if (const auto& w = data.metadata.written_region) {
    // Only a box was written (output.region): the highest particle held is that box's edge, not the top.
    out.available = false;
    out.unavailable_reason = fmt::format(
        "{} holds only the particles inside {} < x < {} d (the scene's output.region), so the packing's top "
        "is "
        "not in it",
        data.path, (*w)[0], (*w)[3]);
    return out;
  }
  // Per frame the height, and per group of particles (particle_group of the id) the counts it rests on:
  // the sampling noise of the particles that make the surface, shared by every frame they stay in.
  const int G = std::max(1, bootstrap.blocks);
  std::vector<double> x;
  std::vector<SurfaceLevel> levels;
  std::vector<std::vector<double>> above_g, below_g;  // [frame][group]
  for (std::size_t k = 0; k < data.frames(); ++k) {
    x.clear();
    auto in_region = [&](std::uint64_t r) {
      return (options.include_frozen || !data.frozen[r]) && options.region.contains(data.position[r]);
    };
    // The packing's extent across (y, z): a particle escaped sideways (y = 1e9 d) is not part of it.
    std::array<std::pair<double, double>, 3> across{};
    for (int a = 1; a < 3; ++a) {
      std::vector<double> v;
      for (std::uint64_t r = data.frame_offset[k]; r < data.frame_offset[k + 1]; ++r)
        if (in_region(r)) v.push_back(data.position[r][a]);
      across[a] = packed_extent(std::move(v));
    }
    auto counted = [&](std::uint64_t r) {
      if (!in_region(r)) return false;
      for (int a = 1; a < 3; ++a)
        if (!(data.position[r][a] >= across[a].first && data.position[r][a] <= across[a].second))
          return false;
      return true;
    };
    for (std::uint64_t r = data.frame_offset[k]; r < data.frame_offset[k + 1]; ++r)
      if (counted(r)) x.push_back(data.position[r][0]);
    out.time.push_back(data.time[k]);
    const SurfaceLevel level = surface_level(x, options);  // keeps in x the packing's particles only
    out.count.push_back(static_cast<double>(x.size()));
    out.height.push_back(level.height);
    levels.push_back(level);
    above_g.emplace_back(G, 0.0);
    below_g.emplace_back(G, 0.0);
    if (!std::isfinite(level.height)) continue;
    for (std::uint64_t r = data.frame_offset[k]; r < data.frame_offset[k + 1]; ++r) {
      if (!counted(r)) continue;
      const double v = data.position[r][0];
      const int g = particle_group(data.id[r], G);
      if (v >= level.x_ref && v < level.x_end) above_g[k][g] += 1;
      if (v >= level.x_ref - level.slab && v < level.x_ref) below_g[k][g] += 1;
    }
  }
  std::vector<std::size_t> use;
  for (std::size_t k = 0; k < out.time.size(); ++k)
    if (options.fit.contains(out.time[k]) && std::isfinite(out.height[k])) use.push_back(k);
  out.fitted_frames = static_cast<int>(use.size());
  if (use.size() < 3) {
    out.available = false;
    out.unavailable_reason = fmt::format(
        "{} has {} frame(s) with a surface height in the fit window {:g} < t < {:g} tau (3 needed)",
        data.label, use.size(), options.fit.lo, options.fit.hi);
    return out;
  }
  // Linear fit x_top = a + b t by least squares. Sums per time block (centred on the first fitted frame for
  // round-off): [0] count, [1] sum u, [2] sum h, [3] sum u^2, [4] sum u h, u = t - tc, h = x_top - hc.
  const double tc = out.time[use.front()], hc = out.height[use.front()];
  const double t_lo = out.time[use.front()], t_hi = out.time[use.back()];
  BootstrapOptions bo = bootstrap;
  bo.blocks = std::max(1, std::min(bootstrap.blocks, static_cast<int>(use.size())));
  const TimeBlocks tb{t_lo, t_hi, bo.blocks};
  BlockSums sums(bo.blocks, 5);
  for (std::size_t k : use) {
    const int b = tb.of(out.time[k]);
    const double u = out.time[k] - tc, h = out.height[k] - hc;
    sums.add(b, 0, 1);
    sums.add(b, 1, u);
    sums.add(b, 2, h);
    sums.add(b, 3, u * u);
    sums.add(b, 4, u * h);
  }
  auto statistic = [tc, hc](const std::vector<double>& s) {
    const double den = s[0] * s[3] - s[1] * s[1];
    if (!(s[0] >= 2 && den > 0)) return std::vector<double>{kNaN, kNaN};
    const double b = (s[0] * s[4] - s[1] * s[2]) / den;
    const double a = (s[2] - b * s[1]) / s[0];
    return std::vector<double>{a + hc - b * tc, b};
  };
  const BootstrapResult r = block_bootstrap(sums, statistic, bo);
  out.fit = {t_lo, t_hi};
  out.intercept = {r.value[0], r.error[0]};
  out.slope = {r.value[1], r.error[1]};
  // Errors: the two-way bootstrap over time blocks and groups of particles (two_way_bootstrap) of the fit's
  // first-order influences. The least-squares line beta = (X'X)^-1 X'h moves by (X'X)^-1 x_k dh_k when frame
  // k's height moves by dh_k (x_k = (1, t_k)). Resampling frames (time blocks) moves it by the residual,
  // dh_k = e_k; resampling particles moves frame k's height by dh_k = (slab / L)(dA - (A / L) dL), the change
  // of x_top = x_ref + A slab / L with the counts A above x_ref and L in the slab below (x_ref itself moves
  // x_top only at second order: a shift of x_ref moves A slab / L by the opposite amount). Cell (b, g) holds
  // sum over frames k of block b of (X'X)^-1 x_k (e_k / G + slab / L_k (A_kg - A_k L_kg / L_k)). A static
  // packing has e_k = 0 in every frame (a time-block error of 0); the particles' counting noise remains.
  {
    double S0 = 0, S1 = 0, S2 = 0;
    for (std::size_t k : use) {
      const double u = out.time[k] - tc;
      S0 += 1;
      S1 += u;
      S2 += u * u;
    }
    const double det = S0 * S2 - S1 * S1;
    BlockSums cells(bo.blocks * G, 2);
    for (std::size_t k : use) {
      const double u = out.time[k] - tc;
      // (X'X)^-1 x_k for x = (1, u): intercept at u = 0, slope.
      const double ia = (S2 - S1 * u) / det, ib = (S0 * u - S1) / det;
      const double e = out.height[k] - (r.value[0] + r.value[1] * out.time[k]);
      const SurfaceLevel& lv = levels[k];
      const int b = tb.of(out.time[k]);
      for (int g = 0; g < G; ++g) {
        const double dh = e / G + lv.slab / lv.below * (above_g[k][g] - lv.above * below_g[k][g] / lv.below);
        // The intercept at t = 0 from the one at t = tc: a(0) = a(tc) - b tc.
        cells.add(b * G + g, 0, (ia - ib * tc) * dh);
        cells.add(b * G + g, 1, ib * dh);
      }
    }
    const Statistic identity = [](const std::vector<double>& v) { return v; };
    const BootstrapResult two = two_way_bootstrap(cells, bo.blocks, G, identity, bo);
    // At least the time-block bootstrap of the fit itself (it also resamples the fitted times: with few
    // blocks and a curved x_top(t) it can exceed the first-order influences).
    if (det > 0) {
      out.intercept.error = std::fmax(two.error[0], r.error[0]);
      out.slope.error = std::fmax(two.error[1], r.error[1]);
    }
  }
  // Ordinary least-squares standard errors from the residuals: s^2 = RSS / (N - 2), se(b) = s / sqrt(Sxx),
  // se(a) = s sqrt(1/N + tbar^2 / Sxx).
  const double N = static_cast<double>(use.size());
  double tbar = 0;
  for (std::size_t k : use) tbar += out.time[k] / N;
  double sxx = 0, rss = 0;
  for (std::size_t k : use) {
    sxx += (out.time[k] - tbar) * (out.time[k] - tbar);
    const double e = out.height[k] - (out.intercept.value + out.slope.value * out.time[k]);
    rss += e * e;
  }
  const double s = N > 2 ? std::sqrt(rss / (N - 2)) : kNaN;
  out.slope_residual_error = s / std::sqrt(sxx);
  out.intercept_residual_error = s * std::sqrt(1 / N + tbar * tbar / sxx);
  out.method = fmt::format(
      "two-way bootstrap over time and particles: {} time blocks of {:.4g} tau x {} groups of particles (by "
      "id), variance = var(time blocks) + var(groups) - var(cells), at least the larger of the first two "
      "(McCullagh 2000), of the fit's first-order influences (residuals; the particles' counts above x_ref "
      "and in the slab), at least the time-block bootstrap of the fit, {} resamples each, seed {}; residual "
      "standard errors of the least-squares fit also "
      "given (*_residual_err)",
      bo.blocks, (t_hi - t_lo) / bo.blocks, G, bo.resamples, bo.seed);
  return out;
}

schema::StatsTable to_table(const TopSurface& surface, const std::string& path) {
  const std::string description =
      "top-surface height x_top(t) per frame and the linear fit x_top = intercept + slope t (paper III A)";
  if (!surface.available) return unavailable_table(path, description, surface.unavailable_reason);
  schema::StatsTable t;
  t.path = path;
  t.description = description;
  t.columns.push_back(column("t", "tau", surface.time));
  t.columns.push_back(column("x_top", "d", surface.height));
  t.columns.push_back(column("count", "1", surface.count));
  t.text["definition"] = surface.definition;
  t.text["method"] = surface.method;
  t.numbers["intercept"] = surface.intercept.value;
  t.numbers["intercept_err"] = surface.intercept.error;
  t.numbers["intercept_residual_err"] = surface.intercept_residual_error;
  t.numbers["slope"] = surface.slope.value;
  t.numbers["slope_err"] = surface.slope.error;
  t.numbers["slope_residual_err"] = surface.slope_residual_error;
  t.numbers["fit_t0"] = surface.fit.lo;
  t.numbers["fit_t1"] = surface.fit.hi;
  t.numbers["fitted_frames"] = surface.fitted_frames;
  return t;
}

}  // namespace granflow::compare
