// Background velocities per frame and per strip, their spectra, and the mean flow (paper sections III B, IV,
// V A; Figs. 5, 7, 8, 9) on synthetic datasets made in memory with known answers: prescribed velocities
// integrated exactly, sinusoidal waves of known amplitude, white noise of known spectrum.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "granflow/compare/Background.hpp"
#include "granflow/compare/Dataset.hpp"
#include "granflow/compare/MeanFlow.hpp"
#include "granflow/compare/Spectrum.hpp"
#include "granflow/schema/Error.hpp"

namespace gc = granflow::compare;
using gc::Vec3;

namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kInf = std::numeric_limits<double>::infinity();

struct Row {
  std::int64_t id;
  Vec3 p;
  bool frozen = false;
};

// A dataset from rows per frame (3 axes unless told otherwise).
gc::Dataset build(const std::vector<double>& time, const std::vector<std::vector<Row>>& frames,
                  std::array<bool, 3> measured = {true, true, true}) {
  gc::Dataset d;
  d.path = "synthetic.h5";
  d.label = "synthetic";
  d.measured = measured;
  d.time = time;
  d.frame_offset.push_back(0);
  for (std::size_t k = 0; k < frames.size(); ++k) {
    d.frame_index.push_back(static_cast<std::int64_t>(k));
    for (const Row& r : frames[k]) {
      d.id.push_back(r.id);
      d.position.push_back(r.p);
      d.diameter.push_back(1.0);
      d.frozen.push_back(r.frozen ? 1 : 0);
    }
    d.frame_offset.push_back(d.id.size());
  }
  gc::index_dataset(d);
  return d;
}

// P particles starting at start[p], moving during interval k with velocity(p, k) (positions integrated
// exactly: x_{k+1} = x_k + v dt_k).
gc::Dataset integrate(const std::vector<double>& time, const std::vector<Vec3>& start,
                      const std::function<Vec3(std::size_t p, std::size_t k)>& velocity,
                      std::array<bool, 3> measured = {true, true, true}, std::vector<bool> frozen = {}) {
  std::vector<std::vector<Row>> frames(time.size());
  std::vector<Vec3> x = start;
  for (std::size_t k = 0; k < time.size(); ++k) {
    for (std::size_t p = 0; p < x.size(); ++p)
      frames[k].push_back({static_cast<std::int64_t>(p), x[p], !frozen.empty() && frozen[p]});
    if (k + 1 == time.size()) break;
    const double dt = time[k + 1] - time[k];
    for (std::size_t p = 0; p < x.size(); ++p) {
      const Vec3 v = velocity(p, k);
      for (int a = 0; a < 3; ++a)
        if (measured[a]) x[p][a] += v[a] * dt;
    }
  }
  return build(time, frames, measured);
}

std::vector<double> uniform_times(std::size_t frames, double t0, double dt) {
  std::vector<double> t(frames);
  for (std::size_t k = 0; k < frames; ++k) t[k] = t0 + static_cast<double>(k) * dt;
  return t;
}

// Particles scattered in 80 < x < 100, |y - yc| < 0.2, 20 < z < 40.
std::vector<Vec3> scatter(std::size_t n, double yc, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> ux(85, 100), uy(-0.2, 0.2), uz(21, 39);
  std::vector<Vec3> p(n);
  for (auto& q : p) q = {ux(rng), yc + uy(rng), uz(rng)};
  return p;
}

const granflow::schema::StatsColumn* column(const granflow::schema::StatsTable& t, const std::string& name) {
  for (const auto& c : t.columns)
    if (c.name == name) return &c;
  return nullptr;
}

gc::Region test_region() {
  gc::Region r;
  r.axis[0] = {60, 110};
  r.axis[2] = {20, 40};
  return r;
}

}  // namespace

// ---------------------------------------------------------------------------------------------------------
// Background velocity per frame interval.

TEST(BackgroundSeries, RecoversPrescribedVelocityExactly) {
  std::mt19937_64 rng(1);
  const auto time = uniform_times(201, 300, 0.5);
  const auto start = scatter(30, 3.18, rng);
  auto v_of = [&](std::size_t k) {
    const double t = 0.5 * (time[k] + time[k + 1]);
    return Vec3{-0.07 + 0.02 * std::sin(0.3 * t), 0.001 * std::cos(t), 0.003};
  };
  const gc::Dataset d = integrate(time, start, [&](std::size_t, std::size_t k) { return v_of(k); });
  gc::BackgroundOptions o;
  o.region = test_region();
  const gc::Layer layer{3, 3.18, 0.3};
  const gc::BackgroundSeries s = gc::background_velocity(d, layer, o);
  ASSERT_TRUE(s.available);
  ASSERT_EQ(s.time.size(), 200u);
  double time_mean = 0, worst = 0;
  for (std::size_t k = 0; k < 200; ++k) {
    EXPECT_DOUBLE_EQ(s.time[k], 0.5 * (time[k] + time[k + 1]));
    EXPECT_EQ(s.count[k], 30);
    for (int a = 0; a < 3; ++a) worst = std::max(worst, std::abs(s.velocity[k][a] - v_of(k)[a]));
    time_mean += v_of(k)[0] / 200;
  }
  EXPECT_LT(worst, 1e-11);
  EXPECT_NEAR(s.mean[0].value, time_mean, 1e-12);
  EXPECT_NEAR(s.mean_particle[0].value, time_mean, 1e-12);
  EXPECT_NEAR(s.mean[2].value, 0.003, 1e-12);
  EXPECT_EQ(s.intervals_used, 200);
  EXPECT_DOUBLE_EQ(s.window_t0, 300);
  EXPECT_DOUBLE_EQ(s.window_t1, 400);

  const auto t = gc::to_table(s, "inputs/synthetic/layer3/background");
  EXPECT_TRUE(t.available);
  for (const char* name : {"t", "vx", "vx_err", "vy", "vz", "count"})
    EXPECT_NE(column(t, name), nullptr) << name;
  EXPECT_EQ(column(t, "vx")->values.size(), 200u);
  EXPECT_NEAR(t.numbers.at("mean_vx"), time_mean, 1e-12);
  EXPECT_EQ(t.text.count("unavailable_axes"), 0u);
}

// Frames weighted equally (the paper's per-frame average, then its time average) versus particles weighted
// equally: intervals alternate between 10 particles at a and 40 particles (10 + 30 short-lived ones) at b.
TEST(BackgroundSeries, OverallMeanWeightsFramesNotParticles) {
  const double a = -0.05, b = -0.09;
  const auto time = uniform_times(101, 0, 1.0);
  std::vector<std::vector<Row>> frames(time.size());
  std::vector<Vec3> x(10);
  for (std::size_t p = 0; p < 10; ++p) x[p] = {90.0 + p, 3.18, 30};
  for (std::size_t k = 0; k < time.size(); ++k) {
    for (std::size_t p = 0; p < 10; ++p) frames[k].push_back({static_cast<std::int64_t>(p), x[p]});
    for (std::size_t p = 0; p < 10; ++p) x[p][0] += (k % 2 == 0 ? a : b);
  }
  // Short-lived particles seen only in frames k, k+1 of the odd intervals k, moving with b.
  for (std::size_t k = 1; k + 1 < time.size(); k += 2)
    for (std::size_t q = 0; q < 30; ++q) {
      const std::int64_t id = 1000 * static_cast<std::int64_t>(k) + static_cast<std::int64_t>(q);
      const Vec3 p{70.0 + 0.5 * q, 3.0, 25};
      frames[k].push_back({id, p});
      frames[k + 1].push_back({id, {p[0] + b, p[1], p[2]}});
    }
  const gc::Dataset d = build(time, frames);
  gc::BackgroundOptions o;
  o.region = test_region();
  const gc::BackgroundSeries s = gc::background_velocity(d, {3, 3.18, 0.3}, o);
  ASSERT_TRUE(s.available);
  EXPECT_EQ(s.count[0], 10);
  EXPECT_EQ(s.count[1], 40);
  EXPECT_NEAR(s.mean[0].value, 0.5 * (a + b), 1e-12);                      // -0.07
  EXPECT_NEAR(s.mean_particle[0].value, (10 * a + 40 * b) / 50.0, 1e-12);  // -0.082
}

// Honest errors: the overall layer mean over 20 seeds of a flow whose background fluctuates (AR(1) waves,
// correlation ~2.5 frames) around V, with particle noise. The spread over seeds matches the reported
// bootstrap error within a factor 1.5, and the error bars cover the truth.
TEST(BackgroundSeries, OverallMeanErrorIsHonestOverSeeds) {
  const double V = -0.0718, sigma_w = 0.01, phi = 0.6, sigma_p = 0.02;
  const auto time = uniform_times(601, 300, 1.0);
  const int seeds = 20;
  std::vector<double> est, err;
  int covered = 0;
  for (int seed = 0; seed < seeds; ++seed) {
    std::mt19937_64 rng(100 + seed);
    std::normal_distribution<double> g(0, 1);
    std::vector<double> w(600);
    double prev = sigma_w * g(rng);
    for (auto& wk : w) wk = prev = phi * prev + std::sqrt(1 - phi * phi) * sigma_w * g(rng);
    const auto start = scatter(20, 3.18, rng);
    std::vector<Vec3> noise(20 * 600);
    for (auto& n : noise) n = {sigma_p * g(rng), 0, sigma_p * g(rng)};
    const gc::Dataset d = integrate(time, start, [&](std::size_t p, std::size_t k) {
      const Vec3& n = noise[k * 20 + p];
      return Vec3{V + w[k] + n[0], 0, n[2]};
    });
    gc::BackgroundOptions o;
    o.region = {};  // the layer only: particles never leave it
    o.t0 = 300;
    o.t1 = 900;
    const gc::BackgroundSeries s = gc::background_velocity(d, {3, 3.18, 0.3}, o);
    ASSERT_TRUE(s.available);
    ASSERT_EQ(s.intervals_used, 600);
    est.push_back(s.mean[0].value);
    err.push_back(s.mean[0].error);
    if (std::abs(s.mean[0].value - V) < 2 * s.mean[0].error) ++covered;
  }
  double m = 0, ss = 0, e2 = 0;
  for (int i = 0; i < seeds; ++i) m += est[i] / seeds;
  for (int i = 0; i < seeds; ++i) ss += (est[i] - m) * (est[i] - m) / (seeds - 1);
  for (int i = 0; i < seeds; ++i) e2 += err[i] * err[i] / seeds;
  const double spread = std::sqrt(ss), reported = std::sqrt(e2);
  // Analytic: the variance of the mean of 600 AR(1) values (long-run variance sigma_w^2 (1 + phi)/(1 - phi))
  // plus that of the particle noise averaged over 20 particles and 600 intervals.
  const double analytic =
      std::sqrt(sigma_w * sigma_w * (1 + phi) / (1 - phi) / 600 + sigma_p * sigma_p / 12000);
  std::printf(
      "overall mean over %d seeds: mean %.6f (truth %.6f), spread %.3g, reported error %.3g (ratio %.2f), "
      "analytic %.3g, %d/%d within 2 sigma\n",
      seeds, m, V, spread, reported, spread / reported, analytic, covered, seeds);
  EXPECT_NEAR(reported / analytic, 1, 0.2);
  EXPECT_GT(spread / reported, 1 / 1.5);
  EXPECT_LT(spread / reported, 1.5);
  EXPECT_NEAR(m, V, 3 * spread / std::sqrt(seeds));
  EXPECT_GE(covered, 17);
}

// |y - y_i| < 0.3 on the midpoint of the two positions; frozen particles never count.
// Particles that stay in the layer through the whole window, each with its own velocity V + u_p (u_p ~
// N(0, 0.01) d/tau: a slow flow in which neighbours keep their speeds), with little noise per frame: the
// layer mean's error is the particle-to-particle scatter / sqrt(P), which every time block shares, so a
// time-block bootstrap alone reports ~0 (issue 16). Over 200 seeds the truth V lies within 1 sigma about 68 %
// of the time and within 2 sigma about 95 %, for the time-weighted and the particle-weighted mean.
TEST(BackgroundSeries, PersistentParticleVelocitiesCoveredOverSeeds) {
  const double V = -0.05, sigma_u = 0.01, sigma_n = 0.0005;
  const auto time = uniform_times(41, 300, 1.0);
  const int seeds = 200, P = 60;
  int in1 = 0, in2 = 0, p_in1 = 0, p_in2 = 0;
  double ratio = 0;
  for (int seed = 0; seed < seeds; ++seed) {
    std::mt19937_64 rng(5000 + seed);
    std::normal_distribution<double> g(0, 1);
    std::vector<double> u(P);
    for (auto& x : u) x = sigma_u * g(rng);
    const auto start = scatter(P, 3.18, rng);
    const gc::Dataset d = integrate(time, start, [&](std::size_t p, std::size_t) {
      return Vec3{V + u[p] + sigma_n * g(rng), 0, 0};
    });
    gc::BackgroundOptions o;
    o.region = {};
    o.bootstrap.resamples = 100;
    o.bootstrap.seed = 77 + seed;
    const gc::BackgroundSeries s = gc::background_velocity(d, {3, 3.18, 0.3}, o);
    ASSERT_TRUE(s.available);
    const double z = std::abs(s.mean[0].value - V) / s.mean[0].error;
    in1 += z < 1;
    in2 += z < 2;
    const double zp = std::abs(s.mean_particle[0].value - V) / s.mean_particle[0].error;
    p_in1 += zp < 1;
    p_in2 += zp < 2;
    ratio += s.mean[0].error / (sigma_u / std::sqrt(P)) / seeds;
  }
  std::printf(
      "persistent velocities: within 1 sigma %.3f, 2 sigma %.3f (particle weighted %.3f, %.3f); error / "
      "(sigma_u / sqrt P) = %.3f\n",
      double(in1) / seeds, double(in2) / seeds, double(p_in1) / seeds, double(p_in2) / seeds, ratio);
  for (double f : {double(in1) / seeds, double(p_in1) / seeds}) {
    EXPECT_GT(f, 0.58);
    EXPECT_LT(f, 0.78);
  }
  for (double f : {double(in2) / seeds, double(p_in2) / seeds}) {
    EXPECT_GT(f, 0.90);
    EXPECT_LT(f, 0.99);
  }
  EXPECT_NEAR(ratio, 1.0, 0.15);
}

TEST(BackgroundSeries, LayerSelectionByMidpoint) {
  const double yc = 2.30, in_v = -0.06, out_v = -0.5;
  const auto time = uniform_times(41, 0, 1.0);
  std::vector<Vec3> start;
  std::vector<bool> frozen;
  std::vector<double> vx;
  std::vector<std::array<double, 2>> y_alt;  // y in even / odd frames (relative to yc)
  auto add = [&](double y0, double y1, double v, bool f) {
    start.push_back({95.0 - start.size() * 0.5, yc + y0, 30});
    y_alt.push_back({y0, y1});
    vx.push_back(v);
    frozen.push_back(f);
  };
  add(0.29, 0.29, in_v, false);     // in
  add(-0.29, -0.29, in_v, false);   // in
  add(0.31, 0.31, out_v, false);    // out
  add(-0.31, -0.31, out_v, false);  // out
  add(0.20, 0.45, out_v, false);    // starts in, midpoint 0.325: out
  add(0.10, 0.45, in_v, false);     // midpoint 0.275: in
  add(0.0, 0.0, 0.0, true);         // frozen wall particle in the layer: out
  std::vector<std::vector<Row>> frames(time.size());
  std::vector<Vec3> x = start;
  for (std::size_t k = 0; k < time.size(); ++k) {
    for (std::size_t p = 0; p < x.size(); ++p) {
      x[p][1] = yc + y_alt[p][k % 2];
      frames[k].push_back({static_cast<std::int64_t>(p), x[p], frozen[p]});
      x[p][0] += vx[p];
    }
  }
  const gc::Dataset d = build(time, frames);
  gc::BackgroundOptions o;
  o.region = test_region();
  const gc::BackgroundSeries s = gc::background_velocity(d, {2, yc, 0.3}, o);
  ASSERT_TRUE(s.available);
  for (std::size_t k = 0; k < s.time.size(); ++k) {
    EXPECT_EQ(s.count[k], 3) << k;
    EXPECT_NEAR(s.velocity[k][0], in_v, 1e-12) << k;
  }
  // Including the frozen particle adds one with v = 0.
  o.include_frozen = true;
  const gc::BackgroundSeries f = gc::background_velocity(d, {2, yc, 0.3}, o);
  EXPECT_EQ(f.count[0], 4);
  EXPECT_NEAR(f.velocity[0][0], 3 * in_v / 4, 1e-12);
}

// A laser sheet in the xz plane at y = 3.5: inside a layer centred at 3.5, outside one at 1.4; vy is never
// reported.
TEST(BackgroundSeries, SheetDatasetUsesTheSheetPosition) {
  std::mt19937_64 rng(3);
  const auto time = uniform_times(51, 0, 0.1);
  auto start = scatter(25, 3.5, rng);
  for (auto& p : start) p[1] = 3.5;  // the unmeasured column holds the sheet position
  gc::Dataset d = integrate(time, start,
                            [](std::size_t, std::size_t k) {
                              return Vec3{-0.05 - 0.001 * k, 0.7, 0.004};
                            },
                            {true, false, true});
  d.label = "experiment";
  d.metadata.source = granflow::schema::Source::Experiment;
  d.metadata.axes = granflow::schema::Axes::XZ;
  d.metadata.sheet = granflow::schema::Sheet{3.5, 0.05};
  gc::BackgroundOptions o;
  o.region = test_region();
  const gc::BackgroundSeries in = gc::background_velocity(d, {3, 3.5, 0.3}, o);
  ASSERT_TRUE(in.available) << in.unavailable_reason;
  for (std::size_t k = 0; k < in.time.size(); ++k) {
    EXPECT_EQ(in.count[k], 25);
    EXPECT_NEAR(in.velocity[k][0], -0.05 - 0.001 * k, 1e-11);
    EXPECT_NEAR(in.velocity[k][2], 0.004, 1e-11);
    EXPECT_TRUE(std::isnan(in.velocity[k][1]));
  }
  EXPECT_TRUE(std::isnan(in.mean[1].value));
  const auto t = gc::to_table(in, "inputs/experiment/layer3/background");
  EXPECT_TRUE(t.available);
  EXPECT_NE(column(t, "vx"), nullptr);
  EXPECT_NE(column(t, "vz"), nullptr);
  EXPECT_EQ(column(t, "vy"), nullptr);
  EXPECT_EQ(t.numbers.count("mean_vy"), 0u);
  ASSERT_EQ(t.text.count("unavailable_axes"), 1u);
  EXPECT_NE(t.text.at("unavailable_axes").find("y is not measured"), std::string::npos);

  const gc::BackgroundSeries out = gc::background_velocity(d, {1, 1.4, 0.3}, o);
  EXPECT_FALSE(out.available);
  EXPECT_NE(out.unavailable_reason.find("sheet at y = 3.5 d lies outside layer 1"), std::string::npos)
      << out.unavailable_reason;
  const auto u = gc::to_table(out, "inputs/experiment/layer1/background");
  EXPECT_FALSE(u.available);
  EXPECT_EQ(u.unavailable_reason, out.unavailable_reason);
  EXPECT_TRUE(u.columns.empty());
}

// Ten strips of 10 d along x (Fig. 8(b)): each sees its own velocity; particles outside |z - 30| < 10 do not
// count.
TEST(BackgroundSeries, StripsSeeTheirOwnVelocities) {
  std::mt19937_64 rng(4);
  std::uniform_real_distribution<double> u(-2, 2), uz(21, 39), uy(-0.2, 0.2);
  const auto time = uniform_times(21, 500, 1.0);  // drops of at most 2 d: nobody changes strip
  std::vector<Vec3> start;
  std::vector<double> vx;
  for (int s = 0; s < 10; ++s)
    for (int i = 0; i < 6 + s; ++i) {  // 6 + s particles in strip s
      start.push_back({5.0 + 10 * s + u(rng), 3.18 + uy(rng), uz(rng)});
      vx.push_back(-0.01 * (s + 1));
    }
  for (int s = 0; s < 10; ++s) {  // outside the z range, fast
    start.push_back({5.0 + 10 * s, 3.18, 45});
    vx.push_back(-0.5);
  }
  const gc::Dataset d = integrate(time, start, [&](std::size_t p, std::size_t) {
    return Vec3{vx[p], 0, 0.001};
  });
  gc::BackgroundOptions o;
  o.region.axis[2] = {20, 40};
  const gc::StripBackground sb = gc::strip_background_velocity(d, {3, 3.18, 0.3}, o, {});
  ASSERT_EQ(sb.series.size(), 10u);
  for (int s = 0; s < 10; ++s) {
    const auto& series = sb.series[static_cast<std::size_t>(s)];
    ASSERT_TRUE(series.available);
    EXPECT_DOUBLE_EQ(sb.interval[s].lo, 10.0 * s);
    EXPECT_EQ(series.count[7], 6 + s);
    EXPECT_NEAR(series.velocity[7][0], -0.01 * (s + 1), 1e-12);
    EXPECT_NEAR(series.mean[0].value, -0.01 * (s + 1), 1e-12);
  }
  const auto tables = gc::to_tables(sb, "inputs/synthetic/strips");
  ASSERT_EQ(tables.size(), 10u);
  EXPECT_EQ(tables[3].path, "inputs/synthetic/strips/strip4");
  EXPECT_DOUBLE_EQ(tables[3].numbers.at("x_lo"), 30);
  EXPECT_DOUBLE_EQ(tables[3].numbers.at("x_hi"), 40);
  gc::StripOptions bad;
  bad.width = 0;
  EXPECT_THROW(gc::strip_background_velocity(d, {3, 3.18, 0.3}, o, bad), granflow::InputError);
}

// ---------------------------------------------------------------------------------------------------------
// Spectra.

// v_x = V0 + A sin(2 pi k0 n / N) on many particles: |V_0| = N |V0|, |V_k0| = N A / 2, nothing else; in the
// segments (k0 a multiple of S) the peak is L A / 2 at mode k0 / S.
TEST(Spectrum, SinusoidPeakHasKnownMagnitude) {
  const std::size_t N = 2048;
  const int k0 = 40;
  const double V0 = -0.07, A = 0.02, dt = 0.05;
  const auto time = uniform_times(N + 1, 500, dt);
  std::mt19937_64 rng(5);
  const gc::Dataset d = integrate(time, scatter(6, 3.18, rng), [&](std::size_t, std::size_t n) {
    return Vec3{V0 + A * std::sin(2 * kPi * k0 * static_cast<double>(n) / N), 0, 0};
  });
  gc::BackgroundOptions o;
  o.region = test_region();
  const gc::BackgroundSeries s = gc::background_velocity(d, {3, 3.18, 0.3}, o);
  const gc::Spectrum sp = gc::velocity_spectrum(s);
  ASSERT_TRUE(sp.available) << sp.unavailable_reason;
  EXPECT_EQ(sp.n, N);
  EXPECT_EQ(sp.filled, 0);
  ASSERT_EQ(sp.mode.size(), 401u);
  const auto& m = sp.magnitude[0];
  EXPECT_NEAR(m[0] / (N * std::abs(V0)), 1, 1e-9);
  EXPECT_NEAR(m[k0] / (N * A / 2), 1, 1e-9);
  double other = 0;
  for (std::size_t k = 1; k < m.size(); ++k)
    if (k != static_cast<std::size_t>(k0)) other = std::max(other, m[k]);
  EXPECT_LT(other, 1e-9 * N * A / 2);
  EXPECT_NEAR(sp.frequency[k0], k0 / (N * dt), 1e-12);
  EXPECT_NEAR(sp.period[k0], N * dt / k0, 1e-9);
  EXPECT_LT(sp.magnitude[1][k0], 1e-9);  // no y motion at all
  // Segments: L = 256, the wave at segment mode 5 with L A / 2 in every segment (zero spread).
  ASSERT_EQ(sp.segment_length, 256u);
  EXPECT_NEAR(sp.segment_magnitude[0][5] / (256 * A / 2), 1, 1e-9);
  EXPECT_LT(sp.segment_magnitude_err[0][5], 1e-9 * 256 * A / 2);
  // The low-level DFT on the analytic series gives the same.
  std::vector<double> v(N);
  for (std::size_t n = 0; n < N; ++n) v[n] = V0 + A * std::sin(2 * kPi * k0 * static_cast<double>(n) / N);
  const auto direct = gc::dft_magnitudes(v, 400);
  EXPECT_NEAR(direct[k0] / m[k0], 1, 1e-9);

  const auto t = gc::to_table(sp, "inputs/synthetic/layer3/spectrum");
  for (const char* name : {"mode", "frequency", "period", "vx", "vy", "vz"})
    EXPECT_NE(column(t, name), nullptr);
  const auto ts = gc::to_segmented_table(sp, "inputs/synthetic/layer3/spectrum_averaged");
  for (const char* name : {"mode", "frequency", "vx", "vx_err", "vy_err", "vz_err"})
    EXPECT_NE(column(ts, name), nullptr);
  EXPECT_EQ(ts.numbers.count("band_ratio_x"), 1u);
}

// A wave in x (in the band 0.1..0.5 /tau) over particle noise in all three components: the band ratio of x
// is >> 1, those of y and z (pure noise) are 1 within their errors.
TEST(Spectrum, WaveBandRatioSeparatesWavesFromNoise) {
  const std::size_t N = 8192, P = 20;
  const int k0 = 24;  // 0.293 /tau
  const double dt = 0.01, A = 0.02, sigma = 0.05;
  const auto time = uniform_times(N + 1, 500, dt);
  std::mt19937_64 rng(6);
  std::normal_distribution<double> g(0, sigma);
  std::vector<Vec3> noise(N * P);
  for (auto& n : noise) n = {g(rng), g(rng), g(rng)};
  gc::BackgroundOptions o;  // the layer only
  const gc::Dataset d = integrate(time, scatter(P, 3.18, rng), [&](std::size_t p, std::size_t n) {
    const Vec3& e = noise[n * P + p];
    return Vec3{-0.07 + A * std::sin(2 * kPi * k0 * static_cast<double>(n) / N) + e[0], e[1], e[2]};
  });
  const gc::Spectrum sp = gc::velocity_spectrum(gc::background_velocity(d, {3, 3.18, 0.3}, o));
  ASSERT_TRUE(sp.available) << sp.unavailable_reason;
  EXPECT_EQ(sp.wave_modes[0], 2);  // segment of 1024 points, 10.24 tau: modes 2..5 and 16..40
  EXPECT_EQ(sp.wave_modes[1], 5);
  EXPECT_EQ(sp.noise_modes[0], 16);
  EXPECT_EQ(sp.noise_modes[1], 40);
  std::printf("band ratios: x %.3f +- %.3f, y %.3f +- %.3f, z %.3f +- %.3f (full DFT: %.3f %.3f %.3f)\n",
              sp.band_ratio[0].value, sp.band_ratio[0].error, sp.band_ratio[1].value, sp.band_ratio[1].error,
              sp.band_ratio[2].value, sp.band_ratio[2].error, sp.band_ratio_full[0], sp.band_ratio_full[1],
              sp.band_ratio_full[2]);
  EXPECT_GT(sp.band_ratio[0].value, 5);
  EXPECT_GT(sp.band_ratio[0].value - 1, 10 * sp.band_ratio[0].error);
  for (int a : {1, 2}) {
    EXPECT_LT(sp.band_ratio[a].error, 0.2);
    EXPECT_NEAR(sp.band_ratio[a].value, 1, 3 * sp.band_ratio[a].error) << "xyz"[a];
  }
  // The x peak in the full DFT: N A / 2 above the noise floor sqrt(N) sigma / sqrt(P).
  EXPECT_NEAR(sp.magnitude[0][k0] / (N * A / 2), 1, 5 * std::sqrt(N) * sigma / std::sqrt(P) / (N * A / 2));
}

// White noise of standard deviation s: the segment-averaged |V_j| is sqrt(pi L / 4) s for every mode, and the
// band-ratio error is honest: its spread over 50 seeds matches the reported bootstrap error within 1.5.
TEST(Spectrum, NoiseLevelAndHonestBandRatioError) {
  const std::size_t N = 8192;
  const double s = 0.01, dt = 0.01;
  const int seeds = 50;
  std::vector<double> ratio, err;
  double level = 0;
  for (int seed = 0; seed < seeds; ++seed) {
    std::mt19937_64 rng(200 + seed);
    std::normal_distribution<double> g(0, s);
    gc::BackgroundSeries series;
    series.label = "noise";
    series.measured = {true, false, false};
    for (std::size_t n = 0; n < N; ++n) {
      series.time.push_back((n + 0.5) * dt);
      series.dt.push_back(dt);
      series.velocity.push_back({-0.05 + g(rng), NAN, NAN});
      series.count.push_back(10);
    }
    const gc::Spectrum sp = gc::velocity_spectrum(series);
    ASSERT_TRUE(sp.available);
    ratio.push_back(sp.band_ratio[0].value);
    err.push_back(sp.band_ratio[0].error);
    double mean = 0;
    for (std::size_t j = 1; j < 512; ++j) mean += sp.segment_magnitude[0][j] / 511;
    level += mean / seeds;
    EXPECT_TRUE(std::isnan(sp.band_ratio[1].value));
  }
  const double expected = std::sqrt(kPi * 1024 / 4) * s;  // Rayleigh mean of |V_j|, E|V_j|^2 = L s^2
  double m = 0, ss = 0, e2 = 0;
  for (int i = 0; i < seeds; ++i) m += ratio[i] / seeds;
  for (int i = 0; i < seeds; ++i) ss += (ratio[i] - m) * (ratio[i] - m) / (seeds - 1);
  for (int i = 0; i < seeds; ++i) e2 += err[i] * err[i] / seeds;
  std::printf("noise level %.5f (expected %.5f); band ratio %.3f, spread %.3f, reported %.3f\n", level,
              expected, m, std::sqrt(ss), std::sqrt(e2));
  EXPECT_NEAR(level / expected, 1, 0.01);
  EXPECT_NEAR(m, 1, 3 * std::sqrt(ss / seeds));
  EXPECT_GT(std::sqrt(ss / e2), 1 / 1.5);
  EXPECT_LT(std::sqrt(ss / e2), 1.5);
}

// A missing frame makes the series non-uniform: the spectrum is unavailable and names the gap; a window
// that avoids it is fine.
TEST(Spectrum, NonUniformSpacingIsRefusedNamingTheGap) {
  std::vector<double> time;
  for (int k = 0; k <= 400; ++k)
    if (k != 201) time.push_back(k * 0.01);  // frame at t = 2.01 missing: interval 2.00 -> 2.02
  std::mt19937_64 rng(7);
  const gc::Dataset d = integrate(time, scatter(5, 3.18, rng), [](std::size_t, std::size_t) {
    return Vec3{-0.07, 0, 0};
  });
  gc::BackgroundOptions o;
  const gc::BackgroundSeries s = gc::background_velocity(d, {3, 3.18, 0.3}, o);
  ASSERT_TRUE(s.available);
  const gc::Spectrum sp = gc::velocity_spectrum(s);
  EXPECT_FALSE(sp.available);
  EXPECT_NE(sp.unavailable_reason.find("from t = 2 to 2.02 tau lasts 0.02 tau"), std::string::npos)
      << sp.unavailable_reason;
  const auto t = gc::to_table(sp, "inputs/synthetic/layer3/spectrum");
  EXPECT_FALSE(t.available);
  EXPECT_EQ(t.unavailable_reason, sp.unavailable_reason);
  gc::SpectrumOptions window;
  window.t1 = 1.999;
  window.modes = 50;
  EXPECT_TRUE(gc::velocity_spectrum(s, window).available);
  gc::SpectrumOptions bad;
  bad.segments = 1;
  EXPECT_THROW(gc::velocity_spectrum(s, bad), granflow::InputError);
}

// Empty intervals are filled by linear interpolation and counted; too many make the spectrum unavailable.
TEST(Spectrum, EmptyIntervalsAreInterpolatedAndCounted) {
  const std::size_t N = 4096;
  const int k0 = 16;
  const double A = 0.02;
  gc::BackgroundSeries series;
  series.label = "gappy";
  series.measured = {true, true, true};
  for (std::size_t n = 0; n < N; ++n) {
    series.time.push_back((n + 0.5) * 0.01);
    series.dt.push_back(0.01);
    series.velocity.push_back({A * std::sin(2 * kPi * k0 * static_cast<double>(n) / N), 0, 0});
    series.count.push_back(5);
  }
  for (std::size_t n : {0ul, 100ul, 101ul, 102ul, 2000ul, 3000ul, 4095ul}) {
    series.velocity[n] = {NAN, NAN, NAN};
    series.count[n] = 0;
  }
  const gc::Spectrum sp = gc::velocity_spectrum(series);
  ASSERT_TRUE(sp.available) << sp.unavailable_reason;
  EXPECT_EQ(sp.filled, 7);
  EXPECT_EQ(sp.longest_fill, 3);
  // Interpolating a slow sinusoid at 7 of 4096 points changes the peak by far less than 7/4096.
  EXPECT_NEAR(sp.magnitude[0][k0] / (N * A / 2), 1, 1e-4);
  for (std::size_t n = 0; n < 300; ++n) {
    series.velocity[n] = {NAN, NAN, NAN};
    series.count[n] = 0;
  }
  const gc::Spectrum none = gc::velocity_spectrum(series);
  EXPECT_FALSE(none.available);
  EXPECT_NE(none.unavailable_reason.find("max_filled_fraction"), std::string::npos)
      << none.unavailable_reason;
}

// ---------------------------------------------------------------------------------------------------------
// Mean flow (MeanFlow.cpp).

// Homogeneous per frame: a prescribed uniform, time-dependent velocity is recovered per interval, and
// advect() gives the exact displacement, also for unequal frame intervals.
TEST(MeanFlow, HomogeneousRecoversUniformVelocityAndAdvectsExactly) {
  std::vector<double> time{0};
  for (int k = 1; k <= 60; ++k) time.push_back(time.back() + (k % 3 == 0 ? 0.2 : 0.1));
  auto v_of = [](std::size_t k) { return Vec3{-0.07 + 0.03 * std::sin(0.5 * k), 0.002 * std::cos(k), 0.01}; };
  std::mt19937_64 rng(8);
  const auto start = scatter(40, 3.18, rng);
  const gc::Dataset d = integrate(time, start, [&](std::size_t, std::size_t k) { return v_of(k); });
  gc::MeanFlowOptions o;
  o.kind = gc::MeanFlowKind::Homogeneous;
  o.region = test_region().with_layer(3.18, 0.3);
  const gc::MeanFlow f = gc::estimate_mean_flow(d, o);
  ASSERT_EQ(f.temporal.size(), 60u);
  for (std::size_t k = 0; k < 60; ++k)
    for (int a = 0; a < 3; ++a) EXPECT_NEAR(f.velocity({90, 3.18, 30}, k)[a], v_of(k)[a], 1e-11);
  // advect from frame 5 to 47 equals the displacement of every particle.
  for (std::size_t p : {0ul, 17ul, 39ul}) {
    const Vec3 disp = f.advect(d.position[d.frame_offset[5] + p], 5, 47, d.time);
    for (int a = 0; a < 3; ++a)
      EXPECT_NEAR(disp[a], d.position[d.frame_offset[47] + p][a] - d.position[d.frame_offset[5] + p][a],
                  1e-11);
  }
  const Vec3 none = f.advect({90, 3.18, 30}, 7, 7, d.time);
  EXPECT_EQ(none[0], 0);
}

// Spatial: v_x = u(x, z) + w(t) with u linear. Box averages of a linear field on a lattice symmetric in each
// box are its values at the box centres, bilinear interpolation of a linear field is exact, and the per-frame
// correction restores w(t): velocity(p, k) = u(p) + w_k between the outer box centres, up to the field's
// change over the particles' drift (|grad u| x drift).
TEST(MeanFlow, SpatialRecoversLinearFieldPlusTemporalCorrection) {
  const double bx = -0.002, bz = 0.001;
  auto u = [&](double x, double z) { return -0.05 + bx * (x - 90) + bz * (z - 30.5); };
  auto w = [](std::size_t k) { return 0.01 * std::sin(0.7 * k); };
  const auto time = uniform_times(21, 0, 0.1);
  std::vector<Vec3> start;
  for (int i = 0; i < 40; ++i)
    for (int j = 0; j < 42; ++j) start.push_back({80.25 + 0.5 * i, 3.0, 20.25 + 0.5 * j});
  std::vector<Vec3> x = start;
  // Velocity from the position at the start of each interval (integrate() evaluates it there).
  std::vector<std::vector<Row>> frames(time.size());
  double drift = 0;
  for (std::size_t k = 0; k < time.size(); ++k) {
    for (std::size_t p = 0; p < x.size(); ++p) frames[k].push_back({static_cast<std::int64_t>(p), x[p]});
    if (k + 1 == time.size()) break;
    for (auto& q : x) {
      const double dx = (u(q[0], q[2]) + w(k)) * 0.1;
      q[0] += dx;
    }
  }
  for (std::size_t p = 0; p < x.size(); ++p) drift = std::max(drift, std::abs(x[p][0] - start[p][0]));
  const gc::Dataset d = build(time, frames);
  gc::MeanFlowOptions o;
  o.kind = gc::MeanFlowKind::Spatial;
  o.region.axis[0] = {80, 100};
  o.region.axis[1] = {2.7, 3.3};
  o.region.axis[2] = {20, 41};
  const gc::MeanFlow f = gc::estimate_mean_flow(d, o);
  ASSERT_EQ(f.n0, 4);
  ASSERT_EQ(f.n1, 7);
  EXPECT_DOUBLE_EQ(f.origin0, 82.5);
  EXPECT_DOUBLE_EQ(f.origin1, 21.5);
  double worst = 0, worst_field_only = 0;
  for (std::size_t k = 0; k < 20; ++k)
    for (double px = 82.5; px <= 97.5; px += 1.25)
      for (double pz = 21.5; pz <= 39.5; pz += 1.5) {
        const Vec3 v = f.velocity({px, 3.0, pz}, k);
        worst = std::max(worst, std::abs(v[0] - (u(px, pz) + w(k))));
        worst_field_only =
            std::max(worst_field_only, std::abs(f.spatial({px, 3.0, pz})[0] - (u(px, pz) + w(k))));
        EXPECT_NEAR(v[2], 0, 1e-12);
      }
  const double tolerance = std::abs(bx) * drift;
  std::printf(
      "spatial mean flow: worst |v - (u + w)| = %.3g d/tau (tolerance |du/dx| x drift = %.3g; field range "
      "%.3g)\n",
      worst, tolerance, std::abs(bx) * 15 + std::abs(bz) * 18);
  EXPECT_LT(worst, tolerance);
  // Without the temporal correction the wave (w varies by 0.02 over the frames) would be missed.
  EXPECT_GT(worst_field_only, 10 * tolerance);
  gc::MeanFlowOptions unbounded = o;
  unbounded.region.axis[2] = {};
  EXPECT_THROW(gc::estimate_mean_flow(d, unbounded), granflow::InputError);
  gc::MeanFlowOptions zero_box = o;
  zero_box.box0 = 0;
  EXPECT_THROW(gc::estimate_mean_flow(d, zero_box), granflow::InputError);
}
