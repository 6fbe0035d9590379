// Camera calibration of a laser-sheet experiment: image pixels and frame numbers to d and tau.
// This is the one place where experimental units are converted (DESIGN.md "Units").
//
// Time unit: tau = sqrt(d / g_eff) with g_eff = g (1 - rho_fluid / rho_grain) for grains immersed in an
// index-matched fluid (buoyancy; paper section II A: d = 1 mm, rho_glass = 2500, rho_fluid = 1000 kg/m^3,
// giving g_eff = 0.6 g and tau = 12.9 ms).
//
// Image orientation (DESIGN.md "Axes"): image rows run along x (vertical), columns along the in-sheet
// horizontal axis (z for a sheet in the xz plane, y for one in the xy plane). Cameras number rows downwards,
// so by default x = x0 - (row - row0) / px_per_d and h = h0 + (col - col0) / px_per_d.
#pragma once

#include <array>
#include <optional>
#include <string>

#include "granflow/schema/Trajectory.hpp"

namespace granflow::tracking {

// tau in seconds for grains of diameter d_metres in a fluid: sqrt(d / (g (1 - rho_fluid/rho_grain))).
// Throws InputError unless d > 0, g > 0, 0 <= rho_fluid < rho_grain.
double tau_seconds(double d_metres, double g, double rho_fluid, double rho_grain);

struct Calibration {
  double px_per_d = 20;                     // paper: 20 px per d
  double frame_interval_tau = 0;            // tau between consecutive frame numbers (> 0)
  double time_origin = 0;                   // tau at frame number 0
  schema::Axes plane = schema::Axes::XZ;    // XZ (sheet at y = sheet.position) or XY (sheet at z = ...)
  schema::Sheet sheet{};                    // position and thickness along the unmeasured axis, in d
  double origin_row = 0, origin_col = 0;    // a reference pixel (row, column) ...
  double x_at_origin = 0, h_at_origin = 0;  // ... and its physical coordinates (x, in-sheet horizontal) in d
  bool rows_downward = true;                // image row number grows downwards (against x)
  bool columns_reversed = false;            // column number grows against the in-sheet horizontal axis
  double d_metres = 1e-3;
  double tau_seconds = 0;  // > 0

  // From a frame rate in Hz: frame_interval_tau = 1 / (fps * tau_seconds).
  static double interval_from_fps(double fps, double tau_s);

  // Throws InputError(source, field, value, allowed) for an impossible calibration.
  void check(const std::string& source) const;

  // (row, column) in pixels -> (x, h) in d, h the in-sheet horizontal axis (z or y).
  std::array<double, 2> to_physical(double row, double col) const;
  // (x, h) in d -> (row, column) in pixels: the inverse of to_physical.
  std::array<double, 2> to_image(double x, double h) const;
  double px_to_d(double px) const { return px / px_per_d; }
  double time_of_frame(double frame) const { return time_origin + frame * frame_interval_tau; }

  // YAML text recorded in the output file's configuration attribute.
  std::string describe() const;
};

}  // namespace granflow::tracking
