#include "granflow/simulation/Engine.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <cmath>

#include "granflow/schema/Checkpoint.hpp"
#include "granflow/schema/Error.hpp"

namespace granflow::simulation {

struct Engine::Impl {
  Particles p;
  EngineConfig c;
  bool friction = false;
  double t = 0;
  std::int64_t steps = 0;
  bool set_up = false, dirty = true;
  std::size_t rebuilds = 0, contacts = 0, reorders = 0;

  // Half neighbour list (j > i), CSR, with the partner's id so histories survive rebuilds.
  std::vector<std::uint32_t> nl_offset, nl_j;
  std::vector<std::int64_t> nl_jid;
  std::vector<double> nl_shear;  // 3 per entry, only with friction
  std::vector<std::uint8_t> nl_touch;
  std::vector<double> x0, y0, z0;  // positions at the last build
  // Old index of each particle since the last build, when particles were removed (empty: unchanged).
  std::vector<std::uint32_t> remap;
  // Wall contact histories, per wall: 3 doubles and a touch flag per particle (only with friction).
  std::vector<std::vector<double>> wall_shear;
  std::vector<std::vector<double>> block_shear;  // the same for blocks

  // Cell binning scratch.
  std::vector<std::uint32_t> cell_start, cell_items, cell_of;

  void build_neighbors();
  void reorder_by_cell(double cell, const double* lo, std::int64_t ny, std::int64_t nz);
  template <class Normal, bool kFriction>
  void forces(bool update_history);
  void compute_forces(bool update_history) {
    if (c.law == NormalLaw::Hooke) {
      friction ? forces<HookeNormal, true>(update_history) : forces<HookeNormal, false>(update_history);
    } else {
      friction ? forces<HertzNormal, true>(update_history) : forces<HertzNormal, false>(update_history);
    }
  }
  void initial_integrate();
  void final_integrate();
  bool needs_rebuild() const;
};

namespace {
void require(bool ok, const char* field, double value, const char* allowed) {
  if (!ok) throw InputError("engine configuration", field, fmt::format("{}", value), allowed);
}
}  // namespace

Engine::Engine(Particles particles, EngineConfig config) : impl_(std::make_unique<Impl>()) {
  auto& I = *impl_;
  I.p = std::move(particles);
  I.c = std::move(config);
  const auto& k = I.c.contact;
  require(std::isfinite(k.kn) && k.kn > 0, "contact.kn", k.kn, "> 0 (m g / d)");
  require(std::isfinite(k.kt) && k.kt >= 0, "contact.kt", k.kt, ">= 0 (m g / d)");
  require(std::isfinite(k.gamma_n) && k.gamma_n >= 0, "contact.gamma_n", k.gamma_n, ">= 0 (1/tau)");
  require(std::isfinite(k.gamma_t) && k.gamma_t >= 0, "contact.gamma_t", k.gamma_t, ">= 0 (1/tau)");
  require(std::isfinite(k.mu) && k.mu >= 0, "contact.mu", k.mu, ">= 0");
  require(std::isfinite(I.c.dt) && I.c.dt > 0, "dt", I.c.dt, "> 0 (tau)");
  require(std::isfinite(I.c.gravity), "gravity", I.c.gravity, "a finite number (g)");
  require(std::isfinite(I.c.skin) && I.c.skin > 0, "neighbor.skin", I.c.skin, "> 0 (d)");
  for (const auto& w : I.c.walls) require(w.axis >= 0 && w.axis < 3, "wall.axis", w.axis, "x, y or z");
  for (std::size_t i = 0; i < I.p.size(); ++i) {
    require(I.p.radius[i] > 0 && std::isfinite(I.p.radius[i]), "particle diameter", 2 * I.p.radius[i],
            "> 0 (d)");
    for (double v :
         {I.p.x[i], I.p.y[i], I.p.z[i], I.p.vx[i], I.p.vy[i], I.p.vz[i], I.p.wx[i], I.p.wy[i], I.p.wz[i]})
      require(std::isfinite(v), "particle state", v, "finite positions and velocities");
  }
  I.friction = k.mu > 0 && k.kt > 0;
  for (const auto& b : I.c.blocks)
    for (int a = 0; a < 3; ++a)
      require(b.lo[a] < b.hi[a], "block extent", b.hi[a] - b.lo[a], "> 0 on every axis");
  if (I.friction) {
    I.wall_shear.assign(I.c.walls.size(), std::vector<double>(3 * I.p.size(), 0.0));
    I.block_shear.assign(I.c.blocks.size(), std::vector<double>(3 * I.p.size(), 0.0));
  }
  I.build_neighbors();  // so that energies() sees the initial contacts
}

Engine::~Engine() = default;
Engine::Engine(Engine&&) noexcept = default;
Engine& Engine::operator=(Engine&&) noexcept = default;

const Particles& Engine::particles() const {
  return impl_->p;
}
Particles& Engine::mutable_particles() {
  return impl_->p;
}
void Engine::invalidate() {
  impl_->dirty = true;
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
std::size_t Engine::contact_count() const {
  return impl_->contacts;
}
std::size_t Engine::neighbor_rebuilds() const {
  return impl_->rebuilds;
}
std::size_t Engine::reorders() const {
  return impl_->reorders;
}

std::size_t Engine::memory_bytes() const {
  const auto& I = *impl_;
  auto bytes = [](const auto& v) { return v.capacity() * sizeof(v[0]); };
  const auto& p = I.p;
  std::size_t b = bytes(p.id) + bytes(p.frozen) + bytes(p.radius) + bytes(p.mass);
  for (const auto* v :
       {&p.x, &p.y, &p.z, &p.vx, &p.vy, &p.vz, &p.wx, &p.wy, &p.wz, &p.fx, &p.fy, &p.fz, &p.tx, &p.ty, &p.tz})
    b += bytes(*v);
  b += bytes(I.nl_offset) + bytes(I.nl_j) + bytes(I.nl_jid) + bytes(I.nl_shear) + bytes(I.nl_touch);
  b += bytes(I.x0) + bytes(I.y0) + bytes(I.z0) + bytes(I.remap);
  for (const auto& w : I.wall_shear) b += bytes(w);
  for (const auto& w : I.block_shear) b += bytes(w);
  b += bytes(I.cell_start) + bytes(I.cell_items) + bytes(I.cell_of);
  return b;
}

// Sorts particles by the cell they are in (x-major), carrying the per-particle wall/block histories and
// composing `remap` so the neighbour-list histories can still be found.
void Engine::Impl::reorder_by_cell(double cell, const double* lo, std::int64_t ny, std::int64_t nz) {
  const std::size_t n = p.size();
  std::vector<std::uint64_t> key(n);
  for (std::size_t i = 0; i < n; ++i) {
    const auto a = static_cast<std::uint64_t>(std::max(0.0, (p.x[i] - lo[0]) / cell));
    const auto b = static_cast<std::uint64_t>(std::max(0.0, (p.y[i] - lo[1]) / cell));
    const auto d = static_cast<std::uint64_t>(std::max(0.0, (p.z[i] - lo[2]) / cell));
    key[i] = (a * static_cast<std::uint64_t>(ny) + b) * static_cast<std::uint64_t>(nz) + d;
  }
  std::vector<std::uint32_t> order(n);
  for (std::size_t i = 0; i < n; ++i) order[i] = static_cast<std::uint32_t>(i);
  std::stable_sort(order.begin(), order.end(),
                   [&](std::uint32_t u, std::uint32_t v) { return key[u] < key[v]; });
  p.permute(order);
  for (auto* set : {&wall_shear, &block_shear})
    for (auto& ws : *set) {
      std::vector<double> t(3 * n);
      for (std::size_t k = 0; k < n; ++k)
        for (int c = 0; c < 3; ++c) t[3 * k + c] = ws[3 * order[k] + c];
      ws.swap(t);
    }
  std::vector<std::uint32_t> composed(n);
  for (std::size_t k = 0; k < n; ++k) composed[k] = remap.empty() ? order[k] : remap[order[k]];
  remap.swap(composed);
  ++reorders;
}

void Engine::Impl::build_neighbors() {
  const std::size_t n = p.size();
  ++rebuilds;
  dirty = false;
  // Old list, to carry contact histories over.
  std::vector<std::uint32_t> old_offset;
  std::vector<std::int64_t> old_jid;
  std::vector<double> old_shear;
  std::vector<std::uint8_t> old_touch;
  old_offset.swap(nl_offset), old_jid.swap(nl_jid), old_shear.swap(nl_shear), old_touch.swap(nl_touch);
  nl_j.clear();
  nl_offset.assign(n + 1, 0);
  if (n == 0) return;

  double lo[3] = {p.x[0], p.y[0], p.z[0]}, hi[3] = {p.x[0], p.y[0], p.z[0]}, rmax = 0;
  for (std::size_t i = 0; i < n; ++i) {
    lo[0] = std::min(lo[0], p.x[i]), hi[0] = std::max(hi[0], p.x[i]);
    lo[1] = std::min(lo[1], p.y[i]), hi[1] = std::max(hi[1], p.y[i]);
    lo[2] = std::min(lo[2], p.z[i]), hi[2] = std::max(hi[2], p.z[i]);
    rmax = std::max(rmax, p.radius[i]);
  }
  // Cells at least as large as the largest cutoff (2 r_max + skin), and not more cells than ~2 per particle.
  double cell = 2 * rmax + c.skin;
  auto dims = [&](double h, int a) {
    return std::max<std::int64_t>(1, static_cast<std::int64_t>((hi[a] - lo[a]) / h) + 1);
  };
  while (static_cast<double>(dims(cell, 0)) * static_cast<double>(dims(cell, 1)) *
             static_cast<double>(dims(cell, 2)) >
         2.0 * static_cast<double>(n) + 27)
    cell *= 1.26;
  const std::int64_t nx = dims(cell, 0), ny = dims(cell, 1), nz = dims(cell, 2);
  if (c.reorder_every > 0 && rebuilds % static_cast<std::size_t>(c.reorder_every) == 1 && rebuilds > 1)
    reorder_by_cell(cell, lo, ny, nz);
  const auto ncell = static_cast<std::size_t>(nx * ny * nz);
  auto cidx = [&](std::int64_t a, std::int64_t b, std::int64_t d) {
    return static_cast<std::size_t>((a * ny + b) * nz + d);
  };
  auto coord = [&](double v, int a, std::int64_t m) {
    return std::clamp<std::int64_t>(static_cast<std::int64_t>((v - lo[a]) / cell), 0, m - 1);
  };
  cell_of.resize(n);
  cell_start.assign(ncell + 1, 0);
  for (std::size_t i = 0; i < n; ++i) {
    cell_of[i] =
        static_cast<std::uint32_t>(cidx(coord(p.x[i], 0, nx), coord(p.y[i], 1, ny), coord(p.z[i], 2, nz)));
    ++cell_start[cell_of[i] + 1];
  }
  for (std::size_t k = 0; k < ncell; ++k) cell_start[k + 1] += cell_start[k];
  cell_items.resize(n);
  {
    std::vector<std::uint32_t> fill(cell_start.begin(), cell_start.end() - 1);
    for (std::size_t i = 0; i < n; ++i) cell_items[fill[cell_of[i]]++] = static_cast<std::uint32_t>(i);
  }

  for (std::size_t i = 0; i < n; ++i) {
    const std::int64_t a = coord(p.x[i], 0, nx), b = coord(p.y[i], 1, ny), d = coord(p.z[i], 2, nz);
    for (std::int64_t da = std::max<std::int64_t>(a - 1, 0); da <= std::min(a + 1, nx - 1); ++da)
      for (std::int64_t db = std::max<std::int64_t>(b - 1, 0); db <= std::min(b + 1, ny - 1); ++db)
        for (std::int64_t dd = std::max<std::int64_t>(d - 1, 0); dd <= std::min(d + 1, nz - 1); ++dd) {
          const std::size_t cc = cidx(da, db, dd);
          for (std::uint32_t k = cell_start[cc]; k < cell_start[cc + 1]; ++k) {
            const std::uint32_t j = cell_items[k];
            if (j <= i || (p.frozen[i] && p.frozen[j])) continue;
            const double dx = p.x[i] - p.x[j], dy = p.y[i] - p.y[j], dz = p.z[i] - p.z[j];
            const double cut = p.radius[i] + p.radius[j] + c.skin;
            if (dx * dx + dy * dy + dz * dz < cut * cut) nl_j.push_back(j);
          }
        }
    // Deterministic order within a particle's list (independent of cell traversal).
    std::sort(nl_j.begin() + nl_offset[i], nl_j.end());
    nl_offset[i + 1] = static_cast<std::uint32_t>(nl_j.size());
  }
  const std::size_t m = nl_j.size();
  nl_jid.resize(m);
  for (std::size_t k = 0; k < m; ++k) nl_jid[k] = p.id[nl_j[k]];
  nl_touch.assign(m, 0);
  if (friction) nl_shear.assign(3 * m, 0.0);
  // Carry histories of pairs that were in contact. A pair (i, j), i < j, was in the list of the old index of
  // i (removals keep the order of the others, so old(i) < old(j)).
  if (!old_offset.empty()) {
    for (std::size_t i = 0; i < n; ++i) {
      const std::size_t oi = remap.empty() ? i : remap[i];
      if (oi + 1 >= old_offset.size()) continue;  // a particle added since the last build: no history
      for (std::uint32_t k = nl_offset[i]; k < nl_offset[i + 1]; ++k) {
        bool found = false;
        for (std::uint32_t o = old_offset[oi]; o < old_offset[oi + 1] && !found; ++o)
          if (old_jid[o] == nl_jid[k]) {
            nl_touch[k] = old_touch[o];
            if (friction)
              for (int cpt = 0; cpt < 3; ++cpt) nl_shear[3 * k + cpt] = old_shear[3 * o + cpt];
            found = true;
          }
        if (found) continue;
        // After a reorder the pair may have been stored the other way round, on the partner's list, with the
        // spring seen from the other side (del = x_j - x_i): negate it.
        const std::size_t j = nl_j[k];
        const std::size_t oj = remap.empty() ? j : remap[j];
        if (oj + 1 >= old_offset.size()) continue;
        for (std::uint32_t o = old_offset[oj]; o < old_offset[oj + 1]; ++o)
          if (old_jid[o] == p.id[i]) {
            nl_touch[k] = old_touch[o];
            if (friction)
              for (int cpt = 0; cpt < 3; ++cpt) nl_shear[3 * k + cpt] = -old_shear[3 * o + cpt];
            break;
          }
      }
    }
  }
  remap.clear();
  x0 = p.x, y0 = p.y, z0 = p.z;  // displacements for the next rebuild are measured from here
}

bool Engine::Impl::needs_rebuild() const {
  const double lim = 0.25 * c.skin * c.skin;
  for (std::size_t i = 0; i < p.size(); ++i) {
    const double dx = p.x[i] - x0[i], dy = p.y[i] - y0[i], dz = p.z[i] - z0[i];
    if (dx * dx + dy * dy + dz * dz > lim) return true;
  }
  return false;
}

template <class Normal, bool kFriction>
void Engine::Impl::forces(bool update_history) {
  const std::size_t n = p.size();
  std::fill(p.fx.begin(), p.fx.end(), 0.0), std::fill(p.fy.begin(), p.fy.end(), 0.0);
  std::fill(p.fz.begin(), p.fz.end(), 0.0), std::fill(p.tx.begin(), p.tx.end(), 0.0);
  std::fill(p.ty.begin(), p.ty.end(), 0.0), std::fill(p.tz.begin(), p.tz.end(), 0.0);
  std::size_t touching = 0;
  const ContactParameters& k = c.contact;
  ContactInput in{};
  ContactOutput out{};
  in.dt = c.dt;
  in.update_history = update_history;
  double dummy[3] = {0, 0, 0};

  for (std::size_t i = 0; i < n; ++i) {
    const double ri = p.radius[i], mi = p.mass[i];
    for (std::uint32_t e = nl_offset[i]; e < nl_offset[i + 1]; ++e) {
      const std::uint32_t j = nl_j[e];
      in.del[0] = p.x[i] - p.x[j], in.del[1] = p.y[i] - p.y[j], in.del[2] = p.z[i] - p.z[j];
      in.rsq = in.del[0] * in.del[0] + in.del[1] * in.del[1] + in.del[2] * in.del[2];
      in.radsum = ri + p.radius[j];
      if (in.rsq >= in.radsum * in.radsum) {
        if (nl_touch[e]) {  // the contact just ended: its history ends with it (no write for pairs apart)
          nl_touch[e] = 0;
          if constexpr (kFriction) nl_shear[3 * e] = nl_shear[3 * e + 1] = nl_shear[3 * e + 2] = 0.0;
        }
        continue;
      }
      nl_touch[e] = 1;
      ++touching;
      const double mj = p.mass[j];
      in.meff = p.frozen[i] ? mj : p.frozen[j] ? mi : mi * mj / (mi + mj);
      in.vr[0] = p.vx[i] - p.vx[j], in.vr[1] = p.vy[i] - p.vy[j], in.vr[2] = p.vz[i] - p.vz[j];
      const double rinv = 1.0 / std::sqrt(std::max(in.rsq, 1e-300));
      const double rj = p.radius[j];
      in.wr[0] = (ri * p.wx[i] + rj * p.wx[j]) * rinv;
      in.wr[1] = (ri * p.wy[i] + rj * p.wy[j]) * rinv;
      in.wr[2] = (ri * p.wz[i] + rj * p.wz[j]) * rinv;
      evaluate_contact<Normal, kFriction>(k, in, kFriction ? &nl_shear[3 * e] : dummy, out);
      p.fx[i] += out.force[0], p.fy[i] += out.force[1], p.fz[i] += out.force[2];
      p.fx[j] -= out.force[0], p.fy[j] -= out.force[1], p.fz[j] -= out.force[2];
      if constexpr (kFriction) {
        p.tx[i] -= ri * out.tor[0], p.ty[i] -= ri * out.tor[1], p.tz[i] -= ri * out.tor[2];
        p.tx[j] -= rj * out.tor[0], p.ty[j] -= rj * out.tor[1], p.tz[j] -= rj * out.tor[2];
      }
    }
  }

  // Walls: the pair law with the wall at rest, m_eff = m_i, radsum = r_i (LAMMPS fix wall/gran).
  for (std::size_t w = 0; w < c.walls.size(); ++w) {
    const PlaneWall& wall = c.walls[w];
    const std::vector<double>& coord = wall.axis == 0 ? p.x : wall.axis == 1 ? p.y : p.z;
    for (std::size_t i = 0; i < n; ++i) {
      if (p.frozen[i]) continue;
      const double dist = wall.particles_above ? coord[i] - wall.position : wall.position - coord[i];
      double* shear = kFriction ? &wall_shear[w][3 * i] : dummy;
      const double ri = p.radius[i];
      if (dist > ri) {
        if constexpr (kFriction) shear[0] = shear[1] = shear[2] = 0.0;
        continue;
      }
      ++touching;
      in.del[0] = in.del[1] = in.del[2] = 0.0;
      in.del[wall.axis] = wall.particles_above ? dist : -dist;
      in.rsq = dist * dist;
      in.radsum = ri;
      in.meff = p.mass[i];
      in.vr[0] = p.vx[i], in.vr[1] = p.vy[i], in.vr[2] = p.vz[i];
      const double rinv = 1.0 / std::max(std::fabs(dist), 1e-300);
      in.wr[0] = ri * p.wx[i] * rinv, in.wr[1] = ri * p.wy[i] * rinv, in.wr[2] = ri * p.wz[i] * rinv;
      evaluate_contact<Normal, kFriction>(k, in, shear, out);
      p.fx[i] += out.force[0], p.fy[i] += out.force[1], p.fz[i] += out.force[2];
      if constexpr (kFriction)
        p.tx[i] -= ri * out.tor[0], p.ty[i] -= ri * out.tor[1], p.tz[i] -= ri * out.tor[2];
    }
  }

  // Blocks: contact with the nearest point of the block (faces, edges, corners alike).
  for (std::size_t b = 0; b < c.blocks.size(); ++b) {
    const Block& blk = c.blocks[b];
    for (std::size_t i = 0; i < n; ++i) {
      if (p.frozen[i]) continue;
      const double ri = p.radius[i];
      const double pos[3] = {p.x[i], p.y[i], p.z[i]};
      double d[3];
      bool inside = true;
      for (int a = 0; a < 3; ++a) {
        const double q = std::clamp(pos[a], blk.lo[a], blk.hi[a]);
        d[a] = pos[a] - q;
        inside = inside && d[a] == 0.0;
      }
      double* shear = kFriction ? &block_shear[b][3 * i] : dummy;
      if (inside) {  // centre inside the body: push out through the nearest face
        int best = 0;
        double depth = 1e300, sign = 1;
        for (int a = 0; a < 3; ++a) {
          if (pos[a] - blk.lo[a] < depth) depth = pos[a] - blk.lo[a], best = a, sign = -1;
          if (blk.hi[a] - pos[a] < depth) depth = blk.hi[a] - pos[a], best = a, sign = 1;
        }
        // Treat as a face contact with the centre at distance 0+: full overlap ri + depth along the face
        // normal.
        d[0] = d[1] = d[2] = 0;
        d[best] = sign * 1e-9;
        in.radsum = ri + depth;
      } else {
        in.radsum = ri;
      }
      const double rsq = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
      if (rsq > ri * ri && !inside) {
        if constexpr (kFriction) shear[0] = shear[1] = shear[2] = 0.0;
        continue;
      }
      ++touching;
      in.del[0] = d[0], in.del[1] = d[1], in.del[2] = d[2];
      in.rsq = rsq;
      in.meff = p.mass[i];
      in.vr[0] = p.vx[i], in.vr[1] = p.vy[i], in.vr[2] = p.vz[i];
      const double rinv = 1.0 / std::sqrt(std::max(rsq, 1e-300));
      in.wr[0] = ri * p.wx[i] * rinv, in.wr[1] = ri * p.wy[i] * rinv, in.wr[2] = ri * p.wz[i] * rinv;
      evaluate_contact<Normal, kFriction>(k, in, shear, out);
      p.fx[i] += out.force[0], p.fy[i] += out.force[1], p.fz[i] += out.force[2];
      if constexpr (kFriction)
        p.tx[i] -= ri * out.tor[0], p.ty[i] -= ri * out.tor[1], p.tz[i] -= ri * out.tor[2];
    }
  }

  // Gravity along -x: F = -m g.
  if (c.gravity != 0.0)
    for (std::size_t i = 0; i < n; ++i) p.fx[i] -= p.mass[i] * c.gravity;
  contacts = touching;
}

void Engine::Impl::initial_integrate() {
  const double dt = c.dt, half = 0.5 * dt;
  double worst = 0;
  std::size_t worst_i = 0;
  for (std::size_t i = 0; i < p.size(); ++i) {
    if (p.frozen[i]) {
      p.vx[i] = p.vy[i] = p.vz[i] = p.wx[i] = p.wy[i] = p.wz[i] = 0.0;
      continue;
    }
    const double dtfm = half / p.mass[i];
    p.vx[i] += dtfm * p.fx[i], p.vy[i] += dtfm * p.fy[i], p.vz[i] += dtfm * p.fz[i];
    const double sx = dt * p.vx[i], sy = dt * p.vy[i], sz = dt * p.vz[i];
    p.x[i] += sx, p.y[i] += sy, p.z[i] += sz;
    const double dtir = half / p.inertia(i);
    p.wx[i] += dtir * p.tx[i], p.wy[i] += dtir * p.ty[i], p.wz[i] += dtir * p.tz[i];
    const double s2 = sx * sx + sy * sy + sz * sz;
    if (!(s2 <= worst)) worst = s2, worst_i = i;  // NaN-safe: a NaN step becomes the worst
  }
  if (!(worst <= 0.25 * c.skin * c.skin)) {
    const double s = std::sqrt(worst);
    throw RuntimeFailure(fmt::format(
        "step {}: particle id {} moved {} d in one step (speed {} d/tau), more than half the neighbour skin "
        "({} d): contacts could be missed. Reduce dt, increase neighbor.skin, or check for an instability{}",
        steps + 1, p.id[worst_i], s, s / dt, 0.5 * c.skin,
        std::isfinite(s) ? "" : " (the position is not finite)"));
  }
}

void Engine::Impl::final_integrate() {
  const double half = 0.5 * c.dt;
  for (std::size_t i = 0; i < p.size(); ++i) {
    if (p.frozen[i]) continue;
    const double dtfm = half / p.mass[i];
    p.vx[i] += dtfm * p.fx[i], p.vy[i] += dtfm * p.fy[i], p.vz[i] += dtfm * p.fz[i];
    const double dtir = half / p.inertia(i);
    p.wx[i] += dtir * p.tx[i], p.wy[i] += dtir * p.ty[i], p.wz[i] += dtir * p.tz[i];
  }
  if (c.restriction) {  // enforced velocity in the restriction region (paper: -5 d < x < -d, v = (-0.2, 0,
                        // 0))
    const auto& r = *c.restriction;
    for (std::size_t i = 0; i < p.size(); ++i)
      if (!p.frozen[i] && p.x[i] > r[0][0] && p.x[i] < r[0][1] && p.y[i] > r[1][0] && p.y[i] < r[1][1] &&
          p.z[i] > r[2][0] && p.z[i] < r[2][1])
        p.vx[i] = c.restriction_velocity[0], p.vy[i] = c.restriction_velocity[1],
        p.vz[i] = c.restriction_velocity[2];
  }
}

void Engine::run(std::int64_t n) {
  auto& I = *impl_;
  if (!I.set_up) {
    if (I.dirty) I.build_neighbors();
    I.compute_forces(false);
    I.set_up = true;
  }
  for (std::int64_t s = 0; s < n; ++s) {
    I.initial_integrate();
    if (I.dirty || I.needs_rebuild()) I.build_neighbors();
    I.compute_forces(true);
    I.final_integrate();
    ++I.steps;
    I.t = static_cast<double>(I.steps) * I.c.dt;
  }
}

Particles Engine::remove_below_x(double plane) {
  auto& I = *impl_;
  auto& p = I.p;
  Particles gone;
  std::vector<std::uint32_t> keep;
  for (std::size_t i = 0; i < p.size(); ++i) {
    if (p.x[i] < plane) {
      gone.add(p.id[i], p.x[i], p.y[i], p.z[i], 2 * p.radius[i]);
      const std::size_t g = gone.size() - 1;
      gone.vx[g] = p.vx[i], gone.vy[g] = p.vy[i], gone.vz[g] = p.vz[i];
      gone.wx[g] = p.wx[i], gone.wy[g] = p.wy[i], gone.wz[g] = p.wz[i];
      gone.frozen[g] = p.frozen[i];
    } else {
      keep.push_back(static_cast<std::uint32_t>(i));
    }
  }
  if (gone.size() == 0) return gone;
  std::vector<std::uint32_t> old(keep);  // old index of each kept particle
  p.permute(keep);
  for (auto* set : {&I.wall_shear, &I.block_shear})
    for (auto& ws : *set) {
      std::vector<double> t(3 * keep.size());
      for (std::size_t k = 0; k < keep.size(); ++k)
        for (int c = 0; c < 3; ++c) t[3 * k + c] = ws[3 * keep[k] + c];
      ws.swap(t);
    }
  I.remap = std::move(old);
  I.build_neighbors();  // indices changed: rebuild now, carrying the histories over through remap
  return gone;
}

void Engine::add_particles(const Particles& more) {
  auto& I = *impl_;
  if (more.size() == 0) return;
  auto& p = I.p;
  const std::size_t n0 = p.size();
  for (std::size_t k = 0; k < more.size(); ++k) {
    for (double v : {more.x[k], more.y[k], more.z[k], more.vx[k], more.vy[k], more.vz[k]})
      require(std::isfinite(v), "added particle state", v, "finite positions and velocities");
    p.add(more.id[k], more.x[k], more.y[k], more.z[k], 2 * more.radius[k]);
    const std::size_t i = p.size() - 1;
    p.vx[i] = more.vx[k], p.vy[i] = more.vy[k], p.vz[i] = more.vz[k];
    p.wx[i] = more.wx[k], p.wy[i] = more.wy[k], p.wz[i] = more.wz[k];
    p.frozen[i] = more.frozen[k];
  }
  for (auto* set : {&I.wall_shear, &I.block_shear})
    for (auto& ws : *set) ws.resize(3 * p.size(), 0.0);
  // New particles are appended: old indices are unchanged and new ones have no old list (offset past the
  // end).
  I.remap.resize(p.size());
  for (std::size_t i = 0; i < p.size(); ++i) I.remap[i] = static_cast<std::uint32_t>(i < n0 ? i : n0);
  I.build_neighbors();
  if (I.set_up) I.compute_forces(false);  // forces on the new particles before the next half kick
}

Energies Engine::energies() const {
  const auto& I = *impl_;
  const auto& p = I.p;
  Energies e;
  for (std::size_t i = 0; i < p.size(); ++i) {
    e.translational += 0.5 * p.mass[i] * (p.vx[i] * p.vx[i] + p.vy[i] * p.vy[i] + p.vz[i] * p.vz[i]);
    e.rotational += 0.5 * p.inertia(i) * (p.wx[i] * p.wx[i] + p.wy[i] * p.wy[i] + p.wz[i] * p.wz[i]);
    e.gravitational += p.mass[i] * I.c.gravity * p.x[i];
  }
  // Elastic energy of the normal springs: Hooke k d^2 / 2, Hertz (2/5) k d^(5/2) (d = 1), and of the
  // tangential springs k_t f |s|^2 / 2.
  const double kn = I.c.contact.kn, kt = I.c.contact.kt;
  auto add = [&](double delta, const double* shear) {
    if (delta <= 0) return;
    const bool hertz = I.c.law == NormalLaw::Hertz;
    e.elastic += hertz ? 0.4 * kn * std::pow(delta, 2.5) : 0.5 * kn * delta * delta;
    if (shear)
      e.elastic += 0.5 * kt * (hertz ? std::sqrt(delta) : 1.0) *
                   (shear[0] * shear[0] + shear[1] * shear[1] + shear[2] * shear[2]);
  };
  if (!I.nl_offset.empty())
    for (std::size_t i = 0; i < p.size(); ++i)
      for (std::uint32_t k = I.nl_offset[i]; k < I.nl_offset[i + 1]; ++k) {
        const std::uint32_t j = I.nl_j[k];
        const double dx = p.x[i] - p.x[j], dy = p.y[i] - p.y[j], dz = p.z[i] - p.z[j];
        add(p.radius[i] + p.radius[j] - std::sqrt(dx * dx + dy * dy + dz * dz),
            I.friction ? &I.nl_shear[3 * k] : nullptr);
      }
  for (std::size_t w = 0; w < I.c.walls.size(); ++w) {
    const PlaneWall& wall = I.c.walls[w];
    const std::vector<double>& coord = wall.axis == 0 ? p.x : wall.axis == 1 ? p.y : p.z;
    for (std::size_t i = 0; i < p.size(); ++i) {
      if (p.frozen[i]) continue;
      const double dist = wall.particles_above ? coord[i] - wall.position : wall.position - coord[i];
      add(p.radius[i] - dist, I.friction ? &I.wall_shear[w][3 * i] : nullptr);
    }
  }
  for (std::size_t b = 0; b < I.c.blocks.size(); ++b) {
    const Block& blk = I.c.blocks[b];
    for (std::size_t i = 0; i < p.size(); ++i) {
      if (p.frozen[i]) continue;
      const double pos[3] = {p.x[i], p.y[i], p.z[i]};
      double r2 = 0;
      for (int a = 0; a < 3; ++a) {
        const double d = pos[a] - std::clamp(pos[a], blk.lo[a], blk.hi[a]);
        r2 += d * d;
      }
      add(p.radius[i] - std::sqrt(r2), I.friction ? &I.block_shear[b][3 * i] : nullptr);
    }
  }
  return e;
}

}  // namespace granflow::simulation

namespace granflow::simulation {

namespace {
// What must match between the run that wrote a checkpoint and the one that resumes it.
std::string fingerprint(const EngineConfig& c) {
  std::string s = fmt::format(
      "law={} kn={} kt={} gamma_n={} gamma_t={} mu={} dt={} gravity={} skin={} reorder_every={}",
      c.law == NormalLaw::Hooke ? "hooke" : "hertz", c.contact.kn, c.contact.kt, c.contact.gamma_n,
      c.contact.gamma_t, c.contact.mu, c.dt, c.gravity, c.skin, c.reorder_every);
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

template <class T>
void put_flat(schema::CheckpointWriter& out, const std::string& name,
              const std::vector<std::vector<T>>& sets) {
  std::vector<T> flat;
  for (const auto& v : sets) flat.insert(flat.end(), v.begin(), v.end());
  out.put(name, flat);
}
}  // namespace

void Engine::save(schema::CheckpointWriter& out) const {
  const auto& I = *impl_;
  const auto& p = I.p;
  out.text("engine_config", fingerprint(I.c));
  out.scalar("steps", I.steps);
  out.scalar("time", I.t);
  out.scalar("set_up", std::int64_t{I.set_up});
  out.scalar("dirty", std::int64_t{I.dirty});
  out.scalar("rebuilds", static_cast<std::int64_t>(I.rebuilds));
  out.scalar("reorders", static_cast<std::int64_t>(I.reorders));
  out.scalar("contacts", static_cast<std::int64_t>(I.contacts));
  out.put("id", p.id);
  out.put("frozen", p.frozen);
  out.put("radius", p.radius);
  out.put("mass", p.mass);
  const std::pair<const char*, const std::vector<double>*> arrays[] = {
      {"x", &p.x},   {"y", &p.y},   {"z", &p.z},   {"vx", &p.vx}, {"vy", &p.vy}, {"vz", &p.vz},
      {"wx", &p.wx}, {"wy", &p.wy}, {"wz", &p.wz}, {"fx", &p.fx}, {"fy", &p.fy}, {"fz", &p.fz},
      {"tx", &p.tx}, {"ty", &p.ty}, {"tz", &p.tz}, {"x0", &I.x0}, {"y0", &I.y0}, {"z0", &I.z0}};
  for (const auto& [name, v] : arrays) out.put(name, *v);
  out.put("nl_offset", I.nl_offset);
  out.put("nl_j", I.nl_j);
  out.put("nl_jid", I.nl_jid);
  out.put("nl_shear", I.nl_shear);
  out.put("nl_touch", I.nl_touch);
  out.put("remap", I.remap);
  put_flat(out, "wall_shear", I.wall_shear);
  put_flat(out, "block_shear", I.block_shear);
}

Engine Engine::restore(const schema::CheckpointReader& in, EngineConfig config) {
  const std::string want = fingerprint(config), have = in.text("engine_config");
  if (want != have)
    throw InputError(in.path(), "engine configuration", "the checkpoint was written with '" + have + "'",
                     "the same configuration as the resumed scene: '" + want + "'");
  Particles p;
  p.id = in.int64s("id");
  p.frozen = in.uint8s("frozen");
  p.radius = in.doubles("radius");
  p.mass = in.doubles("mass");
  std::vector<double>* arrays[] = {&p.x,  &p.y,  &p.z,  &p.vx, &p.vy, &p.vz, &p.wx, &p.wy,
                                   &p.wz, &p.fx, &p.fy, &p.fz, &p.tx, &p.ty, &p.tz};
  const char* names[] = {"x",  "y",  "z",  "vx", "vy", "vz", "wx", "wy",
                         "wz", "fx", "fy", "fz", "tx", "ty", "tz"};
  for (int k = 0; k < 15; ++k) *arrays[k] = in.doubles(names[k]);
  const std::size_t n = p.id.size();
  for (int k = 0; k < 15; ++k)
    if (arrays[k]->size() != n)
      throw InputError(in.path(), std::string("/arrays/") + names[k], "has the wrong length",
                       std::to_string(n));
  if (p.frozen.size() != n || p.radius.size() != n || p.mass.size() != n)
    throw InputError(in.path(), "/arrays/frozen, radius, mass", "have the wrong length", std::to_string(n));
  Engine e(std::move(p), std::move(config));  // validates the state; builds a list we replace below
  auto& I = *e.impl_;
  I.x0 = in.doubles("x0"), I.y0 = in.doubles("y0"), I.z0 = in.doubles("z0");
  I.nl_offset = in.uint32s("nl_offset");
  I.nl_j = in.uint32s("nl_j");
  I.nl_jid = in.int64s("nl_jid");
  I.nl_shear = in.doubles("nl_shear");
  I.nl_touch = in.uint8s("nl_touch");
  I.remap = in.uint32s("remap");
  const std::size_t m = I.nl_j.size();
  if (I.nl_offset.size() != n + 1 || I.nl_offset.back() != m || I.nl_jid.size() != m ||
      I.nl_touch.size() != m || (I.friction ? I.nl_shear.size() != 3 * m : !I.nl_shear.empty()) ||
      I.x0.size() != n)
    throw InputError(in.path(), "/arrays/nl_*", "inconsistent neighbour list", "a complete checkpoint");
  for (std::uint32_t j : I.nl_j)
    if (j >= n)
      throw InputError(in.path(), "/arrays/nl_j", fmt::format("index {}", j), fmt::format("< {}", n));
  auto unflat = [&](const char* name, std::vector<std::vector<double>>& sets) {
    const std::vector<double> flat = in.doubles(name);
    if (flat.size() != 3 * n * sets.size())
      throw InputError(in.path(), std::string("/arrays/") + name, fmt::format("{} values", flat.size()),
                       fmt::format("{}", 3 * n * sets.size()));
    for (std::size_t k = 0; k < sets.size(); ++k)
      sets[k].assign(flat.begin() + 3 * n * k, flat.begin() + 3 * n * (k + 1));
  };
  unflat("wall_shear", I.wall_shear);
  unflat("block_shear", I.block_shear);
  I.steps = in.scalar_int("steps");
  I.t = in.scalar_double("time");
  I.set_up = in.scalar_int("set_up") != 0;
  I.dirty = in.scalar_int("dirty") != 0;
  I.rebuilds = static_cast<std::size_t>(in.scalar_int("rebuilds"));
  I.reorders = static_cast<std::size_t>(in.scalar_int("reorders"));
  I.contacts = static_cast<std::size_t>(in.scalar_int("contacts"));
  return e;
}

}  // namespace granflow::simulation
