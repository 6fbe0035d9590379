// For callgrind only: valgrind 3.19 cannot decode the RDTSCP of libhwy's timer (pulled in through OpenCV), so
// the tracking binaries stop under it. This library interposes the three timer queries:
//   g++ -O2 -shared -fPIC -o /tmp/libhwystub.so bench/callgrind_hwy_stub.cpp
//   LD_PRELOAD=/tmp/libhwystub.so valgrind --tool=callgrind ... build/bench/bench_tracking_speed ...
// (bench/README.md "Warm start from the previous frame's fits"). Instruction counts only: the timers read 0.
#include <cstdint>

namespace hwy::platform {
std::uint64_t TimerResolution() { return 1; }
double InvariantTicksPerSecond() { return 1e9; }
double Now() { return 0; }
}  // namespace hwy::platform
