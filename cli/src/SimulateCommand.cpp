#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <csignal>
#include <iostream>

#include <unistd.h>
#include <filesystem>
#include "Commands.hpp"
#include "granflow/schema/Error.hpp"

#include "granflow/simulation/Convergence.hpp"
#include "granflow/simulation/Scene.hpp"
#include "granflow/simulation/SceneRun.hpp"

namespace granflow::cli {

namespace {
volatile std::sig_atomic_t stop_requested = 0;
extern "C" void on_signal(int) {
  stop_requested = 1;
}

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
constexpr double kDefaultProgress = 5;

std::string shell_quote(const std::string& s) {
  if (!s.empty() &&
      s.find_first_not_of("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_./=,:+-@%") ==
          std::string::npos)
    return s;
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

// The command that continues this run from `checkpoint`: every option that shapes the run, as parsed (the
// rank count from MPI), so that pasted as printed it ends where the uninterrupted run would.
std::string resume_command(const Opts& o, const std::string& checkpoint) {
  std::vector<std::string> a;
  if (mpi_job().active) a = {"mpirun", "-n", std::to_string(mpi_job().size)};
  a.insert(a.end(), {program_name(), "simulate", o.scene, "-o", o.output});
  if (!o.checkpoint.empty()) a.insert(a.end(), {"--checkpoint", o.checkpoint});
  if (o.steps >= 0) a.insert(a.end(), {"--steps", std::to_string(o.steps)});
  if (o.dt > 0) a.insert(a.end(), {"--dt", fmt::format("{}", o.dt)});
  if (o.checkpoint_every > 0) a.insert(a.end(), {"--checkpoint-every", std::to_string(o.checkpoint_every)});
  if (o.checkpoint_minutes > 0)
    a.insert(a.end(), {"--checkpoint-minutes", fmt::format("{}", o.checkpoint_minutes)});
  if (o.progress != kDefaultProgress) a.insert(a.end(), {"--progress", fmt::format("{}", o.progress)});
  if (!o.grid.empty())
    a.insert(a.end(), {"--grid", fmt::format("{},{},{}", o.grid[0], o.grid[1], o.grid[2])});
  a.insert(a.end(), {"--resume", checkpoint});
  std::string out;
  for (const auto& x : a) out += (out.empty() ? "" : " ") + shell_quote(x);
  return out;
}

std::filesystem::file_time_type mtime(const std::string& path) {
  std::error_code ec;
  const auto t = std::filesystem::last_write_time(path, ec);
  return ec ? std::filesystem::file_time_type::min() : t;
}
}  // namespace

Runner add_simulate(CLI::App& app) {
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
    check_output_file(o->output, "--output", {o->scene, o->resume}, {".h5", ".hdf5"});
    check_output_file(o->checkpoint, "--checkpoint", {o->scene, o->output}, {});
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
    const auto checkpoint_before = mtime(ro.checkpoint_path);
    simulation::RunSummary sum;
    try {
      sum = simulation::run_scene(scene, o->output, ro);
    } catch (const std::exception& e) {
      std::signal(SIGINT, SIG_DFL);
      std::signal(SIGTERM, SIG_DFL);
      // With periodic checkpoints the run keeps its .partial beside the last checkpoint (SceneRun): say so,
      // and how to go on, when this run wrote that checkpoint or continued from it.
      std::error_code ec;
      const bool wrote_checkpoint = mtime(ro.checkpoint_path) != checkpoint_before;
      const bool resumed = !o->resume.empty() && dynamic_cast<const InputError*>(&e) == nullptr;
      if (job.rank == 0 && (wrote_checkpoint || resumed) &&
          std::filesystem::exists(o->output + ".partial", ec) &&
          std::filesystem::exists(ro.checkpoint_path, ec))
        spdlog::warn(
            "the run failed (below); its checkpoint {} and {} are kept: once the cause is fixed (e.g. disk "
            "space "
            "freed), continue with: {}",
            ro.checkpoint_path, o->output + ".partial", resume_command(*o, ro.checkpoint_path));
      throw;
    }
    std::signal(SIGINT, SIG_DFL);
    std::signal(SIGTERM, SIG_DFL);
    if (sum.interrupted) {
      spdlog::warn(
          "interrupted at step {} (t = {:.4g} tau): checkpoint {} written, {} kept; continue with: {}",
          sum.last.step, sum.last.time, ro.checkpoint_path, o->output + ".partial",
          resume_command(*o, ro.checkpoint_path));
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
    // The checkpoint has served its purpose once the file is complete.
    if (job.rank == 0) {
      std::error_code ec;
      const std::string& ck = ro.checkpoint_path;
      if (std::filesystem::exists(ck, ec)) {
        const bool ours =
            sum.checkpoints > 0 || (!o->resume.empty() && std::filesystem::equivalent(ck, o->resume, ec));
        if (ours && std::filesystem::remove(ck, ec))
          spdlog::info("removed the checkpoint {}: the run is complete", ck);
        else
          spdlog::info("kept {}: {}", ck,
                       ours ? "it cannot be removed: " + ec.message() : "this run did not write it");
      }
      if (!o->resume.empty() && o->resume != ck && std::filesystem::exists(o->resume, ec))
        spdlog::info("kept {} (--resume): it is not this run's checkpoint path {}", o->resume, ck);
    }
    const std::int64_t own_steps = sum.last.step - sum.last.first_step;
    if (job.rank == 0)
      std::cout << fmt::format(
          "wrote {} ({} frames). {} steps{} of {} particles in {:.2f} s: {:.3g} steps/s, {:.3g} "
          "particle-steps/s; "
          "{} neighbour rebuilds; stepping {:.2f} s{}\n",
          o->output, sum.frames, own_steps,
          sum.last.first_step > 0
              ? fmt::format(" (resumed at step {}, to step {})", sum.last.first_step, sum.last.step)
              : std::string(),
          sum.last.particles, sum.last.wall_seconds, sum.last.steps_per_second,
          sum.last.particle_steps_per_second, sum.neighbor_rebuilds, sum.timings.total(),
          sum.ranks > 1 ? " on rank 0" : "");
    return int{kOk};
  };
}

}  // namespace granflow::cli
