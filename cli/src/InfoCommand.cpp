#include <iostream>

#include "Commands.hpp"
#include "granflow/schema/Summary.hpp"
#include "granflow/schema/TrajectoryReader.hpp"

namespace granflow::cli {

Runner add_info(CLI::App& app) {
  struct Opts {
    std::string file;
    bool json = false, partial = false;
  };
  auto o = std::make_shared<Opts>();
  app.add_option("FILE", o->file, "trajectory file (.h5)")->required();
  app.add_flag("--json", o->json, "print one JSON object (includes the full configuration)");
  app.add_flag("--partial", o->partial,
               "also open an unfinished file (a running or crashed producer's .partial)");
  return [o] {
    schema::ReaderOptions ro;
    ro.allow_partial = o->partial;
    schema::TrajectoryReader r(o->file, ro);
    std::cout << (o->json ? schema::summary_json(r) + "\n" : schema::summary_text(r));
    return int{kOk};
  };
}

}  // namespace granflow::cli
