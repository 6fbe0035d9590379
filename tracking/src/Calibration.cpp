#include "granflow/tracking/Calibration.hpp"

#include <fmt/format.h>
#include <cmath>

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
  auto positive = [&](double v, const char* name, const char* unit) {
    if (!(v > 0) || !std::isfinite(v))
      throw InputError(source, name, fmt::format("{}", v), fmt::format("a finite value > 0 ({})", unit));
  };
  positive(px_per_d, "px_per_d", "pixels per particle diameter");
  positive(frame_interval_tau, "frame interval", "tau per frame");
  positive(sheet.thickness, "sheet thickness", "d");
  positive(d_metres, "d_metres", "m");
  positive(tau_seconds, "tau_seconds", "s");
  if (plane == schema::Axes::XYZ)
    throw InputError(source, "sheet plane", "xyz", "xz (sheet at y = y_s) or xy (sheet at z = z_s)");
  for (double v : {time_origin, sheet.position, origin_row, origin_col, x_at_origin, h_at_origin})
    if (!std::isfinite(v))
      throw InputError(source, "calibration origin/sheet position", fmt::format("{}", v), "finite numbers");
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

std::string Calibration::describe() const {
  const char h = plane == schema::Axes::XZ ? 'z' : 'y';
  const char n = plane == schema::Axes::XZ ? 'y' : 'z';
  return fmt::format(
      "calibration:\n"
      "  px_per_d: {}\n"
      "  frame_interval_tau: {}\n"
      "  time_origin: {}\n"
      "  sheet_plane: {}\n"
      "  sheet_{}: {}\n"
      "  sheet_thickness: {}\n"
      "  origin_px: [{}, {}]  # (row, column)\n"
      "  origin_d: [{}, {}]  # (x, {})\n"
      "  rows_downward: {}\n"
      "  columns_reversed: {}\n"
      "  d_metres: {}\n"
      "  tau_seconds: {}\n",
      px_per_d, frame_interval_tau, time_origin, schema::to_string(plane), n, sheet.position, sheet.thickness,
      origin_row, origin_col, x_at_origin, h_at_origin, h, rows_downward, columns_reversed, d_metres,
      tau_seconds);
}

}  // namespace granflow::tracking
