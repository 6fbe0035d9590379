#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <csignal>
#include <iostream>

#include <unistd.h>
#include <filesystem>
#include "Commands.hpp"

#include "granflow/simulation/Convergence.hpp"
#include "granflow/simulation/Scene.hpp"
#include "granflow/simulation/SceneRun.hpp"

namespace granflow::cli {

namespace {
volatile std::sig_atomic_t stop_requested = 0;
extern "C" void on_signal(int) {
  stop_requested = 1;
}
}  // namespace

Runner add_simulate(CLI::App& app) {
  struct Opts {
    std::string scene, output;
    double dt = 0;
    std::int64_t steps = -1;
    double progress = 5;
    std::vector<double> convergence;
    std::string checkpoint, resume;
    std::int64_t checkpoint_every = 0;
    double checkpoint_minutes = 0;
    std::vector<int> grid;
  };
  auto o = std::make_shared<Opts>();
  app.add_option("SCENE", o->scene, "scene file (.yaml); see scenes/README.md")
      ->required()
      ->check(CLI::ExistingFile);
  auto* out = app.add_option("-o,--output", o->output, "trajectory file to write (.h5)");
  app.add_option(
         "--convergence", o->convergence,
         "instead of one run: rerun the scene at these timesteps (tau, comma-separated) over the same "
         "simulated time and print error against the finest dt versus wall-clock time")
      ->delimiter(',')
      ->excludes(out);
  app.add_option(
      "--checkpoint", o->checkpoint,
      "checkpoint file (default OUTPUT.checkpoint); written atomically at the intervals below and on "
      "SIGINT/SIGTERM, which end the run cleanly");
  app.add_option("--checkpoint-every", o->checkpoint_every, "steps between checkpoints (0: only on a signal)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--checkpoint-minutes", o->checkpoint_minutes, "wall-clock minutes between checkpoints")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--resume", o->resume,
                 "continue the run that wrote this checkpoint (same SCENE and OUTPUT): bit for bit the "
                 "uninterrupted run")
      ->check(CLI::ExistingFile);
  app.add_option("--grid", o->grid,
                 "MPI ranks along x,y,z (e.g. 2,2,1; 0 = the rest; default: slabs along x). Run under "
                 "mpirun -n N granflow simulate ...")
      ->delimiter(',')
      ->expected(3);
  app.add_option("--dt", o->dt, "override the scene's timestep (tau)")->check(CLI::PositiveNumber);
  app.add_option("--steps", o->steps, "override the scene's number of steps")->check(CLI::NonNegativeNumber);
  app.add_option("--progress", o->progress, "seconds between progress lines")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  return [o] {
    const simulation::Scene scene = simulation::load_scene(o->scene);
    if (!o->convergence.empty()) {
      if (mpi_job().active)
        throw CLI::ValidationError("--convergence", "runs serially: start it without mpirun");
      const auto dir =
          std::filesystem::temp_directory_path() / ("granflow-convergence-" + std::to_string(::getpid()));
      std::filesystem::create_directories(dir);
      spdlog::info("convergence study of '{}': {} timesteps over {} tau", scene.name, o->convergence.size(),
                   static_cast<double>(scene.steps) * scene.engine.dt);
      std::vector<simulation::ConvergenceRow> rows;
      try {
        rows = simulation::convergence_study(scene, o->convergence, dir.string());
      } catch (...) {
        std::filesystem::remove_all(dir);
        throw;
      }
      std::filesystem::remove_all(dir);
      std::cout << simulation::convergence_table(rows);
      return int{kOk};
    }
    if (o->output.empty()) throw CLI::RequiredError("--output (or --convergence)");

    simulation::RunOptions ro;
    if (o->dt > 0) ro.dt = o->dt;
    if (o->steps >= 0) ro.steps = o->steps;
    ro.progress_interval_seconds = o->progress;
    ro.warn = [](const std::string& w) { spdlog::warn("{}", w); };
    ro.info = [](const std::string& i) { spdlog::info("{}", i); };
    ro.checkpoint_path = o->checkpoint.empty() ? o->output + ".checkpoint" : o->checkpoint;
    ro.checkpoint_every = o->checkpoint_every;
    ro.checkpoint_seconds = 60 * o->checkpoint_minutes;
    ro.resume_from = o->resume;
    const MpiJob& job = mpi_job();
    if (job.active) ro.comm = MPI_COMM_WORLD;
    if (!o->grid.empty()) ro.grid = {o->grid[0], o->grid[1], o->grid[2]};
    stop_requested = 0;
    std::signal(SIGINT, on_signal);
    std::signal(SIGTERM, on_signal);
    ro.interrupt = [](std::int64_t) { return stop_requested != 0; };
    ro.progress = [](const simulation::Progress& p) {
      spdlog::info(
          "t = {:.4g} tau  step {}/{}  {:.3g} steps/s  {:.3g} particle-steps/s  ETA {:.0f} s  {} particles  "
          "{} contacts",
          p.time, p.step, p.total_steps, p.steps_per_second, p.particle_steps_per_second, p.eta_seconds,
          p.particles, p.contacts);
    };
    spdlog::info("scene '{}': {} particles, {} steps{}", scene.name, scene.particles.size(),
                 ro.steps ? *ro.steps : scene.steps,
                 job.active ? fmt::format(" on {} MPI ranks", job.size) : std::string());
    const auto sum = simulation::run_scene(scene, o->output, ro);
    std::signal(SIGINT, SIG_DFL);
    std::signal(SIGTERM, SIG_DFL);
    if (sum.interrupted) {
      spdlog::warn(
          "interrupted at step {} (t = {:.4g} tau): checkpoint {} written, {} kept; continue with "
          "granflow simulate {} -o {} --resume {}",
          sum.last.step, sum.last.time, ro.checkpoint_path, o->output + ".partial", o->scene, o->output,
          ro.checkpoint_path);
      return int{kFailure};
    }
    spdlog::info("{}", sum.advice.summary);
    if (sum.stopped_at_rest) spdlog::info("stopped at rest at t = {:.4g} tau (stop_when)", sum.last.time);
    if (sum.poured || sum.removed) spdlog::info("poured {} particles, removed {}", sum.poured, sum.removed);
    if (sum.ranks > 1) spdlog::info("{} ranks, {} rebalances", sum.ranks, sum.rebalances);
    const auto& tm = sum.timings;
    spdlog::info("time{}: forces {:.2f} s, neighbour lists{} {:.2f} s, integration {:.2f} s{}",
                 sum.ranks > 1 ? " on rank 0" : "", tm.forces, sum.ranks > 1 ? " (with migration)" : "",
                 tm.neighbor, tm.integrate,
                 sum.ranks > 1
                     ? fmt::format(", communication and waiting {:.2f} s; slowest rank's forces {:.2f} s",
                                   tm.communicate, sum.slowest_rank_forces)
                     : std::string());
    if (job.rank == 0)
      std::cout << fmt::format(
          "wrote {} ({} frames). {} steps of {} particles in {:.2f} s: {:.3g} steps/s, {:.3g} "
          "particle-steps/s; "
          "{} neighbour rebuilds\n",
          o->output, sum.frames, sum.last.step, sum.last.particles, sum.last.wall_seconds,
          sum.last.steps_per_second, sum.last.particle_steps_per_second, sum.neighbor_rebuilds);
    return int{kOk};
  };
}

}  // namespace granflow::cli
