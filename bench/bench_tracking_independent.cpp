// The tracker on two generators side by side: granflow's own renderer (render_sheet, VirtualSheet.hpp, with
// its truth) and the independent generator (tests/support/IndependentImages.hpp: analytic pixel coverage,
// another PSF, noise model and illumination). Both image the same scene: a random (RSA) packing of flat discs
// of d = 20 px +- 10 % (uniform in [18, 22] px; at 20 px per d the images are both larger and smaller than
// the nominal 1 d), 512 x 480 px, drifting down the rows at 0.2 and at 8 px per frame, particles entering and
// leaving. For clean (16-bit, no noise), SNR 20 and SNR 5 (8-bit), and each refinement option (centroid,
// least squares) it tracks in memory with default settings (only the calibration, 20 px per d, and the
// particle's image, `particle: {model: dark_disc, diameter_range_px: [18, 22]}`, configured) and prints a
// Markdown table: RMS error, its 99th percentile, recall, precision, false (unmatched, mostly double)
// detections per frame, pull RMS, correct links at 0.2 and 8 px per frame counting every detection
// (TruthScore.hpp), and ms per frame.
//
//   bench_tracking_independent [--frames N] [--fast-frames M] [--only NAME] [--background-frames K]
//                              [--write DIR] [--check]
//
// N frames at 0.2 px per frame (default 40; positions, recall, precision, pull and time come from these),
// M at 8 px per frame (default 20). --only runs one generator ("granflow render", "independent") or one noise
// level ("clean", "SNR 20", "SNR 5"). --background-frames K (a diagnostic, not default settings) prepares
// the temporal background of the 0.2 px-per-frame runs from K frames of a longer drift (another RSA packing
// of the same population, imaged by the same camera) instead of the tracked frames themselves, so that the
// background's error at slow drift (pixels rarely seen clear) can be told from the refinement's. --write DIR
// also writes the independent generator's images as PNG with a truth CSV
// (DIR/<noise>_drift<v>/frame_00000.png ..., truth.csv; IndependentImages.hpp write_sequence) for other
// trackers (bench/trackpy_independent.sh). --check (a test, `TrackingGoals.BothGenerators`) tracks with the
// default refinement only (least squares) and exits 1 unless, on both generators, issue 17's goals hold: RMS
// <= 0.05 px at SNR 20 and <= 0.12 px at SNR 5, recall >= 99 %, precision >= 99.5 %, correct links
// >= 99.9 % at 0.2 px per frame and >= 99 % at 8 px per frame; and the pull RMS (error / reported sigma per
// axis, 1 = honest) in [0.8, 1.25] at every noise level.
#include <fmt/format.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "IndependentImages.hpp"
#include "IndependentTruth.hpp"
#include "granflow/schema/Error.hpp"
#include "granflow/tracking/Linker.hpp"
#include "granflow/tracking/Tracker.hpp"
#include "granflow/tracking/TruthScore.hpp"
#include "granflow/tracking/VirtualSheet.hpp"

using namespace granflow;
using namespace granflow::tracking;
namespace ind = granflow::independent;
using Clock = std::chrono::steady_clock;

namespace {

constexpr double kPpd = 20;
constexpr int kRows = 480, kCols = 512;

struct Level {
  const char* name;
  double snr;
  int bits;
};

struct Sequence {
  std::vector<cv::Mat> frames;  // CV_32F in [0, 1]
  std::vector<std::vector<SheetTruth>> truth;
};

// The camera of granflow render: 20 px per d, an xz sheet at y = 0, 0.05 d thick; pixel (0, 0) at x = rows /
// 20 d, z = 0.
SheetImaging render_camera(const Level& lv) {
  SheetImaging im;
  im.camera.px_per_d = kPpd;
  im.camera.plane = schema::Axes::XZ;
  im.camera.sheet = {0.0, 0.05};
  im.camera.origin_row = 0, im.camera.origin_col = 0;
  im.camera.x_at_origin = kRows / kPpd, im.camera.h_at_origin = 0;
  im.camera.frame_interval_tau = 1;
  im.camera.tau_seconds = 0.01;
  im.rows = kRows, im.cols = kCols;
  im.snr = lv.snr;
  im.bit_depth = lv.bits;
  im.seed = 3;
  return im;
}

// The independent generator's optics: dark discs on a bright background, Gaussian PSF 0.8 px, 10 % cos^4
// vignetting, 1 % PRNU with noise (none when clean).
ind::Optics independent_optics(const Level& lv) {
  ind::Optics o;
  o.look = ind::Look::DarkDisc;
  o.rows = kRows, o.cols = kCols;
  o.psf_sigma = 0.8;
  o.vignetting = 0.1;
  o.snr = lv.snr;
  o.prnu = lv.snr > 0 ? 0.01 : 0;
  o.bit_depth = lv.bits;
  o.seed = 3;
  return o;
}

cv::Mat to_float(const cv::Mat& img, int bits) {
  cv::Mat f;
  img.convertTo(f, CV_32F, 1.0 / (bits == 16 ? 65535.0 : 255.0));
  return f;
}

// The scene (the independent generator's truth) imaged by granflow render: spheres centred in the sheet
// (cross-section radius = radius), radius a / 20 d.
Sequence by_render(const std::vector<ind::Truth>& scene, const Level& lv) {
  const SheetImaging im = render_camera(lv);
  Sequence s;
  for (std::size_t k = 0; k < scene.size(); ++k) {
    std::vector<SheetParticle> p;
    for (const ind::Disc& d : scene[k]) {
      const auto xz = im.camera.to_physical(d.row, d.col);
      p.push_back({d.id, xz[0], im.camera.sheet.position, xz[1], d.radius / kPpd});
    }
    std::vector<SheetTruth> truth;
    s.frames.push_back(to_float(render_sheet(p, im, static_cast<std::int64_t>(k), &truth), lv.bits));
    s.truth.push_back(std::move(truth));
  }
  return s;
}

Sequence by_independent(const std::vector<ind::Truth>& scene, const Level& lv) {
  const ind::Optics o = independent_optics(lv);
  Sequence s;
  for (std::size_t k = 0; k < scene.size(); ++k) {
    s.frames.push_back(to_float(ind::render(scene[k], o, static_cast<std::int64_t>(k)), lv.bits));
    s.truth.push_back(ind::to_sheet_truth(scene[k], kPpd));
  }
  return s;
}

struct Result {
  TruthScore score;
  double ms_per_frame = 0;
};

// Default settings: the calibration (20 px per d), the particle's image (dark discs of 18-22 px) and the
// refinement option only.
// background: the frames the temporal background is prepared from (nullptr: the tracked frames).
Result track(const Sequence& s, Refinement method, int bits,
             const std::vector<cv::Mat>* background = nullptr) {
  TrackingConfig cfg =
      parse_tracking_config(render_camera({"", 0, bits}).camera.describe() +
                                "particle: {model: dark_disc, diameter_range_px: [18, 22]}\n",
                            "bench");
  cfg.refine.method = method;
  FrameTracker ft(cfg);
  ft.background().prepare(background ? *background : s.frames);
  ft.set_grey_step(1.0 / (bits == 16 ? 65535.0 : 255.0));
  Linker linker(cfg.link);
  TruthScorer scorer(kPpd, kRows, kCols);
  double seconds = 0;
  for (std::size_t k = 0; k < s.frames.size(); ++k) {
    const auto t0 = Clock::now();
    const Detections det = ft.process(s.frames[k]);
    const auto ids = linker.push(static_cast<std::int64_t>(k), det);
    seconds += std::chrono::duration<double>(Clock::now() - t0).count();
    scorer.add(static_cast<std::int64_t>(k), s.truth[k], det, ids);
  }
  return {scorer.score(), 1e3 * seconds / static_cast<double>(s.frames.size())};
}

[[noreturn]] void usage(const std::string& why) {
  std::fprintf(stderr,
               "bench_tracking_independent: %s\nusage: bench_tracking_independent [--frames N] "
               "[--fast-frames M] [--only NAME] [--background-frames K] [--write DIR] [--check]\n",
               why.c_str());
  std::exit(2);
}

}  // namespace

int main(int argc, char** argv) {
  int frames = 40, fast_frames = 20, background_frames = 0;
  std::string write_dir, only;
  bool check = false;
  int failures = 0;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) usage(a + " needs a value");
      return argv[++i];
    };
    auto count = [&](const std::string& v) {
      char* end = nullptr;
      const long n = std::strtol(v.c_str(), &end, 10);
      if (*end != 0 || n < 2 || n > 10000) usage(a + " " + v + ": a whole number of frames from 2 to 10000");
      return static_cast<int>(n);
    };
    if (a == "--frames")
      frames = count(value());
    else if (a == "--fast-frames")
      fast_frames = count(value());
    else if (a == "--background-frames")
      background_frames = count(value());
    else if (a == "--write")
      write_dir = value();
    else if (a == "--only")
      only = value();
    else if (a == "--check")
      check = true;
    else
      usage("unknown argument " + a);
  }
  try {
    const auto t_start = Clock::now();
    const std::vector<Level> levels = {{"clean", 0, 16}, {"SNR 20", 20, 8}, {"SNR 5", 5, 8}};
    const ind::Population pop;  // d = 20 px +- 10 %, gap >= 0.5 px
    ind::DriftSpec slow, fast;
    slow.frames = frames, slow.v_row = 0.2, slow.seed = 11;
    fast.frames = fast_frames, fast.v_row = 8, fast.seed = 12;
    const ind::Optics geometry = independent_optics(levels[0]);
    const auto scene_slow = ind::drift_scene(geometry, pop, slow),
               scene_fast = ind::drift_scene(geometry, pop, fast);
    double visible = 0;
    for (const auto& t : scene_slow) visible += static_cast<double>(t.size()) / scene_slow.size();

    std::printf(
        "## Tracking on two generators: %d x %d px, dark discs d = 20 px +- 10 %% (RSA packing, %.0f "
        "visible per frame), default settings (20 px per d; particle: dark discs, diameter_range_px [18, "
        "22])\n\n",
        kCols, kRows, visible);
    std::printf(
        "Positions, recall, precision, false detections, pull and time from %d frames at 0.2 px per "
        "frame; links also from %d frames at 8 px per frame. Links count every detection (a link with "
        "an unmatched end is wrong). RMS = sqrt(rms_row^2 + rms_col^2) px (per axis in brackets); p99 = "
        "99th percentile of |error|. Time: background correction, detection, refinement, linking, "
        "one core.\n\n",
        frames, fast_frames);
    if (background_frames > 0)
      std::printf(
          "Diagnostic (--background-frames %d, not default settings): the temporal background of the 0.2 "
          "px-per-frame runs is prepared from %d frames of a longer drift of another packing, not from the "
          "tracked frames.\n\n",
          background_frames, background_frames);
    std::printf(
        "| generator | noise | refinement | RMS px (row, col) | p99 px | recall | precision | false det. "
        "/ frame | pull RMS | links 0.2 px/frame | links 8 px/frame | ms / frame |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for (const char* gen : {"granflow render", "independent"}) {
      const bool independent = std::string(gen) == "independent";
      for (const Level& lv : levels) {
        if (!only.empty() && only != lv.name && only != gen) continue;
        const Sequence a = independent ? by_independent(scene_slow, lv) : by_render(scene_slow, lv);
        const Sequence b = independent ? by_independent(scene_fast, lv) : by_render(scene_fast, lv);
        Sequence bg;  // --background-frames: the frames of a longer drift
        if (background_frames > 0) {
          ind::DriftSpec longer = slow;
          longer.frames = background_frames;
          const auto scene_long = ind::drift_scene(geometry, pop, longer);
          bg = independent ? by_independent(scene_long, lv) : by_render(scene_long, lv);
        }
        for (Refinement m : {Refinement::Centroid, Refinement::LeastSquares}) {
          if (check && m != Refinement::LeastSquares) continue;
          const Result r = track(a, m, lv.bits, background_frames > 0 ? &bg.frames : nullptr),
                       f = track(b, m, lv.bits);
          const TruthScore& s = r.score;
          if (check) {
            auto goal = [&](bool ok, const char* what, double value) {
              if (ok) return;
              ++failures;
              std::fprintf(stderr, "GOAL NOT MET: %s, %s: %s = %.4f\n", gen, lv.name, what, value);
            };
            if (lv.snr == 20) goal(s.rms_total <= 0.05, "RMS px (<= 0.05)", s.rms_total);
            if (lv.snr == 5) goal(s.rms_total <= 0.12, "RMS px (<= 0.12)", s.rms_total);
            goal(s.recall() >= 0.99, "recall (>= 0.99)", s.recall());
            goal(s.precision() >= 0.995, "precision (>= 0.995)", s.precision());
            goal(s.link_accuracy() >= 0.999, "links at 0.2 px/frame (>= 0.999)", s.link_accuracy());
            goal(f.score.link_accuracy() >= 0.99, "links at 8 px/frame (>= 0.99)", f.score.link_accuracy());
            goal(s.pull_rms >= 0.8 && s.pull_rms <= 1.25, "pull RMS (0.8 to 1.25)", s.pull_rms);
          }
          std::printf(
              "| %s | %s | %s | %.4f (%.4f, %.4f) | %.3f | %.4f | %.4f | %.2f | %.2f | %.4f | %.4f | "
              "%.1f |\n",
              gen, lv.name, to_string(m), s.rms_total, s.rms[0], s.rms[1], s.error_p99, s.recall(),
              s.precision(), double(s.detections - s.true_detections) / s.frames, s.pull_rms,
              s.link_accuracy(), f.score.link_accuracy(), r.ms_per_frame);
          std::fflush(stdout);
        }
      }
    }
    if (!write_dir.empty()) {
      for (const Level& lv : levels)
        for (const auto* sc : {&scene_slow, &scene_fast}) {
          const std::string name =
              fmt::format("{}_drift{}", lv.snr > 0 ? fmt::format("snr{}", lv.snr) : "clean",
                          sc == &scene_slow ? "0.2" : "8");
          ind::write_sequence((std::filesystem::path(write_dir) / name).string(), *sc,
                              independent_optics(lv));
        }
      std::printf("\nIndependent images and truth written to %s/{clean,snr20,snr5}_drift{0.2,8}/\n",
                  write_dir.c_str());
    }
    std::printf("\n(%.0f s)\n", std::chrono::duration<double>(Clock::now() - t_start).count());
    if (check) {
      std::printf(failures ? "%d goal(s) not met\n" : "every goal checked holds on both generators\n",
                  failures);
      return failures ? 1 : 0;
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_tracking_independent: %s\n", e.what());
    return 1;
  }
  return 0;
}
