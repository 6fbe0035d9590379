// Reads LAMMPS text dump files (`dump ID group custom N file id x y z ...`) into schema frames, so LAMMPS
// users can run granflow's statistics on their runs. Axes are taken as granflow's: x vertical (gravity along
// -x), y across from the rough wall, z along it (docs/architecture.md); remap in LAMMPS if your run differs.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "granflow/schema/Trajectory.hpp"

namespace granflow::schema {

struct LammpsDumpOptions {
  // Time per LAMMPS timestep in tau. Needed unless every frame carries "ITEM: TIME" (dump_modify time yes).
  std::optional<double> dt_tau;
  double length_per_d = 1.0;  // LAMMPS length units per particle diameter d (lj units with d = 1: 1)
  double time_per_tau = 1.0;  // LAMMPS time units per tau = sqrt(d/g) (lj units, g = 1, d = 1: 1)
  // Atom types that are frozen (the rough wall, held by LAMMPS `fix freeze`): their rows get the frozen flag
  // (schema bit 0), as granflow's own runs mark them. Needs a `type` column. Empty: no flags field.
  std::vector<long long> frozen_types;
};

// What a dump holds, decided from its first frame's ITEM: ATOMS header.
struct LammpsDumpColumns {
  std::string position_kind;  // "x y z" (wrapped), "xu yu zu" (unwrapped) or "xs ys zs" (scaled)
  bool velocity = false, angular_velocity = false, radius = false, diameter = false, frozen_from_type = false;
  std::vector<std::string> ignored;  // columns present but not imported (type, mass, forces, ...)
};

// Reads every frame of the given dump files, in order (files, then frames within a file). Frames are sorted
// by id. Throws InputError naming the file, the line and what is allowed for malformed or truncated dumps,
// missing columns, mismatched atom counts, non-increasing timesteps across files.
std::vector<Frame> read_lammps_dumps(const std::vector<std::string>& files, const LammpsDumpOptions& options,
                                     Fields& fields, LammpsDumpColumns& columns);

}  // namespace granflow::schema
