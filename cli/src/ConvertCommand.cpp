#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>

#include "Commands.hpp"
#include "granflow/schema/Error.hpp"
#include "granflow/schema/Export.hpp"
#include "granflow/schema/LammpsDump.hpp"
#include "granflow/schema/TrajectoryReader.hpp"
#include "granflow/schema/TrajectoryWriter.hpp"
#include "granflow/tracking/Calibration.hpp"
#include "granflow/tracking/TrackedCsv.hpp"
#include "granflow/tracking/TrackedCsvWriter.hpp"

namespace granflow::cli {

namespace {

struct Opts {
  std::vector<std::string> inputs;
  std::string output, from = "auto";
  bool xdmf = false;
  // LAMMPS
  double dt = 0, length_per_d = 1, time_per_tau = 1;
  std::vector<long long> frozen_types;
  // units of the output (simulation: tau = sqrt(d/g))
  double d_metres = 1e-3, tau_seconds = 0, g = 9.81;
  // tracked CSV
  double px_per_d = 20, px_per_unit = 0, frames_per_tau = 0, frame_interval = 0, fps = 0, rho_fluid = 0,
         rho_grain = 0, time_origin = 0;
  std::string unit = "d", time_unit, sheet_plane = "xz";
  double sheet_position = NAN, sheet_thickness = 0.1;
  std::vector<double> origin_px{0, 0}, origin_d{0, 0}, origin{0, 0};
  bool rows_upward = false, columns_reversed = false;
  // Whether an option was given (by its name, e.g. "--fps").
  std::map<std::string, CLI::Option*> named;
  bool given(const std::string& name) const {
    auto it = named.find(name);
    return it != named.end() && it->second->count() > 0;
  }
  // XYZ
  std::size_t stride = 1;
  // Options by what they apply to: each is refused where it would be silently ignored.
  std::vector<CLI::Option*> lammps_options, csv_options, unit_options;
  CLI::Option *stride_option = nullptr, *xdmf_option = nullptr;
};

std::string ext_of(const std::string& p) {
  std::string e = std::filesystem::path(p).extension().string();
  for (auto& c : e) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return e;
}

std::string detect(const Opts& o) {
  if (o.from != "auto") return o.from;
  const std::string e = ext_of(o.inputs.front());
  if (e == ".h5" || e == ".hdf5") return "h5";
  if (e == ".csv") return "csv";
  std::ifstream in(o.inputs.front());
  if (!in) throw InputError(o.inputs.front(), "(file)", "cannot be opened", "a readable input file");
  std::string line;
  while (std::getline(in, line) && line.empty()) {
  }
  if (line.rfind("ITEM:", 0) == 0) return "lammps";
  throw InputError(o.inputs.front(), "(format)", "not recognised (not .h5, not .csv, no 'ITEM:' dump header)",
                   "a LAMMPS text dump, a trackpy CSV or a granflow .h5; or say --from lammps|csv|h5");
}

std::string output_kind(const std::string& out) {
  const std::string e = ext_of(out);
  if (e == ".h5" || e == ".hdf5") return "h5";
  if (e == ".xdmf" || e == ".xmf") return "xdmf";
  if (e == ".xyz" || e == ".extxyz") return "xyz";
  if (e == ".csv") return "csv";
  throw CLI::ValidationError("--output", "'" + out + "': the extension must be .h5, .xdmf, .xyz or .csv");
}

void write_h5(const Opts& o, const schema::Metadata& m, const std::vector<schema::Frame>& frames) {
  schema::write_trajectories(o.output, m, frames);
  std::size_t rows = 0;
  for (const auto& f : frames) rows += f.size();
  std::cout << fmt::format("wrote {} ({} frames, {} rows)\n", o.output, frames.size(), rows);
  if (o.xdmf) {
    std::string x = std::filesystem::path(o.output).replace_extension(".xdmf").string();
    schema::write_xdmf(schema::TrajectoryReader(o.output), x);
    std::cout << "wrote " << x << " (open it in ParaView)\n";
  }
}

int from_lammps(const Opts& o) {
  schema::LammpsDumpOptions lo;
  if (o.dt > 0) lo.dt_tau = o.dt;
  lo.length_per_d = o.length_per_d;
  lo.time_per_tau = o.time_per_tau;
  lo.frozen_types = o.frozen_types;
  schema::Fields fields;
  schema::LammpsDumpColumns cols;
  auto frames = schema::read_lammps_dumps(o.inputs, lo, fields, cols);
  schema::Metadata m;
  m.source = schema::Source::Simulation;
  m.axes = schema::Axes::XYZ;
  m.fields = fields;
  m.d_metres = o.d_metres;
  m.tau_seconds = o.tau_seconds > 0 ? o.tau_seconds : tracking::tau_seconds(o.d_metres, o.g, 0, 1);
  m.producer = "granflow convert (LAMMPS text dump)";
  m.inputs = o.inputs;
  m.configuration = fmt::format(
      "lammps_dump:\n  dt_tau: {}\n  length_per_d: {}\n  time_per_tau: {}\n  positions: \"{}\"\n"
      "  imported: [id, position{}{}{}{}]\n  ignored: [{}]\n  d_metres: {}\n  tau_seconds: {}\n",
      lo.dt_tau ? fmt::format("{}", *lo.dt_tau) : std::string("null  # ITEM: TIME"), lo.length_per_d,
      lo.time_per_tau, cols.position_kind, fields.velocity ? ", velocity" : "",
      fields.angular_velocity ? ", angular_velocity" : "", fields.diameter ? ", diameter" : "",
      fields.flags ? fmt::format(", flags (frozen: type {})", fmt::join(lo.frozen_types, " or ")) : "",
      fmt::join(cols.ignored, ", "), m.d_metres, m.tau_seconds);
  if (!cols.ignored.empty()) spdlog::info("columns not imported: {}", fmt::join(cols.ignored, " "));
  write_h5(o, m, frames);
  return kOk;
}

// The calibration of a tracked CSV import from the command line (the options mirror the tracking
// configuration's calibration: keys, Calibration.hpp): px per length unit and the unit (d, um, mm, m, px),
// the time unit (tau, s, ms, frame) and the frame interval in it or a frame rate, the orientation, and a
// laser sheet only when one of the sheet options is given (without: an image-plane file, measured axes x, y,
// as a microscope's colloids). Contradictory or inapplicable options are refused (exit 2), naming them.
tracking::Calibration csv_calibration(const Opts& o) {
  auto refuse_with = [&](const char* opt, const std::string& why) {
    if (o.given(opt)) throw CLI::ValidationError(opt, why);
  };
  tracking::Calibration c;
  c.unit = o.unit;
  // Length: --px-per-d (pixels per particle diameter, unit d) or --px-per-unit (pixels per length unit).
  if (o.given("--px-per-d") && o.given("--px-per-unit"))
    throw CLI::ValidationError("--px-per-d/--px-per-unit", "give one of them, not both");
  if (c.unit != "d")
    refuse_with("--px-per-d", "is pixels per particle diameter, but --unit is " + c.unit +
                                  "; give --px-per-unit (pixels per " + c.unit + ")");
  if (c.unit == "px") {
    if (o.given("--px-per-unit") && o.px_per_unit != 1)
      throw CLI::ValidationError("--px-per-unit",
                                 fmt::format("{}: must be 1 (or absent) for --unit px", o.px_per_unit));
    c.px_per_d = 1;
  } else if (o.given("--px-per-unit")) {
    c.px_per_d = o.px_per_unit;
  } else if (c.unit == "d") {
    c.px_per_d = o.px_per_d;  // default 20 px per d (the paper's camera)
  } else {
    throw CLI::RequiredError("--px-per-unit (pixels per " + c.unit + ")");
  }
  if (c.unit == "d")
    c.d_metres = o.d_metres;
  else {
    refuse_with("--d-metres", "is the particle diameter of unit d, but --unit is " + c.unit +
                                  (c.unit == "px" ? " (size unknown)" : " (a fixed size)"));
    c.d_metres = schema::fixed_unit_size(c.unit);  // 0 for px: unknown
  }

  // Time: the unit (tau only with d: tau = sqrt(d / g_eff)), then the frame interval in it or a frame rate.
  if (o.time_unit.empty() && c.unit != "d")
    throw CLI::RequiredError("--time-unit (s, ms or frame with --unit " + c.unit + ")");
  c.time_unit = o.time_unit.empty() ? "tau" : o.time_unit;
  if (c.time_unit == "tau" && c.unit != "d")
    throw CLI::ValidationError("--time-unit", "tau with --unit " + c.unit +
                                                  ": tau = sqrt(d / g_eff) is defined through d; give s, ms "
                                                  "or frame");
  int intervals = 0;
  for (const char* k : {"--frames-per-tau", "--frame-interval", "--fps"}) intervals += o.given(k);
  if (intervals > 1)
    throw CLI::ValidationError("--frames-per-tau/--frame-interval/--fps", "give one of them, not more");
  if (c.time_unit == "tau") {
    // tau in s: --tau-seconds, or sqrt(d / g_eff) with g_eff = g (1 - rho_fluid / rho_grain).
    c.tau_seconds = o.tau_seconds > 0 ? o.tau_seconds
                                      : tracking::tau_seconds(o.d_metres, o.g, o.rho_fluid,
                                                              o.rho_grain > 0 ? o.rho_grain : 1);
    if (o.frames_per_tau > 0)
      c.frame_interval_tau = 1.0 / o.frames_per_tau;
    else if (o.frame_interval > 0)
      c.frame_interval_tau = o.frame_interval;
    else if (o.fps > 0) {
      if (!(o.rho_grain > 0) && !(o.tau_seconds > 0))
        throw CLI::RequiredError(
            "--rho-grain or --tau-seconds (with --fps in tau: grain density, kg/m^3, for g_eff = g(1 - "
            "rho_fluid/rho_grain), or tau in s)");
      c.frame_interval_tau = tracking::Calibration::interval_from_fps(o.fps, c.tau_seconds);
    } else
      throw CLI::RequiredError("--frames-per-tau, --frame-interval or --fps (how camera frames map to time)");
  } else {
    for (const char* k : {"--frames-per-tau", "--tau-seconds", "--rho-grain", "--rho-fluid", "--g"})
      refuse_with(k, "applies to time unit tau = sqrt(d / g_eff) only, but --time-unit is " + c.time_unit);
    c.tau_seconds = schema::fixed_unit_size(c.time_unit);  // 0 for frame: unknown
    if (c.time_unit == "frame") {
      refuse_with("--fps", "is given with --time-unit frame (the time is the frame number)");
      if (o.given("--frame-interval") && o.frame_interval != 1)
        throw CLI::ValidationError(
            "--frame-interval",
            fmt::format("{}: must be 1 (or absent) for --time-unit frame", o.frame_interval));
      c.frame_interval_tau = 1;
    } else if (o.frame_interval > 0) {
      c.frame_interval_tau = o.frame_interval;
    } else if (o.fps > 0) {
      c.frame_interval_tau =
          tracking::Calibration::interval_from_fps(o.fps, c.tau_seconds);  // 1/(fps t_unit)
    } else {
      throw CLI::RequiredError("--frame-interval or --fps (" + c.time_unit +
                               " per frame, or frames per second)");
    }
  }
  c.time_origin = o.time_origin;

  // A laser sheet when any sheet option is given; otherwise an image plane (x against the rows, y along the
  // columns).
  c.laser_sheet = o.given("--sheet-position") || o.given("--sheet-plane") || o.given("--sheet-thickness");
  if (c.laser_sheet) {
    if (std::isnan(o.sheet_position))
      throw CLI::RequiredError(
          "--sheet-position (the laser sheet's coordinate along the unmeasured axis, in the length unit)");
    c.plane = *schema::axes_from_string(o.sheet_plane);
    c.sheet = {o.sheet_position, o.sheet_thickness};
  } else {
    c.plane = schema::Axes::XY;
    c.sheet = {};
  }
  // Orientation: a reference pixel and its coordinates (--origin in the length unit; --origin-d in d).
  if (o.given("--origin") && o.given("--origin-d"))
    throw CLI::ValidationError("--origin/--origin-d", "give one of them, not both");
  if (c.unit != "d")
    refuse_with("--origin-d", "is in particle diameters, but --unit is " + c.unit + "; give --origin");
  const auto& origin = o.given("--origin") ? o.origin : o.origin_d;
  c.origin_row = o.origin_px[0];
  c.origin_col = o.origin_px[1];
  c.x_at_origin = origin[0];
  c.h_at_origin = origin[1];
  c.rows_downward = !o.rows_upward;
  c.columns_reversed = o.columns_reversed;
  return c;
}

int from_csv(const Opts& o) {
  const tracking::Calibration c = csv_calibration(o);
  auto t = tracking::read_tracked_csv(o.inputs.front(), c);
  if (!t.ignored_columns.empty()) spdlog::info("columns not imported: {}", fmt::join(t.ignored_columns, " "));
  if (!c.laser_sheet)
    spdlog::info("an image-plane file (measured axes x, y; no laser sheet: give --sheet-position for one)");
  write_h5(o, t.metadata, t.frames);
  return kOk;
}

// The `granflow convert TRACKS.csv` options that read an exported CSV back with calibration `c`: every
// calibration term the file records, in the options of its units.
std::string import_options(const tracking::Calibration& c) {
  const bool d = c.unit == "d", tau = c.time_unit == "tau";
  std::string s;
  if (d)
    s = fmt::format("--px-per-d {}", c.px_per_d);
  else
    s = fmt::format("--unit {}{}", c.unit,
                    c.unit == "px" ? "" : fmt::format(" --px-per-unit {}", c.px_per_d));
  if (c.laser_sheet)
    s += fmt::format(" --sheet-plane {} --sheet-position {} --sheet-thickness {}", schema::to_string(c.plane),
                     c.sheet.position, c.sheet.thickness);
  s += fmt::format(" --origin-px {} {} {} {} {}{}{}", c.origin_row, c.origin_col,
                   d ? "--origin-d" : "--origin", c.x_at_origin, c.h_at_origin,
                   c.rows_downward ? "" : " --rows-upward", c.columns_reversed ? " --columns-reversed" : "");
  if (d) s += fmt::format(" --d-metres {}", c.d_metres);
  if (!tau || !d) s += fmt::format(" --time-unit {}", c.time_unit);
  if (tau && c.tau_seconds > 0) s += fmt::format(" --tau-seconds {}", c.tau_seconds);
  if (c.time_unit == "frame")
    ;  // the time is the frame number
  else if (c.frame_interval_tau > 0)
    s += tau ? fmt::format(" --frames-per-tau {}", 1.0 / c.frame_interval_tau)
             : fmt::format(" --frame-interval {}", c.frame_interval_tau);
  else
    s += tau ? " --frames-per-tau N (the file records no frame interval)"
             : " --frame-interval N (the file records no frame interval)";
  if (c.time_origin != 0) s += fmt::format(" --time-origin {}", c.time_origin);
  return s;
}

// An option that does not apply to this conversion is refused (exit 2), not silently ignored.
void refuse_ignored_options(const Opts& o, const std::string& from, const std::string& to) {
  const std::string what =
      fmt::format("this is a {} -> .{} conversion", from == "lammps" ? "LAMMPS dump" : "." + from, to);
  auto refuse = [&](const std::vector<CLI::Option*>& opts, const std::string& why) {
    for (const CLI::Option* opt : opts)
      if (opt && opt->count() > 0) throw CLI::ValidationError(opt->get_name(), why + "; leave it out");
  };
  if (from == "h5" && to == "csv")
    refuse(o.csv_options,
           "a .h5 -> .csv export takes the calibration the file records (its configuration's "
           "calibration: block)");
  if (from != "lammps") refuse(o.lammps_options, "applies to LAMMPS dumps only (" + what + ")");
  if (from != "csv") refuse(o.csv_options, "applies to a tracked CSV input only (" + what + ")");
  if (from == "h5") refuse(o.unit_options, "sets the units of a LAMMPS or CSV import (" + what + ")");
  if (to != "xyz") refuse({o.stride_option}, "applies to an extended XYZ output only (" + what + ")");
  if (to != "h5") refuse({o.xdmf_option}, "writes the sidecar of a .h5 output (" + what + ")");
}

int from_h5(const Opts& o, const std::string& kind) {
  if (o.inputs.size() != 1) throw CLI::ValidationError("INPUT", "give exactly one .h5 file to export");
  schema::ReaderOptions ro;
  ro.verify = true;  // an export carries every row: refuse what validate refuses
  schema::TrajectoryReader r(o.inputs.front(), ro);
  if (kind == "xdmf") {
    schema::write_xdmf(r, o.output);
    std::cout << fmt::format("wrote {} ({} frames; open it in ParaView)\n", o.output, r.frame_count());
  } else if (kind == "xyz") {
    schema::XyzOptions xo;
    xo.frame_stride = o.stride;
    schema::write_extended_xyz(r, o.output, xo);
    std::cout << fmt::format("wrote {} ({} frames; open it in OVITO)\n", o.output,
                             (r.frame_count() + o.stride - 1) / o.stride);
  } else if (kind == "csv") {
    const auto e = tracking::write_tracked_csv(r, o.inputs.front(), o.output);
    const tracking::Calibration& c = e.calibration;
    std::cout << fmt::format("wrote {} ({} frames, {} rows; columns {}; {} px per {})\n", o.output, e.frames,
                             e.rows, fmt::join(e.columns, ","), c.px_per_d, c.unit);
    std::cout << fmt::format("read it back with: granflow convert {} -o OUT.h5 {}\n", o.output,
                             import_options(c));
  } else {
    throw CLI::ValidationError("--output", "a .h5 input converts to .xdmf, .xyz or .csv (trackpy columns)");
  }
  return kOk;
}

}  // namespace

Runner add_convert(CLI::App& app) {
  auto o = std::make_shared<Opts>();
  app.add_option("INPUT", o->inputs,
                 "input files: LAMMPS text dumps (in time order), one trackpy CSV, or one .h5")
      ->required();
  app.add_option("-o,--output", o->output,
                 "output: .h5 (trajectories), .xdmf (ParaView), .xyz (OVITO) or, from a tracked .h5, .csv "
                 "(trackpy columns frame, particle, x, y [, size, mass, ep], in px)")
      ->required();
  app.add_option("--from", o->from, "input format (default: from extension / content)")
      ->check(CLI::IsMember({"auto", "lammps", "csv", "h5"}));
  app.add_flag("--xdmf", o->xdmf, "with a .h5 output, also write its XDMF sidecar");
  auto* lmp = "LAMMPS dumps";
  app.add_option("--dt", o->dt, "tau per LAMMPS timestep (needed unless the dump has ITEM: TIME)")
      ->group(lmp)
      ->check(CLI::PositiveNumber);
  app.add_option("--length-per-d", o->length_per_d, "LAMMPS length units per particle diameter d")
      ->group(lmp)
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--time-per-tau", o->time_per_tau, "LAMMPS time units per tau = sqrt(d/g)")
      ->group(lmp)
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option(
         "--frozen-types", o->frozen_types,
         "atom types held still in LAMMPS (fix freeze: the rough wall); their rows get the frozen flag, "
         "as granflow's own runs mark them (needs a type column)")
      ->group(lmp)
      ->delimiter(',');
  auto* units = "Units recorded in the output";
  app.add_option("--d-metres", o->d_metres, "particle diameter d in metres")
      ->group(units)
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--tau-seconds", o->tau_seconds,
                 "tau in seconds (default sqrt(d/g_eff), g_eff = g(1 - rho_fluid/rho_grain))")
      ->group(units)
      ->check(CLI::PositiveNumber);
  app.add_option("--g", o->g, "gravitational acceleration, m/s^2")
      ->group(units)
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  auto* csv = "Tracked CSV (trackpy columns frame, particle, x, y [, size, mass, ep])";
  app.add_option("--unit", o->unit,
                 "length unit of the trajectories: d (particle diameters), um, mm, m or px (image pixels)")
      ->group(csv)
      ->capture_default_str()
      ->check(CLI::IsMember({"d", "um", "mm", "m", "px"}));
  app.add_option("--px-per-d", o->px_per_d, "pixels per particle diameter (unit d)")
      ->group(csv)
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--px-per-unit", o->px_per_unit, "pixels per length unit (--unit; 1 for px)")
      ->group(csv)
      ->check(CLI::PositiveNumber);
  app.add_option("--time-unit", o->time_unit,
                 "time unit: tau (sqrt(d/g_eff), unit d only; the default there), s, ms or frame (the frame "
                 "number)")
      ->group(csv)
      ->check(CLI::IsMember({"tau", "s", "ms", "frame"}));
  app.add_option("--frames-per-tau", o->frames_per_tau, "camera frames per tau")
      ->group(csv)
      ->check(CLI::PositiveNumber);
  app.add_option("--frame-interval", o->frame_interval, "time units (--time-unit) between consecutive frames")
      ->group(csv)
      ->check(CLI::PositiveNumber);
  app.add_option("--fps", o->fps,
                 "camera frame rate in Hz (time unit tau: with --tau-seconds or --rho-grain [--rho-fluid], "
                 "tau from g_eff)")
      ->group(csv)
      ->check(CLI::PositiveNumber);
  app.add_option("--time-origin", o->time_origin, "the time at frame number 0, in the time unit (default 0)")
      ->group(csv);
  app.add_option("--rho-fluid", o->rho_fluid, "interstitial fluid density, kg/m^3")
      ->group(csv)
      ->check(CLI::NonNegativeNumber);
  app.add_option("--rho-grain", o->rho_grain, "grain density, kg/m^3")
      ->group(csv)
      ->check(CLI::PositiveNumber);
  app.add_option("--sheet-plane", o->sheet_plane,
                 "xz (sheet at y = y_s; columns = z) or xy (sheet at z = z_s)")
      ->group(csv)
      ->capture_default_str()
      ->check(CLI::IsMember({"xz", "xy"}));
  app.add_option(
         "--sheet-position", o->sheet_position,
         "laser sheet's coordinate along the unmeasured axis, in the length unit (any sheet option: a "
         "laser-sheet section; none: an image plane)")
      ->group(csv);
  app.add_option("--sheet-thickness", o->sheet_thickness, "sheet thickness in the length unit")
      ->group(csv)
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--origin-px", o->origin_px, "reference pixel ROW COL")
      ->group(csv)
      ->expected(2)
      ->capture_default_str();
  app.add_option("--origin-d", o->origin_d, "its physical coordinates X H (H = z or y), in d")
      ->group(csv)
      ->expected(2)
      ->capture_default_str();
  app.add_option("--origin", o->origin, "its physical coordinates X H (H = z or y), in the length unit")
      ->group(csv)
      ->expected(2)
      ->capture_default_str();
  app.add_flag("--rows-upward", o->rows_upward, "image rows grow upwards (along +x)")->group(csv);
  app.add_flag("--columns-reversed", o->columns_reversed, "image columns grow against the horizontal axis")
      ->group(csv);
  for (CLI::Option* opt : app.get_options()) {
    o->named[opt->get_name()] = opt;
    if (opt->get_group() == lmp) o->lammps_options.push_back(opt);
    if (opt->get_group() == csv) o->csv_options.push_back(opt);
    if (opt->get_group() == units) o->unit_options.push_back(opt);
  }
  o->xdmf_option = app.get_option("--xdmf");
  o->stride_option = app.add_option("--stride", o->stride, "extended XYZ: write every n-th frame")
                         ->capture_default_str()
                         ->check(CLI::PositiveNumber);

  return [o] {
    auto t0 = std::chrono::steady_clock::now();
    const std::string from = detect(*o);
    const std::string to = output_kind(o->output);
    refuse_ignored_options(*o, from, to);
    check_output_file(o->output, "--output", o->inputs, {});
    if (o->xdmf && to == "h5") {
      std::vector<std::string> in = o->inputs;
      in.push_back(o->output);
      check_output_file(std::filesystem::path(o->output).replace_extension(".xdmf").string(), "--xdmf", in,
                        {});
    }
    int rc;
    if (from == "h5") {
      rc = from_h5(*o, to);
    } else {
      if (to != "h5")
        throw CLI::ValidationError("--output", "LAMMPS dumps and CSV convert to a .h5 file first");
      if (from == "csv" && o->inputs.size() != 1) throw CLI::ValidationError("INPUT", "give one CSV file");
      rc = from == "lammps" ? from_lammps(*o) : from_csv(*o);
    }
    spdlog::info("convert took {:.3f} s",
                 std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    return rc;
  };
}

}  // namespace granflow::cli
