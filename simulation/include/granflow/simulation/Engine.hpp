// The DEM engine on one rank: velocity-Verlet time stepping of spheres (as LAMMPS fix nve/sphere), gravity
// along -x, pair contacts through a Verlet neighbour list with skin, smooth planar walls, frozen particles.
// The contact law is chosen once (Hooke / Hertz, with or without friction history) and compiled into the
// force loop: no virtual call and no history storage when mu = 0 or k_t = 0.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <vector>

#include "granflow/simulation/ContactLaw.hpp"
#include "granflow/simulation/Particles.hpp"
#include "granflow/simulation/Walls.hpp"

namespace granflow::schema {
class CheckpointWriter;
class CheckpointReader;
}  // namespace granflow::schema

namespace granflow::simulation {

enum class NormalLaw { Hooke, Hertz };

struct EngineConfig {
  NormalLaw law = NormalLaw::Hooke;
  ContactParameters contact;
  double dt = 1e-4;      // tau
  double gravity = 1.0;  // g, along -x (0: none)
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
};

// Energies in m g d.
struct Energies {
  double translational = 0, rotational = 0, gravitational = 0, elastic = 0;
  double total() const { return translational + rotational + gravitational + elastic; }
};

class Engine {
 public:
  // Throws InputError for an impossible configuration (negative stiffness, mu < 0, dt <= 0, ...).
  Engine(Particles particles, EngineConfig config);
  ~Engine();
  Engine(Engine&&) noexcept;
  Engine& operator=(Engine&&) noexcept;

  // Advances n steps. The first call computes the initial forces without updating contact histories (as
  // LAMMPS's set-up). Throws RuntimeFailure if a particle crosses more than half the skin in one step
  // (contacts could be missed) or a position becomes non-finite, naming the particle and what to change.
  void run(std::int64_t n);

  // Removes every particle whose centre is below x = plane (the paper removes those below -10 d) and returns
  // their last state. Contact histories of the others are kept.
  Particles remove_below_x(double plane);

  // Adds particles (pouring). Their ids must be new; contact histories of the others are kept.
  void add_particles(const Particles& more);

  // Exact state: every array the next step depends on (positions, velocities, spins, forces and torques,
  // neighbour list with contact histories, wall and block histories, counters). An engine restored from a
  // checkpoint continues bit for bit as the one that wrote it. restore() refuses a checkpoint written with
  // another configuration (contact law, dt, walls, ...), naming the difference.
  void save(schema::CheckpointWriter& out) const;
  static Engine restore(const schema::CheckpointReader& in, EngineConfig config);

  const Particles& particles() const;
  Particles& mutable_particles();  // for tests and scene set-up; call invalidate() after changing positions
  void invalidate();               // forces a neighbour rebuild before the next step
  const EngineConfig& config() const;
  double time() const;
  std::int64_t step() const;
  std::size_t contact_count() const;  // touching pairs + wall contacts
  std::size_t neighbor_rebuilds() const;
  std::size_t reorders() const;
  // Bytes held by the engine's arrays (state, neighbour list, histories, cells), for memory-per-particle
  // reports.
  std::size_t memory_bytes() const;
  Energies energies() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace granflow::simulation
