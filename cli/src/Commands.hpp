// Each subcommand registers its options on the CLI11 app and returns the function that runs it.
#pragma once

#include <CLI/CLI.hpp>
#include <functional>

namespace granflow::cli {

// Exit codes of every subcommand (README "Exit codes").
enum Exit : int { kOk = 0, kFailure = 1, kUsage = 2, kInvalidInput = 3 };

using Runner = std::function<int()>;

// The MPI job this process belongs to: active when started by mpirun/mpiexec with more than one rank (Open
// MPI's OMPI_COMM_WORLD_SIZE); otherwise granflow runs serially and never initialises MPI.
struct MpiJob {
  bool active = false;
  int rank = 0, size = 1;
};
const MpiJob& mpi_job();

Runner add_info(CLI::App& app);
Runner add_validate(CLI::App& app);
Runner add_convert(CLI::App& app);
Runner add_simulate(CLI::App& app);
Runner add_render(CLI::App& app);
Runner add_track(CLI::App& app);
Runner add_compare(CLI::App& app);
Runner add_plot(CLI::App& app);

}  // namespace granflow::cli
