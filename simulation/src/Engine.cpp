#include "granflow/simulation/Engine.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <bit>
#include <chrono>
#include <cmath>
#include <limits>
#include <unordered_set>

#include "granflow/schema/Checkpoint.hpp"
#include "granflow/schema/Error.hpp"
#include "granflow/simulation/Stability.hpp"

namespace granflow::simulation {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// Integers travel through MPI's double buffers and checkpoints bit-exactly.
double pack_id(std::int64_t v) {
  return std::bit_cast<double>(v);
}
std::int64_t unpack_id(double v) {
  return std::bit_cast<std::int64_t>(v);
}

void require(bool ok, const char* field, double value, const char* allowed) {
  if (!ok) throw InputError("engine configuration", field, fmt::format("{}", value), allowed);
}

// The 15 double arrays of a particle's dynamic state, in a fixed order (migration, checkpoints).
std::array<std::vector<double>*, 15> dynamic_arrays(Particles& p) {
  return {&p.x,  &p.y,  &p.z,  &p.vx, &p.vy, &p.vz, &p.wx, &p.wy,
          &p.wz, &p.fx, &p.fy, &p.fz, &p.tx, &p.ty, &p.tz};
}
std::array<const std::vector<double>*, 15> dynamic_arrays(const Particles& p) {
  return {&p.x,  &p.y,  &p.z,  &p.vx, &p.vy, &p.vz, &p.wx, &p.wy,
          &p.wz, &p.fx, &p.fy, &p.fz, &p.tx, &p.ty, &p.tz};
}
constexpr const char* kDynamicNames[15] = {"x",  "y",  "z",  "vx", "vy", "vz", "wx", "wy",
                                           "wz", "fx", "fy", "fz", "tx", "ty", "tz"};

void resize_particles(Particles& p, std::size_t n) {
  p.id.resize(n), p.radius.resize(n), p.mass.resize(n), p.frozen.resize(n);
  for (auto* v : dynamic_arrays(p)) v->resize(n);
}

// Appends particle i of `from` to `to` (every array).
void append_particle(Particles& to, const Particles& from, std::size_t i) {
  to.id.push_back(from.id[i]), to.radius.push_back(from.radius[i]), to.mass.push_back(from.mass[i]);
  to.frozen.push_back(from.frozen[i]);
  auto dst = dynamic_arrays(to);
  const auto src = dynamic_arrays(from);
  for (std::size_t k = 0; k < dst.size(); ++k) dst[k]->push_back((*src[k])[i]);
}

std::string wall_name(const PlaneWall& w) {
  return fmt::format("the wall {} = {} (particles {})", "xyz"[w.axis], w.position,
                     w.particles_above ? "above" : "below");
}
std::string block_name(const Block& b, std::size_t k) {
  return fmt::format("block {} ([{}, {}] x [{}, {}] x [{}, {}])", k, b.lo[0], b.hi[0], b.lo[1], b.hi[1],
                     b.lo[2], b.hi[2]);
}

// Frozen particles are held fixed: no velocity, no spin (whatever the input gave them), from index `from` on.
void zero_frozen(Particles& p, std::size_t from = 0) {
  for (std::size_t i = from; i < p.size(); ++i)
    if (p.frozen[i]) p.vx[i] = p.vy[i] = p.vz[i] = p.wx[i] = p.wy[i] = p.wz[i] = 0.0;
}

}  // namespace

// Contact histories of the touching contacts of each local particle, seen from it (the shear spring of the
// pair (i, j) as i's list would hold it), keyed by the partner's id. This is what survives a neighbour
// rebuild, a migration to another rank, a reorder, a removal and a checkpoint: the list itself is rebuilt.
struct Histories {
  std::vector<std::uint32_t> offset{0};  // CSR over local particles
  std::vector<std::int64_t> partner;
  std::vector<double> shear;  // 3 per entry, only with friction

  std::size_t of(std::size_t i) const { return offset[i + 1] - offset[i]; }
  // Keeps (and reorders to) the particles `order` (old index of each new one).
  Histories select(const std::vector<std::uint32_t>& order, bool friction) const {
    Histories h;
    h.offset.reserve(order.size() + 1);
    for (std::uint32_t o : order) {
      for (std::uint32_t e = offset[o]; e < offset[o + 1]; ++e) {
        h.partner.push_back(partner[e]);
        if (friction) h.shear.insert(h.shear.end(), {shear[3 * e], shear[3 * e + 1], shear[3 * e + 2]});
      }
      h.offset.push_back(static_cast<std::uint32_t>(h.partner.size()));
    }
    return h;
  }
  void add_empty(std::size_t n) { offset.insert(offset.end(), n, offset.back()); }
};

struct Engine::Impl {
  Particles p;             // local particles [0, nlocal), then ghosts
  std::size_t nlocal = 0;  // particles this rank owns
  EngineConfig c;
  bool friction = false;
  double t = 0;
  std::int64_t steps = 0;
  bool set_up = false, dirty = true;
  std::size_t rebuilds = 0, reorders = 0, rebalances = 0;
  EngineTimings timings;
  std::size_t contacts2 = 0;  // twice the touching contacts this rank sees (pairs with ghosts count once)
  // Over local and ghost particles at the last list build: bounds for the impact trigger.
  double rmin_seen = 0.5, mmax_seen = 0;
  OverlapReport overlap0;             // the initial state's deepest overlap
  std::vector<std::string> warnings;  // not yet taken
  bool impact_warned = false;         // one impact warning per engine
  // Every local centre was more than a skin from every wall plane and block at the last list build (its
  // reference positions x0): until the next build no centre can reach one (a particle moves at most skin/2
  // from x0 before a rebuild, plus at most skin/2 in the step that triggers it), so the per-step crossing
  // check is skipped.
  bool bodies_clear = false;

  // Half neighbour list over local particles, CSR: partners j > i among local particles, every ghost partner,
  // sorted by partner id (so the order forces are summed in does not depend on where ghosts are stored).
  std::vector<std::uint32_t> nl_offset, nl_j;
  std::vector<std::int64_t> nl_jid;
  std::vector<double> nl_shear;  // 3 per entry, only with friction
  std::vector<std::uint8_t> nl_touch;
  std::vector<double> x0, y0, z0;  // positions of local particles at the last build
  // Wall and block contact histories, per body: 3 doubles per local particle (only with friction).
  std::vector<std::vector<double>> wall_shear;
  std::vector<std::vector<double>> block_shear;

  // Cell binning scratch.
  std::vector<std::uint32_t> cell_start, cell_items, cell_of;
  std::vector<std::pair<std::int64_t, std::uint32_t>> scratch_pairs;

  // Domain decomposition.
  MPI_Comm comm = MPI_COMM_NULL;
  int rank = 0, size = 1;
  std::array<int, 3> dims{1, 1, 1}, coord{0, 0, 0};
  std::array<std::vector<double>, 3> cuts{std::vector<double>{-kInf, kInf}, std::vector<double>{-kInf, kInf},
                                          std::vector<double>{-kInf, kInf}};
  // Ghost plan from the last exchange: local indices sent to each rank, ghosts received from each rank.
  std::vector<std::vector<std::uint32_t>> send_idx;
  std::vector<std::size_t> recv_first, recv_count;
  std::vector<std::vector<double>> send_buf, recv_buf;

  bool parallel() const { return size > 1; }

  void setup_domain();
  int owner_of(double x, double y, double z) const;
  void box_of(int r, double lo[3], double hi[3]) const;
  void balance_cuts(bool everyone_has_everything);
  void maybe_balance();
  double global_rmax() const;
  Histories collect_histories() const;
  void strip_ghosts() { resize_particles(p, nlocal); }
  void select_locals(const std::vector<std::uint32_t>& order, Histories& h);
  void resize_body_histories();
  void migrate(Histories& h);
  void reorder_by_cell(Histories& h);
  void exchange_ghosts(double cutoff);
  void forward_ghosts();
  void build_list(const Histories& h, double skin);
  void rebuild() { rebuild_with(collect_histories()); }
  void rebuild_with(Histories h);
  void restore_build(const Histories& h, bool keep_reference);
  [[noreturn]] void fail(const std::string& message) const;
  void fail_collectively(const std::string& mine) const;
  std::pair<double, std::string> agree_worst(double mine, const std::string& message) const;
  OverlapReport scan_overlaps(const std::unordered_set<std::int64_t>* only) const;
  void check_overlaps(const std::unordered_set<std::int64_t>* only, const char* source);
  bool impact_due(double vmax) const;
  void impact_check();

  template <class Normal, bool kFriction>
  void forces(bool update_history);
  void compute_forces(bool update_history) {
    if (c.law == NormalLaw::Hooke) {
      friction ? forces<HookeNormal, true>(update_history) : forces<HookeNormal, false>(update_history);
    } else {
      friction ? forces<HertzNormal, true>(update_history) : forces<HertzNormal, false>(update_history);
    }
  }
  std::string initial_integrate(double& vmax);
  void final_integrate();
  bool needs_rebuild() const;
  void update_clearance();
  void validate_config() const;
};

// ---------------------------------------------------------------------------------------------------------
// Domain: a grid of dims[0] x dims[1] x dims[2] boxes; box (a, b, c) spans [cuts[0][a], cuts[0][a+1]) x ...

void Engine::Impl::setup_domain() {
  comm = c.domain.comm;
  if (comm == MPI_COMM_NULL) return;
  MPI_Comm_rank(comm, &rank);
  MPI_Comm_size(comm, &size);
  auto g = c.domain.grid;
  int fixed = 1, zeros = 0;
  for (int v : g) {
    if (v < 0) require(false, "domain.grid", v, ">= 0 ranks per axis (0: the rest)");
    if (v > 0) fixed *= v;
    zeros += v == 0;
  }
  if (zeros > 0) {
    if (size % fixed != 0)
      require(false, "domain.grid", fixed, "a product of fixed entries that divides the number of ranks");
    bool first = true;
    for (int& v : g)
      if (v == 0) v = first ? size / fixed : 1, first = false;
  }
  if (g[0] * g[1] * g[2] != size)
    throw InputError("engine configuration", "domain.grid", fmt::format("{} x {} x {}", g[0], g[1], g[2]),
                     fmt::format("a grid of {} ranks (the number of MPI ranks)", size));
  dims = g;
  coord = {rank / (dims[1] * dims[2]), (rank / dims[2]) % dims[1], rank % dims[2]};
  for (int a = 0; a < 3; ++a) {
    cuts[static_cast<std::size_t>(a)].assign(static_cast<std::size_t>(dims[static_cast<std::size_t>(a)]) + 1,
                                             0);
    cuts[static_cast<std::size_t>(a)].front() = -kInf, cuts[static_cast<std::size_t>(a)].back() = kInf;
  }
  send_idx.assign(static_cast<std::size_t>(size), {});
  send_buf.assign(static_cast<std::size_t>(size), {});
  recv_buf.assign(static_cast<std::size_t>(size), {});
  recv_first.assign(static_cast<std::size_t>(size), 0);
  recv_count.assign(static_cast<std::size_t>(size), 0);
}

int Engine::Impl::owner_of(double x, double y, double z) const {
  const double v[3] = {x, y, z};
  int cc[3];
  for (int a = 0; a < 3; ++a) {
    const auto& cu = cuts[static_cast<std::size_t>(a)];
    // Number of interior cuts <= v: box index along the axis.
    cc[a] = static_cast<int>(std::upper_bound(cu.begin() + 1, cu.end() - 1, v[a]) - (cu.begin() + 1));
  }
  return (cc[0] * dims[1] + cc[1]) * dims[2] + cc[2];
}

void Engine::Impl::box_of(int r, double lo[3], double hi[3]) const {
  const int cc[3] = {r / (dims[1] * dims[2]), (r / dims[2]) % dims[1], r % dims[2]};
  for (int a = 0; a < 3; ++a) {
    lo[a] = cuts[static_cast<std::size_t>(a)][static_cast<std::size_t>(cc[a])];
    hi[a] = cuts[static_cast<std::size_t>(a)][static_cast<std::size_t>(cc[a]) + 1];
  }
}

// Cuts at the quantiles of the particle distribution along each decomposed axis (a histogram of 4096 bins
// between the extreme coordinates, interpolated within the bin): equal counts per slab. On a grid the axes
// are balanced independently (marginal quantiles).
void Engine::Impl::balance_cuts(bool everyone_has_everything) {
  constexpr int kBins = 4096;
  for (int a = 0; a < 3; ++a) {
    const auto A = static_cast<std::size_t>(a);
    const int D = dims[A];
    if (D == 1) continue;
    const std::vector<double>& v = a == 0 ? p.x : a == 1 ? p.y : p.z;
    double mm[2] = {kInf, -kInf};
    for (std::size_t i = 0; i < nlocal; ++i) mm[0] = std::min(mm[0], v[i]), mm[1] = std::max(mm[1], v[i]);
    double neg[2] = {-mm[0], mm[1]};
    if (!everyone_has_everything) MPI_Allreduce(MPI_IN_PLACE, neg, 2, MPI_DOUBLE, MPI_MAX, comm);
    const double lo = -neg[0], hi = neg[1];
    std::vector<double> hist(kBins, 0.0);
    const double width = hi > lo ? (hi - lo) / kBins : 1.0;
    for (std::size_t i = 0; i < nlocal; ++i)
      hist[static_cast<std::size_t>(std::clamp(static_cast<int>((v[i] - lo) / width), 0, kBins - 1))] += 1;
    if (!everyone_has_everything) MPI_Allreduce(MPI_IN_PLACE, hist.data(), kBins, MPI_DOUBLE, MPI_SUM, comm);
    double total = 0;
    for (double h : hist) total += h;
    auto& cu = cuts[A];
    if (total == 0) {  // nothing to balance: keep the cuts where they are
      continue;
    }
    double cum = 0;
    int b = 0;
    for (int k = 1; k < D; ++k) {
      const double target = total * k / D;
      while (b < kBins - 1 && cum + hist[static_cast<std::size_t>(b)] < target)
        cum += hist[static_cast<std::size_t>(b++)];
      const double in_bin = hist[static_cast<std::size_t>(b)];
      const double frac = in_bin > 0 ? std::clamp((target - cum) / in_bin, 0.0, 1.0) : 0.0;
      cu[static_cast<std::size_t>(k)] = lo + (b + frac) * width;
    }
    for (int k = 2; k < D; ++k)  // monotone (equal cuts make an empty box, which is allowed)
      cu[static_cast<std::size_t>(k)] =
          std::max(cu[static_cast<std::size_t>(k)], cu[static_cast<std::size_t>(k) - 1]);
  }
}

void Engine::Impl::maybe_balance() {
  double load[2] = {static_cast<double>(nlocal), static_cast<double>(nlocal)};  // max, sum
  MPI_Allreduce(MPI_IN_PLACE, &load[0], 1, MPI_DOUBLE, MPI_MAX, comm);
  MPI_Allreduce(MPI_IN_PLACE, &load[1], 1, MPI_DOUBLE, MPI_SUM, comm);
  const double mean = load[1] / size;
  if (load[1] == 0 || load[0] <= c.domain.balance_threshold * mean) return;
  balance_cuts(false);
  ++rebalances;
}

double Engine::Impl::global_rmax() const {
  double r = 0;
  for (std::size_t i = 0; i < nlocal; ++i) r = std::max(r, p.radius[i]);
  if (parallel()) MPI_Allreduce(MPI_IN_PLACE, &r, 1, MPI_DOUBLE, MPI_MAX, comm);
  return r;
}

// From the current list: every touching contact, entered for i as stored and, when j is local too, for j
// with the spring seen from j (negated: del = x_j - x_i). A pair with a ghost is entered for the local side
// only; the owner of the ghost holds its own (identical, mirrored) copy.
Histories Engine::Impl::collect_histories() const {
  Histories h;
  const std::size_t n = nlocal;
  h.offset.assign(n + 1, 0);
  if (nl_offset.size() != n + 1) return h;  // no list yet
  for (std::size_t i = 0; i < n; ++i)
    for (std::uint32_t e = nl_offset[i]; e < nl_offset[i + 1]; ++e)
      if (nl_touch[e]) {
        ++h.offset[i + 1];
        if (nl_j[e] < n) ++h.offset[nl_j[e] + 1];
      }
  for (std::size_t i = 0; i < n; ++i) h.offset[i + 1] += h.offset[i];
  h.partner.resize(h.offset[n]);
  if (friction) h.shear.resize(3 * h.offset[n]);
  std::vector<std::uint32_t> fill(h.offset.begin(), h.offset.end() - 1);
  for (std::size_t i = 0; i < n; ++i)
    for (std::uint32_t e = nl_offset[i]; e < nl_offset[i + 1]; ++e) {
      if (!nl_touch[e]) continue;
      const std::uint32_t j = nl_j[e];
      std::uint32_t k = fill[i]++;
      h.partner[k] = nl_jid[e];
      if (friction)
        for (int q = 0; q < 3; ++q) h.shear[3 * k + q] = nl_shear[3 * e + q];
      if (j < n) {
        k = fill[j]++;
        h.partner[k] = p.id[i];
        if (friction)
          for (int q = 0; q < 3; ++q) h.shear[3 * k + q] = -nl_shear[3 * e + q];
      }
    }
  return h;
}

// Keeps (and reorders to) the local particles `order` (old index of each new one), with their wall, block and
// pair histories. Ghosts must have been stripped.
void Engine::Impl::select_locals(const std::vector<std::uint32_t>& order, Histories& h) {
  p.permute(order);
  for (auto* set : {&wall_shear, &block_shear})
    for (auto& ws : *set) {
      std::vector<double> tmp(3 * order.size());
      for (std::size_t k = 0; k < order.size(); ++k)
        for (int q = 0; q < 3; ++q) tmp[3 * k + q] = ws[3 * order[k] + q];
      ws.swap(tmp);
    }
  h = h.select(order, friction);
  nlocal = order.size();
}

void Engine::Impl::resize_body_histories() {
  if (!friction) return;
  wall_shear.resize(c.walls.size());
  block_shear.resize(c.blocks.size());
  for (auto* set : {&wall_shear, &block_shear})
    for (auto& ws : *set) ws.resize(3 * nlocal, 0.0);
}

// Sends every local particle outside this rank's box to its owner, with its wall/block and pair histories.
// Record: id, 15 dynamic doubles, radius, mass, frozen, 3 per wall and block, history count, then per
// history the partner id (and its 3 spring components with friction).
void Engine::Impl::migrate(Histories& h) {
  const std::size_t nw = friction ? c.walls.size() : 0, nb = friction ? c.blocks.size() : 0;
  const auto S = static_cast<std::size_t>(size);
  std::vector<std::vector<double>> out(S);
  std::vector<std::uint32_t> keep;
  keep.reserve(nlocal);
  const auto dyn = dynamic_arrays(std::as_const(p));
  for (std::size_t i = 0; i < nlocal; ++i) {
    const int r = owner_of(p.x[i], p.y[i], p.z[i]);
    if (r == rank) {
      keep.push_back(static_cast<std::uint32_t>(i));
      continue;
    }
    auto& b = out[static_cast<std::size_t>(r)];
    b.push_back(pack_id(p.id[i]));
    for (const auto* v : dyn) b.push_back((*v)[i]);
    b.insert(b.end(), {p.radius[i], p.mass[i], static_cast<double>(p.frozen[i])});
    for (std::size_t w = 0; w < nw; ++w) b.insert(b.end(), &wall_shear[w][3 * i], &wall_shear[w][3 * i] + 3);
    for (std::size_t w = 0; w < nb; ++w)
      b.insert(b.end(), &block_shear[w][3 * i], &block_shear[w][3 * i] + 3);
    b.push_back(static_cast<double>(h.of(i)));
    for (std::uint32_t e = h.offset[i]; e < h.offset[i + 1]; ++e) {
      b.push_back(pack_id(h.partner[e]));
      if (friction) b.insert(b.end(), &h.shear[3 * e], &h.shear[3 * e] + 3);
    }
  }
  std::vector<int> scount(S), rcount(S), sdispl(S), rdispl(S);
  for (std::size_t r = 0; r < S; ++r) scount[r] = static_cast<int>(out[r].size());
  MPI_Alltoall(scount.data(), 1, MPI_INT, rcount.data(), 1, MPI_INT, comm);
  std::vector<double> sbuf, rbuf;
  for (std::size_t r = 0; r < S; ++r) {
    sdispl[r] = static_cast<int>(sbuf.size());
    sbuf.insert(sbuf.end(), out[r].begin(), out[r].end());
  }
  int rtotal = 0;
  for (std::size_t r = 0; r < S; ++r) rdispl[r] = rtotal, rtotal += rcount[r];
  rbuf.resize(static_cast<std::size_t>(rtotal));
  MPI_Alltoallv(sbuf.data(), scount.data(), sdispl.data(), MPI_DOUBLE, rbuf.data(), rcount.data(),
                rdispl.data(), MPI_DOUBLE, comm);

  // Keep ours (in order), then append arrivals in rank order.
  if (keep.size() != nlocal) {
    select_locals(keep, h);
  }
  std::size_t pos = 0;
  const auto R = rbuf.size();
  auto dst = dynamic_arrays(p);
  while (pos < R) {
    p.id.push_back(unpack_id(rbuf[pos++]));
    for (auto* v : dst) v->push_back(rbuf[pos++]);
    p.radius.push_back(rbuf[pos++]), p.mass.push_back(rbuf[pos++]);
    p.frozen.push_back(static_cast<std::uint8_t>(rbuf[pos++]));
    for (std::size_t w = 0; w < nw; ++w)
      wall_shear[w].insert(wall_shear[w].end(), &rbuf[pos], &rbuf[pos] + 3), pos += 3;
    for (std::size_t w = 0; w < nb; ++w)
      block_shear[w].insert(block_shear[w].end(), &rbuf[pos], &rbuf[pos] + 3), pos += 3;
    const auto m = static_cast<std::size_t>(rbuf[pos++]);
    for (std::size_t e = 0; e < m; ++e) {
      h.partner.push_back(unpack_id(rbuf[pos++]));
      if (friction) h.shear.insert(h.shear.end(), &rbuf[pos], &rbuf[pos] + 3), pos += 3;
    }
    h.offset.push_back(static_cast<std::uint32_t>(h.partner.size()));
    ++nlocal;
  }
}

// Sorts the local particles by the cell they are in (x-major), carrying their body and pair histories.
void Engine::Impl::reorder_by_cell(Histories& h) {
  const std::size_t n = nlocal;
  if (n == 0) return;
  double lo[3] = {p.x[0], p.y[0], p.z[0]}, hi[3] = {p.x[0], p.y[0], p.z[0]}, rmax = 0;
  for (std::size_t i = 0; i < n; ++i) {
    lo[0] = std::min(lo[0], p.x[i]), hi[0] = std::max(hi[0], p.x[i]);
    lo[1] = std::min(lo[1], p.y[i]), hi[1] = std::max(hi[1], p.y[i]);
    lo[2] = std::min(lo[2], p.z[i]), hi[2] = std::max(hi[2], p.z[i]);
    rmax = std::max(rmax, p.radius[i]);
  }
  const double cell = 2 * rmax + c.skin;
  auto dim = [&](int a) { return static_cast<std::uint64_t>((hi[a] - lo[a]) / cell) + 1; };
  const std::uint64_t ny = dim(1), nz = dim(2);
  std::vector<std::uint64_t> key(n);
  for (std::size_t i = 0; i < n; ++i) {
    const auto a = static_cast<std::uint64_t>((p.x[i] - lo[0]) / cell);
    const auto b = static_cast<std::uint64_t>((p.y[i] - lo[1]) / cell);
    const auto d = static_cast<std::uint64_t>((p.z[i] - lo[2]) / cell);
    key[i] = (a * ny + b) * nz + d;
  }
  std::vector<std::uint32_t> order(n);
  for (std::size_t i = 0; i < n; ++i) order[i] = static_cast<std::uint32_t>(i);
  std::stable_sort(order.begin(), order.end(),
                   [&](std::uint32_t u, std::uint32_t v) { return key[u] < key[v]; });
  select_locals(order, h);
  ++reorders;
}

// Ghosts: every local particle within `cutoff` of another rank's box is sent there (id, position, velocity,
// spin, radius, mass, frozen) and appended after that rank's local particles, in rank order.
void Engine::Impl::exchange_ghosts(double cutoff) {
  const auto S = static_cast<std::size_t>(size);
  const double cut2 = cutoff * cutoff;
  double mlo[3], mhi[3];
  box_of(rank, mlo, mhi);
  std::vector<std::array<double, 6>> boxes(S);
  for (std::size_t r = 0; r < S; ++r) box_of(static_cast<int>(r), &boxes[r][0], &boxes[r][3]);
  for (auto& s : send_idx) s.clear();
  for (std::size_t i = 0; i < nlocal; ++i) {
    const double v[3] = {p.x[i], p.y[i], p.z[i]};
    // Deep inside our own box: no other box is within reach.
    if (v[0] - mlo[0] > cutoff && mhi[0] - v[0] > cutoff && v[1] - mlo[1] > cutoff &&
        mhi[1] - v[1] > cutoff && v[2] - mlo[2] > cutoff && mhi[2] - v[2] > cutoff)
      continue;
    for (std::size_t r = 0; r < S; ++r) {
      if (static_cast<int>(r) == rank) continue;
      double d2 = 0;
      for (int a = 0; a < 3; ++a) {
        const double d = std::max({boxes[r][a] - v[a], v[a] - boxes[r][3 + a], 0.0});
        d2 += d * d;
      }
      if (d2 < cut2) send_idx[r].push_back(static_cast<std::uint32_t>(i));
    }
  }
  constexpr int kRecord = 13;
  std::vector<int> scount(S), rcount(S), sdispl(S), rdispl(S);
  std::vector<double> sbuf;
  for (std::size_t r = 0; r < S; ++r) {
    sdispl[r] = static_cast<int>(sbuf.size());
    for (std::uint32_t i : send_idx[r])
      sbuf.insert(sbuf.end(), {pack_id(p.id[i]), p.x[i], p.y[i], p.z[i], p.vx[i], p.vy[i], p.vz[i], p.wx[i],
                               p.wy[i], p.wz[i], p.radius[i], p.mass[i], static_cast<double>(p.frozen[i])});
    scount[r] = static_cast<int>(sbuf.size()) - sdispl[r];
  }
  MPI_Alltoall(scount.data(), 1, MPI_INT, rcount.data(), 1, MPI_INT, comm);
  int rtotal = 0;
  for (std::size_t r = 0; r < S; ++r) rdispl[r] = rtotal, rtotal += rcount[r];
  std::vector<double> rbuf(static_cast<std::size_t>(rtotal));
  MPI_Alltoallv(sbuf.data(), scount.data(), sdispl.data(), MPI_DOUBLE, rbuf.data(), rcount.data(),
                rdispl.data(), MPI_DOUBLE, comm);
  const std::size_t ng = rbuf.size() / kRecord;
  resize_particles(p, nlocal + ng);
  for (std::size_t r = 0; r < S; ++r) {
    recv_first[r] = nlocal + static_cast<std::size_t>(rdispl[r] / kRecord);
    recv_count[r] = static_cast<std::size_t>(rcount[r] / kRecord);
  }
  for (std::size_t g = 0; g < ng; ++g) {
    const double* q = &rbuf[kRecord * g];
    const std::size_t k = nlocal + g;
    p.id[k] = unpack_id(q[0]);
    p.x[k] = q[1], p.y[k] = q[2], p.z[k] = q[3], p.vx[k] = q[4], p.vy[k] = q[5], p.vz[k] = q[6];
    p.wx[k] = q[7], p.wy[k] = q[8], p.wz[k] = q[9], p.radius[k] = q[10], p.mass[k] = q[11];
    p.frozen[k] = static_cast<std::uint8_t>(q[12]);
    p.fx[k] = p.fy[k] = p.fz[k] = p.tx[k] = p.ty[k] = p.tz[k] = 0;
  }
}

// Every step between rebuilds: the same ghosts get their owners' new positions, velocities and spins.
void Engine::Impl::forward_ghosts() {
  const auto S = static_cast<std::size_t>(size);
  std::vector<MPI_Request> req;
  req.reserve(2 * S);
  for (std::size_t r = 0; r < S; ++r) {
    if (recv_count[r] == 0) continue;
    recv_buf[r].resize(9 * recv_count[r]);
    req.emplace_back();
    MPI_Irecv(recv_buf[r].data(), static_cast<int>(recv_buf[r].size()), MPI_DOUBLE, static_cast<int>(r), 17,
              comm, &req.back());
  }
  for (std::size_t r = 0; r < S; ++r) {
    if (send_idx[r].empty()) continue;
    auto& b = send_buf[r];
    b.resize(9 * send_idx[r].size());
    double* q = b.data();
    for (std::uint32_t i : send_idx[r]) {
      q[0] = p.x[i], q[1] = p.y[i], q[2] = p.z[i], q[3] = p.vx[i], q[4] = p.vy[i], q[5] = p.vz[i];
      q[6] = p.wx[i], q[7] = p.wy[i], q[8] = p.wz[i];
      q += 9;
    }
    req.emplace_back();
    MPI_Isend(b.data(), static_cast<int>(b.size()), MPI_DOUBLE, static_cast<int>(r), 17, comm, &req.back());
  }
  MPI_Waitall(static_cast<int>(req.size()), req.data(), MPI_STATUSES_IGNORE);
  for (std::size_t r = 0; r < S; ++r) {
    const double* q = recv_buf[r].data();
    for (std::size_t g = 0; g < recv_count[r]; ++g, q += 9) {
      const std::size_t k = recv_first[r] + g;
      p.x[k] = q[0], p.y[k] = q[1], p.z[k] = q[2], p.vx[k] = q[3], p.vy[k] = q[4], p.vz[k] = q[5];
      p.wx[k] = q[6], p.wy[k] = q[7], p.wz[k] = q[8];
    }
  }
}

// The neighbour list from the current local and ghost positions (pairs within r_i + r_j + skin), with each
// touching contact's history found by partner id in `h`.
void Engine::Impl::build_list(const Histories& h, double skin) {
  const std::size_t n = p.size(), nl = nlocal;
  nl_j.clear(), nl_jid.clear();
  nl_offset.assign(nl + 1, 0);
  if (nl == 0) {
    nl_touch.clear(), nl_shear.clear();
    return;
  }
  double lo[3] = {p.x[0], p.y[0], p.z[0]}, hi[3] = {p.x[0], p.y[0], p.z[0]}, rmax = 0;
  rmin_seen = kInf, mmax_seen = 0;
  for (std::size_t i = 0; i < n; ++i) {
    lo[0] = std::min(lo[0], p.x[i]), hi[0] = std::max(hi[0], p.x[i]);
    lo[1] = std::min(lo[1], p.y[i]), hi[1] = std::max(hi[1], p.y[i]);
    lo[2] = std::min(lo[2], p.z[i]), hi[2] = std::max(hi[2], p.z[i]);
    rmax = std::max(rmax, p.radius[i]);
    rmin_seen = std::min(rmin_seen, p.radius[i]), mmax_seen = std::max(mmax_seen, p.mass[i]);
  }
  // Cells at least as large as the largest cutoff (2 r_max + skin), and not more cells than ~2 per particle.
  double cell = 2 * rmax + skin;
  auto dims3 = [&](double w, int a) {
    return std::max<std::int64_t>(1, static_cast<std::int64_t>((hi[a] - lo[a]) / w) + 1);
  };
  while (static_cast<double>(dims3(cell, 0)) * static_cast<double>(dims3(cell, 1)) *
             static_cast<double>(dims3(cell, 2)) >
         2.0 * static_cast<double>(n) + 27)
    cell *= 1.26;
  const std::int64_t nx = dims3(cell, 0), ny = dims3(cell, 1), nz = dims3(cell, 2);
  const auto ncell = static_cast<std::size_t>(nx * ny * nz);
  auto cidx = [&](std::int64_t a, std::int64_t b, std::int64_t d) {
    return static_cast<std::size_t>((a * ny + b) * nz + d);
  };
  auto cco = [&](double v, int a, std::int64_t m) {
    return std::clamp<std::int64_t>(static_cast<std::int64_t>((v - lo[a]) / cell), 0, m - 1);
  };
  cell_of.resize(n);
  cell_start.assign(ncell + 1, 0);
  for (std::size_t i = 0; i < n; ++i) {
    cell_of[i] = static_cast<std::uint32_t>(cidx(cco(p.x[i], 0, nx), cco(p.y[i], 1, ny), cco(p.z[i], 2, nz)));
    ++cell_start[cell_of[i] + 1];
  }
  for (std::size_t k = 0; k < ncell; ++k) cell_start[k + 1] += cell_start[k];
  cell_items.resize(n);
  {
    std::vector<std::uint32_t> fill(cell_start.begin(), cell_start.end() - 1);
    for (std::size_t i = 0; i < n; ++i) cell_items[fill[cell_of[i]]++] = static_cast<std::uint32_t>(i);
  }
  auto& cand = scratch_pairs;
  for (std::size_t i = 0; i < nl; ++i) {
    const std::int64_t a = cco(p.x[i], 0, nx), b = cco(p.y[i], 1, ny), d = cco(p.z[i], 2, nz);
    cand.clear();
    for (std::int64_t da = std::max<std::int64_t>(a - 1, 0); da <= std::min(a + 1, nx - 1); ++da)
      for (std::int64_t db = std::max<std::int64_t>(b - 1, 0); db <= std::min(b + 1, ny - 1); ++db)
        for (std::int64_t dd = std::max<std::int64_t>(d - 1, 0); dd <= std::min(d + 1, nz - 1); ++dd) {
          const std::size_t cc = cidx(da, db, dd);
          for (std::uint32_t k = cell_start[cc]; k < cell_start[cc + 1]; ++k) {
            const std::uint32_t j = cell_items[k];
            if ((j < nl && j <= i) || (p.frozen[i] && p.frozen[j])) continue;
            const double dx = p.x[i] - p.x[j], dy = p.y[i] - p.y[j], dz = p.z[i] - p.z[j];
            const double cut = p.radius[i] + p.radius[j] + skin;
            if (dx * dx + dy * dy + dz * dz < cut * cut) cand.emplace_back(p.id[j], j);
          }
        }
    std::sort(cand.begin(), cand.end());  // by partner id: a summation order independent of storage
    for (const auto& [jid, j] : cand) nl_j.push_back(j), nl_jid.push_back(jid);
    nl_offset[i + 1] = static_cast<std::uint32_t>(nl_j.size());
  }
  const std::size_t m = nl_j.size();
  nl_touch.assign(m, 0);
  if (friction) nl_shear.assign(3 * m, 0.0);
  for (std::size_t i = 0; i < nl && h.offset.size() == nl + 1; ++i) {
    if (h.of(i) == 0) continue;
    for (std::uint32_t k = nl_offset[i]; k < nl_offset[i + 1]; ++k)
      for (std::uint32_t e = h.offset[i]; e < h.offset[i + 1]; ++e)
        if (h.partner[e] == nl_jid[k]) {
          nl_touch[k] = 1;
          if (friction)
            for (int q = 0; q < 3; ++q) nl_shear[3 * k + q] = h.shear[3 * e + q];
          break;
        }
  }
}

// A neighbour rebuild: (rebalance,) migrate, (reorder,) ghosts, list; displacements measured from here.
void Engine::Impl::rebuild_with(Histories h) {
  ++rebuilds;
  dirty = false;
  strip_ghosts();
  if (parallel()) {
    if (c.domain.balance_every > 0 && rebuilds % static_cast<std::size_t>(c.domain.balance_every) == 0)
      maybe_balance();
    migrate(h);
  }
  if (c.reorder_every > 0 && rebuilds % static_cast<std::size_t>(c.reorder_every) == 1 && rebuilds > 1)
    reorder_by_cell(h);
  if (parallel()) exchange_ghosts(2 * global_rmax() + c.skin);
  build_list(h, c.skin);
  x0.assign(p.x.begin(), p.x.begin() + static_cast<std::ptrdiff_t>(nlocal));
  y0.assign(p.y.begin(), p.y.begin() + static_cast<std::ptrdiff_t>(nlocal));
  z0.assign(p.z.begin(), p.z.begin() + static_cast<std::ptrdiff_t>(nlocal));
  update_clearance();
}

void Engine::Impl::update_clearance() {
  bodies_clear = x0.size() == nlocal;
  const double skin2 = c.skin * c.skin;
  for (std::size_t i = 0; i < nlocal && bodies_clear; ++i) {
    for (const auto& w : c.walls)
      bodies_clear = bodies_clear && wall_distance(w, x0[i], y0[i], z0[i]) > c.skin;
    const double pos[3] = {x0[i], y0[i], z0[i]};
    for (const auto& b : c.blocks) {
      double r2 = 0;
      for (int a = 0; a < 3; ++a) {
        const double d = pos[a] - std::clamp(pos[a], b.lo[a], b.hi[a]);
        r2 += d * d;
      }
      bodies_clear = bodies_clear && r2 > skin2;
    }
  }
}

// After a restore: ghosts and list from the current positions without counting a rebuild, with a doubled skin
// so that they hold every pair the interrupted run's list (built up to skin/2 of motion ago) could bring into
// contact before its next rebuild. Pairs apart add nothing, and lists are summed in partner-id order, so
// forces are bit for bit those of the uninterrupted run.
void Engine::Impl::restore_build(const Histories& h, bool keep_reference) {
  strip_ghosts();
  if (parallel()) exchange_ghosts(2 * global_rmax() + 2 * c.skin);
  build_list(h, 2 * c.skin);
  if (!keep_reference) {
    x0.assign(p.x.begin(), p.x.begin() + static_cast<std::ptrdiff_t>(nlocal));
    y0.assign(p.y.begin(), p.y.begin() + static_cast<std::ptrdiff_t>(nlocal));
    z0.assign(p.z.begin(), p.z.begin() + static_cast<std::ptrdiff_t>(nlocal));
  }
  update_clearance();
}

void Engine::Impl::fail(const std::string& message) const {
  throw RuntimeFailure(message);
}

// Every rank learns the first failing rank's message and throws it, so no rank waits in a collective for a
// rank that has given up.
void Engine::Impl::fail_collectively(const std::string& mine) const {
  if (!parallel()) fail(mine);
  int who = mine.empty() ? size : rank;
  MPI_Allreduce(MPI_IN_PLACE, &who, 1, MPI_INT, MPI_MIN, comm);
  std::string msg = rank == who ? mine : std::string();
  int len = static_cast<int>(msg.size());
  MPI_Bcast(&len, 1, MPI_INT, who, comm);
  msg.resize(static_cast<std::size_t>(len));
  MPI_Bcast(msg.data(), len, MPI_CHAR, who, comm);
  fail(fmt::format("rank {} of {}: {}", who, size, msg));
}

// The largest `mine` over the ranks and the message of the rank that has it (the lowest such rank), on every
// rank. Serial: the arguments.
std::pair<double, std::string> Engine::Impl::agree_worst(double mine, const std::string& message) const {
  if (!parallel()) return {mine, message};
  struct {
    double value;
    int rank;
  } in{mine, rank}, out{0, 0};
  MPI_Allreduce(&in, &out, 1, MPI_DOUBLE_INT, MPI_MAXLOC, comm);
  std::string msg = rank == out.rank ? message : std::string();
  int len = static_cast<int>(msg.size());
  MPI_Bcast(&len, 1, MPI_INT, out.rank, comm);
  msg.resize(static_cast<std::size_t>(len));
  MPI_Bcast(msg.data(), len, MPI_CHAR, out.rank, comm);
  return {out.value, msg};
}

// The deepest overlap among the local particles' contacts (pairs of the neighbour list, walls, blocks), as a
// fraction of the smaller diameter; with `only`, contacts involving one of those ids. Not collective.
OverlapReport Engine::Impl::scan_overlaps(const std::unordered_set<std::int64_t>* only) const {
  OverlapReport r;
  auto take = [&](double delta, double diameter, std::size_t i, const std::function<std::string()>& with) {
    if (!(delta > 0) || !(delta / diameter > r.fraction)) return;
    r.fraction = delta / diameter;
    r.summary = fmt::format("{:.4g} d between particle id {} and {} ({:.3g} % of the smaller diameter)",
                            delta, p.id[i], with(), 100 * r.fraction);
  };
  auto wanted = [&](std::int64_t id) { return !only || only->count(id) > 0; };
  for (std::size_t i = 0; i < nlocal; ++i) {
    for (std::uint32_t e = nl_offset[i]; e < nl_offset[i + 1]; ++e) {
      const std::uint32_t j = nl_j[e];
      if (!wanted(p.id[i]) && !wanted(nl_jid[e])) continue;
      const double dx = p.x[i] - p.x[j], dy = p.y[i] - p.y[j], dz = p.z[i] - p.z[j];
      take(p.radius[i] + p.radius[j] - std::sqrt(dx * dx + dy * dy + dz * dz),
           2 * std::min(p.radius[i], p.radius[j]), i,
           [&] { return fmt::format("particle id {}", nl_jid[e]); });
    }
    if (p.frozen[i] || !wanted(p.id[i])) continue;  // frozen particles do not touch walls and blocks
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

// The initial-overlap rule (kOverlapWarnFraction, kOverlapLimitFraction, Engine.hpp) on the deepest overlap
// of every rank: refused above the limit unless allow_overlap, a warning above the warning level. Records
// the report (constructor: `only` = nullptr). Collective: every rank throws or warns the same.
void Engine::Impl::check_overlaps(const std::unordered_set<std::int64_t>* only, const char* source) {
  const OverlapReport mine = scan_overlaps(only);
  const auto [fraction, message] = agree_worst(mine.fraction, mine.summary);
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
  if (!only) overlap0 = r;
}

void Engine::Impl::validate_config() const {
  if (c.law == NormalLaw::HertzMaterial)  // contact/HertzMindlinMaterial.hpp: ReferenceEngine only, so far
    throw InputError("engine configuration", "contact.law", "hertz_material",
                     "hooke or hertz (law hertz_material is not yet in the fast engine)");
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

namespace {
// Every particle of `p` from index `from` on: a finite positive radius and mass, a finite position, velocity
// and spin, and a centre outside every wall's half-space and every block (Walls.hpp). `source` names where
// the particles came from in the message.
void validate_particles(const Particles& p, const EngineConfig& c, const std::string& source,
                        std::size_t from = 0) {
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
    for (const auto& w : c.walls)
      if (behind_wall(w, p.x[i], p.y[i], p.z[i]))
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
}  // namespace

Engine::Engine(Particles particles, EngineConfig config) : impl_(std::make_unique<Impl>()) {
  auto& I = *impl_;
  I.c = std::move(config);
  I.validate_config();
  validate_particles(particles, I.c, "initial particles");
  zero_frozen(particles);
  I.friction = I.c.contact.mu > 0 && I.c.contact.kt > 0;
  I.setup_domain();
  I.p = std::move(particles);
  I.nlocal = I.p.size();
  if (I.parallel()) {  // everyone has everything: cut at the quantiles, keep ours (in the given order)
    I.balance_cuts(true);
    std::vector<std::uint32_t> mine;
    for (std::size_t i = 0; i < I.p.size(); ++i)
      if (I.owner_of(I.p.x[i], I.p.y[i], I.p.z[i]) == I.rank) mine.push_back(static_cast<std::uint32_t>(i));
    I.p.permute(mine);
    I.nlocal = mine.size();
  }
  I.resize_body_histories();
  Histories none;
  none.offset.assign(I.nlocal + 1, 0);
  I.rebuild_with(std::move(none));  // so that energies() sees the initial contacts
  I.check_overlaps(nullptr, "initial particles");
}

Engine::~Engine() = default;
Engine::Engine(Engine&&) noexcept = default;
Engine& Engine::operator=(Engine&&) noexcept = default;

const Particles& Engine::particles() const {
  return impl_->p;
}
Particles& Engine::mutable_particles() {
  if (impl_->parallel())
    throw RuntimeFailure(
        "Engine::mutable_particles() is for serial set-up; on several ranks use add_particles");
  return impl_->p;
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
  return impl_->nlocal;
}
std::size_t Engine::global_count() const {
  const auto& I = *impl_;
  if (!I.parallel()) return I.nlocal;
  std::uint64_t n = I.nlocal;
  MPI_Allreduce(MPI_IN_PLACE, &n, 1, MPI_UINT64_T, MPI_SUM, I.comm);
  return n;
}
std::size_t Engine::contact_count() const {
  const auto& I = *impl_;
  std::uint64_t n = I.contacts2;
  if (I.parallel()) MPI_Allreduce(MPI_IN_PLACE, &n, 1, MPI_UINT64_T, MPI_SUM, I.comm);
  return n / 2;
}
std::size_t Engine::neighbor_rebuilds() const {
  return impl_->rebuilds;
}
std::size_t Engine::reorders() const {
  return impl_->reorders;
}
int Engine::rank() const {
  return impl_->rank;
}
int Engine::ranks() const {
  return impl_->size;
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
  return impl_->rebalances;
}
std::array<std::vector<double>, 3> Engine::cuts() const {
  return impl_->cuts;
}

std::size_t Engine::memory_bytes() const {
  const auto& I = *impl_;
  auto bytes = [](const auto& v) { return v.capacity() * sizeof(v[0]); };
  const auto& p = I.p;
  std::size_t b = bytes(p.id) + bytes(p.frozen) + bytes(p.radius) + bytes(p.mass);
  for (const auto* v : dynamic_arrays(p)) b += bytes(*v);
  b += bytes(I.nl_offset) + bytes(I.nl_j) + bytes(I.nl_jid) + bytes(I.nl_shear) + bytes(I.nl_touch);
  b += bytes(I.x0) + bytes(I.y0) + bytes(I.z0);
  for (const auto& w : I.wall_shear) b += bytes(w);
  for (const auto& w : I.block_shear) b += bytes(w);
  b += bytes(I.cell_start) + bytes(I.cell_items) + bytes(I.cell_of) + bytes(I.scratch_pairs);
  for (const auto& s : I.send_idx) b += bytes(s);
  for (const auto& s : I.send_buf) b += bytes(s);
  for (const auto& s : I.recv_buf) b += bytes(s);
  return b;
}

bool Engine::Impl::needs_rebuild() const {
  const double lim = 0.25 * c.skin * c.skin;
  for (std::size_t i = 0; i < nlocal; ++i) {
    const double dx = p.x[i] - x0[i], dy = p.y[i] - y0[i], dz = p.z[i] - z0[i];
    if (dx * dx + dy * dy + dz * dz > lim) return true;
  }
  return false;
}

template <class Normal, bool kFriction>
void Engine::Impl::forces(bool update_history) {
  const std::size_t n = nlocal;
  std::fill(p.fx.begin(), p.fx.end(), 0.0), std::fill(p.fy.begin(), p.fy.end(), 0.0);
  std::fill(p.fz.begin(), p.fz.end(), 0.0), std::fill(p.tx.begin(), p.tx.end(), 0.0);
  std::fill(p.ty.begin(), p.ty.end(), 0.0), std::fill(p.tz.begin(), p.tz.end(), 0.0);
  std::size_t touching2 = 0;
  const ContactParameters& k = c.contact;
  ContactInput in{};
  ContactOutput out{};
  in.hertz_scale = 1.0;
  in.dt = c.dt;
  in.update_history = update_history;
  double dummy[3] = {0, 0, 0};

  // Pairs. A partner j >= n is a ghost: its force is computed here for our particle only (its owner computes
  // the mirrored pair for its own), so what is added to ghost slots is never used. Raw pointers, declared
  // non-aliasing, so the compiler keeps them in registers across the history stores.
  {
    const double* __restrict X = p.x.data();
    const double* __restrict Y = p.y.data();
    const double* __restrict Z = p.z.data();
    const double* __restrict VX = p.vx.data();
    const double* __restrict VY = p.vy.data();
    const double* __restrict VZ = p.vz.data();
    const double* __restrict WX = p.wx.data();
    const double* __restrict WY = p.wy.data();
    const double* __restrict WZ = p.wz.data();
    const double* __restrict R = p.radius.data();
    const double* __restrict M = p.mass.data();
    const std::uint8_t* __restrict FROZEN = p.frozen.data();
    double* __restrict FX = p.fx.data();
    double* __restrict FY = p.fy.data();
    double* __restrict FZ = p.fz.data();
    double* __restrict TX = p.tx.data();
    double* __restrict TY = p.ty.data();
    double* __restrict TZ = p.tz.data();
    const std::uint32_t* __restrict OFF = nl_offset.data();
    const std::uint32_t* __restrict J = nl_j.data();
    std::uint8_t* __restrict TOUCH = nl_touch.data();
    double* __restrict SHEAR = kFriction ? nl_shear.data() : nullptr;
    for (std::size_t i = 0; i < n; ++i) {
      const double xi = X[i], yi = Y[i], zi = Z[i], ri = R[i], mi = M[i];
      const bool frozen_i = FROZEN[i] != 0;
      for (std::uint32_t e = OFF[i]; e < OFF[i + 1]; ++e) {
        const std::uint32_t j = J[e];
        in.del[0] = xi - X[j], in.del[1] = yi - Y[j], in.del[2] = zi - Z[j];
        in.rsq = in.del[0] * in.del[0] + in.del[1] * in.del[1] + in.del[2] * in.del[2];
        in.radsum = ri + R[j];
        if (in.rsq >= in.radsum * in.radsum) {
          if (TOUCH[e]) {  // the contact just ended: its history ends with it (no write for pairs apart)
            TOUCH[e] = 0;
            if constexpr (kFriction) SHEAR[3 * e] = SHEAR[3 * e + 1] = SHEAR[3 * e + 2] = 0.0;
          }
          continue;
        }
        TOUCH[e] = 1;
        touching2 += j < n ? 2 : 1;
        const double mj = M[j];
        in.meff = frozen_i ? mj : FROZEN[j] ? mi : mi * mj / (mi + mj);
        in.vr[0] = VX[i] - VX[j], in.vr[1] = VY[i] - VY[j], in.vr[2] = VZ[i] - VZ[j];
        const double rj = R[j];
        if constexpr (Normal::kHertz) in.hertz_scale = hertz_scale_pair(ri, rj);
        in.wsum[0] = ri * WX[i] + rj * WX[j];
        in.wsum[1] = ri * WY[i] + rj * WY[j];
        in.wsum[2] = ri * WZ[i] + rj * WZ[j];
        evaluate_contact<Normal, kFriction>(k, in, kFriction ? &SHEAR[3 * e] : dummy, out);
        // Summed straight into memory in list order, as LAMMPS and the reference engine do.
        FX[i] += out.force[0], FY[i] += out.force[1], FZ[i] += out.force[2];
        FX[j] -= out.force[0], FY[j] -= out.force[1], FZ[j] -= out.force[2];
        if constexpr (kFriction) {
          TX[i] -= ri * out.tor[0], TY[i] -= ri * out.tor[1], TZ[i] -= ri * out.tor[2];
          TX[j] -= rj * out.tor[0], TY[j] -= rj * out.tor[1], TZ[j] -= rj * out.tor[2];
        }
      }
    }
  }

  // Walls: the pair law with the wall at rest, m_eff = m_i, radsum = r_i (LAMMPS fix wall/gran).
  for (std::size_t w = 0; w < c.walls.size(); ++w) {
    const PlaneWall& wall = c.walls[w];
    const std::vector<double>& coordv = wall.axis == 0 ? p.x : wall.axis == 1 ? p.y : p.z;
    for (std::size_t i = 0; i < n; ++i) {
      if (p.frozen[i]) continue;
      const double dist = wall.particles_above ? coordv[i] - wall.position : wall.position - coordv[i];
      double* shear = kFriction ? &wall_shear[w][3 * i] : dummy;
      const double ri = p.radius[i];
      if (dist > ri) {
        if constexpr (kFriction) shear[0] = shear[1] = shear[2] = 0.0;
        continue;
      }
      touching2 += 2;
      in.del[0] = in.del[1] = in.del[2] = 0.0;
      in.del[wall.axis] = wall.particles_above ? dist : -dist;
      in.rsq = dist * dist;
      in.radsum = ri;
      in.meff = p.mass[i];
      if constexpr (Normal::kHertz) in.hertz_scale = hertz_scale_wall(ri);
      in.vr[0] = p.vx[i], in.vr[1] = p.vy[i], in.vr[2] = p.vz[i];
      in.wsum[0] = ri * p.wx[i], in.wsum[1] = ri * p.wy[i], in.wsum[2] = ri * p.wz[i];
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
      for (int a = 0; a < 3; ++a) d[a] = pos[a] - std::clamp(pos[a], blk.lo[a], blk.hi[a]);
      double* shear = kFriction ? &block_shear[b][3 * i] : dummy;
      // The centre is outside the closed block (refused at set-up, a run stops when a centre enters:
      // initial_integrate), so the nearest point is a distinct point of its surface and d != 0.
      const double rsq = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
      in.radsum = ri;
      if (rsq > ri * ri) {
        if constexpr (kFriction) shear[0] = shear[1] = shear[2] = 0.0;
        continue;
      }
      touching2 += 2;
      in.del[0] = d[0], in.del[1] = d[1], in.del[2] = d[2];
      in.rsq = rsq;
      in.meff = p.mass[i];
      if constexpr (Normal::kHertz) in.hertz_scale = hertz_scale_wall(ri);
      in.vr[0] = p.vx[i], in.vr[1] = p.vy[i], in.vr[2] = p.vz[i];
      in.wsum[0] = ri * p.wx[i], in.wsum[1] = ri * p.wy[i], in.wsum[2] = ri * p.wz[i];
      evaluate_contact<Normal, kFriction>(k, in, shear, out);
      p.fx[i] += out.force[0], p.fy[i] += out.force[1], p.fz[i] += out.force[2];
      if constexpr (kFriction)
        p.tx[i] -= ri * out.tor[0], p.ty[i] -= ri * out.tor[1], p.tz[i] -= ri * out.tor[2];
    }
  }

  // Gravity along -x: F = -m g.
  if (c.gravity != 0.0)
    for (std::size_t i = 0; i < n; ++i) p.fx[i] -= p.mass[i] * c.gravity;
  contacts2 = touching2;
}

// First half of velocity Verlet. Returns an empty string, or what went wrong: a centre that crossed a wall
// plane or entered a block (walls and blocks are solid), a particle moving more than half the skin in one
// step, or a non-finite position. `vmax` is set to the largest speed |v| of a moving particle this step.
std::string Engine::Impl::initial_integrate(double& vmax) {
  const double dt = c.dt, half = 0.5 * dt;
  double worst = 0;
  std::size_t worst_i = 0;
  for (std::size_t i = 0; i < nlocal; ++i) {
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
  vmax = std::sqrt(worst) / dt;
  // Solid bodies: unless every centre was clear of them at the last list build (bodies_clear), one
  // branch-free pass per wall and block over every local centre (frozen ones never got there: refused at
  // set-up, and they do not move); the culprit is looked for only when there is one.
  std::size_t crossed = nlocal;
  std::string body;
  const double* __restrict X = p.x.data();
  const double* __restrict Y = p.y.data();
  const double* __restrict Z = p.z.data();
  const std::size_t nwalls = bodies_clear ? 0 : c.walls.size(), nblocks = bodies_clear ? 0 : c.blocks.size();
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
        steps + 1, p.id[i], p.radius[i], body, p.x[i], p.y[i], p.z[i], p.vx[i], p.vy[i], p.vz[i]);
  }
  if (worst <= 0.25 * c.skin * c.skin) return {};
  const double s = std::sqrt(worst);
  return fmt::format(
      "step {}: particle id {} moved {} d in one step (speed {} d/tau), more than half the neighbour skin "
      "({} d): contacts could be missed. Reduce dt, increase neighbor.skin, or check for an instability{}",
      steps + 1, p.id[worst_i], s, s / dt, 0.5 * c.skin,
      std::isfinite(s) ? "" : " (the position is not finite)");
}

// Whether a contact could go deeper than kImpactWarnFraction of a radius this step, from bounds alone: the
// fastest local particle (speed vmax) meeting another as fast head-on (2 vmax, m_eff <= m_max / 2) or a body
// at rest (vmax, m_eff <= m_max), with the heaviest mass and the smallest radius (the smallest Hertz scale,
// 2 r_min) seen at the last list build. Zero cost in ordinary runs; impact_check() then looks at the actual
// contacts. (A rank's fast particle is local to it, and its contacts with ghosts are in its list, so the rank
// owning the faster partner of every pair checks it.) The bound ignores overlaps already there: a static
// overload is not an impact.
bool Engine::Impl::impact_due(double vmax) const {
  if (!(vmax > 0) || mmax_seen <= 0) return false;
  const double scale = hertz_scale_wall(rmin_seen);
  const double pair = impact_overlap(c.law, c.contact.kn, 0.5 * mmax_seen, 2 * vmax, scale, 0.0, c.dt);
  const double body = impact_overlap(c.law, c.contact.kn, mmax_seen, vmax, scale, 0.0, c.dt);
  return std::max(pair, body) > kImpactWarnFraction * rmin_seen;
}

// The impact criterion on the actual contacts of the local particles: every pair of the neighbour list, wall
// and block contact that touches, or will within the next step, while closing at normal speed u gets
// impact_overlap(u) (Stability.hpp, from first touch) against the smaller radius. Above kImpactStopFraction
// every rank throws the worst case's message; above kImpactWarnFraction one warning per engine. Collective.
void Engine::Impl::impact_check() {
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
    const double ov = impact_overlap(c.law, c.contact.kn, meff, u, scale, 0.0, c.dt);
    if (!(ov / radius > worst.ratio)) return;
    worst = Case{ov / radius, u, delta, ov, meff, scale, radius, i, kind, partner};
  };
  for (std::size_t i = 0; i < nlocal; ++i) {
    for (std::uint32_t e = nl_offset[i]; e < nl_offset[i + 1]; ++e) {
      const std::uint32_t j = nl_j[e];
      const double dx = p.x[i] - p.x[j], dy = p.y[i] - p.y[j], dz = p.z[i] - p.z[j];
      const double r = std::sqrt(dx * dx + dy * dy + dz * dz);
      if (!(r > 0)) continue;
      const double u = -((p.vx[i] - p.vx[j]) * dx + (p.vy[i] - p.vy[j]) * dy + (p.vz[i] - p.vz[j]) * dz) / r;
      const double mi = p.mass[i], mj = p.mass[j];
      const double meff = p.frozen[i] ? mj : p.frozen[j] ? mi : mi * mj / (mi + mj);
      consider(u, p.radius[i] + p.radius[j] - r, meff, hertz_scale_pair(p.radius[i], p.radius[j]),
               std::min(p.radius[i], p.radius[j]), i, 0, nl_jid[e]);
    }
    if (p.frozen[i]) continue;
    const double v[3] = {p.vx[i], p.vy[i], p.vz[i]}, pos[3] = {p.x[i], p.y[i], p.z[i]};
    for (std::size_t k = 0; k < c.walls.size(); ++k) {
      const PlaneWall& w = c.walls[k];
      const double dist = wall_distance(w, pos[0], pos[1], pos[2]);
      const double u = w.particles_above ? -v[w.axis] : v[w.axis];
      consider(u, p.radius[i] - dist, p.mass[i], hertz_scale_wall(p.radius[i]), p.radius[i], i, 1,
               static_cast<std::int64_t>(k));
    }
    for (std::size_t b = 0; b < c.blocks.size(); ++b) {
      const Block& blk = c.blocks[b];
      double d[3], r2 = 0;
      for (int a = 0; a < 3; ++a) d[a] = pos[a] - std::clamp(pos[a], blk.lo[a], blk.hi[a]), r2 += d[a] * d[a];
      const double dist = std::sqrt(r2);
      if (!(dist > 0)) continue;
      const double u = -(v[0] * d[0] + v[1] * d[1] + v[2] * d[2]) / dist;
      consider(u, p.radius[i] - dist, p.mass[i], hertz_scale_wall(p.radius[i]), p.radius[i], i, 2,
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
        steps + 1, p.id[worst.i], partner, worst.u, std::max(worst.delta, 0.0), worst.overlap,
        100 * worst.ratio, worst.radius, worst.meff, c.contact.kn, 100 * kImpactWarnFraction,
        100 * kImpactStopFraction, impact_remedy(c, p, worst.meff, worst.u, worst.scale, worst.radius));
  }
  const auto [global, message] = agree_worst(worst.ratio, what);
  if (global > kImpactStopFraction) fail(message);
  if (global > kImpactWarnFraction && !impact_warned) {
    impact_warned = true;
    warnings.push_back(message + " (warned once per run)");
  }
}

void Engine::Impl::final_integrate() {
  const double half = 0.5 * c.dt;
  for (std::size_t i = 0; i < nlocal; ++i) {
    if (p.frozen[i]) continue;
    const double dtfm = half / p.mass[i];
    p.vx[i] += dtfm * p.fx[i], p.vy[i] += dtfm * p.fy[i], p.vz[i] += dtfm * p.fz[i];
    const double dtir = half / p.inertia(i);
    p.wx[i] += dtir * p.tx[i], p.wy[i] += dtir * p.ty[i], p.wz[i] += dtir * p.tz[i];
  }
  if (c.restriction) {  // enforced velocity in the restriction region (paper: -5 d < x < -d, v = (-0.2, 0,
                        // 0))
    const auto& r = *c.restriction;
    for (std::size_t i = 0; i < nlocal; ++i)
      if (!p.frozen[i] && p.x[i] > r[0][0] && p.x[i] < r[0][1] && p.y[i] > r[1][0] && p.y[i] < r[1][1] &&
          p.z[i] > r[2][0] && p.z[i] < r[2][1])
        p.vx[i] = c.restriction_velocity[0], p.vy[i] = c.restriction_velocity[1],
        p.vz[i] = c.restriction_velocity[2];
  }
}

void Engine::run(std::int64_t n) {
  run(n, {});
}

void Engine::run(std::int64_t n, const std::function<bool()>& stop) {
  auto& I = *impl_;
  if (I.dirty && !I.parallel())  // mutable_particles() may have moved particles: the set-up rules again
    validate_particles(I.p, I.c, "particles (after mutable_particles)");
  if (!I.set_up) {
    if (I.dirty) I.rebuild();
    I.compute_forces(false);
    I.set_up = true;
  }
  using clock = std::chrono::steady_clock;
  auto since = [](clock::time_point& t0) {
    const auto t1 = clock::now();
    const double s = std::chrono::duration<double>(t1 - t0).count();
    t0 = t1;
    return s;
  };
  auto& T = I.timings;
  for (std::int64_t s = 0; s < n; ++s) {
    auto t = clock::now();
    double vmax = 0;
    const std::string error = I.initial_integrate(vmax);
    int flags = (error.empty() ? 0 : 2) | ((I.dirty || I.needs_rebuild()) ? 1 : 0) |
                (stop && stop() ? 4 : 0) | (I.impact_due(vmax) ? 8 : 0);
    T.integrate += since(t);
    if (I.parallel()) MPI_Allreduce(MPI_IN_PLACE, &flags, 1, MPI_INT, MPI_BOR, I.comm);
    if (flags & 2) I.fail_collectively(error);
    if (flags & 1) {
      T.communicate += since(t);
      I.rebuild();  // migration and ghost exchange included
      T.neighbor += since(t);
    } else if (I.parallel()) {
      I.forward_ghosts();
      T.communicate += since(t);
    }
    I.compute_forces(true);
    if (flags & 8) I.impact_check();  // a fast particle somewhere: the actual contacts (collective)
    T.forces += since(t);
    I.final_integrate();
    T.integrate += since(t);
    ++I.steps;
    I.t = static_cast<double>(I.steps) * I.c.dt;
    if (flags & 4) break;
  }
}

Particles Engine::remove_below_x(double plane) {
  auto& I = *impl_;
  auto& p = I.p;
  Particles gone;
  std::vector<std::uint32_t> keep;
  for (std::size_t i = 0; i < I.nlocal; ++i) {
    if (p.x[i] < plane)
      append_particle(gone, p, i);
    else
      keep.push_back(static_cast<std::uint32_t>(i));
  }
  int any = gone.size() > 0;
  if (I.parallel()) MPI_Allreduce(MPI_IN_PLACE, &any, 1, MPI_INT, MPI_LOR, I.comm);
  if (!any) return gone;
  Histories h = I.collect_histories();
  I.strip_ghosts();
  if (keep.size() != I.nlocal) {
    I.select_locals(keep, h);
  }
  I.rebuild_with(std::move(h));  // indices changed: rebuild now, carrying the histories over by id
  return gone;
}

void Engine::add_particles(const Particles& more) {
  auto& I = *impl_;
  if (more.size() == 0) return;
  validate_particles(more, I.c, "added particles");
  Histories h = I.collect_histories();
  I.strip_ghosts();
  auto& p = I.p;
  std::size_t added = 0;
  for (std::size_t k = 0; k < more.size(); ++k) {
    if (I.parallel() && I.owner_of(more.x[k], more.y[k], more.z[k]) != I.rank) continue;
    append_particle(p, more, k);
    const std::size_t i = p.size() - 1;
    p.fx[i] = p.fy[i] = p.fz[i] = p.tx[i] = p.ty[i] = p.tz[i] = 0;
    ++added;
  }
  zero_frozen(p, I.nlocal);
  I.nlocal = p.size();
  h.add_empty(added);
  I.resize_body_histories();
  I.rebuild_with(std::move(h));
  const std::unordered_set<std::int64_t> ids(more.id.begin(), more.id.end());
  I.check_overlaps(&ids, "added particles");
  if (I.set_up) I.compute_forces(false);  // forces on the new particles before the next half kick
}

Particles Engine::gather_in_box(const std::array<double, 3>& lo, const std::array<double, 3>& hi) const {
  const auto& I = *impl_;
  const auto& p = I.p;
  std::vector<double> mine;
  for (std::size_t i = 0; i < I.nlocal; ++i)
    if (p.x[i] >= lo[0] && p.x[i] <= hi[0] && p.y[i] >= lo[1] && p.y[i] <= hi[1] && p.z[i] >= lo[2] &&
        p.z[i] <= hi[2])
      mine.insert(mine.end(), {pack_id(p.id[i]), p.x[i], p.y[i], p.z[i], p.radius[i]});
  std::vector<double> all;
  if (I.parallel()) {
    const auto S = static_cast<std::size_t>(I.size);
    int n = static_cast<int>(mine.size());
    std::vector<int> counts(S), displ(S);
    MPI_Allgather(&n, 1, MPI_INT, counts.data(), 1, MPI_INT, I.comm);
    int total = 0;
    for (std::size_t r = 0; r < S; ++r) displ[r] = total, total += counts[r];
    all.resize(static_cast<std::size_t>(total));
    MPI_Allgatherv(mine.data(), n, MPI_DOUBLE, all.data(), counts.data(), displ.data(), MPI_DOUBLE, I.comm);
  } else {
    all.swap(mine);
  }
  Particles out;
  for (std::size_t k = 0; k + 5 <= all.size(); k += 5)
    out.add(unpack_id(all[k]), all[k + 1], all[k + 2], all[k + 3], 2 * all[k + 4]);
  return out;
}

Energies Engine::energies() const {
  const auto& I = *impl_;
  const auto& p = I.p;
  const std::size_t n = I.nlocal;
  Energies e;
  for (std::size_t i = 0; i < n; ++i) {
    e.translational += 0.5 * p.mass[i] * (p.vx[i] * p.vx[i] + p.vy[i] * p.vy[i] + p.vz[i] * p.vz[i]);
    e.rotational += 0.5 * p.inertia(i) * (p.wx[i] * p.wx[i] + p.wy[i] * p.wy[i] + p.wz[i] * p.wz[i]);
    e.gravitational += p.mass[i] * I.c.gravity * p.x[i];
  }
  // Elastic energy of the normal springs: Hooke k d^2 / 2, Hertz (2/5) k sqrt(s) d^(5/2) (s = R_eff / R_ref,
  // ContactLaw.hpp), and of the tangential springs k_t f |s|^2 / 2.
  const double kn = I.c.contact.kn, kt = I.c.contact.kt;
  auto add = [&](double delta, double scale, const double* shear) {
    if (delta <= 0) return;
    const bool hertz = I.c.law == NormalLaw::Hertz;
    e.elastic += hertz ? 0.4 * kn * std::sqrt(scale) * std::pow(delta, 2.5) : 0.5 * kn * delta * delta;
    if (shear)
      e.elastic += 0.5 * kt * (hertz ? std::sqrt(scale * delta) : 1.0) *
                   (shear[0] * shear[0] + shear[1] * shear[1] + shear[2] * shear[2]);
  };
  if (I.nl_offset.size() == n + 1)
    for (std::size_t i = 0; i < n; ++i)
      for (std::uint32_t k = I.nl_offset[i]; k < I.nl_offset[i + 1]; ++k) {
        const std::uint32_t j = I.nl_j[k];
        if (j >= n && I.nl_jid[k] < p.id[i]) continue;  // a pair across ranks: counted by one side
        const double dx = p.x[i] - p.x[j], dy = p.y[i] - p.y[j], dz = p.z[i] - p.z[j];
        add(p.radius[i] + p.radius[j] - std::sqrt(dx * dx + dy * dy + dz * dz),
            hertz_scale_pair(p.radius[i], p.radius[j]), I.friction ? &I.nl_shear[3 * k] : nullptr);
      }
  for (std::size_t w = 0; w < I.c.walls.size(); ++w) {
    const PlaneWall& wall = I.c.walls[w];
    const std::vector<double>& coordv = wall.axis == 0 ? p.x : wall.axis == 1 ? p.y : p.z;
    for (std::size_t i = 0; i < n; ++i) {
      if (p.frozen[i]) continue;
      const double dist = wall.particles_above ? coordv[i] - wall.position : wall.position - coordv[i];
      add(p.radius[i] - dist, hertz_scale_wall(p.radius[i]), I.friction ? &I.wall_shear[w][3 * i] : nullptr);
    }
  }
  for (std::size_t b = 0; b < I.c.blocks.size(); ++b) {
    const Block& blk = I.c.blocks[b];
    for (std::size_t i = 0; i < n; ++i) {
      if (p.frozen[i]) continue;
      const double pos[3] = {p.x[i], p.y[i], p.z[i]};
      double r2 = 0;
      for (int a = 0; a < 3; ++a) {
        const double d = pos[a] - std::clamp(pos[a], blk.lo[a], blk.hi[a]);
        r2 += d * d;
      }
      add(p.radius[i] - std::sqrt(r2), hertz_scale_wall(p.radius[i]),
          I.friction ? &I.block_shear[b][3 * i] : nullptr);
    }
  }
  if (I.parallel()) {
    double v[4] = {e.translational, e.rotational, e.gravitational, e.elastic};
    MPI_Allreduce(MPI_IN_PLACE, v, 4, MPI_DOUBLE, MPI_SUM, I.comm);
    e = Energies{v[0], v[1], v[2], v[3]};
  }
  return e;
}

}  // namespace granflow::simulation

namespace granflow::simulation {

namespace {
// What must match between the run that wrote a checkpoint and the one that resumes it (not the rank count).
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

constexpr std::int64_t kEngineFormat = 2;  // per-particle histories, rank-count independent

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
  const auto& I = *impl_;
  const auto& p = I.p;
  const std::size_t n = I.nlocal;
  auto local = [&](const auto& v) {
    using T = typename std::decay_t<decltype(v)>::value_type;
    return gather0(I.comm, I.size, I.rank,
                   std::vector<T>(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(n)));
  };
  const Histories h = I.collect_histories();
  std::vector<std::uint32_t> hcount(n);
  for (std::size_t i = 0; i < n; ++i) hcount[i] = static_cast<std::uint32_t>(h.of(i));
  std::vector<std::int64_t> counts =
      gather0(I.comm, I.size, I.rank, std::vector<std::int64_t>{static_cast<std::int64_t>(n)});
  std::uint64_t c2 = I.contacts2;
  if (I.parallel()) MPI_Reduce(I.rank == 0 ? MPI_IN_PLACE : &c2, &c2, 1, MPI_UINT64_T, MPI_SUM, 0, I.comm);

  // Collective part first (every rank), then rank 0 writes.
  std::vector<std::int64_t> id = local(p.id);
  std::vector<std::uint8_t> frozen = local(p.frozen);
  std::vector<double> radius = local(p.radius), mass = local(p.mass);
  std::vector<std::vector<double>> dyn;
  for (const auto* v : dynamic_arrays(p)) dyn.push_back(local(*v));
  std::vector<double> x0 = local(I.x0), y0 = local(I.y0), z0 = local(I.z0);
  auto bodies = [&](const std::vector<std::vector<double>>& sets) {
    std::vector<double> flat;
    for (const auto& s : sets) {
      std::vector<double> all = gather0(I.comm, I.size, I.rank, s);
      flat.insert(flat.end(), all.begin(), all.end());
    }
    return flat;
  };
  std::vector<double> ws = bodies(I.wall_shear), bs = bodies(I.block_shear);
  std::vector<std::uint32_t> hc = gather0(I.comm, I.size, I.rank, hcount);
  std::vector<std::int64_t> hp = gather0(I.comm, I.size, I.rank, h.partner);
  std::vector<double> hs = gather0(I.comm, I.size, I.rank, h.shear);
  if (I.rank != 0) return;
  if (!out) throw RuntimeFailure("Engine::save: rank 0 needs a checkpoint writer");
  out->text("engine_config", fingerprint(I.c));
  out->scalar("engine_format", kEngineFormat);
  out->scalar("steps", I.steps);
  out->scalar("time", I.t);
  out->scalar("set_up", std::int64_t{I.set_up});
  out->scalar("dirty", std::int64_t{I.dirty});
  out->scalar("rebuilds", static_cast<std::int64_t>(I.rebuilds));
  out->scalar("reorders", static_cast<std::int64_t>(I.reorders));
  out->scalar("rebalances", static_cast<std::int64_t>(I.rebalances));
  out->scalar("contacts2", static_cast<std::int64_t>(c2));
  out->scalar("ranks", std::int64_t{I.size});
  for (int a = 0; a < 3; ++a) {
    out->scalar(fmt::format("grid_{}", "xyz"[a]), std::int64_t{I.dims[static_cast<std::size_t>(a)]});
    out->put(fmt::format("cuts_{}", "xyz"[a]), I.cuts[static_cast<std::size_t>(a)]);
  }
  out->put("rank_counts", counts);
  out->put("id", id);
  out->put("frozen", frozen);
  out->put("radius", radius);
  out->put("mass", mass);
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
  if (in.scalar_int("engine_format") != kEngineFormat)
    throw InputError(in.path(), "engine_format", std::to_string(in.scalar_int("engine_format")),
                     fmt::format("{} (written by this granflow version)", kEngineFormat));
  auto bad = [&](const std::string& field, const std::string& what, const std::string& allowed) {
    return InputError(in.path(), field, what, allowed);
  };
  // The whole state, as every rank sees it.
  Particles all;
  all.id = in.int64s("id");
  all.frozen = in.uint8s("frozen");
  all.radius = in.doubles("radius");
  all.mass = in.doubles("mass");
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
  const std::vector<std::int64_t> hp = in.int64s("history_partner");
  const std::vector<double> hs = in.doubles("history_shear");
  const std::vector<std::int64_t> counts = in.int64s("rank_counts");
  if (x0.size() != N || y0.size() != N || z0.size() != N)
    throw bad("/arrays/x0, y0, z0", "have the wrong length", std::to_string(N));
  const bool friction = config.contact.mu > 0 && config.contact.kt > 0;
  const std::size_t nw = friction ? config.walls.size() : 0, nb = friction ? config.blocks.size() : 0;
  if (ws.size() != 3 * N * nw)
    throw bad("/arrays/wall_shear", fmt::format("{} values", ws.size()), std::to_string(3 * N * nw));
  if (bs.size() != 3 * N * nb)
    throw bad("/arrays/block_shear", fmt::format("{} values", bs.size()), std::to_string(3 * N * nb));
  std::vector<std::uint64_t> hoff(N + 1, 0);
  if (hc.size() != N) throw bad("/arrays/history_count", "has the wrong length", std::to_string(N));
  for (std::size_t i = 0; i < N; ++i) hoff[i + 1] = hoff[i] + hc[i];
  if (hp.size() != hoff[N] || hs.size() != (friction ? 3 * hoff[N] : 0))
    throw bad("/arrays/history_*", "inconsistent contact histories", "a complete checkpoint");
  std::int64_t sum = 0;
  bool negative = false;
  for (std::int64_t v : counts) sum += v, negative = negative || v < 0;
  if (negative || sum != static_cast<std::int64_t>(N))
    throw bad("/arrays/rank_counts", "do not add up to the particles", std::to_string(N));

  Engine e(Particles{}, config);  // validates the configuration and sets up the domain
  auto& I = *e.impl_;
  validate_particles(all, config, in.path());
  zero_frozen(all);
  // Same rank count and grid: each rank takes back its own block in its order, with the cuts it had (bit for
  // bit). Otherwise: cut the stored state afresh and take what lies in our box.
  bool same = static_cast<std::int64_t>(counts.size()) == I.size && in.scalar_int("ranks") == I.size;
  for (int a = 0; a < 3; ++a)
    same = same && in.scalar_int(fmt::format("grid_{}", "xyz"[a])) == I.dims[static_cast<std::size_t>(a)];
  std::vector<std::uint32_t> mine;
  if (same) {
    std::size_t first = 0;
    for (int r = 0; r < I.rank; ++r) first += static_cast<std::size_t>(counts[static_cast<std::size_t>(r)]);
    for (std::size_t k = 0; k < static_cast<std::size_t>(counts[static_cast<std::size_t>(I.rank)]); ++k)
      mine.push_back(static_cast<std::uint32_t>(first + k));
    for (int a = 0; a < 3; ++a) {
      I.cuts[static_cast<std::size_t>(a)] = in.doubles(fmt::format("cuts_{}", "xyz"[a]));
      if (I.cuts[static_cast<std::size_t>(a)].size() !=
          static_cast<std::size_t>(I.dims[static_cast<std::size_t>(a)]) + 1)
        throw bad(fmt::format("/arrays/cuts_{}", "xyz"[a]), "has the wrong length",
                  "ranks along the axis + 1");
    }
  } else {
    I.p = all;
    I.nlocal = N;
    I.balance_cuts(true);
    for (std::size_t i = 0; i < N; ++i)
      if (!I.parallel() || I.owner_of(all.x[i], all.y[i], all.z[i]) == I.rank)
        mine.push_back(static_cast<std::uint32_t>(i));
  }
  I.p = all;
  I.p.permute(mine);
  I.nlocal = mine.size();
  const std::size_t n = I.nlocal;
  I.x0.resize(n), I.y0.resize(n), I.z0.resize(n);
  for (std::size_t k = 0; k < n; ++k) I.x0[k] = x0[mine[k]], I.y0[k] = y0[mine[k]], I.z0[k] = z0[mine[k]];
  auto bodies = [&](const std::vector<double>& flat, std::vector<std::vector<double>>& sets,
                    std::size_t count) {
    sets.assign(count, std::vector<double>(3 * n));
    for (std::size_t b = 0; b < count; ++b)
      for (std::size_t k = 0; k < n; ++k)
        for (int q = 0; q < 3; ++q) sets[b][3 * k + q] = flat[3 * N * b + 3 * mine[k] + q];
  };
  bodies(ws, I.wall_shear, nw);
  bodies(bs, I.block_shear, nb);
  Histories h;
  for (std::size_t k = 0; k < n; ++k) {
    for (std::uint64_t e2 = hoff[mine[k]]; e2 < hoff[mine[k] + 1]; ++e2) {
      h.partner.push_back(hp[e2]);
      if (friction) h.shear.insert(h.shear.end(), &hs[3 * e2], &hs[3 * e2] + 3);
    }
    h.offset.push_back(static_cast<std::uint32_t>(h.partner.size()));
  }
  I.steps = in.scalar_int("steps");
  I.t = in.scalar_double("time");
  I.set_up = in.scalar_int("set_up") != 0;
  I.dirty = in.scalar_int("dirty") != 0;
  I.rebuilds = static_cast<std::size_t>(in.scalar_int("rebuilds"));
  I.reorders = static_cast<std::size_t>(in.scalar_int("reorders"));
  I.rebalances = static_cast<std::size_t>(in.scalar_int("rebalances"));
  I.restore_build(h, same);
  // The touching count of the last force evaluation (for contact_count() before the next step).
  I.contacts2 = I.rank == 0 ? static_cast<std::size_t>(in.scalar_int("contacts2")) : 0;
  return e;
}

}  // namespace granflow::simulation
