# granflow::compare — the statistics shared by experiment and simulation (paper sections III-V): profiles,
# density and layers, background velocities and spectra, displacement PDFs, MSD, diffusion versus shear rate,
# velocity autocorrelations, each with a block-bootstrap uncertainty. Reads trajectories through the schema
# only; writes stats.h5 through granflow::schema::StatsWriter.
find_package(Eigen3 REQUIRED NO_MODULE)
find_package(PkgConfig REQUIRED)
pkg_check_modules(FFTW3 REQUIRED IMPORTED_TARGET fftw3)
add_library(granflow_compare
  src/Analysis.cpp
  src/AnalysisConfig.cpp
  src/Autocorrelation.cpp
  src/Background.cpp
  src/Bootstrap.cpp
  src/Correlation.cpp
  src/Dataset.cpp
  src/Ensemble.cpp
  src/Layers.cpp
  src/MeanFlow.cpp
  src/Msd.cpp
  src/Profiles.cpp
  src/Spectrum.cpp
)
add_library(granflow::compare ALIAS granflow_compare)
target_include_directories(granflow_compare PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(granflow_compare PUBLIC granflow::schema PRIVATE Eigen3::Eigen PkgConfig::FFTW3 fmt::fmt yaml-cpp)
