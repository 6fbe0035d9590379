#include <spdlog/spdlog.h>

#include <chrono>
#include <iostream>

#include "Commands.hpp"
#include "granflow/schema/TrajectoryReader.hpp"

namespace granflow::cli {

Runner add_validate(CLI::App& app) {
  auto files = std::make_shared<std::vector<std::string>>();
  app.add_option("FILE", *files, "trajectory files (.h5)")->required();
  return [files] {
    for (const auto& f : *files) {
      auto t0 = std::chrono::steady_clock::now();
      schema::validate_trajectories(f);  // throws InputError -> exit 3
      double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      std::cout << f << ": valid (granflow.trajectories v1)\n";
      spdlog::info("validated {} in {:.3f} s", f, s);
    }
    return int{kOk};
  };
}

}  // namespace granflow::cli
