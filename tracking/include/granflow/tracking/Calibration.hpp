// Camera calibration: image pixels and frame numbers to the trajectory file's length and time units. This is
// the one place where experimental units are converted (docs/architecture.md "Units"). It describes the camera only;
// what a particle looks like in the images (its diameter in px, its image model) is the tracking
// configuration's `particle:` block (Tracker.hpp), not part of the calibration.
//
// Length unit (`unit`): d (particle diameters: the DEM's and the laser sheet's unit, the default; d_metres
// gives d in m), um, mm, m (fixed sizes) or px (image pixels, size unknown; px_per_unit is then 1).
// px_per_unit is any positive number of pixels per length unit (2.85 px per um, 20 px per d).
//
// Time unit (`time_unit`): tau (the default), s, ms or frame (frame numbers themselves, size unknown).
// tau = sqrt(d / g_eff) with g_eff = g (1 - rho_fluid / rho_grain) for grains immersed in an index-matched
// fluid (buoyancy; paper section II A: d = 1 mm, rho_glass = 2500, rho_fluid = 1000 kg/m^3, giving g_eff =
// 0.6 g and tau = 12.9 ms). tau is defined through d, so time unit tau needs length unit d.
//
// Image orientation (docs/architecture.md "Axes"): image rows run along x (vertical), columns along the image's second
// axis h (z for a sheet in the xz plane, y for one in the xy plane and for an image plane without a sheet).
// Cameras number rows downwards, so by default x = x0 - (row - row0) / px_per_unit and
// h = h0 + (col - col0) / px_per_unit.
//
// Laser sheet: optional. With it the trajectories are sections of a 3-D scene (source experiment, measured
// axes the sheet plane, sheet position and thickness recorded); without it the file is a plain image-plane
// trajectory file (measured axes x, y; no sheet attributes): a microscope's colloids.
//
// Field names: px_per_d, frame_interval_tau, d_metres and tau_seconds are named after the units d and tau,
// which were once the only ones (and are still the default); they hold px per length unit, the frame
// interval in the time unit and the units' sizes in SI, whatever the units are -- as the trajectory file's
// attributes d_in_metres and tau_in_seconds do (data-schemas/trajectories.md).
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
  double px_per_d = 20;           // px per length unit (`px_per_unit`; legacy `px_per_d`); paper: 20 px per d
  std::string unit = "d";         // length unit: d, um, mm, m or px (schema::is_length_unit)
  double frame_interval_tau = 0;  // time units between consecutive frame numbers (> 0; 1 for frame)
  std::string time_unit = "tau";  // tau, s, ms or frame (schema::is_time_unit)
  double time_origin = 0;         // time (in time_unit) at frame number 0
  bool laser_sheet = true;        // a laser-sheet section (plane and sheet below); false: an image plane
  schema::Axes plane = schema::Axes::XZ;    // XZ (sheet at y = sheet.position) or XY (at z; image planes)
  schema::Sheet sheet{};                    // position and thickness along the unmeasured axis, length unit
  double origin_row = 0, origin_col = 0;    // a reference pixel (row, column) ...
  double x_at_origin = 0, h_at_origin = 0;  // ... and its physical coordinates (x, h) in the length unit
  bool rows_downward = true;                // image row number grows downwards (against x)
  bool columns_reversed = false;            // column number grows against the horizontal axis h
  double d_metres = 1e-3;  // the length unit in m: d's size for unit d; fixed for um, mm, m; 0 for px
  double tau_seconds = 0;  // the time unit in s: tau's size (> 0) for tau; fixed for s, ms; 0 for frame

  // From a frame rate in Hz: frame_interval_tau = 1 / (fps * tau_seconds), tau_seconds the time unit in s.
  static double interval_from_fps(double fps, double tau_s);

  // Throws InputError(source, field, value, allowed) for an impossible calibration.
  void check(const std::string& source) const;

  // (row, column) in pixels -> (x, h) in the length unit, h the image's second axis (z or y).
  std::array<double, 2> to_physical(double row, double col) const;
  // (x, h) in the length unit -> (row, column) in pixels: the inverse of to_physical.
  std::array<double, 2> to_image(double x, double h) const;
  // A length in px -> the length unit (the name is from when it was always d).
  double px_to_d(double px) const { return px / px_per_d; }
  double px_to_unit(double px) const { return px / px_per_d; }
  double time_of_frame(double frame) const { return time_origin + frame * frame_interval_tau; }
  // The sheet the trajectory file records: absent for an image plane.
  std::optional<schema::Sheet> file_sheet() const {
    return laser_sheet ? std::optional<schema::Sheet>(sheet) : std::nullopt;
  }
  // The file metadata this calibration fixes: source experiment, measured axes, sheet, units and their
  // sizes (the producer fills in the rest).
  void fill_metadata(schema::Metadata& m) const;

  // The `calibration:` block (YAML) recorded in the output file's configuration attribute; parsing it gives
  // this calibration back (detail::read_calibration).
  std::string describe() const;
};

}  // namespace granflow::tracking
