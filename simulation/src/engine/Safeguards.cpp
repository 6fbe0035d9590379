// Set-up checks, per-step checks and the impact criterion (Safeguards.hpp).
#include "Safeguards.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <functional>

#include "granflow/schema/Error.hpp"
#include "granflow/simulation/Stability.hpp"

namespace granflow::simulation::engine {

namespace {
void require(bool ok, const char* field, double value, const char* allowed) {
  if (!ok) throw InputError("engine configuration", field, fmt::format("{}", value), allowed);
}
}  // namespace

std::string wall_name(const PlaneWall& w) {
  return fmt::format("the wall {} = {} (particles {})", "xyz"[w.axis], w.position,
                     w.particles_above ? "above" : "below");
}
std::string block_name(const Block& b, std::size_t k) {
  return fmt::format("block {} ([{}, {}] x [{}, {}] x [{}, {}])", k, b.lo[0], b.hi[0], b.lo[1], b.hi[1],
                     b.lo[2], b.hi[2]);
}

void validate_config(const EngineConfig& c) {
  if (c.law == NormalLaw::HertzMaterial) {  // contact/HertzMindlinMaterial.hpp; Scene.cpp checks the same
    const auto& m = c.material;
    require(std::isfinite(m.youngs_modulus) && m.youngs_modulus > 0, "contact.youngs_modulus",
            m.youngs_modulus, "> 0 (m g / d^2)");
    require(std::isfinite(m.poisson_ratio) && m.poisson_ratio > -1 && m.poisson_ratio <= 0.5,
            "contact.poisson_ratio", m.poisson_ratio, "-1 < nu <= 0.5");
    require(std::isfinite(m.restitution) && m.restitution > 0 && m.restitution <= 1, "contact.restitution",
            m.restitution, "0 < e <= 1");
    require(std::isfinite(m.mu) && m.mu >= 0, "contact.mu", m.mu, ">= 0");
    require(std::isfinite(m.tangential_damping) && m.tangential_damping >= 0, "contact.tangential_damping",
            m.tangential_damping, ">= 0");
  }
  if (c.rolling.on) {  // contact/RollingSds.hpp; Scene.cpp checks the same
    if (c.law != NormalLaw::HertzMaterial)
      throw InputError("engine configuration", "contact.rolling", "given with law hooke or hertz",
                       "rolling resistance (model sds) with law hertz_material only");
    const auto& r = c.rolling;
    require(std::isfinite(r.k_roll) && r.k_roll > 0, "contact.rolling.k_roll", r.k_roll, "> 0 (m g / d)");
    require(std::isfinite(r.gamma_roll) && r.gamma_roll >= 0, "contact.rolling.gamma_roll", r.gamma_roll,
            ">= 0 (m / tau)");
    require(std::isfinite(r.mu_roll) && r.mu_roll >= 0, "contact.rolling.mu_roll", r.mu_roll, ">= 0");
  }
  const auto& k = c.contact;
  require(std::isfinite(k.kn) && k.kn > 0, "contact.kn", k.kn, "> 0 (m g / d)");
  require(std::isfinite(k.kt) && k.kt >= 0, "contact.kt", k.kt, ">= 0 (m g / d)");
  require(std::isfinite(k.gamma_n) && k.gamma_n >= 0, "contact.gamma_n", k.gamma_n, ">= 0 (1/tau)");
  require(std::isfinite(k.gamma_t) && k.gamma_t >= 0, "contact.gamma_t", k.gamma_t, ">= 0 (1/tau)");
  require(std::isfinite(k.mu) && k.mu >= 0, "contact.mu", k.mu, ">= 0");
  require(std::isfinite(c.dt) && c.dt > 0, "dt", c.dt, "> 0 (tau)");
  require(std::isfinite(c.gravity), "gravity", c.gravity, "a finite number (g)");
  require(std::isfinite(c.skin) && c.skin > 0, "neighbor.skin", c.skin, "> 0 (d)");
  require(std::isfinite(c.domain.balance_threshold) && c.domain.balance_threshold >= 1,
          "domain.balance_threshold", c.domain.balance_threshold, ">= 1 (max / mean particles per rank)");
  require(c.domain.balance_every >= 0, "domain.balance_every", c.domain.balance_every, ">= 0 rebuilds");
  for (const auto& w : c.walls) require(w.axis >= 0 && w.axis < 3, "wall.axis", w.axis, "x, y or z");
  for (const auto& b : c.blocks)
    for (int a = 0; a < 3; ++a)
      require(b.lo[a] < b.hi[a], "block extent", b.hi[a] - b.lo[a], "> 0 on every axis");
}

void validate_particles(const Particles& p, const EngineConfig& c, const std::string& source,
                        std::size_t from) {
  // Walls first, one branch-free pass each over the new particles (a count in a double, vectorised); the
  // particles are looked at one by one below only when a pass finds a centre on or behind its wall (or NaN).
  bool wall_check = false;
  for (const auto& w : c.walls) {
    const double* __restrict q = w.axis == 0 ? p.x.data() : w.axis == 1 ? p.y.data() : p.z.data();
    const double sign = w.particles_above ? 1.0 : -1.0, at = w.position;
    double behind = 0;  // behind_wall: !(wall_distance > 0), the distance as sign (q - at) (the same double)
    for (std::size_t i = from; i < p.size(); ++i) behind += sign * (q[i] - at) > 0 ? 0.0 : 1.0;
    wall_check = wall_check || behind > 0;
  }
  for (std::size_t i = from; i < p.size(); ++i) {
    auto bad = [&](const std::string& field, double value, const std::string& allowed) {
      throw InputError(source, fmt::format("particle id {} {}", p.id[i], field), fmt::format("{}", value),
                       allowed);
    };
    if (!(p.radius[i] > 0 && std::isfinite(p.radius[i])))
      bad("diameter", 2 * p.radius[i], "> 0 and finite (d)");
    if (!(p.mass[i] > 0 && std::isfinite(p.mass[i]))) bad("mass", p.mass[i], "> 0 and finite (m)");
    const double state[9] = {p.x[i], p.y[i], p.z[i], p.vx[i], p.vy[i], p.vz[i], p.wx[i], p.wy[i], p.wz[i]};
    constexpr const char* names[9] = {"x", "y", "z", "vx", "vy", "vz", "wx", "wy", "wz"};
    for (int k = 0; k < 9; ++k)
      if (!std::isfinite(state[k]))
        bad(fmt::format("state ({})", names[k]), state[k], "finite positions, velocities and spins");
    for (std::size_t k = 0; k < (wall_check ? c.walls.size() : 0); ++k)
      if (const PlaneWall& w = c.walls[k]; behind_wall(w, p.x[i], p.y[i], p.z[i]))
        throw InputError(
            source, fmt::format("particle id {} position", p.id[i]),
            fmt::format("({}, {}, {}) d is on or behind {}", p.x[i], p.y[i], p.z[i], wall_name(w)),
            fmt::format("a centre strictly on the particles' side of every wall ({} {} {}): walls "
                        "are solid half-spaces",
                        "xyz"[w.axis], w.particles_above ? ">" : "<", w.position));
    for (std::size_t b = 0; b < c.blocks.size(); ++b)
      if (inside_block(c.blocks[b], p.x[i], p.y[i], p.z[i]))
        throw InputError(
            source, fmt::format("particle id {} position", p.id[i]),
            fmt::format("({}, {}, {}) d is inside {}", p.x[i], p.y[i], p.z[i], block_name(c.blocks[b], b)),
            "a centre outside every block (blocks are solid bodies)");
  }
}

bool bodies_clear(const State& s, const NeighborList& list, const EngineConfig& c) {
  const auto& ref = list.reference;
  const std::size_t n = s.nlocal;
  if (ref.size() != n) return false;
  // The reference positions (q r, recovered from the 16-bit reference and the current positions,
  // RebuildReference::positions), each within ref.slack() of the exact one: clear by that much more.
  std::vector<double> rx(n), ry(n), rz(n);
  ref.positions(s.p.x.data(), s.p.y.data(), s.p.z.data(), n, rx.data(), ry.data(), rz.data());
  const double reach = c.skin + ref.slack(), reach2 = reach * reach;
  // One branch-free pass per wall and block, counting the centres within reach (a count in a double: the
  // form GCC vectorises, as in check_drift).
  const double* __restrict X = rx.data();
  const double* __restrict Y = ry.data();
  const double* __restrict Z = rz.data();
  double near = 0;
  for (const auto& w : c.walls) {
    const double* __restrict q = w.axis == 0 ? X : w.axis == 1 ? Y : Z;
    const double sign = w.particles_above ? 1.0 : -1.0, at = w.position;
    // wall_distance(w, ...) > reach, with the distance as the sign times q - at (the same double)
    for (std::size_t i = 0; i < n; ++i) near += sign * (q[i] - at) > reach ? 0.0 : 1.0;
  }
  for (const auto& b : c.blocks)
    for (std::size_t i = 0; i < n; ++i)
      near += block_distance_squared(b, X[i], Y[i], Z[i]) > reach2 ? 0.0 : 1.0;
  return near == 0;
}

std::string check_drift(const State& s, const EngineConfig& c, const Drift& drift, bool clear,
                        std::int64_t step) {
  const Particles& p = s.p;
  const std::size_t nlocal = s.nlocal;
  // Solid bodies: unless every centre was clear of them at the last list build, one branch-free pass per
  // wall and block over every local centre (frozen ones never got there: refused at set-up, and they do not
  // move); the culprit is looked for only when there is one.
  std::size_t crossed = nlocal;
  std::string body;
  const double* __restrict X = p.x.data();
  const double* __restrict Y = p.y.data();
  const double* __restrict Z = p.z.data();
  const std::size_t nwalls = clear ? 0 : c.walls.size(), nblocks = clear ? 0 : c.blocks.size();
  for (std::size_t wi = 0; wi < nwalls; ++wi) {
    const PlaneWall& w = c.walls[wi];
    const double* __restrict q = w.axis == 0 ? X : w.axis == 1 ? Y : Z;
    const double sign = w.particles_above ? 1.0 : -1.0, at = w.position;
    double any = 0;  // a count in a double: the form GCC vectorises (SSE2)
    for (std::size_t i = 0; i < nlocal; ++i) any += sign * (q[i] - at) > 0 ? 0.0 : 1.0;
    if (any > 0 && crossed == nlocal)
      for (std::size_t i = 0; i < nlocal && crossed == nlocal; ++i)
        if (behind_wall(w, X[i], Y[i], Z[i])) crossed = i, body = wall_name(w);
  }
  for (std::size_t b = 0; b < nblocks; ++b) {
    const Block& k = c.blocks[b];
    const double l0 = k.lo[0], l1 = k.lo[1], l2 = k.lo[2], h0 = k.hi[0], h1 = k.hi[1], h2 = k.hi[2];
    double any = 0;
    for (std::size_t i = 0; i < nlocal; ++i) {
      const bool in = (X[i] >= l0) & (X[i] <= h0) & (Y[i] >= l1) & (Y[i] <= h1) & (Z[i] >= l2) & (Z[i] <= h2);
      any += in ? 1.0 : 0.0;
    }
    if (any > 0 && crossed == nlocal)
      for (std::size_t i = 0; i < nlocal && crossed == nlocal; ++i)
        if (inside_block(k, X[i], Y[i], Z[i])) crossed = i, body = block_name(k, b);
  }
  if (crossed < nlocal) {
    const std::size_t i = crossed;
    return fmt::format(
        "step {}: particle id {} (radius {} d) crossed into {}: its centre is at ({:.6g}, {:.6g}, {:.6g}) d, "
        "moving at ({:.6g}, {:.6g}, {:.6g}) d/tau. Walls and blocks are solid and a contact cannot hold a "
        "centre "
        "that reaches them (the impact criterion stops deep impacts before this; this one was driven, or "
        "loaded, through): stiffen the contact (contact.kn, with a smaller timestep), reduce the timestep, "
        "or "
        "slow the particles down",
        step, p.id[i], p.radius[i], body, p.x[i], p.y[i], p.z[i], p.vx[i], p.vy[i], p.vz[i]);
  }
  const double worst = drift.worst_s2;
  // the per-step limit the 16-bit rebuild reference relies on (RebuildReference::kMaxStepOverSkin)
  const double limit = RebuildReference::kMaxStepOverSkin * c.skin;
  if (worst <= limit * limit) return {};
  const double sd = std::sqrt(worst);
  return fmt::format(
      "step {}: particle id {} moved {} d in one step (speed {} d/tau), more than half the neighbour skin "
      "({} d): contacts could be missed. Reduce dt, increase neighbor.skin, or check for an instability{}",
      step, p.id[drift.worst_i], sd, sd / c.dt, 0.5 * c.skin,
      std::isfinite(sd) ? "" : " (the position is not finite)");
}

OverlapReport scan_overlaps(const State& s, const NeighborList& list, const EngineConfig& c,
                            const std::unordered_set<std::int64_t>* only) {
  const Particles& p = s.p;
  OverlapReport r;
  auto take = [&](double delta, double diameter, std::size_t i, const std::function<std::string()>& with) {
    if (!(delta > 0) || !(delta / diameter > r.fraction)) return;
    r.fraction = delta / diameter;
    r.summary = fmt::format("{:.4g} d between particle id {} and {} ({:.3g} % of the smaller diameter)",
                            delta, p.id[i], with(), 100 * r.fraction);
  };
  auto wanted = [&](std::int64_t id) { return !only || only->count(id) > 0; };
  for (std::size_t i = 0; i < s.nlocal; ++i) {
    for (std::uint32_t e = list.offset[i]; e < list.offset[i + 1]; ++e) {
      const std::uint32_t j = list.j[e];
      if (!wanted(p.id[i]) && !wanted(p.id[j])) continue;
      const double dx = p.x[i] - p.x[j], dy = p.y[i] - p.y[j], dz = p.z[i] - p.z[j];
      take(p.radius[i] + p.radius[j] - std::sqrt(dx * dx + dy * dy + dz * dz),
           2 * std::min(p.radius[i], p.radius[j]), i,
           [&] { return fmt::format("particle id {}", p.id[j]); });
    }
    if (s.frozen(i) || !wanted(p.id[i])) continue;  // frozen particles do not touch walls and blocks
    for (const auto& w : c.walls)
      take(p.radius[i] - wall_distance(w, p.x[i], p.y[i], p.z[i]), 2 * p.radius[i], i,
           [&] { return wall_name(w); });
    for (std::size_t b = 0; b < c.blocks.size(); ++b) {
      const Block& blk = c.blocks[b];
      const double pos[3] = {p.x[i], p.y[i], p.z[i]};
      double r2 = 0;
      for (int a = 0; a < 3; ++a) {
        const double d = pos[a] - std::clamp(pos[a], blk.lo[a], blk.hi[a]);
        r2 += d * d;
      }
      take(p.radius[i] - std::sqrt(r2), 2 * p.radius[i], i, [&] { return block_name(blk, b); });
    }
  }
  return r;
}

OverlapReport check_overlaps(const State& s, const NeighborList& list, const EngineConfig& c,
                             const Domain& domain, const std::unordered_set<std::int64_t>* only,
                             const char* source, std::vector<std::string>& warnings) {
  const OverlapReport mine = scan_overlaps(s, list, c, only);
  const auto [fraction, message] = domain.agree_worst(mine.fraction, mine.summary);
  OverlapReport r;
  r.fraction = fraction;
  r.summary = fraction > 0 ? fmt::format("{}: deepest overlap {}", source, message)
                           : fmt::format("{}: no overlaps", source);
  if (fraction > kOverlapLimitFraction && !c.allow_overlap)
    throw InputError(
        source, "overlap", message,
        fmt::format("at most {:.0f} % of the smaller diameter (an overlap released at once shoots the "
                    "spheres apart at ~ overlap * sqrt(k_n / m_eff)); set allow_overlap "
                    "(particles: allow_overlap: true in a scene) to start from a relaxation",
                    100 * kOverlapLimitFraction));
  if (fraction > kOverlapWarnFraction)
    warnings.push_back(fmt::format(
        "{}: an overlap of {} is {} {:.0f} % of the smaller diameter: it relaxes at once, at ~ overlap * "
        "sqrt(k_n / m_eff) (settled packings overlap less than ~1 %)",
        source, message, fraction > kOverlapLimitFraction ? "allowed (allow_overlap) but above" : "above",
        100 * (fraction > kOverlapLimitFraction ? kOverlapLimitFraction : kOverlapWarnFraction)));
  return r;
}

// The pair bound: the fastest local particle meeting another as fast head-on (2 vmax, m_eff <= m_max / 2);
// the body bound: a body at rest (vmax, m_eff <= m_max); with the heaviest mass and the smallest radius (the
// smallest Hertz scale, 2 r_min) seen at the last list build. (A rank's fast particle is local to it, and its
// contacts with ghosts are in its list, so the rank owning the faster partner of every pair checks it.) The
// bound ignores overlaps already there: a static overload is not an impact.
bool impact_due(const NeighborList& list, const EngineConfig& c, double vmax) {
  if (!(vmax > 0) || list.mmax_seen <= 0) return false;
  const double scale = hertz_scale_wall(list.rmin_seen);
  const double pair =
      impact_overlap(c.law, equivalent_kn(c), 0.5 * list.mmax_seen, 2 * vmax, scale, 0.0, c.dt);
  const double body = impact_overlap(c.law, equivalent_kn(c), list.mmax_seen, vmax, scale, 0.0, c.dt);
  return std::max(pair, body) > kImpactWarnFraction * list.rmin_seen;
}

namespace {
// The state's particles with their masses and frozen flags (State::append_to), for the advice of a message.
Particles with_masses(const State& s) {
  Particles out;
  for (std::size_t i = 0; i < s.p.size(); ++i) s.append_to(out, i);
  return out;
}
}  // namespace

// Every pair of the neighbour list, wall and block contact that touches, or will within the next step, while
// closing at normal speed u gets impact_overlap(u) (Stability.hpp, from first touch) against the smaller
// radius.
void impact_check(const State& s, const NeighborList& list, const EngineConfig& c, const Domain& domain,
                  std::int64_t step, std::vector<std::string>& warnings, bool& warned) {
  const Particles& p = s.p;
  struct Case {
    double ratio = 0, u = 0, delta = 0, overlap = 0, meff = 0, scale = 1, radius = 0;
    std::size_t i = 0;
    int kind = 0;  // 0: pair with partner id `partner`, 1: wall `partner`, 2: block `partner`
    std::int64_t partner = 0;
  } worst;
  auto consider = [&](double u, double delta, double meff, double scale, double radius, std::size_t i,
                      int kind, std::int64_t partner) {
    if (!(u > 0) || delta + u * c.dt <= 0) return;  // opening, or not touching within the next step
    // The depth an impact at this closing speed reaches from first touch (delta0 = 0): the criterion is
    // about speed. An overlap already there (a static load, an allowed initial overlap) is not an impact; by
    // energy conservation its relaxation produces impacts about as deep as itself, checked here as they come.
    const double ov = impact_overlap(c.law, equivalent_kn(c), meff, u, scale, 0.0, c.dt);
    if (!(ov / radius > worst.ratio)) return;
    worst = Case{ov / radius, u, delta, ov, meff, scale, radius, i, kind, partner};
  };
  for (std::size_t i = 0; i < s.nlocal; ++i) {
    for (std::uint32_t e = list.offset[i]; e < list.offset[i + 1]; ++e) {
      const std::uint32_t j = list.j[e];
      const double dx = p.x[i] - p.x[j], dy = p.y[i] - p.y[j], dz = p.z[i] - p.z[j];
      const double r = std::sqrt(dx * dx + dy * dy + dz * dz);
      if (!(r > 0)) continue;
      const double u = -((p.vx[i] - p.vx[j]) * dx + (p.vy[i] - p.vy[j]) * dy + (p.vz[i] - p.vz[j]) * dz) / r;
      const double mi = s.mass(i), mj = s.mass(j);
      const double meff = s.frozen(i) ? mj : s.frozen(j) ? mi : mi * mj / (mi + mj);
      consider(u, p.radius[i] + p.radius[j] - r, meff, hertz_scale_pair(p.radius[i], p.radius[j]),
               std::min(p.radius[i], p.radius[j]), i, 0, p.id[j]);
    }
    if (s.frozen(i)) continue;
    const double v[3] = {p.vx[i], p.vy[i], p.vz[i]}, pos[3] = {p.x[i], p.y[i], p.z[i]};
    for (std::size_t k = 0; k < c.walls.size(); ++k) {
      const PlaneWall& w = c.walls[k];
      const double dist = wall_distance(w, pos[0], pos[1], pos[2]);
      const double u = w.particles_above ? -v[w.axis] : v[w.axis];
      consider(u, p.radius[i] - dist, s.mass(i), hertz_scale_wall(p.radius[i]), p.radius[i], i, 1,
               static_cast<std::int64_t>(k));
    }
    for (std::size_t b = 0; b < c.blocks.size(); ++b) {
      const Block& blk = c.blocks[b];
      double d[3], r2 = 0;
      for (int a = 0; a < 3; ++a) d[a] = pos[a] - std::clamp(pos[a], blk.lo[a], blk.hi[a]), r2 += d[a] * d[a];
      const double dist = std::sqrt(r2);
      if (!(dist > 0)) continue;
      const double u = -(v[0] * d[0] + v[1] * d[1] + v[2] * d[2]) / dist;
      consider(u, p.radius[i] - dist, s.mass(i), hertz_scale_wall(p.radius[i]), p.radius[i], i, 2,
               static_cast<std::int64_t>(b));
    }
  }
  std::string what;
  if (worst.ratio > kImpactWarnFraction) {
    const auto k = static_cast<std::size_t>(worst.partner);
    const std::string partner = worst.kind == 0   ? fmt::format("particle id {}", worst.partner)
                                : worst.kind == 1 ? wall_name(c.walls[k])
                                                  : block_name(c.blocks[k], k);
    what = fmt::format(
        "step {}: particle id {} and {} close at {:.4g} d/tau (overlap now {:.3g} d): the contact would "
        "reach "
        "an overlap of {:.3g} d = {:.0f} % of the smaller radius {:.3g} d (m_eff = {:.4g} m, k_n = {:.4g} m "
        "g/d; "
        "impact criterion: warning above {:.0f} %, stop above {:.0f} %, where centres pass through a wall or "
        "each other). {}",
        step, p.id[worst.i], partner, worst.u, std::max(worst.delta, 0.0), worst.overlap, 100 * worst.ratio,
        worst.radius, worst.meff, equivalent_kn(c), 100 * kImpactWarnFraction, 100 * kImpactStopFraction,
        impact_remedy(c, with_masses(s), worst.meff, worst.u, worst.scale, worst.radius));
  }
  const auto [global, message] = domain.agree_worst(worst.ratio, what);
  if (global > kImpactStopFraction) throw RuntimeFailure(message);
  if (global > kImpactWarnFraction && !warned) {
    warned = true;
    warnings.push_back(message + " (warned once per run)");
  }
}

}  // namespace granflow::simulation::engine
