#include "granflow/compare/MeanFlow.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "granflow/schema/Error.hpp"

namespace granflow::compare {

Vec3 MeanFlow::spatial(const Vec3& p) const {
  if (kind != MeanFlowKind::Spatial || n0 <= 0 || n1 <= 0) return {0, 0, 0};
  // Continuous grid coordinates, clamped to the outer box centres.
  auto coord = [](double v, double origin, double spacing, int n, int& i, double& f) {
    double u = (v - origin) / spacing;
    u = std::clamp(u, 0.0, static_cast<double>(n - 1));
    i = std::min(static_cast<int>(std::floor(u)), std::max(n - 2, 0));
    f = n > 1 ? u - i : 0.0;
  };
  int i0, i1;
  double f0, f1;
  coord(p[a0], origin0, spacing0, n0, i0, f0);
  coord(p[a1], origin1, spacing1, n1, i1, f1);
  const int j0 = std::min(i0 + 1, n0 - 1), j1 = std::min(i1 + 1, n1 - 1);
  Vec3 v{};
  for (int a = 0; a < 3; ++a)
    v[a] = (1 - f0) * (1 - f1) * field[i0 * n1 + i1][a] + (1 - f0) * f1 * field[i0 * n1 + j1][a] +
           f0 * (1 - f1) * field[j0 * n1 + i1][a] + f0 * f1 * field[j0 * n1 + j1][a];
  return v;
}

Vec3 MeanFlow::advect(const Vec3& p, std::size_t i, std::size_t f, const std::vector<double>& time) const {
  Vec3 d = spatial(p);
  const double span = time[f] - time[i];
  for (int a = 0; a < 3; ++a) d[a] *= span;
  for (std::size_t k = i; k < f && k < temporal.size(); ++k)
    for (int a = 0; a < 3; ++a) d[a] += temporal[k][a] * (time[k + 1] - time[k]);
  return d;
}

namespace {
Vec3 midpoint(const Dataset& data, std::uint64_t r, std::uint64_t s) {
  const Vec3& a = data.position[r];
  const Vec3& b = data.position[s];
  return {0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1]), 0.5 * (a[2] + b[2])};
}
}  // namespace

MeanFlow estimate_mean_flow(const Dataset& data, const MeanFlowOptions& options) {
  MeanFlow flow;
  flow.kind = options.kind;
  if (options.kind == MeanFlowKind::None || data.frames() < 2) return flow;
  const std::size_t K = data.frames() - 1;
  auto velocity = [&](std::uint64_t r, std::uint64_t s) {
    const std::size_t k = data.row_frame[r];
    const double dt = data.time[k + 1] - data.time[k];
    Vec3 v{};
    for (int a = 0; a < 3; ++a)
      v[a] = data.measured[a] ? (data.position[s][a] - data.position[r][a]) / dt : 0.0;
    return v;
  };
  auto use = [&](std::uint64_t r) {
    const std::uint64_t s = data.next_row[r];
    return s != kNoRow && (options.include_frozen || !data.frozen[r]) &&
           options.region.contains(midpoint(data, r, s));
  };

  if (options.kind == MeanFlowKind::Spatial) {
    // Grid over the region's extent along a0, a1 (the region must be bounded there).
    if (options.a1 != 1 && options.a1 != 2)
      throw InputError(data.path, "mean_flow.a1", fmt::format("{}", options.a1),
                       "1 (y, an xy sheet) or 2 (z) as the horizontal axis of the spatial grid");
    if (!(options.box0 > 0) || !(options.box1 > 0) || !std::isfinite(options.box0) ||
        !std::isfinite(options.box1))
      throw InputError(data.path, "mean_flow.box", fmt::format("{:g} x {:g} d", options.box0, options.box1),
                       "finite box sizes > 0 (paper: 5 d x 3 d)");
    flow.a0 = 0;
    flow.a1 = options.a1;
    const Interval& r0 = options.region.axis[flow.a0];
    const Interval& r1 = options.region.axis[flow.a1];
    if (!r0.bounded() || !r1.bounded() || !(r0.width() > 0) || !(r1.width() > 0))
      throw InputError(
          data.path, "mean_flow.region", options.region.describe(),
          fmt::format("a region bounded along x and {} for a spatial mean flow (the grid of boxes "
                      "covers it)",
                      "xyz"[options.a1]));
    flow.n0 = std::max(1, static_cast<int>(std::lround(r0.width() / options.box0)));
    flow.n1 = std::max(1, static_cast<int>(std::lround(r1.width() / options.box1)));
    flow.spacing0 = r0.width() / flow.n0;
    flow.spacing1 = r1.width() / flow.n1;
    flow.origin0 = r0.lo + 0.5 * flow.spacing0;
    flow.origin1 = r1.lo + 0.5 * flow.spacing1;
    std::vector<Vec3> sum(flow.n0 * flow.n1, Vec3{0, 0, 0});
    std::vector<double> count(sum.size(), 0.0);
    for (std::uint64_t r = 0; r < data.rows(); ++r) {
      if (!use(r)) continue;
      const Vec3 m = midpoint(data, r, data.next_row[r]);
      const int i0 = std::clamp(static_cast<int>((m[flow.a0] - r0.lo) / flow.spacing0), 0, flow.n0 - 1);
      const int i1 = std::clamp(static_cast<int>((m[flow.a1] - r1.lo) / flow.spacing1), 0, flow.n1 - 1);
      const Vec3 v = velocity(r, data.next_row[r]);
      for (int a = 0; a < 3; ++a) sum[i0 * flow.n1 + i1][a] += v[a];
      count[i0 * flow.n1 + i1] += 1;
    }
    // Empty boxes take the mean of all boxes (so interpolation stays defined).
    Vec3 all{};
    double n_all = 0;
    for (std::size_t i = 0; i < sum.size(); ++i) {
      for (int a = 0; a < 3; ++a) all[a] += sum[i][a];
      n_all += count[i];
    }
    flow.field.assign(sum.size(), Vec3{0, 0, 0});
    for (std::size_t i = 0; i < sum.size(); ++i)
      for (int a = 0; a < 3; ++a)
        flow.field[i][a] = count[i] > 0 ? sum[i][a] / count[i] : (n_all > 0 ? all[a] / n_all : 0.0);
  }

  // Per frame interval: mean of (velocity - field) over the region.
  flow.temporal.assign(K, Vec3{0, 0, 0});
  std::vector<double> n(K, 0.0);
  for (std::uint64_t r = 0; r < data.rows(); ++r) {
    if (!use(r)) continue;
    const std::uint64_t s = data.next_row[r];
    const std::size_t k = data.row_frame[r];
    const Vec3 v = velocity(r, s);
    const Vec3 f = flow.spatial(midpoint(data, r, s));
    for (int a = 0; a < 3; ++a) flow.temporal[k][a] += v[a] - f[a];
    n[k] += 1;
  }
  for (std::size_t k = 0; k < K; ++k)
    if (n[k] > 0)
      for (int a = 0; a < 3; ++a) flow.temporal[k][a] /= n[k];
  return flow;
}

}  // namespace granflow::compare
