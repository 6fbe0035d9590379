#include "granflow/simulation/Convergence.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>

#include "granflow/schema/Error.hpp"
#include "granflow/schema/TrajectoryReader.hpp"
#include "granflow/simulation/SceneRun.hpp"

namespace granflow::simulation {

std::vector<ConvergenceRow> convergence_study(const Scene& scene, std::vector<double> dts,
                                              const std::string& scratch) {
  if (dts.size() < 2)
    throw InputError(scene.path, "--convergence", fmt::format("{} timesteps", dts.size()), "at least two");
  for (double dt : dts)
    if (!(dt > 0)) throw InputError(scene.path, "--convergence", fmt::format("{}", dt), "timesteps > 0");
  std::sort(dts.begin(), dts.end(), std::greater<>());  // coarse to fine; the last is the reference
  const double duration = static_cast<double>(scene.steps) * scene.engine.dt;
  struct Final {
    std::map<std::int64_t, std::array<double, 6>> state;  // position, velocity
    double ke = 0;
  };
  std::vector<Final> finals;
  std::vector<ConvergenceRow> rows;
  for (double dt : dts) {
    Scene s = scene;
    s.output.fields.velocity = true;
    s.output.fields.diameter = true;
    s.output.region.reset();
    RunOptions o;
    o.dt = dt;
    o.steps = std::llround(duration / dt);
    s.output.every = std::max<std::int64_t>(*o.steps, 1);
    const std::string path =
        (std::filesystem::path(scratch) / fmt::format("convergence-dt{}.h5", dt)).string();
    const RunSummary sum = run_scene(s, path, o);
    schema::TrajectoryReader r(path);
    schema::Frame f = r.read_frame(r.frame_count() - 1);
    Final fin;
    for (std::size_t i = 0; i < f.size(); ++i) {
      if (!f.flags.empty() && (f.flags[i] & schema::kRemoved)) continue;
      fin.state[f.id[i]] = {f.position[3 * i], f.position[3 * i + 1], f.position[3 * i + 2],
                            f.velocity[3 * i], f.velocity[3 * i + 1], f.velocity[3 * i + 2]};
      const double d = f.diameter[i], m = 3.14159265358979323846 / 6 * d * d * d;
      fin.ke += 0.5 * m *
                (f.velocity[3 * i] * f.velocity[3 * i] + f.velocity[3 * i + 1] * f.velocity[3 * i + 1] +
                 f.velocity[3 * i + 2] * f.velocity[3 * i + 2]);
    }
    std::filesystem::remove(path);
    ConvergenceRow row;
    row.dt = dt;
    row.steps = sum.last.step;
    row.wall_seconds = sum.last.wall_seconds;
    row.particle_steps_per_second = sum.last.particle_steps_per_second;
    row.kinetic_energy = fin.ke;
    row.particles = fin.state.size();
    rows.push_back(row);
    finals.push_back(std::move(fin));
  }
  const Final& ref = finals.back();
  for (std::size_t k = 0; k < rows.size(); ++k) {
    double sum2 = 0, worst = 0;
    std::size_t n = 0;
    for (const auto& [id, st] : finals[k].state) {
      auto it = ref.state.find(id);
      if (it == ref.state.end()) continue;
      const double d2 = (st[0] - it->second[0]) * (st[0] - it->second[0]) +
                        (st[1] - it->second[1]) * (st[1] - it->second[1]) +
                        (st[2] - it->second[2]) * (st[2] - it->second[2]);
      sum2 += d2, worst = std::max(worst, std::sqrt(d2)), ++n;
    }
    rows[k].rms_position_error = n ? std::sqrt(sum2 / static_cast<double>(n)) : 0;
    rows[k].max_position_error = worst;
    rows[k].kinetic_energy_error = ref.ke > 0 ? (rows[k].kinetic_energy - ref.ke) / ref.ke : 0;
  }
  return rows;
}

std::string convergence_table(const std::vector<ConvergenceRow>& rows) {
  std::string s = fmt::format("{:>10} {:>9} {:>9} {:>12} {:>12} {:>12} {:>12} {:>9}\n", "dt (tau)", "steps",
                              "wall (s)", "p-steps/s", "rms dx (d)", "max dx (d)", "KE rel err", "particles");
  for (const auto& r : rows)
    s += fmt::format("{:>10.3g} {:>9} {:>9.2f} {:>12.3g} {:>12.3g} {:>12.3g} {:>12.3g} {:>9}\n", r.dt,
                     r.steps, r.wall_seconds, r.particle_steps_per_second, r.rms_position_error,
                     r.max_position_error, r.kinetic_energy_error, r.particles);
  s += "errors against the finest dt (last row); same simulated time for every row\n";
  return s;
}

}  // namespace granflow::simulation
