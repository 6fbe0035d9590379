// Internal: pieces of the reader shared with validate_trajectories().
#pragma once

#include <cstdint>
#include <string>
#include <vector>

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

// Invariant 9 of trajectories.md: the particle index (`pid`, `poff`, `prow`) of a file with `row_id` as
// /rows/id is a permutation of the rows, grouped by id, each group in increasing row order. Throws
// InputError naming `file` and the first violation.
void check_particle_index(const std::string& file, const std::vector<std::int64_t>& pid,
                          const std::vector<std::uint64_t>& poff, const std::vector<std::uint64_t>& prow,
                          const std::vector<std::int64_t>& row_id);

}  // namespace granflow::schema::detail
