// Internal: YAML blocks shared by the tracking and rendering configurations.
#pragma once

#include "granflow/schema/YamlMap.hpp"
#include "granflow/tracking/Calibration.hpp"

namespace granflow::tracking::detail {

// The `calibration:` block (the keys Calibration::describe() writes; see Tracker.hpp). `need_time` false: the
// time unit and frame interval may be absent (the renderer takes them from the simulation file and its
// timing).
Calibration read_calibration(schema::YamlMap m, bool need_time = true);

}  // namespace granflow::tracking::detail
