// Mean squared displacement and velocity autocorrelation by FFT against the direct O(T M) pair sums
// (bench/README.md "Statistics: MSD and autocorrelation by FFT").
//
//   bench_compare [FRAMES=10000] [PARTICLES=10000] [REFERENCE_PARTICLES=20] [MAX_DROP_D=10]
//
// Synthetic random walks (D = 2e-4, 1e-4, 1e-4 d^2/tau) on the experiment's drift (0.01 d of mean drop per
// frame, dt = 1 tau), sheared along z and carrying a velocity wave, with the matching spatial + temporal
// background flow (the most expensive path: every spatial term of the MSD expansion). Every particle is in
// R_s = R_c for the whole window, so each run is FRAMES long and spans all 20 bootstrap blocks (the worst
// case for the per-block windows). Tracks are generated one particle at a time and streamed through
// Ensemble::split into MsdSums / AutocorrelationSums, so memory stays O(FRAMES) (10^8 samples would be ~6 GB
// as a Dataset). MSD lags up to MAX_DROP_D d of drop (default 10 d = 1000 lags; "inf" = every lag),
// autocorrelation on 10 frames up to 3 d (300 lags). The direct references run on the first
// REFERENCE_PARTICLES particles (the last ones, so that FFT plans are warm; timed on the same particles by
// FFT, and checked to agree).
#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <random>
#include <string>
#include <vector>

#include "granflow/compare/Autocorrelation.hpp"
#include "granflow/compare/Ensemble.hpp"
#include "granflow/compare/MeanFlow.hpp"
#include "granflow/compare/Msd.hpp"
#include "granflow/schema/Error.hpp"

namespace gc = granflow::compare;
using Clock = std::chrono::steady_clock;

namespace {

double seconds(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

struct Generator {
  std::size_t frames;
  double dt = 1, V0 = -0.01, g = 2e-5, wave = 0.3, period = 200;
  gc::Vec3 D{2e-4, 1e-4, 1e-4};
  std::vector<double> wave_step;  // displacement of the wave per frame interval
  std::mt19937_64 rng{20090301};
  std::normal_distribution<double> N01{0.0, 1.0};
  std::uniform_real_distribution<double> U{0.0, 1.0};

  explicit Generator(std::size_t f) : frames(f) {
    const double w = 2 * M_PI / period, A = wave * V0;
    for (std::size_t k = 0; k + 1 < frames; ++k)
      wave_step.push_back(A * (std::cos(w * k * dt) - std::cos(w * (k + 1) * dt)) / w);
  }
  void track(std::vector<gc::Vec3>& pos) {
    pos.resize(frames);
    gc::Vec3 x{200 + 10 * U(rng), 2.3, 20 + 20 * U(rng)};
    const double s0 = std::sqrt(2 * D[0] * dt), s1 = std::sqrt(2 * D[1] * dt), s2 = std::sqrt(2 * D[2] * dt);
    for (std::size_t k = 0; k < frames; ++k) {
      pos[k] = x;
      if (k + 1 == frames) break;
      x[0] += (V0 + g * (x[2] - 30)) * dt + wave_step[k] + s0 * N01(rng);
      x[1] += s1 * N01(rng);
      x[2] += s2 * N01(rng);
    }
  }
  gc::MeanFlow flow() const {
    gc::MeanFlow f;
    f.kind = gc::MeanFlowKind::Spatial;
    f.a0 = 0;
    f.a1 = 2;
    f.n0 = 1;
    f.origin0 = 0;
    f.spacing0 = 1;
    f.n1 = 21;
    f.origin1 = 0;
    f.spacing1 = 3;
    for (int i = 0; i < f.n1; ++i) f.field.push_back({V0 + g * (i * f.spacing1 - 30), 0, 0});
    for (double w : wave_step) f.temporal.push_back({w / dt, 0, 0});
    return f;
  }
};

double max_relative_difference(const gc::BlockSums& a, const gc::BlockSums& b, std::size_t width) {
  std::vector<double> scale(width, 0.0);
  for (int k = 0; k < b.blocks(); ++k)
    for (std::size_t i = 0; i < b.width(); ++i)
      scale[i % width] = std::max(scale[i % width], std::abs(b.block(k)[i]));
  double worst = 0;
  for (int k = 0; k < b.blocks(); ++k)
    for (std::size_t i = 0; i < b.width(); ++i)
      if (scale[i % width] > 0)
        worst = std::max(worst, std::abs(a.block(k)[i] - b.block(k)[i]) / scale[i % width]);
  return worst;
}

// What one would write without FFTs, tuned: per run Y = x - C and T once, the field hoisted out of the inner
// loop, sums straight into the block arrays (same layout as MsdSums).
void tuned_direct_msd(const gc::Ensemble& e, const gc::Run& run, std::size_t M, gc::BlockSums& sums) {
  const std::size_t L = run.length(), W = 7;
  std::vector<double> Y(3 * L), T(L);
  for (std::size_t k = 0; k < L; ++k) {
    if (!run.present(k)) continue;
    const gc::Vec3& C = e.cumulative_background(run.frame[k]);
    for (int a = 0; a < 3; ++a) Y[3 * k + a] = run.position[k][a] - C[a];
    T[k] = e.time()[run.frame[k]];
  }
  for (std::size_t i = 0; i < L; ++i) {
    if (!run.start[i]) continue;
    const gc::Vec3 s = e.flow().spatial(run.position[i]);
    double* out = sums.block(e.block(run.frame[i]));
    const std::size_t end = std::min(L, i + M + 1);
    for (std::size_t f = i + 1; f < end; ++f) {
      if (!run.present(f)) continue;
      const double h = T[f] - T[i];
      double* o = out + (f - i - 1) * W;
      o[0] += 1;
      for (int a = 0; a < 3; ++a) {
        const double d = Y[3 * f + a] - Y[3 * i + a] - s[a] * h;
        o[1 + 2 * a] += d;
        o[2 + 2 * a] += d * d;
      }
    }
  }
}

void tuned_direct_acf(const gc::Ensemble& e, const gc::Run& run, std::size_t n, std::size_t M,
                      gc::BlockSums& sums) {
  const std::size_t L = run.length(), W = 16;
  const std::size_t Lq = L > n ? L - n : 0;
  std::vector<double> v(3 * Lq);
  std::vector<std::uint8_t> q(Lq, 0);
  for (std::size_t k = 0; k < Lq; ++k) {
    if (!run.present(k) || !run.present(k + n)) continue;
    const gc::Vec3 dx = e.displacement(run.position[k], run.frame[k], run.position[k + n], run.frame[k + n]);
    const double h = e.time()[run.frame[k + n]] - e.time()[run.frame[k]];
    for (int a = 0; a < 3; ++a) v[3 * k + a] = dx[a] / h;
    q[k] = 1;
  }
  for (std::size_t i = 0; i < Lq; ++i) {
    if (!q[i] || !run.start[i]) continue;
    double* out = sums.block(e.block(run.frame[i]));
    const std::size_t end = std::min(Lq, i + M + 1);
    for (std::size_t f = i; f < end; ++f) {
      if (!q[f]) continue;
      double* o = out + (f - i) * W;
      o[0] += 1;
      for (int a = 0; a < 3; ++a) {
        const double vi = v[3 * i + a], vf = v[3 * f + a];
        double* x = o + 1 + 5 * a;
        x[0] += vi;
        x[1] += vf;
        x[2] += vi * vi;
        x[3] += vf * vf;
        x[4] += vi * vf;
      }
    }
  }
}

}  // namespace

int main(int argc, char** argv) {
  try {
    const std::size_t frames = argc > 1 ? std::stoul(argv[1]) : 10000;
    const std::size_t particles = argc > 2 ? std::stoul(argv[2]) : 10000;
    const std::size_t reference = std::min<std::size_t>(argc > 3 ? std::stoul(argv[3]) : 20, particles);
    const double max_drop = argc > 4 ? std::stod(argv[4]) : 10.0;
    if (frames < 20 || particles < 1) {
      fmt::print(stderr,
                 "usage: bench_compare [FRAMES >= 20] [PARTICLES >= 1] [REFERENCE_PARTICLES] [MAX_DROP_D]\n");
      return 2;
    }
    Generator gen(frames);
    std::vector<double> time(frames);
    for (std::size_t k = 0; k < frames; ++k) time[k] = k * gen.dt;
    gc::EnsembleOptions eo;  // R_s = R_c = everywhere, 20 blocks, 200 resamples
    const gc::Ensemble ensemble(time, {true, true, true}, gen.flow(), gen.V0, eo, "bench");
    gc::MsdOptions mo;
    mo.max_drop = max_drop;
    gc::AutocorrelationOptions ao;  // 10 frames, 3 d
    const std::size_t msd_lags = gc::msd_max_lag(ensemble, mo),
                      acf_lags = gc::autocorrelation_max_lag(ensemble, ao);
    fmt::print(
        "bench_compare: {} frames x {} particles = {:.3g} samples x 3 axes; MSD lags 1..{} ({:g} d), "
        "autocorrelation lags 0..{} on {} frames; {} bootstrap blocks; spatial + temporal background\n",
        frames, particles, double(frames) * particles, msd_lags, msd_lags * ensemble.drop_per_frame(),
        acf_lags, ao.scale_frames, eo.bootstrap.blocks);

    gc::MsdSums msd(ensemble, msd_lags);
    gc::AutocorrelationSums acf(ensemble, ao.scale_frames, acf_lags);
    gc::MsdSums msd_ref(ensemble, msd_lags), msd_sub(ensemble, msd_lags);
    gc::AutocorrelationSums acf_ref(ensemble, ao.scale_frames, acf_lags),
        acf_sub(ensemble, ao.scale_frames, acf_lags);
    std::vector<std::uint32_t> frame_list(frames);
    for (std::size_t k = 0; k < frames; ++k) frame_list[k] = static_cast<std::uint32_t>(k);
    std::vector<gc::Vec3> pos;
    std::vector<gc::Run> runs;
    gc::BlockSums msd_tuned(eo.bootstrap.blocks, msd.width() * msd_lags),
        acf_tuned(eo.bootstrap.blocks, acf.width() * (acf_lags + 1));
    double t_gen = 0, t_split = 0, t_msd = 0, t_acf = 0, t_msd_ref = 0, t_acf_ref = 0, t_msd_sub = 0,
           t_acf_sub = 0;
    double t_msd_tuned = 0, t_acf_tuned = 0;
    const auto t_start = Clock::now();
    for (std::size_t p = 0; p < particles; ++p) {
      auto t0 = Clock::now();
      gen.track(pos);
      auto t1 = Clock::now();
      runs.clear();
      ensemble.split(static_cast<std::uint32_t>(p), frame_list, pos, {}, runs);
      auto t2 = Clock::now();
      for (const gc::Run& r : runs) msd.add(r);
      auto t3 = Clock::now();
      for (const gc::Run& r : runs) acf.add(r);
      auto t4 = Clock::now();
      t_gen += seconds(t0, t1);
      t_split += seconds(t1, t2);
      t_msd += seconds(t2, t3);
      t_acf += seconds(t3, t4);
      if (p + reference >= particles) {  // the last particles: FFTW plans and caches warm
        t_msd_sub += seconds(t2, t3);
        t_acf_sub += seconds(t3, t4);
        for (const gc::Run& r : runs) msd_sub.add(r);  // the same particles alone, to compare sums
        for (const gc::Run& r : runs) acf_sub.add(r);
        auto t5 = Clock::now();
        for (const gc::Run& r : runs) msd_ref.add_direct(r);
        auto t6 = Clock::now();
        for (const gc::Run& r : runs) acf_ref.add_direct(r);
        auto t7 = Clock::now();
        for (const gc::Run& r : runs) tuned_direct_msd(ensemble, r, msd_lags, msd_tuned);
        auto t7b = Clock::now();
        for (const gc::Run& r : runs) tuned_direct_acf(ensemble, r, ao.scale_frames, acf_lags, acf_tuned);
        auto t7c = Clock::now();
        t_msd_ref += seconds(t5, t6);
        t_acf_ref += seconds(t6, t7);
        t_msd_tuned += seconds(t7, t7b);
        t_acf_tuned += seconds(t7b, t7c);
      }
      if ((p + 1) % std::max<std::size_t>(1, particles / 10) == 0)
        fmt::print(stderr, "  {} / {} particles, {:.1f} s\n", p + 1, particles,
                   seconds(t_start, Clock::now()));
    }
    auto t8 = Clock::now();
    const gc::MsdResult mr = gc::msd_result(msd, mo);
    auto t9 = Clock::now();
    const gc::AutocorrelationResult ar = gc::autocorrelation_result(acf, ao);
    auto t10 = Clock::now();

    const double n = static_cast<double>(particles), nr = static_cast<double>(reference);
    fmt::print("\n| step | total s | ms per particle |\n|---|---|---|\n");
    fmt::print("| generate tracks (not statistics) | {:.2f} | {:.3f} |\n", t_gen, 1e3 * t_gen / n);
    fmt::print("| split into runs | {:.2f} | {:.3f} |\n", t_split, 1e3 * t_split / n);
    fmt::print("| MSD sums by FFT | {:.2f} | {:.3f} |\n", t_msd, 1e3 * t_msd / n);
    fmt::print("| autocorrelation sums by FFT | {:.2f} | {:.3f} |\n", t_acf, 1e3 * t_acf / n);
    fmt::print("| MSD bootstrap + fits (once) | {:.2f} | |\n", seconds(t8, t9));
    fmt::print("| autocorrelation bootstrap + fit (once) | {:.2f} | |\n", seconds(t9, t10));
    fmt::print(
        "\nReferences on the last {} particles (O(T M) pair loops; 'library' = MsdSums/AutocorrelationSums::"
        "add_direct, 'tuned' = the same sums with the field hoisted and flat arrays):\n\n"
        "| sums | FFT ms/particle | library direct ms/particle | ratio | tuned direct ms/particle | ratio | "
        "tuned direct for all {} particles, s | max rel. difference FFT vs library / tuned |\n"
        "|---|---|---|---|---|---|---|---|\n",
        reference, particles);
    if (reference > 0) {
      fmt::print("| MSD | {:.3f} | {:.2f} | {:.1f} | {:.2f} | {:.1f} | {:.0f} | {:.2g} / {:.2g} |\n",
                 1e3 * t_msd_sub / nr, 1e3 * t_msd_ref / nr, t_msd_ref / t_msd_sub, 1e3 * t_msd_tuned / nr,
                 t_msd_tuned / t_msd_sub, t_msd_tuned / nr * n,
                 max_relative_difference(msd_sub.sums(), msd_ref.sums(), msd.width()),
                 max_relative_difference(msd_sub.sums(), msd_tuned, msd.width()));
      fmt::print(
          "| autocorrelation | {:.3f} | {:.2f} | {:.1f} | {:.2f} | {:.1f} | {:.0f} | {:.2g} / {:.2g} |\n",
          1e3 * t_acf_sub / nr, 1e3 * t_acf_ref / nr, t_acf_ref / t_acf_sub, 1e3 * t_acf_tuned / nr,
          t_acf_tuned / t_acf_sub, t_acf_tuned / nr * n,
          max_relative_difference(acf_sub.sums(), acf_ref.sums(), acf.width()),
          max_relative_difference(acf_sub.sums(), acf_tuned, acf.width()));
    }
    if (mr.available && ar.available) {
      fmt::print("\nResults (true D = {:.1e}, {:.1e}, {:.1e} d^2/tau):", gen.D[0], gen.D[1], gen.D[2]);
      for (const gc::MsdAxis& ax : mr.axes)
        fmt::print(" D_{} = {:.4e} +- {:.1e}", "xyz"[ax.axis], ax.diffusion.value, ax.diffusion.error);
      fmt::print("; autocorrelation at 1 d:");
      const std::size_t m1 = std::min<std::size_t>(ensemble.lag_for_drop(1.0), ar.lag.size() - 1);
      for (const gc::AutocorrelationAxis& ax : ar.axes)
        fmt::print(" c{} = {:.4f} +- {:.4f}", "xyz"[ax.axis], ax.r[m1], ax.r_err[m1]);
      fmt::print("\n");
    }
    fmt::print("total {:.1f} s\n", seconds(t_start, Clock::now()));
    return 0;
  } catch (const std::exception& e) {
    fmt::print(stderr, "bench_compare: {}\n", e.what());
    return 1;
  }
}
