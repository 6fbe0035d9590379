// Tracking speed per stage on one core, images in memory (bench/README.md "Tracking").
//
//   bench_tracking_speed RENDER_DIR [REPEATS] [FRAMES] [centroid|least_squares] [--breakdown]
//                        [--positions FILE] [--refit-chain] [--cold]
//
// RENDER_DIR: a `granflow render` folder (img_*.png and render.yaml; bench/tracking_bench.sh leaves them in
// build/bench-tracking/work/snr20). Decodes FRAMES images (default 50) once, then tracks them REPEATS times
// (default 5) with each refinement option -- background correction, detection, refinement and linking, a
// fresh linker each time -- and prints, per stage, the fastest repetition's time per frame (the least
// disturbed by other processes on a shared machine), and frames per second. A fourth argument runs one option
// only (for a profiler). --breakdown adds, per option, where the detection's and the refinement's time goes
// (PeakFinder's DetectTimes, Refiner's RefineTimes: their sums over all repetitions, per frame, and the
// counts per frame). --positions FILE writes each option's detections of the first repetition (frame, row,
// col, radius, sigma_row, sigma_col; %.9g) to FILE.OPTION.csv, to compare two versions' results.
// --refit-chain refits only the fits whose model changed, until they stop moving (RefineOptions::refit_all
// false: Refiner::refit_chain) instead of every particle after each dropped fit. --cold starts every fit from
// the centroids (RefineOptions::warm_start false) instead of from the previous frame's fits; each repetition
// starts cold either way (Refiner::forget).
#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "granflow/tracking/ImageSequence.hpp"
#include "granflow/tracking/Linker.hpp"
#include "granflow/tracking/Tracker.hpp"

using namespace granflow::tracking;
using Clock = std::chrono::steady_clock;

namespace {

// The stage timers of the detection and the refinement (all repetitions), ms per frame, with each row's
// share of the fastest repetition's total (the timers' sum runs a little over it: it includes the slower
// repetitions).
std::string breakdown_table(const char* name, const FrameTracker& ft, double total_ms) {
  const DetectTimes& d = ft.peaks().times();
  const RefineTimes& r = ft.refiner().times();
  const double nd = static_cast<double>(std::max<std::size_t>(1, d.frames));
  const double nr = static_cast<double>(std::max<std::size_t>(1, r.frames));
  std::string out = fmt::format(
      "Breakdown, {} ({} frames timed; ms per frame, mean over the repetitions):\n\n"
      "| stage | ms / frame | share of the fastest total |\n|---|---|---|\n",
      name, r.frames);
  auto row = [&](const char* stage, double s, double n) {
    out += fmt::format("| {} | {:.3f} | {:.1f} % |\n", stage, 1e3 * s / n, 100 * 1e3 * s / n / total_ms);
  };
  row("detection: pixel noise", d.noise, nd);
  row("detection: reduction", d.reduce, nd);
  row("detection: template convolution", d.convolve, nd);
  row("detection: particle level (quantile)", d.level, nd);
  row("detection: maxima (dilation, scan)", d.maxima, nd);
  row("detection: sort, separation", d.separate, nd);
  row("refinement: first radii, peaks merged", r.radii, nr);
  row("refinement: centroid passes", r.centroid, nr);
  row("refinement: edge-width search", r.edge_width, nr);
  row("refinement: least-squares sweeps", r.sweeps, nr);
  row("refinement: coincident fits merged, refits", r.refits, nr);
  row("refinement: border-cut dropped", r.drop, nr);
  row("  least squares: neighbours, annulus pixels", r.ls_pixels, nr);
  row("  least squares: neighbours' discs subtracted", r.ls_neighbours, nr);
  row("  least squares: LM steps, covariance", r.ls_fit, nr);
  out += fmt::format(
      "\nPer frame: {:.1f} peaks, {:.1f} fits, {:.0f} pixels per fit, {:.1f} neighbours per fit, {:.2f} "
      "LM trial steps per fit ({:.2f} of them rejected; each trial and the start evaluate the model once); "
      "{:.1f} detections started from the previous frame's fits, {:.1f} cold (RefineOptions::warm_start).\n",
      static_cast<double>(d.peaks) / nd, static_cast<double>(r.fits) / nr,
      static_cast<double>(r.pixels) / std::max<double>(1, static_cast<double>(r.fits)),
      static_cast<double>(r.neighbours) / std::max<double>(1, static_cast<double>(r.fits)),
      static_cast<double>(r.evaluations) / std::max<double>(1, static_cast<double>(r.fits)),
      static_cast<double>(r.rejected) / std::max<double>(1, static_cast<double>(r.fits)),
      static_cast<double>(r.warm) / nr, static_cast<double>(r.cold) / nr);
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string> args;
  bool breakdown = false, refit_all = true, warm_start = true;
  std::string positions;
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--breakdown") == 0)
      breakdown = true;
    else if (std::strcmp(argv[i], "--refit-chain") == 0)
      refit_all = false;
    else if (std::strcmp(argv[i], "--cold") == 0)
      warm_start = false;
    else if (std::strcmp(argv[i], "--positions") == 0 && i + 1 < argc)
      positions = argv[++i];
    else
      args.emplace_back(argv[i]);
  }
  if (args.empty() || args.size() > 4 || (args.size() == 4 && !refinement_from_string(args[3]))) {
    std::fprintf(stderr,
                 "usage: bench_tracking_speed RENDER_DIR [REPEATS] [FRAMES] [centroid|least_squares] "
                 "[--breakdown] [--positions FILE] [--refit-chain] [--cold]\n");
    return 2;
  }
  const std::string dir = args[0];
  const int repeats = args.size() > 1 ? std::max(1, std::atoi(args[1].c_str())) : 5;
  const std::size_t frames =
      args.size() > 2 ? static_cast<std::size_t>(std::max(2, std::atoi(args[2].c_str()))) : 50;
  const std::string only = args.size() > 3 ? args[3] : "";
  std::vector<std::string> tables;
  try {
    std::ifstream in(dir + "/render.yaml");
    std::stringstream ss;
    ss << in.rdbuf();
    const TrackingConfig base = parse_tracking_config(ss.str(), dir + "/render.yaml");
    ImageSequence seq(dir + "/img_%05d.png");
    std::vector<cv::Mat> images;
    for (std::size_t k = 0; k < std::min(frames, seq.size()); ++k) images.push_back(seq.read(k));
    struct Option {
      const char* name;
      Refinement method;
      int centroid_iterations, sweeps;
    };
    const Option options[] = {{"centroid, 3 iterations", Refinement::Centroid, 3, 1},
                              {"least squares, 2 sweeps (default)", Refinement::LeastSquares, 2, 2}};
    std::printf("%zu images of %d x %d px from %s, fastest of %d repetitions, ms per frame:\n\n",
                images.size(), images[0].cols, images[0].rows, dir.c_str(), repeats);
    std::printf("| refinement | background | detection | refinement | linking | total | frames/s |\n");
    std::printf("|---|---|---|---|---|---|---|\n");
    for (const Option& op : options) {
      if (!only.empty() && only != to_string(op.method)) continue;
      TrackingConfig cfg = base;
      cfg.refine.method = op.method;
      cfg.refine.centroid_iterations = op.centroid_iterations;
      cfg.refine.sweeps = op.sweeps;
      cfg.refine.refit_all = refit_all;
      cfg.refine.warm_start = warm_start;
      FrameTracker ft(cfg);
      ft.background().prepare(seq);
      ft.process(images[0]);  // the first frame fits the edge width (least squares): not timed
      ft.peaks().set_profiling(breakdown);
      ft.refiner().set_profiling(breakdown);
      std::FILE* pos = nullptr;
      if (!positions.empty()) {
        const std::string path = positions + "." + to_string(op.method) + ".csv";
        pos = std::fopen(path.c_str(), "w");
        if (!pos) throw std::runtime_error("cannot write " + path);
        std::fprintf(pos, "frame,row,col,radius,sigma_row,sigma_col\n");
      }
      double best[4];
      std::fill(best, best + 4, std::numeric_limits<double>::infinity());
      for (int rep = 0; rep < repeats; ++rep) {
        const double f0 = ft.seconds_feature, d0 = ft.seconds_detect, r0 = ft.seconds_refine;
        double link = 0;
        Linker linker(cfg.link);
        ft.refiner().forget();  // each repetition starts cold, as a sequence does
        for (std::size_t k = 0; k < images.size(); ++k) {
          const Detections det = ft.process(images[k]);
          if (pos && rep == 0)
            for (const Detection& d : det)
              std::fprintf(pos, "%zu,%.9g,%.9g,%.9g,%.9g,%.9g\n", k, d.row, d.col, d.radius, d.sigma_row,
                           d.sigma_col);
          const auto t0 = Clock::now();
          linker.push(static_cast<std::int64_t>(k), det);
          link += std::chrono::duration<double>(Clock::now() - t0).count();
        }
        const double n = static_cast<double>(images.size());
        const double t[4] = {(ft.seconds_feature - f0) / n, (ft.seconds_detect - d0) / n,
                             (ft.seconds_refine - r0) / n, link / n};
        if (t[0] + t[1] + t[2] + t[3] < best[0] + best[1] + best[2] + best[3]) std::copy(t, t + 4, best);
      }
      if (pos) std::fclose(pos);
      const double total = best[0] + best[1] + best[2] + best[3];
      std::printf("| %s | %.3f | %.3f | %.3f | %.3f | %.3f | %.0f |\n", op.name, 1e3 * best[0], 1e3 * best[1],
                  1e3 * best[2], 1e3 * best[3], 1e3 * total, 1 / total);
      if (breakdown) tables.push_back(breakdown_table(op.name, ft, 1e3 * total));
    }
    for (const std::string& t : tables) std::printf("\n%s", t.c_str());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_tracking_speed: %s\n", e.what());
    return 1;
  }
  return 0;
}
