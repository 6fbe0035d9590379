#include "granflow/tracking/Calibration.hpp"

#include <fmt/format.h>
#include <cmath>

#include "ConfigYaml.hpp"
#include "granflow/schema/Error.hpp"

namespace granflow::tracking {

double tau_seconds(double d_metres, double g, double rho_fluid, double rho_grain) {
  if (!(d_metres > 0) || !std::isfinite(d_metres))
    throw InputError("calibration", "d_metres", fmt::format("{}", d_metres),
                     "a particle diameter > 0 in metres");
  if (!(g > 0) || !std::isfinite(g)) throw InputError("calibration", "g", fmt::format("{}", g), "> 0 m/s^2");
  if (!(rho_grain > 0) || !(rho_fluid >= 0) || !(rho_fluid < rho_grain))
    throw InputError("calibration", "rho_fluid, rho_grain", fmt::format("{}, {}", rho_fluid, rho_grain),
                     "0 <= rho_fluid < rho_grain (grains must sink)");
  const double g_eff = g * (1.0 - rho_fluid / rho_grain);
  return std::sqrt(d_metres / g_eff);
}

double Calibration::interval_from_fps(double fps, double tau_s) {
  if (!(fps > 0) || !std::isfinite(fps))
    throw InputError("calibration", "fps", fmt::format("{}", fps), "> 0 Hz");
  if (!(tau_s > 0)) throw InputError("calibration", "tau_seconds", fmt::format("{}", tau_s), "> 0 s");
  return 1.0 / (fps * tau_s);
}

void Calibration::check(const std::string& source) const {
  auto positive = [&](double v, const char* name, const std::string& unit) {
    if (!(v > 0) || !std::isfinite(v))
      throw InputError(source, name, fmt::format("{}", v), fmt::format("a finite value > 0 ({})", unit));
  };
  if (!schema::is_length_unit(unit))
    throw InputError(source, "unit", "'" + unit + "'",
                     "d (particle diameters), um, mm, m or px (the trajectories' length unit)");
  if (!schema::is_time_unit(time_unit))
    throw InputError(source, "time_unit", "'" + time_unit + "'", "tau, s, ms or frame");
  positive(px_per_d, "px_per_unit (px_per_d)", "pixels per length unit " + unit);
  if (unit == "px" && px_per_d != 1)
    throw InputError(source, "px_per_unit", fmt::format("{}", px_per_d), "1 for unit px");
  positive(frame_interval_tau, "frame interval", time_unit + " per frame");
  if (time_unit == "frame" && frame_interval_tau != 1)
    throw InputError(source, "frame_interval", fmt::format("{}", frame_interval_tau),
                     "1 for time_unit frame (the time is the frame number)");
  if (time_unit == "tau" && unit != "d")
    throw InputError(source, "time_unit", "tau with unit " + unit,
                     "tau = sqrt(d / g_eff) only with unit d; s, ms or frame with other length units");
  if (laser_sheet) {
    positive(sheet.thickness, "sheet thickness", unit);
    if (plane == schema::Axes::XYZ)
      throw InputError(source, "sheet plane", "xyz", "xz (sheet at y = y_s) or xy (sheet at z = z_s)");
  } else if (plane != schema::Axes::XY) {
    throw InputError(source, "plane", schema::to_string(plane),
                     "xy for an image plane without a laser sheet (x against the rows, y along the columns)");
  }
  // The units' sizes (schema::fixed_unit_size): given for d and tau, fixed for um, mm, m, s, ms, unknown
  // (0) for px and frame.
  auto size = [&](double v, const char* name, const std::string& u, const char* si) {
    if (schema::unit_size_unknown(u)) {
      if (v != 0) throw InputError(source, name, fmt::format("{}", v), "0 for " + u + " (size unknown)");
    } else if (const double fixed = schema::fixed_unit_size(u); fixed > 0) {
      if (v != fixed)
        throw InputError(source, name, fmt::format("{}", v), fmt::format("{} for {}", fixed, u));
    } else {
      positive(v, name, si);
    }
  };
  size(d_metres, "d_metres", unit, "m");
  size(tau_seconds, "tau_seconds", time_unit, "s");
  for (double v : {time_origin, sheet.position, origin_row, origin_col, x_at_origin, h_at_origin})
    if (!std::isfinite(v))
      throw InputError(source, "calibration origin/sheet position", fmt::format("{}", v), "finite numbers");
}

Calibration detail::read_calibration(schema::YamlMap m, bool need_time, bool need_sheet) {
  Calibration c;
  // Two keys that must not be given together: refused naming both.
  auto exclusive = [&](const char* a, const char* b, const char* allowed) {
    if (m.has(a) && m.has(b)) m.fail(m.full(a), m.node()[a], "is given together with " + m.full(b), allowed);
  };

  // Length: px per unit, and the unit. px_per_d (the older key) is px per particle diameter: unit d.
  exclusive("px_per_d", "px_per_unit",
            "one of them: px_per_unit (pixels per length unit, with unit) or the older px_per_d (pixels per "
            "particle diameter, unit d)");
  c.unit = m.optional<std::string>("unit", "d", "d, um, mm, m or px");
  if (!schema::is_length_unit(c.unit))
    m.fail(m.full("unit"), m.node()["unit"], "'" + c.unit + "'",
           "d (particle diameters), um, mm, m or px (the trajectories' length unit)");
  const char* px_key = m.has("px_per_d") ? "px_per_d" : "px_per_unit";
  if (m.has("px_per_d") && c.unit != "d")
    m.fail(m.full("px_per_d"), m.node()["px_per_d"], "is pixels per particle diameter, but unit is " + c.unit,
           "px_per_unit with unit " + c.unit + ", or px_per_d without unit (unit d)");
  if (!m.has("px_per_d") && !m.has("px_per_unit") && c.unit != "px")
    m.fail(m.full("px_per_unit"), m.node(), "is missing",
           "px_per_unit (pixels per length unit; unit: d, um, mm, m or px), or calibration.px_per_d (pixels "
           "per particle diameter)");
  c.px_per_d = m.optional<double>(px_key, 1.0, "pixels per length unit (> 0)");
  if (!(c.px_per_d > 0) || !std::isfinite(c.px_per_d))
    m.fail(m.full(px_key), m.node()[px_key], fmt::format("{}", c.px_per_d),
           fmt::format("a finite number of pixels per {} > 0", c.unit));
  if (c.unit == "px" && c.px_per_d != 1)
    m.fail(m.full(px_key), m.node()[px_key], fmt::format("{}", c.px_per_d), "1 (or absent) for unit px");
  if (c.unit == "d")
    c.d_metres = m.optional<double>("d_metres", 1e-3, "the particle diameter in m");
  else if (m.has("d_metres"))
    m.fail(m.full("d_metres"), m.node()["d_metres"], "is given with unit " + c.unit,
           "d_metres (the particle diameter in m) only with unit d; unit " + c.unit +
               (c.unit == "px" ? " has no known size" : " has a fixed one"));
  else
    c.d_metres = schema::fixed_unit_size(c.unit);

  // Time: the unit, and the frame interval in it (or a frame rate). tau = sqrt(d / g_eff) is defined
  // through d, so it needs unit d; for other length units the time unit must be named.
  if (c.unit != "d" && !m.has("time_unit") && need_time)
    m.fail(m.full("time_unit"), m.node(), "the key is missing (unit is " + c.unit + ")",
           "s, ms or frame (tau = sqrt(d / g_eff) only with unit d)");
  c.time_unit = m.optional<std::string>("time_unit", c.unit == "d" ? "tau" : "s", "tau, s, ms or frame");
  if (!schema::is_time_unit(c.time_unit))
    m.fail(m.full("time_unit"), m.node()["time_unit"], "'" + c.time_unit + "'", "tau, s, ms or frame");
  if (c.time_unit == "tau" && c.unit != "d")
    m.fail(m.full("time_unit"), m.node()["time_unit"], "tau with unit " + c.unit,
           "s, ms or frame with unit " + c.unit + ": tau = sqrt(d / g_eff) is defined through d");
  if (c.time_unit == "tau") {
    // tau_seconds directly, or from g and the grain and fluid densities (g_eff = g (1 - rho_f/rho_g)).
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
  } else {
    for (const char* k : {"tau_seconds", "rho_grain", "rho_fluid", "g"})
      if (m.has(k))
        m.fail(m.full(k), m.node()[k], "is given with time_unit " + c.time_unit,
               "tau_seconds, rho_grain, rho_fluid and g only with time_unit tau (tau = sqrt(d / g_eff))");
    c.tau_seconds = schema::fixed_unit_size(c.time_unit);  // 0 for frame: unknown
  }
  const char* interval_keys[] = {"frame_interval", "frame_interval_tau", "fps"};
  for (int a = 0; a < 3; ++a)
    for (int b = a + 1; b < 3; ++b)
      exclusive(
          interval_keys[a], interval_keys[b],
          "one of frame_interval (time units per frame), frame_interval_tau (tau per frame) or fps (Hz)");
  if (m.has("frame_interval_tau") && c.time_unit != "tau")
    m.fail(m.full("frame_interval_tau"), m.node()["frame_interval_tau"],
           "is in tau, but time_unit is " + c.time_unit,
           "frame_interval (" + c.time_unit + " per frame) or fps (Hz)");
  if (c.time_unit == "frame") {
    if (m.has("fps"))
      m.fail(m.full("fps"), m.node()["fps"], "is given with time_unit frame",
             "no frame rate with time_unit frame (the time is the frame number; time_unit s to use fps)");
    c.frame_interval_tau = m.optional<double>("frame_interval", 1.0, "1 (the time is the frame number)");
    if (c.frame_interval_tau != 1)
      m.fail(m.full("frame_interval"), m.node()["frame_interval"], fmt::format("{}", c.frame_interval_tau),
             "1 or absent for time_unit frame (the time is the frame number)");
  } else if (m.has("frame_interval") || m.has("frame_interval_tau")) {
    const char* k = m.has("frame_interval") ? "frame_interval" : "frame_interval_tau";
    c.frame_interval_tau = m.required<double>(k, "time units per frame (> 0)");
  } else if (m.has("fps")) {
    // Hz -> time units per frame: 1 / (fps x the time unit in s).
    c.frame_interval_tau =
        Calibration::interval_from_fps(m.required<double>("fps", "frames per second"), c.tau_seconds);
  } else if (need_time) {
    m.fail(m.full("frame_interval"), m.node(), "is missing",
           fmt::format("frame_interval ({} per frame), fps (Hz){}", c.time_unit,
                       c.time_unit == "tau" ? " or frame_interval_tau (tau per frame)" : ""));
  }
  c.time_origin = m.optional<double>("time_origin", 0.0, "the time at frame number 0, in time_unit");

  // Laser sheet: present when any of its keys is (or the caller needs one: the renderer).
  c.laser_sheet =
      need_sheet || m.has("sheet_plane") || m.has("sheet_y") || m.has("sheet_z") || m.has("sheet_thickness");
  if (c.laser_sheet) {
    const std::string plane = m.optional<std::string>("sheet_plane", "xz", "xz or xy");
    if (plane == "xz")
      c.plane = schema::Axes::XZ;
    else if (plane == "xy")
      c.plane = schema::Axes::XY;
    else
      m.fail(m.full("sheet_plane"), m.node()["sheet_plane"], "'" + plane + "'",
             "xz (sheet at y = y_s, measures x and z) or xy (sheet at z = z_s)");
    const char* pos_key = c.plane == schema::Axes::XZ ? "sheet_y" : "sheet_z";
    c.sheet.position = m.required<double>(pos_key, "the sheet's position along its normal axis, length unit");
    c.sheet.thickness =
        m.required<double>("sheet_thickness", "the sheet's full thickness, length unit (> 0)");
  } else {
    c.plane = schema::Axes::XY;  // an image plane: x against the rows, y along the columns
    c.sheet = {};
  }

  // Orientation: a reference pixel and its coordinates (`origin`, length unit; `origin_d`, the older key,
  // in d).
  exclusive("origin", "origin_d", "one of them: origin (in the length unit) or the older origin_d (in d)");
  if (m.has("origin_d") && c.unit != "d")
    m.fail(m.full("origin_d"), m.node()["origin_d"], "is in particle diameters, but unit is " + c.unit,
           "origin (x, h in " + c.unit + ")");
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
  pair(m.has("origin_d") ? "origin_d" : "origin", c.x_at_origin, c.h_at_origin);
  c.rows_downward = m.optional<bool>("rows_downward", true, "true or false");
  c.columns_reversed = m.optional<bool>("columns_reversed", false, "true or false");
  m.mention({"px_per_unit",     "px_per_d",           "unit",
             "d_metres",        "time_unit",          "tau_seconds",
             "rho_grain",       "rho_fluid",          "g",
             "frame_interval",  "frame_interval_tau", "fps",
             "time_origin",     "sheet_plane",        "sheet_y",
             "sheet_z",         "sheet_thickness",    "origin_px",
             "origin",          "origin_d",           "rows_downward",
             "columns_reversed"});
  m.finish();
  return c;
}

std::array<double, 2> Calibration::to_physical(double row, double col) const {
  const double dr = (row - origin_row) / px_per_d, dc = (col - origin_col) / px_per_d;
  return {x_at_origin + (rows_downward ? -dr : dr), h_at_origin + (columns_reversed ? -dc : dc)};
}

std::array<double, 2> Calibration::to_image(double x, double h) const {
  const double dr = (rows_downward ? -(x - x_at_origin) : (x - x_at_origin)) * px_per_d;
  const double dc = (columns_reversed ? -(h - h_at_origin) : (h - h_at_origin)) * px_per_d;
  return {origin_row + dr, origin_col + dc};
}

void Calibration::fill_metadata(schema::Metadata& m) const {
  m.source = schema::Source::Experiment;
  m.axes = plane;
  m.sheet = file_sheet();
  m.length_unit = unit;
  m.time_unit = time_unit;
  m.d_metres = d_metres;
  m.tau_seconds = tau_seconds;
}

std::string Calibration::describe() const {
  // The keys read_calibration reads, every one at its effective value (the frame interval rather than a
  // frame rate, tau in seconds rather than the densities it came from). A calibration in d and tau (the
  // laser sheet's) is written with the keys named after d and tau (px_per_d, frame_interval_tau, origin_d),
  // exactly as before there were other units, so render.yaml and old readers see what they always saw.
  const bool d = unit == "d", tau = time_unit == "tau";
  const char h = plane == schema::Axes::XZ ? 'z' : 'y';
  std::string s = "calibration:\n";
  if (d)
    s += fmt::format("  px_per_d: {}\n", px_per_d);
  else
    s += fmt::format("  px_per_unit: {}\n  unit: {}\n", px_per_d, unit);
  if (tau)
    s += fmt::format("  frame_interval_tau: {}\n", frame_interval_tau);
  else
    s += fmt::format("  time_unit: {}\n  frame_interval: {}\n", time_unit, frame_interval_tau);
  s += fmt::format("  time_origin: {}\n", time_origin);
  if (laser_sheet)
    s += fmt::format("  sheet_plane: {}\n  sheet_{}: {}\n  sheet_thickness: {}\n", schema::to_string(plane),
                     plane == schema::Axes::XZ ? 'y' : 'z', sheet.position, sheet.thickness);
  s += fmt::format("  origin_px: [{}, {}]  # (row, column)\n", origin_row, origin_col);
  if (d)
    s += fmt::format("  origin_d: [{}, {}]  # (x, {})\n", x_at_origin, h_at_origin, h);
  else
    s += fmt::format("  origin: [{}, {}]  # (x, {}) in {}\n", x_at_origin, h_at_origin, h, unit);
  s += fmt::format("  rows_downward: {}\n  columns_reversed: {}\n", rows_downward, columns_reversed);
  if (d) s += fmt::format("  d_metres: {}\n", d_metres);
  if (tau) s += fmt::format("  tau_seconds: {}\n", tau_seconds);
  return s;
}

}  // namespace granflow::tracking
