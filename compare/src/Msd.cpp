#include "granflow/compare/Msd.hpp"

#include <fmt/format.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>

#include "granflow/schema/Error.hpp"

namespace granflow::compare {

namespace {

constexpr const char* kAxisName[3] = {"x", "y", "z"};

std::string options_file(const Ensemble& e) {
  return e.info().file.empty() ? std::string("(compare options)") : e.info().file;
}

// Least squares y = a x + b over the rows `use` with finite y: (a, b), NaN with fewer than two rows.
std::pair<double, double> fit_line(const std::vector<double>& x, const std::vector<double>& y,
                                   const std::vector<std::size_t>& use) {
  Eigen::Matrix2d N = Eigen::Matrix2d::Zero();
  Eigen::Vector2d r = Eigen::Vector2d::Zero();
  int rows = 0;
  for (std::size_t i : use) {
    if (!std::isfinite(y[i])) continue;
    const Eigen::Vector2d g(x[i], 1.0);
    N += g * g.transpose();
    r += g * y[i];
    ++rows;
  }
  if (rows < 2) return {std::nan(""), std::nan("")};
  const Eigen::Vector2d p = N.ldlt().solve(r);
  return {p[0], p[1]};
}

}  // namespace

MsdSums::MsdSums(const Ensemble& ensemble, std::size_t max_lag)
    : ensemble_(&ensemble),
      axes_(ensemble.axes()),
      max_lag_(max_lag),
      width_(1 + 2 * axes_.size()),
      sums_(ensemble.blocks().count, width_ * max_lag) {}

void MsdSums::add(const Run& run) {
  const Ensemble& e = *ensemble_;
  const std::size_t L = run.length();
  runs_ += 1;
  longest_ = std::max(longest_, L);
  std::vector<int> start_block(L, -1);
  for (std::size_t k = 0; k < L; ++k)
    if (run.start[k]) {
      start_block[k] = e.block(run, k);
      starts_ += 1;
    }
  if (max_lag_ == 0) return;
  const MeanFlow& flow = e.flow();
  const bool spatial =
      flow.kind == MeanFlowKind::Spatial && flow.n0 > 0 && flow.n1 > 0 && !flow.field.empty();
  const std::size_t A = axes_.size();
  const int K = spatial ? 8 : 4;     // spectra per axis
  const int base = spatial ? 4 : 2;  // shared spectra: W, P (, PT, PT^2)
  const int spectra = base + K * static_cast<int>(A);
  std::vector<double> T, Y, S, Aq, out;
  for (const StartWindow& w : start_windows(start_block, L, max_lag_)) {
    const std::size_t Lu = w.hi - w.lo, Lv = w.end - w.lo;
    if (Lv < 2) continue;  // no end sample after the starts
    const std::size_t M = std::min(max_lag_, Lv - 1);
    // Per-sample quantities of the window: T (time from the first start), Y = x - C, s = spatial(x).
    const double tref = e.time()[run.frame[w.lo]];
    T.assign(Lv, 0.0);
    Y.assign(Lv * A, 0.0);
    S.assign(Lu * A, 0.0);
    Aq.assign(Lu * A, 0.0);
    for (std::size_t k = 0; k < Lv; ++k) {
      const std::size_t i = w.lo + k;
      if (!run.present(i)) continue;
      T[k] = e.time()[run.frame[i]] - tref;
      const Vec3& C = e.cumulative_background(run.frame[i]);
      for (std::size_t j = 0; j < A; ++j) Y[k * A + j] = run.position[i][axes_[j]] - C[axes_[j]];
    }
    std::vector<double> sbar(A, 0.0), y0(A, 0.0);
    if (spatial) {
      double ns = 0;
      for (std::size_t k = 0; k < Lu; ++k) {
        if (!run.start[w.lo + k]) continue;
        const Vec3 s = flow.spatial(run.position[w.lo + k]);
        for (std::size_t j = 0; j < A; ++j) {
          S[k * A + j] = s[axes_[j]];
          sbar[j] += s[axes_[j]];
        }
        ns += 1;
      }
      for (std::size_t j = 0; j < A; ++j) sbar[j] /= ns;
    }
    // Shift by constants that leave dx unchanged: Y -> Y - s_bar T - y0, s -> s - s_bar (precision).
    for (std::size_t j = 0; j < A; ++j) y0[j] = Y[j];  // k = 0 is the window's first start (T = 0)
    for (std::size_t k = 0; k < Lv; ++k)
      if (run.present(w.lo + k))
        for (std::size_t j = 0; j < A; ++j) Y[k * A + j] -= sbar[j] * T[k] + y0[j];
    for (std::size_t k = 0; k < Lu; ++k)
      if (run.start[w.lo + k])
        for (std::size_t j = 0; j < A; ++j) {
          if (spatial) S[k * A + j] -= sbar[j];
          Aq[k * A + j] = Y[k * A + j] - S[k * A + j] * T[k];
        }

    fft_.prepare(Lu, Lv, M, spectra);
    buf_.resize(std::max(Lu, Lv));
    // Start side (length Lu): weights w_k = [sample k starts a pair].
    auto forward_u = [&](int slot, auto value) {
      for (std::size_t k = 0; k < Lu; ++k) buf_[k] = run.start[w.lo + k] ? value(k) : 0.0;
      fft_.forward(buf_.data(), Lu, slot);
    };
    // End side (length Lv): presence p_k.
    auto forward_v = [&](int slot, auto value) {
      for (std::size_t k = 0; k < Lv; ++k) buf_[k] = run.present(w.lo + k) ? value(k) : 0.0;
      fft_.forward(buf_.data(), Lv, slot);
    };
    forward_u(0, [](std::size_t) { return 1.0; });
    forward_v(1, [](std::size_t) { return 1.0; });
    if (spatial) {
      forward_v(2, [&](std::size_t k) { return T[k]; });
      forward_v(3, [&](std::size_t k) { return T[k] * T[k]; });
    }
    for (std::size_t j = 0; j < A; ++j) {
      const int b = base + K * static_cast<int>(j);
      forward_u(b + 0, [&](std::size_t k) { return Aq[k * A + j]; });
      forward_u(b + 1, [&](std::size_t k) { return Aq[k * A + j] * Aq[k * A + j]; });
      forward_v(b + 2, [&](std::size_t k) { return Y[k * A + j]; });
      forward_v(b + 3, [&](std::size_t k) { return Y[k * A + j] * Y[k * A + j]; });
      if (spatial) {
        forward_u(b + 4, [&](std::size_t k) { return S[k * A + j]; });
        forward_u(b + 5, [&](std::size_t k) { return S[k * A + j] * S[k * A + j]; });
        forward_u(b + 6, [&](std::size_t k) { return S[k * A + j] * Aq[k * A + j]; });
        forward_v(b + 7, [&](std::size_t k) { return Y[k * A + j] * T[k]; });
      }
    }
    out.resize(M + 1);
    double* block = sums_.block(w.block);
    // n = corr(w, p)
    fft_.clear_product();
    fft_.add_product(0, 1, 1.0);
    fft_.inverse_product(out.data(), M + 1);
    for (std::size_t m = 1; m <= M; ++m) block[(m - 1) * width_] += std::round(out[m]);
    for (std::size_t j = 0; j < A; ++j) {
      const int b = base + K * static_cast<int>(j);
      // S1 = corr(w, pY) - corr(wA, p) - corr(ws, pT)
      fft_.clear_product();
      fft_.add_product(0, b + 2, 1.0);
      fft_.add_product(b + 0, 1, -1.0);
      if (spatial) fft_.add_product(b + 4, 2, -1.0);
      fft_.inverse_product(out.data(), M + 1);
      for (std::size_t m = 1; m <= M; ++m) block[(m - 1) * width_ + 1 + 2 * j] += out[m];
      // S2 = corr(w, pY^2) + corr(wA^2, p) + corr(ws^2, pT^2) - 2 corr(wA, pY) - 2 corr(ws, pYT) + 2
      // corr(wsA, pT)
      fft_.clear_product();
      fft_.add_product(0, b + 3, 1.0);
      fft_.add_product(b + 1, 1, 1.0);
      fft_.add_product(b + 0, b + 2, -2.0);
      if (spatial) {
        fft_.add_product(b + 5, 3, 1.0);
        fft_.add_product(b + 4, b + 7, -2.0);
        fft_.add_product(b + 6, 2, 2.0);
      }
      fft_.inverse_product(out.data(), M + 1);
      for (std::size_t m = 1; m <= M; ++m) block[(m - 1) * width_ + 2 + 2 * j] += out[m];
    }
  }
}

void MsdSums::add_direct(const Run& run) {
  const Ensemble& e = *ensemble_;
  const std::size_t L = run.length();
  runs_ += 1;
  longest_ = std::max(longest_, L);
  for (std::size_t i = 0; i < L; ++i) {
    if (!run.start[i]) continue;
    starts_ += 1;
    double* block = sums_.block(e.block(run, i));
    for (std::size_t f = i + 1; f < L && f - i <= max_lag_; ++f) {
      if (!run.present(f)) continue;
      const Vec3 dx = e.displacement(run.position[i], run.frame[i], run.position[f], run.frame[f]);
      double* s = block + (f - i - 1) * width_;
      s[0] += 1;
      for (std::size_t j = 0; j < axes_.size(); ++j) {
        s[1 + 2 * j] += dx[axes_[j]];
        s[2 + 2 * j] += dx[axes_[j]] * dx[axes_[j]];
      }
    }
  }
}

std::size_t msd_max_lag(const Ensemble& e, const MsdOptions& o) {
  const std::string where = options_file(e);
  if (!(o.max_drop > 0))
    throw InputError(where, "msd.max_drop", fmt::format("{}", o.max_drop),
                     "a drop in d > 0 (inf: every lag)");
  if (!(o.fit_from >= 0) || !std::isfinite(o.fit_from))
    throw InputError(where, "msd.fit_from", fmt::format("{}", o.fit_from), "a drop in d >= 0");
  if (!std::isnan(o.fit_to) && !(o.fit_to > o.fit_from))
    throw InputError(
        where, "msd.fit_to", fmt::format("{}", o.fit_to),
        fmt::format("a drop in d above fit_from = {:g}, or unset (the largest lag)", o.fit_from));
  if (!(o.alpha_threshold > 0) || !std::isfinite(o.alpha_threshold))
    throw InputError(where, "msd.alpha_threshold", fmt::format("{}", o.alpha_threshold),
                     "a local exponent > 0");
  if (o.lags_per_decade < 0)
    throw InputError(where, "msd.lags_per_decade", fmt::format("{}", o.lags_per_decade),
                     "table rows per decade of lag (0: every lag)");
  if (!e.usable() || e.slots() < 2) return 0;
  const std::size_t window = static_cast<std::size_t>(e.slots() - 1);
  if (!std::isfinite(o.max_drop)) return window;
  const double m = std::floor(o.max_drop / e.drop_per_frame() + 0.5);
  return std::clamp<std::size_t>(m > static_cast<double>(window) ? window : static_cast<std::size_t>(m), 1,
                                 window);
}

MsdResult msd_result(const MsdSums& sums, const MsdOptions& options) {
  const Ensemble& e = sums.ensemble();
  MsdResult r;
  r.info = e.info();
  r.alpha_threshold = options.alpha_threshold;
  r.runs = sums.runs();
  r.starts = sums.starts();
  if (!e.usable()) {
    r.available = false;
    r.unavailable_reason = e.info().unusable;
    return r;
  }
  const std::size_t W = sums.width();
  const std::size_t M = std::min(sums.max_lag(), sums.longest_run() > 0 ? sums.longest_run() - 1 : 0);
  const std::vector<double> total = sums.sums().total();
  double pairs = 0;
  for (std::size_t m = 1; m <= M; ++m) pairs += total[(m - 1) * W];
  if (M == 0 || pairs == 0) {
    r.available = false;
    r.unavailable_reason = sums.starts() == 0
                               ? "no sample of the continuing region R_c lies in the start region R_s"
                               : "no pair: no run continues past its start";
    return r;
  }
  const double dt = e.frame_interval();
  for (std::size_t m = 1; m <= M; ++m) {
    r.lag.push_back(static_cast<double>(m) * dt);
    r.drop.push_back(static_cast<double>(m) * e.drop_per_frame());
    r.count.push_back(total[(m - 1) * W]);
  }
  for (std::size_t m : log_spaced_lags(1, M, options.lags_per_decade)) r.table_rows.push_back(m - 1);
  const std::size_t R = r.table_rows.size();
  r.fit_from = options.fit_from;
  r.fit_to = std::isnan(options.fit_to) ? r.drop.back() : options.fit_to;
  std::vector<std::size_t> fit;
  for (std::size_t i = 0; i < M; ++i)
    if (r.drop[i] >= r.fit_from * (1 - 1e-12) && r.drop[i] <= r.fit_to * (1 + 1e-12)) fit.push_back(i);
  r.fit_lags = fit.size();

  // Sums of lags 1..M, then V's (count, sum v_x) when V was measured.
  const bool own_v = e.velocity_sums().blocks() > 0;
  const std::size_t width = M * W + (own_v ? 2 : 0);
  BlockSums all(e.blocks().count, width);
  for (int b = 0; b < e.blocks().count; ++b) {
    std::copy(sums.sums().block(b), sums.sums().block(b) + M * W, all.block(b));
    if (own_v) {
      all.block(b)[M * W] = e.velocity_sums().block(b)[0];
      all.block(b)[M * W + 1] = e.velocity_sums().block(b)[1];
    }
  }
  const std::vector<int> axes = e.axes();
  const std::size_t A = axes.size();
  const std::size_t per_axis = M + R + 4;
  const double threshold = options.alpha_threshold;
  const std::vector<double>& t = r.lag;
  const Statistic stat = [&](const std::vector<double>& s) {
    std::vector<double> out(A * per_axis, std::nan(""));
    const double V = own_v ? (s[M * W] > 0 ? s[M * W + 1] / s[M * W] : std::nan("")) : e.mean_velocity();
    std::vector<double> var(M);
    for (std::size_t j = 0; j < A; ++j) {
      double* o = out.data() + j * per_axis;
      // Var(dx) = S2/n - (S1/n)^2, d^2.
      for (std::size_t i = 0; i < M; ++i) {
        const double n = s[i * W], S1 = s[i * W + 1 + 2 * j], S2 = s[i * W + 2 + 2 * j];
        var[i] = n >= 2 ? S2 / n - (S1 / n) * (S1 / n) : std::nan("");
        o[i] = var[i];
      }
      // alpha = dlog Var / dlog t by central differences on the table rows (one-sided at the ends).
      std::vector<double> alpha(R, std::nan(""));
      for (std::size_t q = 0; q < R && R > 1; ++q) {
        const std::size_t lo = r.table_rows[q > 0 ? q - 1 : 0], hi = r.table_rows[q + 1 < R ? q + 1 : R - 1];
        if (var[lo] > 0 && var[hi] > 0) alpha[q] = std::log(var[hi] / var[lo]) / std::log(t[hi] / t[lo]);
        o[M + q] = alpha[q];
      }
      // Var = 2 D t + c over the diffusive lags: D in d^2/tau, D/|V| in d (paper V A, Fig. 14).
      const auto [slope, intercept] = fit_line(t, var, fit);
      o[M + R] = slope / 2;
      o[M + R + 1] = intercept;
      o[M + R + 2] = slope / 2 / std::abs(V);
      // Crossover: the first table lag where alpha < threshold, interpolated in log t; as a drop |V| t.
      for (std::size_t q = 0; q < R; ++q) {
        if (!(alpha[q] < threshold)) continue;
        double tc = t[r.table_rows[q]];
        if (q > 0 && std::isfinite(alpha[q - 1]) && alpha[q - 1] != alpha[q]) {
          const double l0 = std::log(t[r.table_rows[q - 1]]), l1 = std::log(tc);
          tc = std::exp(l0 + (threshold - alpha[q - 1]) / (alpha[q] - alpha[q - 1]) * (l1 - l0));
        }
        o[M + R + 3] = std::abs(V) * tc;
        break;
      }
    }
    return out;
  };
  const BootstrapResult br = block_bootstrap(all, stat, e.options().bootstrap);
  for (std::size_t j = 0; j < A; ++j) {
    MsdAxis ax;
    ax.axis = axes[j];
    const std::size_t o = j * per_axis;
    ax.var.assign(br.value.begin() + o, br.value.begin() + o + M);
    ax.var_err.assign(br.error.begin() + o, br.error.begin() + o + M);
    ax.alpha.assign(br.value.begin() + o + M, br.value.begin() + o + M + R);
    ax.alpha_err.assign(br.error.begin() + o + M, br.error.begin() + o + M + R);
    ax.diffusion = {br.value[o + M + R], br.error[o + M + R]};
    ax.offset = {br.value[o + M + R + 1], br.error[o + M + R + 1]};
    ax.diffusion_per_drop = {br.value[o + M + R + 2], br.error[o + M + R + 2]};
    ax.crossover_drop = {br.value[o + M + R + 3], br.error[o + M + R + 3]};
    r.axes.push_back(std::move(ax));
  }
  return r;
}

MsdResult compute_msd(const Dataset& data, const MeanFlow& flow, const EnsembleOptions& ensemble,
                      const MsdOptions& options) {
  const Ensemble e(data, flow, ensemble);
  MsdSums sums(e, msd_max_lag(e, options));
  if (e.usable()) e.for_each_run(data, [&](const Run& run) { sums.add(run); });
  return msd_result(sums, options);
}

schema::StatsTable to_table(const MsdResult& msd, const std::string& path) {
  schema::StatsTable t;
  t.path = path;
  t.description =
      "Mean squared displacement Var(dx) versus lag over the R_s/R_c pair ensemble, background flow "
      "subtracted "
      "(paper Fig. 13), with the diffusion constants of the fit Var = 2 D t + c; errors by the block "
      "bootstrap named in the attribute bootstrap";
  add_ensemble_attributes(t, msd.info);
  if (!msd.available) {
    t.available = false;
    t.unavailable_reason = msd.unavailable_reason;
    return t;
  }
  t.text["method"] =
      "sums n, sum dx, sum dx^2 per lag by FFT correlations of each run's sequences (O(L log L) per run); "
      "Var = sum dx^2 / n - (sum dx / n)^2";
  t.text["fit"] = fmt::format(
      "least squares Var = 2 D t + c over the {} lags with drop in [{:g}, {:g}] d: D_<axis> = D in d^2/tau, "
      "offset_<axis> = c in d^2, D_per_drop_<axis> = D/|V| in d; alpha = dlog Var / dlog t between "
      "neighbouring "
      "rows; crossover_drop = first drop where alpha < {:g}",
      msd.fit_lags, msd.fit_from, msd.fit_to, msd.alpha_threshold);
  if (const std::string note = bootstrap_overlap_note(msd.info, msd.lag.back()); !note.empty())
    t.text["bootstrap_note"] = note;
  t.numbers["fit_from"] = msd.fit_from;
  t.numbers["fit_to"] = msd.fit_to;
  t.numbers["fit_lags"] = static_cast<double>(msd.fit_lags);
  t.numbers["alpha_threshold"] = msd.alpha_threshold;
  t.numbers["runs"] = msd.runs;
  t.numbers["starts"] = msd.starts;
  t.numbers["max_lag"] = msd.lag.empty() ? 0 : msd.lag.back();
  auto pick = [&](const std::vector<double>& v) {
    std::vector<double> o;
    for (std::size_t i : msd.table_rows) o.push_back(v[i]);
    return o;
  };
  t.add("lag", "tau", pick(msd.lag));
  t.add("drop", "d", pick(msd.drop));
  t.add("count", "1", pick(msd.count));
  for (const MsdAxis& ax : msd.axes) {
    const std::string n = kAxisName[ax.axis];
    t.add("var_" + n, "d^2", pick(ax.var));
    t.add("var_" + n + "_err", "d^2", pick(ax.var_err));
    t.add("alpha_" + n, "1", ax.alpha);
    t.add("alpha_" + n + "_err", "1", ax.alpha_err);
    t.numbers["D_" + n] = ax.diffusion.value;
    t.numbers["D_" + n + "_err"] = ax.diffusion.error;
    t.numbers["offset_" + n] = ax.offset.value;
    t.numbers["offset_" + n + "_err"] = ax.offset.error;
    t.numbers["D_per_drop_" + n] = ax.diffusion_per_drop.value;
    t.numbers["D_per_drop_" + n + "_err"] = ax.diffusion_per_drop.error;
    t.numbers["crossover_drop_" + n] = ax.crossover_drop.value;
    t.numbers["crossover_drop_" + n + "_err"] = ax.crossover_drop.error;
  }
  return t;
}

}  // namespace granflow::compare
