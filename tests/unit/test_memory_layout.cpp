// Memory per particle (issue 18: <= 300 bytes): the engine's state and the rebuild reference hold what their
// layouts say (State: id, the 15 dynamic doubles, radius, inverse mass = 144 bytes, no mass and no frozen flag;
// the reference positions as 16-bit fixed-point numbers = 6 bytes), the masses and frozen flags the state
// derives are those it was given, and the 16-bit reference is conservative: a particle that moved more than
// skin / 2 from the exact position the reference was taken at always asks for a rebuild, on the step it
// crosses (at most one step early), however the rounding to the quantum falls and wherever the coordinates
// wrap modulo 2^16 quanta, and a reference taken from its own stored positions (what a checkpoint holds) is
// the same reference.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "engine/NeighborList.hpp"
#include "engine/State.hpp"
#include "granflow/simulation/Engine.hpp"

using namespace granflow::simulation;
using namespace granflow::simulation::engine;

TEST(MemoryLayout, StateAndReferenceHoldTheirLayoutsBytesPerParticle) {
  Particles given;
  const std::size_t n = 1000;
  for (std::size_t i = 0; i < n; ++i) given.add(static_cast<std::int64_t>(i), 1.1 * static_cast<double>(i), 0, 0, 1.0);
  State s;
  s.adopt(given, unit_density_masses(given));  // a copy: sized once, as the engine's arrays are (no slack)
  s.nlocal = n;
  // id 8 + 15 dynamic doubles 120 + radius 8 + inverse mass 8: no mass, no frozen flag
  EXPECT_EQ(s.bytes(), 144 * n);
  EXPECT_TRUE(s.p.mass.empty());
  EXPECT_TRUE(s.p.frozen.empty());
  NeighborList list;
  list.set_reference(s, 0.2);
  EXPECT_FALSE(list.reference.wide());
  EXPECT_EQ(list.reference.bytes(), 6 * n);  // 3 x 16 bits
  // the quantum: the smallest power of two with skin / q <= 31744 (0.2 / 2^-17 = 26214.4; 2^-18: 52428.8)
  EXPECT_EQ(list.reference.quantum(), std::ldexp(1.0, -17));
  EXPECT_EQ(list.reference.slack(), 0.5 * std::nextafter(std::sqrt(3.0), 2.0) * std::ldexp(1.0, -17));
  // The public view holds them (9 B more while it is out) and is dropped where particles change.
  s.public_view();
  EXPECT_EQ(s.bytes(), 153 * n);
  s.strip_ghosts();
  EXPECT_EQ(s.bytes(), 144 * n);
}

// Masses and frozen flags the state derives (State::mass, frozen; the public view) are those it was given:
// unit-density spheres of any diameter exactly (from the radius), a frozen particle's flag, and masses set
// by hand within an ulp (1 / inverse mass); a hand edit of one mass changes that one only, and the
// others keep their inverse masses bit for bit.
TEST(MemoryLayout, DerivedMassesAndFrozenFlagsAreThoseGiven) {
  Particles given;
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> d(0.8, 1.2);
  for (std::int64_t i = 0; i < 2000; ++i) given.add(i, static_cast<double>(i), 0, 0, d(rng));
  given.frozen[7] = given.frozen[11] = 1;
  State s;
  s.adopt(given, unit_density_masses(given));
  s.nlocal = given.size();
  ASSERT_TRUE(s.unit_density);
  const Particles& v = s.public_view();
  for (std::size_t i = 0; i < given.size(); ++i) {
    ASSERT_EQ(v.mass[i], given.mass[i]) << i;  // the same double, not 1 / (1 / m)
    ASSERT_EQ(v.frozen[i], given.frozen[i]) << i;
    ASSERT_EQ(s.inv_mass[i], given.frozen[i] ? 0.0 : 1.0 / given.mass[i]) << i;
  }
  // Masses set by hand (density 2.5): within an ulp, and a second hand edit keeps the others' bits.
  Particles heavy = given;
  for (auto& m : heavy.mass) m *= 2.5;
  State h;
  h.adopt(heavy, unit_density_masses(heavy));
  h.nlocal = heavy.size();
  ASSERT_FALSE(h.unit_density);
  const std::vector<double> before = h.inv_mass;
  h.public_view();
  for (std::size_t i = 0; i < heavy.size(); ++i) {
    if (heavy.frozen[i]) continue;
    const double ulp = std::nextafter(heavy.mass[i], 1e9) - heavy.mass[i];
    ASSERT_LE(std::abs(h.p.mass[i] - heavy.mass[i]), ulp) << i;
  }
  h.edited = true;
  h.p.mass[3] = 1.0, h.p.frozen[5] = 1;
  h.take_edits();
  EXPECT_TRUE(h.p.mass.empty());
  for (std::size_t i = 0; i < heavy.size(); ++i)
    ASSERT_EQ(h.inv_mass[i], i == 3 ? 1.0 : i == 5 ? 0.0 : before[i]) << i;
}

namespace {
// n particles at random positions within `extent` d of the origin (reference taken there with `skin`), each
// then moved by `factor` skin / 2 in a random direction.
struct Moved {
  std::vector<double> x, y, z, mx, my, mz;
};
Moved moved(std::size_t n, double extent, double skin, double factor, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::normal_distribution<double> g;
  Moved m;
  for (std::size_t i = 0; i < n; ++i) {
    m.x.push_back(extent * u(rng)), m.y.push_back(extent * u(rng)), m.z.push_back(extent * u(rng));
    double d[3] = {g(rng), g(rng), g(rng)};
    const double len = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    const double step = factor * 0.5 * skin / len;
    m.mx.push_back(m.x.back() + step * d[0]), m.my.push_back(m.y.back() + step * d[1]);
    m.mz.push_back(m.z.back() + step * d[2]);
  }
  return m;
}
}  // namespace

// One particle moved by skin / 2 (1 + 1e-9) from random positions up to 10^9 d must trigger the rebuild
// wherever its rounding to the quantum fell (an unguarded 16-bit test misses about half of them); one moved
// by skin / 2 less twice the slack must not.
TEST(MemoryLayout, QuantisedReferenceNeverRebuildsLate) {
  const double skin = 0.2;
  const std::size_t n = 2000;
  for (double extent : {1.0, 100.0, 1e4, 1e9}) {
    const Moved far = moved(n, extent, skin, 1 + 1e-9, 7);
    int late = 0;
    for (std::size_t i = 0; i < n; ++i) {
      RebuildReference r;
      r.set(&far.x[i], &far.y[i], &far.z[i], 1, skin);
      ASSERT_FALSE(r.wide());
      late += !r.exceeded(&far.mx[i], &far.my[i], &far.mz[i], 1);
    }
    EXPECT_EQ(late, 0) << "extent " << extent << " d";
    RebuildReference all;
    all.set(far.x.data(), far.y.data(), far.z.data(), n, skin);
    const double slack = all.slack();
    EXPECT_LE(slack, 0.87 * all.quantum());
    const Moved near = moved(n, extent, skin, 1 - 4.01 * slack / skin, 7);  // by skin / 2 - 2.005 slack
    RebuildReference r;
    r.set(near.x.data(), near.y.data(), near.z.data(), n, skin);
    EXPECT_FALSE(r.exceeded(near.mx.data(), near.my.data(), near.mz.data(), n)) << "extent " << extent;
  }
}

// A particle that starts where the rounding to the quantum is worst (half a quantum off the grid, either
// side, on every axis; near 0, near 2^16 quanta where the stored 16 bits wrap, and far out) and moves at
// skin / 200 a step, along an axis or a diagonal, either way: the first step it is beyond skin / 2 of where
// it started must ask for the rebuild, and no step before the one before it (2 slack = sqrt(3) q is far less
// than a step). Rounding the reference the wrong way, or a threshold without the quantisation bound, asks
// one step late for some of them.
TEST(MemoryLayout, HairCrossingRebuildsOnTheStep) {
  const double skin = 0.2, q = std::ldexp(1.0, -17), step = skin / 200;
  const double dirs[][3] = {{1, 0, 0}, {-1, 0, 0},  {0, 1, 0},   {0, 0, -1},
                            {1, 1, 1}, {-1, 1, -1}, {1, -2, 0.5}};
  int checked = 0, late = 0, early = 0;
  for (double base : {0.0, 65536.0, 65535.5 - 30000, 1e9, -3.0 * 65536})
    for (double off : {0.5 - 1e-6, 0.5 + 1e-6, -0.5 + 1e-6, -0.5 - 1e-6, 0.25})
      for (const auto& d : dirs) {
        const double len = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        // (the hair: the first step beyond skin / 2 is beyond it by at least a part in 10^4 of a step)
        const double x0[3] = {(base + off) * q, (base - off + 7) * q, (base + off - 11) * q};
        RebuildReference r, bounded;  // the test on every step, and behind the motion bound (exceeded_after)
        r.set(&x0[0], &x0[1], &x0[2], 1, skin);
        bounded.set(&x0[0], &x0[1], &x0[2], 1, skin, true);
        ASSERT_FALSE(r.wide());
        int first_exact = -1, first = -1, first_bounded = -1;
        double prev[3] = {x0[0], x0[1], x0[2]};
        for (int k = 1; k <= 200 && (first_exact < 0 || first < 0 || first_bounded < 0); ++k) {
          double x[3];
          for (int a = 0; a < 3; ++a) x[a] = x0[a] + k * step * d[a] / len;
          const double dx = x[0] - x0[0], dy = x[1] - x0[1], dz = x[2] - x0[2];
          const double sx = x[0] - prev[0], sy = x[1] - prev[1], sz = x[2] - prev[2];
          for (int a = 0; a < 3; ++a) prev[a] = x[a];
          if (first_exact < 0 && dx * dx + dy * dy + dz * dz > 0.25 * skin * skin) first_exact = k;
          if (first < 0 && r.exceeded(&x[0], &x[1], &x[2], 1)) first = k;
          if (first_bounded < 0 &&
              bounded.exceeded_after(sx * sx + sy * sy + sz * sz, &x[0], &x[1], &x[2], 1))
            first_bounded = k;
        }
        ++checked;
        late += first < 0 || first > first_exact;
        early += first >= 0 && first < first_exact - 1;
        EXPECT_EQ(first_bounded, first) << "the motion bound skipped the step the test fires on";
      }
  EXPECT_EQ(checked, 5 * 5 * 7);
  EXPECT_EQ(late, 0);
  EXPECT_EQ(early, 0);
}

// At the step limit (the last check passed, then a step of skin / 2: up to skin from the reference) the
// 16-bit reference still reads back the right displacement, across the 2^16-quanta wrap, and positions()
// gives back q round(x / q) of where the reference was taken.
TEST(MemoryLayout, ReferenceReadsBackAcrossTheWrapAtTheStepLimit) {
  const double skin = 0.2;
  const double q = std::ldexp(1.0, -17);
  for (double base : {-0.3, 65536 * q - 0.1, 5 * 65536 * q + 0.05, 1e6}) {
    const Moved m = moved(500, 0.15, skin, 2.0, 11);  // moved by skin
    std::vector<double> x(m.x), y(m.y), z(m.z);
    for (auto* v : {&x, &y, &z})
      for (double& c : *v) c += base;
    std::vector<double> mx(m.mx), my(m.my), mz(m.mz);
    for (auto* v : {&mx, &my, &mz})
      for (double& c : *v) c += base;
    RebuildReference r;
    r.set(x.data(), y.data(), z.data(), x.size(), skin);
    ASSERT_FALSE(r.wide());
    std::vector<double> rx(x.size()), ry(x.size()), rz(x.size());
    r.positions(mx.data(), my.data(), mz.data(), x.size(), rx.data(), ry.data(), rz.data());
    for (std::size_t i = 0; i < x.size(); ++i) {
      ASSERT_EQ(rx[i], std::nearbyint(x[i] / q) * q) << "base " << base;
      ASSERT_EQ(ry[i], std::nearbyint(y[i] / q) * q);
      ASSERT_EQ(rz[i], std::nearbyint(z[i] / q) * q);
      RebuildReference one;
      one.set(&x[i], &y[i], &z[i], 1, skin);
      EXPECT_TRUE(one.exceeded(&mx[i], &my[i], &mz[i], 1)) << "base " << base << " particle " << i;
    }
  }
}

// What a checkpoint stores (the reference positions as the run holds them, read back from the current
// positions) gives back the same reference; coordinates too large for the 16-bit bound keep doubles, the
// exact skin / 2 test.
TEST(MemoryLayout, ReferenceFromItsStoredPositionsIsTheSame) {
  const double skin = 0.2;
  for (double extent : {50.0, 1e12}) {
    const Moved m = moved(500, extent, skin, 1.0, 3);
    RebuildReference a, b;
    a.set(m.x.data(), m.y.data(), m.z.data(), m.x.size(), skin);
    EXPECT_EQ(a.wide(), extent > 1e10);
    std::vector<double> x(a.size()), y(a.size()), z(a.size());
    a.positions(m.mx.data(), m.my.data(), m.mz.data(), a.size(), x.data(), y.data(), z.data());
    b.set(x.data(), y.data(), z.data(), x.size(), skin);
    EXPECT_EQ(b.wide(), a.wide());
    EXPECT_EQ(b.slack(), a.slack());
    EXPECT_EQ(b.quantum(), a.quantum());
    EXPECT_EQ(b.bytes(), a.bytes());
    std::vector<double> x2(b.size()), y2(b.size()), z2(b.size());
    b.positions(m.mx.data(), m.my.data(), m.mz.data(), b.size(), x2.data(), y2.data(), z2.data());
    for (std::size_t i = 0; i < a.size(); ++i) {
      ASSERT_EQ(x2[i], x[i]);
      ASSERT_EQ(y2[i], y[i]);
      ASSERT_EQ(z2[i], z[i]);
      EXPECT_EQ(b.exceeded(&m.mx[i], &m.my[i], &m.mz[i], 1), a.exceeded(&m.mx[i], &m.my[i], &m.mz[i], 1));
    }
    if (a.wide()) {
      EXPECT_EQ(x[0], m.x[0]);  // kept exact
    }
  }
}

// The motion bound skips the per-particle test only where it would say no: particles stepping at random
// (each step's largest squared displacement handed over, as the drift does) get the same answer from
// exceeded_after as from exceeded on every step, the first skipped steps included; a reference set from
// stored positions (a checkpoint's, `here` false) tests every step.
TEST(MemoryLayout, MotionBoundSkipsOnlyWhereTheTestSaysNo) {
  const double skin = 0.2;
  const std::size_t n = 300;
  std::mt19937_64 rng(5);
  std::normal_distribution<double> g;
  for (double scale : {1e-4, 3e-3}) {  // d per step and axis: 250 skipped steps, then a few after each set
    Moved m = moved(n, 40.0, skin, 0.0, 9);
    std::vector<double> x(m.x), y(m.y), z(m.z);
    RebuildReference r;
    r.set(x.data(), y.data(), z.data(), n, skin, true);
    int skipped = 0, tested = 0, fired = 0;
    for (int k = 0; k < 400; ++k) {
      double worst = 0;
      for (std::size_t i = 0; i < n; ++i) {
        const double sx = scale * g(rng), sy = scale * g(rng), sz = scale * g(rng);
        x[i] += sx, y[i] += sy, z[i] += sz;
        worst = std::max(worst, sx * sx + sy * sy + sz * sz);
      }
      const bool full = r.exceeded(x.data(), y.data(), z.data(), n);
      ASSERT_EQ(r.exceeded_after(worst, x.data(), y.data(), z.data(), n), full) << "step " << k;
      (r.moved_bound() <= r.skip_bound() ? skipped : tested) += 1;
      if (full) {
        ++fired;
        r.set(x.data(), y.data(), z.data(), n, skin, true);
      }
    }
    EXPECT_GT(skipped, 0) << scale;
    EXPECT_GT(tested, 0) << scale;
    if (scale > 1e-3) {
      EXPECT_GT(fired, 1) << scale;  // rebuilds, and bounds restarted from them
    }
    RebuildReference stored;
    stored.set(x.data(), y.data(), z.data(), n, skin);
    stored.exceeded_after(0.0, x.data(), y.data(), z.data(), n);
    EXPECT_FALSE(stored.moved_bound() <= stored.skip_bound()) << "an unknown start tests every particle";
  }
}

// The engine rebuilds on the step a particle crosses skin / 2 from where the list was built, by a hair (a
// fifth of a quantum), or on the step before, wherever its start falls against the quantum: one particle at
// half a quantum off the grid on every axis, either side (the stored reference ahead of it or behind it),
// drifting along (1, 1, 1) past a second one far away (no gravity, no contact). A threshold that ignored
// the rounding would rebuild a step late with the reference ahead.
TEST(MemoryLayout, EngineRebuildsOnTheStepAParticleCrossesHalfTheSkin) {
  const double q = std::ldexp(1.0, -17);
  for (double off : {0.5 - 1e-6, 0.5 + 1e-6, 0.25}) {
    Particles p;
    p.add(0, (1000 + off) * q, (2000 + off) * q, (3000 + off) * q, 1.0);
    p.add(1, 20, 20, 20, 1.0);
    EngineConfig c;
    c.gravity = 0, c.dt = 1e-3, c.skin = 0.2;
    // beyond skin / 2 by q / 5 after 100 steps, along (1, 1, 1)
    const double v = (0.5 * c.skin + 0.2 * q) / 100 / c.dt / std::sqrt(3.0);
    p.vx[0] = v, p.vy[0] = v, p.vz[0] = v;
    Engine e(p, c);
    const std::size_t built = e.neighbor_rebuilds();
    const double x0 = p.x[0], y0 = p.y[0], z0 = p.z[0];
    int exact = -1, rebuilt = -1;
    for (int k = 1; k <= 150 && (exact < 0 || rebuilt < 0); ++k) {
      e.run(1);
      const Particles& now = e.particles();
      const std::size_t i = now.id[0] == 0 ? 0 : 1;
      const double dx = now.x[i] - x0, dy = now.y[i] - y0, dz = now.z[i] - z0;
      if (exact < 0 && dx * dx + dy * dy + dz * dz > 0.25 * c.skin * c.skin) exact = k;
      if (rebuilt < 0 && e.neighbor_rebuilds() > built) rebuilt = k;
    }
    EXPECT_EQ(exact, 100) << "offset " << off;
    EXPECT_TRUE(rebuilt == exact || rebuilt == exact - 1)
        << "offset " << off << ": crossed on step " << exact << ", rebuilt on step " << rebuilt;
  }
}
