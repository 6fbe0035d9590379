// Output paths are checked before any work (README "Outputs"): a run must never destroy one of its inputs,
// nor compute for hours and then fail at the final rename.
#include <fmt/format.h>

#include <algorithm>
#include <cctype>
#include <filesystem>

#include "Commands.hpp"
#include "granflow/schema/Error.hpp"

namespace granflow::cli {
namespace fs = std::filesystem;

namespace {
std::string lower_extension(const std::string& p) {
  std::string e = fs::path(p).extension().string();
  for (auto& c : e) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return e;
}

void check_not_an_input(const std::string& output, const char* option,
                        const std::vector<std::string>& inputs) {
  std::error_code ec;
  const bool exists = fs::exists(output, ec);
  for (const auto& in : inputs) {
    if (in.empty()) continue;
    // An existing output: the same file under any name (links, ./, ..); a new one: the same path.
    const bool same = exists ? fs::equivalent(output, in, ec)
                             : fs::weakly_canonical(output, ec) == fs::weakly_canonical(in, ec);
    if (same)
      throw InputError(output, option, fmt::format("is the same file as the input {}", in),
                       "an output path that is none of the inputs: writing it would destroy the input");
  }
}

void check_parent(const std::string& output, const char* option) {
  const fs::path parent = fs::path(output).parent_path();
  std::error_code ec;
  if (!parent.empty() && !fs::is_directory(parent, ec))
    throw InputError(output, option,
                     fmt::format("its folder {} {}", parent.string(),
                                 fs::exists(parent, ec) ? "is not a folder" : "does not exist"),
                     "a path in an existing folder; create the folder first");
}
}  // namespace

void check_output_file(const std::string& output, const char* option, const std::vector<std::string>& inputs,
                       const std::vector<std::string>& extensions) {
  if (output.empty()) return;
  if (!extensions.empty() &&
      std::find(extensions.begin(), extensions.end(), lower_extension(output)) == extensions.end())
    throw CLI::ValidationError(
        option, fmt::format("'{}': the extension must be {}", output, fmt::join(extensions, " or ")));
  std::error_code ec;
  if (fs::is_directory(output, ec))
    throw InputError(output, option, "is an existing folder",
                     fmt::format("a file path ending in {}", fmt::join(extensions, " or ")));
  check_parent(output, option);
  check_not_an_input(output, option, inputs);
}

void check_output_folder(const std::string& dir, const char* option, const std::vector<std::string>& inputs) {
  if (dir.empty()) return;
  std::error_code ec;
  if (fs::exists(dir, ec) && !fs::is_directory(dir, ec)) {
    check_not_an_input(dir, option, inputs);
    return;  // another file: the command says what it accepts there (render: an earlier render)
  }
  fs::path p(dir);
  if (!p.has_filename()) p = p.parent_path();  // "runs/out/"
  check_parent(p.string(), option);
}

}  // namespace granflow::cli
