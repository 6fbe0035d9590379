# Benchmarks (Google Benchmark). Built with the project; run them by hand (README "Benchmarks").
find_package(benchmark REQUIRED)
add_executable(bench_trajectory_io bench_trajectory_io.cpp)
target_link_libraries(bench_trajectory_io PRIVATE granflow::schema benchmark::benchmark)
