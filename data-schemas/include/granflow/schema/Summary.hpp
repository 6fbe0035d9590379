// What `granflow info` prints about a trajectory file: header, counts, time range, units, axes, provenance.
#pragma once

#include <string>

#include "granflow/schema/TrajectoryReader.hpp"

namespace granflow::schema {

// Human-readable summary, several lines.
std::string summary_text(const TrajectoryReader& r);
// The same as one JSON object (machine-readable; keys documented in data-schemas/trajectories.md).
std::string summary_json(const TrajectoryReader& r);

}  // namespace granflow::schema
