// Tracking speed per stage on one core, images in memory (bench/README.md "Tracking").
//
//   bench_tracking_speed RENDER_DIR [REPEATS] [FRAMES] [centroid|least_squares]
//
// RENDER_DIR: a `granflow render` folder (img_*.png and render.yaml; bench/tracking_bench.sh leaves them in
// build/bench-tracking/work/snr20). Decodes FRAMES images (default 50) once, then tracks them REPEATS times
// (default 5) with each refinement option -- background correction, detection, refinement and linking, a
// fresh linker each time -- and prints, per stage, the fastest repetition's time per frame (the least
// disturbed by other processes on a shared machine), and frames per second. A fourth argument runs one option
// only (for a profiler).
#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "granflow/tracking/ImageSequence.hpp"
#include "granflow/tracking/Linker.hpp"
#include "granflow/tracking/Tracker.hpp"

using namespace granflow::tracking;
using Clock = std::chrono::steady_clock;

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr,
                 "usage: bench_tracking_speed RENDER_DIR [REPEATS] [FRAMES] [centroid|least_squares]\n");
    return 2;
  }
  const std::string dir = argv[1];
  const int repeats = argc > 2 ? std::max(1, std::atoi(argv[2])) : 5;
  const std::size_t frames = argc > 3 ? static_cast<std::size_t>(std::max(2, std::atoi(argv[3]))) : 50;
  const std::string only = argc > 4 ? argv[4] : "";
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
      FrameTracker ft(cfg);
      ft.background().prepare(seq);
      ft.process(images[0]);  // the first frame fits the edge width (least squares): not timed
      double best[4];
      std::fill(best, best + 4, std::numeric_limits<double>::infinity());
      for (int rep = 0; rep < repeats; ++rep) {
        const double f0 = ft.seconds_feature, d0 = ft.seconds_detect, r0 = ft.seconds_refine;
        double link = 0;
        Linker linker(cfg.link);
        for (std::size_t k = 0; k < images.size(); ++k) {
          const Detections det = ft.process(images[k]);
          const auto t0 = Clock::now();
          linker.push(static_cast<std::int64_t>(k), det);
          link += std::chrono::duration<double>(Clock::now() - t0).count();
        }
        const double n = static_cast<double>(images.size());
        const double t[4] = {(ft.seconds_feature - f0) / n, (ft.seconds_detect - d0) / n,
                             (ft.seconds_refine - r0) / n, link / n};
        if (t[0] + t[1] + t[2] + t[3] < best[0] + best[1] + best[2] + best[3]) std::copy(t, t + 4, best);
      }
      const double total = best[0] + best[1] + best[2] + best[3];
      std::printf("| %s | %.3f | %.3f | %.3f | %.3f | %.3f | %.0f |\n", op.name, 1e3 * best[0], 1e3 * best[1],
                  1e3 * best[2], 1e3 * best[3], 1e3 * total, 1 / total);
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_tracking_speed: %s\n", e.what());
    return 1;
  }
  return 0;
}
