// Error against run time: rerun a scene at several timesteps over the same simulated time and compare each
// final state with the finest run's (the reference). Observables: RMS and maximum particle-position
// difference (d), relative difference of the final kinetic energy, and the number of particles present at the
// end. Long dense runs are chaotic: position differences then grow with time whatever the timestep; the table
// shows it rather than hides it.
#pragma once

#include <string>
#include <vector>

#include "granflow/simulation/Scene.hpp"

namespace granflow::simulation {

struct ConvergenceRow {
  double dt = 0;
  std::int64_t steps = 0;
  double wall_seconds = 0;
  double particle_steps_per_second = 0;
  double rms_position_error = 0;    // d, against the finest dt (0 for the finest itself)
  double max_position_error = 0;    // d
  double kinetic_energy = 0;        // m g d at the end
  double kinetic_energy_error = 0;  // relative, against the finest
  std::size_t particles = 0;        // at the end
};

// `scratch_dir` holds the runs' trajectory files while the study runs (removed afterwards).
std::vector<ConvergenceRow> convergence_study(const Scene& scene, std::vector<double> dts,
                                              const std::string& scratch_dir);

std::string convergence_table(const std::vector<ConvergenceRow>& rows);

}  // namespace granflow::simulation
