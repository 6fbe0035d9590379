// validate_trajectories(): every invariant of schema v1, as listed in data-schemas/trajectories.md.
#include <fmt/format.h>

#include <unordered_map>

#include "FrameCheck.hpp"
#include "Hdf5.hpp"
#include "Layout.hpp"
#include "ReaderDetail.hpp"
#include "granflow/schema/Error.hpp"
#include "granflow/schema/TrajectoryReader.hpp"

namespace granflow::schema {

namespace L = layout;

namespace {

void check_unit(hid_t file, const std::string& name, const char* path, const char* unit, const char* axes) {
  if (!h5::has_link(file, path)) return;
  h5::Handle d = h5::dataset(H5Dopen2(file, path, H5P_DEFAULT));
  std::string have;
  bool ok = false;
  try {
    ok = h5::read_attribute(d.get(), L::kAttrUnit, have);
  } catch (const RuntimeFailure&) {
  }
  if (!ok || have != unit)
    throw InputError(name, std::string(path) + "@unit", ok ? "'" + have + "'" : "missing",
                     std::string("'") + unit + "'");
  if (!axes) return;
  ok = false;
  try {
    ok = h5::read_attribute(d.get(), L::kAttrAxesOfColumns, have);
  } catch (const RuntimeFailure&) {
  }
  if (!ok || have != axes)
    throw InputError(name, std::string(path) + "@axes", ok ? "'" + have + "'" : "missing",
                     std::string("'") + axes + "'");
}

}  // namespace

void validate_trajectories(const std::string& path) {
  TrajectoryReader r(path);  // header, structure, lengths, times, offsets, index shape
  const Metadata& m = r.metadata();
  h5::Handle file = h5::file(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT));
  if (!file) throw InputError(path, "(file)", "cannot be reopened: " + h5::error_stack(), "a readable file");
  const hid_t F = file.get();

  const char* ax = axes_columns(m.axes);
  const std::string lu = m.length_unit, tu = m.time_unit, vu = lu + "/" + tu, wu = "rad/" + tu;
  check_unit(F, path, L::kTime, tu.c_str(), nullptr);
  check_unit(F, path, L::kPosition, lu.c_str(), ax);
  check_unit(F, path, L::kVelocity, vu.c_str(), ax);
  check_unit(F, path, L::kAngularVelocity, wu.c_str(), "x,y,z");
  check_unit(F, path, L::kDiameter, lu.c_str(), nullptr);
  check_unit(F, path, L::kUncertainty, lu.c_str(), ax);

  // Per frame: values, unique ids, nothing after removal.
  const auto& offsets = r.row_offsets();
  std::unordered_map<std::int64_t, std::size_t> removed_at;
  for (std::size_t i = 0; i < r.frame_count(); ++i) {
    Frame f = r.read_frame(i);
    detail::check_frame_values(f, m, path, offsets[i], i);
    for (std::size_t k = 0; k < f.size(); ++k) {
      auto it = removed_at.find(f.id[k]);
      if (it != removed_at.end())
        throw InputError(path, L::kId,
                         fmt::format("particle id {} appears in frame {} after its removal in frame {}",
                                     f.id[k], i, it->second),
                         "no rows for a particle after the row flagged removed");
    }
    if (m.fields.flags)
      for (std::size_t k = 0; k < f.size(); ++k)
        if (f.flags[k] & kRemoved) removed_at.emplace(f.id[k], i);
  }

  // Particle index: a permutation of the rows, grouped by id, each group in row (= frame) order.
  std::vector<std::int64_t> pid, row_id;
  std::vector<std::uint64_t> poff, prow;
  if (!h5::read_all(F, L::kParticleId, pid, path) || !h5::read_all(F, L::kParticleRowOffset, poff, path) ||
      !h5::read_all(F, L::kParticleRow, prow, path) || !h5::read_all(F, L::kId, row_id, path))
    throw InputError(path, L::kParticles, "cannot be read: " + h5::error_stack(),
                     "a readable particle index");
  detail::check_particle_index(path, pid, poff, prow, row_id);
}

}  // namespace granflow::schema
