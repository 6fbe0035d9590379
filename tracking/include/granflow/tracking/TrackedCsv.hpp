// Imports trajectories from other particle trackers written as CSV, in trackpy's convention
// (pandas DataFrame.to_csv of a linked trajectory table): columns `frame`, `particle`, `x` (image column,
// pixels) and `y` (image row, pixels), optionally `ep` (trackpy's static positional error estimate, pixels),
// `mass` (integrated brightness) and `size` (a radius of gyration, px: read as the diameter D = 2 sqrt(2)
// size of the uniform disc with that radius of gyration, the inverse of TrackedCsvWriter's `size`; for
// trackpy's own files, whose size is the brightness's radius of gyration, an equivalent diameter). Other
// columns are ignored and listed. The calibration converts pixels and frames to its length and time units (d
// and tau, or um, s,
// ...; with or without a laser sheet: an image-plane calibration gives an image-plane file).
#pragma once

#include <string>
#include <vector>

#include "granflow/schema/Trajectory.hpp"
#include "granflow/tracking/Calibration.hpp"

namespace granflow::tracking {

struct TrackedCsv {
  schema::Metadata metadata;  // source = experiment, axes = the calibration's sheet plane
  std::vector<schema::Frame> frames;
  std::vector<std::string> ignored_columns;
};

// Throws InputError naming the file, line and column for malformed rows, missing columns, duplicate
// (frame, particle) pairs, negative frame numbers or non-finite values.
TrackedCsv read_tracked_csv(const std::string& path, const Calibration& calibration);

}  // namespace granflow::tracking
