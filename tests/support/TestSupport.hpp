// Helpers shared by granflow's tests: scratch directories and small, fully populated sample trajectories.
#pragma once

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "granflow/schema/Error.hpp"
#include "granflow/schema/Trajectory.hpp"

namespace granflow::test {

// A fresh directory under the system temp dir, removed with the object.
class ScratchDir {
 public:
  ScratchDir() {
    std::random_device rd;
    path_ = std::filesystem::temp_directory_path() /
            ("granflow-test-" + std::to_string(rd()) + std::to_string(rd()));
    std::filesystem::create_directories(path_);
  }
  ~ScratchDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  std::string file(const std::string& name) const { return (path_ / name).string(); }
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

// A 3-axis simulation file's metadata with every optional field.
inline schema::Metadata simulation_metadata() {
  schema::Metadata m;
  m.source = schema::Source::Simulation;
  m.axes = schema::Axes::XYZ;
  m.fields = {true, true, true, true, false, false};
  m.d_metres = 1e-3;
  m.tau_seconds = 0.0101;
  m.producer = "granflow tests";
  m.configuration = "scene:\n  particles: 5\n";
  m.inputs = {"made-up-input.yaml"};
  return m;
}

// A 2-axis laser-sheet experiment's metadata with uncertainty and quality.
inline schema::Metadata experiment_metadata() {
  schema::Metadata m;
  m.source = schema::Source::Experiment;
  m.axes = schema::Axes::XZ;
  m.sheet = schema::Sheet{1.41, 0.1};
  m.fields.uncertainty = true;
  m.fields.quality = true;
  m.quality_definition = "peak height of the convolved image";
  m.d_metres = 1e-3;
  m.tau_seconds = 0.013;
  m.producer = "granflow tests";
  m.configuration = "tracking: {}\n";
  m.configuration_format = "yaml";
  return m;
}

// Frames with deterministic, distinct values in every declared field: particles enter and leave, so
// frame sizes differ; particle ids are not contiguous. Row r of frame k of particle p is recognisable.
inline std::vector<schema::Frame> sample_frames(const schema::Metadata& m, int nframes, int nparticles,
                                                unsigned seed = 7) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  const int A = schema::axis_count(m.axes);
  std::vector<schema::Frame> frames;
  for (int k = 0; k < nframes; ++k) {
    schema::Frame f;
    f.time = 0.5 + 0.25 * k;
    f.index = 100 + 10 * k;
    for (int p = 0; p < nparticles; ++p) {
      if ((p + k) % 5 == 4) continue;  // some particles missing in some frames
      f.id.push_back(1000 + 3 * p);
      for (int c = 0; c < A; ++c) f.position.push_back(10.0 * c + p + 0.01 * k + 1e-3 * u(rng));
      if (m.fields.velocity)
        for (int c = 0; c < A; ++c) f.velocity.push_back(-0.05 * (c + 1) + 1e-3 * u(rng));
      if (m.fields.angular_velocity)
        for (int c = 0; c < 3; ++c) f.angular_velocity.push_back(0.1 * u(rng));
      if (m.fields.diameter) f.diameter.push_back(0.95 + 0.1 * (0.5 + 0.5 * u(rng)));
      if (m.fields.flags) f.flags.push_back(p == 0 ? schema::kFrozen : 0);
      if (m.fields.uncertainty)
        for (int c = 0; c < A; ++c) f.uncertainty.push_back(static_cast<float>(0.01 + 0.001 * c));
      if (m.fields.quality) f.quality.push_back(static_cast<float>(p + k));
    }
    frames.push_back(std::move(f));
  }
  return frames;
}

// Every field of two frames' rows is equal (float64 and float32 values stored exactly: bit-equal).
inline void expect_same_rows(const schema::Frame& a, const schema::Frame& b) {
  EXPECT_EQ(a.id, b.id);
  EXPECT_EQ(a.position, b.position);
  EXPECT_EQ(a.velocity, b.velocity);
  EXPECT_EQ(a.angular_velocity, b.angular_velocity);
  EXPECT_EQ(a.diameter, b.diameter);
  EXPECT_EQ(a.flags, b.flags);
  EXPECT_EQ(a.uncertainty, b.uncertainty);
  EXPECT_EQ(a.quality, b.quality);
}

// Asserts that `fn` throws granflow::InputError whose message contains every one of `parts`.
template <class Fn>
void expect_input_error(Fn&& fn, std::initializer_list<std::string> parts) {
  try {
    fn();
    ADD_FAILURE() << "expected granflow::InputError, nothing was thrown";
  } catch (const granflow::InputError& e) {
    const std::string what = e.what();
    for (const auto& p : parts)
      EXPECT_NE(what.find(p), std::string::npos) << "message: " << what << "\nmissing: " << p;
  } catch (const std::exception& e) {
    ADD_FAILURE() << "expected granflow::InputError, got: " << e.what();
  }
}

}  // namespace granflow::test
