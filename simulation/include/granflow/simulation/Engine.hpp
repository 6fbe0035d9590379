// The DEM engine: velocity-Verlet time stepping of spheres (as LAMMPS fix nve/sphere), gravity along -x, pair
// contacts through a Verlet neighbour list with skin, smooth planar walls, solid blocks, frozen particles.
// The contact law is chosen once (Hooke / Hertz, with or without friction history) and compiled into the
// force loop: no virtual call and no history storage when mu = 0 or k_t = 0.
//
// On several MPI ranks the space is cut into a grid of boxes (slabs along x by default, the silo being tall);
// each rank owns the particles whose centres are in its box and holds ghost copies (position, velocity, spin)
// of the other ranks' particles within reach. Pairs with a ghost are evaluated on both ranks, each keeping
// the force on its own particle (LAMMPS's "newton off", the default): no reverse communication, and both
// copies of the pair's history evolve identically; or, with DomainConfig::newton, once, by the owner of the
// smaller id, the ghost's force sent back. Ghosts are refreshed every step; particles migrate to their new owner
// with their contact histories (keyed by partner id) at neighbour rebuilds, when the cuts also move to
// balance the particle count (empty ranks allowed). Every member function is collective then: all ranks call
// it in the same order.
#pragma once

#include <mpi.h>

#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "granflow/simulation/ContactLaw.hpp"
#include "granflow/simulation/Particles.hpp"
#include "granflow/simulation/Walls.hpp"
#include "granflow/simulation/contact/HertzMindlinMaterial.hpp"

namespace granflow::schema {
class CheckpointWriter;
class CheckpointReader;
}  // namespace granflow::schema

namespace granflow::simulation {

// Hooke and Hertz: ContactLaw.hpp (k_n, k_t, gamma_n, gamma_t, mu of EngineConfig::contact). HertzMaterial:
// Hertz-Mindlin from material constants (contact/HertzMindlinMaterial.hpp, EngineConfig::material), run by
// both engines; with rolling resistance (EngineConfig::rolling, contact/RollingSds.hpp) by Engine only.
enum class NormalLaw { Hooke, Hertz, HertzMaterial };

// How the engine spreads over MPI ranks.
struct DomainConfig {
  MPI_Comm comm = MPI_COMM_NULL;     // MPI_COMM_NULL (or a communicator of one rank): serial
  std::array<int, 3> grid{0, 1, 1};  // ranks along x, y, z; a 0 takes the ranks the others leave
  // Load balance: every `balance_every` neighbour rebuilds the largest particle count on a rank is compared
  // with the mean; above `balance_threshold` times the mean the cuts move to the quantiles of the particle
  // distribution along each decomposed axis (0: never). Particle counts, not timings, so that a run is
  // reproducible.
  int balance_every = 10;
  double balance_threshold = 1.05;
  // Newton's third law across ranks (scene key neighbor.newton, LAMMPS `newton on`), half list only: a pair
  // of a local particle and a ghost is computed by one rank, the owner of the particle with the smaller id,
  // which adds the ghost's force and torque to the ghost's slot and sends them back to the owner after the
  // pair loop (Domain::reverse_forces); the spring of such a pair lives on the computing rank only. Off:
  // both ranks compute the pair, each keeps its own particle's half (no reverse message). A full list
  // always computes both directions (no reverse message either).
  bool newton = false;
};

struct EngineConfig {
  NormalLaw law = NormalLaw::Hooke;
  ContactParameters contact;
  HertzMaterialParameters material;  // law HertzMaterial only
  // Rolling resistance (contact/RollingSds.hpp, LAMMPS rolling sds; scene key contact.rolling), law
  // HertzMaterial only: pairs, walls and blocks. Off by default: no rolling torque, no rolling history.
  RollingSdsParameters rolling;
  double dt = 1e-4;                  // tau
  double gravity = 1.0;              // g, along -x (0: none)
  std::vector<PlaneWall> walls;
  std::vector<Block> blocks;  // solid bodies: the slit orifice
  // Restricted outflow (the paper's slower-drainage run): particles whose centre is inside `restriction` have
  // their velocity set to `restriction_velocity` after every step.
  std::optional<std::array<std::array<double, 2>, 3>> restriction;
  std::array<double, 3> restriction_velocity{0, 0, 0};
  double skin = 0.2;  // d: neighbour-list skin; list rebuilt when a particle moved more than skin / 2
  // Particles are reordered by cell every `reorder_every` neighbour rebuilds, so neighbours sit close in
  // memory (0: never). Reordering changes the order forces are summed in, hence round-off, not the physics.
  int reorder_every = 20;
  // The pair neighbour list (scene key neighbor.list, engine/FullListKernels.hpp). Half (the default): each
  // pair once, its force added to both particles. Full: each pair in both particles' rows, every particle
  // sums the forces of its own partners in ascending partner id and writes only to itself (no writes to a
  // partner, no atomics: the pattern of a GPU backend, one thread per particle), each direction integrating
  // its own copy of the tangential spring with the same arithmetic (the two stay exact negatives). Twice the
  // pair arithmetic on a CPU; the same trajectories to round-off (the sums are in another order).
  enum class NeighborListKind { Half, Full };
  NeighborListKind neighbor_list = NeighborListKind::Half;
  // Initial overlaps above kOverlapLimitFraction of the smaller diameter are refused unless this is set (a
  // scene that wants a relaxation). Not part of a checkpoint's identity: it only concerns the start.
  bool allow_overlap = false;
  DomainConfig domain;  // not part of a checkpoint's identity: a run may resume on another rank count
};

// Initial overlaps, as fractions of the smaller diameter of the pair (the particle's own against a wall or
// block). An overlap delta0 released at once becomes a speed of about delta0 sqrt(k_n / m_eff) (Hooke): at
// the paper's k_n = 2e5 ~ 9 d/tau per 1 % of d for two unit spheres.
// - above kOverlapWarnFraction (2 %) a warning: settled packings under gravity overlap 1e-3..1e-2 d and
//   pass; anything deeper is not a packing at rest and starts with a burst of ~17 d/tau or more;
// - above kOverlapLimitFraction (10 %) refused (InputError) unless EngineConfig::allow_overlap: the depth at
//   which the impact criterion (Stability.hpp) warns, where the contact laws stop being small-overlap laws
//   and the relaxation shoots particles off at ~90 d/tau.
inline constexpr double kOverlapWarnFraction = 0.02;
inline constexpr double kOverlapLimitFraction = 0.10;

// The deepest initial overlap (pairs and particle-wall/block contacts; frozen-frozen pairs do not interact).
struct OverlapReport {
  double fraction = 0;  // of the smaller diameter (0: nothing overlaps)
  std::string summary;  // one sentence for the log: the depth in d, both particles (or particle and body)
};

// Energies in m g d.
struct Energies {
  double translational = 0, rotational = 0, gravitational = 0, elastic = 0;
  double total() const { return translational + rotational + gravitational + elastic; }
};

// Wall-clock seconds this rank spent in each phase of run(), for profiles ("where does the time go").
// communication includes waiting for slower ranks (load imbalance shows up there).
struct EngineTimings {
  double forces = 0, neighbor = 0, integrate = 0, communicate = 0;
  double total() const { return forces + neighbor + integrate + communicate; }
};

class Engine {
 public:
  // Throws InputError for an impossible configuration (negative stiffness, mu < 0, dt <= 0, ...), a particle
  // with a non-finite or non-positive radius or mass or a non-finite position, velocity or spin, a particle
  // whose centre is on or behind a wall plane or inside a block (walls and blocks are solid: a centre there
  // has no defined contact), and an initial overlap above kOverlapLimitFraction unless allow_overlap. Frozen
  // particles have their velocity and spin set to zero. On several ranks every rank passes the same
  // particles; each keeps those in its box.
  Engine(Particles particles, EngineConfig config);
  ~Engine();
  Engine(Engine&&) noexcept;
  Engine& operator=(Engine&&) noexcept;

  // Advances n steps. The first call computes the initial forces without updating contact histories (as
  // LAMMPS's set-up). Throws RuntimeFailure if a particle crosses more than half the skin in one step
  // (contacts could be missed), a position becomes non-finite, a centre crosses a wall plane or enters a
  // block, or a contact is about to go deeper than kImpactStopFraction of the smaller radius (the impact
  // criterion, Stability.hpp: checked whenever a particle moves fast enough to matter), naming the particle,
  // the step and what to change; on several ranks every rank throws the same message. An impact deeper than
  // kImpactWarnFraction gives one warning (take_warnings()). After a RuntimeFailure the engine's state is
  // that of the failing step, not a step boundary: do not save or continue it.
  void run(std::int64_t n);
  // The same, ending early (after a whole step) once `stop` returns true on any rank; every rank ends after
  // the same step (the request travels with the per-step reduction). Polled every step: a SIGTERM is acted
  // on within one step however large the system.
  void run(std::int64_t n, const std::function<bool()>& stop);

  // Removes every particle whose centre is below x = plane (the paper removes those below -10 d) and returns
  // their last state (on several ranks: those this rank owned). Contact histories of the others are kept.
  Particles remove_below_x(double plane);

  // Adds particles (pouring). Their ids must be new; contact histories of the others are kept. Refused
  // (InputError) as in the constructor: a centre behind a wall or inside a block, a non-finite state, an
  // overlap above kOverlapLimitFraction (unless allow_overlap). Frozen ones get zero velocity and spin. On
  // several ranks every rank passes the same particles.
  void add_particles(const Particles& more);

  // Every particle (of every rank) whose centre is inside [lo, hi], in rank order: what a
  // pour needs to avoid overlaps.
  Particles gather_in_box(const std::array<double, 3>& lo, const std::array<double, 3>& hi) const;

  // Exact state: every array the next step depends on (positions, velocities, spins, forces and torques,
  // neighbour list with contact histories, wall and block histories, counters). An engine restored from a
  // checkpoint continues bit for bit as the one that wrote it. restore() refuses a checkpoint written with
  // another configuration (contact law, dt, walls, ...), naming the difference.
  // The checkpoint does not depend on the rank count: a run resumes on another one (correctly, not bit for
  // bit; on the same rank count bit for bit). In parallel save() gathers the state on rank 0, which writes
  // `out` (the other ranks pass nullptr).
  void save(schema::CheckpointWriter& out) const;
  void save(schema::CheckpointWriter* out) const;
  static Engine restore(const schema::CheckpointReader& in, EngineConfig config);

  // This rank's particles: the first local_count() entries; on several ranks ghost copies of other ranks'
  // particles follow them. The engine keeps inverse masses only (docs/architecture.md "Memory per
  // particle"): `mass` and `frozen` are filled in on this call and emptied when the particles next change
  // (run, add_particles, remove_below_x): read them through a fresh call. The masses are those given
  // (unit-density spheres exactly, masses set by hand within an ulp; a frozen particle's: the unit-density
  // sphere's).
  const Particles& particles() const;
  std::size_t local_count() const;
  std::size_t global_count() const;  // all ranks
  // Serial only, for tests and scene set-up; call invalidate() afterwards. Masses and frozen flags changed
  // here are taken at the next run, add_particles, remove_below_x or save.
  Particles& mutable_particles();
  void invalidate();                 // forces a neighbour rebuild before the next step
  const EngineConfig& config() const;
  double time() const;
  std::int64_t step() const;
  std::size_t contact_count() const;  // touching pairs + wall contacts, all ranks
  std::size_t neighbor_rebuilds() const;
  std::size_t reorders() const;
  int rank() const;
  int ranks() const;
  std::size_t rebalances() const;
  // The cut positions along each axis (ranks along the axis + 1 values, the outer ones +-infinity).
  std::array<std::vector<double>, 3> cuts() const;
  // Bytes held by the engine's arrays (state, neighbour list, histories, cells), for memory-per-particle
  // reports.
  std::size_t memory_bytes() const;
  Energies energies() const;             // all ranks
  const EngineTimings& timings() const;  // this rank
  // The deepest overlap of the initial state (constructor), the same on every rank.
  const OverlapReport& initial_overlap() const;
  // Warnings since the last call (a deep initial overlap, a deep impact during run()), the same on every
  // rank; the caller prints them.
  std::vector<std::string> take_warnings();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace granflow::simulation
