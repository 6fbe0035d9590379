# `granflow`: the command line. Thin: parses options, calls the libraries, maps errors to exit codes.
add_executable(granflow
  src/main.cpp
  src/InfoCommand.cpp
  src/ValidateCommand.cpp
  src/ConvertCommand.cpp
  src/SimulateCommand.cpp
  src/RenderCommand.cpp
  src/TrackCommand.cpp
  src/CompareCommand.cpp
  src/Outputs.cpp
)
target_include_directories(granflow PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(granflow PRIVATE granflow::schema granflow::tracking granflow::simulation granflow::compare CLI11::CLI11 spdlog::spdlog fmt::fmt)
# granflow plot runs the matplotlib script with Debian's python3 (h5py, matplotlib); GRANFLOW_PLOT_SCRIPT overrides.
find_program(GRANFLOW_PYTHON_EXE python3 PATHS /usr/bin NO_DEFAULT_PATH REQUIRED)
target_compile_definitions(granflow PRIVATE GRANFLOW_PLOT_SCRIPT="${CMAKE_SOURCE_DIR}/compare/plots/granflow_plot.py"
                                            GRANFLOW_PYTHON="${GRANFLOW_PYTHON_EXE}")
