// Each subcommand registers its options on the CLI11 app and returns the function that runs it.
#pragma once

#include <CLI/CLI.hpp>
#include <functional>
#include <string>
#include <vector>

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
// argv[0] as the user typed it (for printed commands that can be pasted as they are).
const std::string& program_name();

// Output checks before any work (Outputs.cpp). A file output: its extension one of `extensions` (lower
// case, with the dot; else CLI::ValidationError, exit 2), not an existing folder, in an existing folder, and
// not the same file as any of `inputs` (std::filesystem::equivalent); else InputError (exit 3).
void check_output_file(const std::string& output, const char* option, const std::vector<std::string>& inputs,
                       const std::vector<std::string>& extensions);
// A folder output: not one of `inputs`, its parent folder exists (an existing file there is refused by the
// command itself, which knows what it may replace).
void check_output_folder(const std::string& dir, const char* option, const std::vector<std::string>& inputs);

Runner add_info(CLI::App& app);
Runner add_validate(CLI::App& app);
Runner add_convert(CLI::App& app);
Runner add_simulate(CLI::App& app);
Runner add_render(CLI::App& app);
Runner add_track(CLI::App& app);
Runner add_compare(CLI::App& app);
Runner add_plot(CLI::App& app);

}  // namespace granflow::cli
