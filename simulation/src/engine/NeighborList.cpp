// The neighbour list with the live contact histories (NeighborList.hpp).
#include "NeighborList.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "CpuDispatch.hpp"

namespace granflow::simulation::engine {

namespace {
constexpr double kInf = std::numeric_limits<double>::infinity();
}

Histories NeighborList::collect(const State& s, unsigned hw) const {
  const std::size_t n = s.nlocal;
  Histories h = Histories::none(n);
  if (offset.size() != n + 1) return h;  // no list yet
  if (full) {  // every row holds its particle's own springs: copied row by row
    for (std::size_t i = 0; i < n; ++i) {
      for (std::uint32_t e = offset[i]; e < offset[i + 1]; ++e)
        if (slot[e] != kNoSlot) {
          h.partner.push_back(s.p.id[j[e]]);
          if (hw) h.shear.insert(h.shear.end(), spring(e), spring(e) + hw);
        }
      h.offset[i + 1] = static_cast<std::uint32_t>(h.partner.size());
    }
    return h;
  }
  for (std::size_t i = 0; i < n; ++i)
    for (std::uint32_t e = offset[i]; e < offset[i + 1]; ++e)
      if (slot[e] != kNoSlot) {
        ++h.offset[i + 1];
        if (j[e] < n) ++h.offset[j[e] + 1];
      }
  for (std::size_t i = 0; i < n; ++i) h.offset[i + 1] += h.offset[i];
  h.partner.resize(h.offset[n]);
  if (hw) h.shear.resize(hw * h.offset[n]);
  std::vector<std::uint32_t> fill(h.offset.begin(), h.offset.end() - 1);
  for (std::size_t i = 0; i < n; ++i)
    for (std::uint32_t e = offset[i]; e < offset[i + 1]; ++e) {
      if (slot[e] == kNoSlot) continue;
      const std::uint32_t jj = j[e];
      const double* sp = spring(e);
      std::uint32_t k = fill[i]++;
      h.partner[k] = s.p.id[jj];  // the partner's id (ghost ids stay put between rebuilds)
      for (unsigned q = 0; q < hw; ++q) h.shear[hw * k + q] = sp[q];
      if (jj < n) {
        k = fill[jj]++;
        h.partner[k] = s.p.id[i];
        // seen from j: the tangential spring negated, a rolling displacement (q >= 3) the same
        // (contact/RollingSds.hpp)
        for (unsigned q = 0; q < hw; ++q) h.shear[hw * k + q] = q < 3 ? -sp[q] : sp[q];
      }
    }
  return h;
}

void NeighborList::build(const State& s, const Histories& h, double skin, unsigned hw, bool full_list,
                         bool newton_on) {
  full = full_list;
  newton = newton_on && !full_list;
  const Particles& p = s.p;
  const std::size_t n = p.size(), nl = s.nlocal;
  j.clear();
  offset.assign(nl + 1, 0);
  if (nl == 0) {
    slot.clear(), springs = ContactSlots{};
    return;
  }
  double lo[3] = {p.x[0], p.y[0], p.z[0]}, hi[3] = {p.x[0], p.y[0], p.z[0]}, rmax = 0;
  rmin_seen = kInf, mmax_seen = 0;
  for (std::size_t i = 0; i < n; ++i) {
    lo[0] = std::min(lo[0], p.x[i]), hi[0] = std::max(hi[0], p.x[i]);
    lo[1] = std::min(lo[1], p.y[i]), hi[1] = std::max(hi[1], p.y[i]);
    lo[2] = std::min(lo[2], p.z[i]), hi[2] = std::max(hi[2], p.z[i]);
    rmax = std::max(rmax, p.radius[i]);
    rmin_seen = std::min(rmin_seen, p.radius[i]), mmax_seen = std::max(mmax_seen, s.mass(i));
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
  cell_of_.resize(n);
  cell_start_.assign(ncell + 1, 0);
  for (std::size_t i = 0; i < n; ++i) {
    cell_of_[i] =
        static_cast<std::uint32_t>(cidx(cco(p.x[i], 0, nx), cco(p.y[i], 1, ny), cco(p.z[i], 2, nz)));
    ++cell_start_[cell_of_[i] + 1];
  }
  for (std::size_t k = 0; k < ncell; ++k) cell_start_[k + 1] += cell_start_[k];
  cell_items_.resize(n);
  {
    std::vector<std::uint32_t> fill(cell_start_.begin(), cell_start_.end() - 1);
    for (std::size_t i = 0; i < n; ++i) cell_items_[fill[cell_of_[i]]++] = static_cast<std::uint32_t>(i);
  }
  auto& cand = scratch_pairs_;
  for (std::size_t i = 0; i < nl; ++i) {
    const std::int64_t a = cco(p.x[i], 0, nx), b = cco(p.y[i], 1, ny), d = cco(p.z[i], 2, nz);
    cand.clear();
    for (std::int64_t da = std::max<std::int64_t>(a - 1, 0); da <= std::min(a + 1, nx - 1); ++da)
      for (std::int64_t db = std::max<std::int64_t>(b - 1, 0); db <= std::min(b + 1, ny - 1); ++db)
        for (std::int64_t dd = std::max<std::int64_t>(d - 1, 0); dd <= std::min(d + 1, nz - 1); ++dd) {
          const std::size_t cc = cidx(da, db, dd);
          for (std::uint32_t k = cell_start_[cc]; k < cell_start_[cc + 1]; ++k) {
            const std::uint32_t jj = cell_items_[k];
            // half: each local pair once (j > i); full: every partner but itself
            if ((full ? jj == i : jj < nl && jj <= i) || (s.frozen(i) && s.frozen(jj))) continue;
            if (newton && jj >= nl && p.id[jj] < p.id[i]) continue;  // the ghost's owner computes it
            const double dx = p.x[i] - p.x[jj], dy = p.y[i] - p.y[jj], dz = p.z[i] - p.z[jj];
            const double cut = p.radius[i] + p.radius[jj] + skin;
            if (dx * dx + dy * dy + dz * dz < cut * cut) cand.emplace_back(p.id[jj], jj);
          }
        }
    std::sort(cand.begin(), cand.end());  // by partner id: a summation order independent of storage
    for (const auto& pair : cand) j.push_back(pair.second);
    offset[i + 1] = static_cast<std::uint32_t>(j.size());
  }
  // What the list holds between rebuilds is exactly its entries (bytes() counts capacity), and the cell
  // scratch is given back: it is rebuilt with the list.
  j.shrink_to_fit(), offset.shrink_to_fit();
  std::vector<std::uint32_t>().swap(cell_start_), std::vector<std::uint32_t>().swap(cell_items_);
  std::vector<std::uint32_t>().swap(cell_of_);
  decltype(scratch_pairs_)().swap(scratch_pairs_);
  const std::size_t m = j.size();
  // Each touching contact of `h` found by partner id: first its index in h, then (counted) a slot in list
  // order, the pool exactly as large as the touching contacts (ContactSlots::compact). With newton, a pair
  // across ranks had its history with the smaller id only: when both are local now and the row is the other
  // particle's, the history is found under the partner, seen from it (`mirrored`): the tangential spring
  // (components 0-2) negated, a rolling displacement (3-5, RollingSds.hpp) the same from both sides.
  slot.assign(m, kNoSlot), slot.shrink_to_fit();
  springs = ContactSlots{};
  springs.width = hw ? hw : 3;
  std::size_t live = 0;
  std::vector<std::uint8_t> mirrored;
  if (newton) mirrored.assign(m, 0);
  auto find = [&](std::size_t a, std::int64_t b) {
    for (std::uint32_t e = h.offset[a]; e < h.offset[a + 1]; ++e)
      if (h.partner[e] == b) return e;
    return kNoSlot;
  };
  for (std::size_t i = 0; i < nl && h.offset.size() == nl + 1; ++i) {
    if (h.of(i) == 0 && !newton) continue;
    for (std::uint32_t k = offset[i]; k < offset[i + 1]; ++k)
    {
      std::uint32_t e = find(i, p.id[j[k]]);
      if (e == kNoSlot && newton && j[k] < nl && (e = find(j[k], p.id[i])) != kNoSlot) mirrored[k] = 1;
      if (e != kNoSlot) slot[k] = hw ? e : 0, ++live;
    }
  }
  if (!hw || live == 0) return;
  springs.shear.assign(hw * live, 0.0);
  std::uint32_t c = 0;
  for (std::size_t k = 0; k < m; ++k)
    if (slot[k] != kNoSlot) {
      const double sign = !mirrored.empty() && mirrored[k] ? -1.0 : 1.0;
      for (unsigned q = 0; q < hw; ++q)
        springs.shear[std::size_t{hw} * c + q] = (q < 3 ? sign : 1.0) * h.shear[std::size_t{hw} * slot[k] + q];
      slot[k] = c++;
    }
  springs.used = c;
}

namespace {
constexpr double kRound = 0x1.8p52;      // (v + kRound) - kRound = v rounded to an integer, for |v| < 2^51
constexpr double kLimitQuanta = 0x1p50;  // beyond this |x / q| the positions are kept as doubles
// Wrap-safety (RebuildReference): at a check |x / q - r| <= (1/2 + kMaxStepOverSkin) skin / q + 1, with
// skin / q <= kSpanQuanta, stays below 2^15 - 1 (the rounding of d adds < 2^-2 there).
static_assert((0.5 + RebuildReference::kMaxStepOverSkin) * RebuildReference::kSpanQuanta + 1 < 32767,
              "the 16-bit reference would wrap within one step's motion");

// x / q - r for the stored r mod 2^16 (`stored`), with inv_q = 1 / q a power of two: d = x inv_q - stored is
// rounded once (the product is exact), d - 2^16 round(d / 2^16) is exact (RebuildReference).
inline double quanta_from(double x, double inv_q, std::uint16_t stored) {
  const double d = x * inv_q - static_cast<double>(stored);
  const double w = (d * 0x1p-16 + kRound) - kRound;
  return d - 65536.0 * w;
}
}  // namespace

void RebuildReference::set(const double* x, const double* y, const double* z, std::size_t n, double skin,
                           bool here) {
  moved_ = here ? 0.0 : kInf;
  const double half = 0.5 * skin;
  // q: the smallest power of two with skin / q <= kSpanQuanta (so skin / q > kSpanQuanta / 2)
  int e = 0;
  std::frexp(skin / kSpanQuanta, &e);  // skin / kSpanQuanta in [2^(e-1), 2^e)
  q_ = std::ldexp(1.0, e);
  while (std::ldexp(skin, -(e - 1)) <= kSpanQuanta) q_ = std::ldexp(1.0, --e);
  while (std::ldexp(skin, -e) > kSpanQuanta) q_ = std::ldexp(1.0, ++e);
  inv_q_ = std::ldexp(1.0, -e);
  xq_.resize(n), yq_.resize(n), zq_.resize(n);
  double rmax = 0;  // max_i |r| over the coordinates (NaN or inf where a coordinate is not finite)
  auto quantise = [&](double v, std::uint16_t& out) {
    const double r = (v * inv_q_ + kRound) - kRound;  // round(v / q), exact for |v / q| < 2^51
    rmax = std::abs(r) > rmax || std::isnan(r) ? std::abs(r) : rmax;
    out = std::abs(r) <= kLimitQuanta ? static_cast<std::uint16_t>(static_cast<std::int64_t>(r)) : 0;
  };
  for (std::size_t i = 0; i < n; ++i) quantise(x[i], xq_[i]), quantise(y[i], yq_[i]), quantise(z[i], zq_[i]);
  wide_ = !(skin > 0 && std::isfinite(skin) && rmax <= kLimitQuanta);
  if (wide_) {
    std::vector<std::uint16_t>().swap(xq_), std::vector<std::uint16_t>().swap(yq_);
    std::vector<std::uint16_t>().swap(zq_);
    xd_.assign(x, x + n), yd_.assign(y, y + n), zd_.assign(z, z + n);
    slack_ = 0, lim2_ = half * half;
    skip_ = -1, step_err_ = 0;  // never skipped
    return;
  }
  std::vector<double>().swap(xd_), std::vector<double>().swap(yd_), std::vector<double>().swap(zd_);
  // the bound (NeighborList.hpp): |x_ref / q - r| <= 1/2 per coordinate, the read-back error es
  const double sqrt3 = std::nextafter(std::sqrt(3.0), 2.0);  // > sqrt(3)
  const double es = std::ldexp(rmax + 0x1p17, -53) + std::ldexp(1.0, -1074);
  slack_ = 0.5 * sqrt3 * q_;
  const double lim = half * inv_q_ * (1 - std::ldexp(1.0, -40)) - sqrt3 * (0.5 + es);
  lim2_ = lim * lim;
  // the motion bound (NeighborList.hpp): skip = q (lim - sqrt(3) (1/2 + es)) (1 - 2^-40), and per step the
  // rounding of x + s (<= 2^-53 |x| a coordinate, |x| <= (max |r| + 2^16) q between checks)
  skip_ = q_ * (lim - sqrt3 * (0.5 + es)) * (1 - std::ldexp(1.0, -40));
  step_err_ = sqrt3 * std::ldexp(rmax + 0x1p16, -53) * q_;
}

namespace {
// Whether some |(x, y, z)_i - ref_i|^2 > lim2: every particle tested, no early exit, so that the loop
// vectorises (AVX2: 4 particles a register); a NaN compares false, as ever.
GRANFLOW_HOT_LOOP bool any_beyond(const double* x, const double* y, const double* z, const double* rx,
                                  const double* ry, const double* rz, std::size_t n, double lim2) {
  unsigned beyond = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const double dx = x[i] - rx[i], dy = y[i] - ry[i], dz = z[i] - rz[i];
    beyond |= static_cast<unsigned>(dx * dx + dy * dy + dz * dz > lim2);
  }
  return beyond != 0;
}
// The same in quanta from the 16-bit reference (quanta_from).
GRANFLOW_HOT_LOOP bool any_beyond_quanta(const double* x, const double* y, const double* z,
                                         const std::uint16_t* rx, const std::uint16_t* ry,
                                         const std::uint16_t* rz, std::size_t n, double inv_q, double lim2) {
  unsigned beyond = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const double dx = quanta_from(x[i], inv_q, rx[i]), dy = quanta_from(y[i], inv_q, ry[i]),
                 dz = quanta_from(z[i], inv_q, rz[i]);
    beyond |= static_cast<unsigned>(dx * dx + dy * dy + dz * dz > lim2);
  }
  return beyond != 0;
}
}  // namespace

bool RebuildReference::exceeded(const double* x, const double* y, const double* z, std::size_t n) const {
  return wide_ ? any_beyond(x, y, z, xd_.data(), yd_.data(), zd_.data(), n, lim2_)
               : any_beyond_quanta(x, y, z, xq_.data(), yq_.data(), zq_.data(), n, inv_q_, lim2_);
}

bool RebuildReference::exceeded_after(double worst_s2, const double* x, const double* y, const double* z,
                                      std::size_t n) {
  // The largest step |s| <= sqrt(fl(|s|^2)) (1 + 2^-48) (the rounding of |s|^2 and of the root), plus the
  // rounding of x + s; the sum rounded up by (1 + 2^-50) a step, so that it never falls below the exact sum
  // (a NaN or inf step makes it NaN or inf: every particle tested).
  const double step = std::sqrt(worst_s2) * (1 + std::ldexp(1.0, -48)) + step_err_;
  moved_ = (moved_ + step) * (1 + std::ldexp(1.0, -50));
  if (moved_ <= skip_) return false;
  return exceeded(x, y, z, n);
}

void RebuildReference::positions(const double* x, const double* y, const double* z, std::size_t n, double* rx,
                                 double* ry, double* rz) const {
  if (wide_) {
    std::copy(xd_.begin(), xd_.begin() + n, rx), std::copy(yd_.begin(), yd_.begin() + n, ry);
    std::copy(zd_.begin(), zd_.begin() + n, rz);
    return;
  }
  // r = x / q - D, an integer: rounded to it (D is within es < 1/2 of x / q - r), then q r exactly
  auto back = [&](double v, std::uint16_t stored) {
    const double r = (v * inv_q_ - quanta_from(v, inv_q_, stored) + kRound) - kRound;
    return r * q_;
  };
  for (std::size_t i = 0; i < n; ++i)
    rx[i] = back(x[i], xq_[i]), ry[i] = back(y[i], yq_[i]), rz[i] = back(z[i], zq_[i]);
}

std::size_t RebuildReference::bytes() const {
  auto b = [](const auto& v) { return v.capacity() * sizeof(v[0]); };
  return b(xq_) + b(yq_) + b(zq_) + b(xd_) + b(yd_) + b(zd_);
}

std::size_t NeighborList::bytes() const {
  auto b = [](const auto& v) { return v.capacity() * sizeof(v[0]); };
  return b(offset) + b(j) + b(slot) + springs.bytes() + reference.bytes() + b(cell_start_) +
         b(cell_items_) + b(cell_of_) + b(scratch_pairs_);
}

std::vector<std::uint32_t> cell_order(const State& s, double skin) {
  const Particles& p = s.p;
  const std::size_t n = s.nlocal;
  std::vector<std::uint32_t> order(n);
  if (n == 0) return order;
  double lo[3] = {p.x[0], p.y[0], p.z[0]}, hi[3] = {p.x[0], p.y[0], p.z[0]}, rmax = 0;
  for (std::size_t i = 0; i < n; ++i) {
    lo[0] = std::min(lo[0], p.x[i]), hi[0] = std::max(hi[0], p.x[i]);
    lo[1] = std::min(lo[1], p.y[i]), hi[1] = std::max(hi[1], p.y[i]);
    lo[2] = std::min(lo[2], p.z[i]), hi[2] = std::max(hi[2], p.z[i]);
    rmax = std::max(rmax, p.radius[i]);
  }
  const double cell = 2 * rmax + skin;
  auto dim = [&](int a) { return static_cast<std::uint64_t>((hi[a] - lo[a]) / cell) + 1; };
  const std::uint64_t ny = dim(1), nz = dim(2);
  std::vector<std::uint64_t> key(n);
  for (std::size_t i = 0; i < n; ++i) {
    const auto a = static_cast<std::uint64_t>((p.x[i] - lo[0]) / cell);
    const auto b = static_cast<std::uint64_t>((p.y[i] - lo[1]) / cell);
    const auto d = static_cast<std::uint64_t>((p.z[i] - lo[2]) / cell);
    key[i] = (a * ny + b) * nz + d;
  }
  for (std::size_t i = 0; i < n; ++i) order[i] = static_cast<std::uint32_t>(i);
  std::stable_sort(order.begin(), order.end(),
                   [&](std::uint32_t u, std::uint32_t v) { return key[u] < key[v]; });
  return order;
}

}  // namespace granflow::simulation::engine
