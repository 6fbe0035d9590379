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
  j.shrink_to_fit();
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

void RebuildReference::set(const double* x, const double* y, const double* z, std::size_t n, double skin) {
  const double half = 0.5 * skin;
  xf_.resize(n), yf_.resize(n), zf_.resize(n);
  double worst = 0;  // max_i |fx_i| + |fy_i| + |fz_i| (inf where a coordinate overflows a float)
  for (std::size_t i = 0; i < n; ++i) {
    xf_[i] = static_cast<float>(x[i]), yf_[i] = static_cast<float>(y[i]), zf_[i] = static_cast<float>(z[i]);
    worst = std::max(worst, std::abs(double{xf_[i]}) + std::abs(double{yf_[i]}) + std::abs(double{zf_[i]}));
  }
  // the bound (NeighborList.hpp: 3 components of <= 2^-150 each are < 2^-147); the double rounding of
  // `worst` (< 2^-51 relative, so < 2^-51 slack <= 2^-54 skin / 2) is inside the 2^-40 skin / 2 margin
  slack_ = std::ldexp(worst, -24) + std::ldexp(1.0, -147);
  wide_ = !(slack_ <= half / 8);
  if (wide_) {
    std::vector<float>().swap(xf_), std::vector<float>().swap(yf_), std::vector<float>().swap(zf_);
    xd_.assign(x, x + n), yd_.assign(y, y + n), zd_.assign(z, z + n);
    slack_ = 0, lim2_ = half * half;
    return;
  }
  std::vector<double>().swap(xd_), std::vector<double>().swap(yd_), std::vector<double>().swap(zd_);
  const double lim = half * (1 - std::ldexp(1.0, -40)) - slack_;
  lim2_ = lim * lim;
}

namespace {
// Whether some |(x, y, z)_i - ref_i|^2 > lim2: every particle tested, no early exit, so that the loop
// vectorises (the float reference widened 4 at a time with AVX2); a NaN compares false, as ever.
template <class T>
GRANFLOW_HOT_LOOP bool any_beyond(const double* x, const double* y, const double* z, const T* rx, const T* ry,
                                  const T* rz, std::size_t n, double lim2) {
  unsigned beyond = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const double dx = x[i] - double{rx[i]}, dy = y[i] - double{ry[i]}, dz = z[i] - double{rz[i]};
    beyond |= static_cast<unsigned>(dx * dx + dy * dy + dz * dz > lim2);
  }
  return beyond != 0;
}
}  // namespace

bool RebuildReference::exceeded(const double* x, const double* y, const double* z, std::size_t n) const {
  return wide_ ? any_beyond(x, y, z, xd_.data(), yd_.data(), zd_.data(), n, lim2_)
               : any_beyond(x, y, z, xf_.data(), yf_.data(), zf_.data(), n, lim2_);
}

std::size_t RebuildReference::bytes() const {
  auto b = [](const auto& v) { return v.capacity() * sizeof(v[0]); };
  return b(xf_) + b(yf_) + b(zf_) + b(xd_) + b(yd_) + b(zd_);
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
