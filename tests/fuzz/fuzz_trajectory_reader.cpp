// libFuzzer target: any byte string handed to the trajectory reader and validator must give either a valid
// file or a granflow::InputError / RuntimeFailure, never a crash, hang or sanitizer report.
// Run: make fuzz FUZZ_SECONDS=600   (see README "Fuzzing")
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <string>

#include "granflow/schema/Error.hpp"
#include "granflow/schema/TrajectoryReader.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  // HDF5 opens files by name: write the input to a per-process file in memory-backed /dev/shm.
  static const std::string path = "/dev/shm/granflow-fuzz-" + std::to_string(::getpid()) + ".h5";
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) return 0;
  std::fwrite(data, 1, size, f);
  std::fclose(f);
  try {
    granflow::schema::TrajectoryReader r(path);
    for (std::size_t i = 0; i < r.frame_count() && i < 8; ++i) r.read_frame(i);
    auto ids = r.particle_ids();
    if (!ids.empty()) r.read_particle(ids.front());
    granflow::schema::validate_trajectories(path);
  } catch (const granflow::InputError&) {
  } catch (const granflow::RuntimeFailure&) {
  }
  return 0;
}
