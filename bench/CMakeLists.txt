# Benchmarks (Google Benchmark). Built with the project; run them by hand (README "Benchmarks").
find_package(benchmark REQUIRED)
add_executable(bench_trajectory_io bench_trajectory_io.cpp)
target_link_libraries(bench_trajectory_io PRIVATE granflow::schema benchmark::benchmark)
add_executable(bench_dem_kernels bench_dem_kernels.cpp)
target_link_libraries(bench_dem_kernels PRIVATE granflow::simulation benchmark::benchmark)
add_executable(bench_tracking bench_tracking.cpp)
target_link_libraries(bench_tracking PRIVATE granflow::tracking granflow::schema fmt::fmt)
