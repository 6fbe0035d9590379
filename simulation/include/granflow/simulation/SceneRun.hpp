// Runs a scene: checks the timestep against the stiffest contact, steps the engine, streams snapshots into a
// trajectory file (schema v1) and reports progress and throughput.
#pragma once

#include <array>
#include <functional>
#include <optional>
#include <string>

#include "granflow/simulation/Scene.hpp"
#include "granflow/simulation/Stability.hpp"

namespace granflow::simulation {

struct Progress {
  std::int64_t step = 0, total_steps = 0;
  std::int64_t first_step = 0;  // where this run started: 0, or the checkpoint's step when resumed
  double time = 0;  // tau
  double wall_seconds = 0;
  double steps_per_second = 0, particle_steps_per_second = 0;  // of this run's part: step - first_step
  double eta_seconds = 0;
  std::size_t particles = 0, contacts = 0;
};

struct RunOptions {
  std::optional<double> dt;              // override the scene's timestep
  std::optional<std::int64_t> steps;     // override the scene's length
  double progress_interval_seconds = 5;  // how often `progress` is called
  std::function<void(const Progress&)> progress;
  std::function<void(const std::string&)> warn;  // inaccurate timestep and similar
  std::function<void(const std::string&)> info;  // set-up facts for the log (the deepest initial overlap)
  // Checkpoints: the complete run state is written to `checkpoint_path` (atomically) every `checkpoint_every`
  // steps and when `interrupt` returns true (polled every step; e.g. after SIGTERM): the run stops after
  // that step and checkpoints; an interrupted run keeps its "<output>.partial" trajectory file for the
  // resume.
  std::string checkpoint_path;
  std::int64_t checkpoint_every = 0;
  double checkpoint_seconds = 0;  // also every this much wall-clock time (0: off)
  std::function<bool(std::int64_t step)> interrupt;
  // Continue from a checkpoint of this scene instead of starting: bit for bit the run that wrote it (on the
  // same rank count; on another one the same physics, not the same round-off).
  std::string resume_from;
  // MPI: every rank of `comm` calls run_scene with the same scene and options (collective); the engine cuts
  // the space over the ranks (EngineConfig::domain) and every rank writes its own rows of each snapshot into
  // the one trajectory file. Only rank 0 calls `progress` and `warn`; `interrupt` is polled on every rank
  // and acted on when any rank asks.
  MPI_Comm comm = MPI_COMM_NULL;
  std::array<int, 3> grid{0, 1, 1};  // ranks along x, y, z (0: the rest)
};

struct RunSummary {
  TimestepAdvice advice;
  Progress last;
  std::size_t frames = 0;
  std::size_t neighbor_rebuilds = 0;
  std::size_t removed = 0;       // particles removed below the removal plane
  std::size_t poured = 0;        // particles inserted by pouring
  bool stopped_at_rest = false;  // ended early by stop_when
  bool interrupted = false;      // stopped by `interrupt` after writing a checkpoint
  std::size_t checkpoints = 0;
  int ranks = 1;
  std::size_t rebalances = 0;
  EngineTimings timings;           // rank 0's
  double slowest_rank_forces = 0;  // the largest force time over the ranks (load balance)
};

// Throws InputError (unstable timestep: the message says which dt to use; an initial impact or overlap too
// deep, a particle inside a wall or block) or RuntimeFailure (instability, a centre through a wall, an
// impact too deep during the run: "<output>.partial" and the last periodic checkpoint are kept and the
// message says so). The output appears at `output_path` only when the run completed.
RunSummary run_scene(const Scene& scene, const std::string& output_path, const RunOptions& options = {});

}  // namespace granflow::simulation
