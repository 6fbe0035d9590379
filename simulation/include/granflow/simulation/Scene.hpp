// Scenes: YAML files that declare the components a run uses and nothing else (scenes/README.md documents
// every key). Loading refuses unknown keys, missing keys, wrong types and impossible values with the file,
// the line, the key, the value and what is allowed.
#pragma once

#include <array>
#include <optional>
#include <string>

#include "granflow/schema/Trajectory.hpp"
#include "granflow/simulation/Engine.hpp"

namespace granflow::simulation {

struct Box {
  std::array<double, 3> lo{}, hi{};
  bool contains(double x, double y, double z) const {
    return x >= lo[0] && x <= hi[0] && y >= lo[1] && y <= hi[1] && z >= lo[2] && z <= hi[2];
  }
};

struct OutputSpec {
  std::int64_t every = 0;     // steps between snapshots (0: only the first and last state)
  schema::Fields fields;      // optional fields to write (position and id always)
  int compression = 1;        // gzip level 0-9
  std::optional<Box> region;  // write only particles inside (keeps a long run small)
};

// Pouring (the paper: ~147,000 particles at 201 per tau from x = 205 d): batches inserted every `interval`
// tau at random non-overlapping positions in `region`, so that rate * t particles have been inserted by time
// t, up to `count`. A batch that does not fit is carried over to the next one.
struct PourSpec {
  Box region;
  double rate = 0;         // particles per tau
  std::int64_t count = 0;  // total
  double dmin = 1, dmax = 1;
  std::array<double, 3> velocity{0, 0, 0};
  double interval = 0.1;  // tau
};

struct Scene {
  std::string path;  // file it came from
  std::string text;  // the YAML as read (stored in the output's configuration attribute)
  std::string name;
  std::uint64_t seed = 1;
  double d_metres = 1e-3;
  EngineConfig engine;
  Particles particles;
  std::int64_t steps = 0;
  std::optional<double> removal_below_x;
  std::optional<PourSpec> pour;
  // Settle-until-rest: end the run early once the kinetic energy per particle (translational + rotational,
  // m g d) is below this, checked every 1000 steps (and never while pouring).
  std::optional<double> stop_below_ke;  // particles below this plane are removed and recorded (paper: -10 d)
  OutputSpec output;
};

// Limits every scene is checked against before anything is allocated or run (scenes/README.md, "Limits").
// Steps: 1e12 fits an int64 with room (t = step dt stays exact to 1e-4 of a step) and is 1e5 times the
// paper's longest run (900 tau at 1e-4 tau: 9e6 steps).
inline constexpr std::int64_t kMaxSteps = 1'000'000'000'000;
// Particles: at most 1e8, and no more than the machine's physical memory holds at the engine's ~535 bytes
// per particle (Engine::memory_bytes, measured by bench_dem_kernels: bench/README.md).
inline constexpr double kMaxParticles = 1e8;
inline constexpr double kBytesPerParticle = 535;
// Coordinates (region bounds, positions, planes) within +-1e9 d: a double there still resolves 1.2e-7 d,
// under 1e-3 of a typical contact overlap (1e-4 d).
inline constexpr double kMaxCoordinate = 1e9;
// Diameters, in units of d, within [1e-3, 1e3]: masses (d^3) within 1e-9..1e9 m.
inline constexpr double kMinDiameter = 1e-3, kMaxDiameter = 1e3;

// The most particles this machine may be asked to hold: min(kMaxParticles, physical memory /
// kBytesPerParticle).
double particle_limit();

// How many particles `pour` has inserted after `steps` steps of `dt` (batches every interval, rate * t by
// time t, up to count; a batch that does not fit is carried over, so this is what is asked for).
std::int64_t pour_target(const PourSpec& pour, std::int64_t steps, double dt);

Scene load_scene(const std::string& path);
Scene parse_scene(const std::string& yaml_text, const std::string& source_name);

}  // namespace granflow::simulation
