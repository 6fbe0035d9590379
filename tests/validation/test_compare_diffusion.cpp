// Ensembles, displacement PDFs, mean squared displacements, diffusion constants and velocity autocorrelations
// (compare/Correlation.hpp, Ensemble.hpp, Msd.hpp, Autocorrelation.hpp; paper section V, Figs. 11-16) against
// known answers on synthetic datasets made in memory:
//  - FFT correlations and the FFT pair sums against O(T^2) references (random data with gaps, R_s/R_c cuts,
//    irregular frame times, a missing frame, a spatial + temporal background);
//  - the R_s/R_c rule on hand-made tracks and against a brute-force oracle;
//  - random walks with known D on a sheared, wavy downward drift (Var = 2 D t, D within its error bar, the
//    error bars against the scatter over ten seeds, the bias of a small continuing region);
//  - displacement PDFs of a Gaussian walk;
//  - Ornstein-Uhlenbeck velocities (exact integration) against the analytic autocorrelation of velocities
//    averaged over n frames, and the fitted decay length.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <random>
#include <set>
#include <tuple>

#include "granflow/compare/Autocorrelation.hpp"
#include "granflow/compare/Correlation.hpp"
#include "granflow/compare/Dataset.hpp"
#include "granflow/compare/Ensemble.hpp"
#include "granflow/compare/MeanFlow.hpp"
#include "granflow/compare/Msd.hpp"
#include "granflow/schema/Error.hpp"

namespace gc = granflow::compare;
using gc::Vec3;

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

struct Track {
  std::vector<std::uint32_t> frame;
  std::vector<Vec3> pos;
};

gc::Dataset make_dataset(const std::vector<double>& time, const std::vector<Track>& tracks,
                         std::array<bool, 3> measured = {true, true, true}) {
  gc::Dataset d;
  d.path = "synthetic.h5";
  d.label = "synthetic";
  d.measured = measured;
  d.time = time;
  const std::size_t F = time.size();
  for (std::size_t k = 0; k < F; ++k) d.frame_index.push_back(static_cast<std::int64_t>(k));
  std::vector<std::size_t> per_frame(F, 0);
  for (const Track& t : tracks)
    for (std::uint32_t f : t.frame) ++per_frame[f];
  d.frame_offset.assign(F + 1, 0);
  for (std::size_t k = 0; k < F; ++k) d.frame_offset[k + 1] = d.frame_offset[k] + per_frame[k];
  const std::size_t R = d.frame_offset[F];
  d.id.assign(R, 0);
  d.position.assign(R, Vec3{0, 0, 0});
  std::vector<std::size_t> fill(d.frame_offset.begin(), d.frame_offset.end() - 1);
  for (std::size_t p = 0; p < tracks.size(); ++p)
    for (std::size_t j = 0; j < tracks[p].frame.size(); ++j) {
      const std::size_t r = fill[tracks[p].frame[j]]++;
      d.id[r] = static_cast<std::int64_t>(p);
      d.position[r] = tracks[p].pos[j];
    }
  gc::index_dataset(d);
  return d;
}

gc::Region box(gc::Interval x, gc::Interval y, gc::Interval z) {
  gc::Region r;
  r.axis = {x, y, z};
  return r;
}

// Relative agreement of two sets of block sums, quantity by quantity: |a - b| <= tol * max|b| over lags and
// blocks of that quantity (counts must agree exactly).
void expect_sums_match(const gc::BlockSums& fft, const gc::BlockSums& direct, std::size_t width, double tol,
                       const std::set<std::size_t>& integer_columns) {
  ASSERT_EQ(fft.blocks(), direct.blocks());
  ASSERT_EQ(fft.width(), direct.width());
  const std::size_t lags = fft.width() / width;
  std::vector<double> scale(width, 0.0);
  for (int b = 0; b < fft.blocks(); ++b)
    for (std::size_t i = 0; i < fft.width(); ++i)
      scale[i % width] = std::max(scale[i % width], std::abs(direct.block(b)[i]));
  double worst = 0;
  for (int b = 0; b < fft.blocks(); ++b)
    for (std::size_t m = 0; m < lags; ++m)
      for (std::size_t q = 0; q < width; ++q) {
        const double a = fft.block(b)[m * width + q], c = direct.block(b)[m * width + q];
        if (integer_columns.count(q)) {
          ASSERT_EQ(a, c) << "count, block " << b << " lag index " << m;
        } else {
          const double rel = std::abs(a - c) / std::max(scale[q], 1e-300);
          worst = std::max(worst, rel);
          ASSERT_LE(rel, tol) << "block " << b << " lag index " << m << " quantity " << q << ": " << a
                              << " vs " << c;
        }
      }
  std::printf("    worst relative difference FFT vs direct: %.3g\n", worst);
}

// ------------------------------------------------------------------------------------------------------------
// A small messy dataset: random walks on a drift, wandering in and out of R_s and R_c, samples missing at
// random, one whole frame missing, frame times jittered, a spatial + temporal background.
struct Messy {
  gc::Dataset data;
  gc::MeanFlow flow;
  gc::EnsembleOptions options;
};

Messy messy_dataset(std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> N01(0.0, 1.0);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  const double dt = 0.5;
  const int slots = 241, missing_slot = 100;
  std::vector<double> time;
  std::vector<int> slot_of_frame;
  for (int s = 0; s < slots; ++s) {
    if (s == missing_slot) continue;
    time.push_back(s * dt + 0.02 * dt * (2 * U(rng) - 1));  // jitter within 2 % of a frame
    slot_of_frame.push_back(s);
  }
  const std::size_t F = time.size();
  std::vector<Track> tracks(60);
  for (Track& t : tracks) {
    Vec3 p{75 + 30 * U(rng), 2.3 + 0.4 * (2 * U(rng) - 1), 15 + 30 * U(rng)};
    const std::uint32_t first = static_cast<std::uint32_t>(U(rng) * 60);
    for (std::uint32_t k = first; k < F; ++k) {
      if (U(rng) > 0.05) {  // 5 % of the samples missing (tracker gaps)
        t.frame.push_back(k);
        t.pos.push_back(p);
      }
      if (k + 1 < F) {
        const double h = time[k + 1] - time[k];
        p[0] += -0.2 * h + std::sqrt(2 * 0.05 * h) * N01(rng);
        p[1] += std::sqrt(2 * 0.004 * h) * N01(rng);
        p[2] += std::sqrt(2 * 0.03 * h) * N01(rng);
      }
    }
  }
  Messy m;
  m.data = make_dataset(time, tracks);
  m.flow.kind = gc::MeanFlowKind::Spatial;
  m.flow.a0 = 0;
  m.flow.a1 = 2;
  m.flow.n0 = 6;
  m.flow.n1 = 10;
  m.flow.origin0 = 72.5;
  m.flow.spacing0 = 5;
  m.flow.origin1 = 16.5;
  m.flow.spacing1 = 3;
  for (int i = 0; i < m.flow.n0 * m.flow.n1; ++i)
    m.flow.field.push_back({-0.2 + 0.02 * N01(rng), 0.003 * N01(rng), 0.01 * N01(rng)});
  for (std::size_t k = 0; k + 1 < F; ++k)
    m.flow.temporal.push_back({0.03 * N01(rng), 0.001 * N01(rng), 0.005 * N01(rng)});
  m.options.start = box({80, 100}, {2.0, 2.6}, {20, 40});
  m.options.continuing = box({70, 100}, {-kInf, kInf}, {15, 45});
  m.options.max_gap = 2;
  m.options.bootstrap.blocks = 7;
  m.options.bootstrap.resamples = 50;
  return m;
}

// ------------------------------------------------------------------------------------------------------------
// Random walks with diffusion constants D on a downward drift V0 sheared along z (v_x = V0 + g (z - 10)) and
// carrying a velocity wave common to all particles (amplitude a V0, period P): the background that the
// spatial + temporal mean flow removes. The exact background is returned as a MeanFlow.
struct Walks {
  std::vector<double> time;
  std::vector<Track> tracks;
  gc::MeanFlow exact;
};

struct WalkSpec {
  int particles = 300;
  int frames = 2000;
  double dt = 1;
  Vec3 D{0.012, 0.005, 0.004};
  double V0 = -0.25, g = 0.004, wave = 0.3, period = 50;
  double z0 = 0, z1 = 20;  // initial z range
  std::uint64_t seed = 1;
};

Walks random_walks(const WalkSpec& s, const std::vector<double>& D_of_particle = {}) {
  std::mt19937_64 rng(s.seed);
  std::normal_distribution<double> N01(0.0, 1.0);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  Walks w;
  for (int k = 0; k < s.frames; ++k) w.time.push_back(k * s.dt);
  const double omega = 2 * M_PI / s.period, A = s.wave * s.V0;
  std::vector<double> wave(s.frames - 1);
  for (int k = 0; k + 1 < s.frames; ++k)
    wave[k] = A * (std::cos(omega * w.time[k]) - std::cos(omega * w.time[k + 1])) / omega;
  w.tracks.resize(s.particles);
  for (int p = 0; p < s.particles; ++p) {
    Track& t = w.tracks[p];
    Vec3 D = s.D;
    if (!D_of_particle.empty()) D = {D_of_particle[p], D_of_particle[p], D_of_particle[p]};
    Vec3 x{1000 + 10 * U(rng), 10 * U(rng), s.z0 + (s.z1 - s.z0) * U(rng)};
    t.frame.reserve(s.frames);
    t.pos.reserve(s.frames);
    for (int k = 0; k < s.frames; ++k) {
      t.frame.push_back(static_cast<std::uint32_t>(k));
      t.pos.push_back(x);
      if (k + 1 == s.frames) break;
      x[0] += (s.V0 + s.g * (x[2] - 10)) * s.dt + wave[k] + std::sqrt(2 * D[0] * s.dt) * N01(rng);
      x[1] += std::sqrt(2 * D[1] * s.dt) * N01(rng);
      x[2] += std::sqrt(2 * D[2] * s.dt) * N01(rng);
    }
  }
  gc::MeanFlow& f = w.exact;
  f.kind = gc::MeanFlowKind::Spatial;
  f.a0 = 0;
  f.a1 = 2;
  f.n0 = 1;
  f.origin0 = 0;
  f.spacing0 = 1;
  f.n1 = 61;
  f.origin1 = -80;
  f.spacing1 = 3;  // nodes z = -80 .. 100: linear in z is reproduced exactly by the bilinear interpolation
  for (int i = 0; i < f.n1; ++i) f.field.push_back({s.V0 + s.g * (f.origin1 + i * f.spacing1 - 10), 0, 0});
  for (int k = 0; k + 1 < s.frames; ++k) f.temporal.push_back({wave[k] / s.dt, 0, 0});
  return w;
}

// ------------------------------------------------------------------------------------------------------------
// Ornstein-Uhlenbeck velocities dv = -v/T dt + sqrt(2 s^2 / T) dW per axis, positions integrated exactly (the
// joint Gaussian of (x, v) increments over a frame), plus a constant drift V along x.
gc::Dataset ou_dataset(int particles, int frames, double dt, double T, double s, double V,
                       std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> N01(0.0, 1.0);
  const double g = 1 / T, e1 = std::exp(-g * dt), e2 = std::exp(-2 * g * dt), sig2 = 2 * s * s * g;
  const double var_v = s * s * (1 - e2);
  const double cov_xv = sig2 / g * ((1 - e1) / g - (1 - e2) / (2 * g));
  const double var_x = sig2 / (g * g) * (dt - 2 * (1 - e1) / g + (1 - e2) / (2 * g));
  const double a = cov_xv / std::sqrt(var_v), b = std::sqrt(var_x - a * a);
  std::vector<double> time;
  for (int k = 0; k < frames; ++k) time.push_back(k * dt);
  std::vector<Track> tracks(particles);
  for (Track& t : tracks) {
    Vec3 x{500, 3.18, 30}, v{s * N01(rng), 0, s * N01(rng)};  // stationary start; y: the laser sheet
    for (int k = 0; k < frames; ++k) {
      t.frame.push_back(static_cast<std::uint32_t>(k));
      t.pos.push_back(x);
      for (int ax : {0, 2}) {
        const double z1 = N01(rng), z2 = N01(rng);
        x[ax] += v[ax] * (1 - e1) / g + a * z1 + b * z2;
        v[ax] = v[ax] * e1 + std::sqrt(var_v) * z1;
      }
      x[0] += V * dt;
    }
  }
  return make_dataset(time, tracks, {true, false, true});
}

// Correlation coefficient of OU velocities averaged over h, at lag t: [F(t+h) + F(t-h) - 2F(t)] / [2F(h) -
// 2F(0)], F(u) = T^2 exp(-|u|/T) + T|u| (Autocorrelation.hpp).
double ou_averaged_r(double t, double h, double T) {
  auto F = [T](double u) { return T * T * std::exp(-std::abs(u) / T) + T * std::abs(u); };
  return (F(t + h) + F(t - h) - 2 * F(t)) / (2 * F(h) - 2 * F(0));
}

}  // namespace

// ============================================================================================================
// FFT correlation

TEST(Correlation, FftMatchesDirectOnAwkwardLengths) {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> N(0.0, 1.0);
  const std::vector<std::tuple<std::size_t, std::size_t, std::size_t>> cases = {
      {1, 1, 0},         {2, 3, 2},         {7, 7, 6},          {13, 29, 28},
      {97, 97, 10},      {1000, 1000, 999}, {1021, 1021, 1030}, {4097, 3001, 3000},
      {500, 2000, 1999}, {2000, 500, 499},  {331, 331, 0}};
  for (auto [nu, nv, lags] : cases) {
    for (double offset : {0.0, 3.0}) {
      std::vector<double> u(nu), v(nv);
      for (double& x : u) x = offset + N(rng);
      for (double& x : v) x = offset + N(rng);
      const std::vector<double> a = gc::correlate(u, v, lags), b = gc::correlate_direct(u, v, lags);
      ASSERT_EQ(a.size(), lags + 1);
      double scale = 0;
      for (double x : b) scale = std::max(scale, std::abs(x));
      for (std::size_t m = 0; m <= lags; ++m) {
        // With an offset every lag inside v is large (relative per lag); without, relative to the largest.
        const double ref = offset > 0 && m < nv ? std::abs(b[m]) : scale;
        EXPECT_LE(std::abs(a[m] - b[m]), 1e-10 * ref + (m >= nv ? 1e-300 : 0))
            << nu << " x " << nv << " lag " << m << ": " << a[m] << " vs " << b[m];
      }
    }
  }
}

TEST(Correlation, FftSizesAreSmallestSmoothNumbers) {
  auto smooth = [](std::size_t n) {
    for (std::size_t p : {2, 3, 5, 7})
      while (n % p == 0) n /= p;
    return n == 1;
  };
  for (std::size_t n = 2; n < 3000; ++n) {
    const std::size_t m = gc::fft_size(n);
    ASSERT_GE(m, n);
    ASSERT_TRUE(smooth(m)) << m;
    for (std::size_t k = n; k < m; ++k) ASSERT_FALSE(smooth(k)) << n << " -> " << m << " skips " << k;
  }
  EXPECT_EQ(gc::fft_size(4097), 4116u);
}

// ============================================================================================================
// Pair sums by FFT == the O(T^2) references

TEST(Ensemble, DisplacementIsTheAdvectedDefinition) {
  const Messy m = messy_dataset(3);
  const gc::Ensemble e(m.data, m.flow, m.options);
  std::mt19937_64 rng(5);
  std::uniform_int_distribution<std::size_t> F(0, m.data.frames() - 1);
  for (int t = 0; t < 500; ++t) {
    std::size_t i = F(rng), f = F(rng);
    if (f < i) std::swap(i, f);
    const Vec3 xi{70 + 30 * (t % 7) / 7.0, 2.3, 15 + 30 * (t % 11) / 11.0}, xf{80, 2.1, 31};
    const Vec3 adv = m.flow.advect(xi, i, f, m.data.time);
    const Vec3 dx = e.displacement(xi, i, xf, f);
    for (int a = 0; a < 3; ++a) EXPECT_NEAR(dx[a], xf[a] - xi[a] - adv[a], 1e-11);
  }
}

TEST(Ensemble, MsdSumsByFftMatchDirectReference) {
  const Messy m = messy_dataset(11);
  const gc::Ensemble e(m.data, m.flow, m.options);
  ASSERT_TRUE(e.usable()) << e.info().unusable;
  EXPECT_NEAR(e.frame_interval(), 0.5, 1e-3);
  EXPECT_EQ(e.slots(), 241);
  const std::vector<gc::Run> runs = e.runs(m.data);
  ASSERT_GT(runs.size(), 40u);
  std::size_t longest = 0, bridged = 0;
  for (const gc::Run& r : runs) {
    longest = std::max(longest, r.length());
    for (std::size_t k = 0; k < r.length(); ++k) bridged += !r.present(k);
  }
  ASSERT_GT(longest, 60u);
  ASSERT_GT(bridged, 20u);  // gaps were bridged (max_gap = 2), the missing frame among them
  for (std::size_t max_lag : {std::size_t{240}, std::size_t{37}}) {
    gc::MsdSums fft(e, max_lag), direct(e, max_lag);
    for (const gc::Run& r : runs) {
      fft.add(r);
      direct.add_direct(r);
    }
    expect_sums_match(fft.sums(), direct.sums(), fft.width(), 1e-9, {0});
    // The streaming path (the dataset's own runs, particle by particle) gives the same sums.
    gc::MsdSums streamed(e, max_lag);
    e.for_each_run(m.data, [&](const gc::Run& r) { streamed.add(r); });
    expect_sums_match(streamed.sums(), fft.sums(), fft.width(), 1e-13, {0});
  }
  // And so does a homogeneous (temporal only) background.
  gc::MeanFlow homogeneous = m.flow;
  homogeneous.kind = gc::MeanFlowKind::Homogeneous;
  homogeneous.field.clear();
  homogeneous.n0 = homogeneous.n1 = 0;
  const gc::Ensemble eh(m.data, homogeneous, m.options);
  gc::MsdSums fft(eh, 100), direct(eh, 100);
  for (const gc::Run& r : eh.runs(m.data)) {
    fft.add(r);
    direct.add_direct(r);
  }
  expect_sums_match(fft.sums(), direct.sums(), fft.width(), 1e-9, {0});
}

TEST(Ensemble, AutocorrelationSumsByFftMatchDirectReference) {
  const Messy m = messy_dataset(12);
  const gc::Ensemble e(m.data, m.flow, m.options);
  const std::vector<gc::Run> runs = e.runs(m.data);
  for (int n : {1, 3, 10}) {
    gc::AutocorrelationSums fft(e, n, 120), direct(e, n, 120);
    for (const gc::Run& r : runs) {
      fft.add(r);
      direct.add_direct(r);
    }
    expect_sums_match(fft.sums(), direct.sums(), fft.width(), 1e-9, {0});
    EXPECT_GT(fft.sums().total()[0], 1000.0);
  }
}

// ============================================================================================================
// The R_s / R_c rule

namespace {

// Pair counts per lag by FFT (compute_msd) and by enumeration (pairs_at_lag), which must agree.
std::vector<double> pair_counts(const gc::Dataset& data, const gc::EnsembleOptions& o, std::size_t lags) {
  const gc::Ensemble e(data, gc::MeanFlow{}, o);
  const std::vector<gc::Run> runs = e.runs(data);
  gc::MsdSums s(e, lags);
  for (const gc::Run& r : runs) s.add(r);
  std::vector<double> out;
  const std::vector<double> total = s.sums().total();
  for (std::size_t m = 1; m <= lags; ++m) {
    out.push_back(total[(m - 1) * s.width()]);
    EXPECT_EQ(static_cast<double>(gc::pairs_at_lag(e, runs, m).size()), out.back()) << "lag " << m;
  }
  return out;
}

Track along_z(std::vector<std::uint32_t> frames, std::vector<double> z) {
  Track t;
  t.frame = std::move(frames);
  for (double v : z) t.pos.push_back({50, 0, v});
  return t;
}

gc::EnsembleOptions rule_options(int max_gap) {
  gc::EnsembleOptions o;
  o.start = box({-kInf, kInf}, {-kInf, kInf}, {0, 10});
  o.continuing = box({-kInf, kInf}, {-kInf, kInf}, {-5, 15});
  o.max_gap = max_gap;
  o.mean_velocity = -1;
  return o;
}

std::vector<double> counts_of(const std::vector<Track>& tracks, std::size_t frames, int max_gap,
                              std::size_t lags, std::vector<double> time = {}) {
  if (time.empty())
    for (std::size_t k = 0; k < frames; ++k) time.push_back(static_cast<double>(k));
  return pair_counts(make_dataset(time, tracks), rule_options(max_gap), lags);
}

}  // namespace

TEST(Ensemble, HandMadeTracksFollowTheStartAndContinuingRule) {
  using V = std::vector<double>;
  // Wholly in R_s: every pair.
  EXPECT_EQ(counts_of({along_z({0, 1, 2, 3, 4, 5}, {1, 2, 3, 4, 5, 6})}, 6, 0, 5), (V{5, 4, 3, 2, 1}));
  // Starts in R_c outside R_s (12, 13: no pair starts there), enters R_s (8, 9), leaves R_c (20: the run
  // ends), re-enters (5, 6: a new run; no pair spans the excursion).
  EXPECT_EQ(counts_of({along_z({0, 1, 2, 3, 4, 5, 6}, {12, 13, 8, 9, 20, 5, 6})}, 7, 0, 6),
            (V{2, 0, 0, 0, 0, 0}));
  // Leaves R_s but stays in R_c: pairs from the R_s sample end outside R_s.
  EXPECT_EQ(counts_of({along_z({0, 1, 2, 3}, {5, 12, 14, 3})}, 4, 0, 3), (V{1, 1, 1}));
  // A tracker's gap (frame 2 missing): ends the run with max_gap = 0; bridged with max_gap = 1, the missing
  // sample in no pair.
  EXPECT_EQ(counts_of({along_z({0, 1, 3, 4}, {1, 2, 3, 4})}, 5, 0, 4), (V{2, 0, 0, 0}));
  EXPECT_EQ(counts_of({along_z({0, 1, 3, 4}, {1, 2, 3, 4})}, 5, 1, 4), (V{2, 1, 2, 1}));
  // A gap of two frames is not bridged by max_gap = 1.
  EXPECT_EQ(counts_of({along_z({0, 1, 4, 5}, {1, 2, 3, 4})}, 6, 1, 5), (V{2, 0, 0, 0, 0}));
  // A frame missing from the file (t = 3): a gap for everyone, on the uniform grid of dt = 1.
  const std::vector<double> t{0, 1, 2, 4, 5};
  EXPECT_EQ(counts_of({along_z({0, 1, 2, 3, 4}, {1, 2, 3, 4, 5})}, 5, 0, 5, t), (V{3, 1, 0, 0, 0}));
  EXPECT_EQ(counts_of({along_z({0, 1, 2, 3, 4}, {1, 2, 3, 4, 5})}, 5, 1, 5, t), (V{3, 2, 2, 2, 1}));
  // R_s = R_c: "trajectories wholly inside": 12 and 14 now end the runs.
  gc::EnsembleOptions inside = rule_options(0);
  inside.continuing = inside.start;
  const gc::Dataset d = make_dataset({0, 1, 2, 3, 4, 5}, {along_z({0, 1, 2, 3, 4, 5}, {5, 12, 14, 3, 4, 6})});
  EXPECT_EQ(pair_counts(d, inside, 5), (V{2, 1, 0, 0, 0}));
  // The pairs themselves, with dx = x_f - x_i (no background).
  const gc::Ensemble e(d, gc::MeanFlow{}, rule_options(0));
  const auto pairs = gc::pairs_at_lag(e, e.runs(d), 2);
  // Starts at frames 0, 3, 4, 5 (z = 5, 3, 4, 6); frames 1, 2 (z = 12, 14) are in R_c only: lag 2 has (0, 2)
  // and (3, 5), not (1, 3) or (2, 4).
  ASSERT_EQ(pairs.size(), 2u);
  EXPECT_EQ(pairs[0].frame_i, 0u);
  EXPECT_EQ(pairs[0].frame_f, 2u);
  EXPECT_DOUBLE_EQ(pairs[0].dx[2], 14 - 5);
  EXPECT_EQ(pairs[1].frame_i, 3u);
  EXPECT_EQ(pairs[1].frame_f, 5u);
  EXPECT_DOUBLE_EQ(pairs[1].dx[2], 6 - 3);
}

TEST(Ensemble, RandomTracksMatchBruteForceRule) {
  // Oracle: a pair of samples (i, f) of one particle counts iff x_i in R_s and R_c, every sample from i to f
  // is in R_c, and no two consecutive samples between them are more than max_gap + 1 frames apart.
  std::mt19937_64 rng(99);
  std::normal_distribution<double> N01(0.0, 1.0);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  const std::size_t F = 80;
  std::vector<double> time(F);
  for (std::size_t k = 0; k < F; ++k) time[k] = 2.0 * k;
  std::vector<Track> tracks(30);
  for (Track& t : tracks) {
    double z = -10 + 30 * U(rng);
    for (std::uint32_t k = 0; k < F; ++k) {
      if (U(rng) > 0.15) t.frame.push_back(k), t.pos.push_back({0, 0, z});
      z += 2.5 * N01(rng);
    }
  }
  const gc::Dataset d = make_dataset(time, tracks);
  for (int max_gap : {0, 1, 3}) {
    for (bool same : {false, true}) {
      gc::EnsembleOptions o = rule_options(max_gap);
      if (same) o.continuing = o.start;
      std::map<std::size_t, std::set<std::tuple<std::uint32_t, std::uint32_t, std::uint32_t>>> oracle;
      for (std::uint32_t p = 0; p < tracks.size(); ++p) {
        const Track& t = tracks[p];
        for (std::size_t i = 0; i < t.frame.size(); ++i) {
          if (!o.start.contains(t.pos[i]) || !o.continuing.contains(t.pos[i])) continue;
          for (std::size_t f = i + 1; f < t.frame.size(); ++f) {
            if (!o.continuing.contains(t.pos[f]) ||
                t.frame[f] - t.frame[f - 1] - 1 > static_cast<unsigned>(max_gap))
              break;
            oracle[t.frame[f] - t.frame[i]].insert({p, t.frame[i], t.frame[f]});
          }
        }
      }
      const gc::Ensemble e(d, gc::MeanFlow{}, o);
      const std::vector<gc::Run> runs = e.runs(d);
      gc::MsdSums s(e, F - 1);
      for (const gc::Run& r : runs) s.add(r);
      const std::vector<double> total = s.sums().total();
      std::size_t checked = 0;
      for (std::size_t m = 1; m < F; ++m) {
        std::set<std::tuple<std::uint32_t, std::uint32_t, std::uint32_t>> got;
        for (const gc::EnsemblePair& q : gc::pairs_at_lag(e, runs, m))
          got.insert({q.particle, q.frame_i, q.frame_f});
        ASSERT_EQ(got, oracle[m]) << "lag " << m << " max_gap " << max_gap << (same ? " R_s = R_c" : "");
        ASSERT_EQ(total[(m - 1) * s.width()], static_cast<double>(oracle[m].size()));
        checked += got.size();
      }
      EXPECT_GT(checked, 100u);
    }
  }
}

// ============================================================================================================
// Random walks: Var = 2 D t, fitted D within its error bar, honest error bars

namespace {

gc::EnsembleOptions walk_options() {
  gc::EnsembleOptions o;
  o.start = box({-kInf, kInf}, {-kInf, kInf}, {0, 20});
  o.continuing = gc::Region{};  // everywhere
  return o;
}

}  // namespace

TEST(Diffusion, RandomWalkOnShearedWavyDriftRecoversD) {
  WalkSpec spec;
  const Walks w = random_walks(spec);
  const gc::Dataset d = make_dataset(w.time, w.tracks);
  const gc::MsdOptions mo;  // lags to 10 d of drop, fit from 2 d
  const gc::MsdResult r = gc::compute_msd(d, w.exact, walk_options(), mo);
  ASSERT_TRUE(r.available) << r.unavailable_reason;
  // V measured from the successive displacements starting in R_s: V0 plus the shear at the mean z (~10).
  EXPECT_NEAR(r.info.mean_velocity.value, spec.V0, 0.01);
  ASSERT_EQ(r.lag.size(), 40u);  // 10 d / 0.25 d per frame
  EXPECT_GE(r.fit_lags,
            32u);  // drops 2 .. 10 d: lags 8 .. 40 (8 may fall just below 2 d with the measured V)
  EXPECT_LE(r.fit_lags, 33u);
  for (const gc::MsdAxis& ax : r.axes) {
    const double D = spec.D[ax.axis];
    std::printf("    %c: D = %.5f +- %.5f (true %.4f), D/|V| = %.5f +- %.5f d, c = %.4f +- %.4f\n",
                "xyz"[ax.axis], ax.diffusion.value, ax.diffusion.error, D, ax.diffusion_per_drop.value,
                ax.diffusion_per_drop.error, ax.offset.value, ax.offset.error);
    EXPECT_LT(std::abs(ax.diffusion.value - D), 3 * ax.diffusion.error) << "xyz"[ax.axis];
    EXPECT_LT(std::abs(ax.diffusion.value - D), 0.05 * D) << "xyz"[ax.axis];
    EXPECT_GT(ax.diffusion.error, 0.002 * D);
    EXPECT_NEAR(ax.diffusion_per_drop.value, ax.diffusion.value / std::abs(r.info.mean_velocity.value),
                1e-12);
    // Var = 2 D t at every lag, within errors (4 sigma over 40 lags x 3 axes).
    for (std::size_t i = 0; i < r.lag.size(); ++i)
      EXPECT_LT(std::abs(ax.var[i] - 2 * D * r.lag[i]), 4 * ax.var_err[i] + 1e-12)
          << "xyz"[ax.axis] << " lag " << i;
    // Normal diffusion from the first lag: alpha ~ 1, so the crossover is at the first table row.
    for (std::size_t q = 0; q < ax.alpha.size(); ++q)
      EXPECT_LT(std::abs(ax.alpha[q] - 1), 4 * ax.alpha_err[q] + 0.01) << "xyz"[ax.axis] << " row " << q;
    EXPECT_NEAR(ax.crossover_drop.value, r.drop[r.table_rows[0]], 0.3);
  }
  // Without the background the shear adds g^2 Var(z) t^2 and the wave its own spread: superdiffusive x.
  const gc::MsdResult none = gc::compute_msd(d, gc::MeanFlow{}, walk_options(), mo);
  const gc::MsdAxis& nx = none.axes[0];
  const double alpha_max = *std::max_element(nx.alpha.begin(), nx.alpha.end());
  std::printf("    no background subtraction: D_x = %.5f, max alpha_x = %.3f, Var_x(10 d) = %.3f vs %.3f\n",
              nx.diffusion.value, alpha_max, nx.var.back(), 2 * spec.D[0] * r.lag.back());
  EXPECT_GT(nx.diffusion.value, 1.5 * spec.D[0]);
  EXPECT_GT(nx.var.back(), 1.5 * 2 * spec.D[0] * r.lag.back());
  EXPECT_GT(alpha_max, 1.3);  // (the wave's contribution falls again towards a lag of one period)
  // The table: log-spaced rows, every column with its unit, D as attributes.
  const granflow::schema::StatsTable t = gc::to_table(r, "inputs/synthetic/msd/layer_1");
  EXPECT_TRUE(t.available);
  for (const char* c : {"lag", "drop", "count", "var_x", "var_x_err", "var_y", "var_z_err", "alpha_z"})
    EXPECT_NE(t.find(c), nullptr) << c;
  EXPECT_EQ(t.find("lag")->unit, "tau");
  EXPECT_EQ(t.find("var_x")->unit, "d^2");
  EXPECT_LT(t.find("lag")->values.size(), r.lag.size());
  EXPECT_NEAR(t.numbers.at("D_x"), r.axes[0].diffusion.value, 0);
  EXPECT_EQ(t.text.count("unavailable_axes"), 0u);
  EXPECT_EQ(t.text.count("bootstrap_note"), 1u);  // 100 tau blocks against lags up to 40 tau
}

TEST(Diffusion, BootstrapErrorsMatchScatterOverSeeds) {
  // Ten independent realisations: the spread of D_fit about the true D against the reported errors, for time
  // blocks (the default: 20 blocks of 75 tau against lags up to 40 tau) and for particle groups.
  WalkSpec spec;
  spec.particles = 200;
  spec.frames = 1500;
  const int seeds = 10;
  std::vector<gc::Dataset> data;
  gc::MeanFlow flow;
  for (int seed = 1; seed <= seeds; ++seed) {
    spec.seed = 1000 + seed;
    const Walks w = random_walks(spec);
    data.push_back(make_dataset(w.time, w.tracks));
    flow = w.exact;  // the same for every seed
  }
  for (gc::BootstrapUnit unit : {gc::BootstrapUnit::StartTime, gc::BootstrapUnit::Particle}) {
    gc::EnsembleOptions o = walk_options();
    o.bootstrap_unit = unit;
    std::vector<double> z;
    std::vector<std::vector<double>> fits(3);
    double mean_err[3] = {0, 0, 0};
    for (const gc::Dataset& d : data) {
      const gc::MsdResult r = gc::compute_msd(d, flow, o, gc::MsdOptions{});
      ASSERT_TRUE(r.available);
      for (const gc::MsdAxis& ax : r.axes) {
        z.push_back((ax.diffusion.value - spec.D[ax.axis]) / ax.diffusion.error);
        fits[ax.axis].push_back(ax.diffusion.value);
        mean_err[ax.axis] += ax.diffusion.error / seeds;
      }
    }
    const char* name = unit == gc::BootstrapUnit::StartTime ? "time blocks" : "particle groups";
    for (int a = 0; a < 3; ++a) {
      double m = 0, s = 0;
      for (double v : fits[a]) m += v / seeds;
      for (double v : fits[a]) s += (v - m) * (v - m) / (seeds - 1);
      std::printf("    %s, %c: mean D %.5f (true %.4f), scatter %.2e, mean reported error %.2e, ratio %.2f\n",
                  name, "xyz"[a], m, spec.D[a], std::sqrt(s), mean_err[a], std::sqrt(s) / mean_err[a]);
      EXPECT_LT(std::abs(m - spec.D[a]), 3 * std::sqrt(s / seeds)) << name;  // unbiased
      // Per axis, 10 seeds: the sample scatter / error ratio has ~25 % spread; allow 0.4 .. 2.2.
      EXPECT_GT(std::sqrt(s) / mean_err[a], 0.4) << name;
      EXPECT_LT(std::sqrt(s) / mean_err[a], 2.2) << name;
    }
    double rms = 0;
    for (double v : z) rms += v * v;
    rms = std::sqrt(rms / z.size());
    std::printf("    %s: rms of (D_fit - D)/error over %zu fits: %.2f\n", name, z.size(), rms);
    // 30 z-scores: the rms of honest ones is 1 within ~15 % (40 seeds gave 1.17 for time blocks: pairs
    // straddling block boundaries make them ~15 % optimistic here).
    EXPECT_GT(rms, 0.6) << name;
    EXPECT_LT(rms, 1.5) << name;
  }
}

TEST(Diffusion, LagsAsLongAsTheWindowNeedParticleGroups) {
  // Lags up to 40 frames in a window of 60 (blocks of 3 frames): pairs span many time blocks, the time-block
  // bootstrap is far too optimistic (and the table says so); particle groups stay honest for independent
  // walks.
  WalkSpec spec;
  spec.particles = 300;
  spec.frames = 60;
  const int seeds = 20;
  double rms[2] = {0, 0};
  int n = 0;
  for (int seed = 1; seed <= seeds; ++seed) {
    spec.seed = 5000 + seed;
    const Walks w = random_walks(spec);
    const gc::Dataset d = make_dataset(w.time, w.tracks);
    for (int u = 0; u < 2; ++u) {
      gc::EnsembleOptions o = walk_options();
      o.bootstrap_unit = u == 0 ? gc::BootstrapUnit::StartTime : gc::BootstrapUnit::Particle;
      const gc::MsdResult r = gc::compute_msd(d, w.exact, o, gc::MsdOptions{});
      ASSERT_TRUE(r.available);
      for (const gc::MsdAxis& ax : r.axes) {
        const double zs = (ax.diffusion.value - spec.D[ax.axis]) / ax.diffusion.error;
        rms[u] += zs * zs;
        n += u;
      }
      if (seed == 1) {
        EXPECT_EQ(gc::to_table(r, "msd").text.count("bootstrap_note"), u == 0 ? 1u : 0u);
      }
    }
  }
  rms[0] = std::sqrt(rms[0] / n);
  rms[1] = std::sqrt(rms[1] / n);
  std::printf("    rms of (D_fit - D)/error over %d fits: time blocks %.2f, particle groups %.2f\n", n,
              rms[0], rms[1]);
  EXPECT_GT(rms[0], 1.5);
  // 100 seeds gave 1.11 for particle groups (scatter / error 1.06, 1.11, 0.89 in x, y, z) and 5.6 for time
  // blocks.
  EXPECT_GT(rms[1], 0.7);
  EXPECT_LT(rms[1], 1.45);
}

TEST(Diffusion, SmallContinuingRegionBiasesMobileParticlesLow) {
  // Half the particles slow (D = 0.002), half mobile (D = 0.05), spread uniformly in z. Pairs start in R_s
  // (5 < z < 15). With R_c = R_s the mobile particles that move out are lost and Var(dz) comes out low; with
  // a large R_c all pairs count and Var = (D_slow + D_fast) t.
  WalkSpec spec;
  spec.particles = 600;
  spec.frames = 1000;
  spec.V0 = -0.1;
  spec.g = 0;
  spec.wave = 0;
  spec.z0 = -50;
  spec.z1 = 70;
  spec.seed = 77;
  std::vector<double> D(spec.particles);
  for (int p = 0; p < spec.particles; ++p) D[p] = p % 2 ? 0.05 : 0.002;
  const Walks w = random_walks(spec, D);
  const gc::Dataset d = make_dataset(w.time, w.tracks);
  gc::EnsembleOptions small;
  small.start = box({-kInf, kInf}, {-kInf, kInf}, {5, 15});
  small.continuing = small.start;
  gc::EnsembleOptions large = small;
  large.continuing = box({-kInf, kInf}, {-kInf, kInf}, {-40, 60});
  gc::MsdOptions mo;
  mo.fit_from = 2;
  const gc::MsdResult rs = gc::compute_msd(d, w.exact, small, mo),
                      rl = gc::compute_msd(d, w.exact, large, mo);
  ASSERT_TRUE(rs.available && rl.available);
  const double expected = 0.002 + 0.05;  // D of the mixture: Var = 2 <D> t, <D> = (D_slow + D_fast) / 2
  const gc::MsdAxis &zs = rs.axes[2], &zl = rl.axes[2];
  const std::size_t last = rl.lag.size() - 1;
  std::printf(
      "    Var_z(10 d): R_c = R_s %.3f +- %.3f, large R_c %.3f +- %.3f, expected %.3f; D_z %.4f vs %.4f +- "
      "%.4f\n",
      zs.var[last], zs.var_err[last], zl.var[last], zl.var_err[last], expected * rl.lag[last],
      zs.diffusion.value, zl.diffusion.value, zl.diffusion.error);
  EXPECT_LT(zs.var[last], 0.85 * expected * rl.lag[last]);
  EXPECT_LT(std::abs(zl.var[last] - expected * rl.lag[last]),
            3 * zl.var_err[last] + 0.01 * expected * rl.lag[last]);
  EXPECT_LT(std::abs(zl.diffusion.value - expected / 2), 3 * zl.diffusion.error);
  EXPECT_LT(zs.diffusion.value, expected / 2 - 3 * zl.diffusion.error);
  EXPECT_LT(rs.count[last], 0.9 * rl.count[last]);  // pairs lost with the particles that left
}

// ============================================================================================================
// Displacement PDFs

TEST(DisplacementPdf, GaussianWalkIsGaussianWithVariance2Dt) {
  WalkSpec spec;
  spec.particles = 400;
  spec.frames = 1000;
  spec.V0 = -0.05;
  spec.g = 0;
  spec.wave = 0;
  spec.D = {0.01, 0.01, 0.01};
  spec.seed = 5;
  const Walks w = random_walks(spec);
  const gc::Dataset d = make_dataset(w.time, w.tracks, {true, false, true});  // an xz sheet
  gc::DisplacementPdfOptions po;
  po.drops = {1.0, 4.0};
  const std::vector<gc::DisplacementPdf> pdfs = gc::displacement_pdfs(d, w.exact, walk_options(), po);
  ASSERT_EQ(pdfs.size(), 2u);
  for (const gc::DisplacementPdf& p : pdfs) {
    ASSERT_TRUE(p.available) << p.unavailable_reason;
    EXPECT_EQ(p.lag_slots, static_cast<std::size_t>(std::lround(p.drop_requested / 0.05)));
    ASSERT_EQ(p.axes.size(), 2u);  // x and z measured
    const double var = 2 * 0.01 * p.lag;
    for (const gc::DisplacementPdfAxis& ax : p.axes) {
      EXPECT_LT(std::abs(ax.variance.value - var), 3 * ax.variance.error) << p.drop_requested;
      EXPECT_LT(std::abs(ax.mean.value), 3 * ax.mean.error + 1e-3);
      double integral = 0, chi2 = 0;
      int used = 0;
      for (std::size_t k = 0; k < p.centre.size(); ++k) {
        const double a = p.centre[k] - p.bin_width / 2, b = p.centre[k] + p.bin_width / 2;
        const double expect =
            0.5 * (std::erf(b / std::sqrt(2 * var)) - std::erf(a / std::sqrt(2 * var))) / p.bin_width;
        integral += ax.pdf[k] * p.bin_width;
        if (ax.count[k] < 20) continue;
        const double zscore = (ax.pdf[k] - expect) / ax.pdf_err[k];
        EXPECT_LT(std::abs(zscore), 4.5) << "bin " << k << " drop " << p.drop_requested;
        chi2 += zscore * zscore;
        ++used;
      }
      std::printf(
          "    drop %g d, %c: var %.4f +- %.4f (2Dt = %.4f), integral %.5f, chi2/bins = %.2f over %d bins\n",
          p.drop_requested, "xyz"[ax.axis], ax.variance.value, ax.variance.error, var, integral, chi2 / used,
          used);
      EXPECT_NEAR(integral, 1.0, 1e-3);  // range +-5 sigma: the tails hold ~6e-7
      EXPECT_LT(chi2 / used, 2.0);  // errors honest bin by bin (bins are correlated, so not a strict chi2)
      EXPECT_GT(chi2 / used, 0.3);
    }
    const granflow::schema::StatsTable t = gc::to_table(p, "inputs/synthetic/pdf/drop_1");
    EXPECT_NE(t.find("px"), nullptr);
    EXPECT_EQ(t.find("py"), nullptr);  // y not measured: left out, and said why
    EXPECT_EQ(t.find("pz_err")->unit, "1/d");
    EXPECT_EQ(t.numbers.at("drop"), p.drop);
    EXPECT_EQ(t.text.count("unavailable_axes"), 1u);
  }
}

// ============================================================================================================
// Velocity autocorrelation of Ornstein-Uhlenbeck velocities

TEST(Autocorrelation, OrnsteinUhlenbeckMatchesAveragedAnalyticResult) {
  // Paper-like sampling: 0.01 d of drop per frame, velocities on 10 frames (0.1 d), correlation time 20
  // frames.
  const double dt = 1, T = 20, s = 0.03, V = -0.01;
  const gc::Dataset d = ou_dataset(400, 2000, dt, T, s, V, 21);
  gc::EnsembleOptions o;  // everywhere
  gc::AutocorrelationOptions ao;
  ao.scale_frames = 10;
  ao.max_drop = 1.0;
  const gc::AutocorrelationResult r = gc::compute_autocorrelation(d, gc::MeanFlow{}, o, ao);
  ASSERT_TRUE(r.available) << r.unavailable_reason;
  ASSERT_EQ(r.axes.size(), 2u);
  ASSERT_EQ(r.lag.size(), 101u);
  const double h = ao.scale_frames * dt;
  for (const gc::AutocorrelationAxis& ax : r.axes) {
    EXPECT_NEAR(ax.r[0], 1.0, 1e-12);
    double worst = 0;
    for (std::size_t m = 1; m < ax.r.size(); ++m) {
      const double expect = ou_averaged_r(r.lag[m], h, T);
      const double zscore = (ax.r[m] - expect) / ax.r_err[m];
      worst = std::max(worst, std::abs(zscore));
      EXPECT_LT(std::abs(zscore), 4.0)
          << "xyz"[ax.axis] << " lag " << m << ": " << ax.r[m] << " vs " << expect;
    }
    // The same estimator on the analytic curve (same lags, same range) is the expected lambda; it differs
    // from T |V| because averaging over h lowers r below exp(-t/T).
    double sdl = 0, sdd = 0;
    for (std::size_t m = 1; m <= ax.fit_lags; ++m) {
      sdl += r.drop[m] * std::log(ou_averaged_r(r.lag[m], h, T));
      sdd += r.drop[m] * r.drop[m];
    }
    const double lambda = -sdd / sdl;
    std::printf(
        "    %c: worst |z| %.2f; lambda = %.4f +- %.4f d (estimator on the analytic curve %.4f, T|V| = %.3f),"
        " %zu lags fitted\n",
        "xyz"[ax.axis], worst, ax.length.value, ax.length.error, lambda, T * std::abs(V), ax.fit_lags);
    EXPECT_LT(std::abs(ax.length.value - lambda), 3 * ax.length.error);
    EXPECT_NEAR(ax.length_tau.value, ax.length.value / std::abs(r.info.mean_velocity.value), 1e-9);
  }
  const granflow::schema::StatsTable t = gc::to_table(r, "inputs/synthetic/autocorrelation/layer_3");
  for (const char* c : {"lag", "drop", "count", "cx", "cx_err", "cz", "cz_err"})
    EXPECT_NE(t.find(c), nullptr) << c;
  EXPECT_EQ(t.find("cy"), nullptr);
  EXPECT_EQ(t.text.count("unavailable_axes"), 1u);
  EXPECT_TRUE(std::isfinite(t.numbers.at("decay_x_err")));
  EXPECT_EQ(t.numbers.at("decay_z"), r.axes[1].length.value);
}

TEST(Autocorrelation, OneFrameVelocitiesDecayAsExpMinusTOverT) {
  // n = 1 and dt = T/100: r = exp(-t/T) to 0.3 %; the fitted decay time is T.
  const double dt = 1, T = 100, s = 0.03, V = -0.01;
  const gc::Dataset d = ou_dataset(400, 2000, dt, T, s, V, 22);
  gc::AutocorrelationOptions ao;
  ao.scale_frames = 1;
  ao.max_drop = 2.5;
  const gc::AutocorrelationResult r =
      gc::compute_autocorrelation(d, gc::MeanFlow{}, gc::EnsembleOptions{}, ao);
  ASSERT_TRUE(r.available);
  for (const gc::AutocorrelationAxis& ax : r.axes) {
    std::printf("    %c: lambda_tau = %.2f +- %.2f tau (T = %g), fitted to r = 0.2 at %.2f d\n",
                "xyz"[ax.axis], ax.length_tau.value, ax.length_tau.error, T, ax.fit_to_drop);
    EXPECT_LT(std::abs(ax.length_tau.value - T), 3 * ax.length_tau.error + 0.005 * T);
    EXPECT_LT(ax.length_tau.error, 0.1 * T);
    EXPECT_NEAR(ax.fit_to_drop, T * std::log(1 / 0.2) * std::abs(V), 0.3);
  }
}

// ============================================================================================================
// Unavailable statistics and bad input

TEST(Ensemble, ImpossibleStatisticsAreUnavailableTables) {
  WalkSpec spec;
  spec.particles = 20;
  spec.frames = 50;
  const Walks w = random_walks(spec);
  const gc::Dataset d = make_dataset(w.time, w.tracks);
  gc::EnsembleOptions o = walk_options();
  o.start = box({-kInf, kInf}, {-kInf, kInf}, {500, 600});  // nobody there
  o.mean_velocity = -0.25;
  const gc::MsdResult msd = gc::compute_msd(d, w.exact, o, gc::MsdOptions{});
  EXPECT_FALSE(msd.available);
  const auto t = gc::to_table(msd, "inputs/synthetic/msd/layer_9");
  EXPECT_FALSE(t.available);
  EXPECT_FALSE(t.unavailable_reason.empty());
  EXPECT_TRUE(t.columns.empty());
  // No V given and none measurable in R_s: the drop is undefined.
  o.mean_velocity = std::nan("");
  const gc::AutocorrelationResult acf =
      gc::compute_autocorrelation(d, w.exact, o, gc::AutocorrelationOptions{});
  EXPECT_FALSE(acf.available);
  EXPECT_NE(acf.unavailable_reason.find("mean velocity"), std::string::npos) << acf.unavailable_reason;
  // A drop longer than the window.
  gc::DisplacementPdfOptions po;
  po.drops = {100};
  const auto pdfs = gc::displacement_pdfs(d, w.exact, walk_options(), po);
  EXPECT_FALSE(pdfs[0].available);
  EXPECT_FALSE(gc::to_table(pdfs[0], "p").available);
}

TEST(Ensemble, BadOptionsAndFramesThrowInputError) {
  WalkSpec spec;
  spec.particles = 5;
  spec.frames = 20;
  const Walks w = random_walks(spec);
  const gc::Dataset d = make_dataset(w.time, w.tracks);
  auto with = [&](auto change) {
    gc::EnsembleOptions o = walk_options();
    change(o);
    return o;
  };
  EXPECT_THROW(gc::Ensemble(d, w.exact, with([](auto& o) { o.max_gap = -1; })), granflow::InputError);
  EXPECT_THROW(gc::Ensemble(d, w.exact, with([](auto& o) { o.time_tolerance = 0.6; })), granflow::InputError);
  EXPECT_THROW(gc::Ensemble(d, w.exact, with([](auto& o) { o.bootstrap.blocks = 0; })), granflow::InputError);
  gc::MsdOptions mo;
  mo.max_drop = -1;
  EXPECT_THROW(gc::compute_msd(d, w.exact, walk_options(), mo), granflow::InputError);
  mo = {};
  mo.fit_to = 1;  // below fit_from
  EXPECT_THROW(gc::compute_msd(d, w.exact, walk_options(), mo), granflow::InputError);
  gc::AutocorrelationOptions ao;
  ao.scale_frames = 0;
  EXPECT_THROW(gc::compute_autocorrelation(d, w.exact, walk_options(), ao), granflow::InputError);
  ao = {};
  ao.fit_until = 1.5;
  EXPECT_THROW(gc::compute_autocorrelation(d, w.exact, walk_options(), ao), granflow::InputError);
  gc::DisplacementPdfOptions po;
  po.bins = 0;
  EXPECT_THROW(gc::displacement_pdfs(d, w.exact, walk_options(), po), granflow::InputError);
  // Frames off a uniform grid (a stretch at half the interval), named with the field and the frame.
  gc::Dataset bad = d;
  for (std::size_t k = 10; k < bad.time.size(); ++k) bad.time[k] = 10 + 0.5 * (k - 10);
  try {
    gc::Ensemble e(bad, w.exact, walk_options());
    FAIL() << "accepted non-uniform frames";
  } catch (const granflow::InputError& err) {
    EXPECT_EQ(err.field(), "/frames/time");
    EXPECT_NE(std::string(err.what()).find("uniform"), std::string::npos) << err.what();
  }
  // Without x measured and without V given, the drop of a lag cannot be defined.
  gc::Dataset noz = d;
  noz.measured = {false, true, true};
  EXPECT_THROW(gc::Ensemble(noz, w.exact, walk_options()), granflow::InputError);
}
