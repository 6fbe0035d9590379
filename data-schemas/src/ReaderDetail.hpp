// Internal: pieces of the reader shared with validate_trajectories().
#pragma once

#include <string>

#include "Hdf5.hpp"
#include "granflow/schema/Trajectory.hpp"

namespace granflow::schema::detail {

// An opened dataset whose type class, rank and column count have been checked.
struct OpenDataset {
  h5::Handle dset;
  std::string path;
  hsize_t length = 0, cols = 1;
  int rank = 1;
  void open(hid_t file, const std::string& path_in_file, const std::string& file_name, H5T_class_t want,
            int want_rank, hsize_t want_cols);
};

}  // namespace granflow::schema::detail
