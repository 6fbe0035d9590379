# granflow::tracking — laser-sheet images to trajectories (OpenCV for images, Eigen for fits): image sequences,
# background correction, template peak finding, sub-pixel refinement, calibration (pixels/frames -> d/tau, the
# only place that conversion happens), linking, the virtual laser sheet, and import of other trackers' CSV.
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs videoio)
find_package(Eigen3 REQUIRED NO_MODULE)
# libdeflate: the grey PNG fast path's inflate and CRC-32 (src/GreyPng.hpp); OpenCV's libtiff already loads it.
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBDEFLATE REQUIRED IMPORTED_TARGET libdeflate)
add_library(granflow_tracking
  src/Background.cpp
  src/Calibration.cpp
  src/GreyPng.cpp
  src/ImageSequence.cpp
  src/Linker.cpp
  src/PeakFinder.cpp
  src/Refiner.cpp
  src/RefinerSimd.cpp
  src/SpotRefiner.cpp
  src/TrackedCsv.cpp
  src/TrackedCsvWriter.cpp
  src/Tracker.cpp
  src/TruthScore.cpp
  src/VirtualSheet.cpp
)
add_library(granflow::tracking ALIAS granflow_tracking)
target_include_directories(granflow_tracking PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_include_directories(granflow_tracking SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_link_libraries(granflow_tracking PUBLIC granflow::schema ${OpenCV_LIBS} PRIVATE Eigen3::Eigen fmt::fmt yaml-cpp PkgConfig::LIBDEFLATE)
# The refinement's pixel loops vectorise only without errno from sqrt and without trapping-math semantics
# (granflow reads neither errno nor floating-point exception flags).
set_source_files_properties(src/Refiner.cpp src/SpotRefiner.cpp PROPERTIES COMPILE_OPTIONS "-fno-math-errno;-fno-trapping-math")
