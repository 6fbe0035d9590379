# granflow::schema — the trajectory contract: the only code that knows HDF5 paths (see trajectories.md).
add_library(granflow_schema
  src/Error.cpp
  src/Version.cpp
  src/Trajectory.cpp
  src/Hdf5.cpp
  src/FrameCheck.cpp
  src/ParticleIndex.cpp
  src/TrajectoryWriter.cpp
  src/TrajectoryReader.cpp
  src/TrajectoryValidator.cpp
  src/Summary.cpp
  src/XdmfWriter.cpp
  src/ExtendedXyzWriter.cpp
  src/LammpsDump.cpp
  src/Checkpoint.cpp
  src/StatsFile.cpp
)
add_library(granflow::schema ALIAS granflow_schema)
target_include_directories(granflow_schema PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(granflow_schema PUBLIC MPI::MPI_CXX granflow_hdf5 PRIVATE fmt::fmt nlohmann_json::nlohmann_json)
target_compile_definitions(granflow_schema PRIVATE GRANFLOW_VERSION_STRING="${GRANFLOW_VERSION_STRING}")
