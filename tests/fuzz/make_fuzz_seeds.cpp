// Writes a few small, valid trajectory files (3-axis with every field, 2-axis sheet data) as fuzz seeds.
#include <iostream>

#include "TestSupport.hpp"
#include "granflow/schema/TrajectoryWriter.hpp"

int main(int argc, char** argv) {
  if (argc != 2) {
    std::cerr << "usage: make_fuzz_seeds CORPUS_DIR\n";
    return 2;
  }
  using namespace granflow;
  const std::string dir = argv[1];
  schema::WriterOptions o;
  o.row_chunk = 4;
  auto sim = test::simulation_metadata();
  schema::write_trajectories(dir + "/seed-simulation.h5", sim, test::sample_frames(sim, 3, 5), o);
  auto exp = test::experiment_metadata();
  schema::write_trajectories(dir + "/seed-experiment.h5", exp, test::sample_frames(exp, 2, 3), o);
  o.deflate_level = 0;
  schema::write_trajectories(dir + "/seed-uncompressed.h5", sim, test::sample_frames(sim, 2, 2), o);
  return 0;
}
