# libFuzzer target for the trajectory reader (configure with clang and -DGRANFLOW_FUZZ=ON; `make fuzz` does it).
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "GRANFLOW_FUZZ needs clang (cmake -DCMAKE_CXX_COMPILER=clang++ ...)")
endif()
add_executable(fuzz_trajectory_reader fuzz_trajectory_reader.cpp)
target_compile_options(fuzz_trajectory_reader PRIVATE -fsanitize=fuzzer,address,undefined)
target_link_options(fuzz_trajectory_reader PRIVATE -fsanitize=fuzzer,address,undefined)
target_link_libraries(fuzz_trajectory_reader PRIVATE granflow::schema)

# Writes small valid trajectory files as the starting corpus.
add_executable(make_fuzz_seeds make_fuzz_seeds.cpp)
target_include_directories(make_fuzz_seeds PRIVATE ${CMAKE_SOURCE_DIR}/tests/support)
target_link_libraries(make_fuzz_seeds PRIVATE granflow::schema GTest::gtest)
find_package(GTest REQUIRED)
