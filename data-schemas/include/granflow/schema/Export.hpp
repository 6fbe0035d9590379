// Views of a trajectory file for visualisation tools. Both are written under a temporary name and renamed.
#pragma once

#include <string>

#include "granflow/schema/TrajectoryReader.hpp"

namespace granflow::schema {

// XDMF 2 sidecar that ParaView (Xdmf3ReaderS / XDMF Reader) opens directly: a temporal collection with one
// Polyvertex grid per frame whose geometry and attributes are hyperslabs of the HDF5 datasets (no copy).
// The .h5 is referenced by a path relative to the .xdmf. Two-axis files use GeometryType XY (x, then the
// second measured axis); the sheet is recorded as Information.
void write_xdmf(const TrajectoryReader& r, const std::string& xdmf_path);

// Extended XYZ for OVITO: per frame the particle count, a comment line with Properties=... and Time=..., then
// one line per row (id, pos, then velo, omega, radius, flags, uncertainty, quality when present).
// A two-axis file puts the sheet position in the unmeasured coordinate and says so in the comment line
// (`unmeasured_axis=y sheet_position=...`): positions there are the sheet's, not measurements.
struct XyzOptions {
  std::size_t frame_stride = 1;  // every n-th frame
};
void write_extended_xyz(const TrajectoryReader& r, const std::string& xyz_path, XyzOptions options = {});

}  // namespace granflow::schema
