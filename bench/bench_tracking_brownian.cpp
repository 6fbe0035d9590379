// Diffusion constants of Brownian particles through the whole image pipeline, on both generators (issue 17:
// "for Brownian spots: D within 3 % of the truth"). The scene, images, configuration and estimators are
// tests/support/BrownianTracking.hpp's: hard-core Brownian particles of 11 px +- 10 %, imaged as bright
// Gaussian spots by the independent generator and as dark discs by granflow render, tracked with the README's
// colloid configuration only (calibration and `particle: {model, diameter_px: 11}`), D from the MSD of the
// trajectories against the truth's own D from the exact positions (same pairs' statistic). Prints a
// Markdown table over the grid: area fraction 0.05 and 0.3, rms step 0.5 and 2 px per frame, SNR 20 and 5.
//
//   bench_tracking_brownian [--frames N] [--size S] [--seed K] [--phi X] [--step X] [--snr X]
//                           [--only GENERATOR] [--extra YAML] [--check] [--write DIR]
//
// N frames per movie (default 60), S x S px images (default 384). --phi, --step, --snr run one value of
// that axis of the grid. --only runs one generator ("independent" or "render"). --extra adds lines to the
// configuration (a diagnostic, not what a user gives: "link: {motion: flow}" is the laser sheet's linking).
// --check (the test slow.tracking_brownian_grid) exits 1 unless every per-lag D(m) / D_truth(m) (lags 1, 2,
// 5, 10, the localisation noise subtracted by the steps' covariance) is within 3 %; the reported-sigma
// estimator and the slope are printed beside it. --write DIR also saves every movie, for another tracker
// (bench/trackpy_brownian.sh): DIR/GEN_phiX_stepX_snrX/ (GEN independent or render) with frame_00000.png ...
// and truth.csv (BrownianTracking.hpp write_movie), and granflow.tsv, this row's numbers (the case, D /
// D_truth at lags 1, 2, 5, 10, visible and detected per frame, the truth's D(m) in px^2 per frame).
#include <chrono>
#include <cstdio>
#include <fstream>
#include <cstdlib>
#include <string>
#include <vector>

#include "BrownianTracking.hpp"

using namespace granflow;
namespace bw = granflow::brownian;
using Clock = std::chrono::steady_clock;

namespace {

[[noreturn]] void usage(const std::string& why) {
  std::fprintf(stderr,
               "bench_tracking_brownian: %s\nusage: bench_tracking_brownian [--frames N] [--size S] "
               "[--seed K] [--phi X] [--step X] [--snr X] [--only independent|render] [--extra YAML] [--check] [--write DIR]\n",
               why.c_str());
  std::exit(2);
}

int whole(const std::string& flag, const std::string& v, long lo, long hi) {
  char* end = nullptr;
  const long n = std::strtol(v.c_str(), &end, 10);
  if (v.empty() || *end != 0 || n < lo || n > hi)
    usage(flag + " " + v + ": a whole number from " + std::to_string(lo) + " to " + std::to_string(hi));
  return static_cast<int>(n);
}

}  // namespace

int main(int argc, char** argv) {
  int frames = 60, size = 384, seed = 1;
  std::string only, extra, write;
  std::vector<double> phis = {0.05, 0.3}, steps = {0.5, 2.0}, snrs = {20.0, 5.0};
  bool check = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) usage(a + " needs a value");
      return argv[++i];
    };
    if (a == "--frames")
      frames = whole(a, value(), 12, 10000);
    else if (a == "--size")
      size = whole(a, value(), 128, 4096);
    else if (a == "--seed")
      seed = whole(a, value(), 1, 1000000);
    else if (a == "--only") {
      only = value();
      if (only != "independent" && only != "render") usage("--only " + only + ": independent or render");
    } else if (a == "--extra")
      extra = value() + "\n";
    else if (a == "--phi" || a == "--step" || a == "--snr") {
      const std::string v = value();
      char* end = nullptr;
      const double x = std::strtod(v.c_str(), &end);
      if (v.empty() || *end != 0 || !(x > 0) || (a == "--phi" && !(x < 0.5)) || (a != "--phi" && !(x <= 1000)))
        usage(a + " " + v + (a == "--phi" ? ": an area fraction in (0, 0.5)" : ": a number in (0, 1000]"));
      (a == "--phi" ? phis : a == "--step" ? steps : snrs) = {x};
    } else if (a == "--check")
      check = true;
    else if (a == "--write")
      write = value();
    else
      usage("unknown argument " + a);
  }
  int failures = 0;
  try {
    const auto t0 = Clock::now();
    std::printf(
        "## Brownian D through the images: %d x %d px, %d frames, particles of 11 px +- 10 %% (hard cores), "
        "colloid configuration only (2.85 px per um, 30 fps; particle: {model: bright_spot | dark_disc, "
        "diameter_px: 11})%s%s\n\n",
        size, size, frames, extra.empty() ? "" : "; added: ", extra.substr(0, extra.size() - 1).c_str());
    std::printf(
        "D / D_truth, the truth's D from the exact positions by the same estimator (pairs starting 2 "
        "diameters inside the image). Lags 1, 2, 5, 10: D(m) = (MSD(m) + 2 C) / (4 m), C = <dr_n . "
        "dr_{n+1}> the covariance of successive steps (-2 sigma^2 for localisation noise; Vestergaard et "
        "al. 2014). Reported sigma, lags 1 and 10: D(m) = (MSD(m) - 4 sigma^2) / (4 m), sigma^2 the mean "
        "reported variance per axis (below 1 px^2). Slope: least squares of MSD over lags 1-10. sigma px: "
        "rms reported / sqrt((C_truth - C) / 2), the localisation error the tracked steps show. D_truth(1) / D_set: the truth's MSD(1) / 4 over "
        "the free D set (collisions lower it).\n\n");
    std::printf(
        "| generator | phi | rms step px | SNR | visible / frame | detections / frame | sigma px (reported "
        "/ steps) | D_truth(1) / D_set | lag 1 | lag 2 | lag 5 | lag 10 | reported sigma: lag 1 | lag 10 | "
        "slope | worst |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for (bw::Generator g : {bw::Generator::Independent, bw::Generator::Render}) {
      if (!only.empty() && (only == "independent") != (g == bw::Generator::Independent)) continue;
      for (double phi : phis)
        for (double step : steps)
          for (double snr : snrs) {
            bw::Case c;
            c.area_fraction = phi, c.rms_step = step, c.snr = snr, c.frames = frames;
            c.rows = c.cols = size, c.seed = static_cast<std::uint64_t>(seed);
            char name[96];
            std::snprintf(name, sizeof name, "/%s_phi%g_step%g_snr%g",
                          g == bw::Generator::Independent ? "independent" : "render", phi, step, snr);
            const std::string dir = write.empty() ? "" : write + name;
            const bw::Result r = bw::run(c, g, extra, dir);
            if (!dir.empty()) {
              std::ofstream t(dir + "/granflow.tsv");
              t.precision(10);
              t << "generator\tphi\tstep\tsnr\tlag1\tlag2\tlag5\tlag10\tvisible\tdetections\ttruth1\ttruth2\ttruth5\ttruth10\n"
                << bw::to_string(g) << '\t' << phi << '\t' << step << '\t' << snr;
              for (int k = 0; k < 4; ++k) t << '\t' << r.D_lag[k] / r.D_truth_lag[k];
              t << '\t' << r.visible << '\t' << r.detections;
              for (int k = 0; k < 4; ++k) t << '\t' << r.D_truth_lag[k];
              t << '\n';
              if (!t) throw std::runtime_error(dir + "/granflow.tsv: cannot write");
            }
            std::printf("| %s | %.2f | %.1f | %.0f | %.1f | %.1f | %.4f / %.4f | %.4f |", bw::to_string(g), phi,
                        step, snr, r.visible, r.detections, r.sigma, r.sigma_cov, r.D_truth_plain[0] / r.D_set);
            for (int k = 0; k < 4; ++k) std::printf(" %.4f |", r.D_lag[k] / r.D_truth_lag[k]);
            std::printf(" %.4f | %.4f | %.4f | %.4f |\n", r.D_rep_lag[0] / r.D_truth_plain[0],
                        r.D_rep_lag[3] / r.D_truth_plain[3], r.D_slope / r.D_truth_slope, r.worst());
            std::fflush(stdout);
            if (check && r.worst() > 0.03) {
              ++failures;
              std::fprintf(stderr, "GOAL NOT MET: %s, phi %.2f, step %.1f px, SNR %.0f: |D / D_truth - 1| = %.4f\n",
                           bw::to_string(g), phi, step, snr, r.worst());
            }
          }
    }
    std::printf("\n(%.0f s)\n", std::chrono::duration<double>(Clock::now() - t0).count());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_tracking_brownian: %s\n", e.what());
    return 1;
  }
  if (check) {
    std::printf(failures ? "%d case(s) outside 3 %%\n" : "D within 3 %% of the truth at every lag, every case\n",
                failures);
    return failures ? 1 : 0;
  }
  return 0;
}
