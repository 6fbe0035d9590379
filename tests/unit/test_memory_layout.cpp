// Memory per particle (issue 18: <= 300 bytes): the engine's state and the rebuild reference hold what their
// layouts say (State: id, the 15 dynamic doubles, radius, inverse mass = 144 bytes, no mass and no frozen flag;
// the reference positions as floats = 12 bytes), the masses and frozen flags the state derives are those it
// was given, and the float reference is conservative: a particle that moved more than skin / 2 from the exact
// position the reference was taken at always asks for a rebuild, however the float rounding falls, and a
// reference taken from its own stored positions (what a checkpoint holds) is the same reference.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "engine/NeighborList.hpp"
#include "engine/State.hpp"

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
  EXPECT_EQ(list.reference.bytes(), 12 * n);  // 3 floats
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

// Coordinates up to 10^4 d round to floats by up to ~5e-4 d, 1 % of skin / 2: one particle moved by skin / 2
// (1 + 1e-9) must trigger the rebuild wherever its rounding fell (an unguarded float test misses about half
// of them); one moved by skin / 2 less twice the slack must not.
TEST(MemoryLayout, FloatReferenceNeverRebuildsLate) {
  const double skin = 0.2;
  const std::size_t n = 2000;
  for (double extent : {1.0, 100.0, 1e4}) {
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
    EXPECT_LE(slack, 3.001 * extent * std::ldexp(1.0, -24) + 1e-40);
    const Moved near = moved(n, extent, skin, 1 - 4 * slack / skin - 1e-9, 7);  // by skin / 2 - 2 slack
    RebuildReference r;
    r.set(near.x.data(), near.y.data(), near.z.data(), n, skin);
    EXPECT_FALSE(r.exceeded(near.mx.data(), near.my.data(), near.mz.data(), n)) << "extent " << extent;
  }
}

// What a checkpoint stores (the reference positions as the run holds them) gives back the same reference;
// coordinates too large for the float bound keep doubles, the exact skin / 2 test.
TEST(MemoryLayout, ReferenceFromItsStoredPositionsIsTheSame) {
  const double skin = 0.2;
  for (double extent : {50.0, 1e7}) {
    const Moved m = moved(500, extent, skin, 1.0, 3);
    RebuildReference a, b;
    a.set(m.x.data(), m.y.data(), m.z.data(), m.x.size(), skin);
    EXPECT_EQ(a.wide(), extent > 1e6);
    std::vector<double> x, y, z;
    for (std::size_t i = 0; i < a.size(); ++i) x.push_back(a.x(i)), y.push_back(a.y(i)), z.push_back(a.z(i));
    b.set(x.data(), y.data(), z.data(), x.size(), skin);
    EXPECT_EQ(b.wide(), a.wide());
    EXPECT_EQ(b.slack(), a.slack());
    EXPECT_EQ(b.bytes(), a.bytes());
    for (std::size_t i = 0; i < a.size(); ++i) {
      ASSERT_EQ(b.x(i), a.x(i));
      ASSERT_EQ(b.y(i), a.y(i));
      ASSERT_EQ(b.z(i), a.z(i));
      EXPECT_EQ(b.exceeded(&m.mx[i], &m.my[i], &m.mz[i], 1), a.exceeded(&m.mx[i], &m.my[i], &m.mz[i], 1));
    }
    if (a.wide()) {
      EXPECT_EQ(a.x(0), m.x[0]);  // kept exact
    }
  }
}
