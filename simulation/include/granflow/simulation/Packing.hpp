// Initial packings: random sequential insertion (RSI) of non-overlapping spheres into a box, and settling a
// packing under gravity until it is at rest.
#pragma once

#include <cstdint>
#include <random>

#include "granflow/simulation/Engine.hpp"
#include "granflow/simulation/Scene.hpp"

namespace granflow::simulation {

// Places `count` spheres with diameters uniform in [dmin, dmax] at uniformly random, non-overlapping
// positions inside `box` (centres at least a radius from its faces), ids 1..count, at rest. Cell grid for the
// overlap test: O(count) expected. Throws InputError if the box cannot take them (RSI jams near a packing
// fraction of ~0.38; ask for at most ~0.3).
// Random sequential insertion jams near a packing fraction of ~0.38: ask for at most this.
inline constexpr double kRandomInsertionFraction = 0.35;

// How many spheres of diameter `dmax` random insertion can be asked to place in `box`: the packing fraction
// kRandomInsertionFraction of the box the centres may occupy (a radius in from each face); 0 when a side is
// not wider than one sphere.
double random_capacity(const Box& box, double dmax);

Particles random_packing(const Box& box, std::size_t count, double dmin, double dmax, std::uint64_t seed);

// Inserts up to `count` new spheres into `box`, avoiding each other and every particle of `existing`
// (pouring). Ids start at `first_id`. Gives up on a sphere after `tries_per_sphere` failed placements and
// returns what fitted, so a full insertion region delays insertion instead of overlapping.
Particles random_insert(const Box& box, std::size_t count, double dmin, double dmax, std::mt19937_64& rng,
                        const Particles& existing, std::int64_t first_id, std::size_t tries_per_sphere = 200);

// Runs `engine` until the kinetic energy per particle (translational + rotational, m g d) falls below
// `ke_per_particle` or `max_time` tau have passed; returns the final kinetic energy per particle.
double settle(Engine& engine, double ke_per_particle, double max_time);

}  // namespace granflow::simulation
