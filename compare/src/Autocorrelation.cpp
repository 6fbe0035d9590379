#include "granflow/compare/Autocorrelation.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "granflow/schema/Error.hpp"

namespace granflow::compare {

namespace {

constexpr const char* kAxisName[3] = {"x", "y", "z"};
constexpr int kSums = 5;  // S_i, S_f, S_ii, S_ff, S_if

std::string options_file(const Ensemble& e) {
  return e.info().file.empty() ? std::string("(compare options)") : e.info().file;
}

}  // namespace

AutocorrelationSums::AutocorrelationSums(const Ensemble& ensemble, int scale_frames, std::size_t max_lag)
    : ensemble_(&ensemble),
      axes_(ensemble.axes()),
      n_(scale_frames),
      max_lag_(max_lag),
      width_(1 + kSums * axes_.size()),
      sums_(ensemble.blocks().count, width_ * (max_lag + 1)) {}

std::size_t AutocorrelationSums::velocities(const Run& run, bool literal) {
  const Ensemble& e = *ensemble_;
  const std::size_t L = run.length(), n = static_cast<std::size_t>(n_);
  const std::size_t Lq = L > n ? L - n : 0;
  const std::size_t A = axes_.size();
  q_.assign(Lq, 0);
  w_.assign(Lq, 0);
  v_.assign(Lq * A, 0.0);
  for (std::size_t k = 0; k < Lq; ++k) {
    if (!run.present(k) || !run.present(k + n)) continue;
    const std::uint32_t fi = run.frame[k], ff = run.frame[k + n];
    const double span = e.time()[ff] - e.time()[fi];
    Vec3 dx;
    if (literal) {  // the definition: x_{k+n} - x_k - advect(x_k, k, k+n)
      const Vec3 adv = e.flow().advect(run.position[k], fi, ff, e.time());
      for (int a = 0; a < 3; ++a) dx[a] = run.position[k + n][a] - run.position[k][a] - adv[a];
    } else {
      dx = e.displacement(run.position[k], fi, run.position[k + n], ff);
    }
    q_[k] = 1;
    w_[k] = run.start[k];
    for (std::size_t j = 0; j < A; ++j) v_[k * A + j] = dx[axes_[j]] / span;
  }
  return Lq;
}

void AutocorrelationSums::add(const Run& run) {
  const Ensemble& e = *ensemble_;
  runs_ += 1;
  const std::size_t Lq = velocities(run, false);
  longest_ = std::max(longest_, Lq);
  const std::size_t A = axes_.size();
  std::vector<int> start_block(Lq, -1);
  for (std::size_t k = 0; k < Lq; ++k)
    if (w_[k]) start_block[k] = e.block(run, k);
  std::vector<double> out;
  const int spectra = 2 + 4 * static_cast<int>(A);  // W, Q, per axis: WV, WV^2, QV, QV^2
  for (const StartWindow& win : start_windows(start_block, Lq, max_lag_)) {
    const std::size_t Lu = win.hi - win.lo, Lv = win.end - win.lo;
    const std::size_t M = std::min(max_lag_, Lv - 1);
    fft_.prepare(Lu, Lv, M, spectra);
    buf_.resize(std::max(Lu, Lv));
    auto forward_u = [&](int slot, auto value) {
      for (std::size_t k = 0; k < Lu; ++k) buf_[k] = w_[win.lo + k] ? value(win.lo + k) : 0.0;
      fft_.forward(buf_.data(), Lu, slot);
    };
    auto forward_v = [&](int slot, auto value) {
      for (std::size_t k = 0; k < Lv; ++k) buf_[k] = q_[win.lo + k] ? value(win.lo + k) : 0.0;
      fft_.forward(buf_.data(), Lv, slot);
    };
    forward_u(0, [](std::size_t) { return 1.0; });
    forward_v(1, [](std::size_t) { return 1.0; });
    for (std::size_t j = 0; j < A; ++j) {
      const int b = 2 + 4 * static_cast<int>(j);
      auto v = [&](std::size_t k) { return v_[k * A + j]; };
      auto v2 = [&](std::size_t k) { return v_[k * A + j] * v_[k * A + j]; };
      forward_u(b + 0, v);
      forward_u(b + 1, v2);
      forward_v(b + 2, v);
      forward_v(b + 3, v2);
    }
    out.resize(M + 1);
    double* block = sums_.block(win.block);
    auto correlate_into = [&](int u, int v, std::size_t q, bool integer) {
      fft_.clear_product();
      fft_.add_product(u, v, 1.0);
      fft_.inverse_product(out.data(), M + 1);
      for (std::size_t m = 0; m <= M; ++m) block[m * width_ + q] += integer ? std::round(out[m]) : out[m];
    };
    correlate_into(0, 1, 0, true);  // n = corr(w, q)
    for (std::size_t j = 0; j < A; ++j) {
      const int b = 2 + 4 * static_cast<int>(j);
      const std::size_t q = 1 + kSums * j;
      correlate_into(b + 0, 1, q + 0, false);      // S_i  = corr(wv, q)
      correlate_into(0, b + 2, q + 1, false);      // S_f  = corr(w, qv)
      correlate_into(b + 1, 1, q + 2, false);      // S_ii = corr(wv^2, q)
      correlate_into(0, b + 3, q + 3, false);      // S_ff = corr(w, qv^2)
      correlate_into(b + 0, b + 2, q + 4, false);  // S_if = corr(wv, qv)
    }
  }
}

void AutocorrelationSums::add_direct(const Run& run) {
  const Ensemble& e = *ensemble_;
  runs_ += 1;
  const std::size_t Lq = velocities(run, true);
  longest_ = std::max(longest_, Lq);
  const std::size_t A = axes_.size();
  for (std::size_t i = 0; i < Lq; ++i) {
    if (!w_[i]) continue;
    double* block = sums_.block(e.block(run, i));
    for (std::size_t f = i; f < Lq && f - i <= max_lag_; ++f) {
      if (!q_[f]) continue;
      double* s = block + (f - i) * width_;
      s[0] += 1;
      for (std::size_t j = 0; j < A; ++j) {
        const double vi = v_[i * A + j], vf = v_[f * A + j];
        double* sa = s + 1 + kSums * j;
        sa[0] += vi;
        sa[1] += vf;
        sa[2] += vi * vi;
        sa[3] += vf * vf;
        sa[4] += vi * vf;
      }
    }
  }
}

std::size_t autocorrelation_max_lag(const Ensemble& e, const AutocorrelationOptions& o) {
  const std::string where = options_file(e);
  if (o.scale_frames < 1)
    throw InputError(where, "autocorrelation.scale_frames", fmt::format("{}", o.scale_frames),
                     "velocities over at least 1 frame");
  if (!(o.max_drop > 0))
    throw InputError(where, "autocorrelation.max_drop", fmt::format("{}", o.max_drop), "a drop in d > 0");
  if (!(o.fit_until > 0 && o.fit_until < 1))
    throw InputError(where, "autocorrelation.fit_until", fmt::format("{}", o.fit_until),
                     "a correlation in (0, 1) where the exponential fit stops");
  if (o.lags_per_decade < 0)
    throw InputError(where, "autocorrelation.lags_per_decade", fmt::format("{}", o.lags_per_decade),
                     "table rows per decade of lag (0: every lag)");
  if (!e.usable() || e.slots() <= o.scale_frames) return 0;
  const std::size_t window = static_cast<std::size_t>(e.slots() - 1 - o.scale_frames);
  if (!std::isfinite(o.max_drop)) return window;
  const double m = std::floor(o.max_drop / e.drop_per_frame() + 0.5);
  return m > static_cast<double>(window) ? window : static_cast<std::size_t>(m);
}

AutocorrelationResult autocorrelation_result(const AutocorrelationSums& sums,
                                             const AutocorrelationOptions& options) {
  const Ensemble& e = sums.ensemble();
  AutocorrelationResult r;
  r.info = e.info();
  r.scale_frames = sums.scale_frames();
  r.fit_until = options.fit_until;
  r.runs = sums.runs();
  if (!e.usable()) {
    r.available = false;
    r.unavailable_reason = e.info().unusable;
    return r;
  }
  r.scale_tau = sums.scale_frames() * e.frame_interval();
  r.scale_drop = sums.scale_frames() * e.drop_per_frame();
  const std::size_t W = sums.width();
  const std::vector<double> total = sums.sums().total();
  if (sums.longest() == 0 || total[0] == 0) {
    r.available = false;
    r.unavailable_reason = fmt::format(
        "no velocity on a scale of {} frames starts in R_s (runs shorter than {} frames or no start)",
        sums.scale_frames(), sums.scale_frames() + 1);
    return r;
  }
  const std::size_t M = std::min(sums.max_lag(), sums.longest() - 1);
  const double dt = e.frame_interval();
  for (std::size_t m = 0; m <= M; ++m) {
    r.lag.push_back(static_cast<double>(m) * dt);
    r.drop.push_back(static_cast<double>(m) * e.drop_per_frame());
    r.count.push_back(total[m * W]);
  }
  for (std::size_t m : log_spaced_lags(0, M, options.lags_per_decade)) r.table_rows.push_back(m);

  const bool own_v = e.velocity_sums().blocks() > 0;
  const std::size_t width = (M + 1) * W + (own_v ? 2 : 0);
  BlockSums all(e.blocks().count, width);
  for (int b = 0; b < e.blocks().count; ++b) {
    std::copy(sums.sums().block(b), sums.sums().block(b) + (M + 1) * W, all.block(b));
    if (own_v) {
      all.block(b)[(M + 1) * W] = e.velocity_sums().block(b)[0];
      all.block(b)[(M + 1) * W + 1] = e.velocity_sums().block(b)[1];
    }
  }
  const std::vector<int> axes = e.axes();
  const std::size_t A = axes.size();
  // r(m) = (S_if/n - S_i S_f/n^2) / sqrt((S_ii/n - (S_i/n)^2)(S_ff/n - (S_f/n)^2))  (paper V B).
  auto coefficients = [&](const std::vector<double>& s, std::size_t j, std::vector<double>& c) {
    c.assign(M + 1, std::nan(""));
    for (std::size_t m = 0; m <= M; ++m) {
      const double* x = s.data() + m * W;
      const double n = x[0];
      if (n < 2) continue;
      const double* a = x + 1 + kSums * j;
      const double mi = a[0] / n, mf = a[1] / n;
      const double cov = a[4] / n - mi * mf, vi = a[2] / n - mi * mi, vf = a[3] / n - mf * mf;
      if (vi > 0 && vf > 0) c[m] = cov / std::sqrt(vi * vf);
    }
  };
  // Fit ranges from the full data: lags 1..m_end before r first falls below fit_until.
  std::vector<std::size_t> fit_end(A, 0);
  {
    std::vector<double> c;
    for (std::size_t j = 0; j < A; ++j) {
      coefficients(all.total(), j, c);
      std::size_t m = 1;
      while (m <= M && c[m] >= options.fit_until) ++m;
      fit_end[j] = m - 1;
    }
  }
  const std::size_t per_axis = M + 3;
  const Statistic stat = [&](const std::vector<double>& s) {
    std::vector<double> out(A * per_axis, std::nan(""));
    const double V =
        own_v ? (s[(M + 1) * W] > 0 ? s[(M + 1) * W + 1] / s[(M + 1) * W] : std::nan("")) : e.mean_velocity();
    const double dpf = std::abs(V) * dt;
    std::vector<double> c;
    for (std::size_t j = 0; j < A; ++j) {
      double* o = out.data() + j * per_axis;
      coefficients(s, j, c);
      std::copy(c.begin(), c.end(), o);
      // log r = -drop / lambda through the origin: 1/lambda = -sum(d log r) / sum(d^2), d = |V| m dt.
      double sdl = 0, sdd = 0;
      for (std::size_t m = 1; m <= fit_end[j]; ++m) {
        const double d = static_cast<double>(m) * dpf;
        sdl += d * std::log(c[m]);  // NaN when a resample has r <= 0 there: that resample is left out
        sdd += d * d;
      }
      if (fit_end[j] >= 1 && sdl < 0) {
        o[M + 1] = -sdd / sdl;
        o[M + 2] = o[M + 1] / std::abs(V);
      }
    }
    return out;
  };
  const BootstrapResult br = block_bootstrap(all, stat, e.options().bootstrap);
  for (std::size_t j = 0; j < A; ++j) {
    AutocorrelationAxis ax;
    ax.axis = axes[j];
    const std::size_t o = j * per_axis;
    ax.r.assign(br.value.begin() + o, br.value.begin() + o + M + 1);
    ax.r_err.assign(br.error.begin() + o, br.error.begin() + o + M + 1);
    ax.length = {br.value[o + M + 1], br.error[o + M + 1]};
    ax.length_tau = {br.value[o + M + 2], br.error[o + M + 2]};
    ax.fit_lags = fit_end[j];
    ax.fit_to_drop = r.drop[fit_end[j]];
    r.axes.push_back(std::move(ax));
  }
  return r;
}

AutocorrelationResult compute_autocorrelation(const Dataset& data, const MeanFlow& flow,
                                              const EnsembleOptions& ensemble,
                                              const AutocorrelationOptions& options) {
  const Ensemble e(data, flow, ensemble);
  AutocorrelationSums sums(e, options.scale_frames, autocorrelation_max_lag(e, options));
  if (e.usable()) e.for_each_run(data, [&](const Run& run) { sums.add(run); });
  return autocorrelation_result(sums, options);
}

schema::StatsTable to_table(const AutocorrelationResult& acf, const std::string& path) {
  schema::StatsTable t;
  t.path = path;
  t.description = fmt::format(
      "Velocity autocorrelation (product-moment coefficient over the R_s/R_c ensemble of velocity pairs) "
      "versus "
      "lag, velocities on a scale of {} frames, background flow subtracted (paper Figs. 15, 16); errors by "
      "the "
      "block bootstrap named in the attribute bootstrap",
      acf.scale_frames);
  add_ensemble_attributes(t, acf.info);
  t.numbers["scale_frames"] = acf.scale_frames;
  if (!acf.available) {
    t.available = false;
    t.unavailable_reason = acf.unavailable_reason;
    return t;
  }
  t.text["method"] =
      "v_k = (x_{k+n} - x_k - advect(x_k)) / (t_{k+n} - t_k); the six pair sums per lag by FFT correlations "
      "of "
      "each run's sequences; r = (S_if/n - S_i S_f/n^2) / sqrt((S_ii/n - (S_i/n)^2)(S_ff/n - (S_f/n)^2))";
  t.text["fit"] = fmt::format(
      "r = exp(-drop / lambda), least squares on log r through r(0) = 1 over the lags before r first falls "
      "below "
      "{:g}; decay_<axis> = lambda in d of drop, decay_tau_<axis> = lambda / |V| in tau",
      acf.fit_until);
  if (const std::string note = bootstrap_overlap_note(acf.info, acf.lag.back() + acf.scale_tau);
      !note.empty())
    t.text["bootstrap_note"] = note;
  t.text["velocity_scale"] = fmt::format("{} frames ({:.4g} tau, {:.4g} d of drop)", acf.scale_frames,
                                         acf.scale_tau, acf.scale_drop);
  t.numbers["scale_tau"] = acf.scale_tau;
  t.numbers["scale_drop"] = acf.scale_drop;
  t.numbers["fit_until"] = acf.fit_until;
  t.numbers["runs"] = acf.runs;
  auto pick = [&](const std::vector<double>& v) {
    std::vector<double> o;
    for (std::size_t i : acf.table_rows) o.push_back(v[i]);
    return o;
  };
  t.add("lag", "tau", pick(acf.lag));
  t.add("drop", "d", pick(acf.drop));
  t.add("count", "1", pick(acf.count));
  for (const AutocorrelationAxis& ax : acf.axes) {
    const std::string n = kAxisName[ax.axis];
    t.add("c" + n, "1", pick(ax.r));
    t.add("c" + n + "_err", "1", pick(ax.r_err));
    t.numbers["decay_" + n] = ax.length.value;
    t.numbers["decay_" + n + "_err"] = ax.length.error;
    t.numbers["decay_tau_" + n] = ax.length_tau.value;
    t.numbers["decay_tau_" + n + "_err"] = ax.length_tau.error;
    t.numbers["fit_lags_" + n] = static_cast<double>(ax.fit_lags);
    t.numbers["fit_to_drop_" + n] = ax.fit_to_drop;
  }
  return t;
}

}  // namespace granflow::compare
