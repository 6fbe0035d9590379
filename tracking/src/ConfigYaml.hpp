// Internal: YAML blocks shared by the tracking and rendering configurations.
#pragma once

#include "granflow/schema/YamlMap.hpp"
#include "granflow/tracking/Calibration.hpp"

namespace granflow::tracking::detail {

// The `calibration:` block (the keys Calibration::describe() writes, and the older px_per_d,
// frame_interval_tau and origin_d; see Tracker.hpp and tracking/README.md). Contradictory keys are refused
// naming both. `need_time` false: the frame interval and the size of tau may be absent (the renderer takes
// them from the simulation file and its timing; an export needs only space). `need_sheet`: the sheet keys are
// required (the renderer's laser sheet); otherwise a calibration without them is an image plane (laser_sheet
// false).
Calibration read_calibration(schema::YamlMap m, bool need_time = true, bool need_sheet = false);

}  // namespace granflow::tracking::detail
