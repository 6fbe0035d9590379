// granflow compare: the paper's statistics of one or more trajectory files into DIR/stats.h5.
// granflow plot: figures and a report page from DIR/stats.h5 (compare/plots/granflow_plot.py, matplotlib).
#include <spdlog/spdlog.h>

#include <sys/wait.h>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "Commands.hpp"
#include "granflow/compare/Analysis.hpp"
#include "granflow/schema/Error.hpp"
#include "granflow/schema/StatsFile.hpp"

namespace granflow::cli {
namespace fs = std::filesystem;

namespace {
std::string read_text(const std::string& path, const char* option) {
  std::ifstream in(path);
  if (!in) throw InputError(path, option, "cannot be read", "a readable YAML file");
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// DIR must be a directory (created when missing, in an existing folder), never a file. Returns whether this
// call created it (a failed compare removes only a folder it created).
bool prepare_out_dir(const std::string& dir) {
  std::error_code ec;
  if (fs::exists(dir, ec) && !fs::is_directory(dir, ec))
    throw InputError(dir, "--out", "is a file", "a directory (created when missing)");
  const bool created = fs::create_directory(dir, ec);
  if (ec) throw InputError(dir, "--out", "cannot be created: " + ec.message(), "a writable directory");
  return created;
}
}  // namespace

Runner add_compare(CLI::App& app) {
  struct Args {
    std::vector<std::string> files, labels;
    std::string out, config;
  };
  auto a = std::make_shared<Args>();
  app.add_option("FILES", a->files, "trajectory files (.h5): simulated, tracked or rendered")->required();
  app.add_option("-o,--out", a->out, "output directory: DIR/stats.h5 and DIR/compare.yaml")->required();
  app.add_option("-c,--config", a->config,
                 "compare configuration (YAML; every key optional, paper's values by default; README)");
  app.add_option(
      "-l,--label", a->labels,
      "one label per file, in order (default: the file's stem), used in stats.h5 and on plots; xz "
      "laser-sheet files at different sheet positions may share a label: one input measured layer by layer");
  return [a] {
    const auto t0 = std::chrono::steady_clock::now();
    {
      std::vector<std::string> inputs = a->files;
      inputs.push_back(a->config);
      check_output_folder(a->out, "--out", inputs);
    }
    compare::CompareConfig config;
    if (!a->config.empty())
      config = compare::parse_compare_config(read_text(a->config, "--config"), a->config);
    if (!a->labels.empty() && a->labels.size() != a->files.size())
      throw InputError("(command line)", "--label", std::to_string(a->labels.size()) + " labels",
                       std::to_string(a->files.size()) + " labels, one per file, or none");
    std::vector<compare::CompareInput> inputs;
    for (std::size_t i = 0; i < a->files.size(); ++i)
      inputs.push_back({a->files[i], a->labels.empty() ? "" : a->labels[i]});
    const bool created = prepare_out_dir(a->out);
    try {
      const auto result =
          compare::run_compare(inputs, config, [](const std::string& line) { spdlog::info("{}", line); });
      const auto& tables = result.tables;

      schema::StatsMetadata meta;
      meta.configuration = config.describe();
      meta.inputs = result.inputs;
      meta.labels = result.labels;
      const std::string stats = (fs::path(a->out) / "stats.h5").string();
      schema::StatsWriter writer(stats, meta);
      for (const auto& t : tables) writer.write(t);
      writer.finish();
      {
        const std::string yaml = (fs::path(a->out) / "compare.yaml").string();
        std::ofstream(yaml + ".partial") << meta.configuration;
        fs::rename(yaml + ".partial", yaml);
      }
      const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      std::cout << "wrote " << stats << " (" << tables.size() << " tables, " << result.labels.size()
                << " inputs) in " << fmt::format("{:.1f}", s) << " s\n";
      std::cout << "plot it: granflow plot " << a->out << "\n";
    } catch (...) {  // nothing half-written stays; a folder this run created goes with it
      if (created) {
        std::error_code ec;
        fs::remove_all(a->out, ec);
      }
      throw;
    }
    return int{kOk};
  };
}

Runner add_plot(CLI::App& app) {
  struct Args {
    std::string dir, format = "png,svg";
    std::vector<std::string> differences;
  };
  auto a = std::make_shared<Args>();
  app.add_option("DIR", a->dir, "a directory written by granflow compare (reads DIR/stats.h5 only)")
      ->required();
  app.add_option("--format", a->format, "figure formats, comma separated (png, svg, pdf)");
  app.add_option("--difference", a->differences,
                 "A,B: add to the report the headline numbers of input A minus input B (labels; repeatable, "
                 "e.g. --difference tracked,truth)")
      ->allow_extra_args(false);
  return [a] {
    const std::string stats = (fs::path(a->dir) / "stats.h5").string();
    if (!fs::exists(stats))
      throw InputError(stats, "DIR", "has no stats.h5", "a directory written by granflow compare");
    const char* script_env = std::getenv("GRANFLOW_PLOT_SCRIPT");
    const std::string script = script_env ? script_env : GRANFLOW_PLOT_SCRIPT;
    if (!fs::exists(script))
      throw RuntimeFailure("the plotting script " + script +
                           " is missing (set GRANFLOW_PLOT_SCRIPT to compare/plots/granflow_plot.py)");
    auto quote = [](const std::string& s) {
      std::string q = "'";
      for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
      return q + "'";
    };
    std::string cmd =
        quote(GRANFLOW_PYTHON) + " " + quote(script) + " " + quote(a->dir) + " --format " + quote(a->format);
    for (const auto& d : a->differences) cmd += " --difference " + quote(d);
    spdlog::info("{}", cmd);
    const int rc = std::system(cmd.c_str());
    if (rc == -1 || !WIFEXITED(rc)) throw RuntimeFailure("could not run " + cmd);
    const int code = WEXITSTATUS(rc);
    if (code == 3) return int{kInvalidInput};  // the script names the file and what is wrong
    if (code != 0) throw RuntimeFailure("plotting failed (exit " + std::to_string(code) + "): " + cmd);
    return int{kOk};
  };
}

}  // namespace granflow::cli
