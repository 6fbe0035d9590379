# `granflow`: the command line. Thin: parses options, calls the libraries, maps errors to exit codes.
add_executable(granflow
  src/main.cpp
  src/InfoCommand.cpp
  src/ValidateCommand.cpp
  src/ConvertCommand.cpp
  src/SimulateCommand.cpp
  src/RenderCommand.cpp
  src/TrackCommand.cpp
)
target_include_directories(granflow PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(granflow PRIVATE granflow::schema granflow::tracking granflow::simulation CLI11::CLI11 spdlog::spdlog fmt::fmt)
