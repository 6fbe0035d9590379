// Exports a two-axis trajectory file (granflow track, granflow render's truth, an imported CSV) as CSV in
// trackpy's convention, so trackpy and pandas users can read granflow's trajectories: columns `frame` (the
// camera frame number, Frame::index), `particle` (the id), `x` (image column, px) and `y` (image row, px),
// then, where the file has them, `size`, `mass` and `ep` (px). read_tracked_csv with the same calibration
// reads the file back to the same ids, frames and positions (to ~1e-15 relative: values are printed in the
// shortest form that round-trips a double).
//
// Pixels come from the camera calibration the file records (the `calibration:` block of its configuration
// attribute, as granflow track, granflow render and the CSV import write it): (row, column) =
// Calibration::to_image(x, h). A file without one (a simulation, a LAMMPS import) is refused: it has no
// camera.
//
// Optional columns, all in trackpy's names:
//   size = the radius of gyration in px of a uniform disc of the file's diameter D (fields.diameter):
//          R_g = (D px_per_d / 2) / sqrt(2) (trackpy's `size` is a radius of gyration);
//   mass = the file's quality column (fields.quality) as stored: for granflow track's files the detection
//          SNR (see the file's quality_definition), for imported trackpy files trackpy's mass; not an
//          integrated brightness unless the file's quality is one;
//   ep   = one positional error in px (trackpy's `ep` is a single value): the RMS of the two per-axis
//          uncertainties, px_per_d sqrt((u_1^2 + u_2^2) / 2) (fields.uncertainty), printed as a float
//          (the file stores uncertainties as floats).
// Frames without rows have no line (a CSV cannot hold an empty frame; the import reads them as gaps).
#pragma once

#include <cstddef>
#include <optional>
#include <string>
#include <vector>

#include "granflow/schema/TrajectoryReader.hpp"
#include "granflow/tracking/Calibration.hpp"

namespace granflow::tracking {

// The calibration a file records in the `calibration:` block of its configuration attribute; std::nullopt
// when it records none. Throws InputError naming `path` when the block is there but malformed, or its sheet
// plane is not the file's measured axes.
std::optional<Calibration> recorded_calibration(const schema::Metadata& m, const std::string& path);

struct TrackedCsvExport {
  std::size_t frames = 0, rows = 0;
  std::vector<std::string> columns;  // the header, in order
  Calibration calibration;           // the one used
};

// Writes `csv_path` atomically (`csv_path`.partial, then a rename; the partial file goes on any failure).
// Throws InputError when the file measures x, y, z or records no calibration (the message says so and names
// the exports it has instead); RuntimeFailure when writing fails.
TrackedCsvExport write_tracked_csv(const schema::TrajectoryReader& r, const std::string& input_path,
                                   const std::string& csv_path);

}  // namespace granflow::tracking
