// granflow compare's whole path (files in, tables out) on synthetic trajectories with known answers: four
// layers at known y with known mean velocities, random walks with a known diffusion constant on top, written
// as a simulation file (x, y, z) and as a laser sheet through layer 2 (x, z). run_compare must find the
// layers, their velocities and D within their error bars, give the sheet the same layer-2 numbers, and leave
// out what the sheet cannot measure.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include <sys/resource.h>

#include "TestSupport.hpp"
#include "granflow/compare/Analysis.hpp"
#include "granflow/schema/TrajectoryWriter.hpp"

namespace gc = granflow::compare;
namespace gs = granflow::schema;

namespace {

constexpr double kLayerY[4] = {1.41, 2.30, 3.18, 4.03};
constexpr double kLayerV[4] = {-0.20, -0.30, -0.35, -0.37};  // d/tau
constexpr double kD = 0.002;                                 // d^2/tau, in x and z
constexpr double kDt = 0.1;                                  // tau per frame
constexpr double kHeight = 60;                               // particles re-enter at the top (new id)

struct Synthetic {
  std::vector<gs::Frame> sim, sheet;
};

// Every particle: y rattling about its layer's centre (Ornstein-Uhlenbeck: stationary N(0, 0.05^2),
// correlation time 2 tau, so the layer is Gaussian and samples decorrelate within a bootstrap block), x
// drifting at its layer's velocity, x and z random walks with D; a particle leaving the bottom re-enters at
// the top (new id).
Synthetic make(unsigned seed, int frames, int per_layer) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> g;
  std::uniform_real_distribution<double> u(0, 1);
  struct P {
    std::int64_t id;
    int layer;
    double x, y, z;
  };
  std::vector<P> ps;
  std::int64_t next = 1;
  for (int l = 0; l < 4; ++l)
    for (int i = 0; i < per_layer; ++i)
      ps.push_back({next++, l, kHeight * u(rng), kLayerY[l] + 0.05 * g(rng), 20 * u(rng)});
  // The frozen wall: particles at y = 0.5 (the density's wall peak, which the layer search must skip).
  std::vector<P> wall;
  for (int i = 0; i < 300; ++i)
    wall.push_back({next++, -1, kHeight * u(rng), 0.5 + 0.02 * g(rng), 20 * u(rng)});
  const double step = std::sqrt(2 * kD * kDt);
  Synthetic s;
  for (int k = 0; k < frames; ++k) {
    gs::Frame f, sh;
    f.time = sh.time = k * kDt;
    f.index = sh.index = k;
    for (const auto& w : wall) {
      f.id.push_back(w.id);
      f.position.insert(f.position.end(), {w.x, w.y, w.z});
      f.flags.push_back(gs::kFrozen);
    }
    for (auto& p : ps) {
      f.id.push_back(p.id);
      f.position.insert(f.position.end(), {p.x, p.y, p.z});
      f.flags.push_back(0);
      if (std::abs(p.y - 2.30) < 0.05) {
        sh.id.push_back(p.id);
        sh.position.insert(sh.position.end(), {p.x, p.z});
      }
      const double a = kDt / 2.0;  // 1 - exp(-dt / 2 tau), to first order
      p.y = kLayerY[p.layer] + (p.y - kLayerY[p.layer]) * (1 - a) + 0.05 * std::sqrt(a * (2 - a)) * g(rng);
      p.x += kLayerV[p.layer] * kDt + step * g(rng);
      p.z += step * g(rng);
      if (p.x < 0) {
        p.x += kHeight;
        p.id = next++;
      }
    }
    s.sim.push_back(std::move(f));
    s.sheet.push_back(std::move(sh));
  }
  return s;
}

}  // namespace

TEST(ComparePipeline, KnownLayersVelocitiesAndDiffusionThroughFiles) {
  granflow::test::ScratchDir dir;
  const Synthetic s = make(17, 500, 700);
  gs::Metadata sim = granflow::test::simulation_metadata();
  sim.fields = {};
  sim.fields.flags = true;
  gs::write_trajectories(dir.file("sim.h5"), sim, s.sim);
  gs::Metadata sheet = granflow::test::experiment_metadata();
  sheet.fields = {};
  sheet.sheet = gs::Sheet{2.30, 0.1};
  gs::write_trajectories(dir.file("sheet.h5"), sheet, s.sheet);

  gc::CompareConfig c = gc::parse_compare_config(R"(
window: [0, 50]
bootstrap: {blocks: 10, resamples: 100}
region: {x: [10, 50], z: [2, 18]}
continuing_region: {x: [5, 55], z: [-5, 25]}
profile_region: {x: [10, 50]}
density: {range: [0, 5]}
background: {strips: false, spectra: false}
fluctuations: {mean_flow: homogeneous, pdf_drops: [1], msd_max_drop: 2, diffusion_from: 0.5, autocorrelation_max_drop: 1}
)",
                                                 "pipeline.yaml");
  const gc::CompareResult r =
      gc::run_compare({{dir.file("sim.h5"), "model"}, {dir.file("sheet.h5"), "sheet"}}, c);
  auto table = [&](const std::string& path) -> const gs::StatsTable& {
    for (const auto& t : r.tables)
      if (t.path == path) return t;
    ADD_FAILURE() << "no table " << path;
    static gs::StatsTable none;
    return none;
  };
  auto col = [](const gs::StatsTable& t, const std::string& name) {
    const auto* c = t.find(name);
    EXPECT_NE(c, nullptr) << t.path << " has no column " << name;
    return c ? c->values : std::vector<double>{};
  };
  EXPECT_EQ(r.labels, (std::vector<std::string>{"model", "sheet"}));

  // The simulation: layers found at their centres (the y scatter is symmetric), velocities and D recovered.
  const auto& L = table("inputs/model/layers");
  const auto y = col(L, "y"), y_err = col(L, "y_err"), vx = col(L, "vx"), vx_err = col(L, "vx_err");
  const auto Dx = col(L, "Dx"), Dx_err = col(L, "Dx_err"), Dz = col(L, "Dz"), Dz_err = col(L, "Dz_err");
  const auto Dy = col(L, "Dy");
  ASSERT_EQ(y.size(), 4u);
  for (int i = 0; i < 4; ++i) {
    EXPECT_NEAR(y[i], kLayerY[i], 0.01) << "layer " << i + 1;
    EXPECT_LT(std::abs(y[i] - kLayerY[i]), 4 * y_err[i] + 0.002) << "layer " << i + 1;
    EXPECT_LT(std::abs(vx[i] - kLayerV[i]), 4 * vx_err[i])
        << "layer " << i + 1 << ": " << vx[i] << " +- " << vx_err[i];
    EXPECT_LT(std::abs(Dx[i] - kD), 4 * Dx_err[i])
        << "layer " << i + 1 << ": " << Dx[i] << " +- " << Dx_err[i];
    EXPECT_LT(std::abs(Dz[i] - kD), 4 * Dz_err[i])
        << "layer " << i + 1 << ": " << Dz[i] << " +- " << Dz_err[i];
    EXPECT_NEAR(Dx[i] / kD, 1.0, 0.15);
    EXPECT_NEAR(Dz[i] / kD, 1.0, 0.15);
    EXPECT_LT(std::abs(Dy[i]), 0.2 * kD);  // y is confined to its layer (its MSD saturates at 2 sigma^2)
  }
  // The number density integrates to the particles per unit area of the region's x-z cross-section.
  const auto& n = table("inputs/model/density");
  double integral = 0;
  for (double v : col(n, "n")) integral += v * 0.02;
  const double per_area = (700.0 * 4 + 300) / (kHeight * 20);  // particles per d^2 of x-z area
  EXPECT_NEAR(integral / per_area, 1.0, 0.05);

  // The sheet: layer 2 only (its plane at y = 2.30 d lies in layer 2's band), the same velocity and D; no y.
  const auto& S = table("inputs/sheet/layers");
  EXPECT_EQ(S.find("y"), nullptr);
  EXPECT_EQ(S.find("Dy"), nullptr);
  EXPECT_EQ(S.find("shear_rate"), nullptr);
  const auto svx = col(S, "vx"), svx_err = col(S, "vx_err"), sDx = col(S, "Dx"), sDx_err = col(S, "Dx_err");
  ASSERT_EQ(svx.size(), 4u);
  EXPECT_TRUE(std::isnan(svx[0]) && std::isnan(svx[2]) && std::isnan(svx[3]));
  EXPECT_LT(std::abs(svx[1] - kLayerV[1]), 4 * svx_err[1]);
  EXPECT_LT(std::abs(sDx[1] - kD), 4 * sDx_err[1]);
  EXPECT_FALSE(table("inputs/sheet/density").available);
  EXPECT_FALSE(table("inputs/sheet/layer1/background").available);
  EXPECT_TRUE(table("inputs/sheet/layer2/background").available);
  EXPECT_NE(table("inputs/sheet/layers").text.at("positions").find("model"), std::string::npos);
}

TEST(ComparePipeline, OneFrameFileMakesEveryTimeStatisticUnavailableWithItsReason) {
  // A single snapshot (issue 16: its strips were written available, with 0 rows and NaN means): n(y) and
  // the layers come from it, every statistic that needs two frames or more is a table with available = 0
  // and the reason.
  granflow::test::ScratchDir dir;
  const Synthetic s = make(5, 1, 700);
  gs::Metadata sim = granflow::test::simulation_metadata();
  sim.fields = {};
  sim.fields.flags = true;
  gs::write_trajectories(dir.file("one.h5"), sim, s.sim);
  gc::CompareConfig c = gc::parse_compare_config(R"(
window: [0, 50]
bootstrap: {blocks: 10, resamples: 50}
region: {x: [10, 50], z: [2, 18]}
continuing_region: {x: [5, 55], z: [-5, 25]}
profile_region: {x: [10, 50]}
density: {range: [0, 5], bin: 0.08}
background: {strip_range: [0, 60], strip_width: 10, strip_z: [2, 18], strip_layer: 3}
fluctuations: {pdf_drops: [1, 8]}
)",
                                                 "one.yaml");
  const gc::CompareResult r = gc::run_compare({{dir.file("one.h5"), "snap"}}, c);
  auto find = [&](const std::string& path) -> const gs::StatsTable* {
    for (const auto& t : r.tables)
      if (t.path == path) return &t;
    return nullptr;
  };
  const std::string two = "snap has 1 frame in the window: a velocity needs two successive frames";
  for (int j = 1; j <= 6; ++j) {
    const gs::StatsTable* t = find("inputs/snap/strips/strip" + std::to_string(j));
    ASSERT_NE(t, nullptr) << "strip " << j;
    EXPECT_FALSE(t->available) << "strip " << j;
    EXPECT_EQ(t->unavailable_reason, two);
    EXPECT_TRUE(t->columns.empty());
  }
  for (int i = 1; i <= 4; ++i) {
    const std::string lb = "inputs/snap/layer" + std::to_string(i);
    for (const char* name : {"/background", "/spectrum", "/pdf_drop1", "/pdf_drop8", "/msd",
                             "/autocorrelation", "/velocity_z", "/velocity_x"}) {
      const gs::StatsTable* t = find(lb + name);
      ASSERT_NE(t, nullptr) << lb << name;
      EXPECT_FALSE(t->available) << lb << name;
      EXPECT_NE(t->unavailable_reason.find("1 frame"), std::string::npos)
          << lb << name << ": " << t->unavailable_reason;
    }
  }
  const gs::StatsTable* v = find("inputs/snap/velocity_profile");
  ASSERT_NE(v, nullptr);
  EXPECT_FALSE(v->available);
  // The snapshot's own n(y) still gives its layers (spatial-strip errors).
  const gs::StatsTable* fit = find("inputs/snap/layer_fit");
  ASSERT_NE(fit, nullptr);
  EXPECT_TRUE(fit->available) << fit->unavailable_reason;
}

TEST(ComparePipeline, EscapedParticlesAt1e8And1e9ChangeNothingAndCostNoMemory) {
  // Issue 16: a position of 1e8 d made compare allocate 1.6 GB (the top surface's histogram spanned the
  // data), 1e9 d: bad_alloc. Two particles escaped to x = 1e8 d and y = 1e9 d (inside the profile region's x
  // and z, so v_x(y) and n(y) see them unless their bins follow the regions): every table but the summary is
  // the same as without them, and the process stays far below the 1.6 GB.
  granflow::test::ScratchDir dir;
  Synthetic s = make(23, 60, 150);
  gs::Metadata sim = granflow::test::simulation_metadata();
  sim.fields = {};
  sim.fields.flags = true;
  gs::write_trajectories(dir.file("plain.h5"), sim, s.sim);
  for (auto& f : s.sim) {
    f.id.insert(f.id.end(), {900001, 900002});
    f.position.insert(f.position.end(), {1e8, 2.0, 10.0, 30.0, 1e9, 10.0});
    f.flags.insert(f.flags.end(), {0, 0});
  }
  gs::write_trajectories(dir.file("escaped.h5"), sim, s.sim);
  const gc::CompareConfig c = gc::parse_compare_config(R"(
window: [0, 10]
bootstrap: {blocks: 5, resamples: 20}
region: {x: [10, 50], z: [2, 18]}
continuing_region: {x: [5, 55], z: [-5, 25]}
profile_region: {x: [10, 50]}
layers: {fit: false}
background: {strip_range: [0, 60], strip_width: 10, strip_z: [2, 18], spectra: false}
fluctuations: {mean_flow: homogeneous, pdf_drops: [0.5], msd_max_drop: 1, diffusion_from: 0.2, autocorrelation_max_drop: 0.5}
)",
                                                       "escaped.yaml");
  const gc::CompareResult a = gc::run_compare({{dir.file("plain.h5"), "sim"}}, c);
  const gc::CompareResult b = gc::run_compare({{dir.file("escaped.h5"), "sim"}}, c);
  ASSERT_EQ(a.tables.size(), b.tables.size());
  int compared = 0;
  for (std::size_t i = 0; i < a.tables.size(); ++i) {
    const gs::StatsTable &x = a.tables[i], &y = b.tables[i];
    ASSERT_EQ(x.path, y.path);
    if (x.path == "inputs/sim/summary") continue;
    EXPECT_EQ(x.available, y.available) << x.path;
    ASSERT_EQ(x.columns.size(), y.columns.size()) << x.path;
    for (std::size_t k = 0; k < x.columns.size(); ++k) {
      ASSERT_EQ(x.columns[k].values.size(), y.columns[k].values.size()) << x.path << " " << x.columns[k].name;
      for (std::size_t r = 0; r < x.columns[k].values.size(); ++r) {
        const double u = x.columns[k].values[r], v = y.columns[k].values[r];
        if (std::isnan(u) && std::isnan(v)) continue;
        EXPECT_EQ(u, v) << x.path << " " << x.columns[k].name << " row " << r;
      }
    }
    for (const auto& [name, u] : x.numbers) {
      if (name == "load_seconds") continue;
      const double v = y.numbers.at(name);
      if (!(std::isnan(u) && std::isnan(v))) {
        EXPECT_EQ(u, v) << x.path << " " << name;
      }
    }
    ++compared;
  }
  EXPECT_GT(compared, 20);
  const gs::StatsTable* top = nullptr;
  for (const auto& t : b.tables)
    if (t.path == "inputs/sim/top_surface") top = &t;
  ASSERT_NE(top, nullptr);
  EXPECT_TRUE(top->available) << top->unavailable_reason;
  rusage use{};
  getrusage(RUSAGE_SELF, &use);
  std::printf("escaped particles: %d tables identical; peak resident memory %.0f MB\n", compared,
              use.ru_maxrss / 1024.0);
  EXPECT_LT(use.ru_maxrss, 600 * 1024);  // kB (Linux): far below the 1.6 GB the 1e8 d histogram took
}
