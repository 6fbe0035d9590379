// granflow track: laser-sheet images -> trajectories (tracking/Tracker.hpp).
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <memory>
#include <unordered_map>

#include "Commands.hpp"
#include "granflow/schema/Error.hpp"
#include "granflow/tracking/Tracker.hpp"
#include "granflow/tracking/TruthScore.hpp"

namespace granflow::cli {

namespace {

struct Opts {
  std::string images, config, output, refine, background, frame_log, truth;
  double search_range = NAN;
  int memory = -1;
  int threads = 1;
};

}  // namespace

Runner add_track(CLI::App& app) {
  auto o = std::make_shared<Opts>();
  app.add_option(
         "IMAGES", o->images,
         "image sequence: a folder of numbered images, a printf pattern (img_%05d.png) or a video file")
      ->required();
  app.add_option("-c,--config", o->config,
                 "tracking configuration (YAML; a render.yaml from granflow render works as is); see "
                 "tracking/README.md")
      ->required();
  app.add_option("-o,--output", o->output, "trajectory file to write (.h5)")->required();
  app.add_option("--refine", o->refine, "override refine.method: centroid or least_squares");
  app.add_option("--background", o->background,
                 "override background.method: temporal, spatial, file or none");
  app.add_option("--search-range", o->search_range, "override link.search_range, px");
  app.add_option("--memory", o->memory, "override link.memory, frames");
  app.add_option("-j,--threads", o->threads,
                 "frames detected and refined in parallel (0: one per hardware thread; default 1); the "
                 "output does not depend on it")
      ->check(CLI::Range(0, 1024));
  app.add_option(
      "--frame-log", o->frame_log,
      "per-frame table (TSV: frame, detections, linked, median SNR, median uncertainty px, status: tracked "
      "or 'gap: why'); default "
      "OUTPUT with .frames.tsv; 'none' for no table");
  app.add_option(
      "--truth", o->truth,
      "ground truth of rendered images (truth.h5 from granflow render): report the tracking errors "
      "against it (position rms and bias, pixel locking, recall, precision, correct links)");
  return [o]() {
    check_output_file(o->output, "--output", {o->images, o->config, o->truth}, {".h5", ".hdf5"});
    tracking::TrackingConfig c = tracking::load_tracking_config(o->config);
    if (!o->refine.empty()) {
      const auto method = tracking::refinement_from_string(o->refine);
      if (!method)
        throw CLI::ValidationError("--refine", "centroid or least_squares, not '" + o->refine + "'");
      c.refine.method = *method;
    }
    if (!o->background.empty()) {
      const auto method = tracking::background_method_from_string(o->background);
      if (!method)
        throw CLI::ValidationError("--background",
                                   "temporal, spatial, file or none, not '" + o->background + "'");
      c.background.method = *method;
    }
    if (!std::isnan(o->search_range)) c.link.search_range = o->search_range, c.link.adapt_search = false;
    if (o->memory >= 0) c.link.memory = o->memory;
    c.check(o->config);

    std::string log_path = o->frame_log;
    if (log_path.empty())
      log_path = std::filesystem::path(o->output).replace_extension(".frames.tsv").string();
    if (log_path != "none")
      check_output_file(log_path, "--frame-log", {o->images, o->config, o->truth, o->output}, {});
    if (!o->frame_log.empty() && log_path != "none") {
      // Refuse an unwritable table before tracking, not after the output is in place. (The default table sits
      // beside the output, whose folder the trajectory writer checks first.)
      const std::filesystem::path dir = std::filesystem::absolute(log_path).parent_path();
      if (!std::filesystem::is_directory(dir))
        throw InputError(log_path, "--frame-log", "its folder does not exist",
                         "a path in an existing folder, or none");
    }
    std::string table = "frame\tdetections\tlinked\tmedian_snr\tmedian_uncertainty_px\tstatus\n";
    std::int64_t seen = 0;
    // Ground truth, by frame number, in pixels of this calibration.
    std::unordered_map<std::int64_t, std::vector<tracking::SheetTruth>> truth;
    std::unique_ptr<tracking::TruthScorer> scorer;
    if (!o->truth.empty()) {
      truth = tracking::read_render_truth(o->truth, c.calibration);
    }
    auto report = [&](const tracking::FrameReport& r) {
      if (!r.gap.empty()) {
        spdlog::warn("frame {} skipped (a gap): {}", r.frame_number, r.gap);
        table += fmt::format("{}\t0\t0\tnan\tnan\tgap: {}\n", r.frame_number, r.gap);
        ++seen;
        return;
      }
      if (!o->truth.empty()) {
        if (!scorer) scorer = std::make_unique<tracking::TruthScorer>(c.calibration.px_per_d, r.rows, r.cols);
        auto it = truth.find(r.frame_number);
        if (it == truth.end())
          throw InputError(o->truth, "/frames/index", fmt::format("no frame {}", r.frame_number),
                           "the truth of every tracked image (the same render)");
        scorer->add(r.frame_number, it->second, r.found, r.ids);
      }
      table += fmt::format("{}\t{}\t{}\t{:.2f}\t{:.4f}\ttracked\n", r.frame_number, r.detections, r.linked,
                           r.median_snr, r.median_sigma_px);
      if (seen++ % 100 == 0)
        spdlog::info("frame {}: {} detections, {} linked, median SNR {:.1f}, median uncertainty {:.3f} px",
                     r.frame_number, r.detections, r.linked, r.median_snr, r.median_sigma_px);
    };
    const bool range = c.detect.diameter_min_px > 0 || c.detect.diameter_max_px > 0;
    spdlog::info(
        "tracking {} ({} of {} px, {} refinement, {} background, {} linking, search range {} px{}, memory {}; "
        "trajectories in {} and {}{})",
        o->images, tracking::to_string(c.model()),
        range ? fmt::format("{}-{}", c.detect.diameter_min_px, c.detect.diameter_max_px)
              : fmt::format("{}", c.detect.diameter_px),
        tracking::to_string(c.refine.method), tracking::to_string(c.background.method),
        tracking::to_string(c.link.motion), c.link.search_range,
        c.link.adapt_search ? " (then following the steps)" : "", c.link.memory, c.calibration.unit,
        c.calibration.time_unit, c.calibration.laser_sheet ? ", a laser-sheet section" : ", an image plane");
    const auto s = tracking::track_sequence(o->images, c, o->output, report, o->threads);
    if (log_path != "none") {
      const std::string tmp = log_path + ".partial";
      std::ofstream out(tmp, std::ios::binary);
      out << table;
      out.close();
      if (!out) throw RuntimeFailure("cannot write the frame log " + log_path);
      std::filesystem::rename(tmp, log_path);
    }
    for (const auto& w : s.warnings) spdlog::warn("{}", w);
    if (s.background_coverage.samples > 0) {
      const auto& cov = s.background_coverage;
      if (cov.filled_fraction > 0.05)
        spdlog::warn(
            "{}: more than 5 % of the image is never seen clearly (a slow or static region, or too "
            "few frames); background.samples (now {}) over a longer sequence, or background.method: "
            "spatial, may do better there",
            cov.describe(), c.background.samples);
      else
        spdlog::info("{}", cov.describe());
    }
    if (s.unreadable_frames > 0)
      spdlog::warn("{} of {} frames could not be used and are gaps (listed above and in {})",
                   s.unreadable_frames, s.frames + s.unreadable_frames, log_path);
    const double processing = s.seconds_feature + s.seconds_detect + s.seconds_refine + s.seconds_link;
    spdlog::info(
        "{} frames ({} missing), {} detections ({:.1f} per frame), {} trajectories, {} links ({} across "
        "gaps)",
        s.frames, s.missing_frames, s.detections, s.frames ? double(s.detections) / s.frames : 0.0,
        s.trajectories, s.link.links, s.link.links_after_gap);
    if (c.refine.method == tracking::Refinement::LeastSquares)
      spdlog::info("edge width {:.3f} px (fitted on the first frame)", s.edge_width_px);
    spdlog::info(
        "time: {:.2f} s total ({:.2f} s of it the temporal background); per frame {:.3f} ms reading ({:.3f} "
        "ms of it waited for: decoding runs up to 4 frames ahead on its own thread), {:.3f} ms background, {:.3f} "
        "ms detection, {:.3f} ms refinement, {:.3f} ms linking, {:.3f} ms writing ({:.3f} ms of it waited "
        "for: the output is written on its own thread) ({:.0f} frames/s without I/O, {:.0f} frames/s by the "
        "wall clock)",
        s.seconds_total, s.seconds_background, 1e3 * s.seconds_read / std::max<std::int64_t>(1, s.frames),
        1e3 * s.seconds_read_wait / std::max<std::int64_t>(1, s.frames),
        1e3 * s.seconds_feature / std::max<std::int64_t>(1, s.frames),
        1e3 * s.seconds_detect / std::max<std::int64_t>(1, s.frames),
        1e3 * s.seconds_refine / std::max<std::int64_t>(1, s.frames),
        1e3 * s.seconds_link / std::max<std::int64_t>(1, s.frames),
        1e3 * s.seconds_write / std::max<std::int64_t>(1, s.frames),
        1e3 * s.seconds_write_wait / std::max<std::int64_t>(1, s.frames),
        processing > 0 ? s.frames / processing : 0.0, s.seconds_total > 0 ? s.frames / s.seconds_total : 0.0);
    if (s.threads > 1)
      spdlog::info("{} threads: stage times above are summed over them; {:.0f} frames/s by the wall clock",
                   s.threads, s.seconds_total > 0 ? s.frames / s.seconds_total : 0.0);
    if (scorer) {
      const auto sc = scorer->score();
      spdlog::info("against the ground truth {} (well-cut: cross-section radius >= 0.4 d, inside the image):",
                   o->truth);
      std::string text = sc.describe();
      std::size_t a = 0;
      while (a < text.size()) {
        const std::size_t b = std::min(text.find('\n', a), text.size());
        spdlog::info("  {}", text.substr(a, b - a));
        a = b + 1;
      }
    }
    spdlog::info("wrote {}{}", s.output, log_path != "none" ? " and " + log_path : "");
    return kOk;
  };
}

}  // namespace granflow::cli
