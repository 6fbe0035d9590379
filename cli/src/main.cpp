// granflow: granular-flow experiment and DEM simulation side by side. See README.md.
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <iostream>
#include <map>

#include "Commands.hpp"
#include "granflow/schema/Error.hpp"
#include "granflow/schema/Version.hpp"

int main(int argc, char** argv) {
  using namespace granflow::cli;
  auto log = spdlog::stderr_color_mt("granflow");
  spdlog::set_default_logger(log);
  spdlog::set_pattern("granflow: %^%l%$: %v");

  CLI::App app{
      "granflow: granular-flow experiments and DEM simulations side by side.\n"
      "Trajectories of both live in one HDF5 schema (data-schemas/trajectories.md)."};
  app.set_version_flag("--version", std::string("granflow ") + granflow::version());
  app.require_subcommand(1);
  bool quiet = false;
  app.add_flag("-q,--quiet", quiet, "only warnings and errors on stderr");
  std::map<CLI::App*, Runner> runners;
  auto reg = [&](const char* name, const char* help, Runner (*add)(CLI::App&)) {
    CLI::App* sub = app.add_subcommand(name, help);
    runners[sub] = add(*sub);
  };
  reg("simulate", "Run a DEM scene (YAML) and write its snapshots as trajectories (.h5)", add_simulate);
  reg("info",
      "Summarise a trajectory file: schema, source, frames, particles, time range, units, axes, provenance",
      add_info);
  reg("validate", "Check every invariant of the trajectory schema; exit 0 or 3 naming the first violation",
      add_validate);
  reg("convert",
      "Convert between formats: LAMMPS text dumps or tracked CSV (trackpy) -> trajectories.h5; "
      "trajectories.h5 -> XDMF (ParaView) or extended XYZ (OVITO)",
      add_convert);
  app.footer(
      "Exit codes: 0 success, 1 other failure, 2 usage error, 3 invalid input.\n"
      "More subcommands (render, track, compare, plot) arrive as their stages land.");

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    app.exit(e);
    return kUsage;
  }
  if (quiet) spdlog::set_level(spdlog::level::warn);
  try {
    for (auto& [sub, run] : runners)
      if (sub->parsed()) return run();
    return kUsage;
  } catch (const granflow::InputError& e) {
    spdlog::error("invalid input: {}", e.what());
    return kInvalidInput;
  } catch (const CLI::ParseError& e) {  // option combinations checked after parsing
    spdlog::error("usage: {}", e.what());
    return kUsage;
  } catch (const std::exception& e) {
    spdlog::error("{}", e.what());
    return kFailure;
  }
}
