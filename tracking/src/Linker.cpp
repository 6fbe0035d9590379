// Frame-to-frame linking (see Linker.hpp for the model). One push():
//   1. drop trajectories not seen for more than memory + 1 frame numbers;
//   2. predict every alive trajectory (own velocity, else the flow field, else the initial drift);
//   3. candidate edges (trajectory, detection) closer than search_range, from a cell list of the detections;
//   4. the exact min-cost assignment over all candidate edges (each connected component is independent, and
//      the solver only ever explores the component of the row it is placing);
//   5. update trajectories, the flow field and the statistics; unmatched detections start trajectories.
//
// Assignment. Minimising  sum_links d^2 + R^2 (unmatched trajectories + unmatched detections)  over partial
// matchings equals, up to the constant R^2 (T + D), minimising  sum_links (d^2 - 2 R^2): every link is worth
// 2 R^2 - d^2 >= R^2 > 0. As an assignment problem: one row per trajectory; one column per detection (cost
// d^2 - 2 R^2 on candidate edges) plus one private "lost" column per trajectory (cost 0). Every row must be
// assigned, a column at most once. Solved by successive shortest augmenting paths (the incremental
// Hungarian method in Jonker-Volgenant form): rows are added one at a time; Dijkstra on the sparse graph with
// column potentials v (reduced costs c - v, matched edges tight) finds the cheapest way to place the new row,
// stopping at the first free column it reaches (the row's own lost column is always free, so a search never
// leaves the row's neighbourhood by more than its cost allows); finalised columns' potentials are updated,
// and the path is augmented. A row whose cheapest column is free is placed at once (the zero-length path:
// the usual case when predictions are good). Exact for every component size; time ~ sum over rows of the
// explored neighbourhood, O(E log E) per row in the worst case, near O(E) for well-predicted frames.
#include "granflow/tracking/Linker.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <numbers>
#include <numeric>
#include <unordered_map>
#include <utility>

#include "granflow/schema/Error.hpp"

namespace granflow::tracking {

namespace {

constexpr double kMaxCoordinate = 1e12;  // px: larger detections are rejected (squared distances stay finite)
constexpr double kFieldMinWeight = 0.5;  // flow-field weight (links, halved each frame) that counts as data

struct Track {
  std::int64_t id = 0;
  std::int64_t last_frame = 0;
  double r = 0, c = 0;    // last position, px
  double vr = 0, vc = 0;  // last link velocity, px/frame (valid when points >= 2)
  double radius = 0;      // last detection's radius, px
  std::int64_t points = 0;
};

// Exponential moving average of link velocities: sums and weight halve every frame number.
struct FlowCell {
  double sr = 0, sc = 0, w = 0;
  std::int64_t frame = 0;

  void decay_to(std::int64_t f) {
    if (f > frame && w > 0) {
      const std::int64_t n = f - frame;
      const double k = n > 1100 ? 0.0 : std::ldexp(1.0, -static_cast<int>(n));
      sr *= k, sc *= k, w *= k;
    }
    frame = std::max(frame, f);
  }
  double weight_at(std::int64_t f) const {
    if (w <= 0) return 0;
    const std::int64_t n = f - frame;
    if (n <= 0) return w;
    return n > 1100 ? 0.0 : std::ldexp(w, -static_cast<int>(n));
  }
  void add(double vr, double vc, std::int64_t f) {
    decay_to(f);
    sr += vr, sc += vc, w += 1;
  }
};

}  // namespace

struct Linker::State {
  LinkerOptions opt;
  // adapt_search: sum of |dr|^2 and count of the one-frame links made at the current search range.
  double adapt_sum = 0;
  std::int64_t adapt_n = 0;
  void adapt_search_range();
  LinkStats stats;
  std::int64_t next_id = 0;
  bool have_frame = false;
  std::int64_t last_frame = 0;
  std::vector<Track> tracks;

  // Flow field: cells of opt.flow_cell px keyed by (cell row, cell col); the global mean beside it.
  std::unordered_map<std::int64_t, FlowCell> field;
  FlowCell global;

  // Scratch, reused from frame to frame.
  std::vector<double> pr, pc;  // predicted positions, per track
  // Cell list of the current detections (CSR by cell).
  double g_r0 = 0, g_c0 = 0, g_s = 1;
  int g_nr = 0, g_nc = 0;
  std::vector<int> g_start, g_items;
  // Candidate edges, CSR by track: detection index and raw squared distance.
  std::vector<int> e_start, e_det;
  std::vector<double> e_d2;
  // Assignment.
  std::vector<int> row_col, col_row, pred, label, done, done_list;
  std::vector<double> row_cost, v, dist, pred_cost;
  std::vector<std::pair<double, int>> heap;
  // Components (statistics).
  std::vector<int> parent, comp_nodes, comp_edges;
  // Drift estimate.
  std::vector<int> hist;
  std::vector<std::array<double, 2>> votes;

  void build_grid(std::span<const Detection> det);
  template <class Fn>
  void for_each_near(double r, double c, double R, std::span<const Detection> det, Fn&& fn) const;
  void find_edges(std::span<const Detection> det, std::int64_t frame);
  std::array<double, 2> field_velocity(double r, double c) const;
  std::array<double, 2> estimate_drift(std::int64_t frame, std::span<const Detection> det);
  void assign(int D);
  void sample_assignment(std::span<const Detection> det, std::int64_t frame);
  std::vector<int> nb_start, nb_items, nb_pair;  // sample_assignment: hard-disc neighbours, CSR by track
  std::vector<int> active;
  void component_stats(int D);
  std::int64_t cell_key(double r, double c) const;
  bool consensus_pass(std::int64_t frame, std::span<const Detection> det);
  std::vector<int> n_start, n_items, n_fill;
  std::vector<double> n_r, n_c, ur, uc;
  std::vector<std::array<double, 4>> n_box;
};

static double max_search_range(const LinkerOptions& o);  // below

// ---------------------------------------------------------------------------------------------------------
// Cell list: cells of side s >= search_range over the detections' bounding box, about 4 M cells at most.

void Linker::State::build_grid(std::span<const Detection> det) {
  const int M = static_cast<int>(det.size());
  g_nr = g_nc = 0;
  if (M == 0) return;
  double rmin = det[0].row, rmax = rmin, cmin = det[0].col, cmax = cmin;
  for (const auto& d : det) {
    rmin = std::min(rmin, d.row), rmax = std::max(rmax, d.row);
    cmin = std::min(cmin, d.col), cmax = std::max(cmax, d.col);
  }
  const double K = std::ceil(2.0 * std::sqrt(static_cast<double>(M))) + 6;  // cells per side, at most
  g_s = std::max(max_search_range(opt), std::max(rmax - rmin, cmax - cmin) / K);
  g_r0 = rmin, g_c0 = cmin;
  g_nr = static_cast<int>((rmax - rmin) / g_s) + 1;
  g_nc = static_cast<int>((cmax - cmin) / g_s) + 1;
  const int ncell = g_nr * g_nc;
  g_start.assign(static_cast<std::size_t>(ncell) + 1, 0);
  g_items.resize(static_cast<std::size_t>(M));
  auto cell_of = [&](const Detection& d) {
    const int a = std::min(g_nr - 1, static_cast<int>((d.row - g_r0) / g_s));
    const int b = std::min(g_nc - 1, static_cast<int>((d.col - g_c0) / g_s));
    return a * g_nc + b;
  };
  for (const auto& d : det) ++g_start[static_cast<std::size_t>(cell_of(d)) + 1];
  for (int k = 0; k < ncell; ++k) g_start[k + 1] += g_start[k];
  // Fill by decrementing from the cell's end, walking detections backwards: each cell lists ascending
  // indices.
  for (int j = M - 1; j >= 0; --j) g_items[--g_start[cell_of(det[j]) + 1]] = j;
  // g_start[k + 1] now holds cell k's start; shift back so that cell k is [g_start[k], g_start[k + 1]).
  for (int k = 0; k < ncell; ++k) g_start[k] = g_start[k + 1];
  g_start[ncell] = M;
}

// A trajectory or detection left unmatched costs L^2 (see LinkerOptions::unlinked_penalty).
constexpr int kFieldPasses = 3;          // re-predictions with the frame's own field, at most (step 4b)
constexpr int kConsensusPasses = 3;      // neighbour-consensus re-predictions, at most (step 4c)
constexpr int kConsensusNeighbours = 6;  // nearest linked neighbours whose median displacement is used
constexpr int kConsensusMin = 4;         // fewer linked neighbours within flow_cell: own prediction kept
constexpr double kConsensusShift = 0.5;  // re-predict when the consensus differs by more than this x L
constexpr int kSampleSweeps = 20;        // sample_assignment: Metropolis moves per trajectory with candidates

static double unlinked_distance(const LinkerOptions& o) {
  if (o.unlinked_penalty > 0) return std::min(o.unlinked_penalty, o.search_range);
  // Brownian: a link at the search range costs as much as leaving both unmatched (2 L^2 = R^2, Linker.hpp).
  return o.motion == Motion::Brownian ? o.search_range / std::numbers::sqrt2 : o.search_range;
}

// Brownian: the mean squared step over g frames, s_g^2 = 4 D g + 4 sigma^2 (px^2; Linker.hpp), or with
// D = 0, g (search_range / k)^2.
static double brownian_step2(const LinkerOptions& o, double g) {
  if (o.diffusion_px2 > 0) return 4 * o.diffusion_px2 * g + 4 * o.localisation_px * o.localisation_px;
  const double s1 = o.search_range / brownian_range_factor();
  return g * s1 * s1;
}

// The largest distance any trajectory is searched at: search_range, or for brownian the range after the
// longest gap memory allows, k s_{memory + 1}.
static double max_search_range(const LinkerOptions& o) {
  if (o.motion != Motion::Brownian) return o.search_range;
  return brownian_range_factor() * std::sqrt(brownian_step2(o, static_cast<double>(o.memory) + 1));
}

template <class Fn>
void Linker::State::for_each_near(double r, double c, double R, std::span<const Detection> det,
                                  Fn&& fn) const {
  if (g_nr == 0 || !std::isfinite(r) || !std::isfinite(c)) return;
  const double lo_r = (r - R - g_r0) / g_s, hi_r = (r + R - g_r0) / g_s;
  const double lo_c = (c - R - g_c0) / g_s, hi_c = (c + R - g_c0) / g_s;
  if (hi_r < 0 || hi_c < 0 || lo_r >= g_nr || lo_c >= g_nc) return;
  const int a0 = static_cast<int>(std::max(0.0, lo_r)), a1 = static_cast<int>(std::min(g_nr - 1.0, hi_r));
  const int b0 = static_cast<int>(std::max(0.0, lo_c)), b1 = static_cast<int>(std::min(g_nc - 1.0, hi_c));
  const double R2 = R * R;
  for (int a = a0; a <= a1; ++a)
    for (int b = b0; b <= b1; ++b) {
      const int k = a * g_nc + b;
      for (int q = g_start[k]; q < g_start[k + 1]; ++q) {
        const int j = g_items[q];
        const double dr = det[j].row - r, dc = det[j].col - c;
        const double d2 = dr * dr + dc * dc;
        if (d2 <= R2) fn(j, d2);
      }
    }
}

// Candidate edges and their costs: flow, the squared distance from the prediction; brownian, the negative
// log-likelihood of the step over the trajectory's gap g in px^2, s_1^2 |dr|^2 / s_g^2 + s_1^2 ln(s_g^2 /
// s_1^2) (Linker.hpp), searched within k s_g. Both plus the radius term.
void Linker::State::find_edges(std::span<const Detection> det, std::int64_t frame) {
  const int T = static_cast<int>(tracks.size());
  const double L = unlinked_distance(opt), twoL2 = 2 * L * L;
  const double rw = opt.radius_weight;
  const bool brownian = opt.motion == Motion::Brownian;
  const double s1 = brownian ? brownian_step2(opt, 1) : 0, k = brownian_range_factor();
  e_start.resize(static_cast<std::size_t>(T) + 1);
  e_det.clear();
  e_d2.clear();
  for (int i = 0; i < T; ++i) {
    e_start[i] = static_cast<int>(e_det.size());
    const double rt = tracks[i].radius;
    double R = opt.search_range, scale = 1, offset = 0;
    if (brownian) {
      const double sg = brownian_step2(opt, static_cast<double>(frame - tracks[i].last_frame));
      if (sg > s1) R = k * std::sqrt(sg), scale = s1 / sg, offset = s1 * std::log(sg / s1);
    }
    for_each_near(pr[i], pc[i], R, det, [&](int j, double d2) {
      d2 = d2 * scale + offset;
      if (rt > 0 && det[j].radius > 0) {  // radius 0: not estimated (Detection.hpp), no radius term
        const double dR = det[j].radius - rt;
        d2 += rw * dR * dR;
      }
      if (d2 >= twoL2) return;  // never cheaper than leaving both unmatched
      e_det.push_back(j);
      e_d2.push_back(d2);
    });
  }
  e_start[T] = static_cast<int>(e_det.size());
}

// ---------------------------------------------------------------------------------------------------------
// Flow field.

std::int64_t Linker::State::cell_key(double r, double c) const {
  auto idx = [&](double x) {
    const double k = std::floor(x / opt.flow_cell);
    return static_cast<std::int64_t>(std::clamp(k, -1e9, 1e9));
  };
  return idx(r) * 4000000001LL + idx(c);
}

std::array<double, 2> Linker::State::field_velocity(double r, double c) const {
  // Weights as of the last frame that updated the field, so that a gap in frame numbers ages all cells alike.
  const std::int64_t f = last_frame;
  auto centre = field.find(cell_key(r, c));
  if (centre != field.end() && centre->second.weight_at(f) >= kFieldMinWeight)
    return {centre->second.sr / centre->second.w, centre->second.sc / centre->second.w};
  double sr = 0, sc = 0, w = 0;
  for (int a = -1; a <= 1; ++a)
    for (int b = -1; b <= 1; ++b) {
      auto it = field.find(cell_key(r + a * opt.flow_cell, c + b * opt.flow_cell));
      if (it == field.end() || it->second.w <= 0) continue;
      const double we = it->second.weight_at(f), k = we / it->second.w;  // sums scaled to weight `we`
      sr += it->second.sr * k, sc += it->second.sc * k, w += we;
    }
  if (w >= kFieldMinWeight) return {sr / w, sc / w};
  return {global.sr / global.w, global.sc / global.w};  // caller checks global.w > 0
}

// ---------------------------------------------------------------------------------------------------------
// Initial drift: vote over the displacements (per frame elapsed) of all (trajectory, detection) pairs within
// search_range of the initial_velocity prediction; bins of ~1 px/frame; the peak of 3x3-bin sums, refined
// by the mean of the votes near it.

std::array<double, 2> Linker::State::estimate_drift(std::int64_t frame, std::span<const Detection> det) {
  const auto v0 = opt.initial_velocity;
  const int T = static_cast<int>(tracks.size());
  for (int i = 0; i < T; ++i) {
    const double dt = static_cast<double>(frame - tracks[i].last_frame);
    pr[i] = tracks[i].r + v0[0] * dt, pc[i] = tracks[i].c + v0[1] * dt;
  }
  find_edges(det, frame);
  if (e_det.empty()) return v0;
  const double R = opt.search_range;
  const double bin = std::max(1.0, R / 128);
  const int half = static_cast<int>(std::ceil(R / bin)) + 2, nb = 2 * half + 1;
  hist.assign(static_cast<std::size_t>(nb) * nb, 0);
  votes.clear();
  auto bin_of = [&](double x) {
    return std::clamp(static_cast<int>(std::lround(x / bin)) + half, 0, nb - 1);
  };
  for (int i = 0; i < T; ++i) {
    const double dt = static_cast<double>(frame - tracks[i].last_frame);
    for (int e = e_start[i]; e < e_start[i + 1]; ++e) {
      const Detection& d = det[e_det[e]];
      const std::array<double, 2> u{(d.row - tracks[i].r) / dt - v0[0], (d.col - tracks[i].c) / dt - v0[1]};
      votes.push_back(u);
      ++hist[static_cast<std::size_t>(bin_of(u[0])) * nb + bin_of(u[1])];
    }
  }
  int best = -1, ba = 0, bb = 0;
  for (int a = 1; a + 1 < nb; ++a)
    for (int b = 1; b + 1 < nb; ++b) {
      int s = 0;
      for (int x = -1; x <= 1; ++x)
        for (int y = -1; y <= 1; ++y) s += hist[static_cast<std::size_t>(a + x) * nb + (b + y)];
      if (s > best) best = s, ba = a, bb = b;
    }
  // Mean of the votes in the winning 3x3 block, then mean-shift steps with a radius of 1.5 bins.
  std::array<double, 2> m{(ba - half) * bin, (bb - half) * bin};
  double radius = 1.5 * bin;
  for (int iter = 0; iter < 4; ++iter) {
    double sr = 0, sc = 0;
    int n = 0;
    for (const auto& u : votes)
      if (std::abs(u[0] - m[0]) <= radius && std::abs(u[1] - m[1]) <= radius) sr += u[0], sc += u[1], ++n;
    if (n == 0) break;
    m = {sr / n, sc / n};
    radius = 1.0 * bin;
  }
  return {v0[0] + m[0], v0[1] + m[1]};
}

// ---------------------------------------------------------------------------------------------------------
// Neighbour consensus (step 4c of push): each trajectory's displacement is re-predicted with the median of
// the displacements that the current assignment gives its kConsensusNeighbours nearest linked neighbours
// (within flow_cell of it; at least kConsensusMin of them), when that differs from its prediction by more
// than kConsensusShift x L. Then the frame is assigned again. Returns whether any prediction changed.

bool Linker::State::consensus_pass(std::int64_t frame, std::span<const Detection> det) {
  const int T = static_cast<int>(tracks.size()), D = static_cast<int>(det.size());
  const double L = unlinked_distance(opt), rc = opt.flow_cell, rc2 = rc * rc;
  const double shift2 = kConsensusShift * kConsensusShift * L * L;
  // Linked trajectories' displacements per frame elapsed, and a cell list of their last positions.
  ur.assign(static_cast<std::size_t>(T), 0.0);
  uc.assign(static_cast<std::size_t>(T), 0.0);
  double r0 = 0, c0 = 0, r1 = 0, c1 = 0;
  bool any = false;
  for (int i = 0; i < T; ++i) {
    const Track& t = tracks[i];
    if (!any) r0 = r1 = t.r, c0 = c1 = t.c, any = true;
    r0 = std::min(r0, t.r), r1 = std::max(r1, t.r), c0 = std::min(c0, t.c), c1 = std::max(c1, t.c);
    const int j = row_col[i];
    if (j >= D) continue;
    const double gap = static_cast<double>(frame - t.last_frame);
    ur[i] = (det[j].row - t.r) / gap, uc[i] = (det[j].col - t.c) / gap;
  }
  const int nr = static_cast<int>(std::min(2048.0, (r1 - r0) / rc)) + 1;
  const int nc = static_cast<int>(std::min(2048.0, (c1 - c0) / rc)) + 1;
  const double sr = std::max(rc, (r1 - r0) / nr + 1e-9), sc = std::max(rc, (c1 - c0) / nc + 1e-9);
  n_start.assign(static_cast<std::size_t>(nr) * nc + 1, 0);
  auto cell = [&](const Track& t) {
    return std::min(nr - 1, static_cast<int>((t.r - r0) / sr)) * nc +
           std::min(nc - 1, static_cast<int>((t.c - c0) / sc));
  };
  for (int i = 0; i < T; ++i)
    if (row_col[i] < D) ++n_start[static_cast<std::size_t>(cell(tracks[i])) + 1];
  for (std::size_t k = 1; k < n_start.size(); ++k) n_start[k] += n_start[k - 1];
  n_items.resize(static_cast<std::size_t>(n_start.back()));
  n_fill.assign(n_start.begin(), n_start.end() - 1);
  n_r.resize(n_items.size());
  n_c.resize(n_items.size());
  // Each cell's range of linked displacements (min row, max row, min col, max col): the median of any
  // neighbours lies in the union of their cells' ranges, so a trajectory whose prediction is within the
  // shift of every point of that box cannot be moved (slow, well-predicted flows skip the search).
  const double inf = std::numeric_limits<double>::infinity();
  n_box.assign(static_cast<std::size_t>(nr) * nc, {inf, -inf, inf, -inf});
  for (int i = 0; i < T; ++i)
    if (row_col[i] < D) {
      const int k = cell(tracks[i]);
      const auto q = static_cast<std::size_t>(n_fill[k]++);
      n_items[q] = i, n_r[q] = tracks[i].r, n_c[q] = tracks[i].c;  // positions by cell: contiguous scans
      auto& bx = n_box[static_cast<std::size_t>(k)];
      bx = {std::min(bx[0], ur[i]), std::max(bx[1], ur[i]), std::min(bx[2], uc[i]), std::max(bx[3], uc[i])};
    }
  bool changed = false;
  constexpr int K = kConsensusNeighbours;
  for (int i = 0; i < T; ++i) {
    const Track& t = tracks[i];
    // The K nearest linked neighbours within flow_cell, by insertion into a sorted array.
    int nk = 0, best[K];
    double bd2[K];
    const int a = std::min(nr - 1, static_cast<int>((t.r - r0) / sr));
    const int b = std::min(nc - 1, static_cast<int>((t.c - c0) / sc));
    const int xa = std::max(0, a - 1), xb = std::min(nr - 1, a + 1);
    const int ya = std::max(0, b - 1), yb = std::min(nc - 1, b + 1);
    {
      const double gap = static_cast<double>(frame - t.last_frame);
      const double pu = (pr[i] - t.r) / gap, pv = (pc[i] - t.c) / gap;  // predicted displacement per frame
      std::array<double, 4> bx{inf, -inf, inf, -inf};
      for (int x = xa; x <= xb; ++x)
        for (int y = ya; y <= yb; ++y) {
          const auto& c = n_box[static_cast<std::size_t>(x) * nc + y];
          bx = {std::min(bx[0], c[0]), std::max(bx[1], c[1]), std::min(bx[2], c[2]), std::max(bx[3], c[3])};
        }
      if (!(bx[0] <= bx[1])) continue;  // no linked neighbour
      const double er = std::max(std::abs(bx[0] - pu), std::abs(bx[1] - pu)) * gap;
      const double ec = std::max(std::abs(bx[2] - pv), std::abs(bx[3] - pv)) * gap;
      if (er * er + ec * ec <= shift2) continue;  // no median of these can differ by more than the shift
    }
    for (int x = xa; x <= xb; ++x)
      for (int y = ya; y <= yb; ++y)
        for (int q = n_start[x * nc + y]; q < n_start[x * nc + y + 1]; ++q) {
          const double dr = n_r[q] - t.r, dc = n_c[q] - t.c, d2 = dr * dr + dc * dc;
          if (d2 > rc2 || (nk == K && d2 >= bd2[K - 1])) continue;
          const int j = n_items[q];
          if (j == i) continue;
          int m = nk < K ? nk++ : K - 1;
          for (; m > 0 && bd2[m - 1] > d2; --m) best[m] = best[m - 1], bd2[m] = bd2[m - 1];
          best[m] = j, bd2[m] = d2;
        }
    if (nk < kConsensusMin) continue;
    auto median = [&](const std::vector<double>& u) {
      double v[K];
      for (int m = 0; m < nk; ++m) {  // insertion sort of at most K values
        const double x = u[best[m]];
        int w = m;
        for (; w > 0 && v[w - 1] > x; --w) v[w] = v[w - 1];
        v[w] = x;
      }
      return nk % 2 ? v[nk / 2] : 0.5 * (v[nk / 2 - 1] + v[nk / 2]);
    };
    const double gap = static_cast<double>(frame - t.last_frame);
    const double qr = t.r + median(ur) * gap, qc = t.c + median(uc) * gap;
    const double er = qr - pr[i], ec = qc - pc[i];
    if (er * er + ec * ec > shift2) pr[i] = qr, pc[i] = qc, changed = true;
  }
  if (!changed) return false;
  find_edges(det, frame);
  assign(D);
  return true;
}

// ---------------------------------------------------------------------------------------------------------
// Assignment (see the file comment). Columns 0..D-1 are detections, D + i is track i's lost column.

void Linker::State::assign(int D) {
  const int T = static_cast<int>(tracks.size());
  const int ncol = D + T;
  const double L = unlinked_distance(opt), twoR2 = 2 * L * L;
  row_col.assign(static_cast<std::size_t>(T), -1);
  row_cost.assign(static_cast<std::size_t>(T), 0.0);
  col_row.assign(static_cast<std::size_t>(ncol), -1);
  v.assign(static_cast<std::size_t>(ncol), 0.0);
  dist.resize(static_cast<std::size_t>(ncol));
  pred.resize(static_cast<std::size_t>(ncol));
  pred_cost.resize(static_cast<std::size_t>(ncol));
  label.assign(static_cast<std::size_t>(ncol), 0);
  done.assign(static_cast<std::size_t>(ncol), 0);
  int stamp = 0;
  const auto heap_cmp = std::greater<std::pair<double, int>>();

  for (int i0 = 0; i0 < T; ++i0) {
    // Cheapest column of the new row in reduced cost; if it is free, that is the shortest path.
    int bc = D + i0;
    double bd = -v[bc], bcost = 0;
    for (int e = e_start[i0]; e < e_start[i0 + 1]; ++e) {
      const double cost = e_d2[e] - twoR2, dj = cost - v[e_det[e]];
      if (dj < bd) bd = dj, bc = e_det[e], bcost = cost;
    }
    if (col_row[bc] < 0) {
      col_row[bc] = i0, row_col[i0] = bc, row_cost[i0] = bcost;
      continue;
    }
    // Dijkstra from row i0 over columns.
    ++stamp;
    heap.clear();
    done_list.clear();
    auto relax = [&](int col, double d, int row, double cost) {
      if (done[col] == stamp) return;
      if (label[col] != stamp || d < dist[col]) {
        label[col] = stamp, dist[col] = d, pred[col] = row, pred_cost[col] = cost;
        heap.emplace_back(d, col);
        std::push_heap(heap.begin(), heap.end(), heap_cmp);
      }
    };
    relax(D + i0, -v[D + i0], i0, 0.0);
    for (int e = e_start[i0]; e < e_start[i0 + 1]; ++e) {
      const double cost = e_d2[e] - twoR2;
      relax(e_det[e], cost - v[e_det[e]], i0, cost);
    }
    int end = -1;
    while (!heap.empty()) {
      std::pop_heap(heap.begin(), heap.end(), heap_cmp);
      const auto [d, j] = heap.back();
      heap.pop_back();
      if (done[j] == stamp || d > dist[j]) continue;
      done[j] = stamp;
      done_list.push_back(j);
      const int r = col_row[j];
      if (r < 0) {
        end = j;
        break;
      }
      const double u = row_cost[r] - v[j];  // row r's dual: its matched edge is tight
      const int lost = D + r;
      relax(lost, std::max(d, d - v[lost] - u), r, 0.0);
      for (int e = e_start[r]; e < e_start[r + 1]; ++e) {
        const int k = e_det[e];
        const double cost = e_d2[e] - twoR2;
        relax(k, std::max(d, d + cost - v[k] - u), r, cost);
      }
    }
    // `end` always exists: row i0's own lost column is free and reachable.
    const double dend = dist[end];
    for (int j : done_list) v[j] += dist[j] - dend;
    for (int j = end;;) {
      const int r = pred[j];
      const int prev = row_col[r];
      col_row[j] = r, row_col[r] = j, row_cost[r] = pred_cost[j];
      if (r == i0) break;
      j = prev;
    }
  }
}

// Hard-disc pair weight (Linker.hpp, "Hard-disc exclusion"). The relative position r of two hard discs of
// diameter d diffuses with per-axis variance v per link and is reflected at |r| = d; its transition density
// p_hd obeys Chapman-Kolmogorov at the link's midpoint, and, the exterior's uniform density being
// stationary, detailed balance p_hd(m -> r1) = p_hd(r1 -> m):
//   p_hd(r0 -> r1; v) = integral dm  p_hd(r0 -> m; v/2) p_hd(r1 -> m; v/2).
// Both halves are clouds of kPairWalkers walkers started at r0 and at r1, moved for v/2 by kPairSubsteps
// Gaussian sub-steps each, a sub-step that would enter the disc refused (the small-step limit of reflection,
// the Monte Carlo Brownian dynamics of hard discs); the integral is the clouds' overlap, the mean over walker
// pairs of a Gaussian kernel of per-axis variance (kPairKernel^2 v). The same walkers without the disc give the
// free density's overlap, and the weight is the ratio of the two (the kernel's smoothing and the walkers'
// sampling error largely cancel in it). The sub-steps are drawn once from a fixed seed (common random
// numbers: the weight is a deterministic function of its arguments, as the Metropolis-Hastings sampler needs).

namespace {

constexpr int kPairWalkers = 64;    // walkers per cloud
constexpr int kPairSubsteps = 32;   // sub-steps per half link: per-axis sub-step variance v / 64
constexpr double kPairKernel = 0.3;  // overlap kernel's rms per axis, in sqrt(v)
constexpr double kPairReach = 2.5;  // pairs whose straight relative path stays d + 2.5 sqrt(v) away: weight 1

struct PairSteps {
  // Sub-step j of walker n of cloud c (0: from r0, 1: from r1), unit per-axis variance in total per half:
  // (x, y)[(c * kPairWalkers + n) * kPairSubsteps + j].
  std::vector<double> x, y;
  PairSteps() {
    const std::size_t n = 2 * static_cast<std::size_t>(kPairWalkers) * kPairSubsteps;
    x.resize(n), y.resize(n);
    std::uint64_t state = 0x243f6a8885a308d3ull;  // splitmix64 stream, then Box-Muller
    auto uniform = [&] {
      std::uint64_t z = (state += 0x9e3779b97f4a7c15ull);
      z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
      z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
      return (static_cast<double>((z ^ (z >> 31)) >> 11) + 0.5) * 0x1.0p-53;
    };
    for (std::size_t k = 0; k < n; ++k) {
      const double r = std::sqrt(-2 * std::log(uniform()) / kPairSubsteps), a = 2 * std::numbers::pi * uniform();
      x[k] = r * std::cos(a), y[k] = r * std::sin(a);
    }
  }
};

const PairSteps& pair_steps() {
  static const PairSteps s;
  return s;
}

// Distance from the origin to the segment a -> b.
double segment_distance(double ax, double ay, double bx, double by) {
  const double ux = bx - ax, uy = by - ay, uu = ux * ux + uy * uy;
  const double t = uu > 0 ? std::clamp(-(ax * ux + ay * uy) / uu, 0.0, 1.0) : 0.0;
  return std::hypot(ax + t * ux, ay + t * uy);
}

}  // namespace

double hard_disc_pair_weight(std::array<double, 2> r0, std::array<double, 2> r1, double v, double d) {
  if (!(d > 0) || !(v > 0)) return 1;
  // End points closer than d (localisation noise, a diameter given slightly large): d shrinks to the closer
  // one's distance, so that the pair is at contact there rather than impossible.
  d = std::min({d, std::hypot(r0[0], r0[1]), std::hypot(r1[0], r1[1])});
  const double sv = std::sqrt(0.5 * v);  // per-axis rms of a half link
  if (segment_distance(r0[0], r0[1], r1[0], r1[1]) >= d + kPairReach * std::sqrt(v)) return 1;
  const PairSteps& st = pair_steps();
  const double d2 = d * d;
  std::array<std::array<double, 2>, kPairWalkers> hd[2], fr[2];
  bool touched = false;  // no walker refused a sub-step: the clouds are the free ones, weight 1
  for (int c = 0; c < 2; ++c) {
    const auto& s0 = c == 0 ? r0 : r1;
    for (int n = 0; n < kPairWalkers; ++n) {
      double x = s0[0], y = s0[1], fx = s0[0], fy = s0[1];
      const std::size_t base = (static_cast<std::size_t>(c) * kPairWalkers + n) * kPairSubsteps;
      for (int j = 0; j < kPairSubsteps; ++j) {
        const double ux = sv * st.x[base + j], uy = sv * st.y[base + j];
        fx += ux, fy += uy;
        const double nx = x + ux, ny = y + uy;
        if (nx * nx + ny * ny >= d2)
          x = nx, y = ny;
        else
          touched = true;
      }
      hd[c][n] = {x, y}, fr[c][n] = {fx, fy};
    }
  }
  if (!touched) return 1;
  // Kernel terms below e^-30 of the largest are left out.
  const double inv2h2 = 1 / (2 * kPairKernel * kPairKernel * v), cut = 30 / inv2h2;
  double a = 0, b = 0;
  for (int n = 0; n < kPairWalkers; ++n)
    for (int q = 0; q < kPairWalkers; ++q) {
      const double hx = hd[0][n][0] - hd[1][q][0], hy = hd[0][n][1] - hd[1][q][1];
      const double fx = fr[0][n][0] - fr[1][q][0], fy = fr[0][n][1] - fr[1][q][1];
      const double h2 = hx * hx + hy * hy, f2 = fx * fx + fy * fy;
      if (h2 < cut) a += std::exp(-h2 * inv2h2);
      if (f2 < cut) b += std::exp(-f2 * inv2h2);
    }
  return b > 0 ? a / b : 1;
}

// Brownian, sample_assignment: Metropolis-Hastings over the frame's matchings that link the same
// trajectories as the most likely one (which trajectories are lost and which detections are new stays the
// most likely assignment's), from the most likely one, with the posterior P(M) ~ exp(-E(M) / s_1^2), E = sum
// over links of the cost (d^2 - 2 L^2, the assignment's) -- the costs are -s_1^2 ln of the step likelihood
// (find_edges), so exp(-E / s_1^2) is the likelihood of the frame's steps under M -- plus, with
// exclusion_diameter_px, the hard-disc pair terms below. A move picks a linked trajectory i (uniformly) and one
// of its deg_i candidate detections t (uniformly): t free: i moves to t; t held by trajectory k: i takes t and
// k takes i's detection (refused if k has no edge to it). Proposals are symmetric (an exchange of i and k is
// proposed through i or k alike, both ways). Why the linked set is held: a trajectory whose particle was not
// detected could take a neighbour's detection and leave the neighbour lost, which the frame's own steps
// cannot tell from the truth; only the next frames can (the particle reappears next to where it was), and a
// frame-by-frame sampler never sees them -- with 0.2 px noise and 5 % of detections missed, sampling that
// choice too read hard discs' D 1.4-5.3 % high at steps of 0.3 spacings (phi 0.05 and 0.2, with the
// exclusion; 2026-12-24, exploratory runs), against 0.99-1.014 with it held.
void Linker::State::sample_assignment(std::span<const Detection> det, std::int64_t frame) {
  const int T = static_cast<int>(tracks.size()), D = static_cast<int>(det.size());
  active.clear();  // the trajectories the most likely assignment links
  for (int i = 0; i < T; ++i)
    if (row_col[i] < D) active.push_back(i);
  if (active.empty()) return;
  const double temp = brownian_step2(opt, 1);  // s_1^2, px^2
  const double L = unlinked_distance(opt), twoL2 = 2 * L * L;
  // splitmix64, seeded by the frame number: the same input gives the same trajectories.
  std::uint64_t rng = 0x9e3779b97f4a7c15ull * static_cast<std::uint64_t>(frame + 1) + 0x2545f4914f6cdd1dull;
  auto next = [&] {
    std::uint64_t z = (rng += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
  };
  auto below = [&](std::uint64_t n) { return static_cast<int>(next() % n); };
  auto accept = [&](double dE, double hastings) {
    const double a = hastings * std::exp(-dE / temp);
    return a >= 1 || static_cast<double>(next() >> 11) * 0x1.0p-53 < a;
  };
  auto edge_cost = [&](int k, int col, double& cost) {
    for (int e = e_start[k]; e < e_start[k + 1]; ++e)
      if (e_det[e] == col) return cost = e_d2[e] - twoL2, true;
    return false;
  };

  // Hard-disc exclusion (exclusion_diameter_px > 0; Linker.hpp): E gains -s_1^2 ln w for every pair of
  // trajectories last seen in the same frame and both linked now, w = hard_disc_pair_weight of their relative
  // positions then and now. Pairs that no candidate links can bring within d + kPairReach sqrt(v) have w = 1
  // and are left out: neighbours are the active trajectories closer than reach_i + reach_k + d + 3 sqrt(v),
  // reach = the trajectory's longest candidate link.
  const double dx = opt.exclusion_diameter_px;
  const double D1 = opt.diffusion_px2 > 0 ? opt.diffusion_px2 : brownian_step2(opt, 1) / 4;  // px^2 / frame
  // Per pair, the energies of the link combinations (a, b) met so far (few: each trajectory has few
  // candidates), the last one met first.
  struct PairMemo {
    int a, b;
    double e;
  };
  std::vector<std::vector<PairMemo>> memo;
  std::vector<std::array<int, 2>> pairs;  // (i, k), i < k: the pair index p of nb_pair
  if (dx > 0) {
    std::vector<double> reach(static_cast<std::size_t>(T), 0.0);
    double reach_max = 0, vmax = 0;
    for (int i : active) {
      for (int e = e_start[i]; e < e_start[i + 1]; ++e) {
        const Detection& d = det[e_det[e]];
        reach[i] = std::max(reach[i], std::hypot(d.row - tracks[i].r, d.col - tracks[i].c));
      }
      reach_max = std::max(reach_max, reach[i]);
      vmax = std::max(vmax, 4 * D1 * static_cast<double>(frame - tracks[i].last_frame));  // both: 2 D g
    }
    std::vector<int> by_row = active;
    std::sort(by_row.begin(), by_row.end(), [&](int a, int b) { return tracks[a].r < tracks[b].r; });
    const double extra = dx + kPairReach * std::sqrt(vmax);
    for (std::size_t x = 0; x < by_row.size(); ++x) {
      const int i = by_row[x];
      for (std::size_t y = x + 1; y < by_row.size(); ++y) {
        const int k = by_row[y];
        if (tracks[k].r - tracks[i].r > reach[i] + reach_max + extra) break;
        const double v = 2 * D1 * static_cast<double>(2 * frame - tracks[i].last_frame - tracks[k].last_frame);
        const double lim = reach[i] + reach[k] + dx + kPairReach * std::sqrt(v);
        if (std::hypot(tracks[k].r - tracks[i].r, tracks[k].c - tracks[i].c) < lim)
          pairs.push_back({std::min(i, k), std::max(i, k)});
      }
    }
    memo.resize(pairs.size());
    nb_start.assign(static_cast<std::size_t>(T) + 1, 0);
    for (const auto& q : pairs) ++nb_start[q[0] + 1], ++nb_start[q[1] + 1];
    for (int i = 0; i < T; ++i) nb_start[i + 1] += nb_start[i];
    nb_items.resize(static_cast<std::size_t>(nb_start[T]));
    nb_pair.resize(nb_items.size());
    std::vector<int> fill(nb_start.begin(), nb_start.end() - 1);
    for (int p = 0; p < static_cast<int>(pairs.size()); ++p)
      for (int s = 0; s < 2; ++s) {
        const int a = pairs[p][s], b = pairs[p][1 - s], q = fill[a]++;
        nb_items[q] = b, nb_pair[q] = p;
      }
  }
  // -s_1^2 ln w of pair p in the current assignment (0 unless both are linked).
  auto pair_energy = [&](int p) {
    const int i = pairs[p][0], k = pairs[p][1], a = row_col[i], b = row_col[k];
    if (a >= D || b >= D) return 0.0;
    auto& m = memo[static_cast<std::size_t>(p)];
    for (std::size_t q = 0; q < m.size(); ++q)
      if (m[q].a == a && m[q].b == b) {
        if (q > 0) std::swap(m[q], m[0]);
        return m[0].e;
      }
    const double v = 2 * D1 * static_cast<double>(2 * frame - tracks[i].last_frame - tracks[k].last_frame);
    const double w = hard_disc_pair_weight({tracks[i].r - tracks[k].r, tracks[i].c - tracks[k].c},
                                           {det[a].row - det[b].row, det[a].col - det[b].col}, v, dx);
    m.push_back({a, b, w > 0 ? -temp * std::log(w) : std::numeric_limits<double>::infinity()});
    std::swap(m.back(), m[0]);
    return m[0].e;
  };
  // The pair terms of trajectory i and (k >= 0) k, each pair once.
  auto local_energy = [&](int i, int k) {
    double e = 0;
    for (int q = nb_start[i]; q < nb_start[i + 1]; ++q) e += pair_energy(nb_pair[q]);
    if (k >= 0)
      for (int q = nb_start[k]; q < nb_start[k + 1]; ++q)
        if (nb_items[q] != i) e += pair_energy(nb_pair[q]);
    return e;
  };
  auto set = [&](int r, int col, double cost) {
    row_col[r] = col, row_cost[r] = cost;
    if (col < D) col_row[col] = r;
  };

  const std::int64_t moves =
      static_cast<std::int64_t>(kSampleSweeps) * static_cast<std::int64_t>(active.size());
  for (std::int64_t n = 0; n < moves; ++n) {
    const int i = active[below(active.size())];
    const int deg = e_start[i + 1] - e_start[i];
    const int u = below(static_cast<std::uint64_t>(deg));
    const int t = e_det[e_start[i] + u];
    const double ct = e_d2[e_start[i] + u] - twoL2;
    const int c = row_col[i];
    const double cc = row_cost[i];
    // The set of linked trajectories stays the most likely assignment's (see above).
    if (t == c || t >= D || c >= D) continue;
    if (col_row[t] < 0) {  // a free detection
      const double before = dx > 0 ? local_energy(i, -1) : 0.0;
      col_row[c] = -1;
      set(i, t, ct);
      const double after = dx > 0 ? local_energy(i, -1) : 0.0;
      if (accept(ct - cc + after - before, 1)) continue;
      col_row[t] = -1;
      set(i, c, cc);
      continue;
    }
    const int k = col_row[t];  // held by k: exchange, if k has an edge to i's detection
    const double ckt = row_cost[k];
    double ckc = 0;
    if (!edge_cost(k, c, ckc)) continue;
    const double before = dx > 0 ? local_energy(i, k) : 0.0;
    set(i, t, ct);
    set(k, c, ckc);
    const double after = dx > 0 ? local_energy(i, k) : 0.0;
    if (accept(ct + ckc - cc - ckt + after - before, 1)) continue;
    set(i, c, cc);
    set(k, t, ckt);
  }
}

// Connected components of the candidate graph, for LinkStats.
void Linker::State::component_stats(int D) {
  const int T = static_cast<int>(tracks.size()), n = T + D;
  parent.resize(static_cast<std::size_t>(n));
  std::iota(parent.begin(), parent.end(), 0);
  auto find = [&](int x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  };
  for (int i = 0; i < T; ++i)
    for (int e = e_start[i]; e < e_start[i + 1]; ++e) {
      const int a = find(i), b = find(T + e_det[e]);
      if (a != b) parent[std::max(a, b)] = std::min(a, b);
    }
  comp_nodes.assign(static_cast<std::size_t>(n), 0);
  comp_edges.assign(static_cast<std::size_t>(n), 0);
  for (int x = 0; x < n; ++x) ++comp_nodes[find(x)];
  for (int i = 0; i < T; ++i) comp_edges[find(i)] += e_start[i + 1] - e_start[i];
  for (int x = 0; x < n; ++x) {
    if (parent[x] != x || comp_edges[x] == 0) continue;
    if (comp_edges[x] > 1) ++stats.groups;
    stats.largest_group = std::max<std::int64_t>(stats.largest_group, comp_nodes[x]);
  }
}

// ---------------------------------------------------------------------------------------------------------

std::string to_string(Motion m) {
  return m == Motion::Brownian ? "brownian" : "flow";
}

std::optional<Motion> motion_from_string(std::string_view s) {
  if (s == "flow") return Motion::Flow;
  if (s == "brownian") return Motion::Brownian;
  return std::nullopt;
}

double brownian_range_factor() {
  return std::sqrt(std::log(1 / kBrownianMissProbability));
}

LinkerOptions brownian_options(double diffusion_px2, double localisation_px, int memory) {
  LinkerOptions o;
  o.motion = Motion::Brownian;
  o.diffusion_px2 = diffusion_px2;
  o.localisation_px = localisation_px;
  o.memory = memory;
  o.radius_weight = 0;
  o.unlinked_penalty = 0;  // search_range / sqrt(2)
  o.estimate_initial_drift = false;
  o.predict = false;
  o.consensus = false;
  return o;
}

Linker::Linker(LinkerOptions options) : state_(std::make_unique<State>()) {
  auto positive = [](double x, const char* field, const char* allowed) {
    if (!(x > 0) || !std::isfinite(x)) throw InputError("linker", field, fmt::format("{}", x), allowed);
  };
  positive(options.search_range, "search_range", "> 0 px (finite)");
  if (options.memory < 0)
    throw InputError("linker", "memory", fmt::format("{}", options.memory), ">= 0 frames");
  positive(options.flow_cell, "flow_cell", "> 0 px (finite)");
  if (!(options.radius_weight >= 0) || !std::isfinite(options.radius_weight))
    throw InputError("linker", "radius_weight", fmt::format("{}", options.radius_weight), ">= 0 (finite)");
  if (!(options.unlinked_penalty >= 0) || !std::isfinite(options.unlinked_penalty))
    throw InputError("linker", "unlinked_penalty", fmt::format("{}", options.unlinked_penalty),
                     ">= 0 px (0: search_range)");
  if (!std::isfinite(options.initial_velocity[0]) || !std::isfinite(options.initial_velocity[1]))
    throw InputError("linker", "initial_velocity",
                     fmt::format("({}, {})", options.initial_velocity[0], options.initial_velocity[1]),
                     "finite px/frame (row, col)");
  if (!(options.diffusion_px2 >= 0) || !std::isfinite(options.diffusion_px2))
    throw InputError("linker", "diffusion_px2", fmt::format("{}", options.diffusion_px2),
                     ">= 0 px^2 per frame (finite; 0: from search_range)");
  if (!(options.localisation_px >= 0) || !std::isfinite(options.localisation_px))
    throw InputError("linker", "localisation_px", fmt::format("{}", options.localisation_px),
                     ">= 0 px (finite)");
  if (!(options.exclusion_diameter_px >= 0) || !std::isfinite(options.exclusion_diameter_px))
    throw InputError("linker", "exclusion_diameter_px", fmt::format("{}", options.exclusion_diameter_px),
                     ">= 0 px (finite; 0: point particles)");
  if (!(options.adapt_max_px >= 0) || !std::isfinite(options.adapt_max_px))
    throw InputError("linker", "adapt_max_px", fmt::format("{}", options.adapt_max_px),
                     ">= 0 px (finite; 0: 8 x search_range)");
  if (options.motion == Motion::Brownian && options.diffusion_px2 > 0) {
    // R = k s_1 (Linker.hpp): a true step is outside it with probability kBrownianMissProbability.
    options.search_range = brownian_range_factor() * std::sqrt(brownian_step2(options, 1));
    positive(options.search_range, "diffusion_px2", "a search range k sqrt(4 D + 4 sigma^2) > 0, finite");
  }
  state_->opt = options;
}

Linker::~Linker() = default;
Linker::Linker(Linker&&) noexcept = default;
Linker& Linker::operator=(Linker&&) noexcept = default;

const LinkStats& Linker::stats() const {
  return state_->stats;
}
const LinkerOptions& Linker::options() const {
  return state_->opt;
}

std::vector<std::int64_t> Linker::push(std::int64_t frame_number, std::span<const Detection> detections) {
  State& s = *state_;
  const LinkerOptions& o = s.opt;
  if (s.have_frame && frame_number <= s.last_frame)
    throw InputError("linker", "frame number", fmt::format("{}", frame_number),
                     fmt::format("greater than the previous frame's {}", s.last_frame));
  for (std::size_t k = 0; k < detections.size(); ++k) {
    const Detection& d = detections[k];
    if (!std::isfinite(d.row) || !std::isfinite(d.col) || std::abs(d.row) > kMaxCoordinate ||
        std::abs(d.col) > kMaxCoordinate)
      throw InputError("linker", fmt::format("frame {}, detection {} (row, col)", frame_number, k),
                       fmt::format("({}, {})", d.row, d.col), "finite coordinates within +-1e12 px");
  }
  const int D = static_cast<int>(detections.size());

  // 1. Forget trajectories missed in more than `memory` consecutive frame numbers.
  std::erase_if(s.tracks, [&](const Track& t) { return frame_number - t.last_frame > o.memory + 1; });
  const int T = static_cast<int>(s.tracks.size());

  // 2. Predictions.
  s.build_grid(detections);
  s.pr.resize(static_cast<std::size_t>(T));
  s.pc.resize(static_cast<std::size_t>(T));
  // Brownian: no predictor (each trajectory at its last position), no field pass, consensus or drift vote.
  const bool predict = o.predict && o.motion == Motion::Flow;
  std::array<double, 2> drift = o.initial_velocity;
  if (!predict)
    drift = {0, 0};
  else if (o.estimate_initial_drift && !(s.global.w > 0) && T > 0 && D > 0)
    drift = s.estimate_drift(frame_number, detections);
  for (int i = 0; i < T; ++i) {
    const Track& t = s.tracks[i];
    std::array<double, 2> vel{0, 0};
    if (predict) {
      if (t.points >= 2)
        vel = {t.vr, t.vc};
      else if (s.global.w > 0)
        vel = s.field_velocity(t.r, t.c);
      else
        vel = drift;
    }
    const double dt = static_cast<double>(frame_number - t.last_frame);
    s.pr[i] = t.r + vel[0] * dt, s.pc[i] = t.c + vel[1] * dt;
  }

  // 3.-4. Candidates and the assignment.
  s.find_edges(detections, frame_number);
  s.component_stats(D);
  s.assign(D);
  if (o.motion == Motion::Brownian && o.sample_assignment && T > 0 && D > 0)
    s.sample_assignment(detections, frame_number);

  // 4b. Second pass (predict only): where the flow changes faster than the trajectories' own velocities can
  // follow (a converging flow above an orifice, sparse frames), the links just made give this frame's local
  // field of displacements. A trajectory whose prediction differs from that field's by more than the unlinked
  // distance L is re-predicted with the field and the frame is assigned again. The field needs >= 5 links in
  // the 3 x 3 cells around a trajectory, so isolated pairs (two particles crossing) keep their own
  // velocities.
  for (int pass = 0; pass < kFieldPasses && predict && T > 0 && D > 0; ++pass) {
    const double L = unlinked_distance(o);
    // Every candidate displacement of this pass (trajectory position, velocity it implies), by the cell of
    // the trajectory: a PIV-like field that does not depend on which links the assignment chose.
    std::unordered_map<std::int64_t, std::vector<std::array<double, 5>>> now;
    for (int i = 0; i < T; ++i) {
      const Track& t = s.tracks[i];
      const double gap = static_cast<double>(frame_number - t.last_frame);
      auto& cell = now[s.cell_key(t.r, t.c)];
      for (int e = s.e_start[i]; e < s.e_start[i + 1]; ++e) {
        const Detection& d = detections[s.e_det[e]];
        cell.push_back({t.r, t.c, (d.row - t.r) / gap, (d.col - t.c) / gap, static_cast<double>(i)});
      }
    }
    bool changed = false;
    const double r2 = o.flow_cell * o.flow_cell, w = 0.5 * L, w2 = w * w;
    std::vector<std::array<double, 2>> votes;
    // The mode of the candidate velocities of the trajectories within flow_cell of a cell's centre: the
    // velocity with the most votes within L/2 (a particle image velocimetry estimate), refined by their mean.
    // Once per occupied cell (not per trajectory): (v_row, v_col, valid).
    std::unordered_map<std::int64_t, std::array<double, 3>> mode;
    auto cell_mode = [&](double r, double c) -> const std::array<double, 3>& {
      const std::int64_t key = s.cell_key(r, c);
      auto found = mode.find(key);
      if (found != mode.end()) return found->second;
      const double cr = (std::floor(r / o.flow_cell) + 0.5) * o.flow_cell;
      const double cc = (std::floor(c / o.flow_cell) + 0.5) * o.flow_cell;
      votes.clear();
      for (int a = -1; a <= 1; ++a)
        for (int b = -1; b <= 1; ++b) {
          auto it = now.find(s.cell_key(cr + a * o.flow_cell, cc + b * o.flow_cell));
          if (it == now.end()) continue;
          for (const auto& l : it->second) {
            const double dr = l[0] - cr, dc = l[1] - cc;
            if (dr * dr + dc * dc <= r2) votes.push_back({l[2], l[3]});
          }
        }
      std::array<double, 3> m{0, 0, 0};
      if (votes.size() >= 5) {
        std::size_t best = 0;
        int best_n = -1;
        const std::size_t stride = std::max<std::size_t>(1, votes.size() / 64);  // ~64 x V pair tests at most
        for (std::size_t u = 0; u < votes.size(); u += stride) {
          int n = 0;
          for (const auto& v : votes) {
            const double dr = v[0] - votes[u][0], dc = v[1] - votes[u][1];
            n += dr * dr + dc * dc <= w2;
          }
          if (n > best_n) best_n = n, best = u;
        }
        double sr = 0, sc = 0;
        int n = 0;
        for (const auto& v : votes) {
          const double dr = v[0] - votes[best][0], dc = v[1] - votes[best][1];
          if (dr * dr + dc * dc <= w2) sr += v[0], sc += v[1], ++n;
        }
        if (n >= 3) m = {sr / n, sc / n, 1};
      }
      return mode.emplace(key, m).first->second;
    };
    for (int i = 0; i < T; ++i) {
      const Track& t = s.tracks[i];
      const auto& m = cell_mode(t.r, t.c);
      if (m[2] == 0) continue;
      const double dt = static_cast<double>(frame_number - t.last_frame);
      const double qr = t.r + m[0] * dt, qc = t.c + m[1] * dt;
      if (std::hypot(qr - s.pr[i], qc - s.pc[i]) > L) s.pr[i] = qr, s.pc[i] = qc, changed = true;
    }
    if (!changed) break;
    s.find_edges(detections, frame_number);
    s.assign(D);
  }

  // 4c. Neighbour consensus (predict only).
  for (int pass = 0; pass < kConsensusPasses && predict && o.consensus && T > 0 && D > 0; ++pass)
    if (!s.consensus_pass(frame_number, detections)) break;

  // 5. Update.
  std::vector<std::int64_t> ids(static_cast<std::size_t>(D), -1);
  for (int i = 0; i < T; ++i) {
    const int j = s.row_col[i];
    if (j >= D) continue;  // lost this frame
    Track& t = s.tracks[i];
    const Detection& d = detections[j];
    const std::int64_t gap = frame_number - t.last_frame;
    const double vr = (d.row - t.r) / static_cast<double>(gap), vc = (d.col - t.c) / static_cast<double>(gap);
    t.vr = vr, t.vc = vc, t.r = d.row, t.c = d.col, t.radius = d.radius, t.last_frame = frame_number,
    ++t.points;
    ids[j] = t.id;
    ++s.stats.links;
    s.stats.step2_sum += (vr * vr + vc * vc) * static_cast<double>(gap);  // |dr|^2 / gap
    if (gap == 1) s.adapt_sum += vr * vr + vc * vc, ++s.adapt_n;
    if (gap > 1) ++s.stats.links_after_gap;
    if (predict) {
      s.field[s.cell_key(d.row, d.col)].add(vr, vc, frame_number);
      s.global.add(vr, vc, frame_number);
    }
  }
  for (int j = 0; j < D; ++j) {
    if (ids[j] >= 0) continue;
    Track t;
    t.id = s.next_id++;
    t.last_frame = frame_number;
    t.r = detections[j].row, t.c = detections[j].col, t.radius = detections[j].radius;
    t.points = 1;
    s.tracks.push_back(t);
    ids[j] = t.id;
    ++s.stats.new_trajectories;
  }
  s.stats.frames += 1;
  s.stats.detections += D;
  s.have_frame = true;
  s.last_frame = frame_number;
  if (o.adapt_search && o.motion == Motion::Brownian && o.diffusion_px2 == 0) s.adapt_search_range();
  return ids;
}

// The search range from the measured steps (LinkerOptions::adapt_search): the mean squared one-frame step m
// of the links made within R is that of a Rayleigh distribution of scale s cut at R,
//   m = s^2 f(x),  f(x) = 1 - x e^-x / (1 - e^-x),  x = R^2 / s^2,
// (the truncated second moment of P(|dr| > r) = exp(-r^2 / s^2)); s^2 = m / f(R^2 / s^2) by fixed-point
// iteration from s^2 = m (f rises with s^2 falling, so the iteration climbs monotonically to the root; it has
// one wherever m < R^2 / 2, the untruncated limit x -> 0 where f ~ x / 2). Then R = k s, clamped to [R / 2,
// 2 R] and to adapt_max_px; a change under 3 % keeps R (the estimate's sampling error over kAdaptSteps
// links is ~7 % in s, and each kept R keeps collecting).
void Linker::State::adapt_search_range() {
  if (adapt_n < kAdaptSteps) return;
  const double R = opt.search_range, m = adapt_sum / static_cast<double>(adapt_n);
  double s2 = m;
  for (int it = 0; it < 100 && m < 0.5 * R * R; ++it) {
    const double x = R * R / s2;
    const double f = x > 700 ? 1.0 : 1 - x * std::exp(-x) / -std::expm1(-x);
    const double next = m / f;
    if (std::abs(next - s2) <= 1e-9 * s2) break;
    s2 = next;
  }
  const double cap = opt.adapt_max_px > 0 ? opt.adapt_max_px : 8 * R;  // R here: the first R (never raised)
  double next = std::clamp(brownian_range_factor() * std::sqrt(s2), 0.5 * R, 2 * R);
  next = std::min(next, cap);
  if (std::abs(next - R) <= 0.03 * R) return;
  if (opt.adapt_max_px == 0) opt.adapt_max_px = cap;
  opt.search_range = next;
  adapt_sum = 0, adapt_n = 0;
}

}  // namespace granflow::tracking
