# granflow::simulation — the DEM engine. Depends on data-schemas only.
add_library(granflow_simulation
  src/Particles.cpp
  src/Engine.cpp
  src/EngineCheckpoint.cpp
  src/engine/State.cpp
  src/engine/ContactHistory.cpp
  src/engine/NeighborList.cpp
  src/engine/BodyList.cpp
  src/engine/Domain.cpp
  src/engine/Forces.cpp
  src/engine/Integrator.cpp
  src/engine/Safeguards.cpp
  src/engine/Diagnostics.cpp
  src/Stability.cpp
  src/ReferenceEngine.cpp
  src/Scene.cpp
  src/SceneRun.cpp
  src/Packing.cpp
  src/Convergence.cpp
)
add_library(granflow::simulation ALIAS granflow_simulation)
target_include_directories(granflow_simulation PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(granflow_simulation PUBLIC granflow::schema PRIVATE fmt::fmt yaml-cpp)
target_compile_options(granflow_simulation PRIVATE -fno-math-errno)  # sqrt without errno: one sqrtsd, no library call
