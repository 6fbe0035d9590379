// Velocity profiles, number density, layer positions, shear rates per layer and the top surface
// (compare/Profiles.hpp, compare/Layers.hpp; paper section III, Figs. 3, 4, 14) against known answers on
// synthetic datasets made in memory: a prescribed shear profile, Gaussian layers, a uniform gas, a bidisperse
// packing, a laser-sheet file and a draining box. Tolerances come from the reported error bars (and the
// error bars themselves are checked against the scatter over seeds) or are exact.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include "granflow/compare/Dataset.hpp"
#include "granflow/compare/Layers.hpp"
#include "granflow/compare/Profiles.hpp"
#include "granflow/schema/Error.hpp"

using namespace granflow;
using namespace granflow::compare;

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// Builds a Dataset frame by frame; done() indexes it.
struct Builder {
  Dataset d;
  explicit Builder(std::string label = "synthetic") {
    d.label = std::move(label);
    d.path = d.label + ".h5";
    d.measured = {true, true, true};
    d.metadata.source = schema::Source::Simulation;
    d.metadata.axes = schema::Axes::XYZ;
    d.frame_offset = {0};
  }
  void frame(double t) {
    if (!d.time.empty()) d.frame_offset.push_back(d.id.size());
    d.time.push_back(t);
    d.frame_index.push_back(static_cast<std::int64_t>(d.time.size()) - 1);
  }
  void row(std::int64_t id, const Vec3& p, double diameter = 1.0, bool frozen = false) {
    d.id.push_back(id);
    d.position.push_back(p);
    d.diameter.push_back(diameter);
    d.frozen.push_back(frozen ? 1 : 0);
  }
  Dataset done() {
    d.frame_offset.push_back(d.id.size());
    index_dataset(d);
    return std::move(d);
  }
};

// ---------------------------------------------------------------------------------------------------------
// Prescribed shear: particles on a lattice in y (y_j = 0.1 j + 0.03 d, j = 0..119, each lattice point at the
// centre of a 0.02 d bin) moving down with v_x(y) = -v0 (1 - exp(-y / l)) plus independent Gaussian noise of
// sigma per displacement; y stays fixed, z is random.
constexpr double kV0 = 0.08, kL = 2.0, kSigma = 0.01, kDt = 1.0;
constexpr int kLattice = 120, kPerPoint = 10, kFrames = 101;
double lattice_y(int j) {
  return 0.1 * j + 0.03;
}
double shear_vx(double y) {
  return -kV0 * (1 - std::exp(-y / kL));
}

// With random_points each particle sits at a lattice point drawn at random (kPerPoint per point on
// average), as the particles of a packing sample y: the same particles in every frame, so the mix of lattice
// points in a bin is sampling noise that every time block shares (a time-block bootstrap alone misses it);
// without, exactly kPerPoint per point (a fixed design: the exact counts).
Dataset shear_dataset(std::uint64_t seed, bool random_points = true) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, kSigma);
  std::uniform_real_distribution<double> uz(0.0, 20.0), ux(80.0, 100.0);
  std::uniform_int_distribution<int> point(0, kLattice - 1);
  const int N = kLattice * kPerPoint;
  std::vector<Vec3> p(N);
  for (int i = 0; i < N; ++i)
    p[i] = {ux(rng), lattice_y(random_points ? point(rng) : i / kPerPoint), uz(rng)};
  Builder b;
  for (int k = 0; k < kFrames; ++k) {
    b.frame(k * kDt);
    for (int i = 0; i < N; ++i) {
      b.row(i, p[i]);
      p[i][0] += (shear_vx(p[i][1]) + noise(rng)) * kDt;
    }
  }
  return b.done();
}

ProfileOptions shear_profile_options() {
  ProfileOptions o;
  o.region.axis[1] = {0, 12};
  return o;
}

// The exact mean of v_x over the lattice points in (lo, hi).
double lattice_mean(double lo, double hi) {
  double s = 0;
  int n = 0;
  for (int j = 0; j < kLattice; ++j)
    if (lattice_y(j) > lo && lattice_y(j) < hi) {
      s += shear_vx(lattice_y(j));
      ++n;
    }
  return n ? s / n : std::nan("");
}

// Independent evaluation of the paper's shear-rate definition on the noiseless lattice profile: the slope of
// the least-squares line through (y_k, v_x(y_k)) for the lattice points within 1 d of y_j (equal counts per
// point), averaged over the lattice points of the layer (equal density).
double expected_layer_dvx_dy(const Layer& layer) {
  double sum = 0;
  int n = 0;
  for (int j = 0; j < kLattice; ++j) {
    if (!layer.y().contains(lattice_y(j))) continue;
    double W = 0, Sy = 0, Sv = 0, Syy = 0, Syv = 0;
    for (int k = std::max(0, j - 10); k <= std::min(kLattice - 1, j + 10); ++k) {
      const double y = lattice_y(k), v = shear_vx(y);
      W += 1;
      Sy += y;
      Sv += v;
      Syy += y * y;
      Syv += y * v;
    }
    sum += (W * Syv - Sy * Sv) / (W * Syy - Sy * Sy);
    ++n;
  }
  return sum / n;
}

// The continuum value of the same definition: the regression over +-h of v0/l e^{-y/l} gives
// dv/dy * 3 (a cosh a - sinh a) / a^3 with a = h / l, and the layer mean over |y - y_i| < w multiplies by
// sinh(b) / b with b = w / l. Negative (v_x grows in magnitude with y).
double continuum_layer_dvx_dy(const Layer& layer) {
  const double a = 1.0 / kL, b = layer.half_width / kL;
  return -(kV0 / kL) * std::exp(-layer.centre / kL) * 3 * (a * std::cosh(a) - std::sinh(a)) / (a * a * a) *
         std::sinh(b) / b;
}

}  // namespace

TEST(VelocityProfile, PrescribedShearProfileRecoveredWithHonestErrors) {
  double z2 = 0;
  int nz = 0, worst_bin = 0;
  double worst = 0;
  for (std::uint64_t seed = 1; seed <= 5; ++seed) {
    const Dataset data = shear_dataset(seed);
    const VelocityProfile p = velocity_profile(data, shear_profile_options());
    ASSERT_TRUE(p.available) << p.unavailable_reason;
    ASSERT_EQ(p.centre.size(), 48u);  // 0 < y < 12 in 0.25 d bins (Fig. 3a)
    EXPECT_DOUBLE_EQ(p.bin, 0.25);
    for (std::size_t i = 0; i < p.centre.size(); ++i) {
      const double lo = p.range.lo + i * p.bin, expected = lattice_mean(lo, lo + p.bin);
      ASSERT_TRUE(std::isfinite(p.error[i]) && p.error[i] > 0);
      const double z = (p.value[i] - expected) / p.error[i];
      z2 += z * z;
      ++nz;
      if (std::abs(z) > worst) {
        worst = std::abs(z);
        worst_bin = static_cast<int>(i);
      }
    }
  }
  const double chi2 = z2 / nz;
  std::printf("velocity profile: %d bins over 5 seeds, mean z^2 = %.3f, worst |z| = %.2f (bin %d)\n", nz,
              chi2, worst, worst_bin);
  // Honest errors: mean z^2 near 1 (a bootstrap error from 20 blocks scatters by ~16 %).
  EXPECT_GT(chi2, 0.7);
  EXPECT_LT(chi2, 1.4);
  EXPECT_LT(worst, 4.5);
}

TEST(VelocityProfile, CountsAndTableColumns) {
  const Dataset data = shear_dataset(11, false);
  const VelocityProfile p = velocity_profile(data, shear_profile_options());
  ASSERT_TRUE(p.available);
  // Bin [0, 0.25) holds the lattice points 0.03, 0.13, 0.23: 3 * 10 particles * 100 intervals.
  EXPECT_EQ(p.count[0], 3000);
  EXPECT_EQ(p.count[1], 2000);
  const schema::StatsTable t = to_table(p, "inputs/sim/profile/vx_y");
  ASSERT_TRUE(t.available);
  ASSERT_NE(t.find("y"), nullptr);
  ASSERT_NE(t.find("vx"), nullptr);
  ASSERT_NE(t.find("vx_err"), nullptr);
  ASSERT_NE(t.find("count"), nullptr);
  EXPECT_EQ(t.find("vx")->unit, "d/tau");
  EXPECT_EQ(t.text.at("region"), "0 < y < 12");
  // Without a bounded range the data's extent, in whole bins: 0.03..11.93 d -> 0 < y < 12.
  const VelocityProfile all = velocity_profile(data, ProfileOptions{});
  EXPECT_DOUBLE_EQ(all.range.lo, 0);
  EXPECT_DOUBLE_EQ(all.range.hi, 12);
  EXPECT_EQ(all.value.size(), 48u);
  EXPECT_EQ(t.text.at("normalisation"), "none");
  EXPECT_NE(t.text.at("method").find("two-way bootstrap over time and particles: 20 time blocks"),
            std::string::npos);
  EXPECT_DOUBLE_EQ(t.numbers.at("bin"), 0.25);
}

TEST(VelocityProfile, Normalisations) {
  const Dataset data = shear_dataset(3);
  ProfileOptions o = shear_profile_options();
  const VelocityProfile raw = velocity_profile(data, o);

  // Bulk: v / |<v> over 6 < y < 10| (paper III D); the scale is the mean over the displacements there.
  o.normalisation = ProfileNormalisation::Bulk;
  const VelocityProfile bulk = velocity_profile(data, o);
  ASSERT_TRUE(bulk.available) << bulk.unavailable_reason;
  const double bulk_true = std::abs(lattice_mean(6, 10));
  std::printf("bulk scale %.6f +- %.6f (true %.6f)\n", bulk.scale.value, bulk.scale.error, bulk_true);
  EXPECT_NEAR(bulk.scale.value, bulk_true, 4 * bulk.scale.error);
  EXPECT_GT(bulk.scale.error, 0);
  double ratio_sum = 0;
  int ratios = 0;
  for (std::size_t i = 0; i < raw.value.size(); ++i) {
    EXPECT_NEAR(bulk.value[i] * bulk.scale.value, raw.value[i], 1e-12);
    // Outside the bulk range the bin and the scale are independent: the normalised error is the raw error
    // over the scale, times sqrt(1 + (v/s)^2 (sd_s/sd_v)^2) ~ 1.03 here, give or take the sample
    // correlation of 20 blocks (+-0.23 -> +-8 %).
    if (raw.centre[i] < 6 || raw.centre[i] > 10) {
      const double r = bulk.error[i] * bulk.scale.value / raw.error[i];
      EXPECT_GT(r, 0.75);
      EXPECT_LT(r, 1.35);
      ratio_sum += r;
      ++ratios;
    }
  }
  std::printf("bulk-normalised error / (raw error / scale) outside the bulk: mean %.3f over %d bins\n",
              ratio_sum / ratios, ratios);
  EXPECT_GT(ratio_sum / ratios, 0.97);
  EXPECT_LT(ratio_sum / ratios, 1.12);
  EXPECT_NE(to_table(bulk, "p").text.at("normalisation_detail").find("6 < y < 10"), std::string::npos);
  EXPECT_EQ(to_table(bulk, "p").find("vx")->unit, "1");

  // Max: the largest |mean| becomes 1.
  o.normalisation = ProfileNormalisation::Max;
  const VelocityProfile mx = velocity_profile(data, o);
  double biggest = 0, raw_biggest = 0;
  for (std::size_t i = 0; i < raw.value.size(); ++i) {
    biggest = std::max(biggest, std::abs(mx.value[i]));
    raw_biggest = std::max(raw_biggest, std::abs(raw.value[i]));
  }
  EXPECT_DOUBLE_EQ(biggest, 1.0);
  EXPECT_NEAR(mx.scale.value, raw_biggest, 1e-15);

  // Value: v / value, errors scale exactly (same resamples).
  o.normalisation = ProfileNormalisation::Value;
  o.value = -0.0756;
  const VelocityProfile val = velocity_profile(data, o);
  for (std::size_t i = 0; i < raw.value.size(); ++i) {
    EXPECT_NEAR(val.value[i], raw.value[i] / -0.0756, 1e-12);
    EXPECT_NEAR(val.error[i], raw.error[i] / 0.0756, 1e-12);
  }
  EXPECT_EQ(val.scale.error, 0);

  // A bulk range without displacements cannot normalise.
  o.normalisation = ProfileNormalisation::Bulk;
  o.bulk = {20, 30};
  const VelocityProfile none = velocity_profile(data, o);
  EXPECT_FALSE(none.available);
  EXPECT_NE(none.unavailable_reason.find("20 < y < 30"), std::string::npos);
  EXPECT_FALSE(to_table(none, "p").available);

  // Bad options name the option.
  o.normalisation = ProfileNormalisation::Value;
  o.value = 0;
  EXPECT_THROW(velocity_profile(data, o), InputError);
  o = shear_profile_options();
  o.bin = -1;
  EXPECT_THROW(velocity_profile(data, o), InputError);
  o.bin = 0;
  o.coordinate = 3;
  EXPECT_THROW(velocity_profile(data, o), InputError);
}

TEST(VelocityProfile, EmptyBinsAreNaNWithZeroCount) {
  const Dataset data = shear_dataset(4);
  ProfileOptions o = shear_profile_options();
  o.region.axis[1] = {0, 14};  // the lattice ends at 11.93 d
  const VelocityProfile p = velocity_profile(data, o);
  ASSERT_EQ(p.centre.size(), 56u);
  EXPECT_TRUE(std::isnan(p.value.back()));
  EXPECT_TRUE(std::isnan(p.error.back()));
  EXPECT_EQ(p.count.back(), 0);
}

TEST(ShearRate, PerLayerLocalLinearRecoveredWithHonestErrors) {
  const std::vector<Layer> layers = paper_flowing_layers();
  double z2 = 0;
  int nz = 0;
  for (std::uint64_t seed = 21; seed <= 26; ++seed) {
    const Dataset data = shear_dataset(seed);
    ShearOptions o;
    o.region.axis[1] = {0, 12};
    const ShearRates r = shear_rates(data, layers, o);
    ASSERT_TRUE(r.available) << r.unavailable_reason;
    ASSERT_EQ(r.method, ShearMethod::LocalLinear);  // auto: a simulation
    ASSERT_EQ(r.layers.size(), 4u);
    for (std::size_t l = 0; l < 4; ++l) {
      const double expected = expected_layer_dvx_dy(layers[l]);
      const LayerShear& s = r.layers[l];
      const double z = (s.dvx_dy.value - expected) / s.dvx_dy.error;
      z2 += z * z;
      ++nz;
      EXPECT_NEAR(s.shear_rate.value, std::abs(s.dvx_dy.value), 0);
      EXPECT_LT(s.dvx_dy.value, 0);
      EXPECT_LT(std::abs(z), 4.5) << "layer " << l + 1;
      // The continuum form of the definition (the lattice is a 0.1 d discretisation of it).
      EXPECT_NEAR(s.dvx_dy.value, continuum_layer_dvx_dy(layers[l]),
                  0.005 * std::abs(continuum_layer_dvx_dy(layers[l])) + 4 * s.dvx_dy.error);
      if (seed == 21)
        std::printf("layer %zu: dvx/dy = %.6f +- %.6f (definition %.6f, continuum %.6f, dv/dy at y_i %.6f)\n",
                    l + 1, s.dvx_dy.value, s.dvx_dy.error, expected, continuum_layer_dvx_dy(layers[l]),
                    -kV0 / kL * std::exp(-layers[l].centre / kL));
    }
  }
  const double chi2 = z2 / nz;
  std::printf("shear rate per layer: mean z^2 = %.3f over %d (6 seeds x 4 layers)\n", chi2, nz);
  EXPECT_GT(chi2, 0.35);  // chi^2_24 / 24: 1 +- 0.29
  EXPECT_LT(chi2, 2.0);
}

TEST(ShearRate, PolynomialForSparseProfilesAndTables) {
  const Dataset data = shear_dataset(31);
  const std::vector<Layer> layers = paper_flowing_layers();
  ShearOptions o;
  o.region.axis[1] = {0, 12};
  o.method = ShearMethod::Polynomial;
  const ShearRates r = shear_rates(data, layers, o);
  ASSERT_TRUE(r.available);
  EXPECT_DOUBLE_EQ(r.bin, 0.25);
  ASSERT_EQ(r.y.size(), 48u);
  for (std::size_t l = 0; l < 4; ++l) {
    // The polynomial's derivative against the exact dv/dy averaged over the layer's bins (an 8th-order
    // polynomial represents e^{-y/2} on 0..12 d to ~1e-4 of its range: ~1 % of the local slope).
    double sw = 0, sg = 0;
    for (std::size_t b = 0; b < r.y.size(); ++b)
      if (layers[l].y().contains(0.125 + 0.25 * b)) {
        sw += r.count[b];
        sg += r.count[b] * (-kV0 / kL) * std::exp(-r.y[b] / kL);
      }
    const double exact = sg / sw;
    std::printf("polynomial layer %zu: %.6f +- %.6f (exact %.6f)\n", l + 1, r.layers[l].dvx_dy.value,
                r.layers[l].dvx_dy.error, exact);
    EXPECT_NEAR(r.layers[l].dvx_dy.value, exact, 0.02 * std::abs(exact) + 3 * r.layers[l].dvx_dy.error);
  }
  // Auto picks the polynomial for an experiment.
  Dataset exp = data;
  exp.metadata.source = schema::Source::Experiment;
  ShearOptions a;
  a.region.axis[1] = {0, 12};
  EXPECT_EQ(shear_rates(exp, layers, a).method, ShearMethod::Polynomial);
  const auto tables = to_tables(r, "inputs/sim/shear");
  ASSERT_EQ(tables.size(), 2u);
  EXPECT_EQ(tables[0].path, "inputs/sim/shear/layers");
  ASSERT_NE(tables[0].find("shear_rate"), nullptr);
  EXPECT_EQ(tables[0].find("shear_rate")->unit, "1/tau");
  EXPECT_EQ(tables[1].find("dvx_dy")->values.size(), 48u);
  EXPECT_THROW(shear_rates(data, {}, o), InputError);
}

// ---------------------------------------------------------------------------------------------------------
// Number density and layers

namespace {

// Frames of independent draws: frozen centres at y ~ N(0.5, 0.05) (the wall), Gaussian layers of width
// 0.1 d at the paper's flowing positions and a uniform background, uniform in 80 < x < 100, 0 < z < 20.
constexpr double kLayerY[4] = {1.41, 2.30, 3.18, 4.03};
Dataset layered_dataset(std::uint64_t seed, int frames, int scale = 1) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> ux(80, 100), uz(0, 20 * scale), uy(0, 6);
  const int per_layer[4] = {400 * scale, 300 * scale, 250 * scale, 200 * scale};
  Builder b;
  std::int64_t id = 0;
  for (int k = 0; k < frames; ++k) {
    b.frame(2.0 * k);
    std::normal_distribution<double> wall(0.5, 0.05);
    for (int i = 0; i < 300 * scale; ++i) b.row(id++, {ux(rng), wall(rng), uz(rng)}, 1.0, true);
    for (int l = 0; l < 4; ++l) {
      std::normal_distribution<double> g(kLayerY[l], 0.1);
      for (int i = 0; i < per_layer[l]; ++i) b.row(id++, {ux(rng), g(rng), uz(rng)});
    }
    for (int i = 0; i < 400 * scale; ++i) b.row(id++, {ux(rng), uy(rng), uz(rng)});
  }
  return b.done();
}

DensityOptions layered_options() {
  DensityOptions o;
  o.region.axis[0] = {80, 100};
  o.region.axis[1] = {0, 6};
  o.region.axis[2] = {0, 20};
  return o;
}

// A uniform gas of density rho in 80 < x < 100, 0 < y < 5, 0 < z < 20 (volume 2000 d^3).
Dataset gas_dataset(std::uint64_t seed, int frames, double rho, double diameter_below = 1.0,
                    double diameter_above = 1.0) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> ux(80, 100), uy(0, 5), uz(0, 20);
  const int N = static_cast<int>(std::lround(rho * 2000));
  Builder b;
  for (int k = 0; k < frames; ++k) {
    b.frame(k);
    for (int i = 0; i < N; ++i) {
      const Vec3 p{ux(rng), uy(rng), uz(rng)};
      b.row(i, p, p[1] < 2.5 ? diameter_below : diameter_above);
    }
  }
  return b.done();
}

DensityOptions gas_options(double bin = 0.02) {
  DensityOptions o;
  o.region.axis[0] = {80, 100};
  o.region.axis[1] = {0, 5};
  o.region.axis[2] = {0, 20};
  o.bin = bin;
  return o;
}

}  // namespace

TEST(NumberDensity, UniformGasNormalisationIsExactAndErrorsArePoisson) {
  const double rho = 0.7;
  const Dataset data = gas_dataset(5, 30, rho);
  const DensityProfile p = number_density(data, gas_options());
  ASSERT_TRUE(p.available) << p.unavailable_reason;
  ASSERT_EQ(p.centre.size(), 250u);
  EXPECT_FALSE(p.spatial_blocks);
  // Sum over bins of n * bin = centres per frame / (Lx Lz) = rho * Ly: exact.
  double sum = 0, z2 = 0, ratio = 0;
  for (std::size_t i = 0; i < p.value.size(); ++i) {
    sum += p.value[i] * p.bin;
    const double poisson = std::sqrt(p.count[i]) / (p.frames * p.volume);
    ratio += p.error[i] / poisson / p.value.size();
    z2 += std::pow((p.value[i] - rho) / p.error[i], 2) / p.value.size();
  }
  std::printf("uniform gas: mean n = %.12f (rho %.1f), error / Poisson = %.3f, mean z^2 = %.3f\n", sum / 5,
              rho, ratio, z2);
  EXPECT_NEAR(sum, rho * 5, 1e-12);
  EXPECT_NEAR(ratio, 1.0, 0.12);
  EXPECT_GT(z2, 0.75);
  EXPECT_LT(z2, 1.35);
  EXPECT_DOUBLE_EQ(p.volume, 0.02 * 20 * 20);
  const schema::StatsTable t = to_table(p, "inputs/sim/density");
  EXPECT_EQ(t.find("n")->unit, "1/d^3");
  EXPECT_EQ(t.find("n_err")->values.size(), 250u);
  EXPECT_NE(t.text.at("method").find("over time"), std::string::npos);
}

TEST(NumberDensity, SingleFrameUsesSpatialBlocks) {
  const Dataset data = gas_dataset(6, 1, 0.7);
  const DensityProfile p = number_density(data, gas_options(0.08));  // the static packing's bin (Fig. 4)
  ASSERT_TRUE(p.available);
  EXPECT_TRUE(p.spatial_blocks);
  EXPECT_NE(p.method.find("over space: 20 strips of 1 d along z"), std::string::npos) << p.method;
  // 0 < y < 5 in 0.08 d bins: 62 whole bins and a last one of 0.04 d.
  ASSERT_EQ(p.value.size(), 63u);
  double sum = 0, ratio = 0;
  int n = 0;
  for (std::size_t i = 0; i < p.value.size(); ++i) {
    sum += p.value[i] * p.volume * (i + 1 < p.value.size() ? 1.0 : 0.5);
    if (p.count[i] > 0) {
      ratio += p.error[i] / (std::sqrt(p.count[i]) / p.volume);
      ++n;
    }
  }
  std::printf("single frame: %s; error / Poisson = %.3f\n", p.method.c_str(), ratio / n);
  EXPECT_NEAR(sum, 1400, 1e-9);  // every centre counted once
  EXPECT_NEAR(ratio / n, 1.0, 0.15);
  EXPECT_NE(to_table(p, "d").text.at("method").find("space"), std::string::npos);
}

TEST(NumberDensity, VolumeWeightingOfABidispersePacking) {
  // Small (1 d) particles below y = 2.5 d, large (1.2 d) above: weighted / unweighted = 1 and 1.728 exactly.
  const Dataset data = gas_dataset(7, 10, 0.7, 1.0, 1.2);
  DensityOptions o = gas_options(0.1);
  const DensityProfile plain = number_density(data, o);
  o.volume_weighted = true;
  const DensityProfile weighted = number_density(data, o);
  ASSERT_EQ(plain.value.size(), weighted.value.size());
  for (std::size_t i = 0; i < plain.value.size(); ++i) {
    const double expected = plain.centre[i] < 2.5 ? 1.0 : 1.2 * 1.2 * 1.2;
    EXPECT_NEAR(weighted.value[i], expected * plain.value[i], 1e-12 * plain.value[i]);
    EXPECT_EQ(weighted.count[i], plain.count[i]);  // count stays the number of centres
  }
  EXPECT_EQ(to_table(weighted, "d").text.at("weighting"), "volume: (diameter / d)^3 per centre");
  // A monodisperse file: the weighted density is the number density.
  const Dataset mono = gas_dataset(7, 3, 0.7);
  const DensityProfile a = number_density(mono, gas_options(0.1));
  DensityOptions ow = gas_options(0.1);
  ow.volume_weighted = true;
  const DensityProfile b = number_density(mono, ow);
  for (std::size_t i = 0; i < a.value.size(); ++i) EXPECT_EQ(a.value[i], b.value[i]);
}

TEST(NumberDensity, FrozenIncludedByDefaultAndBadRegionsRejected) {
  const Dataset data = layered_dataset(1, 5);
  DensityOptions o = layered_options();
  const DensityProfile with = number_density(data, o);
  o.include_frozen = false;
  const DensityProfile without = number_density(data, o);
  double near_wall_with = 0, near_wall_without = 0;
  for (std::size_t i = 0; i < with.count.size(); ++i)
    if (with.centre[i] < 0.9) {
      near_wall_with += with.count[i];
      near_wall_without += without.count[i];
    }
  // 300 frozen per frame, nearly all in 0 < y < 0.9; the background adds 400 * 0.9 / 6 = 60.
  EXPECT_GT(near_wall_with - near_wall_without, 5 * 295);
  EXPECT_NEAR(with.frozen_y, 0.5, 0.01);
  EXPECT_TRUE(std::isnan(without.frozen_y));
  DensityOptions bad = layered_options();
  bad.region.axis[2] = {};
  EXPECT_THROW(number_density(data, bad), InputError);
  bad = layered_options();
  bad.bin = 0;
  EXPECT_THROW(number_density(data, bad), InputError);
}

TEST(Layers, GaussianLayersAtKnownPositions) {
  double z2 = 0;
  int nz = 0;
  for (std::uint64_t seed = 1; seed <= 4; ++seed) {
    const Dataset data = layered_dataset(seed, 40);
    const DensityProfile d = number_density(data, layered_options());
    const LayerFit f = fit_layers(d);
    ASSERT_TRUE(f.available);
    ASSERT_EQ(f.layers.size(), 4u) << f.note;  // the frozen wall peak at 0.5 d is skipped
    EXPECT_TRUE(f.note.empty()) << f.note;
    for (int l = 0; l < 4; ++l) {
      const FittedLayer& fl = f.layers[l];
      EXPECT_EQ(fl.layer.number, l + 1);
      EXPECT_DOUBLE_EQ(fl.layer.half_width, 0.3);
      EXPECT_EQ(fl.layer.centre, fl.centre.value);
      EXPECT_NEAR(fl.centre.value, kLayerY[l], 0.01);
      EXPECT_NEAR(fl.centre.value, kLayerY[l], 4 * fl.centre.error);
      const double z = (fl.centre.value - kLayerY[l]) / fl.centre.error;
      z2 += z * z;
      ++nz;
      // With no baseline the fitted width absorbs the background (8 % of the smallest peak): within 15 %.
      EXPECT_NEAR(fl.width.value, 0.1, 0.015);
      if (seed == 1)
        std::printf("layer %d: y = %.4f +- %.4f (true %.2f), s = %.4f +- %.4f, A = %.3f\n", l + 1,
                    fl.centre.value, fl.centre.error, kLayerY[l], fl.width.value, fl.width.error,
                    fl.amplitude.value);
    }
    const double sep = (kLayerY[3] - kLayerY[0]) / 3;
    EXPECT_NEAR(f.separation.value, sep, 4 * f.separation.error);
    if (seed == 1)
      std::printf("separation %.4f +- %.4f (true %.4f)\n", f.separation.value, f.separation.error, sep);
  }
  std::printf("layer positions: mean z^2 = %.3f over %d\n", z2 / nz, nz);
  EXPECT_GT(z2 / nz, 0.3);  // chi^2_16 / 16: 1 +- 0.35
  EXPECT_LT(z2 / nz, 2.2);
}

TEST(Layers, SingleStaticSnapshotWithCoarseBins) {
  // One frame (a static packing, Fig. 4): 0.08 d bins, spatial-block errors, 5 bins per fit window. The
  // region is 4 times longer in z so that the snapshot holds as many centres as the paper's test region.
  const Dataset data = layered_dataset(12, 1, 4);
  DensityOptions o = layered_options();
  o.region.axis[2] = {0, 80};
  o.bin = 0.08;
  const DensityProfile d = number_density(data, o);
  ASSERT_TRUE(d.spatial_blocks);
  const LayerFit f = fit_layers(d);
  ASSERT_EQ(f.layers.size(), 4u) << f.note;
  for (int l = 0; l < 4; ++l) {
    std::printf("static layer %d: y = %.4f +- %.4f (true %.2f)\n", l + 1, f.layers[l].centre.value,
                f.layers[l].centre.error, kLayerY[l]);
    EXPECT_NEAR(f.layers[l].centre.value, kLayerY[l], 4 * f.layers[l].centre.error);
    EXPECT_NEAR(f.layers[l].centre.value, kLayerY[l], 0.02);
  }
  EXPECT_NE(f.method.find("over space"), std::string::npos);
}

TEST(Layers, GuessesBaselineAndTable) {
  const Dataset data = layered_dataset(9, 20);
  const DensityProfile d = number_density(data, layered_options());
  LayerFitOptions o;
  o.guesses = {1.35, 2.35};
  o.baseline = true;
  o.half_width = 0.25;
  const LayerFit f = fit_layers(d, o);
  ASSERT_EQ(f.layers.size(), 2u);
  for (int l = 0; l < 2; ++l) {
    EXPECT_NEAR(f.layers[l].centre.value, kLayerY[l], 4 * f.layers[l].centre.error);
    EXPECT_DOUBLE_EQ(f.layers[l].layer.half_width, 0.25);
    // The baseline is the uniform background, 400 / (6 d * 400 d^2) = 0.1667 / d^3.
    EXPECT_NEAR(f.layers[l].baseline.value, 400.0 / 2400, 5 * f.layers[l].baseline.error + 0.02);
  }
  EXPECT_NEAR(f.separation.value, kLayerY[1] - kLayerY[0], 4 * f.separation.error);
  const std::vector<Layer> as = f.as_layers();
  ASSERT_EQ(as.size(), 2u);
  EXPECT_EQ(as[1].number, 2);
  const schema::StatsTable t = to_table(f, "inputs/sim/layers");
  ASSERT_NE(t.find("baseline"), nullptr);
  EXPECT_EQ(t.find("y")->values.size(), 2u);
  EXPECT_EQ(t.find("y")->unit, "d");
  EXPECT_TRUE(std::isfinite(t.numbers.at("separation_err")));
  // A featureless gas has no layers.
  const DensityProfile gas = number_density(gas_dataset(3, 10, 0.7), gas_options());
  const LayerFit none = fit_layers(gas);
  EXPECT_TRUE(none.layers.empty());
  EXPECT_FALSE(none.note.empty());
}

// ---------------------------------------------------------------------------------------------------------
// Error coverage where the same particles sit in every frame (issue 16): a packing drawn once (the wall,
// four Gaussian layers, a uniform background, as layered_dataset) whose particles only slide along x between
// frames (periodic in 80 < x < 100), so every time block holds the same y's. A time-block bootstrap gives
// errors of exactly 0 here; the true scatter of a layer's position over seeds is ~0.005 d.

namespace {

Dataset static_layered_dataset(std::uint64_t seed, int frames) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> ux(80, 100), uz(0, 20), uy(0, 6);
  const int per_layer[4] = {400, 300, 250, 200};
  std::vector<Vec3> p;
  std::vector<bool> frozen;
  std::normal_distribution<double> wall(0.5, 0.05);
  for (int i = 0; i < 300; ++i) {
    p.push_back({ux(rng), wall(rng), uz(rng)});
    frozen.push_back(true);
  }
  for (int l = 0; l < 4; ++l) {
    std::normal_distribution<double> g(kLayerY[l], 0.1);
    for (int i = 0; i < per_layer[l]; ++i) {
      p.push_back({ux(rng), g(rng), uz(rng)});
      frozen.push_back(false);
    }
  }
  for (int i = 0; i < 400; ++i) {
    p.push_back({ux(rng), uy(rng), uz(rng)});
    frozen.push_back(false);
  }
  Builder b;
  for (int k = 0; k < frames; ++k) {
    b.frame(2.0 * k);
    for (std::size_t i = 0; i < p.size(); ++i) {
      Vec3 q = p[i];
      if (!frozen[i]) q[0] = 80 + std::fmod(q[0] - 80 + 0.3 * k, 20.0);  // slides down, y and z fixed
      b.row(static_cast<std::int64_t>(i), q, 1.0, frozen[i]);
    }
  }
  return b.done();
}

// The expected n(y) of that packing in the bin (lo, hi): the layers' and the background's centres per unit
// volume (the wall lies below 0.9 d), 1/d^3.
double static_layered_truth(double lo, double hi) {
  const double per_layer[4] = {400, 300, 250, 200}, area = 20.0 * 20.0;
  auto Phi = [](double u) { return 0.5 * std::erfc(-u / std::sqrt(2.0)); };
  double n = 400.0 / 6.0 * (hi - lo);
  for (int l = 0; l < 4; ++l)
    n += per_layer[l] * (Phi((hi - kLayerY[l]) / 0.1) - Phi((lo - kLayerY[l]) / 0.1));
  return n / (area * (hi - lo));
}

}  // namespace

TEST(ErrorCoverage, LayerPositionsOfAStaticPackingOverSeeds) {
  // 200 packings: the truth within 1 sigma about 68 % of the time, within 2 sigma about 95 % (800 layers).
  BootstrapOptions bo;
  bo.resamples = 100;
  int in1 = 0, in2 = 0, total = 0, zero = 0;
  double scatter = 0, mean_err = 0;
  int bins_in1 = 0, bins_in2 = 0, bins = 0;
  for (std::uint64_t seed = 1; seed <= 200; ++seed) {
    bo.seed = 1000 + seed;
    const Dataset data = static_layered_dataset(seed, 4);
    const DensityProfile d = number_density(data, layered_options(), bo);
    ASSERT_FALSE(d.spatial_blocks);
    const LayerFit f = fit_layers(d);
    ASSERT_TRUE(f.available) << f.unavailable_reason;
    for (const FittedLayer& fl : f.layers) {
      int l = 0;  // the true layer nearest the fitted one (a layer left unresolved is left out)
      for (int m = 1; m < 4; ++m)
        if (std::abs(fl.centre.value - kLayerY[m]) < std::abs(fl.centre.value - kLayerY[l])) l = m;
      const Estimate& c = fl.centre;
      if (!(c.error > 0)) ++zero;
      const double z = std::abs(c.value - kLayerY[l]) / c.error;
      in1 += z < 1;
      in2 += z < 2;
      ++total;
      scatter += std::pow(c.value - kLayerY[l], 2);
      mean_err += c.error;
    }
    // n(y) itself, in the bins holding > 15 centres per frame (the same centres in every frame).
    for (std::size_t i = 0; i < d.value.size(); ++i) {
      const double lo = d.range.lo + i * d.bin, truth = static_layered_truth(lo, lo + d.bin);
      if (d.centre[i] < 0.9 || truth * d.volume < 15) continue;
      const double z = std::abs(d.value[i] - truth) / d.error[i];
      bins_in1 += z < 1;
      bins_in2 += z < 2;
      ++bins;
    }
  }
  std::printf(
      "static layers: rms error of y_i %.4f d, mean sigma %.4f d; truth within 1 sigma %.3f, 2 sigma %.3f "
      "(%d layers, %d with sigma 0); n(y) bins within 1 sigma %.3f, 2 sigma %.3f (%d)\n",
      std::sqrt(scatter / total), mean_err / total, double(in1) / total, double(in2) / total, total, zero,
      double(bins_in1) / bins, double(bins_in2) / bins, bins);
  EXPECT_EQ(zero, 0);
  EXPECT_GE(total, 796);  // at most 0.5 % of these (5 sigma) layers left unresolved
  EXPECT_GT(double(in1) / total, 0.58);
  EXPECT_LT(double(in1) / total, 0.78);
  EXPECT_GT(double(in2) / total, 0.90);
  EXPECT_LT(double(in2) / total, 0.99);
  EXPECT_GT(double(bins_in1) / bins, 0.58);
  EXPECT_LT(double(bins_in1) / bins, 0.78);
  EXPECT_GT(double(bins_in2) / bins, 0.90);
  EXPECT_LT(double(bins_in2) / bins, 0.99);
}

TEST(Layers, FlatDensityResolvesNoLayerAndALayeredOneDoes) {
  // A uniform static packing (the same centres in every frame, the case whose errors were 0): no layer
  // resolved, said so; the layered one of the same size: four.
  std::mt19937_64 rng(77);
  std::uniform_real_distribution<double> ux(80, 100), uz(0, 20), uy(0, 6);
  std::vector<Vec3> p(1550);
  for (auto& q : p) q = {ux(rng), uy(rng), uz(rng)};
  Builder b;
  for (int k = 0; k < 5; ++k) {
    b.frame(k);
    for (std::size_t i = 0; i < p.size(); ++i) b.row(static_cast<std::int64_t>(i), p[i]);
  }
  const Dataset flat = b.done();
  const LayerFit none = fit_layers(number_density(flat, layered_options()));
  EXPECT_FALSE(none.available);
  EXPECT_TRUE(none.layers.empty());
  EXPECT_EQ(none.unavailable_reason.rfind("no layer resolved: ", 0), 0u) << none.unavailable_reason;
  const schema::StatsTable t = to_table(none, "inputs/sim/layer_fit");
  EXPECT_FALSE(t.available);
  EXPECT_EQ(t.unavailable_reason, none.unavailable_reason);
  const LayerFit four = fit_layers(number_density(static_layered_dataset(5, 5), layered_options()));
  ASSERT_TRUE(four.available) << four.unavailable_reason;
  ASSERT_EQ(four.layers.size(), 4u);
  for (const FittedLayer& l : four.layers) EXPECT_GT(l.contrast.value, 3 * l.contrast.error);
  EXPECT_NE(to_table(four, "x").text.at("criterion").find("3 times its bootstrap error"), std::string::npos);
}

// ---------------------------------------------------------------------------------------------------------
// Frozen particles and laser sheets

TEST(VelocityProfile, FrozenParticlesExcludedByDefault) {
  // Flowing particles at y = 0.85 d move with v_x = -0.05 exactly; frozen ones at y = 0.65 d, in the same
  // 0.5 d bin, do not move.
  Builder b;
  for (int k = 0; k < 21; ++k) {
    b.frame(k);
    for (int i = 0; i < 10; ++i) b.row(i, {50 - 0.05 * k, 0.85, 1.0 * i});
    for (int i = 0; i < 10; ++i) b.row(100 + i, {50, 0.65, 1.0 * i}, 1.0, true);
  }
  const Dataset data = b.done();
  ProfileOptions o;
  o.region.axis[1] = {0, 1};
  o.bin = 0.5;
  const VelocityProfile p = velocity_profile(data, o);
  ASSERT_EQ(p.value.size(), 2u);
  EXPECT_NEAR(p.value[1], -0.05, 1e-12);
  EXPECT_EQ(p.count[1], 200);
  EXPECT_TRUE(std::isnan(p.value[0]));
  o.include_frozen = true;
  const VelocityProfile q = velocity_profile(data, o);
  EXPECT_NEAR(q.value[1], -0.025, 1e-12);
  EXPECT_EQ(q.count[1], 400);
  // The density counts them.
  DensityOptions d;
  d.region.axis[0] = {0, 100};
  d.region.axis[1] = {0, 1};
  d.region.axis[2] = {-0.5, 9.5};
  d.bin = 0.1;
  const DensityProfile n = number_density(data, d);
  EXPECT_EQ(n.count[6], 21 * 10);  // the frozen rows at 0.65 d: bin [0.6, 0.7)
  EXPECT_EQ(n.count[8], 21 * 10);
}

TEST(Unavailable, LaserSheetInTheXZPlaneHasNoYStatistics) {
  // An xz sheet at y = 1.41 d: x and z measured, y holds the sheet position. Particles move down at
  // -0.04 d/tau and along z at 0.01 d/tau.
  Builder b("experiment");
  b.d.measured = {true, false, true};
  b.d.metadata.source = schema::Source::Experiment;
  b.d.metadata.axes = schema::Axes::XZ;
  b.d.metadata.sheet = schema::Sheet{1.41, 0.1};
  for (int k = 0; k < 11; ++k) {
    b.frame(k);
    for (int i = 0; i < 20; ++i) b.row(i, {90 - 0.04 * k, 1.41, 20.0 + i + 0.01 * k});
  }
  const Dataset data = b.done();
  ProfileOptions o;  // v_x(y)
  const VelocityProfile p = velocity_profile(data, o);
  EXPECT_FALSE(p.available);
  EXPECT_NE(p.unavailable_reason.find("y is not measured"), std::string::npos) << p.unavailable_reason;
  const schema::StatsTable t = to_table(p, "inputs/exp/profile/vx_y");
  EXPECT_FALSE(t.available);
  EXPECT_TRUE(t.columns.empty());
  o.component = 1;  // v_y along z
  o.coordinate = 2;
  EXPECT_FALSE(velocity_profile(data, o).available);

  DensityOptions d;
  d.region.axis[0] = {80, 100};
  d.region.axis[2] = {0, 60};
  const DensityProfile n = number_density(data, d);
  EXPECT_FALSE(n.available);
  EXPECT_FALSE(to_table(n, "d").available);
  EXPECT_FALSE(fit_layers(n).available);
  EXPECT_FALSE(shear_rates(data, paper_flowing_layers(), ShearOptions{}).available);
  EXPECT_FALSE(top_surface(data, SurfaceOptions{}).available);

  // v_x(z) and v_z(z) within layer 1 are what this sheet measures (Fig. 3b,c): the sheet lies in the layer.
  ProfileOptions z;
  z.coordinate = 2;
  z.component = 0;
  z.region = Region{}.with_layer(1.41, 0.3);
  z.region.axis[2] = {20, 40};
  const VelocityProfile vx = velocity_profile(data, z);
  ASSERT_TRUE(vx.available) << vx.unavailable_reason;
  EXPECT_DOUBLE_EQ(vx.bin, 0.5);
  for (std::size_t i = 0; i < vx.value.size(); ++i)
    if (vx.count[i] > 0) {
      EXPECT_NEAR(vx.value[i], -0.04, 1e-9);
    }
  z.component = 2;
  const VelocityProfile vz = velocity_profile(data, z);
  for (std::size_t i = 0; i < vz.value.size(); ++i)
    if (vz.count[i] > 0) {
      EXPECT_NEAR(vz.value[i], 0.01, 1e-9);
    }
  // Layer 4 does not contain the sheet: no displacement there.
  z.region = Region{}.with_layer(4.03, 0.3);
  z.region.axis[2] = {20, 40};
  const VelocityProfile other = velocity_profile(data, z);
  ASSERT_TRUE(other.available);
  for (double c : other.count) EXPECT_EQ(c, 0);
}

TEST(Unavailable, LaserSheetInTheXYPlaneMeasuresDensityInItsThickness) {
  // An xy sheet at z = 30 d, 0.5 d thick, with a uniform gas of density 0.8 in the sheet.
  std::mt19937_64 rng(4);
  std::uniform_real_distribution<double> ux(80, 100), uy(0, 5);
  Builder b("experiment");
  b.d.measured = {true, true, false};
  b.d.metadata.source = schema::Source::Experiment;
  b.d.metadata.axes = schema::Axes::XY;
  b.d.metadata.sheet = schema::Sheet{30, 0.5};
  const int N = static_cast<int>(0.8 * 20 * 5 * 0.5);
  for (int k = 0; k < 40; ++k) {
    b.frame(k);
    for (int i = 0; i < N; ++i) b.row(i, {ux(rng), uy(rng), 30});
  }
  const Dataset data = b.done();
  DensityOptions d;
  d.region.axis[0] = {80, 100};
  d.region.axis[1] = {0, 5};
  d.bin = 0.25;
  const DensityProfile n = number_density(data, d);
  ASSERT_TRUE(n.available) << n.unavailable_reason;
  double sum = 0;
  for (double v : n.value) sum += v * n.bin / 5;
  EXPECT_NEAR(sum, 0.8, 1e-12);
  EXPECT_DOUBLE_EQ(n.volume, 0.25 * 20 * 0.5);
  // v_z is not measured.
  ProfileOptions o;
  o.component = 2;
  const VelocityProfile p = velocity_profile(data, o);
  EXPECT_FALSE(p.available);
  EXPECT_NE(p.unavailable_reason.find("z is not measured"), std::string::npos);
  // A region that excludes the sheet.
  d.region.axis[2] = {0, 20};
  EXPECT_FALSE(number_density(data, d).available);
}

// ---------------------------------------------------------------------------------------------------------
// Top surface

namespace {
// A box 10 d x 10 d in y, z filled uniformly (0.8 / d^3) up to h(t) = 40 d - 0.05 t, fresh positions every
// frame (2 tau apart), plus three particles bouncing 5-15 d above the surface.
constexpr double kTop0 = 40, kRate = -0.05;
Dataset draining_box(std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  Builder b;
  for (int k = 0; k < 100; ++k) {
    const double t = 2.0 * k, h = kTop0 + kRate * t;
    b.frame(t);
    const int N = static_cast<int>(std::lround(0.8 * 100 * h));
    std::int64_t id = 0;
    for (int i = 0; i < N; ++i) b.row(id++, {h * u(rng), 10 * u(rng), 10 * u(rng)});
    for (int i = 0; i < 3; ++i) b.row(id++, {h + 5 + 10 * u(rng), 10 * u(rng), 10 * u(rng)});
    for (int i = 0; i < 50; ++i) b.row(id++, {-0.5, 10 * u(rng), 10 * u(rng)}, 1.0, true);  // a frozen floor
  }
  return b.done();
}
}  // namespace

TEST(TopSurface, DescendingTopRecoveredWithinErrors) {
  double z2 = 0;
  int nz = 0;
  for (std::uint64_t seed = 1; seed <= 3; ++seed) {
    const Dataset data = draining_box(seed);
    SurfaceOptions o;
    o.fit = {-1, 1000};
    const TopSurface s = top_surface(data, o);
    ASSERT_TRUE(s.available) << s.unavailable_reason;
    EXPECT_EQ(s.fitted_frames, 100);
    double worst = 0;
    for (std::size_t k = 0; k < s.time.size(); ++k)
      worst = std::max(worst, std::abs(s.height[k] - (kTop0 + kRate * s.time[k])));
    EXPECT_LT(worst, 0.8);  // per frame: ~0.2 d of counting noise
    EXPECT_NEAR(s.slope.value, kRate, 4 * s.slope.error);
    // The bootstrap error of the intercept (an extrapolation to t = 0) rests on the first and last blocks
    // and scatters by ~+-50 % with 20 blocks (0.5-2 times the residual error over 30 seeds): the larger of
    // the two errors bounds a single seed.
    EXPECT_NEAR(s.intercept.value, kTop0, 4 * std::max(s.intercept.error, s.intercept_residual_error));
    EXPECT_GT(s.slope.error / s.slope_residual_error, 0.4);
    EXPECT_LT(s.slope.error / s.slope_residual_error, 2.5);
    // Frames are independent here, so the residual errors are exact: the honesty check over seeds.
    z2 += std::pow((s.slope.value - kRate) / s.slope_residual_error, 2) +
          std::pow((s.intercept.value - kTop0) / s.intercept_residual_error, 2);
    nz += 2;
    std::printf(
        "top surface: x_top = %.3f (+- %.3f, residual %.3f) + (%.5f +- %.5f, residual %.5f) t; worst frame "
        "%.3f d\n",
        s.intercept.value, s.intercept.error, s.intercept_residual_error, s.slope.value, s.slope.error,
        s.slope_residual_error, worst);
  }
  EXPECT_LT(z2 / nz, 3.0);
  const Dataset data = draining_box(9);
  SurfaceOptions o;
  o.fit = {-1, 1000};
  const schema::StatsTable t = to_table(top_surface(data, o), "inputs/sim/surface");
  EXPECT_EQ(t.find("x_top")->unit, "d");
  EXPECT_DOUBLE_EQ(t.numbers.at("fit_t0"), 0);
  EXPECT_DOUBLE_EQ(t.numbers.at("fit_t1"), 198);
  // The paper's window 300 < t < 2000 tau holds none of these frames.
  EXPECT_FALSE(top_surface(data, SurfaceOptions{}).available);
}

// ---------------------------------------------------------------------------------------------------------
// Escaped particles (issue 16): one particle at 1e8 d and one at 1e9 d used to size the bins by the data's
// extent (the top surface's 0.5 d histogram up to 1e9 d: 16 GB, bad_alloc; an unbounded v_x(y) range:
// 4e8 bins). Bins follow the configured ranges, or the packing's own extent; the escaped particles are not
// binned, and every statistic of the others is the same.

namespace {

// `data` with two more particles, ids 9000001 and 9000002, at `far` and 10 `far` d along `axis` in every
// frame (their other coordinates those of row 0 of the frame).
Dataset with_escaped(const Dataset& data, int axis, double far) {
  Builder b(data.label);
  b.d.metadata = data.metadata;
  for (std::size_t k = 0; k < data.frames(); ++k) {
    b.frame(data.time[k]);
    for (std::uint64_t r = data.frame_offset[k]; r < data.frame_offset[k + 1]; ++r)
      b.row(data.id[r], data.position[r], data.diameter[r], data.frozen[r] != 0);
    for (int j = 0; j < 2; ++j) {
      Vec3 p = data.position[data.frame_offset[k]];
      p[axis] = far * (j == 0 ? 1 : 10);
      b.row(9000001 + j, p);
    }
  }
  return b.done();
}

}  // namespace

TEST(EscapedParticles, BinsFollowTheRegionsNotTheDataExtent) {
  // The top surface: particles at x = 1e8 and 1e9 d (above an empty bin: not part of the packing).
  const Dataset box = draining_box(2);
  const Dataset far_box = with_escaped(box, 0, 1e8);
  SurfaceOptions so;
  so.fit = {-1, 1000};
  const TopSurface a = top_surface(box, so), b = top_surface(far_box, so);
  ASSERT_TRUE(b.available) << b.unavailable_reason;
  ASSERT_EQ(a.height.size(), b.height.size());
  for (std::size_t k = 0; k < a.height.size(); ++k) EXPECT_DOUBLE_EQ(a.height[k], b.height[k]) << k;
  EXPECT_DOUBLE_EQ(a.slope.value, b.slope.value);
  EXPECT_DOUBLE_EQ(a.intercept.value, b.intercept.value);

  // v_x(y) and n(y) with an unbounded y range: the bins end at the packing's edge (0 < y < 12), and the
  // particles at y = 1e8, 1e9 d are left out.
  const Dataset shear = shear_dataset(5);
  const Dataset far_shear = with_escaped(shear, 1, 1e8);
  const VelocityProfile p = velocity_profile(shear, ProfileOptions{});
  const VelocityProfile q = velocity_profile(far_shear, ProfileOptions{});
  ASSERT_TRUE(q.available) << q.unavailable_reason;
  EXPECT_DOUBLE_EQ(q.range.lo, 0);
  EXPECT_DOUBLE_EQ(q.range.hi, 12);
  ASSERT_EQ(p.value.size(), q.value.size());
  for (std::size_t i = 0; i < p.value.size(); ++i) {
    EXPECT_DOUBLE_EQ(p.value[i], q.value[i]) << i;
    EXPECT_EQ(p.count[i], q.count[i]) << i;
  }
  DensityOptions o;
  o.region.axis[0] = {80, 100};
  o.region.axis[2] = {0, 20};
  const DensityProfile n = number_density(far_shear, o);
  ASSERT_TRUE(n.available);
  EXPECT_LT(n.range.hi, 12.1);
  EXPECT_LT(n.value.size(), 700u);  // 0.02 d bins over the packing's ~12 d
  ShearOptions sho;
  const ShearRates r = shear_rates(far_shear, paper_flowing_layers(), sho);
  ASSERT_TRUE(r.available);
  EXPECT_LT(r.y.size(), 700u);
  EXPECT_LT(r.y.back(), 12.0);
}

TEST(ErrorCoverage, TopSurfaceOfAStaticPackingOverSeeds) {
  // A static box packing, 80 centres per d of height uniform in 0 < x < 40 d (the same in every frame): the
  // levelled height estimates 40 d; its error was 0 (every frame alike, no residual). Over 200 seeds the
  // truth lies within 1 sigma about 68 % of the time, within 2 sigma about 95 %; the slope is exactly 0.
  int in1 = 0, in2 = 0;
  double scatter = 0, mean_err = 0;
  const int seeds = 200;
  BootstrapOptions bo;
  bo.resamples = 100;
  for (int seed = 0; seed < seeds; ++seed) {
    std::mt19937_64 rng(900 + seed);
    std::uniform_real_distribution<double> u(0, 1);
    std::vector<Vec3> p(3200);
    for (auto& q : p) q = {40 * u(rng), 10 * u(rng), 10 * u(rng)};
    Builder b;
    for (int k = 0; k < 4; ++k) {
      b.frame(2.0 * k);
      for (std::size_t i = 0; i < p.size(); ++i) b.row(static_cast<std::int64_t>(i), p[i]);
    }
    const Dataset data = b.done();
    SurfaceOptions so;
    so.fit = {-1, 100};
    bo.seed = 31 + seed;
    const TopSurface s = top_surface(data, so, bo);
    ASSERT_TRUE(s.available) << s.unavailable_reason;
    EXPECT_NEAR(s.slope.value, 0, 1e-12);
    ASSERT_GT(s.intercept.error, 0);
    const double z = std::abs(s.intercept.value - 40) / s.intercept.error;
    in1 += z < 1;
    in2 += z < 2;
    scatter += std::pow(s.intercept.value - 40, 2) / seeds;
    mean_err += s.intercept.error / seeds;
  }
  std::printf("static top surface: rms error %.3f d, mean sigma %.3f d; within 1 sigma %.3f, 2 sigma %.3f\n",
              std::sqrt(scatter), mean_err, double(in1) / seeds, double(in2) / seeds);
  EXPECT_GT(double(in1) / seeds, 0.58);
  EXPECT_LT(double(in1) / seeds, 0.78);
  EXPECT_GT(double(in2) / seeds, 0.90);
  EXPECT_LT(double(in2) / seeds, 0.99);
}
