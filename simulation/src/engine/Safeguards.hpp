// What the engine refuses and where it stops: the configuration and particle checks at set-up (InputError),
// the initial-overlap rule (kOverlapWarnFraction / kOverlapLimitFraction, Engine.hpp), the per-step checks
// after the drift (a centre through a solid wall or block, more than half the skin in one step, a non-finite
// position) and the impact criterion (Stability.hpp: a contact about to go deeper than kImpactStopFraction of
// the smaller radius). None of them changes the state; each returns a message or throws.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <unordered_set>
#include <vector>

#include "Domain.hpp"
#include "Integrator.hpp"
#include "NeighborList.hpp"
#include "State.hpp"
#include "granflow/simulation/Engine.hpp"

namespace granflow::simulation::engine {

std::string wall_name(const PlaneWall& w);
std::string block_name(const Block& b, std::size_t k);

// InputError for an impossible configuration (negative stiffness, mu < 0, dt <= 0, ...).
void validate_config(const EngineConfig& c);
// Every particle of `p` from index `from` on: a finite positive radius and mass, a finite position, velocity
// and spin, and a centre outside every wall's half-space and every block (Walls.hpp). `source` names where
// the particles came from in the message.
void validate_particles(const Particles& p, const EngineConfig& c, const std::string& source,
                        std::size_t from = 0);

// Every local centre was more than a skin from every wall plane and block at the list's reference positions:
// until the next build no centre can reach one (a particle moves at most skin/2 from the reference before a
// rebuild, plus at most skin/2 in the step that triggers it), so the per-step crossing check is skipped.
bool bodies_clear(const State& s, const NeighborList& list, const EngineConfig& c);

// After the drift of step `step` (1-based): a centre that crossed a wall plane or entered a block (walls and
// blocks are solid; skipped when `clear`), else a particle that moved more than half the skin in one step or
// to a non-finite position; an empty string when neither.
std::string check_drift(const State& s, const EngineConfig& c, const Drift& d, bool clear, std::int64_t step);

// The deepest overlap among the local particles' contacts (pairs of the neighbour list, walls, blocks), as a
// fraction of the smaller diameter; with `only`, contacts involving one of those ids. Not collective.
OverlapReport scan_overlaps(const State& s, const NeighborList& list, const EngineConfig& c,
                            const std::unordered_set<std::int64_t>* only);
// The initial-overlap rule on the deepest overlap of every rank: refused above the limit unless
// allow_overlap, a warning (appended to `warnings`) above the warning level. Returns the report. Collective.
OverlapReport check_overlaps(const State& s, const NeighborList& list, const EngineConfig& c,
                             const Domain& domain, const std::unordered_set<std::int64_t>* only,
                             const char* source, std::vector<std::string>& warnings);

// Whether a contact could go deeper than kImpactWarnFraction of a radius this step, from bounds alone (the
// fastest local particle, speed vmax, against one as fast head-on or a body at rest, with the list's
// heaviest mass and smallest radius). Zero cost in ordinary runs.
bool impact_due(const NeighborList& list, const EngineConfig& c, double vmax);
// The impact criterion on the actual contacts of the local particles: above kImpactStopFraction every rank
// throws the worst case's message (RuntimeFailure); above kImpactWarnFraction one warning per engine
// (`warned`). Collective.
void impact_check(const State& s, const NeighborList& list, const EngineConfig& c, const Domain& domain,
                  std::int64_t step, std::vector<std::string>& warnings, bool& warned);

}  // namespace granflow::simulation::engine
