// Reads trajectory files (schema v1) frame by frame, by time window or by particle, without loading the
// whole file. Opening checks the header and the dataset structure (cheap); validate() checks every row.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "granflow/schema/Trajectory.hpp"

namespace granflow::schema {

struct ReaderOptions {
  // A file whose writer did not finish (a .partial of a running or crashed producer) is refused unless
  // this is set; then only its committed frames are visible.
  bool allow_partial = false;
  // For a caller that relies on the whole file (granflow compare, convert): also check, cheaply, what the
  // reader does not check by itself. At open, a complete file's particle index against /rows/id (a
  // permutation of the rows, grouped by id, each particle's rows in frame order: one extra read of /rows/id
  // and /particles/row); on every frame read, its values (ids unique in the frame, flags, diameters,
  // uncertainties and qualities: invariants 7 and 8 of trajectories.md, except the order of removals).
  bool verify = false;
};

class TrajectoryReader {
 public:
  // Throws InputError naming the file and what is wrong: not HDF5, truncated, another schema, a newer
  // version, missing datasets or attributes, inconsistent lengths.
  explicit TrajectoryReader(const std::string& path, ReaderOptions options = {});
  ~TrajectoryReader();
  TrajectoryReader(TrajectoryReader&&) noexcept;
  TrajectoryReader& operator=(TrajectoryReader&&) noexcept;

  const std::string& path() const;
  const Metadata& metadata() const;
  int schema_version() const;
  bool complete() const;

  std::size_t frame_count() const;
  std::uint64_t row_count() const;
  std::size_t particle_count() const;  // distinct ids (from the particle index)

  const std::vector<double>& times() const;  // [frame_count] tau
  const std::vector<std::int64_t>& frame_indices() const;
  const std::vector<std::uint64_t>& row_offsets() const;  // [frame_count + 1]

  Frame read_frame(std::size_t frame) const;
  // Frames with t0 <= time <= t1, in order.
  std::vector<Frame> read_window(double t0, double t1) const;
  // Every row of one particle; throws InputError if the id is not in the file.
  Track read_particle(std::int64_t id) const;
  std::vector<std::int64_t> particle_ids() const;

  // Reads rows [first, first+count) of every dataset, as one Frame (time/index unset).
  Frame read_rows(std::uint64_t first, std::uint64_t count) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Checks every invariant of schema v1 (data-schemas/trajectories.md "Invariants"); throws InputError for the
// first violation found, naming the dataset, the row or frame, the value and what is allowed.
void validate_trajectories(const std::string& path);

}  // namespace granflow::schema
