// Frame-to-frame linking against known truth: synthetic particles with known identities, detected with noise;
// every link is scored (the id of the same true particle in the previous frame, or a fresh id for a particle
// new in view), so each test can fail.
#include <fmt/format.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cstdlib>
#include <cmath>
#include <functional>
#include <limits>
#include <map>
#include <numbers>
#include <numeric>
#include <random>
#include <set>
#include <string>
#include <vector>

#include "TestSupport.hpp"
#include "granflow/tracking/Linker.hpp"
#include "granflow/tracking/Tracker.hpp"

using namespace granflow;
using namespace granflow::tracking;
using granflow::test::expect_input_error;

namespace {

using Pos = std::array<double, 2>;

struct Frame {
  std::int64_t number = 0;
  Detections det;
  std::vector<int> truth;  // true particle of each detection
};

struct Score {
  std::int64_t correct = 0, total = 0;
  double fraction() const { return total > 0 ? static_cast<double>(correct) / total : 0.0; }
};

// Pushes the frames; scores every detection after the first frame: correct when it carries the id its true
// particle had in the previous frame, or, for a particle not detected in the previous frame, an id never
// returned before. `ids_of` (optional) collects the ids given to each true particle.
Score link_and_score(Linker& linker, const std::vector<Frame>& frames,
                     std::map<int, std::set<std::int64_t>>* ids_of = nullptr) {
  std::map<int, std::int64_t> prev;
  std::set<std::int64_t> used;
  Score s;
  for (std::size_t k = 0; k < frames.size(); ++k) {
    const auto ids = linker.push(frames[k].number, frames[k].det);
    EXPECT_EQ(ids.size(), frames[k].det.size());
    std::map<int, std::int64_t> cur;
    for (std::size_t j = 0; j < ids.size(); ++j) {
      const int p = frames[k].truth[j];
      if (k > 0) {
        ++s.total;
        auto it = prev.find(p);
        const bool ok = it != prev.end() ? ids[j] == it->second : used.count(ids[j]) == 0;
        s.correct += ok ? 1 : 0;
      }
      cur[p] = ids[j];
      if (ids_of) (*ids_of)[p].insert(ids[j]);
    }
    for (const auto& [p, id] : cur) used.insert(id);
    prev = std::move(cur);
  }
  return s;
}

// A lattice of nr x nc points, spacing `a`, each displaced by a uniform jitter in [-j, j] per axis.
std::vector<Pos> jittered_lattice(int nr, int nc, double a, double j, Pos origin, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(-j, j);
  std::vector<Pos> p;
  for (int r = 0; r < nr; ++r)
    for (int c = 0; c < nc; ++c) p.push_back({origin[0] + r * a + u(rng), origin[1] + c * a + u(rng)});
  return p;
}

// Particle p at frame t is at start[p] + velocity(start[p]) * t, detected with Gaussian noise of `noise` px
// when inside the window [lo, hi); detections are shuffled within each frame.
std::vector<Frame> stream(const std::vector<Pos>& start, const std::function<Pos(const Pos&)>& velocity,
                          const std::vector<std::int64_t>& frame_numbers, Pos lo, Pos hi, double noise,
                          std::mt19937_64& rng) {
  std::normal_distribution<double> n(0, noise);
  std::vector<Frame> frames;
  for (std::int64_t t : frame_numbers) {
    Frame f;
    f.number = t;
    std::vector<int> order(start.size());
    for (std::size_t p = 0; p < start.size(); ++p) order[p] = static_cast<int>(p);
    std::shuffle(order.begin(), order.end(), rng);
    for (int p : order) {
      const Pos v = velocity(start[p]);
      const Pos x{start[p][0] + v[0] * t, start[p][1] + v[1] * t};
      if (x[0] < lo[0] || x[0] >= hi[0] || x[1] < lo[1] || x[1] >= hi[1]) continue;
      Detection d;
      d.row = x[0] + (noise > 0 ? n(rng) : 0.0);
      d.col = x[1] + (noise > 0 ? n(rng) : 0.0);
      f.det.push_back(d);
      f.truth.push_back(p);
    }
    frames.push_back(std::move(f));
  }
  return frames;
}

std::vector<std::int64_t> range(std::int64_t n) {
  std::vector<std::int64_t> r(static_cast<std::size_t>(n));
  for (std::int64_t k = 0; k < n; ++k) r[k] = k;
  return r;
}

Detection at(double row, double col) {
  Detection d;
  d.row = row, d.col = col;
  return d;
}

// Cost of the assignment the linker made between two frames (sum of squared link distances, search_range^2
// per unmatched trajectory and per unmatched detection); frame 0's ids are 0..n0-1.
double assignment_cost(const Detections& f0, const Detections& f1, const std::vector<std::int64_t>& ids1,
                       double R) {
  double cost = 0;
  int links = 0;
  for (std::size_t j = 0; j < f1.size(); ++j) {
    if (ids1[j] >= static_cast<std::int64_t>(f0.size())) continue;
    const Detection& a = f0[static_cast<std::size_t>(ids1[j])];
    const double d2 = std::pow(a.row - f1[j].row, 2) + std::pow(a.col - f1[j].col, 2);
    EXPECT_LE(d2, R * R * (1 + 1e-12));
    cost += d2, ++links;
  }
  return cost + R * R * static_cast<double>(f0.size() + f1.size() - 2 * links);
}

// Exhaustive minimum of the same cost.
double brute_force_cost(const Detections& f0, const Detections& f1, double R) {
  std::vector<bool> used(f1.size(), false);
  double best = std::numeric_limits<double>::infinity();
  std::function<void(std::size_t, double, int)> rec = [&](std::size_t i, double acc, int links) {
    if (i == f0.size()) {
      best = std::min(best, acc + R * R * static_cast<double>(f0.size() + f1.size() - 2 * links));
      return;
    }
    rec(i + 1, acc, links);
    for (std::size_t j = 0; j < f1.size(); ++j) {
      const double d2 = std::pow(f0[i].row - f1[j].row, 2) + std::pow(f0[i].col - f1[j].col, 2);
      if (used[j] || d2 > R * R) continue;
      used[j] = true;
      rec(i + 1, acc + d2, links + 1);
      used[j] = false;
    }
  };
  rec(0, 0.0, 0);
  return best;
}

// Dense O(n^3) Hungarian method (rows <= columns) as an independent reference: rows = trajectories, columns =
// detections then one "lost" column per trajectory.
double dense_reference_cost(const Detections& f0, const Detections& f1, double R) {
  const int n = static_cast<int>(f0.size()), m = static_cast<int>(f1.size()) + n;
  const double big = 1e9, R2 = R * R;
  auto cost = [&](int i, int j) {  // 1-based
    if (j <= static_cast<int>(f1.size())) {
      const double d2 =
          std::pow(f0[i - 1].row - f1[j - 1].row, 2) + std::pow(f0[i - 1].col - f1[j - 1].col, 2);
      return d2 <= R2 ? d2 - 2 * R2 : big;
    }
    return j - static_cast<int>(f1.size()) == i ? 0.0 : big;
  };
  std::vector<double> u(n + 1, 0), v(m + 1, 0), minv(m + 1);
  std::vector<int> p(m + 1, 0), way(m + 1, 0);
  std::vector<bool> usedc(m + 1);
  for (int i = 1; i <= n; ++i) {
    p[0] = i;
    int j0 = 0;
    std::fill(minv.begin(), minv.end(), std::numeric_limits<double>::infinity());
    std::fill(usedc.begin(), usedc.end(), false);
    do {
      usedc[j0] = true;
      const int i0 = p[j0];
      double delta = std::numeric_limits<double>::infinity();
      int j1 = 0;
      for (int j = 1; j <= m; ++j)
        if (!usedc[j]) {
          const double cur = cost(i0, j) - u[i0] - v[j];
          if (cur < minv[j]) minv[j] = cur, way[j] = j0;
          if (minv[j] < delta) delta = minv[j], j1 = j;
        }
      for (int j = 0; j <= m; ++j)
        if (usedc[j])
          u[p[j]] += delta, v[j] -= delta;
        else
          minv[j] -= delta;
      j0 = j1;
    } while (p[j0] != 0);
    do {
      const int j1 = way[j0];
      p[j0] = p[j1];
      j0 = j1;
    } while (j0);
  }
  double total = 0;
  for (int j = 1; j <= m; ++j)
    if (p[j] != 0) total += cost(p[j], j);
  return total + R2 * (n + static_cast<double>(f1.size()));
}

}  // namespace

TEST(Linker, SlowUniformDriftAllLinksCorrect) {
  std::mt19937_64 rng(1);
  const auto start = jittered_lattice(24, 25, 20, 3, {10, 10}, rng);  // 600 particles
  const auto frames = stream(
      start,
      [](const Pos&) {
        return Pos{0.2, 0.1};
      },
      range(100), {0, 0}, {1e9, 1e9}, 0.2, rng);
  Linker linker(LinkerOptions{});
  std::map<int, std::set<std::int64_t>> ids_of;
  const Score s = link_and_score(linker, frames, &ids_of);
  EXPECT_EQ(s.total, 600 * 99);
  EXPECT_EQ(s.correct, s.total);
  ASSERT_EQ(ids_of.size(), 600u);
  std::set<std::int64_t> all;
  for (const auto& [p, ids] : ids_of) {
    EXPECT_EQ(ids.size(), 1u) << "particle " << p;
    all.insert(*ids.begin());
  }
  EXPECT_EQ(all.size(), 600u);
  EXPECT_EQ(*all.rbegin(), 599);  // ids from 0, in creation order, none wasted
  EXPECT_EQ(linker.stats().frames, 100);
  EXPECT_EQ(linker.stats().detections, 60000);
  EXPECT_EQ(linker.stats().links, 600 * 99);
  EXPECT_EQ(linker.stats().links_after_gap, 0);
  EXPECT_EQ(linker.stats().new_trajectories, 600);
}

TEST(Linker, FirstFrameIdsFollowDetectionOrder) {
  Linker linker(LinkerOptions{});
  const Detections f0{at(0, 0), at(100, 0), at(0, 100)};
  EXPECT_EQ(linker.push(7, f0), (std::vector<std::int64_t>{0, 1, 2}));
  // One continues (listed last), two new detections far away get 3 and 4 in the order given.
  const Detections f1{at(500, 500), at(300, 300), at(0.5, 100)};
  EXPECT_EQ(linker.push(8, f1), (std::vector<std::int64_t>{3, 4, 2}));
}

TEST(Linker, FastDriftLargerThanHalfTheSpacingFoundByTheVote) {
  // 8 px/frame at a spacing of 20 px, search range 25 px: every prediction has several candidates and the
  // whole view is one ambiguous group; the first links rely on the drift vote. All 600 particles stay in
  // view (births and deaths are the next case).
  std::mt19937_64 rng(2);
  const auto start = jittered_lattice(24, 25, 20, 3, {0, 0}, rng);
  const auto frames = stream(
      start,
      [](const Pos&) {
        return Pos{6.4, -4.8};
      },
      range(100), {-1e9, -1e9}, {1e9, 1e9}, 0.1, rng);
  LinkerOptions o;
  o.search_range = 25;
  ASSERT_TRUE(o.estimate_initial_drift);
  Linker linker(o);
  const Score s = link_and_score(linker, frames);
  EXPECT_EQ(s.total, 600 * 99);
  EXPECT_GE(s.fraction(), 0.999) << s.correct << " of " << s.total;
  EXPECT_GE(linker.stats().largest_group, 1100);
  EXPECT_EQ(linker.stats().new_trajectories, 600);

  // 12 px/frame along the rows, more than half the spacing: without the vote (initial velocity 0) the optimal
  // first links go to the neighbours 8 px away and the wrong velocities persist (the neighbour consensus
  // repairs a part: 0.61 correct, 0.09 without it); with it, every link is right.
  const auto frames12 = stream(
      start,
      [](const Pos&) {
        return Pos{12, 0};
      },
      range(30), {-1e9, -1e9}, {1e9, 1e9}, 0.1, rng);
  Linker voted(o);
  EXPECT_GE(link_and_score(voted, frames12).fraction(), 0.999);
  o.estimate_initial_drift = false;
  Linker blind(o);
  EXPECT_LT(link_and_score(blind, frames12).fraction(), 0.7);
}

TEST(Linker, FastDriftThroughAWindow) {
  // The same 8 px/frame drift seen through a fixed window: ~14 particles enter and ~14 leave per frame and
  // new trajectories are predicted from the flow field. (With search range 25 px at this spacing, a birth
  // and a death two or three spacings apart, as at the window's corners, are dearer than shifting the links
  // between them by one spacing, 2 * 25^2 > 3 * 20^2: the optimum of the documented cost, not of the truth.
  // A range below spacing / sqrt(2) has no such cheaper shifts.)
  std::mt19937_64 rng(12);
  const auto start = jittered_lattice(67, 50, 20, 3, {-830, 0}, rng);
  const auto frames = stream(
      start,
      [](const Pos&) {
        return Pos{6.4, -4.8};
      },
      range(100), {0, 0}, {490, 500}, 0.1, rng);
  LinkerOptions o;
  o.search_range = 12;
  Linker linker(o);
  const Score s = link_and_score(linker, frames);
  EXPECT_GT(s.total, 55000);
  EXPECT_GE(s.fraction(), 0.999) << s.correct << " of " << s.total;
  EXPECT_GT(linker.stats().new_trajectories, 600 + 90 * 10);  // entries through the top and right edges
}

TEST(Linker, FastDriftThroughAWindowWithALargeSearchRange) {
  // The fast-flow case the tracker must handle: a search range larger than the spacing (25 px at 20 px) and
  // particles entering and leaving. With the classic rule (unmatched cost = search_range^2) the shifted
  // chains described above win; with unlinked_penalty below half the spacing they cannot, and >= 99.9 % of
  // the links are right whatever the memory.
  std::mt19937_64 rng(12);
  const auto start = jittered_lattice(67, 50, 20, 3, {-830, 0}, rng);
  const auto frames = stream(
      start,
      [](const Pos&) {
        return Pos{6.4, -4.8};
      },
      range(100), {0, 0}, {490, 500}, 0.1, rng);
  for (int memory : {0, 3}) {
    LinkerOptions o;
    o.search_range = 25;
    o.memory = memory;
    Linker classic(o);
    const double f_classic = link_and_score(classic, frames).fraction();
    o.unlinked_penalty = 7;
    Linker linker(o);
    const Score s = link_and_score(linker, frames);
    EXPECT_GE(s.fraction(), 0.999) << "memory " << memory << ": " << s.correct << " of " << s.total;
    EXPECT_LT(f_classic, s.fraction()) << "memory " << memory;
  }
}

TEST(Linker, SpatiallyVaryingFlowNeedsThePredictor) {
  // Columns 20 px apart move down at 1 ... 8 px/frame; particles 14 px apart along the flow (+-1 px), so
  // in the fast columns the particle behind is nearer to the old position than the particle itself.
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<Pos> start;
  for (int k = 0; k < 25; ++k)
    for (int q = 0; q < 95; ++q) start.push_back({-820 + 14.0 * q + u(rng), 10 + 20.0 * k + u(rng)});
  auto velocity = [](const Pos& p) { return Pos{1 + 7 * (p[1] - 10) / 480, 0}; };
  const auto frames = stream(start, velocity, range(60), {0, 0}, {500, 520}, 0.1, rng);
  LinkerOptions o;
  o.search_range = 10;
  Linker predicted(o);
  const Score good = link_and_score(predicted, frames);
  EXPECT_GT(good.total, 40000);
  EXPECT_GE(good.fraction(), 0.999) << good.correct << " of " << good.total;

  o.predict = false;
  Linker nearest(o);
  const Score bad = link_and_score(nearest, frames);
  EXPECT_LT(bad.fraction(), 0.97) << bad.correct << " of " << bad.total;
}

TEST(Linker, FlowFieldPredictsNewTrajectoriesLocally) {
  // Two streams in opposite directions (down at column 100, up at column 300, 8 px/frame, 40 px apart): the
  // global mean velocity is ~0, so only the local field predicts a newcomer's second position. Newcomers A
  // and B appear at frame 10 beside the streams; at frame 11 another particle appears exactly where each was.
  std::vector<Pos> start;
  for (int q = 0; q < 14; ++q)
    start.push_back({-120 + 40.0 * q, 100}), start.push_back({-120 + 40.0 * q, 300});
  auto stream_at = [&](std::int64_t t, Detections& d) {
    for (std::size_t p = 0; p < start.size(); ++p) {
      const double r = start[p][0] + (start[p][1] < 200 ? 8.0 : -8.0) * static_cast<double>(t);
      if (r >= 0 && r < 400) d.push_back(at(r, start[p][1]));
    }
  };
  for (bool predict : {true, false}) {
    LinkerOptions o;
    o.predict = predict;
    o.estimate_initial_drift = false;
    o.flow_cell = 40;
    Linker linker(o);
    std::int64_t a_id = -1, b_id = -1;
    int a_kept = 0, b_kept = 0;
    for (std::int64_t t = 0; t < 16; ++t) {
      Detections d;
      stream_at(t, d);
      const std::size_t a = d.size();
      if (t >= 10) d.push_back(at(200 + 8.0 * (t - 10), 112)), d.push_back(at(200 - 8.0 * (t - 10), 312));
      if (t == 11) d.push_back(at(200, 112)), d.push_back(at(200, 312));
      const auto ids = linker.push(t, d);
      if (t == 10) a_id = ids[a], b_id = ids[a + 1];
      if (t > 10) a_kept += ids[a] == a_id, b_kept += ids[a + 1] == b_id;
    }
    if (predict) {
      EXPECT_EQ(a_kept, 5);
      EXPECT_EQ(b_kept, 5);
    } else {
      EXPECT_EQ(a_kept, 0);  // nearest neighbour takes the particle that appeared in place
      EXPECT_EQ(b_kept, 0);
    }
  }
}

TEST(Linker, CrossingPathsKeepTheirIds) {
  std::vector<Frame> frames;
  for (std::int64_t t = 0; t <= 20; ++t) {
    Frame f;
    f.number = t;
    const double s = static_cast<double>(t);
    f.det = {at(100 + 2 * s, 100 + 2 * s), at(100 + 2 * s, 140.5 - 2 * s)};  // meet at t = 10
    f.truth = {0, 1};
    if (t % 2) std::swap(f.det[0], f.det[1]), std::swap(f.truth[0], f.truth[1]);
    frames.push_back(f);
  }
  for (bool predict : {true, false}) {
    LinkerOptions o;
    o.predict = predict;
    Linker linker(o);
    std::map<int, std::set<std::int64_t>> ids_of;
    const Score s = link_and_score(linker, frames, &ids_of);
    if (predict) {
      EXPECT_EQ(s.correct, s.total);
      EXPECT_EQ(ids_of[0], (std::set<std::int64_t>{0}));
      EXPECT_EQ(ids_of[1], (std::set<std::int64_t>{1}));
    } else {
      EXPECT_LT(s.correct, s.total);  // nearest neighbour swaps them where they meet
    }
  }
}

TEST(Linker, OptimalAssignmentWhereGreedyNearestFails) {
  // Greedy nearest-first would link the closest pair (B, P: 1 px) and leave A and Q unlinked (11 px apart,
  // beyond the 10 px range): cost 1 + 2 * 100. The optimum links A-P and B-Q at 5 px each: cost 50.
  LinkerOptions o;
  o.predict = false;
  Linker linker(o);
  EXPECT_EQ(linker.push(0, Detections{at(50, 50), at(50, 56)}), (std::vector<std::int64_t>{0, 1}));
  EXPECT_EQ(linker.push(1, Detections{at(50, 61), at(50, 55)}), (std::vector<std::int64_t>{1, 0}));
  EXPECT_EQ(linker.stats().links, 2);
  EXPECT_EQ(linker.stats().new_trajectories, 2);
  EXPECT_EQ(linker.stats().groups, 1);
  EXPECT_EQ(linker.stats().largest_group, 4);
}

TEST(Linker, AssignmentIsExactAgainstReferences) {
  std::mt19937_64 rng(5);
  const double R = 10;
  LinkerOptions o;
  o.predict = false;
  o.search_range = R;
  // Small crowded groups against exhaustive enumeration.
  for (int trial = 0; trial < 400; ++trial) {
    std::uniform_int_distribution<int> count(1, 6);
    std::uniform_real_distribution<double> u(0, 16);
    Detections f0(static_cast<std::size_t>(count(rng))), f1(static_cast<std::size_t>(count(rng)));
    for (auto& d : f0) d = at(u(rng), u(rng));
    for (auto& d : f1) d = at(u(rng), u(rng));
    Linker linker(o);
    linker.push(0, f0);
    const auto ids = linker.push(1, f1);
    ASSERT_NEAR(assignment_cost(f0, f1, ids, R), brute_force_cost(f0, f1, R), 1e-9) << "trial " << trial;
  }
  // Dense groups with long augmenting paths against a dense Hungarian solver.
  for (int trial = 0; trial < 20; ++trial) {
    std::uniform_real_distribution<double> u(0, 45);
    Detections f0(70 + trial), f1(60 + 2 * trial);
    for (auto& d : f0) d = at(u(rng), u(rng));
    for (auto& d : f1) d = at(u(rng), u(rng));
    Linker linker(o);
    linker.push(0, f0);
    const auto ids = linker.push(1, f1);
    ASSERT_NEAR(assignment_cost(f0, f1, ids, R), dense_reference_cost(f0, f1, R), 1e-6) << "trial " << trial;
    EXPECT_GT(linker.stats().largest_group, static_cast<std::int64_t>(f0.size() + f1.size()) / 2);
  }
}

TEST(Linker, MemoryBridgesMissedFrames) {
  // A particle moving 3 px/frame is missed in frames 4 and 5; a static one is always found.
  auto frames_with_gap = [](int missed) {
    std::vector<Detections> f;
    for (int t = 0; t < 10; ++t) {
      Detections d{at(500, 500)};
      if (t < 4 || t >= 4 + missed) d.push_back(at(100 + 3.0 * t, 100));
      f.push_back(d);
    }
    return f;
  };
  struct Case {
    int memory, missed;
    bool relinked;
  };
  for (const Case c : {Case{2, 2, true}, Case{1, 2, false}, Case{0, 1, false}, Case{1, 1, true}}) {
    LinkerOptions o;
    o.memory = c.memory;
    Linker linker(o);
    const auto frames = frames_with_gap(c.missed);
    std::int64_t before = -1, after = -1;
    for (int t = 0; t < 10; ++t) {
      const auto ids = linker.push(t, frames[t]);
      EXPECT_EQ(ids[0], 0);
      if (t == 3) before = ids[1];
      if (t == 4 + c.missed) after = ids[1];
    }
    EXPECT_EQ(before, 1);
    EXPECT_EQ(after == before, c.relinked) << "memory " << c.memory << ", missed " << c.missed;
    EXPECT_EQ(linker.stats().links_after_gap, c.relinked ? 1 : 0);
    EXPECT_EQ(linker.stats().new_trajectories, c.relinked ? 2 : 3);
  }
}

TEST(Linker, FrameNumberGapsScaleThePrediction) {
  // 4 px/frame, search range 5 px: images 3 and 4 are missing. Predicting one frame ahead from frame 2 would
  // be 8 px short; three frames ahead is exact.
  LinkerOptions o;
  o.search_range = 5;
  o.memory = 2;
  Linker linker(o);
  std::vector<std::int64_t> got;
  for (std::int64_t t : {0, 1, 2, 5, 6, 7}) {
    const auto ids = linker.push(t, Detections{at(50 + 4.0 * t, 80), at(300 + 4.0 * t, 300)});
    got.push_back(ids[0]), got.push_back(ids[1]);
  }
  EXPECT_EQ(got, (std::vector<std::int64_t>{0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1}));
  EXPECT_EQ(linker.stats().links_after_gap, 2);
  EXPECT_EQ(linker.stats().new_trajectories, 2);
  // A gap longer than the memory (frames 8, 9, 10 missing) ends both trajectories.
  const auto ids = linker.push(11, Detections{at(50 + 4.0 * 11, 80), at(300 + 4.0 * 11, 300)});
  EXPECT_EQ(ids, (std::vector<std::int64_t>{2, 3}));
}

TEST(Linker, DisappearanceAndFarAppearance) {
  LinkerOptions o;
  o.memory = 2;
  Linker linker(o);
  for (std::int64_t t = 0; t < 5; ++t)
    EXPECT_EQ(linker.push(t, Detections{at(100 + t, 100), at(200, 200 + t)}),
              (std::vector<std::int64_t>{0, 1}));
  // Particle 0 vanishes; a new one appears 300 px away: new id, particle 1 unaffected.
  EXPECT_EQ(linker.push(5, Detections{at(200, 205), at(400, 400)}), (std::vector<std::int64_t>{1, 2}));
  EXPECT_EQ(linker.push(6, Detections{at(200, 206), at(400, 401)}), (std::vector<std::int64_t>{1, 2}));
  // Particle 0 back where it would be after 3 missed frames (memory 2): too late, new id.
  EXPECT_EQ(linker.push(8, Detections{at(108, 100), at(200, 208), at(400, 403)}),
            (std::vector<std::int64_t>{3, 1, 2}));
  EXPECT_EQ(linker.stats().new_trajectories, 4);
}

TEST(Linker, HugeComponentSolvedExactlyAndFast) {
  // 3000 particles, spacing 20 px, search range 45 px: each prediction has ~16 candidates and the whole
  // view is one ambiguous group of ~6000 nodes. No limit, no abort, every link right, in well under seconds.
  std::mt19937_64 rng(9);
  const auto start = jittered_lattice(60, 50, 20, 2, {0, 0}, rng);
  const auto frames = stream(
      start,
      [](const Pos&) {
        return Pos{2.5, -1.5};
      },
      range(6), {-1e9, -1e9}, {1e9, 1e9}, 0.15, rng);
  for (bool predict : {true, false}) {
    LinkerOptions o;
    o.search_range = 45;
    o.predict = predict;
    Linker linker(o);
    const auto t0 = std::chrono::steady_clock::now();
    const Score s = link_and_score(linker, frames);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    EXPECT_EQ(s.total, 3000 * 5);
    EXPECT_EQ(s.correct, s.total) << "predict " << predict;
    EXPECT_GE(linker.stats().largest_group, 5900);
    EXPECT_LT(seconds, 5.0);
  }
  // Random positions (no lattice) with random 6 px steps: many conflicts for the nearest choice; checked
  // against the cost of the true links (the optimum can only be cheaper) and timed.
  std::uniform_real_distribution<double> u(0, 1100), step(-6, 6);
  Detections f0(3000), f1(3000);
  for (std::size_t p = 0; p < f0.size(); ++p)
    f0[p] = at(u(rng), u(rng)), f1[p] = at(f0[p].row + step(rng), f0[p].col + step(rng));
  LinkerOptions o;
  o.search_range = 45;
  o.predict = false;
  Linker linker(o);
  linker.push(0, f0);
  const auto t0 = std::chrono::steady_clock::now();
  const auto ids = linker.push(1, f1);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::vector<std::int64_t> truth(f1.size());
  for (std::size_t p = 0; p < truth.size(); ++p) truth[p] = static_cast<std::int64_t>(p);
  EXPECT_LE(assignment_cost(f0, f1, ids, 45), assignment_cost(f0, f1, truth, 45) + 1e-6);
  EXPECT_GE(linker.stats().largest_group, 5000);
  EXPECT_LT(seconds, 5.0);
}

TEST(Linker, BadOptionsAndInputThrow) {
  auto with = [](auto change) {
    LinkerOptions o;
    change(o);
    return o;
  };
  const double nan = std::numeric_limits<double>::quiet_NaN();
  expect_input_error([&] { Linker l(with([](LinkerOptions& o) { o.search_range = 0; })); },
                     {"linker", "search_range"});
  expect_input_error([&] { Linker l(with([](LinkerOptions& o) { o.search_range = -3; })); },
                     {"search_range", "-3"});
  expect_input_error([&] { Linker l(with([&](LinkerOptions& o) { o.search_range = nan; })); },
                     {"search_range"});
  expect_input_error([&] { Linker l(with([](LinkerOptions& o) { o.memory = -1; })); }, {"memory", ">= 0"});
  expect_input_error([&] { Linker l(with([](LinkerOptions& o) { o.flow_cell = 0; })); }, {"flow_cell"});
  expect_input_error(
      [&] {
        Linker l(with([](LinkerOptions& o) {
          o.initial_velocity = {0, std::numeric_limits<double>::infinity()};
        }));
      },
      {"initial_velocity"});

  Linker linker(LinkerOptions{});
  linker.push(5, Detections{at(10, 10)});
  expect_input_error([&] { linker.push(5, Detections{at(10, 10)}); },
                     {"frame number", "5", "greater than the previous frame's 5"});
  expect_input_error([&] { linker.push(2, Detections{}); }, {"frame number", "2"});
  expect_input_error([&] { linker.push(6, Detections{at(10, 11), at(nan, 3)}); }, {"detection 1", "nan"});
  expect_input_error([&] { linker.push(6, Detections{at(10, std::numeric_limits<double>::infinity())}); },
                     {"detection 0"});
  // A refused frame changes nothing: frame 6 is still accepted and links.
  EXPECT_EQ(linker.push(6, Detections{at(10, 11)}), (std::vector<std::int64_t>{0}));
  EXPECT_EQ(linker.stats().frames, 2);
  EXPECT_EQ(linker.options().search_range, 10);
}

TEST(Linker, EmptyFramesAndMove) {
  Linker linker(LinkerOptions{});
  EXPECT_TRUE(linker.push(0, Detections{}).empty());
  EXPECT_EQ(linker.push(1, Detections{at(1, 1)}), (std::vector<std::int64_t>{0}));
  EXPECT_TRUE(linker.push(2, Detections{}).empty());
  Linker moved(std::move(linker));
  EXPECT_EQ(moved.push(3, Detections{at(1.5, 1)}), (std::vector<std::int64_t>{0}));
  EXPECT_EQ(moved.stats().links_after_gap, 1);
}

TEST(Linker, NeighbourConsensusFollowsAFlowThatChangesOnShortScales) {
  // A lattice (20 px spacing) drifting down 4 px/frame plus a smooth random displacement field that is new
  // every frame (two plane waves of wavelength 160 px per axis with random directions and phases, up to
  // 6 px per axis): like the flow above an orifice sampled sparsely, each particle's own last velocity says
  // nothing about its next displacement, but its neighbours move with it. The links of the same frame know
  // where the flow went; the cell field (3 x 3 cells of 40 px) averages over the waves.
  std::mt19937_64 rng(11);
  std::normal_distribution<double> noise(0, 0.1);
  std::uniform_real_distribution<double> angle(0, 2 * std::numbers::pi);
  std::vector<Pos> x = jittered_lattice(30, 16, 20, 1, {-200, 10}, rng);
  std::vector<Frame> frames;
  for (std::int64_t t = 0; t < 30; ++t) {
    Frame f;
    f.number = t;
    for (std::size_t p = 0; p < x.size(); ++p)
      if (x[p][0] >= 0 && x[p][0] < 320) {
        Detection d;
        d.row = x[p][0] + noise(rng), d.col = x[p][1] + noise(rng);
        f.det.push_back(d);
        f.truth.push_back(static_cast<int>(p));
      }
    frames.push_back(std::move(f));
    double k[2][2][2], phase[2][2];
    for (int a = 0; a < 2; ++a)
      for (int w = 0; w < 2; ++w) {
        const double th = angle(rng), kk = 2 * std::numbers::pi / 160;
        k[a][w][0] = kk * std::cos(th), k[a][w][1] = kk * std::sin(th), phase[a][w] = angle(rng);
      }
    for (Pos& p : x)
      for (int a = 0; a < 2; ++a) {
        double u = a == 0 ? 4 : 0;
        for (int w = 0; w < 2; ++w) u += 3 * std::cos(k[a][w][0] * p[0] + k[a][w][1] * p[1] + phase[a][w]);
        p[a] += u;
      }
  }
  std::array<Score, 2> s;
  for (bool consensus : {false, true}) {
    LinkerOptions o;
    o.search_range = 25, o.unlinked_penalty = 7, o.consensus = consensus;
    Linker linker(o);
    s[consensus] = link_and_score(linker, frames);
  }
  EXPECT_GT(s[1].total, 5000);
  EXPECT_GE(s[1].fraction(), 0.995) << s[1].correct << " of " << s[1].total;  // 0.998 measured
  EXPECT_LT(s[0].fraction(), s[1].fraction() - 0.01) << s[0].correct << " of " << s[0].total;
}

TEST(Linker, RadiusChangeEntersTheCost) {
  // A trajectory of radius 5 px; next frame, a detection of radius 9 px 3 px from its prediction and one of
  // radius 5 px 3.5 px from it. Positions alone take the nearer; with the radius term (4 x 16 px^2) the
  // same-sized one.
  auto disc = [](double r, double c, double radius) {
    Detection d = at(r, c);
    d.radius = radius;
    return d;
  };
  for (double w : {0.0, 4.0}) {
    LinkerOptions o;
    o.predict = false, o.radius_weight = w;
    Linker linker(o);
    linker.push(0, Detections{disc(100, 100, 5)});
    const auto ids = linker.push(1, Detections{disc(100, 97, 9), disc(100, 103.5, 5)});
    EXPECT_EQ(ids, w > 0 ? (std::vector<std::int64_t>{1, 0}) : (std::vector<std::int64_t>{0, 1})) << w;
  }
  LinkerOptions bad;
  bad.radius_weight = -1;
  expect_input_error([&] { Linker l(bad); }, {"linker", "radius_weight", ">= 0"});
}

// ---------------------------------------------------------------------------------------------------------
// Brownian motion: diffusion constants from linked trajectories against the truth.
//
// `particles` hard-core discs (diameter `core` px, default kCore; 0: point particles) in a periodic square
// box, at the number density of kCore discs at area fraction phi, moved by Monte Carlo Brownian dynamics: per
// frame, n_sub sweeps of Gaussian trial moves of variance 2 D / n_sub per axis (D in px^2 per frame), a move
// that overlaps another disc rejected (the small-step limit of hard-core Brownian dynamics; n_sub keeps trial
// moves below 0.2 diameter rms per axis). The camera sees the window
// [kMargin, kBox - kMargin)^2, so particles enter and leave; a fraction `dropout` of detections is missed at
// random (the 2 kMargin between the window's edges across the periodic boundary are beyond any search range
// used here); detections carry Gaussian localisation noise sigma per axis and are shuffled. The rms step is s
// = sqrt(4 D) (2-D), quoted against the mean spacing a = 1 / sqrt(n).
//
// D per lag m: D(m) = (MSD(m) - 4 sigma^2) / (4 m), MSD over every pair of one trajectory's detections m
// frame numbers apart (the true lag: a link across a gap is counted at its own lag); 4 sigma^2 = 2 sigma^2
// per axis is the localisation noise's known offset. The truth is the same statistic of the exact positions
// over the truth tracks' pairs (the true particles' detections split where one was out of view for longer
// than the linker's memory, which no linker can bridge): with hard cores at phi = 0.4 D falls with lag
// (caging), and the ratio of the two on the same movie has no sampling error of its own where linking is
// right.
namespace {

constexpr double kCore = 8, kMargin = 40;
// Particles in the box: the box grows as the density falls.
constexpr int kParticles = 900;

// The tolerance on D / D_true: 3 %, except where the rms step is 0.3 spacings in a dilute gas (phi 0.05,
// discs of 8 px, steps of 9.5 px): there neighbours come within a step of each other, ~3 % of the links are
// swaps, and the maximum-likelihood assignment, which takes the smaller sum of squared steps, biases D low
// by 1.5-2 % at lag 1 and 2-3 % at lag 10 (measured over 4 movies of 3600 particles; with 900 particles the
// movie-to-movie scatter is ~1 %). That residual is the assignment's, not the search's: it is the same with
// memory 0, and no single assignment can remove it.
double tolerance(double phi, double step) {
  return phi < 0.1 && step > 0.2 ? 0.04 : 0.03;
}

struct BrownianMovie {
  std::vector<Frame> frames;
  std::vector<std::vector<Pos>> exact;  // per frame, per detection: the true position, unwrapped
  double D = 0, sigma = 0, spacing = 0;
};

BrownianMovie brownian_movie(double phi, double step_over_spacing, double sigma, int nframes,
                             std::uint64_t seed, double dropout = 0, int particles = kParticles,
                             double core = kCore) {
  std::mt19937_64 rng(seed);
  const double n = phi / (std::numbers::pi * kCore * kCore / 4);
  const double box = std::sqrt(particles / n);
  std::uniform_real_distribution<double> u(0, box);
  const int N = particles;
  BrownianMovie m;
  m.spacing = 1 / std::sqrt(n);
  const double s = step_over_spacing * m.spacing;
  m.D = s * s / 4, m.sigma = sigma;
  const int nc = static_cast<int>(box / kCore);  // cells of >= one diameter
  const double cs = box / nc;
  std::vector<std::vector<int>> cell(static_cast<std::size_t>(nc * nc));
  std::vector<Pos> x;
  auto wrap = [&](double v) { return v - box * std::floor(v / box); };
  auto cell_of = [&](const Pos& p) {
    return std::min(nc - 1, static_cast<int>(p[0] / cs)) * nc + std::min(nc - 1, static_cast<int>(p[1] / cs));
  };
  auto free_at = [&](const Pos& p, int self) {
    if (core == 0) return true;
    const int a0 = std::min(nc - 1, static_cast<int>(p[0] / cs)),
              b0 = std::min(nc - 1, static_cast<int>(p[1] / cs));
    for (int a = -1; a <= 1; ++a)
      for (int b = -1; b <= 1; ++b)
        for (int q : cell[static_cast<std::size_t>(((a0 + a + nc) % nc) * nc + (b0 + b + nc) % nc)]) {
          if (q == self) continue;
          double dr = std::abs(x[q][0] - p[0]), dc = std::abs(x[q][1] - p[1]);
          dr = std::min(dr, box - dr), dc = std::min(dc, box - dc);
          if (dr * dr + dc * dc < core * core) return false;
        }
    return true;
  };
  // Random sequential addition, then sweeps of 0.3-diameter trial moves to forget it.
  while (static_cast<int>(x.size()) < N) {
    const Pos p{u(rng), u(rng)};
    if (!free_at(p, -1)) continue;
    cell[static_cast<std::size_t>(cell_of(p))].push_back(static_cast<int>(x.size()));
    x.push_back(p);
  }
  auto sweep = [&](double step) {
    std::normal_distribution<double> g(0, step);
    for (int i = 0; i < N; ++i) {
      const Pos p{wrap(x[i][0] + g(rng)), wrap(x[i][1] + g(rng))};
      if (!free_at(p, i)) continue;
      const int c0 = cell_of(x[i]), c1 = cell_of(p);
      if (c0 != c1) {
        auto& v = cell[static_cast<std::size_t>(c0)];
        v.erase(std::find(v.begin(), v.end(), i));
        cell[static_cast<std::size_t>(c1)].push_back(i);
      }
      x[i] = p;
    }
  };
  for (int k = 0; k < 30; ++k) sweep(0.3 * kCore);
  const double trial = 0.2 * (core > 0 ? std::min(core, kCore) : kCore);  // rms trial move per axis, px
  const int n_sub = std::max(1, static_cast<int>(std::ceil(2 * m.D / (trial * trial))));
  // Unwrapped positions: the wrapped ones plus whole boxes crossed.
  std::vector<Pos> unwrap = x, last = x;
  std::normal_distribution<double> noise(0, sigma);
  std::bernoulli_distribution missed(dropout);
  for (int t = 0; t < nframes; ++t) {
    if (t > 0)
      for (int k = 0; k < n_sub; ++k) sweep(std::sqrt(2 * m.D / n_sub));
    Frame f;
    f.number = t;
    std::vector<Pos> ex;
    std::vector<int> order(static_cast<std::size_t>(N));
    std::iota(order.begin(), order.end(), 0);
    std::shuffle(order.begin(), order.end(), rng);
    for (int i = 0; i < N; ++i) {
      for (int a = 0; a < 2; ++a) {
        double d = x[i][a] - last[i][a];
        d -= box * std::round(d / box);
        unwrap[i][a] += d;
      }
      last[i] = x[i];
    }
    for (int i : order) {
      const Pos& p = x[i];
      if (p[0] < kMargin || p[0] >= box - kMargin || p[1] < kMargin || p[1] >= box - kMargin) continue;
      if (dropout > 0 && missed(rng)) continue;
      Detection d;
      d.row = p[0] + (sigma > 0 ? noise(rng) : 0.0);
      d.col = p[1] + (sigma > 0 ? noise(rng) : 0.0);
      f.det.push_back(d);
      f.truth.push_back(i);
      ex.push_back(unwrap[i]);
    }
    m.frames.push_back(std::move(f));
    m.exact.push_back(std::move(ex));
  }
  return m;
}

// MSD at each lag of `lags` over every pair of detections with the same key m frame numbers apart.
std::vector<double> msd(const std::vector<std::vector<std::int64_t>>& keys, const std::vector<Frame>& frames,
                        const std::vector<std::vector<Pos>>& pos, const std::vector<int>& lags) {
  std::map<std::int64_t, std::map<std::int64_t, Pos>> traj;
  for (std::size_t k = 0; k < frames.size(); ++k)
    for (std::size_t j = 0; j < keys[k].size(); ++j) traj[keys[k][j]][frames[k].number] = pos[k][j];
  std::vector<double> out;
  for (int m : lags) {
    double s = 0;
    std::int64_t n = 0;
    for (const auto& [id, pts] : traj)
      for (const auto& [t, p] : pts) {
        auto it = pts.find(t + m);
        if (it == pts.end()) continue;
        s += std::pow(it->second[0] - p[0], 2) + std::pow(it->second[1] - p[1], 2), ++n;
      }
    out.push_back(n > 0 ? s / static_cast<double>(n) : std::numeric_limits<double>::quiet_NaN());
  }
  return out;
}

// D(m) from the linker's trajectories over D(m) of the truth, per lag.
std::vector<double> d_ratio(Linker& linker, const BrownianMovie& movie, const std::vector<int>& lags) {
  std::vector<std::vector<std::int64_t>> ids, truth;
  std::vector<std::vector<Pos>> detected;
  for (const Frame& f : movie.frames) {
    ids.push_back(linker.push(f.number, f.det));
    truth.emplace_back(f.truth.begin(), f.truth.end());
    std::vector<Pos> p;
    for (const Detection& d : f.det) p.push_back({d.row, d.col});
    detected.push_back(std::move(p));
  }
  const std::vector<double> linked = msd(ids, movie.frames, detected, lags);
  // The truth tracks: each particle's detections, split where it was out of view for more frames than the
  // linker's memory (what a perfect linker would give).
  std::map<int, std::pair<std::int64_t, std::int64_t>> seen;  // particle: (last frame, segment)
  std::int64_t segments = 0;
  for (std::size_t k = 0; k < movie.frames.size(); ++k)
    for (std::size_t j = 0; j < truth[k].size(); ++j) {
      const int p = movie.frames[k].truth[j];
      const std::int64_t f = movie.frames[k].number;
      auto it = seen.find(p);
      if (it == seen.end() || f - it->second.first > linker.options().memory + 1)
        it = seen.insert_or_assign(p, std::pair{f, segments++}).first;
      it->second.first = f;
      truth[k][j] = it->second.second;
    }
  const std::vector<double> exact = msd(truth, movie.frames, movie.exact, lags);
  const double offset = 4 * movie.sigma * movie.sigma;
  std::vector<double> r;
  for (std::size_t k = 0; k < lags.size(); ++k) r.push_back((linked[k] - offset) / exact[k]);
  return r;
}

// The tracking configuration's flow defaults for particles of d px: search range 0.5 d, penalty 0.35 d.
LinkerOptions flow_defaults(double d) {
  LinkerOptions o;
  o.search_range = 0.5 * d;
  o.unlinked_penalty = 0.35 * d;
  return o;
}

}  // namespace

// Every density (area fraction 0.05, 0.2, 0.4) and step (rms step / mean spacing 0.05, 0.15, 0.3), lags 1,
// 2, 5, 10: Brownian linking with the true free D gives D within 3 % of the truth's (4 % at phi 0.05, step
// 0.3: see tolerance()). Flow linking with the
// tracking defaults (particle diameter = kCore: search range 4 px, penalty 2.8 px) is printed beside it, and
// at phi 0.2, step 0.15 (rms step 2.4 px) it is off by more than 3 % at every lag, the bias.
TEST(LinkerBrownian, DiffusionConstantUnbiasedAtEveryLagDensityAndStep) {
  const std::vector<int> lags{1, 2, 5, 10};
  std::uint64_t seed = 100;
  for (double phi : {0.05, 0.2, 0.4})
    for (double step : {0.05, 0.15, 0.3}) {
      const BrownianMovie movie = brownian_movie(phi, step, 0.0, 30, ++seed);
      Linker brownian(brownian_options(movie.D));
      Linker flow(flow_defaults(kCore));
      const auto rb = d_ratio(brownian, movie, lags);
      const auto rf = d_ratio(flow, movie, lags);
      std::string line =
          fmt::format("phi {:.2f} step/spacing {:.2f} (s {:.2f} px):", phi, step, 2 * std::sqrt(movie.D));
      for (std::size_t k = 0; k < lags.size(); ++k)
        line += fmt::format("  lag {} brownian {:.4f} flow {:.4f}", lags[k], rb[k], rf[k]);
      std::printf("%s\n", line.c_str());
      for (std::size_t k = 0; k < lags.size(); ++k) {
        EXPECT_NEAR(rb[k], 1.0, tolerance(phi, step))
            << "phi " << phi << " step " << step << " lag " << lags[k];
        if (phi == 0.2 && step == 0.15) {
          EXPECT_LT(rf[k], 0.97) << "flow, lag " << lags[k];
        }
      }
    }
}

// Localisation noise sigma = 0.2 px per axis (D from (MSD - 4 sigma^2) / (4 m), the truth from the exact
// positions) and 5 % of detections missed at random (links across gaps, counted at their true lag):
// still within 3 % (see tolerance()), the smallest step (0.56 px at phi 0.4) included, where 4 sigma^2 is
// half the MSD.
TEST(LinkerBrownian, DiffusionConstantUnbiasedWithNoiseAndMissedDetections) {
  const std::vector<int> lags{1, 2, 5, 10};
  const double sigma = 0.2;
  std::uint64_t seed = 200;
  for (double phi : {0.05, 0.2, 0.4})
    for (double step : {0.05, 0.3}) {
      const BrownianMovie movie = brownian_movie(phi, step, sigma, 30, ++seed, 0.05);
      Linker brownian(brownian_options(movie.D, sigma));
      const auto rb = d_ratio(brownian, movie, lags);
      EXPECT_GT(brownian.stats().links_after_gap, 100);
      std::string line =
          fmt::format("phi {:.2f} step/spacing {:.2f} sigma {} px, 5 % missed:", phi, step, sigma);
      for (std::size_t k = 0; k < lags.size(); ++k) line += fmt::format("  lag {} {:.4f}", lags[k], rb[k]);
      std::printf("%s\n", line.c_str());
      for (std::size_t k = 0; k < lags.size(); ++k)
        EXPECT_NEAR(rb[k], 1.0, tolerance(phi, step))
            << "phi " << phi << " step " << step << " lag " << lags[k];
    }
}

// The search range k s_1 misses a step with probability exp(-k^2) = 1e-4 (Rayleigh tail): 1e5 steps of
// isolated particles (memory 0, so a miss is a new trajectory) give ~10 new trajectories beyond the first
// frame's; the range and the penalty are as documented, and the links' mean squared step is 4 D.
TEST(LinkerBrownian, SearchRangeMissesOneStepInTenThousand) {
  EXPECT_NEAR(brownian_range_factor(), 3.0349, 1e-4);
  const double D = 2.0;
  Linker linker(brownian_options(D, 0.0, 0));
  EXPECT_DOUBLE_EQ(linker.options().search_range, brownian_range_factor() * std::sqrt(4 * D));
  EXPECT_EQ(linker.options().radius_weight, 0);
  std::mt19937_64 rng(7);
  std::normal_distribution<double> g(0, std::sqrt(2 * D));
  std::vector<Pos> x;
  for (int r = 0; r < 40; ++r)
    for (int c = 0; c < 25; ++c) x.push_back({r * 1000.0, c * 1000.0});
  for (int t = 0; t <= 100; ++t) {
    Detections det;
    for (auto& p : x) {
      if (t > 0) p[0] += g(rng), p[1] += g(rng);
      det.push_back(at(p[0], p[1]));
    }
    linker.push(t, det);
  }
  const std::int64_t misses = linker.stats().new_trajectories - 1000;
  EXPECT_GE(misses, 2);  // Poisson mean 10: P(< 2) = 5e-4, P(> 24) = 1e-4
  EXPECT_LE(misses, 24);
  EXPECT_EQ(linker.stats().links, 100000 - misses);
  // The mean squared step per frame of the links made is 4 D (1e5 steps: 0.3 % rms).
  EXPECT_NEAR(linker.stats().step2_sum / static_cast<double>(linker.stats().links), 4 * D, 0.02 * 4 * D);
}

// A trajectory missed for g - 1 frames is searched within k s_g = k sqrt(4 D g): a 10 px step over 4 frames
// (D = 1, s_1 = 2 px, range 6.1 px per frame, 12.1 px after 4) is linked; after one frame it is not. The gap
// link costs |dr|^2 / g + s_1^2 ln g, so of two detections the one more likely under Brownian steps wins: a
// 9 px step over the gap of 4 beats a new trajectory's 5.9 px step over 1 frame (9^2 / 4 + 4 ln 4 = 25.8 <
// 5.9^2 = 34.8), which plain squared distances would have chosen (81 > 34.8).
TEST(LinkerBrownian, GapsWidenTheSearchAndScaleTheCost) {
  {
    Linker linker(brownian_options(1.0));
    linker.push(0, Detections{at(100, 100)});
    EXPECT_EQ(linker.push(4, Detections{at(110, 100)})[0], 0);
  }
  {
    Linker linker(brownian_options(1.0));
    linker.push(0, Detections{at(100, 100)});
    EXPECT_EQ(linker.push(1, Detections{at(110, 100)})[0], 1);
  }
  {
    // Track 0 at (100, 100) last seen at frame 0; track 1 at (100, 114.9), seen at frame 3. Frame 4 has one
    // detection at (100, 109): 9 px from track 0 (gap 4), 5.9 px from track 1 (gap 1, within its 6.1 px
    // range): the likelier gap link wins.
    Linker linker(brownian_options(1.0));
    linker.push(0, Detections{at(100, 100)});
    linker.push(3, Detections{at(100, 114.9)});
    const auto ids = linker.push(4, Detections{at(100, 109)});
    EXPECT_EQ(ids[0], 0);
    EXPECT_EQ(linker.stats().links_after_gap, 1);
  }
}

TEST(LinkerBrownian, BadOptionsThrow) {
  LinkerOptions o = brownian_options(1.0);
  o.diffusion_px2 = -1;
  expect_input_error([&] { Linker l(o); }, {"diffusion_px2", "-1", ">= 0 px^2 per frame"});
  o = brownian_options(1.0);
  o.localisation_px = std::numeric_limits<double>::infinity();
  expect_input_error([&] { Linker l(o); }, {"localisation_px", "inf", ">= 0 px"});
  EXPECT_EQ(to_string(Motion::Brownian), "brownian");
  EXPECT_EQ(motion_from_string("flow"), Motion::Flow);
  EXPECT_FALSE(motion_from_string("drift").has_value());
}

// The tracking configuration's link block: motion, diffusion_px2, localisation_px; brownian's defaults (no
// radius term, penalty search_range / sqrt(2)); the effective configuration round-trips; refusals name the
// key, the value and what is allowed.
TEST(LinkerBrownian, TrackingConfigurationKeys) {
  const std::string cal =
      "calibration:\n  px_per_d: 10\n  frame_interval_tau: 0.25\n  sheet_y: 1.4\n  sheet_thickness: 0.1\n"
      "  tau_seconds: 0.0129\n";
  const TrackingConfig c = parse_tracking_config(
      cal + "link: {motion: brownian, diffusion_px2: 2.5, localisation_px: 0.3}\n", "b.yaml");
  EXPECT_EQ(c.link.motion, Motion::Brownian);
  EXPECT_EQ(c.link.diffusion_px2, 2.5);
  EXPECT_EQ(c.link.localisation_px, 0.3);
  EXPECT_EQ(c.link.radius_weight, 0);
  EXPECT_EQ(c.link.unlinked_penalty, 0);
  EXPECT_NEAR(Linker(c.link).options().search_range, 3.0349 * std::sqrt(4 * 2.5 + 4 * 0.09), 1e-3);
  const TrackingConfig d = parse_tracking_config(c.describe(), "described.yaml");
  EXPECT_EQ(d.describe(), c.describe());
  EXPECT_EQ(d.link.motion, Motion::Brownian);
  EXPECT_EQ(d.link.diffusion_px2, 2.5);
  // Without diffusion_px2 the search range is given (default 0.5 d) and recorded.
  const TrackingConfig e =
      parse_tracking_config(cal + "link: {motion: brownian, search_range: 6}\n", "e.yaml");
  EXPECT_EQ(e.link.search_range, 6);
  EXPECT_EQ(parse_tracking_config(e.describe(), "described.yaml").describe(), e.describe());
  // The flow default is unchanged.
  const TrackingConfig f = parse_tracking_config(cal, "f.yaml");
  EXPECT_EQ(f.link.motion, Motion::Flow);
  EXPECT_EQ(f.link.search_range, 5);
  EXPECT_EQ(f.link.unlinked_penalty, 3.5);
  EXPECT_EQ(f.link.radius_weight, 4);
  expect_input_error([&] { parse_tracking_config(cal + "link: {motion: drift}\n", "m.yaml"); },
                     {"m.yaml", "link.motion", "'drift'", "flow or brownian"});
  expect_input_error([&] { parse_tracking_config(cal + "link: {diffusion_px2: 2}\n", "m.yaml"); },
                     {"link.diffusion_px2", "given with motion: flow", "only with motion: brownian"});
  expect_input_error(
      [&] {
        parse_tracking_config(cal + "link: {motion: brownian, diffusion_px2: 2, search_range: 6}\n",
                              "m.yaml");
      },
      {"link.search_range", "given with diffusion_px2", "one of search_range or diffusion_px2"});
  expect_input_error(
      [&] { parse_tracking_config(cal + "link: {motion: brownian, diffusion_px2: -2}\n", "m.yaml"); },
      {"m.yaml", "link.diffusion_px2", "-2"});
  // assignment: sampled (default) or most_likely, brownian only; exclusion_diameter_px defaults to the
  // particle's image diameter (px_per_d 10 here); both recorded by describe().
  EXPECT_TRUE(c.link.sample_assignment);
  EXPECT_EQ(c.link.exclusion_diameter_px, 10);
  EXPECT_NE(c.describe().find("  assignment: sampled\n  exclusion_diameter_px: 10\n"), std::string::npos);
  const TrackingConfig s = parse_tracking_config(
      cal + "link: {motion: brownian, assignment: sampled, exclusion_diameter_px: 0}\n", "s.yaml");
  EXPECT_TRUE(s.link.sample_assignment);
  EXPECT_EQ(s.link.exclusion_diameter_px, 0);
  EXPECT_NE(s.describe().find("  assignment: sampled\n  exclusion_diameter_px: 0\n"), std::string::npos);
  EXPECT_EQ(parse_tracking_config(s.describe(), "described.yaml").link.exclusion_diameter_px, 0);
  const TrackingConfig ml =
      parse_tracking_config(cal + "link: {motion: brownian, assignment: most_likely}\n", "l.yaml");
  EXPECT_FALSE(ml.link.sample_assignment);
  EXPECT_NE(ml.describe().find("  assignment: most_likely\n"), std::string::npos);
  EXPECT_FALSE(parse_tracking_config(ml.describe(), "described.yaml").link.sample_assignment);
  expect_input_error(
      [&] { parse_tracking_config(cal + "link: {motion: brownian, assignment: random}\n", "m.yaml"); },
      {"m.yaml", "link.assignment", "'random'", "sampled (links drawn from their posterior; brownian) or"});
  expect_input_error(
      [&] { parse_tracking_config(cal + "link: {motion: brownian, exclusion_diameter_px: -2}\n", "m.yaml"); },
      {"m.yaml", "link.exclusion_diameter_px", "-2", ">= 0 px"});
  expect_input_error(
      [&] {
        parse_tracking_config(cal + "link: {motion: brownian, assignment: most_likely, exclusion_diameter_px: 8}\n",
                              "m.yaml");
      },
      {"link.exclusion_diameter_px", "given with most_likely", "only with assignment: sampled"});
  expect_input_error([&] { parse_tracking_config(cal + "link: {exclusion_diameter_px: 8}\n", "m.yaml"); },
                     {"link.exclusion_diameter_px", "given with motion: flow", "only with motion: brownian"});
  expect_input_error([&] { parse_tracking_config(cal + "link: {assignment: sampled}\n", "m.yaml"); },
                     {"link.assignment", "given with motion: flow", "only with motion: brownian"});
}

// Point particles (no exclusion: an ideal gas at the number density of the dilute corner, phi 0.05 of 8-px
// discs, n = 1e-3 px^-2; 2000 of them, so that lag 10's movie-to-movie scatter is ~1 %) at rms steps of 0.3
// spacings (9.5 px): neighbours come within a step of each other all the time, ~13 % of the most likely links
// are swaps, and the most likely assignment -- the smallest sum of squared steps -- gives D 7-11 % low (lag 1
// to 10). Drawing each frame's assignment from its posterior (sample_assignment, exclusion_diameter_px 0: the
// free steps' posterior) gives trajectories distributed as the true ones under the Gaussian step model: D
// within 3 % at every lag (0.975-0.996; 0.984-0.986 with 5 % missed detections and 0.2 px noise). Hard discs
// of 8 px at the same steps are not that model (the exclusion makes swaps rarer than free steps say): sampled
// D without the exclusion is 3-5 % high there (printed; ExclusionSampledUnbiasedForDiluteHardDiscs).
// adapt_search (LinkerOptions; the tracking configuration's default for brownian without diffusion_px2 or
// search_range): the search range follows the measured steps. Hard discs at phi 0.05, rms steps 0.3
// spacings (9.5 px), the search starting at 0.5 diameters (4 px, under half a step): fixed, it links almost
// nothing and D is far off; adapted, R reaches k s (within 10 %) and D is within 4 % (tolerance() at this
// density and step) at every lag.
TEST(LinkerBrownian, AdaptiveSearchRangeFollowsTheSteps) {
  const BrownianMovie movie = brownian_movie(0.05, 0.3, 0.0, 40, 31);
  LinkerOptions o = brownian_options(1.0);
  o.diffusion_px2 = 0, o.search_range = 1.5 * std::sqrt(4 * movie.D);
  o.sample_assignment = true, o.exclusion_diameter_px = kCore;
  const std::vector<int> lags = {1, 2, 5, 10};
  Linker fixed(o);
  const std::vector<double> rf = d_ratio(fixed, movie, lags);
  o.adapt_search = true;
  Linker adapted(o);
  const std::vector<double> ra = d_ratio(adapted, movie, lags);
  const double s = std::sqrt(4 * movie.D), R = adapted.options().search_range;
  std::cout << "[ measured ] rms step " << s << " px, search range " << R << " px (k s = "
            << brownian_range_factor() * s << "); D / D_true at lags 1, 2, 5, 10: fixed " << rf[0] << " "
            << rf[1] << " " << rf[2] << " " << rf[3] << ", adapted " << ra[0] << " " << ra[1] << " " << ra[2]
            << " " << ra[3] << "\n";
  EXPECT_NEAR(R / (brownian_range_factor() * s), 1, 0.1);
  EXPECT_EQ(fixed.options().search_range, 1.5 * s);
  for (std::size_t k = 0; k < lags.size(); ++k) {
    EXPECT_NEAR(ra[k], 1, tolerance(0.05, 0.3)) << "lag " << lags[k];
    EXPECT_FALSE(std::abs(rf[k] - 1) < 0.1) << "lag " << lags[k];
  }
  // The configuration: the default without diffusion_px2 and search_range, off when either is given,
  // refused with flow or beside diffusion_px2, recorded by describe().
  const std::string cal =
      "calibration: {px_per_unit: 2.85, unit: um, fps: 30, time_unit: s}\nparticle: {diameter_px: 11}\n";
  const TrackingConfig a = parse_tracking_config(cal, "a.yaml");
  EXPECT_EQ(a.link.motion, Motion::Brownian);
  EXPECT_TRUE(a.link.adapt_search);
  EXPECT_EQ(a.background.method, BackgroundMethod::Spatial);  // no laser sheet
  EXPECT_EQ(parse_tracking_config(a.describe(), "described.yaml").describe(), a.describe());
  EXPECT_TRUE(parse_tracking_config(a.describe(), "described.yaml").link.adapt_search);
  EXPECT_FALSE(parse_tracking_config(cal + "link: {search_range: 6}\n", "b.yaml").link.adapt_search);
  EXPECT_TRUE(parse_tracking_config(cal + "link: {search_range: 6, adapt_search: true}\n", "b.yaml")
                  .link.adapt_search);
  EXPECT_FALSE(parse_tracking_config(cal + "link: {diffusion_px2: 2}\n", "b.yaml").link.adapt_search);
  expect_input_error(
      [&] { parse_tracking_config(cal + "link: {motion: flow, adapt_search: true}\n", "m.yaml"); },
      {"m.yaml", "link.adapt_search", "given with motion: flow", "only with motion: brownian"});
  expect_input_error(
      [&] { parse_tracking_config(cal + "link: {diffusion_px2: 2, adapt_search: true}\n", "m.yaml"); },
      {"link.adapt_search", "given with diffusion_px2"});
  LinkerOptions bad = o;
  bad.adapt_max_px = -1;
  expect_input_error([&] { Linker l(bad); }, {"linker", "adapt_max_px", "-1"});
}

TEST(LinkerBrownian, SampledAssignmentUnbiasedForPointParticles) {
  const std::vector<int> lags{1, 2, 5, 10};
  const double phi = 0.05, step = 0.3;
  auto line = [&](const char* what, const std::vector<double>& r) {
    std::string s = what;
    for (std::size_t k = 0; k < lags.size(); ++k) s += fmt::format("  lag {} {:.4f}", lags[k], r[k]);
    std::printf("%s\n", s.c_str());
  };
  for (const double sigma : {0.0, 0.2}) {
    const double dropout = sigma > 0 ? 0.05 : 0.0;
    const BrownianMovie movie = brownian_movie(phi, step, sigma, 30, 300 + (sigma > 0), dropout, 2000, 0.0);
    LinkerOptions o = brownian_options(movie.D, sigma);
    Linker likeliest(o);
    o.sample_assignment = true;
    Linker sampled(o);
    const auto rl = d_ratio(likeliest, movie, lags);
    const auto rs = d_ratio(sampled, movie, lags);
    line(sigma > 0 ? "point particles, sigma 0.2 px, 5 % missed, most likely:"
                   : "point particles, most likely:",
         rl);
    line(sigma > 0 ? "point particles, sigma 0.2 px, 5 % missed, sampled:    "
                   : "point particles, sampled:    ",
         rs);
    for (std::size_t k = 0; k < lags.size(); ++k) {
      EXPECT_LT(rl[k], 0.95) << "most likely, sigma " << sigma << " lag " << lags[k];
      EXPECT_NEAR(rs[k], 1.0, 0.03) << "sampled, sigma " << sigma << " lag " << lags[k];
    }
  }
  // The same input gives the same trajectories (the draws are seeded by the frame number).
  const BrownianMovie movie = brownian_movie(phi, step, 0.0, 10, 310, 0.0, 300, 0.0);
  LinkerOptions o = brownian_options(movie.D);
  o.sample_assignment = true;
  Linker a(o), b(o);
  for (const Frame& f : movie.frames) EXPECT_EQ(a.push(f.number, f.det), b.push(f.number, f.det));
  // Hard discs (the dilute corner of DiffusionConstantUnbiasedAtEveryLagDensityAndStep), for the record.
  const BrownianMovie discs = brownian_movie(phi, step, 0.0, 30, 103);
  o = brownian_options(discs.D);
  o.sample_assignment = true;
  Linker sampled_discs(o);
  line("hard discs of 8 px, sampled:", d_ratio(sampled_discs, discs, lags));
}

// hard_disc_pair_weight against the pair it models: the relative position of two hard discs of d = 8 px
// (the dilute corner's, relative per-axis variance v = 4 D = 90 px^2 per frame), simulated as the movies are
// (72 sub-steps, a sub-step into |r| < d refused), from r0 = (10, 0); the density at each end point (a 3 x 3
// px box) over the free one there. In front of the disc the pair is pushed out (weight > 1), behind it the
// discs would have had to pass through each other (weight ~0.1 and below). The weight's kernel (0.3 sqrt(v)
// rms) smooths the density over ~3 px: it agrees within 35 % where the density is not small, and is small
// where the simulation's is.
TEST(LinkerBrownian, HardDiscPairWeightAgainstSimulatedPairs) {
  const double d = 8, v = 90, half = 1.5;
  const int nsub = 72, walkers = 200000;
  const Pos r0{10, 0};
  const std::vector<Pos> ends{{10, 5}, {14, -4}, {20, 0}, {0, 13}, {-9, 6}, {-10, 0}, {-16, 0}};
  std::vector<double> count(ends.size(), 0.0);
  std::mt19937_64 rng(11);
  std::normal_distribution<double> g(0, std::sqrt(v / nsub));
  for (int w = 0; w < walkers; ++w) {
    Pos x = r0;
    for (int j = 0; j < nsub; ++j) {
      const Pos y{x[0] + g(rng), x[1] + g(rng)};
      if (y[0] * y[0] + y[1] * y[1] >= d * d) x = y;
    }
    for (std::size_t e = 0; e < ends.size(); ++e)
      if (std::abs(x[0] - ends[e][0]) < half && std::abs(x[1] - ends[e][1]) < half) ++count[e];
  }
  auto box = [&](double c, double c0) {  // free probability of the box, per axis
    const double s = std::sqrt(2 * v);
    return 0.5 * (std::erf((c + half - c0) / s) - std::erf((c - half - c0) / s));
  };
  for (std::size_t e = 0; e < ends.size(); ++e) {
    const double free = box(ends[e][0], r0[0]) * box(ends[e][1], r0[1]) * walkers;
    const double sim = count[e] / free, err = std::sqrt(std::max(count[e], 1.0)) / free;
    const double w = hard_disc_pair_weight(r0, ends[e], v, d);
    std::printf("end (%g, %g): simulated %.3f +- %.3f, weight %.3f\n", ends[e][0], ends[e][1], sim, err, w);
    if (sim > 0.5)
      EXPECT_NEAR(std::log(w / sim), 0.0, std::log(1.35)) << ends[e][0] << ", " << ends[e][1];
    else
      EXPECT_LT(w, 0.2) << ends[e][0] << ", " << ends[e][1];
  }
  EXPECT_EQ(hard_disc_pair_weight(r0, {60, 0}, v, d), 1.0);  // far from the disc
  EXPECT_EQ(hard_disc_pair_weight(r0, {-10, 0}, v, 0.0), 1.0);  // point particles
  EXPECT_EQ(hard_disc_pair_weight(r0, {-10, 0}, v, d), hard_disc_pair_weight(r0, {-10, 0}, v, d));
}

// The dilute corner (phi 0.05, rms steps 0.3 spacings = 1.2 diameters of 8 px) with 0.2 px noise and 5 % of
// detections missed, where ~3 % of the links are swaps between passing neighbours: the most likely
// assignment reads D 1.5-3.6 % low, the sampled one without exclusion 3-5 % high (the free steps' posterior
// lets discs pass through each other). With exclusion_diameter_px = 8 px (the pair terms of hard discs) the
// sampled D is within 3 % at every lag, on two movies; and for tracers of 2 px (a fifth of the step) linked
// with their own diameter too.
TEST(LinkerBrownian, ExclusionSampledUnbiasedForDiluteHardDiscs) {
  const std::vector<int> lags{1, 2, 5, 10};
  const double phi = 0.05, step = 0.3, sigma = 0.2;
  auto line = [&](const std::string& what, const std::vector<double>& r) {
    std::string s = what;
    for (std::size_t k = 0; k < lags.size(); ++k) s += fmt::format("  lag {} {:.4f}", lags[k], r[k]);
    std::printf("%s\n", s.c_str());
  };
  for (const double core : {kCore, kCore, 2.0}) {
    static std::uint64_t seed = 400;
    // Tracers: 2000 of them, so that lag 10's movie-to-movie scatter is ~1 % (SampledAssignmentUnbiased...).
    const int particles = core < kCore ? 2000 : kParticles;
    const BrownianMovie movie = brownian_movie(phi, step, sigma, 30, ++seed, 0.05, particles, core);
    LinkerOptions o = brownian_options(movie.D, sigma);
    Linker likeliest(o);
    o.sample_assignment = true;
    Linker sampled(o);
    o.exclusion_diameter_px = core;
    Linker excluded(o);
    const auto rl = d_ratio(likeliest, movie, lags), rs = d_ratio(sampled, movie, lags);
    const auto re = d_ratio(excluded, movie, lags);
    const std::string what = fmt::format("{} discs of {} px, seed {}", particles, core, seed);
    line(what + ", most likely:", rl);
    line(what + ", sampled:    ", rs);
    line(what + ", excluded:   ", re);
    for (std::size_t k = 0; k < lags.size(); ++k)
      EXPECT_NEAR(re[k], 1.0, 0.03) << "core " << core << " seed " << seed << " lag " << lags[k];
  }
}

// The whole grid of DiffusionConstantUnbiasedAtEveryLagDensityAndStep (area fraction 0.05, 0.2, 0.4; rms step
// 0.05, 0.15, 0.3 spacings), clean and with 0.2 px noise and 5 % missed: the sampled assignment with the
// hard-disc exclusion is within 3 % of the truth at every lag (slow: ctest -L slow, ~1-2 min).
TEST(LinkerBrownian, DISABLED_ExclusionSampledUnbiasedOnTheWholeGrid) {
  const std::vector<int> lags{1, 2, 5, 10};
  std::uint64_t seed = 700;
  for (const double sigma : {0.0, 0.2})
    for (double phi : {0.05, 0.2, 0.4})
      for (double step : {0.05, 0.15, 0.3}) {
        const double dropout = sigma > 0 ? 0.05 : 0.0;
        const BrownianMovie movie = brownian_movie(phi, step, sigma, 30, ++seed, dropout);
        LinkerOptions o = brownian_options(movie.D, sigma);
        o.sample_assignment = true;
        o.exclusion_diameter_px = kCore;
        Linker excluded(o);
        const auto re = d_ratio(excluded, movie, lags);
        std::string s = fmt::format("phi {:.2f} step/spacing {:.2f} sigma {} missed {}, excluded:", phi, step,
                                    sigma, dropout);
        for (std::size_t k = 0; k < lags.size(); ++k) s += fmt::format("  lag {} {:.4f}", lags[k], re[k]);
        std::printf("%s\n", s.c_str());
        std::fflush(stdout);
        for (std::size_t k = 0; k < lags.size(); ++k)
          EXPECT_NEAR(re[k], 1.0, 0.03) << "phi " << phi << " step " << step << " sigma " << sigma << " lag "
                                        << lags[k];
      }
}
