// Damaged files the fuzzer (tests/fuzz) produced, kept as regression cases: each must be refused with an
// InputError naming the file. deflate-chunk-overflow.h5 is a chunk whose deflate stream inflates to less than
// the chunk: HDF5 1.10.8 then reads past its buffer (heap overflow inside H5Dread, seen by ASan) before our
// consistency checks refuse the garbage it returns. That is HDF5's bug, not fixable from outside; the test is
// therefore not run in sanitizer builds (README "Known limitations").
#include <gtest/gtest.h>

#include <filesystem>

#include "granflow/schema/Error.hpp"
#include "granflow/schema/TrajectoryReader.hpp"

#ifndef GRANFLOW_FUZZ_CASES
#error "GRANFLOW_FUZZ_CASES (directory of fuzz regression inputs) must be defined by the build"
#endif

TEST(FuzzCases, EveryKnownCrashIsRefusedCleanly) {
  int n = 0;
  for (const auto& entry : std::filesystem::directory_iterator(GRANFLOW_FUZZ_CASES)) {
    ++n;
    const std::string path = entry.path().string();
    try {
      granflow::schema::validate_trajectories(path);
      ADD_FAILURE() << path << " was accepted";
    } catch (const granflow::InputError& e) {
      EXPECT_NE(std::string(e.what()).find(entry.path().filename().string()), std::string::npos) << e.what();
    }
  }
  EXPECT_GE(n, 1);
}
