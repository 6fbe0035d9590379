#include "granflow/compare/Layers.hpp"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>

#include "granflow/schema/Error.hpp"

namespace granflow::compare {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
// A layer is resolved when its peak contrast exceeds this many bootstrap errors (3 sigma: a flat n(y) passes
// at 0.13 % per candidate peak).
constexpr double kResolved = 3.0;

struct Gaussian {
  double A = kNaN, mu = kNaN, s = kNaN, c = 0;
  bool ok = false;
};

// Least-squares fit of n(y) = A exp(-(y - mu)^2 / (2 s^2)) (+ c) to the points (y_j, n_j) (paper III B:
// "Gaussians were locally fitted to the peaks in the number density"). Start: the log-parabola
// ln n = a + b y + c2 y^2 fitted with weights n_j (var(ln n) ~ 1/n for counts), mu = -b / (2 c2),
// s^2 = -1 / (2 c2); then Levenberg-Marquardt on the unweighted squared residuals. A result whose mu leaves
// the points' span, or with s <= 0 or A <= 0, is a failed fit.
Gaussian fit_gaussian(const std::vector<double>& y, const std::vector<double>& n, bool baseline) {
  Gaussian g;
  const int P = baseline ? 4 : 3;
  std::vector<double> ys, ns;
  for (std::size_t j = 0; j < y.size(); ++j)
    if (std::isfinite(n[j])) {
      ys.push_back(y[j]);
      ns.push_back(n[j]);
    }
  const int N = static_cast<int>(ys.size());
  if (N < P + 1) return g;
  const double y0 = ys[N / 2];  // centred abscissa for conditioning
  const double ymin = *std::min_element(ys.begin(), ys.end()), ymax = *std::max_element(ys.begin(), ys.end());
  const double nmax = *std::max_element(ns.begin(), ns.end());
  const double nmin = *std::min_element(ns.begin(), ns.end());
  if (!(nmax > 0)) return g;

  // Start from the log-parabola of n - c0 (c0 = 0, or half the window minimum with a baseline).
  const double c0 = baseline ? 0.5 * std::max(nmin, 0.0) : 0.0;
  Eigen::Matrix3d M = Eigen::Matrix3d::Zero();
  Eigen::Vector3d v = Eigen::Vector3d::Zero();
  int positive = 0;
  for (int j = 0; j < N; ++j) {
    const double z = ns[j] - c0;
    if (!(z > 0)) continue;
    ++positive;
    const double u = ys[j] - y0;
    const Eigen::Vector3d f(1, u, u * u);
    M += z * f * f.transpose();
    v += z * std::log(z) * f;
  }
  double A = nmax - c0, mu = ys[std::max_element(ns.begin(), ns.end()) - ns.begin()] - y0,
         s = 0.25 * (ymax - ymin);
  if (positive >= 3) {
    const Eigen::Vector3d q = M.ldlt().solve(v);
    if (q(2) < 0) {
      const double m = -q(1) / (2 * q(2));
      if (m > ymin - y0 && m < ymax - y0) {
        mu = m;
        s = std::sqrt(-1 / (2 * q(2)));
        A = std::exp(q(0) - q(1) * q(1) / (4 * q(2)));
      }
    }
  }
  Eigen::Vector4d p(A, mu, s, c0);
  auto cost_of = [&](const Eigen::Vector4d& q) {
    double cost = 0;
    for (int j = 0; j < N; ++j) {
      const double u = ys[j] - y0 - q(1);
      const double r = q(0) * std::exp(-u * u / (2 * q(2) * q(2))) + (baseline ? q(3) : 0.0) - ns[j];
      cost += r * r;
    }
    return cost;
  };
  double cost = cost_of(p), lambda = 1e-3;
  bool converged = false;
  for (int it = 0; it < 200 && !converged; ++it) {
    Eigen::Matrix4d JtJ = Eigen::Matrix4d::Zero();
    Eigen::Vector4d Jtr = Eigen::Vector4d::Zero();
    for (int j = 0; j < N; ++j) {
      const double u = ys[j] - y0 - p(1);
      const double e = std::exp(-u * u / (2 * p(2) * p(2)));
      const double r = p(0) * e + (baseline ? p(3) : 0.0) - ns[j];
      // d/dA, d/dmu, d/ds, d/dc of the model
      const Eigen::Vector4d J(e, p(0) * e * u / (p(2) * p(2)), p(0) * e * u * u / (p(2) * p(2) * p(2)),
                              baseline ? 1.0 : 0.0);
      JtJ += J * J.transpose();
      Jtr += J * r;
    }
    if (!baseline) JtJ(3, 3) = 1;  // c fixed at 0
    bool improved = false;
    for (int tries = 0; tries < 30 && !improved; ++tries) {
      Eigen::Matrix4d H = JtJ;
      for (int k = 0; k < 4; ++k) H(k, k) *= 1 + lambda;
      Eigen::Vector4d step = -H.ldlt().solve(Jtr);
      if (!baseline) step(3) = 0;
      const Eigen::Vector4d q = p + step;
      const double c = q(2) > 0 ? cost_of(q) : std::numeric_limits<double>::infinity();
      if (c < cost) {
        const double drop = cost - c;
        p = q;
        lambda = std::max(lambda / 3, 1e-12);
        improved = true;
        converged = drop <= 1e-14 * cost;
        cost = c;
      } else {
        lambda *= 4;
      }
    }
    if (!improved) break;
  }
  g.A = p(0);
  g.mu = p(1) + y0;
  g.s = std::abs(p(2));
  g.c = baseline ? p(3) : 0.0;
  g.ok = std::isfinite(g.mu) && g.mu > ymin && g.mu < ymax && g.s > 0 && g.A > 0;
  return g;
}

// Bins whose centre lies within +-window of y.
std::pair<int, int> window_bins(const std::vector<double>& centre, double y, double window) {
  int lo = -1, hi = -2;
  for (int i = 0; i < static_cast<int>(centre.size()); ++i)
    if (std::abs(centre[i] - y) <= window + 1e-12) {
      if (lo < 0) lo = i;
      hi = i;
    }
  return {lo, hi};
}

Gaussian fit_bins(const std::vector<double>& centre, const std::vector<double>& n, std::pair<int, int> w,
                  bool baseline) {
  if (w.first < 0) return {};
  std::vector<double> y(centre.begin() + w.first, centre.begin() + w.second + 1);
  std::vector<double> v(n.begin() + w.first, n.begin() + w.second + 1);
  return fit_gaussian(y, v, baseline);
}

}  // namespace

std::vector<Layer> LayerFit::as_layers() const {
  std::vector<Layer> out;
  for (const FittedLayer& l : layers) out.push_back(l.layer);
  return out;
}

LayerFit fit_layers(const DensityProfile& density, const LayerFitOptions& options) {
  const std::string file = "layer fit";
  if (options.guesses.empty() && options.count < 1)
    throw InputError(file, "layers.count", std::to_string(options.count), "at least 1 layer");
  for (double g : options.guesses)
    if (!std::isfinite(g))
      throw InputError(file, "layers.guesses", fmt::format("{}", g), "finite positions in d");
  auto positive = [&](const char* field, double v) {
    if (!(std::isfinite(v) && v > 0)) throw InputError(file, field, fmt::format("{}", v), "a length > 0 d");
  };
  positive("layers.window", options.window);
  positive("layers.min_separation", options.min_separation);
  positive("layers.half_width", options.half_width);
  if (std::isinf(options.search_from))
    throw InputError(file, "layers.search_from", fmt::format("{}", options.search_from),
                     "a finite position in d, or NaN for automatic");

  LayerFit out;
  out.baseline = options.baseline;
  if (!density.available) {
    out.available = false;
    out.unavailable_reason = density.unavailable_reason;
    return out;
  }
  const std::vector<double>& y = density.centre;
  const std::vector<double>& n = density.value;
  const int nb = static_cast<int>(y.size());

  std::vector<double> peaks = options.guesses;
  if (peaks.empty()) {
    // Smoothed profile (Gaussian kernel, sigma 0.04 d: a few 0.02 d bins; none for coarser bins) and its
    // error (the bins' bootstrap errors combined as if independent).
    const double sk = 0.04;
    std::vector<double> sm(nb, kNaN), se(nb, kNaN);
    for (int i = 0; i < nb; ++i) {
      double sw = 0, sv = 0, s2 = 0;
      for (int j = 0; j < nb; ++j) {
        const double d = (y[j] - y[i]) / sk;
        if (std::abs(d) > 3 || !std::isfinite(n[j])) continue;
        const double w = std::exp(-0.5 * d * d);
        sw += w;
        sv += w * n[j];
        s2 += w * w * density.error[j] * density.error[j];
      }
      if (sw > 0) {
        sm[i] = sv / sw;
        se[i] = std::sqrt(s2) / sw;
      }
    }
    const double from = std::isfinite(options.search_from) ? options.search_from
                        : std::isfinite(density.frozen_y)  ? density.frozen_y + 0.5
                                                           : density.range.lo;
    const double half = 0.5 * options.min_separation;
    // A peak: the highest smoothed value within +-min_separation/2 (the first of equal values) that rises
    // above the lowest smoothed value on each side within +-min_separation by more than 5 % and by more than
    // 4 standard errors of the difference (noise maxima of a featureless profile do not qualify).
    for (int i = 0; i < nb && static_cast<int>(peaks.size()) < options.count; ++i) {
      if (!(y[i] > from) || !(sm[i] > 0)) continue;
      bool is_max = true;
      int left = -1, right = -1;  // lowest bins on either side
      for (int j = 0; j < nb && is_max; ++j) {
        const double d = y[j] - y[i];
        if (j == i || !std::isfinite(sm[j]) || std::abs(d) > options.min_separation + 1e-12) continue;
        int& side = d < 0 ? left : right;
        if (side < 0 || sm[j] < sm[side]) side = j;
        if (std::abs(d) <= half + 1e-12 && (sm[j] > sm[i] || (sm[j] == sm[i] && j < i))) is_max = false;
      }
      auto significant = [&](int j) {
        if (j < 0) return false;
        const double drop = sm[i] - sm[j];
        const double err = std::sqrt(se[i] * se[i] + se[j] * se[j]);
        return drop > 0.05 * sm[i] && (!std::isfinite(err) || drop > 4 * err);
      };
      if (is_max && significant(left) && significant(right)) peaks.push_back(y[i]);
    }
    if (static_cast<int>(peaks.size()) < options.count)
      out.note =
          fmt::format("found {} of the {} layers asked for: n(y) has no further peak beyond y = {:.3g} d",
                      peaks.size(), options.count, from);
  }

  // Windows: centred on the guess, then once more on the first fit's mu (kept for all resamples).
  std::vector<std::pair<int, int>> windows;
  std::vector<double> kept;
  for (double g : peaks) {
    auto w = window_bins(y, g, options.window);
    const Gaussian first = fit_bins(y, n, w, options.baseline);
    if (first.ok && std::abs(first.mu - g) < options.window) w = window_bins(y, first.mu, options.window);
    windows.push_back(w);
    kept.push_back(g);
  }
  const std::size_t L = windows.size();
  const bool baseline = options.baseline;
  // Peak contrast, the test that a layer stands above the noise: the mean n(y) over the bins within
  // window / 2 of the window's centre (the core) minus the mean over the ring window < |y - centre| <= ring,
  // ring = min(2 window, 0.8 min_separation) (both sides; short of a neighbour at the closest separation
  // allowed). A Gaussian layer of s = 0.1 d in the default 0.2 d window has a contrast of about 0.83 A; a
  // flat n(y) 0 on average. A layer is resolved when contrast > kResolved x its bootstrap error.
  const double ring = std::min(2 * options.window, 0.8 * options.min_separation);
  std::vector<std::vector<int>> core(L), shoulder(L);
  for (std::size_t l = 0; l < L; ++l) {
    if (windows[l].first < 0) continue;
    const double c = 0.5 * (y[windows[l].first] + y[windows[l].second]);
    for (int i = 0; i < nb; ++i) {
      const double u = std::abs(y[i] - c);
      if (u <= 0.5 * options.window + 1e-12)
        core[l].push_back(i);
      else if (u > options.window + 1e-12 && u <= ring + 1e-12)
        shoulder[l].push_back(i);
    }
  }
  auto mean_of = [](const std::vector<double>& d, const std::vector<int>& bins) {
    double sum = 0;
    int k = 0;
    for (int i : bins)
      if (std::isfinite(d[i])) {
        sum += d[i];
        ++k;
      }
    return k > 0 ? sum / k : kNaN;
  };
  // Statistic: the density of the (resampled) sums, refitted in every window. Outputs per layer
  // [5 l .. 5 l + 4] = mu, s, A, c, contrast; [5 L] = mean separation (mu_L - mu_1) / (L - 1).
  auto statistic = [&](const std::vector<double>& s) {
    const std::vector<double> d = density_from_sums(density, s);
    std::vector<double> res(5 * L + 1, kNaN);
    for (std::size_t l = 0; l < L; ++l) {
      res[5 * l + 4] = mean_of(d, core[l]) - mean_of(d, shoulder[l]);
      const Gaussian g = fit_bins(y, d, windows[l], baseline);
      if (!g.ok) continue;
      res[5 * l] = g.mu;
      res[5 * l + 1] = g.s;
      res[5 * l + 2] = g.A;
      res[5 * l + 3] = g.c;
    }
    if (L >= 2) res[5 * L] = (res[5 * (L - 1)] - res[0]) / static_cast<double>(L - 1);
    return res;
  };
  const BootstrapResult r = density_bootstrap(density, statistic);
  int number = 0;
  std::vector<std::string> unresolved;
  for (std::size_t l = 0; l < L; ++l) {
    const Estimate contrast{r.value[5 * l + 4], r.error[5 * l + 4]};
    if (!(contrast.value > kResolved * contrast.error)) {
      unresolved.push_back(fmt::format("y = {:.3g} d: peak contrast {:.3g} +- {:.2g} / d^3", kept[l],
                                       contrast.value, contrast.error));
      continue;
    }
    if (!std::isfinite(r.value[5 * l])) {
      if (!out.note.empty()) out.note += "; ";
      out.note += fmt::format("the Gaussian fit near y = {:.3g} d failed", kept[l]);
      continue;
    }
    FittedLayer f;
    f.layer = {++number, r.value[5 * l], options.half_width};
    f.centre = {r.value[5 * l], r.error[5 * l]};
    f.width = {r.value[5 * l + 1], r.error[5 * l + 1]};
    f.amplitude = {r.value[5 * l + 2], r.error[5 * l + 2]};
    f.baseline = baseline ? Estimate{r.value[5 * l + 3], r.error[5 * l + 3]} : Estimate{0, 0};
    f.contrast = contrast;
    f.window = {y[windows[l].first], y[windows[l].second]};
    out.layers.push_back(f);
  }
  const std::string criterion = fmt::format(
      "a layer is resolved when its peak contrast (mean n(y) within +-{:g} d of the peak minus the mean over "
      "{:g} < |y - peak| <= {:g} d) exceeds {:g} times its bootstrap error",
      0.5 * options.window, options.window, ring, kResolved);
  if (!unresolved.empty()) {
    if (!out.note.empty()) out.note += "; ";
    out.note += fmt::format("not resolved above the noise: {}", fmt::join(unresolved, ", "));
  }
  if (out.layers.empty()) {
    out.available = false;
    out.unavailable_reason =
        L == 0 ? fmt::format("no layer resolved: {}", out.note.empty() ? "n(y) has no peak" : out.note)
               : fmt::format("no layer resolved: {} ({})", out.note, criterion);
  }
  if (out.layers.size() >= 2) {
    if (out.layers.size() == L) {
      out.separation = {r.value[5 * L], r.error[5 * L]};
    } else {  // a failed or unresolved layer in between: the separation of the fitted ones, without error
      out.separation = {(out.layers.back().centre.value - out.layers.front().centre.value) /
                            static_cast<double>(out.layers.size() - 1),
                        kNaN};
    }
  } else {
    out.separation = {kNaN, kNaN};
  }
  out.criterion = criterion;
  out.method = fmt::format(
      "Gaussian{} fitted by least squares to n(y) over +-{:g} d around each peak ({} in bins of {:g} d), "
      "refitted in every resample of the {}",
      baseline ? " + constant" : "", options.window, options.guesses.empty() ? "peaks found" : "peaks given",
      density.bin, density.method);
  return out;
}

schema::StatsTable to_table(const LayerFit& fit, const std::string& path) {
  schema::StatsTable t;
  t.path = path;
  t.description =
      "layer positions: Gaussians fitted locally to the peaks of the number density n(y) beyond the wall "
      "peak "
      "(paper III B); two-way (time blocks x strips) bootstrap errors, a layer kept only when resolved above "
      "the noise (criterion)";
  if (!fit.available) {
    t.available = false;
    t.unavailable_reason = fit.unavailable_reason;
    return t;
  }
  std::vector<double> num, y, ye, w, we, a, ae, c, ce, hw, k, ke;
  const bool baseline = fit.baseline;
  for (const FittedLayer& l : fit.layers) {
    num.push_back(l.layer.number);
    y.push_back(l.centre.value);
    ye.push_back(l.centre.error);
    w.push_back(l.width.value);
    we.push_back(l.width.error);
    a.push_back(l.amplitude.value);
    ae.push_back(l.amplitude.error);
    c.push_back(l.baseline.value);
    ce.push_back(l.baseline.error);
    hw.push_back(l.layer.half_width);
    k.push_back(l.contrast.value);
    ke.push_back(l.contrast.error);
  }
  t.columns.push_back({"layer", "1", num});
  t.columns.push_back({"y", "d", y});
  t.columns.push_back({"y_err", "d", ye});
  t.columns.push_back({"width", "d", w});
  t.columns.push_back({"width_err", "d", we});
  t.columns.push_back({"amplitude", "1/d^3", a});
  t.columns.push_back({"amplitude_err", "1/d^3", ae});
  if (baseline) {
    t.columns.push_back({"baseline", "1/d^3", c});
    t.columns.push_back({"baseline_err", "1/d^3", ce});
  }
  t.columns.push_back({"half_width", "d", hw});
  t.columns.push_back({"contrast", "1/d^3", k});
  t.columns.push_back({"contrast_err", "1/d^3", ke});
  t.numbers["separation"] = fit.separation.value;
  t.numbers["separation_err"] = fit.separation.error;
  t.text["method"] = fit.method;
  t.text["criterion"] = fit.criterion;
  if (!fit.note.empty()) t.text["note"] = fit.note;
  return t;
}

}  // namespace granflow::compare
