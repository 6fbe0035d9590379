# granflow::tracking — laser-sheet images to trajectories. So far: calibration (pixels/frames -> d/tau, the only
# place that conversion happens) and import of other trackers' CSV trajectories.
add_library(granflow_tracking
  src/Calibration.cpp
  src/TrackedCsv.cpp
)
add_library(granflow::tracking ALIAS granflow_tracking)
target_include_directories(granflow_tracking PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(granflow_tracking PUBLIC granflow::schema PRIVATE fmt::fmt)
