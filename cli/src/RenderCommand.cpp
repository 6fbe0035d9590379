// granflow render: the virtual laser sheet (tracking/VirtualSheet.hpp) -- images and ground truth from a
// simulation file.
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "Commands.hpp"
#include "granflow/schema/Error.hpp"
#include "granflow/schema/TrajectoryReader.hpp"
#include "granflow/tracking/VirtualSheet.hpp"

namespace granflow::cli {

namespace {

struct Opts {
  std::string input, out, config;
  std::string plane;
  double sheet = NAN, thickness = NAN, px_per_d = NAN, start = NAN, interval_tau = NAN, interval_drop = NAN;
  double snr = NAN, blur = NAN, illumination = NAN, spots = NAN;
  std::int64_t frames = -1;
  std::vector<int> size;
  std::vector<double> window;
  int bit_depth = 0;
  std::int64_t seed = -1;
};

}  // namespace

Runner add_render(CLI::App& app) {
  auto o = std::make_shared<Opts>();
  app.add_option("SIMULATION", o->input, "simulation trajectory file (.h5, x y z positions)")->required();
  app.add_option("-o,--out", o->out, "output folder: img_00000.png ..., truth.h5, render.yaml")->required();
  app.add_option(
      "--config", o->config,
      "render configuration (YAML: calibration, imaging, timing blocks; a render.yaml repeats a render)");
  app.add_option("--plane", o->plane,
                 "sheet plane: xz (sheet at y = --sheet; default) or xy (at z = --sheet)");
  app.add_option("--sheet", o->sheet, "sheet position along its normal axis, d (default 2.5)");
  app.add_option("--thickness", o->thickness, "sheet thickness, d (default 0.05; the paper: < 0.1 d)");
  app.add_option("--px-per-d", o->px_per_d, "pixels per particle diameter (default 20, the paper's camera)");
  app.add_option("--size", o->size, "image size ROWS,COLS in px (default 480,512, the paper's CCD)")
      ->delimiter(',')
      ->expected(2);
  app.add_option(
         "--window", o->window,
         "physical coordinates X_TOP,H_LEFT (d) of the top-left pixel's centre (default: the image centred "
         "on the particles of the first frame)")
      ->delimiter(',')
      ->expected(2);
  app.add_option("--start", o->start, "time of the first image, tau (default: the file's first frame)");
  app.add_option("--frames", o->frames, "number of images (default: as many as fit)");
  app.add_option("--interval-tau", o->interval_tau, "time between images, tau");
  app.add_option("--interval-drop", o->interval_drop,
                 "mean drop of the particles in the window between images, d (the paper: 0.01 d)");
  app.add_option("--snr", o->snr, "contrast / noise at the background level (0: noise-free)");
  app.add_option("--blur", o->blur, "point-spread function sigma, px (default 0.6)");
  app.add_option("--illumination", o->illumination, "relative illumination non-uniformity (default 0)");
  app.add_option("--spots", o->spots, "index-mismatch spots per particle (default 0)");
  app.add_option("--bit-depth", o->bit_depth, "8 or 16 (default 8)");
  app.add_option("--seed", o->seed, "seed of the noise and defects (default 1)");
  return [o]() {
    check_output_folder(o->out, "--out", {o->input, o->config});
    tracking::RenderConfig rc;
    if (!o->config.empty()) {
      std::ifstream in(o->config, std::ios::binary);
      if (!in)
        throw InputError(o->config, "(file)", "cannot be opened", "a readable YAML render configuration");
      std::stringstream ss;
      ss << in.rdbuf();
      rc = tracking::parse_render_config(ss.str(), o->config);
    } else {
      rc.imaging.camera.px_per_d = 20;
      rc.imaging.camera.sheet = {2.5, 0.05};
    }
    auto& im = rc.imaging;
    auto& cam = im.camera;
    if (!o->plane.empty()) {
      if (o->plane == "xz")
        cam.plane = schema::Axes::XZ;
      else if (o->plane == "xy")
        cam.plane = schema::Axes::XY;
      else
        throw InputError("--plane", "plane", o->plane, "xz or xy");
    }
    if (!std::isnan(o->sheet)) cam.sheet.position = o->sheet;
    if (!std::isnan(o->thickness)) cam.sheet.thickness = o->thickness;
    if (!std::isnan(o->px_per_d)) cam.px_per_d = o->px_per_d;
    if (o->size.size() == 2) im.rows = o->size[0], im.cols = o->size[1];
    if (!std::isnan(o->snr)) im.snr = o->snr;
    if (!std::isnan(o->blur)) im.blur = o->blur;
    if (!std::isnan(o->illumination)) im.illumination = o->illumination;
    if (!std::isnan(o->spots)) im.spots = o->spots;
    if (o->bit_depth) im.bit_depth = o->bit_depth;
    if (o->seed >= 0) im.seed = static_cast<std::uint64_t>(o->seed);
    if (!std::isnan(o->start)) rc.timing.start = o->start;
    if (o->frames >= 0) rc.timing.frames = o->frames;
    if (!std::isnan(o->interval_tau)) rc.timing.interval_tau = o->interval_tau, rc.timing.interval_drop = 0;
    if (!std::isnan(o->interval_drop)) rc.timing.interval_drop = o->interval_drop, rc.timing.interval_tau = 0;
    if (rc.timing.interval_tau <= 0 && rc.timing.interval_drop <= 0)
      throw CLI::ValidationError("--interval-tau / --interval-drop",
                                 "give the time between images (tau) or the mean drop between images (d)");
    if (o->window.size() == 2) {
      cam.origin_row = cam.origin_col = 0;
      cam.x_at_origin = o->window[0], cam.h_at_origin = o->window[1];
    } else if (o->config.empty()) {
      // Centre the image on the particles of the first frame.
      schema::TrajectoryReader rd(o->input);
      if (rd.frame_count() > 0 && rd.metadata().axes == schema::Axes::XYZ) {
        const schema::Frame f = rd.read_frame(0);
        const int h = cam.plane == schema::Axes::XZ ? 2 : 1;
        double lo[2] = {1e300, 1e300}, hi[2] = {-1e300, -1e300};
        for (std::size_t i = 0; i < f.size(); ++i)
          for (int a = 0; a < 2; ++a) {
            const double v = f.position[3 * i + (a == 0 ? 0 : h)];
            lo[a] = std::min(lo[a], v), hi[a] = std::max(hi[a], v);
          }
        cam.origin_row = cam.origin_col = 0;
        cam.x_at_origin = 0.5 * (lo[0] + hi[0]) + 0.5 * (im.rows - 1) / cam.px_per_d;
        cam.h_at_origin = 0.5 * (lo[1] + hi[1]) - 0.5 * (im.cols - 1) / cam.px_per_d;
      }
    }
    spdlog::info("rendering {} ({} plane at {} = {} d, thickness {} d, {} x {} px at {} px/d, snr {})",
                 o->input, schema::to_string(cam.plane), schema::unmeasured_axis(cam.plane),
                 cam.sheet.position, cam.sheet.thickness, im.rows, im.cols, cam.px_per_d, im.snr);
    tracking::RenderSummary s;
    try {
      s = tracking::render_sequence(o->input, im, rc.timing, o->out);
    } catch (...) {  // its staging folder (OUT.partial, made and emptied by this render) goes with the error
      std::error_code ec;
      std::filesystem::remove_all(o->out + ".partial", ec);
      throw;
    }
    spdlog::info(
        "{} images in {} ({} tau apart, mean drop {:.4f} d = {:.3f} px per image, {:.1f} particles visible "
        "per image), ground truth {}; {:.1f} s",
        s.images, o->out, s.interval_tau, s.mean_drop_per_frame, s.mean_drop_per_frame * cam.px_per_d,
        s.mean_visible, s.truth_path, s.seconds);
    spdlog::info("track them with: granflow track {}/img_%05d.png --config {}/render.yaml -o tracked.h5",
                 o->out, o->out);
    return kOk;
  };
}

}  // namespace granflow::cli
