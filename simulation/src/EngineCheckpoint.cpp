// The engine's checkpoint (Engine::save, Engine::restore): every array the next step depends on (positions,
// velocities, spins, forces and torques, reference positions, contact histories keyed by partner id, wall and
// block histories, counters, the cuts), gathered on rank 0, with a fingerprint of the configuration that a
// resumed run must match. A checkpoint does not depend on the rank count; on the same rank count and grid a
// resumed run continues bit for bit. The file format itself is data-schemas' Checkpoint.hpp.
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <type_traits>
#include <unordered_map>

#include "engine/EngineImpl.hpp"
#include "engine/Safeguards.hpp"
#include "granflow/schema/Checkpoint.hpp"
#include "granflow/schema/Error.hpp"
#include "granflow/simulation/Engine.hpp"
#include "granflow/simulation/contact/ContactTable.hpp"

namespace granflow::simulation {

using engine::dynamic_arrays;
using engine::Histories;
using engine::kDynamicNames;

// After a restore: ghosts and list from the current positions without counting a rebuild, with a doubled skin
// so that they hold every pair the interrupted run's list (built up to skin/2 of motion ago) could bring into
// contact before its next rebuild. Pairs apart add nothing, and lists are summed in partner-id order, so
// forces are bit for bit those of the uninterrupted run.
void Engine::Impl::restore_build(const Histories& h, bool keep_reference) {
  s.strip_ghosts();
  if (domain.parallel()) domain.exchange_ghosts(s, 2 * rmax + 2 * c.skin);
  list.build(s, h, 2 * c.skin, hw, c.neighbor_list == EngineConfig::NeighborListKind::Full, newton());
  bodies.build(s, c, h, 2 * c.skin, hw);
  if (!keep_reference) list.set_reference(s, c.skin);
  bodies_clear = engine::bodies_clear(s, list, c);
}

namespace {
// A run with newton on across ranks keeps the spring of a pair across ranks with the particle of smaller id
// only (DomainConfig::newton): the entries a partner lacks are added to it (its spring is minus its
// partner's; a rolling displacement, components 3-5, is the same from both sides, RollingSds.hpp), so that
// any grid, one rank, and either setting find every history. The entries stored stay first in each
// particle's list. `id`, `off` (CSR), `partner` and `shear` (hw = 0, 3 or 6 per entry) are over every
// stored particle.
void complete_mirrors(const std::vector<std::int64_t>& id, std::vector<std::uint64_t>& off,
                      std::vector<std::int64_t>& partner, std::vector<double>& shear, std::size_t hw) {
  const std::size_t N = id.size();
  std::unordered_map<std::int64_t, std::size_t> index;
  index.reserve(N);
  for (std::size_t i = 0; i < N; ++i) index.emplace(id[i], i);
  auto has = [&](std::size_t a, std::int64_t b) {
    for (std::uint64_t e = off[a]; e < off[a + 1]; ++e)
      if (partner[e] == b) return true;
    return false;
  };
  // Per particle: the partners' entries it lacks (the entry, the partner's id).
  std::vector<std::vector<std::pair<std::uint64_t, std::int64_t>>> lacks(N);
  bool any = false;
  for (std::size_t a = 0; a < N; ++a)
    for (std::uint64_t e = off[a]; e < off[a + 1]; ++e) {
      const auto it = index.find(partner[e]);
      if (it != index.end() && !has(it->second, id[a])) lacks[it->second].emplace_back(e, id[a]), any = true;
    }
  if (!any) return;
  std::vector<std::uint64_t> off2(N + 1, 0);
  std::vector<std::int64_t> partner2;
  std::vector<double> shear2;
  for (std::size_t a = 0; a < N; ++a) {
    for (std::uint64_t e = off[a]; e < off[a + 1]; ++e) {
      partner2.push_back(partner[e]);
      if (hw) shear2.insert(shear2.end(), &shear[hw * e], &shear[hw * e] + hw);
    }
    for (const auto& [e, from] : lacks[a]) {
      partner2.push_back(from);
      for (std::size_t q = 0; q < hw; ++q) shear2.push_back((q < 3 ? -1.0 : 1.0) * shear[hw * e + q]);
    }
    off2[a + 1] = partner2.size();
  }
  off.swap(off2), partner.swap(partner2), shear.swap(shear2);
}

// What must match between the run that wrote a checkpoint and the one that resumes it (not the rank count).
std::string fingerprint(const EngineConfig& c) {
  std::string s =
      fmt::format("law={} kn={} kt={} gamma_n={} gamma_t={} mu={} dt={} gravity={} skin={} reorder_every={}",
                  contact_law_key(c), c.contact.kn, c.contact.kt, c.contact.gamma_n, c.contact.gamma_t,
                  c.contact.mu, c.dt, c.gravity, c.skin, c.reorder_every);
  if (c.neighbor_list == EngineConfig::NeighborListKind::Full) s += " neighbor_list=full";  // another sum order
  if (c.law == NormalLaw::HertzMaterial)
    s += fmt::format(" E={} nu={} e={} mu_m={} xgt={}", c.material.youngs_modulus, c.material.poisson_ratio,
                     c.material.restitution, c.material.mu, c.material.tangential_damping);
  if (c.rolling.on)  // contact/RollingSds.hpp (the law key says rolling_sds too)
    s += fmt::format(" k_roll={} gamma_roll={} mu_roll={}", c.rolling.k_roll, c.rolling.gamma_roll,
                     c.rolling.mu_roll);
  for (const auto& w : c.walls) s += fmt::format(" wall({},{},{})", w.axis, w.position, w.particles_above);
  for (const auto& b : c.blocks)
    s += fmt::format(" block({},{},{},{},{},{})", b.lo[0], b.hi[0], b.lo[1], b.hi[1], b.lo[2], b.hi[2]);
  if (c.restriction) {
    const auto& r = *c.restriction;
    s +=
        fmt::format(" restriction({},{},{},{},{},{};{},{},{})", r[0][0], r[0][1], r[1][0], r[1][1], r[2][0],
                    r[2][1], c.restriction_velocity[0], c.restriction_velocity[1], c.restriction_velocity[2]);
  }
  return s;
}

// 2: per-particle histories, rank-count independent (`mass`, `frozen`); 3: the inverse masses the engine keeps
// (`inv_mass`, 0 for a frozen particle, and `unit_density`: State.hpp) instead of `mass` and `frozen`. Both are
// read.
constexpr std::int64_t kEngineFormat = 3;

template <class T>
MPI_Datatype mpi_type() {
  if constexpr (std::is_same_v<T, double>) return MPI_DOUBLE;
  if constexpr (std::is_same_v<T, std::int64_t>) return MPI_INT64_T;
  if constexpr (std::is_same_v<T, std::uint32_t>) return MPI_UINT32_T;
  if constexpr (std::is_same_v<T, std::uint8_t>) return MPI_UINT8_T;
}

// Concatenates every rank's `mine` on rank 0 (rank order); serial: the vector itself.
template <class T>
std::vector<T> gather0(MPI_Comm comm, int size, int rank, const std::vector<T>& mine) {
  if (size == 1) return mine;
  const auto S = static_cast<std::size_t>(size);
  int n = static_cast<int>(mine.size());
  std::vector<int> counts(S), displ(S);
  MPI_Gather(&n, 1, MPI_INT, counts.data(), 1, MPI_INT, 0, comm);
  int total = 0;
  for (std::size_t r = 0; r < S; ++r) displ[r] = total, total += counts[r];
  std::vector<T> all(rank == 0 ? static_cast<std::size_t>(total) : 0);
  MPI_Gatherv(mine.data(), n, mpi_type<T>(), all.data(), counts.data(), displ.data(), mpi_type<T>(), 0, comm);
  return all;
}
}  // namespace

void Engine::save(schema::CheckpointWriter& out) const {
  save(&out);
}

void Engine::save(schema::CheckpointWriter* out) const {
  auto& I = *impl_;
  I.s.take_edits();  // masses and frozen flags changed by hand (mutable_particles) are saved as such
  const auto& p = I.s.p;
  const std::size_t n = I.s.nlocal;
  auto local = [&](const auto& v) {
    using T = typename std::decay_t<decltype(v)>::value_type;
    return gather0(I.domain.comm, I.domain.size, I.domain.rank,
                   std::vector<T>(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(n)));
  };
  const Histories h = I.collect_histories();
  std::vector<std::uint32_t> hcount(n);
  for (std::size_t i = 0; i < n; ++i) hcount[i] = static_cast<std::uint32_t>(h.of(i));
  std::vector<std::int64_t> counts = gather0(I.domain.comm, I.domain.size, I.domain.rank,
                                             std::vector<std::int64_t>{static_cast<std::int64_t>(n)});
  std::uint64_t c2 = I.contacts2;
  if (I.domain.parallel())
    MPI_Reduce(I.domain.rank == 0 ? MPI_IN_PLACE : &c2, &c2, 1, MPI_UINT64_T, MPI_SUM, 0, I.domain.comm);

  // Collective part first (every rank), then rank 0 writes.
  std::vector<std::int64_t> id = local(p.id);
  std::vector<double> radius = local(p.radius), inv_mass = local(I.s.inv_mass);
  std::vector<std::vector<double>> dyn;
  for (const auto* v : dynamic_arrays(p)) dyn.push_back(local(*v));
  // The reference positions as the run uses them (q r exactly, or doubles: RebuildReference::positions), so
  // that set() on them gives back the same reference.
  const auto& ref = I.list.reference;
  std::vector<double> rx(ref.size()), ry(ref.size()), rz(ref.size());
  ref.positions(p.x.data(), p.y.data(), p.z.data(), ref.size(), rx.data(), ry.data(), rz.data());
  std::vector<double> x0 = local(rx), y0 = local(ry), z0 = local(rz);
  // Wall and block histories as dense arrays (hw = 3 or 6 per particle and body, zero where not touching;
  // bodies in order, each over every rank's particles): the format does not depend on how the engine stores
  // them.
  auto gather_bodies = [&](std::size_t first, std::size_t count) {
    std::vector<double> flat;
    const unsigned hw = I.hw;
    if (!hw) return flat;
    for (std::size_t k = first; k < first + count; ++k) {
      std::vector<double> dense(hw * n, 0.0);
      for (std::size_t i = 0; i < n; ++i)
        for (std::uint32_t e = h.body_offset[i]; e < h.body_offset[i + 1]; ++e)
          if (h.body[e] == k)
            for (unsigned q = 0; q < hw; ++q) dense[hw * i + q] = h.body_shear[hw * e + q];
      std::vector<double> all = gather0(I.domain.comm, I.domain.size, I.domain.rank, dense);
      flat.insert(flat.end(), all.begin(), all.end());
    }
    return flat;
  };
  std::vector<double> ws = gather_bodies(0, I.c.walls.size()),
                      bs = gather_bodies(I.c.walls.size(), I.c.blocks.size());
  std::vector<std::uint32_t> hc = gather0(I.domain.comm, I.domain.size, I.domain.rank, hcount);
  std::vector<std::int64_t> hp = gather0(I.domain.comm, I.domain.size, I.domain.rank, h.partner);
  std::vector<double> hs = gather0(I.domain.comm, I.domain.size, I.domain.rank, h.shear);
  if (I.domain.rank != 0) return;
  if (!out) throw RuntimeFailure("Engine::save: rank 0 needs a checkpoint writer");
  out->text("engine_config", fingerprint(I.c));
  out->scalar("engine_format", kEngineFormat);
  out->scalar("steps", I.steps);
  out->scalar("time", I.t);
  out->scalar("set_up", std::int64_t{I.set_up});
  out->scalar("dirty", std::int64_t{I.dirty});
  out->scalar("rebuilds", static_cast<std::int64_t>(I.rebuilds));
  out->scalar("reorders", static_cast<std::int64_t>(I.reorders));
  out->scalar("rebalances", static_cast<std::int64_t>(I.domain.rebalances));
  out->scalar("contacts2", static_cast<std::int64_t>(c2));
  out->scalar("ranks", std::int64_t{I.domain.size});
  for (int a = 0; a < 3; ++a) {
    out->scalar(fmt::format("grid_{}", "xyz"[a]), std::int64_t{I.domain.dims[static_cast<std::size_t>(a)]});
    out->put(fmt::format("cuts_{}", "xyz"[a]), I.domain.cuts[static_cast<std::size_t>(a)]);
  }
  out->put("rank_counts", counts);
  out->put("id", id);
  out->scalar("unit_density", std::int64_t{I.s.unit_density});
  out->put("radius", radius);
  out->put("inv_mass", inv_mass);
  for (int k = 0; k < 15; ++k) out->put(kDynamicNames[k], dyn[static_cast<std::size_t>(k)]);
  out->put("x0", x0), out->put("y0", y0), out->put("z0", z0);
  out->put("wall_shear", ws);
  out->put("block_shear", bs);
  out->put("history_count", hc);
  out->put("history_partner", hp);
  out->put("history_shear", hs);
}

Engine Engine::restore(const schema::CheckpointReader& in, EngineConfig config) {
  const std::string want = fingerprint(config), have = in.text("engine_config");
  if (want != have)
    throw InputError(in.path(), "engine configuration", "the checkpoint was written with '" + have + "'",
                     "the same configuration as the resumed scene: '" + want + "'");
  const std::int64_t format = in.scalar_int("engine_format");
  if (format != kEngineFormat && format != 2)
    throw InputError(in.path(), "engine_format", std::to_string(format),
                     fmt::format("2 or {} (written by this granflow version)", kEngineFormat));
  auto bad = [&](const std::string& field, const std::string& what, const std::string& allowed) {
    return InputError(in.path(), field, what, allowed);
  };
  // The whole state, as every rank sees it.
  Particles all;
  all.id = in.int64s("id");
  all.radius = in.doubles("radius");
  // Format 3: the inverse masses as the run kept them (bit for bit), the masses and frozen flags derived
  // (State::mass) for the validation; format 2: masses and frozen flags.
  std::vector<double> inv_mass;
  bool unit = true;
  if (format == 2) {
    all.frozen = in.uint8s("frozen");
    all.mass = in.doubles("mass");
  } else {
    inv_mass = in.doubles("inv_mass");
    unit = in.scalar_int("unit_density") != 0;
    if (inv_mass.size() != all.id.size())
      throw bad("/arrays/inv_mass", "has the wrong length", std::to_string(all.id.size()));
    for (std::size_t i = 0; i < inv_mass.size(); ++i) {
      if (!(inv_mass[i] >= 0 && std::isfinite(inv_mass[i])))
        throw bad("/arrays/inv_mass", fmt::format("{} at index {}", inv_mass[i], i),
                  ">= 0 and finite (1/m; 0: frozen)");
      all.frozen.push_back(inv_mass[i] == 0 ? 1 : 0);
      all.mass.push_back(engine::state_mass(unit, all.radius[i], inv_mass[i]));
    }
  }
  auto dyn = dynamic_arrays(all);
  for (int k = 0; k < 15; ++k) *dyn[static_cast<std::size_t>(k)] = in.doubles(kDynamicNames[k]);
  const std::size_t N = all.id.size();
  for (int k = 0; k < 15; ++k)
    if (dyn[static_cast<std::size_t>(k)]->size() != N)
      throw bad(std::string("/arrays/") + kDynamicNames[k], "has the wrong length", std::to_string(N));
  if (all.frozen.size() != N || all.radius.size() != N || all.mass.size() != N)
    throw bad("/arrays/frozen, radius, mass", "have the wrong length", std::to_string(N));
  const std::vector<double> x0 = in.doubles("x0"), y0 = in.doubles("y0"), z0 = in.doubles("z0");
  const std::vector<double> ws = in.doubles("wall_shear"), bs = in.doubles("block_shear");
  const std::vector<std::uint32_t> hc = in.uint32s("history_count");
  std::vector<std::int64_t> hp = in.int64s("history_partner");
  std::vector<double> hs = in.doubles("history_shear");
  const std::vector<std::int64_t> counts = in.int64s("rank_counts");
  if (x0.size() != N || y0.size() != N || z0.size() != N)
    throw bad("/arrays/x0, y0, z0", "have the wrong length", std::to_string(N));
  const std::size_t hw = contact_history_width(config);  // 0, 3 or 6 (a rolling model)
  const std::size_t nw = hw ? config.walls.size() : 0, nb = hw ? config.blocks.size() : 0;
  if (ws.size() != hw * N * nw)
    throw bad("/arrays/wall_shear", fmt::format("{} values", ws.size()), std::to_string(hw * N * nw));
  if (bs.size() != hw * N * nb)
    throw bad("/arrays/block_shear", fmt::format("{} values", bs.size()), std::to_string(hw * N * nb));
  std::vector<std::uint64_t> hoff(N + 1, 0);
  if (hc.size() != N) throw bad("/arrays/history_count", "has the wrong length", std::to_string(N));
  for (std::size_t i = 0; i < N; ++i) hoff[i + 1] = hoff[i] + hc[i];
  if (hp.size() != hoff[N] || hs.size() != hw * hoff[N])
    throw bad("/arrays/history_*", "inconsistent contact histories", "a complete checkpoint");
  complete_mirrors(all.id, hoff, hp, hs, hw);
  std::int64_t sum = 0;
  bool negative = false;
  for (std::int64_t v : counts) sum += v, negative = negative || v < 0;
  if (negative || sum != static_cast<std::int64_t>(N))
    throw bad("/arrays/rank_counts", "do not add up to the particles", std::to_string(N));

  Engine e(Particles{}, config);  // validates the configuration and sets up the domain
  auto& I = *e.impl_;
  engine::validate_particles(all, config, in.path());
  engine::zero_frozen(all);
  I.s.adopt(all, format == 2 ? engine::unit_density_masses(all) : unit);
  if (format != 2) I.s.inv_mass = inv_mass;  // as the run kept them, bit for bit
  I.s.nlocal = N;
  // Same rank count and grid: each rank takes back its own block in its order, with the cuts it had (bit for
  // bit). Otherwise: cut the stored state afresh and take what lies in our box.
  bool same =
      static_cast<std::int64_t>(counts.size()) == I.domain.size && in.scalar_int("ranks") == I.domain.size;
  for (int a = 0; a < 3; ++a)
    same =
        same && in.scalar_int(fmt::format("grid_{}", "xyz"[a])) == I.domain.dims[static_cast<std::size_t>(a)];
  std::vector<std::uint32_t> mine;
  if (same) {
    std::size_t first = 0;
    for (int r = 0; r < I.domain.rank; ++r)
      first += static_cast<std::size_t>(counts[static_cast<std::size_t>(r)]);
    for (std::size_t k = 0; k < static_cast<std::size_t>(counts[static_cast<std::size_t>(I.domain.rank)]);
         ++k)
      mine.push_back(static_cast<std::uint32_t>(first + k));
    for (int a = 0; a < 3; ++a) {
      I.domain.cuts[static_cast<std::size_t>(a)] = in.doubles(fmt::format("cuts_{}", "xyz"[a]));
      if (I.domain.cuts[static_cast<std::size_t>(a)].size() !=
          static_cast<std::size_t>(I.domain.dims[static_cast<std::size_t>(a)]) + 1)
        throw bad(fmt::format("/arrays/cuts_{}", "xyz"[a]), "has the wrong length",
                  "ranks along the axis + 1");
    }
    I.domain.cuts_changed();  // no partners known yet: the first migration goes to every rank
  } else {
    I.domain.balance_cuts(I.s, true);
    for (std::size_t i = 0; i < N; ++i)
      if (!I.domain.parallel() || I.domain.owner_of(all.x[i], all.y[i], all.z[i]) == I.domain.rank)
        mine.push_back(static_cast<std::uint32_t>(i));
  }
  I.rmax = 0;
  for (double r : all.radius) I.rmax = std::max(I.rmax, r);  // every rank has every particle here
  I.s.permute(mine);
  I.s.nlocal = mine.size();
  const std::size_t n = I.s.nlocal;
  // The reference positions: a checkpoint of this version holds the run's own (q r, or doubles), from which
  // set() gives back the run's reference (RebuildReference); an older one's (floats widened, or the exact
  // positions) are rounded to the quantum as a fresh reference would be, with the same conservative bound.
  // Without the same grid the reference is taken afresh (restore_build).
  {
    std::vector<double> rx(n), ry(n), rz(n);
    for (std::size_t k = 0; k < n; ++k) rx[k] = x0[mine[k]], ry[k] = y0[mine[k]], rz[k] = z0[mine[k]];
    I.list.reference.set(rx.data(), ry.data(), rz.data(), n, I.c.skin);
  }
  // Pair histories, and the nonzero wall and block springs (walls first, then blocks) as body histories.
  Histories h;
  h.body_offset.reserve(n + 1);
  for (std::size_t k = 0; k < n; ++k) {
    for (std::uint64_t e2 = hoff[mine[k]]; e2 < hoff[mine[k] + 1]; ++e2) {
      h.partner.push_back(hp[e2]);
      if (hw) h.shear.insert(h.shear.end(), &hs[hw * e2], &hs[hw * e2] + hw);
    }
    h.offset.push_back(static_cast<std::uint32_t>(h.partner.size()));
    for (std::size_t b = 0; b < nw + nb; ++b) {
      const double* q = b < nw ? &ws[hw * N * b + hw * mine[k]] : &bs[hw * N * (b - nw) + hw * mine[k]];
      if (std::any_of(q, q + hw, [](double v) { return v != 0.0; })) {
        h.body.push_back(static_cast<std::uint32_t>(b));
        h.body_shear.insert(h.body_shear.end(), q, q + hw);
      }
    }
    h.body_offset.push_back(static_cast<std::uint32_t>(h.body.size()));
  }
  I.steps = in.scalar_int("steps");
  I.t = in.scalar_double("time");
  I.set_up = in.scalar_int("set_up") != 0;
  I.dirty = in.scalar_int("dirty") != 0;
  I.rebuilds = static_cast<std::size_t>(in.scalar_int("rebuilds"));
  I.reorders = static_cast<std::size_t>(in.scalar_int("reorders"));
  I.domain.rebalances = static_cast<std::size_t>(in.scalar_int("rebalances"));
  I.restore_build(h, same);
  // The touching count of the last force evaluation (for contact_count() before the next step).
  I.contacts2 = I.domain.rank == 0 ? static_cast<std::size_t>(in.scalar_int("contacts2")) : 0;
  return e;
}

}  // namespace granflow::simulation
