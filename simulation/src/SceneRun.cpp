#include "granflow/simulation/SceneRun.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <exception>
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
  for (std::size_t i = 0; i < e.local_count(); ++i) {  // this rank's particles (ghosts follow them)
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
  cfg.domain.comm = opt.comm;
  cfg.domain.grid = opt.grid;
  int rank = 0, ranks = 1;
  if (opt.comm != MPI_COMM_NULL) MPI_Comm_rank(opt.comm, &rank), MPI_Comm_size(opt.comm, &ranks);
  const bool parallel = ranks > 1;
  const MPI_Comm comm = parallel ? opt.comm : MPI_COMM_NULL;
  const std::int64_t total = opt.steps ? *opt.steps : scene.steps;
  if (total < 0 || total > kMaxSteps)
    throw InputError(scene.path, "steps", fmt::format("{} steps", total),
                     fmt::format("0 to {:g} steps", double(kMaxSteps)));
  if (!(cfg.dt > 0) || !std::isfinite(cfg.dt))
    throw InputError(scene.path, "timestep", fmt::format("{} tau", cfg.dt), "> 0 (tau), finite");
  // The scene was checked to hold a particle with its own length and timestep; with others it must still.
  if (scene.particles.size() == 0 && (!scene.pour || pour_target(*scene.pour, total, cfg.dt) < 1))
    throw InputError(scene.path, "pour.rate",
                     fmt::format("inserts no particle in the {} steps of {} tau asked for", total, cfg.dt),
                     "a run long enough for the pour to insert one, or initial particles");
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
  if (!summary.advice.accurate && opt.warn && rank == 0)
    opt.warn(
        fmt::format("timestep {} tau > t_c/30 = {:.3g} tau: contacts are resolved by fewer than 30 steps; "
                    "recommended {:.3g} tau",
                    cfg.dt, summary.advice.contact_time / 30, summary.advice.recommended_dt));
  if (opt.resume_from.empty()) {  // the impact criterion on the initial velocities (and the pour's)
    Particles moving = scene.particles;
    if (scene.pour) {
      moving.add(-1, 0, 0, 0, scene.pour->dmax);  // the heaviest poured sphere at the pour velocity
      moving.vx.back() = scene.pour->velocity[0], moving.vy.back() = scene.pour->velocity[1];
      moving.vz.back() = scene.pour->velocity[2];
    }
    const ImpactAdvice impact = advise_impact(cfg, moving);
    if (impact.refuse)
      throw InputError(
          scene.path, "particles (velocities)", impact.summary,
          fmt::format("impacts that stay below {:.0f} % of the smaller radius", 100 * kImpactStopFraction));
    if (impact.warn && opt.warn && rank == 0) opt.warn(impact.summary);
  }

  std::optional<schema::CheckpointReader> resume;
  if (!opt.resume_from.empty()) {
    resume.emplace(opt.resume_from);
    if (resume->text("run_scene") != scene.text)
      throw InputError(opt.resume_from, "scene", "the checkpoint was written by another scene text",
                       "the scene file the checkpointed run used, unchanged");
  }
  auto start = [&] {  // the engine's set-up refusals name the scene file
    try {
      return Engine(scene.particles, cfg);
    } catch (const InputError& e) {
      if (e.file() != "initial particles") throw;
      throw InputError(scene.path, "particles: " + e.field(), e.value(), e.allowed());
    }
  };
  Engine engine = resume ? Engine::restore(*resume, cfg) : start();
  auto pass_warnings = [&] {  // the engine's (the same on every rank), printed by rank 0
    for (const auto& w : engine.take_warnings())
      if (opt.warn && rank == 0) opt.warn(w);
  };
  if (!resume && opt.info && rank == 0) opt.info(engine.initial_overlap().summary);
  pass_warnings();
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
  if (scene.output.region) {
    const Box& r = *scene.output.region;
    m.written_region = std::array<double, 6>{r.lo[0], r.lo[1], r.lo[2], r.hi[0], r.hi[1], r.hi[2]};
  }
  schema::WriterOptions wo;
  wo.deflate_level = scene.output.compression;
  wo.comm = comm;
  // Periodic checkpoints promise that a killed run resumes: the trajectory file must survive a kill between
  // checkpoints (WriterOptions::crash_safe, which writes uncompressed).
  wo.crash_safe = !opt.checkpoint_path.empty() && (opt.checkpoint_every > 0 || opt.checkpoint_seconds > 0);
  if (wo.crash_safe && scene.output.compression > 0 && opt.warn && rank == 0 && !resume)
    opt.warn(
        "periodic checkpoints: snapshots are written uncompressed so that a killed run's file stays "
        "valid (output.compression ignored; compress the finished file with h5repack if needed)");
  schema::TrajectoryWriter writer =
      resume ? schema::TrajectoryWriter::resume(
                   output_path, static_cast<std::size_t>(resume->scalar_int("run_frames")), wo)
             : schema::TrajectoryWriter(output_path, m, wo);

  // A failure after a checkpoint (a full disk, an engine error) leaves a run that resumes from it: the
  // crash-safe .partial stays as that checkpoint's flush left it (the caller says so and how to resume).
  struct KeepResumable {
    schema::TrajectoryWriter& writer;
    bool crash_safe;
    const bool& resumable;
    int exceptions = std::uncaught_exceptions();
    ~KeepResumable() {
      if (crash_safe && resumable && std::uncaught_exceptions() > exceptions) writer.abandon_keep_partial();
    }
  };
  bool checkpoint_exists = resume.has_value();
  const KeepResumable keep_resumable{writer, wo.crash_safe, checkpoint_exists};

  using clock = std::chrono::steady_clock;
  const auto t0 = clock::now();
  const std::int64_t first_step = engine.step();
  auto last_report = t0;
  auto progress = [&] {
    Progress p;
    p.step = engine.step();
    p.first_step = first_step;
    p.total_steps = total;
    p.time = engine.time();
    p.wall_seconds = std::chrono::duration<double>(clock::now() - t0).count();
    p.steps_per_second = p.wall_seconds > 0 ? static_cast<double>(p.step - first_step) / p.wall_seconds : 0;
    p.particles = engine.global_count();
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
  // Steps between pour batches, rounded in double (a long interval or a short timestep must not overflow).
  const std::int64_t pour_every =
      scene.pour ? static_cast<std::int64_t>(std::clamp(std::round(scene.pour->interval / cfg.dt), 1.0,
                                                        static_cast<double>(kMaxSteps) + 1))
                 : total + 1;
  if (resume) {  // the run state besides the engine's
    poured = resume->scalar_int("run_poured");
    next_id = resume->scalar_int("run_next_id");
    std::istringstream(resume->text("run_pour_rng")) >> pour_rng;
    Particles all;
    all.id = resume->int64s("run_removed_id");
    all.x = resume->doubles("run_removed_x"), all.y = resume->doubles("run_removed_y");
    all.z = resume->doubles("run_removed_z");
    all.vx = resume->doubles("run_removed_vx"), all.vy = resume->doubles("run_removed_vy");
    all.vz = resume->doubles("run_removed_vz");
    all.wx = resume->doubles("run_removed_wx"), all.wy = resume->doubles("run_removed_wy");
    all.wz = resume->doubles("run_removed_wz");
    all.radius = resume->doubles("run_removed_radius");
    // Removed particles not yet written go back to the rank that removed them (same rank count), else to
    // rank 0: they only fill the next snapshot's removed rows.
    const std::vector<std::int64_t> counts = resume->int64s("run_removed_rank_counts");
    std::size_t first = 0, count = rank == 0 ? all.id.size() : 0;
    if (static_cast<int>(counts.size()) == ranks) {
      first = 0;
      for (int r = 0; r < rank; ++r) first += static_cast<std::size_t>(counts[static_cast<std::size_t>(r)]);
      count = static_cast<std::size_t>(counts[static_cast<std::size_t>(rank)]);
    }
    for (std::size_t k = first; k < first + count && k < all.id.size(); ++k) {
      removed.add(all.id[k], all.x[k], all.y[k], all.z[k], 2 * all.radius[k]);
      const std::size_t i = removed.size() - 1;
      removed.vx[i] = all.vx[k], removed.vy[i] = all.vy[k], removed.vz[i] = all.vz[k];
      removed.wx[i] = all.wx[k], removed.wy[i] = all.wy[k], removed.wz[i] = all.wz[k];
    }
    summary.removed = static_cast<std::size_t>(resume->scalar_int("run_removed_total"));
  }
  const std::size_t removed_at_start = summary.removed;
  std::uint64_t removed_local = 0;  // removed on this rank since the start (or resume)
  // Concatenation of every rank's vector on rank 0.
  auto gather = [&](const std::vector<double>& v) {
    if (!parallel) return v;
    int n = static_cast<int>(v.size());
    std::vector<int> c(static_cast<std::size_t>(ranks)), d(static_cast<std::size_t>(ranks));
    MPI_Gather(&n, 1, MPI_INT, c.data(), 1, MPI_INT, 0, comm);
    int total = 0;
    for (int r = 0; r < ranks; ++r)
      d[static_cast<std::size_t>(r)] = total, total += c[static_cast<std::size_t>(r)];
    std::vector<double> all(rank == 0 ? static_cast<std::size_t>(total) : 0);
    MPI_Gatherv(v.data(), n, MPI_DOUBLE, all.data(), c.data(), d.data(), MPI_DOUBLE, 0, comm);
    return all;
  };
  auto gather_ids = [&](const std::vector<std::int64_t>& v) {
    std::vector<double> b(v.size());
    for (std::size_t k = 0; k < v.size(); ++k) b[k] = static_cast<double>(v[k]);  // ids < 2^53
    std::vector<double> all = gather(b);
    return std::vector<std::int64_t>(all.begin(), all.end());
  };
  // Rank 0's decision, for everyone (wall-clock based choices must agree).
  auto agree = [&](bool mine, MPI_Op op) {
    int v = mine ? 1 : 0;
    if (parallel) MPI_Allreduce(MPI_IN_PLACE, &v, 1, MPI_INT, op, comm);
    return v != 0;
  };
  auto removed_total = [&] {  // collective
    std::uint64_t r = removed_local;
    if (parallel) MPI_Allreduce(MPI_IN_PLACE, &r, 1, MPI_UINT64_T, MPI_SUM, comm);
    return removed_at_start + r;
  };
  auto save_checkpoint = [&] {
    writer.flush();
    // Collective gathers first; then rank 0 writes (the file is renamed into place when complete).
    const std::vector<std::int64_t> removed_id = gather_ids(removed.id);
    const std::vector<std::int64_t> removed_counts =
        gather_ids(std::vector<std::int64_t>{static_cast<std::int64_t>(removed.size())});
    std::vector<std::vector<double>> rv;
    for (const auto* v : {&removed.x, &removed.y, &removed.z, &removed.vx, &removed.vy, &removed.vz,
                          &removed.wx, &removed.wy, &removed.wz, &removed.radius})
      rv.push_back(gather(*v));
    const std::uint64_t removed_sum = removed_total();
    std::optional<schema::CheckpointWriter> ck;
    if (rank == 0) ck.emplace(opt.checkpoint_path, "granflow simulate");
    engine.save(ck ? &*ck : nullptr);
    if (rank != 0) {
      checkpoint_exists = true;
      ++summary.checkpoints;
      return;
    }
    ck->text("run_scene", scene.text);
    ck->scalar("run_frames", static_cast<std::int64_t>(writer.frame_count()));
    ck->scalar("run_poured", poured);
    ck->scalar("run_next_id", next_id);
    std::ostringstream rng;
    rng << pour_rng;
    ck->text("run_pour_rng", rng.str());
    ck->put("run_removed_id", removed_id);
    ck->put("run_removed_rank_counts", removed_counts);
    const char* names[] = {"x", "y", "z", "vx", "vy", "vz", "wx", "wy", "wz", "radius"};
    for (std::size_t k = 0; k < rv.size(); ++k) ck->put(std::string("run_removed_") + names[k], rv[k]);
    ck->scalar("run_removed_total", static_cast<std::int64_t>(removed_sum));
    ck->commit();
    checkpoint_exists = true;
    ++summary.checkpoints;
  };
  // A failure of the engine (a centre through a wall, an impact too deep, an instability) keeps what the run
  // has when it has a checkpoint: the checkpoint and the trajectory so far (OUT.partial, which the checkpoint
  // resumes into), and says so. Without a checkpoint nothing is left behind, as for any failed run.
  std::int64_t checkpoint_step = resume ? engine.step() : -1;
  auto run_engine = [&](std::int64_t chunk) {
    try {
      if (opt.interrupt)
        engine.run(chunk, [&] { return opt.interrupt(engine.step()); });
      else
        engine.run(chunk);
    } catch (const RuntimeFailure& e) {
      if (checkpoint_step < 0)
        throw RuntimeFailure(
            fmt::format("{}. Nothing was kept (no checkpoint was due yet; --checkpoint-every N "
                        "keeps one and the trajectory up to it)",
                        e.what()));
      const std::size_t frames = writer.frame_count();
      try {
        writer.close_keep_partial();
      } catch (const std::exception& w) {
        throw RuntimeFailure(
            fmt::format("{}. The trajectory so far could not be kept: {}", e.what(), w.what()));
      }
      throw RuntimeFailure(fmt::format(
          "{}. Kept {}.partial ({} frames, readable with granflow info --partial) and the checkpoint {} of "
          "step "
          "{}; resuming it with the same scene repeats this failure: change the scene as said and start "
          "again",
          e.what(), output_path, frames,
          opt.resume_from.empty() || summary.checkpoints > 0 ? opt.checkpoint_path : opt.resume_from,
          checkpoint_step));
    }
  };
  double reach = scene.pour ? scene.pour->dmax : 0;  // the largest radius that can reach into the pour region
  for (double r : scene.particles.radius) reach = std::max(reach, r);
  const bool checkpointing = !opt.checkpoint_path.empty();
  auto last_checkpoint = clock::now();
  auto pour = [&] {
    const auto& ps = *scene.pour;
    // In double first: rate * t may exceed any int64 (the cast would be undefined).
    const auto target = static_cast<std::int64_t>(
        std::min(static_cast<double>(ps.count), std::floor(ps.rate * engine.time() + 1e-9)));
    if (target <= poured) return;
    // Only particles reaching into the region can overlap a new one: gathered from every rank, so that every
    // rank draws the same batch (and keeps the part in its own box).
    std::array<double, 3> lo = ps.region.lo, hi = ps.region.hi;
    for (int a = 0; a < 3; ++a)
      lo[static_cast<std::size_t>(a)] -= reach, hi[static_cast<std::size_t>(a)] += reach;
    const Particles near = engine.gather_in_box(lo, hi);
    Particles batch = random_insert(ps.region, static_cast<std::size_t>(target - poured), ps.dmin, ps.dmax,
                                    pour_rng, near, next_id);
    for (std::size_t i = 0; i < batch.size(); ++i)
      batch.vx[i] = ps.velocity[0], batch.vy[i] = ps.velocity[1], batch.vz[i] = ps.velocity[2];
    engine.add_particles(batch);
    poured += static_cast<std::int64_t>(batch.size());
    next_id += static_cast<std::int64_t>(batch.size());
  };
  while (engine.step() < total) {
    // Up to the next snapshot, pour batch, checkpoint, the end, or multiple of 1000 steps (progress during
    // long intervals). Boundaries are absolute step numbers, so a resumed run meets the same ones.
    const std::int64_t s0 = engine.step();
    std::int64_t chunk = std::min({every - s0 % every, total - s0, 1000 - s0 % 1000});
    if (scene.pour && poured < scene.pour->count) chunk = std::min(chunk, pour_every - s0 % pour_every);
    if (checkpointing && opt.checkpoint_every > 0)
      chunk = std::min(chunk, opt.checkpoint_every - s0 % opt.checkpoint_every);
    // SIGINT/SIGTERM are acted on within a step: the run stops between steps and checkpoints there.
    run_engine(chunk);
    pass_warnings();
    const std::int64_t s = engine.step();
    const bool cut_short = s < s0 + chunk;  // interrupted inside the chunk: no scene action at this step
    // Scene actions at scene-defined steps only (not at checkpoints), so a run's physics does not depend on
    // how it was checkpointed or interrupted.
    const bool pour_step = !cut_short && scene.pour && poured < scene.pour->count && s % pour_every == 0;
    const bool scene_step = !cut_short && (s % every == 0 || s % 1000 == 0 || s == total || pour_step);
    if (pour_step) pour(), pass_warnings();
    if (scene.removal_below_x && scene_step) {
      Particles gone = engine.remove_below_x(*scene.removal_below_x);
      for (std::size_t i = 0; i < gone.size(); ++i) {
        removed.add(gone.id[i], gone.x[i], gone.y[i], gone.z[i], 2 * gone.radius[i]);
        const std::size_t k = removed.size() - 1;
        removed.vx[k] = gone.vx[i], removed.vy[k] = gone.vy[i], removed.vz[k] = gone.vz[i];
        removed.wx[k] = gone.wx[i], removed.wy[k] = gone.wy[i], removed.wz[k] = gone.wz[i];
      }
      removed_local += gone.size();
    }
    bool at_rest = false;
    if (scene.stop_below_ke && !cut_short && engine.step() % 1000 == 0 &&
        !(scene.pour && poured < scene.pour->count)) {
      const auto en = engine.energies();
      const double n = static_cast<double>(std::max<std::size_t>(engine.global_count(), 1));
      at_rest = (en.translational + en.rotational) / n < *scene.stop_below_ke;
    }
    if (!cut_short && (engine.step() % every == 0 || engine.step() == total || at_rest)) {
      schema::Frame f = snapshot(engine, scene.output);
      append_removed(f, removed, scene.output);  // their last state, flagged removed
      removed = Particles();
      writer.append_frame(f);
    }
    if (at_rest) {
      summary.stopped_at_rest = true;
      break;
    }
    const bool clock_due = agree(
        rank == 0 && opt.checkpoint_seconds > 0 &&
            std::chrono::duration<double>(clock::now() - last_checkpoint).count() >= opt.checkpoint_seconds,
        MPI_MAX);
    if (checkpointing && engine.step() < total &&
        ((opt.checkpoint_every > 0 && engine.step() % opt.checkpoint_every == 0) || clock_due)) {
      save_checkpoint();
      checkpoint_step = engine.step();
      last_checkpoint = clock::now();
    }
    const bool stop = agree(opt.interrupt && engine.step() < total && opt.interrupt(engine.step()), MPI_MAX);
    if (stop) {
      if (checkpointing && !(opt.checkpoint_every > 0 && engine.step() % opt.checkpoint_every == 0))
        save_checkpoint();
      writer.close_keep_partial();
      summary.interrupted = true;
      summary.removed = removed_total();
      summary.ranks = ranks;
      summary.rebalances = engine.rebalances();
      summary.last = progress();
      summary.frames = writer.frame_count();
      summary.neighbor_rebuilds = engine.neighbor_rebuilds();
      summary.poured = static_cast<std::size_t>(poured);
      return summary;
    }
    if (agree(rank == 0 && opt.progress &&
                  std::chrono::duration<double>(clock::now() - last_report).count() >=
                      opt.progress_interval_seconds,
              MPI_MAX)) {
      last_report = clock::now();
      const Progress pr = progress();  // collective
      if (rank == 0 && opt.progress) opt.progress(pr);
    }
  }
  writer.finish();
  summary.removed = removed_total();
  summary.ranks = ranks;
  summary.rebalances = engine.rebalances();
  summary.timings = engine.timings();
  summary.slowest_rank_forces = summary.timings.forces;
  if (parallel) MPI_Allreduce(MPI_IN_PLACE, &summary.slowest_rank_forces, 1, MPI_DOUBLE, MPI_MAX, comm);
  summary.last = progress();
  summary.frames = writer.frame_count();
  summary.neighbor_rebuilds = engine.neighbor_rebuilds();
  summary.poured = static_cast<std::size_t>(poured);
  return summary;
}

}  // namespace granflow::simulation
