// Internal: the per-row invariants of schema v1, shared by the writer (refuses to write a bad frame) and
// validate_trajectories() (refuses a file holding one), so both enforce exactly the same rules.
#pragma once

#include <cstdint>
#include <string>

#include "granflow/schema/Trajectory.hpp"

namespace granflow::schema::detail {

// Checks that every optional vector has the size the metadata's fields imply and that no field is present
// that the metadata does not declare.
void check_frame_shape(const Frame& f, const Metadata& m, const std::string& file);

// Checks values: finite positions/velocities/spins, diameter > 0, known flag bits, uncertainty and quality
// finite and >= 0, ids unique within the frame. `first_row` (the frame's first global row) and `frame_no`
// only make messages precise.
void check_frame_values(const Frame& f, const Metadata& m, const std::string& file, std::uint64_t first_row,
                        std::uint64_t frame_no);

// Checks that the metadata is complete and consistent (sheet iff two axes, positive units, ...).
void check_metadata(const Metadata& m, const std::string& file);

}  // namespace granflow::schema::detail
