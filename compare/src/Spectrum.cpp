#include "granflow/compare/Spectrum.hpp"

#include <fftw3.h>
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <complex>
#include <mutex>

#include "granflow/schema/Error.hpp"

namespace granflow::compare {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr const char* kAxis = "xyz";

void add_column(schema::StatsTable& t, std::string name, std::string unit, std::vector<double> values) {
  t.columns.push_back({std::move(name), std::move(unit), std::move(values)});
}

// FFTW's planner is not thread-safe: plans are made and destroyed under one lock.
std::mutex& planner_mutex() {
  static std::mutex m;
  return m;
}

// Unnormalised real-to-complex DFT of length n (FFTW r2c, FFTW_ESTIMATE: the input is not overwritten):
//   V_k = sum_{j=0}^{n-1} v_j exp(-2 pi i k j / n),  k = 0..n/2.
class RealDft {
 public:
  explicit RealDft(std::size_t n) : n_(n) {
    std::lock_guard<std::mutex> lock(planner_mutex());
    in_ = fftw_alloc_real(n);
    out_ = fftw_alloc_complex(n / 2 + 1);
    plan_ = fftw_plan_dft_r2c_1d(static_cast<int>(n), in_, out_, FFTW_ESTIMATE);
  }
  ~RealDft() {
    std::lock_guard<std::mutex> lock(planner_mutex());
    fftw_destroy_plan(plan_);
    fftw_free(in_);
    fftw_free(out_);
  }
  RealDft(const RealDft&) = delete;
  RealDft& operator=(const RealDft&) = delete;

  // |V_k| for k = 0..n/2 of v[0..n).
  std::vector<double> magnitudes(const double* v) {
    std::copy(v, v + n_, in_);
    fftw_execute(plan_);
    std::vector<double> m(n_ / 2 + 1);
    for (std::size_t k = 0; k < m.size(); ++k) m[k] = std::hypot(out_[k][0], out_[k][1]);
    return m;
  }

 private:
  std::size_t n_;
  double* in_ = nullptr;
  fftw_complex* out_ = nullptr;
  fftw_plan plan_ = nullptr;
};

// Modes of a series of n points at spacing dt whose frequency j / (n dt) lies in [lo, hi] (1/tau), without
// mode 0 (the mean) and above n/2; {1, 0} when none.
std::array<int, 2> band_modes(double lo, double hi, std::size_t n, double dt) {
  const double T = static_cast<double>(n) * dt;
  int a = static_cast<int>(std::ceil(lo * T - 1e-9));
  int b = static_cast<int>(std::floor(hi * T + 1e-9));
  a = std::max(a, 1);
  b = std::min(b, static_cast<int>(n / 2));
  if (a > b) return {1, 0};
  return {a, b};
}

double band_mean(const std::vector<double>& m, const std::array<int, 2>& band) {
  if (band[0] > band[1]) return kNaN;
  double s = 0;
  for (int j = band[0]; j <= band[1]; ++j) s += m[static_cast<std::size_t>(j)];
  return s / (band[1] - band[0] + 1);
}

void check_options(const BackgroundSeries& s, const SpectrumOptions& o) {
  auto bad = [&](const char* field, const std::string& value, const char* allowed) {
    throw InputError(s.source, fmt::format("spectrum.{}", field), value, allowed);
  };
  if (o.modes < 0) bad("modes", fmt::format("{}", o.modes), "an integer >= 0 (paper: 400)");
  if (o.segments < 2) bad("segments", fmt::format("{}", o.segments), "an integer >= 2 (default 8)");
  if (std::isnan(o.t0) || std::isnan(o.t1) || o.t0 > o.t1)
    bad("t0, t1", fmt::format("{:g}, {:g}", o.t0, o.t1), "t0 <= t1 (tau)");
  if (!(o.band_lo >= 0) || !(o.band_hi >= o.band_lo) || !std::isfinite(o.band_hi))
    bad("wave band", fmt::format("{:g} .. {:g} 1/tau", o.band_lo, o.band_hi), "finite 0 <= lo <= hi (1/tau)");
  if (!(o.noise_lo >= 0) || !(o.noise_hi >= o.noise_lo) || !std::isfinite(o.noise_hi))
    bad("reference band", fmt::format("{:g} .. {:g} 1/tau", o.noise_lo, o.noise_hi),
        "finite 0 <= lo <= hi (1/tau)");
  if (!(o.spacing_tolerance > 0 && o.spacing_tolerance < 1))
    bad("spacing_tolerance", fmt::format("{:g}", o.spacing_tolerance), "a fraction in (0, 1)");
  if (!(o.max_filled_fraction >= 0 && o.max_filled_fraction < 1))
    bad("max_filled_fraction", fmt::format("{:g}", o.max_filled_fraction), "a fraction in [0, 1)");
  if (o.bootstrap.resamples < 0)
    bad("bootstrap.resamples", fmt::format("{}", o.bootstrap.resamples), "an integer >= 0");
  if (s.time.size() != s.dt.size() || s.time.size() != s.velocity.size())
    throw InputError(
        s.source, "background series",
        fmt::format("{} times, {} intervals, {} velocities", s.time.size(), s.dt.size(), s.velocity.size()),
        "one time, interval and velocity per frame interval");
}

}  // namespace

std::vector<double> dft_magnitudes(const std::vector<double>& v, int modes) {
  if (modes < 0) throw InputError("", "dft modes", fmt::format("{}", modes), "an integer >= 0");
  for (std::size_t i = 0; i < v.size(); ++i)
    if (!std::isfinite(v[i]))
      throw InputError("", "dft series", fmt::format("value {} is {}", i, v[i]), "finite values");
  if (v.empty()) return {};
  RealDft dft(v.size());
  std::vector<double> m = dft.magnitudes(v.data());
  m.resize(std::min(m.size(), static_cast<std::size_t>(modes) + 1));
  return m;
}

Spectrum velocity_spectrum(const BackgroundSeries& series, const SpectrumOptions& options) {
  check_options(series, options);
  Spectrum sp;
  sp.label = series.label;
  sp.layer = series.layer;
  sp.options = options;
  sp.measured = series.measured;
  sp.axis_reason = series.axis_reason;
  for (int a = 0; a < 3; ++a) {
    sp.band_ratio[a] = {kNaN, kNaN};
    sp.band_ratio_full[a] = kNaN;
  }
  auto unavailable = [&](std::string why) {
    sp.available = false;
    sp.unavailable_reason = std::move(why);
    return sp;
  };
  if (!series.available) return unavailable(series.unavailable_reason);

  // Intervals inside the window (contiguous: the series is in time order).
  std::vector<std::size_t> idx;
  for (std::size_t k = 0; k < series.time.size(); ++k)
    if (series.time[k] - 0.5 * series.dt[k] >= options.t0 &&
        series.time[k] + 0.5 * series.dt[k] <= options.t1)
      idx.push_back(k);
  const std::size_t N = idx.size();
  const std::size_t S = static_cast<std::size_t>(options.segments);
  if (N < 2 * S)
    return unavailable(
        fmt::format("{}: {} frame intervals in the window [{:g}, {:g}] tau, too few for a spectrum "
                    "of {} segments of at least 2 points",
                    series.label, N, options.t0, options.t1, S));

  // Uniform spacing: every interval's duration and every step between midpoints equal the median.
  std::vector<double> d(N);
  for (std::size_t i = 0; i < N; ++i) d[i] = series.dt[idx[i]];
  std::nth_element(d.begin(), d.begin() + N / 2, d.end());
  const double dt = d[N / 2];
  const double tol = options.spacing_tolerance * dt;
  // Durations first (a missing frame shows as one long interval, named by its two frames), then the steps
  // between midpoints (a series assembled with a gap between intervals).
  for (std::size_t i = 0; i < N; ++i) {
    const std::size_t k = idx[i];
    const double start = series.time[k] - 0.5 * series.dt[k];
    if (!(std::abs(series.dt[k] - dt) <= tol))
      return unavailable(fmt::format(
          "{}: the frame interval from t = {:.8g} to {:.8g} tau lasts {:.6g} tau, not the median {:.6g} tau "
          "(a "
          "gap or a missing frame); a DFT needs uniformly spaced frames: choose a window without it",
          series.label, start, start + series.dt[k], series.dt[k], dt));
  }
  for (std::size_t i = 0; i + 1 < N; ++i) {
    const std::size_t k = idx[i], l = idx[i + 1];
    if (!(std::abs(series.time[l] - series.time[k] - dt) <= tol))
      return unavailable(
          fmt::format("{}: the series jumps from t = {:.8g} to {:.8g} tau, a step of {:.6g} tau, not the "
                      "median {:.6g} tau "
                      "(a gap); a DFT needs uniformly spaced frames: choose a window without it",
                      series.label, series.time[k], series.time[l], series.time[l] - series.time[k], dt));
  }
  sp.n = N;
  sp.dt = dt;
  sp.t_start = series.time[idx[0]] - 0.5 * dt;

  // Empty intervals (NaN in a measured component): linear interpolation, nearest value at the ends.
  std::vector<char> empty(N, 0);
  int run = 0;
  for (std::size_t i = 0; i < N; ++i) {
    bool e = false;
    for (int a = 0; a < 3; ++a)
      if (series.measured[a] && !std::isfinite(series.velocity[idx[i]][a])) e = true;
    empty[i] = e;
    if (e) {
      ++sp.filled;
      sp.longest_fill = std::max(sp.longest_fill, ++run);
    } else {
      run = 0;
    }
  }
  if (sp.filled == static_cast<int>(N) ||
      static_cast<double>(sp.filled) > options.max_filled_fraction * static_cast<double>(N))
    return unavailable(
        fmt::format("{}: {} of {} frame intervals have no particle in the region (longest run {}), more than "
                    "the {:g} % that "
                    "linear interpolation may fill (spectrum.max_filled_fraction)",
                    series.label, sp.filled, N, sp.longest_fill, 100 * options.max_filled_fraction));
  std::array<std::vector<double>, 3> v;
  for (int a = 0; a < 3; ++a) {
    if (!series.measured[a]) continue;
    v[a].resize(N);
    for (std::size_t i = 0; i < N; ++i) v[a][i] = series.velocity[idx[i]][a];
    std::ptrdiff_t last = -1;  // last valid index
    for (std::size_t i = 0; i <= N; ++i) {
      if (i < N && empty[i]) continue;
      // Fill (last, i): between two valid points, or at the ends with the nearest one.
      for (std::size_t j = static_cast<std::size_t>(last + 1); j < i; ++j) {
        if (last < 0)
          v[a][j] = v[a][i];
        else if (i == N)
          v[a][j] = v[a][static_cast<std::size_t>(last)];
        else {
          const double f = static_cast<double>(j - last) / static_cast<double>(i - last);
          v[a][j] =
              v[a][static_cast<std::size_t>(last)] + f * (v[a][i] - v[a][static_cast<std::size_t>(last)]);
        }
      }
      last = static_cast<std::ptrdiff_t>(i);
    }
  }

  // Full-length DFT: k = 0..K, f_k = k / (N dt), period N dt / k.
  const std::size_t K = std::min(static_cast<std::size_t>(options.modes), N / 2);
  const double T = static_cast<double>(N) * dt;
  for (std::size_t k = 0; k <= K; ++k) {
    sp.mode.push_back(static_cast<double>(k));
    sp.frequency.push_back(static_cast<double>(k) / T);
    sp.period.push_back(k == 0 ? std::numeric_limits<double>::infinity() : T / static_cast<double>(k));
  }
  const std::array<int, 2> wave_full = band_modes(options.band_lo, options.band_hi, N, dt);
  const std::array<int, 2> ref_full = band_modes(options.noise_lo, options.noise_hi, N, dt);
  {
    RealDft full(N);
    for (int a = 0; a < 3; ++a) {
      if (!series.measured[a]) {
        sp.magnitude[a].assign(K + 1, kNaN);
        continue;
      }
      std::vector<double> m = full.magnitudes(v[a].data());
      sp.band_ratio_full[a] = band_mean(m, wave_full) / band_mean(m, ref_full);
      m.resize(K + 1);
      sp.magnitude[a] = std::move(m);
    }
  }

  // Segment-averaged (Bartlett) spectrum: S segments of L points, j = 0..L/2 at frequency j / (L dt).
  const std::size_t L = N / S;
  sp.segments = static_cast<int>(S);
  sp.segment_length = L;
  const double TL = static_cast<double>(L) * dt;
  for (std::size_t j = 0; j <= L / 2; ++j) {
    sp.segment_mode.push_back(static_cast<double>(j));
    sp.segment_frequency.push_back(static_cast<double>(j) / TL);
    sp.segment_period.push_back(j == 0 ? std::numeric_limits<double>::infinity()
                                       : TL / static_cast<double>(j));
  }
  sp.wave_modes = band_modes(options.band_lo, options.band_hi, L, dt);
  sp.noise_modes = band_modes(options.noise_lo, options.noise_hi, L, dt);
  const int nw = sp.wave_modes[1] - sp.wave_modes[0] + 1;
  const int nr = sp.noise_modes[1] - sp.noise_modes[0] + 1;
  if (nw <= 0 || nr <= 0)
    sp.band_note = fmt::format(
        "no band ratio: the {} band ({:g} .. {:g} 1/tau) holds no mode of a segment of {} points at {:g} tau "
        "(modes 1..{} at {:g} .. {:g} 1/tau)",
        nw <= 0 ? "wave" : "reference", nw <= 0 ? options.band_lo : options.noise_lo,
        nw <= 0 ? options.band_hi : options.noise_hi, L, dt, L / 2, 1 / TL, static_cast<double>(L / 2) / TL);
  // Sums per segment for the band-ratio bootstrap: [a] sum of |V_j| over the wave band, [3 + a] over the
  // reference band.
  BlockSums bands(static_cast<int>(S), 6);
  {
    RealDft seg(L);
    for (int a = 0; a < 3; ++a) {
      const std::size_t J = L / 2 + 1;
      if (!series.measured[a]) {
        sp.segment_magnitude[a].assign(J, kNaN);
        sp.segment_magnitude_err[a].assign(J, kNaN);
        continue;
      }
      std::vector<double> mean(J, 0.0), m2(J, 0.0);
      for (std::size_t s = 0; s < S; ++s) {
        const std::vector<double> m = seg.magnitudes(v[a].data() + s * L);
        for (std::size_t j = 0; j < J; ++j) {  // Welford over segments
          const double dlt = m[j] - mean[j];
          mean[j] += dlt / static_cast<double>(s + 1);
          m2[j] += dlt * (m[j] - mean[j]);
        }
        if (nw > 0 && nr > 0) {
          for (int j = sp.wave_modes[0]; j <= sp.wave_modes[1]; ++j) bands.add(static_cast<int>(s), a, m[j]);
          for (int j = sp.noise_modes[0]; j <= sp.noise_modes[1]; ++j)
            bands.add(static_cast<int>(s), 3 + a, m[j]);
        }
      }
      sp.segment_magnitude_err[a].resize(J);
      for (std::size_t j = 0; j < J; ++j)
        sp.segment_magnitude_err[a][j] =
            std::sqrt(m2[j] / static_cast<double>(S - 1) / static_cast<double>(S));
      sp.segment_magnitude[a] = std::move(mean);
    }
  }
  if (nw > 0 && nr > 0) {
    const std::array<bool, 3> measured = series.measured;
    const Statistic ratio = [measured, nw, nr](const std::vector<double>& x) {
      std::vector<double> out(3, kNaN);
      for (int a = 0; a < 3; ++a)
        if (measured[a] && x[3 + a] > 0) out[a] = (x[a] / nw) / (x[3 + a] / nr);
      return out;
    };
    BootstrapOptions bo = options.bootstrap;
    bo.blocks = static_cast<int>(S);
    const BootstrapResult r = block_bootstrap(bands, ratio, bo);
    // The bootstrap variance of a mean over S blocks is (S - 1)/S times the unbiased one; with S = 8 that is
    // a 7 % low error, corrected here (checked over 400 noise series: spread / error = 1.04 after it).
    const double small_sample = std::sqrt(static_cast<double>(S) / static_cast<double>(S - 1));
    for (int a = 0; a < 3; ++a)
      if (series.measured[a]) sp.band_ratio[a] = {r.value[a], r.error[a] * small_sample};
  }
  sp.method = fmt::format(
      "segment-averaged (Bartlett) spectrum: {} consecutive segments of {} points ({:.6g} tau, the last {} "
      "points "
      "dropped), mean of |V_j| with error std/sqrt({}); band ratio error: bootstrap over the segments ({} "
      "resamples, seed {}) times sqrt(S/(S-1))",
      S, L, TL, N - S * L, S, options.bootstrap.resamples, options.bootstrap.seed);
  return sp;
}

namespace {

const char* kNormalisation =
    "V_k = sum_{n=0}^{N-1} v_n exp(-2 pi i k n / N), unnormalised (paper section IV); |V_0| = N |mean v|; a "
    "sinusoid of amplitude A at mode k gives |V_k| = N A / 2 (amplitude = 2 |V_k| / N); white noise of "
    "standard deviation s gives E|V_k|^2 = N s^2";

void common(schema::StatsTable& t, const Spectrum& sp) {
  t.numbers["layer"] = sp.layer.number;
  t.numbers["layer_centre"] = sp.layer.centre;
  if (!sp.available) {
    t.available = false;
    t.unavailable_reason = sp.unavailable_reason;
    return;
  }
  std::string unavailable;
  for (int a = 0; a < 3; ++a)
    if (!sp.measured[a]) unavailable += (unavailable.empty() ? "" : "; ") + sp.axis_reason[a];
  if (!unavailable.empty()) t.text["unavailable_axes"] = unavailable;
  t.text["normalisation"] = kNormalisation;
  t.numbers["n"] = static_cast<double>(sp.n);
  t.numbers["dt"] = sp.dt;
  t.numbers["t_start"] = sp.t_start;
  t.numbers["filled"] = sp.filled;
  t.numbers["longest_fill"] = sp.longest_fill;
  t.numbers["band_lo"] = sp.options.band_lo;
  t.numbers["band_hi"] = sp.options.band_hi;
  t.numbers["noise_lo"] = sp.options.noise_lo;
  t.numbers["noise_hi"] = sp.options.noise_hi;
  t.text["filling"] = fmt::format(
      "{} of {} frame intervals had no particle and were filled by linear interpolation (longest run {})",
      sp.filled, sp.n, sp.longest_fill);
}

}  // namespace

schema::StatsTable to_table(const Spectrum& sp, const std::string& path) {
  schema::StatsTable t;
  t.path = path;
  t.description = fmt::format(
      "Magnitudes |V_k| of the DFT of the background velocity of {} in layer {} (paper Fig. 9), one "
      "full-length "
      "transform without uncertainty (see the segment-averaged spectrum for error bars)",
      sp.label, sp.layer.number);
  common(t, sp);
  if (!sp.available) return t;
  t.text["method"] = "single FFTW r2c transform of the whole series; no uncertainty";
  add_column(t, "mode", "1", sp.mode);
  add_column(t, "frequency", "1/tau", sp.frequency);
  add_column(t, "period", "tau", sp.period);
  for (int a = 0; a < 3; ++a) {
    if (!sp.measured[a]) continue;
    add_column(t, std::string("v") + kAxis[a], "d/tau", sp.magnitude[a]);
    t.numbers[std::string("band_ratio_full_") + kAxis[a]] = sp.band_ratio_full[a];
  }
  return t;
}

schema::StatsTable to_segmented_table(const Spectrum& sp, const std::string& path) {
  schema::StatsTable t;
  t.path = path;
  t.description = fmt::format(
      "Segment-averaged (Bartlett) DFT magnitudes of the background velocity of {} in layer {}: mean of "
      "|V_j| "
      "over consecutive segments at the segment's own resolution, error = standard error over the segments; "
      "band ratios (wave band / reference band) with a bootstrap error over the segments",
      sp.label, sp.layer.number);
  common(t, sp);
  if (!sp.available) return t;
  t.text["method"] = sp.method;
  if (!sp.band_note.empty()) t.text["band_note"] = sp.band_note;
  t.numbers["segments"] = sp.segments;
  t.numbers["segment_length"] = static_cast<double>(sp.segment_length) * sp.dt;  // tau (stats.md)
  t.numbers["segment_points"] = static_cast<double>(sp.segment_length);
  t.numbers["wave_mode_lo"] = sp.wave_modes[0];
  t.numbers["wave_mode_hi"] = sp.wave_modes[1];
  t.numbers["noise_mode_lo"] = sp.noise_modes[0];
  t.numbers["noise_mode_hi"] = sp.noise_modes[1];
  add_column(t, "mode", "1", sp.segment_mode);
  add_column(t, "frequency", "1/tau", sp.segment_frequency);
  add_column(t, "period", "tau", sp.segment_period);
  for (int a = 0; a < 3; ++a) {
    if (!sp.measured[a]) continue;
    const std::string name = std::string("v") + kAxis[a];
    add_column(t, name, "d/tau", sp.segment_magnitude[a]);
    add_column(t, name + "_err", "d/tau", sp.segment_magnitude_err[a]);
    t.numbers[std::string("band_ratio_") + kAxis[a]] = sp.band_ratio[a].value;
    t.numbers[std::string("band_ratio_") + kAxis[a] + "_err"] = sp.band_ratio[a].error;
  }
  return t;
}

}  // namespace granflow::compare
