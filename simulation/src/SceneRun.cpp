#include "granflow/simulation/SceneRun.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <optional>
#include <random>
#include <sstream>

#include "granflow/schema/Checkpoint.hpp"
#include "granflow/schema/Error.hpp"
#include "granflow/schema/TrajectoryWriter.hpp"
#include "granflow/simulation/Packing.hpp"

namespace granflow::simulation {

namespace {

schema::Frame snapshot(const Engine& e, const OutputSpec& out) {
  const Particles& p = e.particles();
  schema::Frame f;
  f.time = e.time();
  f.index = e.step();
  for (std::size_t i = 0; i < p.size(); ++i) {
    if (out.region && !out.region->contains(p.x[i], p.y[i], p.z[i])) continue;
    f.id.push_back(p.id[i]);
    f.position.insert(f.position.end(), {p.x[i], p.y[i], p.z[i]});
    if (out.fields.velocity) f.velocity.insert(f.velocity.end(), {p.vx[i], p.vy[i], p.vz[i]});
    if (out.fields.angular_velocity)
      f.angular_velocity.insert(f.angular_velocity.end(), {p.wx[i], p.wy[i], p.wz[i]});
    if (out.fields.diameter) f.diameter.push_back(2 * p.radius[i]);
    if (out.fields.flags) f.flags.push_back(p.frozen[i] ? schema::kFrozen : 0);
  }
  return f;
}

// Rows for particles removed since the last snapshot: their last state with the removed flag (always
// recorded, whatever the output region, so a reader sees where every particle left).
void append_removed(schema::Frame& f, const Particles& gone, const OutputSpec& out) {
  for (std::size_t i = 0; i < gone.size(); ++i) {
    f.id.push_back(gone.id[i]);
    f.position.insert(f.position.end(), {gone.x[i], gone.y[i], gone.z[i]});
    if (out.fields.velocity) f.velocity.insert(f.velocity.end(), {gone.vx[i], gone.vy[i], gone.vz[i]});
    if (out.fields.angular_velocity)
      f.angular_velocity.insert(f.angular_velocity.end(), {gone.wx[i], gone.wy[i], gone.wz[i]});
    if (out.fields.diameter) f.diameter.push_back(2 * gone.radius[i]);
    if (out.fields.flags) f.flags.push_back(schema::kRemoved);
  }
}

}  // namespace

RunSummary run_scene(const Scene& scene, const std::string& output_path, const RunOptions& opt) {
  EngineConfig cfg = scene.engine;
  if (opt.dt) cfg.dt = *opt.dt;
  const std::int64_t total = opt.steps ? *opt.steps : scene.steps;
  RunSummary summary;
  {  // the stiffest contact includes the smallest particle still to be poured
    Particles all = scene.particles;
    if (scene.pour) all.add(0, 0, 0, 0, scene.pour->dmin);
    summary.advice = advise_timestep(cfg, all);
  }
  if (!summary.advice.stable)
    throw InputError(
        scene.path, "timestep",
        fmt::format("{} tau is unstable (omega dt = {:.3g})", cfg.dt, summary.advice.omega_dt),
        fmt::format("dt well below t_c/pi = {:.3g} tau for this contact law; recommended {:.3g} tau",
                    summary.advice.contact_time / 3.14159, summary.advice.recommended_dt));
  if (!summary.advice.accurate && opt.warn)
    opt.warn(
        fmt::format("timestep {} tau > t_c/30 = {:.3g} tau: contacts are resolved by fewer than 30 steps; "
                    "recommended {:.3g} tau",
                    cfg.dt, summary.advice.contact_time / 30, summary.advice.recommended_dt));

  std::optional<schema::CheckpointReader> resume;
  if (!opt.resume_from.empty()) {
    resume.emplace(opt.resume_from);
    if (resume->text("run_scene") != scene.text)
      throw InputError(opt.resume_from, "scene", "the checkpoint was written by another scene text",
                       "the scene file the checkpointed run used, unchanged");
  }
  Engine engine = resume ? Engine::restore(*resume, cfg) : Engine(scene.particles, cfg);
  schema::Metadata m;
  m.source = schema::Source::Simulation;
  m.axes = schema::Axes::XYZ;
  m.fields = scene.output.fields;
  m.d_metres = scene.d_metres;
  m.tau_seconds = std::sqrt(scene.d_metres / 9.81);  // tau = sqrt(d/g)
  m.producer = "granflow simulate";
  m.configuration = scene.text;
  m.configuration_format = "yaml";
  m.inputs = {scene.path};
  schema::WriterOptions wo;
  wo.deflate_level = scene.output.compression;
  schema::TrajectoryWriter writer =
      resume ? schema::TrajectoryWriter::resume(
                   output_path, static_cast<std::size_t>(resume->scalar_int("run_frames")), wo)
             : schema::TrajectoryWriter(output_path, m, wo);

  using clock = std::chrono::steady_clock;
  const auto t0 = clock::now();
  auto last_report = t0;
  auto progress = [&] {
    Progress p;
    p.step = engine.step();
    p.total_steps = total;
    p.time = engine.time();
    p.wall_seconds = std::chrono::duration<double>(clock::now() - t0).count();
    p.steps_per_second = p.wall_seconds > 0 ? static_cast<double>(p.step) / p.wall_seconds : 0;
    p.particles = engine.particles().size();
    p.particle_steps_per_second = p.steps_per_second * static_cast<double>(p.particles);
    p.eta_seconds = p.steps_per_second > 0 ? static_cast<double>(total - p.step) / p.steps_per_second : 0;
    p.contacts = engine.contact_count();
    return p;
  };
  if (!resume) writer.append_frame(snapshot(engine, scene.output));
  Particles removed;  // since the last snapshot
  const std::int64_t every = scene.output.every;
  // Pouring state.
  std::mt19937_64 pour_rng(scene.seed + 0x9e3779b97f4a7c15ULL);
  std::int64_t poured = 0, next_id = 1;
  for (std::int64_t id : scene.particles.id) next_id = std::max(next_id, id + 1);
  const std::int64_t pour_every =
      scene.pour ? std::max<std::int64_t>(1, std::llround(scene.pour->interval / cfg.dt)) : total + 1;
  if (resume) {  // the run state besides the engine's
    poured = resume->scalar_int("run_poured");
    next_id = resume->scalar_int("run_next_id");
    std::istringstream(resume->text("run_pour_rng")) >> pour_rng;
    removed.id = resume->int64s("run_removed_id");
    removed.x = resume->doubles("run_removed_x"), removed.y = resume->doubles("run_removed_y");
    removed.z = resume->doubles("run_removed_z");
    removed.vx = resume->doubles("run_removed_vx"), removed.vy = resume->doubles("run_removed_vy");
    removed.vz = resume->doubles("run_removed_vz");
    removed.wx = resume->doubles("run_removed_wx"), removed.wy = resume->doubles("run_removed_wy");
    removed.wz = resume->doubles("run_removed_wz");
    removed.radius = resume->doubles("run_removed_radius");
    summary.removed = static_cast<std::size_t>(resume->scalar_int("run_removed_total"));
  }
  auto save_checkpoint = [&] {
    writer.flush();
    schema::CheckpointWriter ck(opt.checkpoint_path, "granflow simulate");
    engine.save(ck);
    ck.text("run_scene", scene.text);
    ck.scalar("run_frames", static_cast<std::int64_t>(writer.frame_count()));
    ck.scalar("run_poured", poured);
    ck.scalar("run_next_id", next_id);
    std::ostringstream rng;
    rng << pour_rng;
    ck.text("run_pour_rng", rng.str());
    ck.put("run_removed_id", removed.id);
    ck.put("run_removed_x", removed.x), ck.put("run_removed_y", removed.y),
        ck.put("run_removed_z", removed.z);
    ck.put("run_removed_vx", removed.vx), ck.put("run_removed_vy", removed.vy),
        ck.put("run_removed_vz", removed.vz);
    ck.put("run_removed_wx", removed.wx), ck.put("run_removed_wy", removed.wy),
        ck.put("run_removed_wz", removed.wz);
    ck.put("run_removed_radius", removed.radius);
    ck.scalar("run_removed_total", static_cast<std::int64_t>(summary.removed));
    ck.commit();
    ++summary.checkpoints;
  };
  const bool checkpointing = !opt.checkpoint_path.empty();
  auto last_checkpoint = clock::now();
  auto pour = [&] {
    const auto& ps = *scene.pour;
    const auto target = std::min<std::int64_t>(
        ps.count, static_cast<std::int64_t>(std::floor(ps.rate * engine.time() + 1e-9)));
    if (target <= poured) return;
    Particles batch = random_insert(ps.region, static_cast<std::size_t>(target - poured), ps.dmin, ps.dmax,
                                    pour_rng, engine.particles(), next_id);
    for (std::size_t i = 0; i < batch.size(); ++i)
      batch.vx[i] = ps.velocity[0], batch.vy[i] = ps.velocity[1], batch.vz[i] = ps.velocity[2];
    engine.add_particles(batch);
    poured += static_cast<std::int64_t>(batch.size());
    next_id += static_cast<std::int64_t>(batch.size());
  };
  while (engine.step() < total) {
    // Up to the next snapshot, pour batch, the end, or 1000 steps (progress during long intervals).
    std::int64_t chunk = std::min({every - engine.step() % every, total - engine.step(), std::int64_t{1000}});
    if (scene.pour && poured < scene.pour->count)
      chunk = std::min(chunk, pour_every - engine.step() % pour_every);
    if (checkpointing && opt.checkpoint_every > 0)
      chunk = std::min(chunk, opt.checkpoint_every - engine.step() % opt.checkpoint_every);
    engine.run(chunk);
    if (scene.pour && poured < scene.pour->count && engine.step() % pour_every == 0) pour();
    if (scene.removal_below_x) {
      Particles gone = engine.remove_below_x(*scene.removal_below_x);
      for (std::size_t i = 0; i < gone.size(); ++i) {
        removed.add(gone.id[i], gone.x[i], gone.y[i], gone.z[i], 2 * gone.radius[i]);
        const std::size_t k = removed.size() - 1;
        removed.vx[k] = gone.vx[i], removed.vy[k] = gone.vy[i], removed.vz[k] = gone.vz[i];
        removed.wx[k] = gone.wx[i], removed.wy[k] = gone.wy[i], removed.wz[k] = gone.wz[i];
      }
      summary.removed += gone.size();
    }
    bool at_rest = false;
    if (scene.stop_below_ke && engine.step() % 1000 == 0 && !(scene.pour && poured < scene.pour->count)) {
      const auto en = engine.energies();
      const double n = static_cast<double>(std::max<std::size_t>(engine.particles().size(), 1));
      at_rest = (en.translational + en.rotational) / n < *scene.stop_below_ke;
    }
    if (engine.step() % every == 0 || engine.step() == total || at_rest) {
      schema::Frame f = snapshot(engine, scene.output);
      append_removed(f, removed, scene.output);  // their last state, flagged removed
      removed = Particles();
      writer.append_frame(f);
    }
    if (at_rest) {
      summary.stopped_at_rest = true;
      break;
    }
    if (checkpointing && engine.step() < total &&
        ((opt.checkpoint_every > 0 && engine.step() % opt.checkpoint_every == 0) ||
         (opt.checkpoint_seconds > 0 &&
          std::chrono::duration<double>(clock::now() - last_checkpoint).count() >= opt.checkpoint_seconds))) {
      save_checkpoint();
      last_checkpoint = clock::now();
    }
    if (opt.interrupt && engine.step() < total && opt.interrupt(engine.step())) {
      if (checkpointing && !(opt.checkpoint_every > 0 && engine.step() % opt.checkpoint_every == 0))
        save_checkpoint();
      writer.close_keep_partial();
      summary.interrupted = true;
      summary.last = progress();
      summary.frames = writer.frame_count();
      summary.neighbor_rebuilds = engine.neighbor_rebuilds();
      summary.poured = static_cast<std::size_t>(poured);
      return summary;
    }
    if (opt.progress &&
        std::chrono::duration<double>(clock::now() - last_report).count() >= opt.progress_interval_seconds) {
      last_report = clock::now();
      opt.progress(progress());
    }
  }
  writer.finish();
  summary.last = progress();
  summary.frames = writer.frame_count();
  summary.neighbor_rebuilds = engine.neighbor_rebuilds();
  summary.poured = static_cast<std::size_t>(poured);
  return summary;
}

}  // namespace granflow::simulation
