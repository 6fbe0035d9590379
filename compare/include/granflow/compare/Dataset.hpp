// One trajectory file in memory, in the form every statistic uses: rows grouped by frame, positions as
// physical (x, y, z), each row linked to the same particle's row in the next frame, and each particle's rows
// in frame order. Read only through granflow::schema::TrajectoryReader (docs/architecture.md: compare sees trajectories,
// never the engine or the tracker).
//
// Axes a file does not measure (a laser sheet measures two): measured[a] is false and the position column of
// that axis holds the sheet's mid-plane position (the particle is only known to lie within the sheet). No
// statistic of an unmeasured axis is computed from it; regions and layers use it to decide whether the sheet
// lies inside them.
#pragma once

#include <array>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "granflow/compare/Region.hpp"
#include "granflow/schema/Trajectory.hpp"

namespace granflow::compare {

inline constexpr std::uint64_t kNoRow = std::numeric_limits<std::uint64_t>::max();

struct Dataset {
  std::string path;
  std::string label;  // short name used in stats.h5 and on plots ("experiment", "model B", ...)
  schema::Metadata metadata;
  std::array<bool, 3> measured{};  // x, y, z

  // Frames (only those inside the load window), times in tau, strictly increasing.
  std::vector<double> time;                 // [F]
  std::vector<std::int64_t> frame_index;    // [F] producer's counter
  std::vector<std::uint64_t> frame_offset;  // [F+1] rows of frame k: [frame_offset[k], frame_offset[k+1])

  // Rows (only those kept by the load region), grouped by frame.
  std::vector<std::int64_t> id;             // [R]
  std::vector<Vec3> position;               // [R] d, physical x, y, z (see the note on unmeasured axes)
  std::vector<double> diameter;             // [R] d (1 when the file stores none)
  std::vector<std::uint8_t> frozen;         // [R] 1 for a frozen (wall) particle
  std::vector<std::uint32_t> row_frame;     // [R] frame of the row
  std::vector<std::uint32_t> row_particle;  // [R] index into `particle`
  // The same particle's row in the next frame (frame + 1 of this dataset), or kNoRow. Consecutive rows of
  // a particle whose file frames are not consecutive (a tracker's gap) are not linked here; `track_row` has
  // them all.
  std::vector<std::uint64_t> next_row;  // [R]

  // Particles: distinct ids, increasing; rows of particle p in frame order:
  // track_row[track_offset[p] .. track_offset[p+1]).
  std::vector<std::int64_t> particle;       // [P]
  std::vector<std::uint64_t> track_offset;  // [P+1]
  std::vector<std::uint64_t> track_row;     // [R]

  std::size_t frames() const { return time.size(); }
  std::size_t rows() const { return id.size(); }
  std::size_t particles() const { return particle.size(); }
  // "x,z" etc.
  std::string measured_axes() const;
  // Why axis a (0..2) is unavailable ("" when measured), e.g. "experiment measures x,z only (laser sheet at
  // y = 3.50 d, 0.05 d thick)".
  std::string unavailable_reason(int a) const;
  // True if the file is a laser sheet whose plane lies within `interval` along its unmeasured axis (or the
  // axis is measured).
  bool sheet_within(int a, const Interval& interval) const;
  // Typical frame interval (median of successive differences), tau; 0 with fewer than two frames.
  double frame_interval() const;
};

struct LoadOptions {
  double t0 = -std::numeric_limits<double>::infinity();  // tau, frames with t0 <= t <= t1
  double t1 = std::numeric_limits<double>::infinity();
  // Rows outside this box are not loaded (memory); statistics must use regions inside it.
  Region keep;
  std::string label;  // default: the file's stem
  bool allow_partial = false;
};

// Throws InputError (from the reader: file, dataset, value, what is allowed; or: no frame in the window).
Dataset load_dataset(const std::string& path, const LoadOptions& options = {});

// Builds the derived indices (row_frame, row_particle, next_row, particle, track_*) from time, frame_offset,
// id, position, diameter, frozen. For tests and for data made in memory.
void index_dataset(Dataset& data);

}  // namespace granflow::compare
