#include "granflow/tracking/Tracker.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <deque>
#include <fstream>
#include <future>
#include <memory>
#include <mutex>
#include <sstream>
#include <thread>

#include "ConfigYaml.hpp"
#include "granflow/schema/Error.hpp"
#include "granflow/schema/TrajectoryWriter.hpp"
#include "granflow/schema/YamlMap.hpp"
#include "granflow/tracking/ImageSequence.hpp"

namespace granflow::tracking {

using schema::YamlMap;

namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

}  // namespace

Calibration detail::read_calibration(YamlMap m, bool need_time) {
  Calibration c;
  c.px_per_d = m.required<double>("px_per_d", "pixels per particle diameter (> 0)");
  const std::string plane = m.optional<std::string>("sheet_plane", "xz", "xz or xy");
  if (plane == "xz")
    c.plane = schema::Axes::XZ;
  else if (plane == "xy")
    c.plane = schema::Axes::XY;
  else
    m.fail(m.full("sheet_plane"), m.node()["sheet_plane"], "'" + plane + "'",
           "xz (sheet at y = y_s, measures x and z) or xy (sheet at z = z_s)");
  const char* pos_key = c.plane == schema::Axes::XZ ? "sheet_y" : "sheet_z";
  c.sheet.position = m.required<double>(pos_key, "the sheet's position along its normal axis, d");
  c.sheet.thickness = m.required<double>("sheet_thickness", "the sheet's full thickness, d (> 0)");
  c.d_metres = m.optional<double>("d_metres", 1e-3, "the particle diameter in m");
  // Time unit: tau_seconds directly, or from g and the grain and fluid densities (g_eff = g (1 -
  // rho_f/rho_g)).
  for (const char* k : {"g", "rho_fluid"})
    if (!m.has("rho_grain")) m.get(k);  // only meaningful with rho_grain
  if (m.has("tau_seconds")) {
    c.tau_seconds = m.required<double>("tau_seconds", "sqrt(d / g_eff) in s");
  } else if (m.has("rho_grain")) {
    const double g = m.optional<double>("g", 9.81, "m/s^2");
    const double rf = m.optional<double>("rho_fluid", 0.0, "kg/m^3");
    const double rg = m.required<double>("rho_grain", "kg/m^3");
    c.tau_seconds = tau_seconds(c.d_metres, g, rf, rg);
  } else if (need_time) {
    m.fail(m.full("tau_seconds"), m.node(), "is missing",
           "tau_seconds, or rho_grain (and rho_fluid, g) to derive tau = sqrt(d / g_eff)");
  }
  if (m.has("frame_interval_tau"))
    c.frame_interval_tau = m.required<double>("frame_interval_tau", "tau per frame (> 0)");
  else if (m.has("fps"))
    c.frame_interval_tau =
        Calibration::interval_from_fps(m.required<double>("fps", "frames per second"), c.tau_seconds);
  else if (need_time)
    m.fail(m.full("frame_interval_tau"), m.node(), "is missing",
           "frame_interval_tau (tau per frame) or fps (Hz)");
  c.time_origin = m.optional<double>("time_origin", 0.0, "tau at frame number 0");
  auto pair = [&](const char* key, double& a, double& b) {
    if (!m.has(key)) {
      m.get(key);
      return;
    }
    const auto v = m.required<std::vector<double>>(key, "[a, b]");
    if (v.size() != 2) m.fail(m.full(key), m.node()[key], fmt::format("{} values", v.size()), "two numbers");
    a = v[0], b = v[1];
  };
  pair("origin_px", c.origin_row, c.origin_col);
  pair("origin_d", c.x_at_origin, c.h_at_origin);
  c.rows_downward = m.optional<bool>("rows_downward", true, "true or false");
  c.columns_reversed = m.optional<bool>("columns_reversed", false, "true or false");
  m.mention({"px_per_d", "sheet_plane", "sheet_y", "sheet_z", "sheet_thickness", "d_metres", "tau_seconds",
             "rho_grain", "rho_fluid", "g", "frame_interval_tau", "fps", "time_origin", "origin_px",
             "origin_d", "rows_downward", "columns_reversed"});
  m.finish();
  return c;
}

void TrackingConfig::check(const std::string& source) const {
  calibration.check(source);
  // The stage options are checked by their constructors (Background, PeakFinder, Refiner, Linker); their
  // refusals are re-issued naming this configuration's source and the key as written in it.
  auto named = [&](const char* block, auto&& make) {
    try {
      make();
    } catch (const InputError& e) {
      std::string field = e.field();
      if (field.rfind(block, 0) != 0 && field != "px_per_d") field = std::string(block) + field;
      throw InputError(source, field, e.value(), e.allowed());
    }
  };
  named("background.", [&] { (void)Background(background, polarity, calibration.px_per_d); });
  named("detect.", [&] { (void)PeakFinder(detect); });
  named("refine.", [&] { (void)Refiner(refine); });
  named("link.", [&] { (void)Linker(link); });
}

std::string TrackingConfig::describe() const {
  std::string s = calibration.describe();
  s += fmt::format("polarity: {}\n", to_string(polarity));
  s += fmt::format(
      "background:\n  method: {}\n  percentile: {}\n  samples: {}\n  radius_px: {}\n  file: \"{}\"\n",
      to_string(background.method), background.percentile, background.samples, background.radius_px,
      background.file);
  s += fmt::format("detect:\n  min_snr: {}\n  min_fraction: {}\n  min_separation: {}\n  scale: {}\n",
                   detect.min_snr, detect.min_fraction, detect.min_separation, detect.scale);
  s += fmt::format(
      "refine:\n  method: {}\n  centroid_iterations: {}\n  tolerance: {}\n  mask_margin: {}\n  sweeps: {}\n"
      "  iterations: {}\n  edge_width: {}\n  edge_margin: {}\n",
      to_string(refine.method), refine.centroid_iterations, refine.tolerance, refine.mask_margin,
      refine.sweeps, refine.iterations, refine.edge_width, refine.edge_margin);
  s += fmt::format("link:\n  motion: {}\n", to_string(link.motion));
  if (link.motion == Motion::Brownian)  // diffusion_px2 > 0 sets the search range (one of the two keys)
    s +=
        fmt::format("  diffusion_px2: {}\n  localisation_px: {}\n", link.diffusion_px2, link.localisation_px);
  if (link.motion == Motion::Flow || link.diffusion_px2 == 0)
    s += fmt::format("  search_range: {}\n", link.search_range);
  s += fmt::format(
      "  unlinked_penalty: {}\n  memory: {}\n  flow_cell: {}\n"
      "  radius_weight: {}\n  initial_velocity: [{}, {}]\n  estimate_initial_drift: {}\n  predict: {}\n"
      "  consensus: {}\n",
      link.unlinked_penalty, link.memory, link.flow_cell, link.radius_weight, link.initial_velocity[0],
      link.initial_velocity[1], link.estimate_initial_drift, link.predict, link.consensus);
  return s;
}

TrackingConfig parse_tracking_config(const std::string& text, const std::string& file) {
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::ParserException& e) {
    throw InputError(file, fmt::format("line {}", e.mark.line + 1), "is not valid YAML: " + e.msg,
                     "a YAML tracking configuration (tracking/README.md)");
  }
  if (!root.IsDefined() || root.IsNull())
    throw InputError(file, "(file)", "is empty",
                     "a YAML tracking configuration with at least a calibration block");
  TrackingConfig c;
  c.text = text;
  YamlMap top(root, "", file);
  for (const char* ignored : {"imaging", "timing", "source"})
    top.get(ignored);  // a render.yaml's other blocks
  if (!top.has("calibration"))
    top.fail("calibration", root, "is missing", "a calibration block (px_per_d, frame interval, sheet, tau)");
  c.calibration = detail::read_calibration(top.child("calibration"));
  const std::string pol =
      top.optional<std::string>("polarity", "dark_on_bright", "dark_on_bright or bright_on_dark");
  if (pol == "dark_on_bright")
    c.polarity = Polarity::DarkOnBright;
  else if (pol == "bright_on_dark")
    c.polarity = Polarity::BrightOnDark;
  else
    top.fail("polarity", root["polarity"], "'" + pol + "'", "dark_on_bright or bright_on_dark");
  const double D = c.calibration.px_per_d;
  if (top.has("background")) {
    YamlMap b = top.child("background");
    const std::string m = b.optional<std::string>("method", "temporal", "temporal, spatial, file or none");
    if (const auto method = background_method_from_string(m))
      c.background.method = *method;
    else
      b.fail(b.full("method"), b.node()["method"], "'" + m + "'", "temporal, spatial, file or none");
    c.background.percentile = b.optional<double>("percentile", c.background.percentile, "50 to 100");
    c.background.samples = b.optional<int>("samples", c.background.samples, "frames, >= 3");
    c.background.radius_px = b.optional<double>("radius_px", c.background.radius_px, "px, >= 0");
    c.background.file = b.optional<std::string>("file", "", "a background image");
    b.finish();
  } else
    top.get("background");
  c.detect.diameter_px = D;
  if (top.has("detect")) {
    YamlMap d = top.child("detect");
    c.detect.min_snr = d.optional<double>("min_snr", c.detect.min_snr, ">= 0");
    c.detect.min_fraction = d.optional<double>("min_fraction", c.detect.min_fraction, "0 to 1");
    c.detect.min_separation = d.optional<double>("min_separation", c.detect.min_separation, "px, >= 0");
    c.detect.scale = d.optional<int>("scale", c.detect.scale, "0 (automatic) to 16");
    d.finish();
  } else
    top.get("detect");
  c.refine.diameter_px = D;
  if (top.has("refine")) {
    YamlMap r = top.child("refine");
    const std::string m = r.optional<std::string>("method", "least_squares", "centroid or least_squares");
    if (const auto method = refinement_from_string(m))
      c.refine.method = *method;
    else
      r.fail(r.full("method"), r.node()["method"], "'" + m + "'", "centroid or least_squares");
    c.refine.centroid_iterations =
        r.optional<int>("centroid_iterations", c.refine.centroid_iterations, "1 to 100");
    c.refine.tolerance = r.optional<double>("tolerance", c.refine.tolerance, "px, > 0");
    c.refine.mask_margin = r.optional<double>("mask_margin", c.refine.mask_margin, "px, >= 0");
    c.refine.sweeps = r.optional<int>("sweeps", c.refine.sweeps, "1 to 20");
    c.refine.iterations = r.optional<int>("iterations", c.refine.iterations, "1 to 50");
    c.refine.edge_width = r.optional<double>("edge_width", c.refine.edge_width, "px, 0 = fit it");
    c.refine.edge_margin = r.optional<double>("edge_margin", c.refine.edge_margin, "radii, -1 to 1");
    r.finish();
  } else
    top.get("refine");
  c.link.search_range = 0.5 * D;
  c.link.unlinked_penalty = 0.35 * D;  // below half a spacing: see LinkerOptions::unlinked_penalty
  if (top.has("link")) {
    YamlMap l = top.child("link");
    // motion: flow (the paper's, default) or brownian (Linker.hpp): brownian's defaults are no radius term
    // and an unlinked penalty of search_range / sqrt(2), and its search range may come from diffusion_px2.
    const std::string m = l.optional<std::string>("motion", "flow", "flow or brownian");
    if (const auto motion = motion_from_string(m))
      c.link.motion = *motion;
    else
      l.fail(l.full("motion"), l.node()["motion"], "'" + m + "'", "flow or brownian");
    const bool brownian = c.link.motion == Motion::Brownian;
    if (brownian) c.link.unlinked_penalty = 0, c.link.radius_weight = 0;
    c.link.diffusion_px2 = l.optional<double>("diffusion_px2", 0.0, "px^2 per frame, >= 0 (brownian)");
    c.link.localisation_px = l.optional<double>("localisation_px", 0.0, "px, >= 0 (brownian)");
    if (!brownian && (l.has("diffusion_px2") || l.has("localisation_px"))) {
      const char* key = l.has("diffusion_px2") ? "diffusion_px2" : "localisation_px";
      l.fail(l.full(key), l.node()[key], "given with motion: flow", "only with motion: brownian");
    }
    if (c.link.diffusion_px2 > 0 && l.has("search_range"))
      l.fail(l.full("search_range"), l.node()["search_range"], "given with diffusion_px2",
             "one of search_range or diffusion_px2 (which sets the search range k sqrt(4 D + 4 sigma^2))");
    c.link.search_range = l.optional<double>("search_range", c.link.search_range, "px, > 0");
    c.link.memory = l.optional<int>("memory", c.link.memory, "frames, >= 0");
    c.link.unlinked_penalty =
        l.optional<double>("unlinked_penalty", c.link.unlinked_penalty,
                           brownian ? "px, >= 0 (0: search_range / sqrt(2))" : "px, >= 0 (0: search_range)");
    c.link.flow_cell = l.optional<double>("flow_cell", c.link.flow_cell, "px, > 0");
    c.link.radius_weight =
        l.optional<double>("radius_weight", c.link.radius_weight, ">= 0 (0: positions only)");
    if (l.has("initial_velocity")) {
      const auto v = l.required<std::vector<double>>("initial_velocity", "[row, col] px per frame");
      if (v.size() != 2)
        l.fail(l.full("initial_velocity"), l.node()["initial_velocity"], fmt::format("{} values", v.size()),
               "[row, col] px per frame");
      c.link.initial_velocity = {v[0], v[1]};
    } else
      l.get("initial_velocity");
    c.link.estimate_initial_drift =
        l.optional<bool>("estimate_initial_drift", c.link.estimate_initial_drift, "true or false");
    c.link.predict = l.optional<bool>("predict", c.link.predict, "true or false");
    c.link.consensus = l.optional<bool>("consensus", c.link.consensus, "true or false");
    l.finish();
  } else
    top.get("link");
  top.finish();
  c.check(file);
  return c;
}

TrackingConfig load_tracking_config(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path, "(file)", "cannot be opened", "a readable YAML tracking configuration");
  std::stringstream ss;
  ss << in.rdbuf();
  return parse_tracking_config(ss.str(), path);
}

FrameTracker::FrameTracker(const TrackingConfig& c)
    : background_(c.background, c.polarity, c.calibration.px_per_d), peaks_(c.detect), refiner_(c.refine) {}

FrameTracker::FrameTracker(const TrackingConfig& c, const Background& b)
    : background_(b), peaks_(c.detect), refiner_(c.refine) {}

Detections FrameTracker::process(const cv::Mat& frame) {
  auto t0 = Clock::now();
  background_.feature(frame, feature_);
  auto t1 = Clock::now();
  const std::vector<Peak> pk = peaks_.find(feature_);
  auto t2 = Clock::now();
  Detections d = refiner_.refine(feature_, pk, peaks_.pixel_noise());
  auto t3 = Clock::now();
  seconds_feature += std::chrono::duration<double>(t1 - t0).count();
  seconds_detect += std::chrono::duration<double>(t2 - t1).count();
  seconds_refine += std::chrono::duration<double>(t3 - t2).count();
  return d;
}

TrackSummary track_sequence(const std::string& images, const TrackingConfig& config,
                            const std::string& output,
                            const std::function<void(const FrameReport&)>& on_frame, int threads) {
  const auto wall0 = Clock::now();
  TrackSummary sum;
  config.check("tracking configuration");
  if (threads < 0 || threads > 1024)
    throw InputError("tracking", "threads", fmt::format("{}", threads), "0 (all cores) to 1024");
  const int workers =
      threads > 0 ? threads : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  sum.threads = workers;
  ImageSequence seq(images);
  FrameTracker ft(config);
  {
    const auto t = Clock::now();
    ft.background().prepare(seq);
    sum.seconds_background = since(t);
    sum.background_coverage = ft.background().coverage();
  }
  // One grey level, in the frames' [0, 1] units (ImageSequence: 8-bit / 255, 16-bit / 65535, float kept).
  const int bits = seq.bit_depth();
  const double grey_step = bits == 8 ? 1.0 / 255.0 : bits == 16 ? 1.0 / 65535.0 : 0.0;
  ft.set_grey_step(grey_step);
  Linker linker(config.link);
  const Calibration& cal = config.calibration;

  schema::Metadata meta;
  meta.source = schema::Source::Experiment;
  meta.axes = cal.plane;
  meta.sheet = cal.sheet;
  meta.fields.uncertainty = true;
  meta.fields.quality = true;
  meta.quality_definition =
      "detection signal-to-noise ratio: particle-template response over its noise (tracking/PeakFinder.hpp)";
  meta.d_metres = cal.d_metres;
  meta.tau_seconds = cal.tau_seconds;
  meta.producer = "granflow track";
  meta.configuration = config.describe();
  meta.inputs = {images};
  schema::TrajectoryWriter writer(output, meta);

  // Linking, writing and reporting of one frame's detections, in frame order.
  std::vector<double> snr, sig;
  auto consume = [&](std::size_t k, int rows, int cols, const Detections& det) {
    auto t = Clock::now();
    const std::int64_t number = seq.frame_number(k);
    const std::vector<std::int64_t> ids = linker.push(number, det);
    sum.seconds_link += since(t);
    t = Clock::now();
    schema::Frame fr;
    fr.time = cal.time_of_frame(static_cast<double>(number));
    fr.index = number;
    const std::size_t n = det.size();
    fr.id = ids;
    fr.position.resize(2 * n);
    fr.uncertainty.resize(2 * n);
    fr.quality.resize(n);
    FrameReport rep;
    rep.frame_number = number;
    rep.detections = n;
    snr.clear(), sig.clear();
    for (std::size_t i = 0; i < n; ++i) {
      const auto xh = cal.to_physical(det[i].row, det[i].col);
      fr.position[2 * i] = xh[0], fr.position[2 * i + 1] = xh[1];
      fr.uncertainty[2 * i] = static_cast<float>(cal.px_to_d(det[i].sigma_row));
      fr.uncertainty[2 * i + 1] = static_cast<float>(cal.px_to_d(det[i].sigma_col));
      fr.quality[i] = static_cast<float>(std::min(det[i].quality, 1e30));
      snr.push_back(det[i].quality);
      sig.push_back(0.5 * (det[i].sigma_row + det[i].sigma_col));
    }
    writer.append_frame(fr);
    sum.seconds_write += since(t);
    auto median = [](std::vector<double>& v) {
      if (v.empty()) return 0.0;
      auto m = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
      std::nth_element(v.begin(), m, v.end());
      return *m;
    };
    rep.median_snr = median(snr);
    rep.median_sigma_px = median(sig);
    rep.linked = static_cast<std::size_t>(linker.stats().links) -
                 static_cast<std::size_t>(sum.link.links);  // this frame's links
    rep.rows = rows, rep.cols = cols;
    rep.found = det;
    rep.ids = ids;
    sum.link = linker.stats();
    sum.frames += 1;
    sum.detections += static_cast<std::int64_t>(n);
    if (on_frame) on_frame(rep);
  };

  // Worker trackers (threads > 1), made after the first frame has fixed the edge width; each job takes an
  // idle one and gives it back. At most `workers` jobs are in flight, so one is always idle when a job
  // starts. (Declared before the jobs: a job still running when an error unwinds is waited for first.)
  std::vector<std::unique_ptr<FrameTracker>> pool;
  std::vector<FrameTracker*> idle;
  std::mutex idle_mutex;
  struct Job {
    std::size_t k;
    int rows, cols;
    std::future<Detections> det;
  };
  std::deque<Job> jobs;
  auto finish_oldest = [&]() {
    Job& j = jobs.front();
    const Detections det = j.det.get();  // rethrows a worker's exception here
    consume(j.k, j.rows, j.cols, det);
    jobs.pop_front();
  };
  // Frames are decoded one ahead, on their own thread, while the previous one is processed: decoding a
  // 512 x 480 PNG (zlib's inflate) costs a third to a half of a frame's refinement, and overlapped it costs
  // the wall clock nothing where a second core is free. (ImageSequence::read is thread-safe; reads stay in
  // frame order, so a video is still read sequentially.)
  struct Decoded {
    cv::Mat img;
    std::string gap;  // an InputError's message: the frame is a gap
    double seconds = 0;
  };
  auto decode = [&seq](std::size_t k) {
    Decoded d;
    const auto t = Clock::now();
    try {
      d.img = seq.read(k);
    } catch (const InputError& e) {
      d.gap = e.what();
    }
    d.seconds = since(t);
    return d;
  };
  std::future<Decoded> ahead;
  if (seq.size() > 0) ahead = std::async(std::launch::async, decode, std::size_t{0});
  bool first = true;
  for (std::size_t k = 0; k < seq.size(); ++k) {
    const auto t = Clock::now();
    Decoded dec = ahead.get();  // rethrows anything but an InputError (memory, a decoder's own failure)
    sum.seconds_read_wait += since(t);
    sum.seconds_read += dec.seconds;
    if (k + 1 < seq.size()) ahead = std::async(std::launch::async, decode, k + 1);
    if (!dec.gap.empty()) {
      // One unusable frame is a gap, reported, not the end of the run (issue 17); the linker bridges it
      // like an absent frame number (link.memory). A sequence with no readable frame at all failed above,
      // in the background pass or in bit_depth().
      while (!jobs.empty()) finish_oldest();  // reports stay in frame order
      sum.unreadable_frames += 1;
      FrameReport rep;
      rep.frame_number = seq.frame_number(k);
      rep.gap = std::move(dec.gap);
      if (on_frame) on_frame(rep);
      continue;
    }
    cv::Mat img = std::move(dec.img);
    if (workers == 1 || first) {
      first = false;
      consume(k, img.rows, img.cols, ft.process(img));
      if (workers > 1) {
        TrackingConfig wc = config;
        if (ft.refiner().edge_width() > 0) wc.refine.edge_width = ft.refiner().edge_width();
        for (int w = 0; w < workers; ++w) {
          pool.push_back(std::make_unique<FrameTracker>(wc, ft.background()));
          pool.back()->set_grey_step(grey_step);
          idle.push_back(pool.back().get());
        }
      }
      continue;
    }
    if (static_cast<int>(jobs.size()) >= workers) finish_oldest();
    FrameTracker* tracker = nullptr;
    {
      std::lock_guard<std::mutex> lock(idle_mutex);
      tracker = idle.back();
      idle.pop_back();
    }
    const int rows = img.rows, cols = img.cols;
    jobs.push_back(
        {k, rows, cols, std::async(std::launch::async, [tracker, image = std::move(img), &idle, &idle_mutex] {
           struct GiveBack {
             FrameTracker* t;
             std::vector<FrameTracker*>& idle;
             std::mutex& m;
             ~GiveBack() {
               std::lock_guard<std::mutex> lock(m);
               idle.push_back(t);
             }
           } give_back{tracker, idle, idle_mutex};
           return tracker->process(image);
         })});
  }
  while (!jobs.empty()) finish_oldest();
  // No particle in any frame: the settings do not fit the images, which is an error, not an empty result.
  if (sum.detections == 0)
    throw InputError(
        images, "detections",
        fmt::format("none in {} frame(s){}", sum.frames,
                    sum.unreadable_frames ? fmt::format(" ({} unreadable)", sum.unreadable_frames) : ""),
        fmt::format("particles in the images; check polarity (now {}: particles {} than the background), "
                    "calibration.px_per_d (the particle diameter in px, now {}) and background.method (now "
                    "{}; a static particle vanishes into a temporal background)",
                    to_string(config.polarity),
                    config.polarity == Polarity::DarkOnBright ? "darker" : "brighter", cal.px_per_d,
                    to_string(config.background.method)));
  {
    const auto t = Clock::now();
    writer.finish();
    sum.seconds_write += since(t);
  }
  sum.missing_frames = static_cast<std::int64_t>(seq.missing().size());
  sum.warnings = seq.warnings();
  sum.trajectories = linker.stats().new_trajectories;
  sum.edge_width_px = ft.refiner().edge_width();
  sum.seconds_feature = ft.seconds_feature;
  sum.seconds_detect = ft.seconds_detect;
  sum.seconds_refine = ft.seconds_refine;
  for (const auto& w : pool) {
    sum.seconds_feature += w->seconds_feature;
    sum.seconds_detect += w->seconds_detect;
    sum.seconds_refine += w->seconds_refine;
  }
  sum.seconds_total = since(wall0);
  sum.output = output;
  return sum;
}

}  // namespace granflow::tracking
