// The DEM engine (Engine.hpp) as a composition of its parts (engine/): the State of the particles, the Domain
// over MPI ranks, the NeighborList with the contact histories, the force kernels (engine/Forces.cpp), the
// Integrator, the Safeguards and the Diagnostics. This file only sequences them: a step, a rebuild, adding
// and removing particles, and the accessors. The checkpoint is in EngineCheckpoint.cpp.
#include "granflow/simulation/Engine.hpp"

#include <algorithm>
#include <cmath>
#include <unordered_set>

#include "engine/Diagnostics.hpp"
#include "engine/EngineImpl.hpp"
#include "engine/Forces.hpp"
#include "engine/Integrator.hpp"
#include "engine/Safeguards.hpp"
#include "granflow/schema/Error.hpp"
#include "granflow/simulation/contact/ContactTable.hpp"

namespace granflow::simulation {

using engine::Histories;

void Engine::Impl::rebuild_with(Histories h) {
  ++rebuilds;
  dirty = false;
  s.strip_ghosts();
  if (domain.parallel()) {
    if (c.domain.balance_every > 0 && rebuilds % static_cast<std::size_t>(c.domain.balance_every) == 0)
      domain.maybe_balance(s, c.domain.balance_threshold);
    domain.migrate(s, h, hw);
  }
  if (c.reorder_every > 0 && rebuilds % static_cast<std::size_t>(c.reorder_every) == 1 && rebuilds > 1) {
    if (s.nlocal > 0) {
      engine::keep_particles(s, h, engine::cell_order(s, c.skin), hw);
      ++reorders;
    }
  }
  if (domain.parallel()) domain.exchange_ghosts(s, 2 * rmax + c.skin);
  list.build(s, h, c.skin, hw, c.neighbor_list == EngineConfig::NeighborListKind::Full, newton());
  bodies.build(s, c, h, c.skin, hw);
  list.set_reference(s, c.skin);
  bodies_clear = engine::bodies_clear(s, list, c);
}

void Engine::Impl::compute_forces(bool update_history) {
  contacts2 = engine::compute_forces(c, s, list, bodies, domain, update_history);
}

void Engine::Impl::check_overlaps(const std::unordered_set<std::int64_t>* only, const char* source) {
  const OverlapReport r = engine::check_overlaps(s, list, c, domain, only, source, warnings);
  if (!only) overlap0 = r;
}

Engine::Engine(Particles particles, EngineConfig config) : impl_(std::make_unique<Impl>()) {
  auto& I = *impl_;
  I.c = std::move(config);
  engine::validate_config(I.c);
  engine::validate_particles(particles, I.c, "initial particles");
  engine::zero_frozen(particles);
  I.hw = contact_history_width(I.c);  // the contact table: mu > 0 and k_t > 0 for the paper's laws
  I.domain.setup(I.c.domain);
  const bool unit = engine::unit_density_masses(particles);  // over every particle: the same on every rank
  I.s.adopt(std::move(particles), unit);
  I.s.nlocal = I.s.p.size();
  for (double r : I.s.p.radius) I.rmax = std::max(I.rmax, r);  // every rank has every particle here
  if (I.domain.parallel()) {  // everyone has everything: cut at the quantiles, keep ours (in the given order)
    I.domain.balance_cuts(I.s, true);
    std::vector<std::uint32_t> mine;
    for (std::size_t i = 0; i < I.s.p.size(); ++i)
      if (I.domain.owner_of(I.s.p.x[i], I.s.p.y[i], I.s.p.z[i]) == I.domain.rank)
        mine.push_back(static_cast<std::uint32_t>(i));
    I.s.permute(mine);
    I.s.nlocal = mine.size();
  }
  I.rebuild_with(Histories::none(I.s.nlocal));  // so that energies() sees the initial contacts
  I.check_overlaps(nullptr, "initial particles");
}

Engine::~Engine() = default;
Engine::Engine(Engine&&) noexcept = default;
Engine& Engine::operator=(Engine&&) noexcept = default;

// The engine keeps no masses and frozen flags (State.hpp): the view materialises them until the particles
// next change (a run, adding, removing), for output and tests; a const engine's view is built in place.
const Particles& Engine::particles() const {
  return impl_->s.public_view();
}
Particles& Engine::mutable_particles() {
  if (impl_->domain.parallel())
    throw RuntimeFailure(
        "Engine::mutable_particles() is for serial set-up; on several ranks use add_particles");
  impl_->s.public_view();
  impl_->s.edited = true;  // masses and frozen flags are taken back at the next run, add or removal
  return impl_->s.p;
}
void Engine::invalidate() {
  impl_->dirty = true;
  impl_->bodies_clear = false;  // particles may have been moved by hand
}
const EngineConfig& Engine::config() const {
  return impl_->c;
}
double Engine::time() const {
  return impl_->t;
}
std::int64_t Engine::step() const {
  return impl_->steps;
}
std::size_t Engine::local_count() const {
  return impl_->s.nlocal;
}
std::size_t Engine::global_count() const {
  const auto& I = *impl_;
  if (!I.domain.parallel()) return I.s.nlocal;
  std::uint64_t n = I.s.nlocal;
  MPI_Allreduce(MPI_IN_PLACE, &n, 1, MPI_UINT64_T, MPI_SUM, I.domain.comm);
  return n;
}
std::size_t Engine::contact_count() const {
  const auto& I = *impl_;
  std::uint64_t n = I.contacts2;
  if (I.domain.parallel()) MPI_Allreduce(MPI_IN_PLACE, &n, 1, MPI_UINT64_T, MPI_SUM, I.domain.comm);
  return n / 2;
}
std::size_t Engine::neighbor_rebuilds() const {
  return impl_->rebuilds;
}
std::size_t Engine::reorders() const {
  return impl_->reorders;
}
int Engine::rank() const {
  return impl_->domain.rank;
}
int Engine::ranks() const {
  return impl_->domain.size;
}
const EngineTimings& Engine::timings() const {
  return impl_->timings;
}
const OverlapReport& Engine::initial_overlap() const {
  return impl_->overlap0;
}
std::vector<std::string> Engine::take_warnings() {
  std::vector<std::string> w;
  w.swap(impl_->warnings);
  return w;
}
std::size_t Engine::rebalances() const {
  return impl_->domain.rebalances;
}
std::array<std::vector<double>, 3> Engine::cuts() const {
  return impl_->domain.cuts;
}

std::size_t Engine::memory_bytes() const {
  const auto& I = *impl_;
  return I.s.bytes() + I.list.bytes() + I.bodies.bytes() + I.domain.bytes();
}

Energies Engine::energies() const {
  const auto& I = *impl_;
  return engine::energies(I.s, I.list, I.bodies, I.c, I.domain);
}

void Engine::run(std::int64_t n) {
  run(n, {});
}

int Engine::Impl::step_flags(const engine::Drift& drift, const std::function<bool()>& stop,
                             std::string& error) {
  const double vmax = std::sqrt(drift.worst_s2) / c.dt;
  error = engine::check_drift(s, c, drift, bodies_clear, steps + 1);
  return (error.empty() ? 0 : 2) | ((dirty || list.needs_rebuild(s, drift.worst_s2)) ? 1 : 0) |
         (stop && stop() ? 4 : 0) | (engine::impact_due(list, c, vmax) ? 8 : 0);
}

// A step: drift, the step's flags (rebuild, error, stop, impact check) computed after it, agreed on by every
// rank, rebuild (or ghost forwarding), forces, kick. Several ranks reduce the flags with a non-blocking
// MPI_Iallreduce started right after the drift and completed after the ghost forwarding, which needs the
// drift's positions and runs whatever the flags say: the reduction's latency runs behind the point-to-point
// messages (on a rebuild step the forwarded ghosts are replaced by the rebuild's exchange, a wasted message
// to each partner on a rare step). Every rank waits each step for every rank's flags of that step (a global
// dependency, as LAMMPS's `neigh_modify check yes`, which blocks). Rebuild steps, failures (every rank throws
// the first failing rank's message) and the step a stop request ends the run at are those of one rank.
void Engine::run(std::int64_t n, const std::function<bool()>& stop) {
  auto& I = *impl_;
  if (I.dirty &&
      !I.domain.parallel())  // mutable_particles() may have moved particles: the set-up rules again
    engine::validate_particles(I.s.public_view(), I.c, "particles (after mutable_particles)");
  const bool edited = I.s.edited;
  I.s.take_edits();  // masses and frozen flags changed by hand (with or without invalidate()); the view dropped
  if (I.dirty || edited) I.s.zero_frozen();  // velocities or frozen flags may have been changed by hand
  if (!I.set_up) {
    if (I.dirty) I.rebuild();
    I.compute_forces(false);
    I.set_up = true;
  }
  auto& T = I.timings;
  const bool parallel = I.domain.parallel();
  std::string error;  // this rank's message for the step
  for (std::int64_t s = 0; s < n; ++s) {
    engine::PhaseClock clock;
    const engine::Drift drift = engine::initial_integrate(I.s, I.c.dt);
    int flags = I.step_flags(drift, stop, error);
    T.integrate += clock.lap();
    if (parallel) {
      MPI_Request pending = MPI_REQUEST_NULL;
      MPI_Iallreduce(MPI_IN_PLACE, &flags, 1, MPI_INT, MPI_BOR, I.domain.comm, &pending);
      I.domain.forward_ghosts(I.s);
      MPI_Wait(&pending, MPI_STATUS_IGNORE);
      T.communicate += clock.lap();
    }
    if (flags & 2) I.domain.fail_collectively(error);
    if (flags & 1) {
      I.rebuild();  // migration and ghost exchange included
      T.neighbor += clock.lap();
    }
    I.compute_forces(true);
    if (flags & 8)  // a fast particle somewhere: the actual contacts (collective)
      engine::impact_check(I.s, I.list, I.c, I.domain, I.steps + 1, I.warnings, I.impact_warned);
    T.forces += clock.lap();
    engine::final_integrate(I.s, I.c);
    ++I.steps;
    I.t = static_cast<double>(I.steps) * I.c.dt;
    T.integrate += clock.lap();
    if (flags & 4) break;
  }
}

Particles Engine::remove_below_x(double plane) {
  auto& I = *impl_;
  I.s.take_edits();
  auto& p = I.s.p;
  Particles gone;
  std::vector<std::uint32_t> keep;
  for (std::size_t i = 0; i < I.s.nlocal; ++i) {
    if (p.x[i] < plane)
      I.s.append_to(gone, i);
    else
      keep.push_back(static_cast<std::uint32_t>(i));
  }
  // Whether any rank removed a particle, and the largest radius left: one reduction.
  double any_rmax[2] = {gone.size() > 0 ? 1.0 : 0.0, 0.0};
  for (std::uint32_t i : keep) any_rmax[1] = std::max(any_rmax[1], p.radius[i]);
  if (I.domain.parallel()) MPI_Allreduce(MPI_IN_PLACE, any_rmax, 2, MPI_DOUBLE, MPI_MAX, I.domain.comm);
  if (any_rmax[0] == 0) return gone;
  I.rmax = any_rmax[1];
  Histories h = I.collect_histories();
  I.s.strip_ghosts();
  if (keep.size() != I.s.nlocal) engine::keep_particles(I.s, h, keep, I.hw);
  I.rebuild_with(std::move(h));  // indices changed: rebuild now, carrying the histories over by id
  return gone;
}

void Engine::add_particles(const Particles& more) {
  auto& I = *impl_;
  if (more.size() == 0) return;
  engine::validate_particles(more, I.c, "added particles");
  for (double r : more.radius) I.rmax = std::max(I.rmax, r);  // every rank passes the same particles
  I.s.take_edits();
  // over all of `more`, which every rank passes: the same on every rank
  I.s.unit_density = I.s.unit_density && engine::unit_density_masses(more);
  Histories h = I.collect_histories();
  I.s.strip_ghosts();
  auto& p = I.s.p;
  std::size_t added = 0;
  for (std::size_t k = 0; k < more.size(); ++k) {
    if (I.domain.parallel() && I.domain.owner_of(more.x[k], more.y[k], more.z[k]) != I.domain.rank) continue;
    I.s.append(more, k);
    const std::size_t i = p.size() - 1;
    p.fx[i] = p.fy[i] = p.fz[i] = p.tx[i] = p.ty[i] = p.tz[i] = 0;
    ++added;
  }
  I.s.zero_frozen(I.s.nlocal);
  I.s.nlocal = p.size();
  h.add_empty(added);
  I.rebuild_with(std::move(h));
  const std::unordered_set<std::int64_t> ids(more.id.begin(), more.id.end());
  I.check_overlaps(&ids, "added particles");
  if (I.set_up) I.compute_forces(false);  // forces on the new particles before the next half kick
}

Particles Engine::gather_in_box(const std::array<double, 3>& lo, const std::array<double, 3>& hi) const {
  const auto& I = *impl_;
  const auto& p = I.s.p;
  std::vector<double> mine;
  for (std::size_t i = 0; i < I.s.nlocal; ++i)
    if (p.x[i] >= lo[0] && p.x[i] <= hi[0] && p.y[i] >= lo[1] && p.y[i] <= hi[1] && p.z[i] >= lo[2] &&
        p.z[i] <= hi[2])
      mine.insert(mine.end(), {engine::pack_id(p.id[i]), p.x[i], p.y[i], p.z[i], p.radius[i]});
  std::vector<double> all;
  if (I.domain.parallel()) {
    const auto S = static_cast<std::size_t>(I.domain.size);
    int n = static_cast<int>(mine.size());
    std::vector<int> counts(S), displ(S);
    MPI_Allgather(&n, 1, MPI_INT, counts.data(), 1, MPI_INT, I.domain.comm);
    int total = 0;
    for (std::size_t r = 0; r < S; ++r) displ[r] = total, total += counts[r];
    all.resize(static_cast<std::size_t>(total));
    MPI_Allgatherv(mine.data(), n, MPI_DOUBLE, all.data(), counts.data(), displ.data(), MPI_DOUBLE,
                   I.domain.comm);
  } else {
    all.swap(mine);
  }
  Particles out;
  for (std::size_t k = 0; k + 5 <= all.size(); k += 5)
    out.add(engine::unpack_id(all[k]), all[k + 1], all[k + 2], all[k + 3], 2 * all[k + 4]);
  return out;
}

}  // namespace granflow::simulation
