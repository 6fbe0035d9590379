// The tangential springs of the neighbour list live in a pool of slots held by touching contacts only
// (engine/ContactHistory.hpp, ContactSlots): after a rebuild the pool holds exactly the touching contacts; a
// pair that touches, separates and touches again between rebuilds restarts its spring at zero (as LAMMPS's
// pair gran/*/history does); and a pool too small for the contacts that form between rebuilds is grown
// outside the kernel, the pass resumed with the same arithmetic: forces and springs bit for bit those of a
// pool large enough from the start, for the half and the full list.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <random>
#include <vector>

#include "engine/BodyList.hpp"
#include "engine/Domain.hpp"
#include "engine/ContactHistory.hpp"
#include "engine/Forces.hpp"
#include "engine/NeighborList.hpp"
#include "engine/State.hpp"

using namespace granflow::simulation;
using namespace granflow::simulation::engine;

namespace {

// One rank, newton off: compute_forces never communicates.
Domain& one_rank() {
  static Domain d;
  return d;
}

EngineConfig friction_config() {
  EngineConfig c;
  c.law = NormalLaw::Hooke;
  c.contact.mu = 0.5;
  c.contact.kt = 2.0e5 * 2.0 / 7.0;
  c.dt = 1e-5;
  c.gravity = 0;
  return c;
}

bool same_bits(double a, double b) {
  return std::memcmp(&a, &b, sizeof a) == 0;
}

// A jittered simple-cubic block of unit spheres at spacing `a` (< 1: neighbours overlap), random velocities
// and spins.
State block(int side, double a, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  State s;
  std::int64_t id = 1;
  for (int i = 0; i < side; ++i)
    for (int j = 0; j < side; ++j)
      for (int k = 0; k < side; ++k)
        s.p.add(id++, a * i + 0.004 * u(rng), a * j + 0.004 * u(rng), a * k + 0.004 * u(rng),
                1.0 + 0.02 * u(rng));  // diameter
  for (std::size_t i = 0; i < s.p.size(); ++i) {
    s.p.vx[i] = u(rng), s.p.vy[i] = u(rng), s.p.vz[i] = u(rng);
    s.p.wx[i] = u(rng), s.p.wy[i] = u(rng), s.p.wz[i] = u(rng);
  }
  s.nlocal = s.p.size();
  s.adopt_own();
  return s;
}

std::size_t touching_entries(const NeighborList& l) {
  std::size_t k = 0;
  for (std::uint32_t s : l.slot) k += s != kNoSlot;
  return k;
}

// Moves every particle by v dt (the springs' relative sliding changes from step to step).
void drift(State& s, double dt) {
  for (std::size_t i = 0; i < s.nlocal; ++i)
    s.p.x[i] += s.p.vx[i] * dt, s.p.y[i] += s.p.vy[i] * dt, s.p.z[i] += s.p.vz[i] * dt;
}

}  // namespace

// After a rebuild the pool holds exactly the touching contacts, in list order: none for the entries within
// the skin that do not touch (with the 29 B entries this replaces, every entry held a spring).
TEST(ContactSprings, PoolHoldsOnlyTouchingContactsAfterARebuild) {
  const EngineConfig c = friction_config();
  for (bool full : {false, true}) {
    State s = block(6, 0.995, 7);
    NeighborList list;
    BodyList bodies;
    const double skin = 0.3;
    list.build(s, Histories::none(s.nlocal), skin, 3, full);
    bodies.build(s, c, Histories::none(s.nlocal), skin, 3);
    EXPECT_EQ(list.springs.capacity(), 0u);  // nothing touched yet
    for (int step = 0; step < 3; ++step) drift(s, c.dt), compute_forces(c, s, list, bodies, one_rank(), true);
    const std::size_t touching = touching_entries(list);
    ASSERT_GT(touching, 0u);
    list.build(s, list.collect(s, 3), skin, 3, full);  // a rebuild with the histories carried over
    list.set_reference(s, skin);
    EXPECT_EQ(touching_entries(list), touching) << "full " << full;
    EXPECT_GT(list.j.size(), touching + touching / 2) << "the list has non-touching entries too";
    EXPECT_EQ(list.springs.capacity(), touching) << "full " << full;
    EXPECT_EQ(list.springs.used, touching);
    std::uint32_t next = 0;  // compacted: slots 0, 1, ... in entry order, each spring nonzero (carried over)
    for (std::size_t e = 0; e < list.slot.size(); ++e) {
      if (list.slot[e] == kNoSlot) continue;
      EXPECT_EQ(list.slot[e], next++);
      const double* sp = list.spring(e);
      EXPECT_TRUE(sp[0] != 0 || sp[1] != 0 || sp[2] != 0);
    }
    EXPECT_EQ(list.bytes(), (list.offset.capacity() + list.j.capacity() + list.slot.capacity()) * 4 +
                                touching * 3 * sizeof(double) +
                                list.reference.bytes());
    EXPECT_EQ(list.reference.bytes(), 3 * sizeof(std::uint16_t) * s.nlocal)
        << "reference positions in 16 bits";
  }
}

// One pair, no rebuild: it touches and slides (its spring grows), separates (its slot is given up), touches
// again: its spring restarts at zero, the same bits as a pair meeting for the first time.
TEST(ContactSprings, PairThatTouchesSeparatesAndTouchesAgainRestartsAtZero) {
  const EngineConfig c = friction_config();
  State s;
  s.p.add(1, 0.0, 0.0, 0.0, 1.0);  // unit diameters
  s.p.add(2, 0.99, 0.0, 0.0, 1.0);  // overlapping by 0.01 d
  s.p.vy[1] = 0.3, s.p.wz[0] = 0.7;
  s.nlocal = 2;
  s.adopt_own();
  NeighborList list;
  BodyList bodies;
  list.build(s, Histories::none(2), 0.5, 3);
  bodies.build(s, c, Histories::none(2), 0.5, 3);
  ASSERT_EQ(list.j.size(), 1u);
  for (int step = 0; step < 5; ++step) compute_forces(c, s, list, bodies, one_rank(), true);
  ASSERT_NE(list.slot[0], kNoSlot);
  const std::uint32_t first_slot = list.slot[0];
  EXPECT_NE(list.spring(0)[1], 0.0);
  s.p.x[1] = 1.2;  // apart, within the skin
  compute_forces(c, s, list, bodies, one_rank(), true);
  EXPECT_EQ(list.slot[0], kNoSlot);
  EXPECT_EQ(list.spring(0), nullptr);
  s.p.x[1] = 0.99;  // touching again
  compute_forces(c, s, list, bodies, one_rank(), true);
  ASSERT_NE(list.slot[0], kNoSlot);
  EXPECT_NE(list.slot[0], first_slot) << "a new contact takes a new slot (the old one is freed at compaction)";
  const double* again = list.spring(0);
  // The same state met on a fresh list: a first contact
  NeighborList fresh;
  State s2 = s;
  fresh.build(s2, Histories::none(2), 0.5, 3);
  compute_forces(c, s2, fresh, bodies, one_rank(), true);
  for (int q = 0; q < 3; ++q) EXPECT_TRUE(same_bits(again[q], fresh.spring(0)[q])) << q;
  EXPECT_TRUE(same_bits(s.p.fy[0], s2.p.fy[0]));
  EXPECT_TRUE(same_bits(s.p.tz[0], s2.p.tz[0]));
  EXPECT_NE(again[1], 0.0);  // one step of sliding, from zero
}

// Contacts that form between rebuilds outgrow a pool sized at the rebuild: the pass stops before the row,
// the pool is compacted and grown outside the kernel, the pass resumes. Forces, torques and springs are bit
// for bit those of a pool made large enough before the step (from 0 slots, the pool grew several times);
// the same for the full list.
TEST(ContactSprings, PoolGrownBetweenRebuildsGivesTheSameBits) {
  const EngineConfig c = friction_config();
  for (bool full : {false, true}) {
    State a = block(7, 1.04, 11);  // apart by >= 0.02 d: no contact at the rebuild
    NeighborList la;
    BodyList bodies;
    la.build(a, Histories::none(a.nlocal), 0.3, 3, full);
    bodies.build(a, c, Histories::none(a.nlocal), 0.3, 3);
    compute_forces(c, a, la, bodies, one_rank(), true);
    ASSERT_EQ(touching_entries(la), 0u);
    EXPECT_EQ(la.springs.capacity(), 0u);
    // Squeeze the block by 5 %: most neighbours now touch
    for (std::size_t i = 0; i < a.nlocal; ++i) a.p.x[i] *= 0.95, a.p.y[i] *= 0.95, a.p.z[i] *= 0.95;
    State b = a;
    NeighborList lb = la;
    lb.springs.compact(lb.slot.data(), lb.slot.size(), lb.j.size());  // room for every entry: one pass
    const std::size_t cap_b = lb.springs.capacity();
    for (int step = 0; step < 4; ++step) {  // the first step grows the pool: its forces are compared too
      drift(a, c.dt), drift(b, c.dt);
      EXPECT_EQ(compute_forces(c, a, la, bodies, one_rank(), true), compute_forces(c, b, lb, bodies, one_rank(), true));
      std::size_t differ = 0;
      for (std::size_t i = 0; i < a.nlocal; ++i)
        differ += !(same_bits(a.p.fx[i], b.p.fx[i]) && same_bits(a.p.fy[i], b.p.fy[i]) &&
                    same_bits(a.p.fz[i], b.p.fz[i]) && same_bits(a.p.tx[i], b.p.tx[i]) &&
                    same_bits(a.p.ty[i], b.p.ty[i]) && same_bits(a.p.tz[i], b.p.tz[i]));
      EXPECT_EQ(differ, 0u) << "step " << step << " full " << full;
    }
    EXPECT_EQ(lb.springs.capacity(), cap_b) << "the large pool needed no room";
    const std::size_t touching = touching_entries(la);
    ASSERT_GT(touching, 64u);
    EXPECT_GE(la.springs.capacity(), touching);
    ASSERT_EQ(la.slot.size(), lb.slot.size());
    for (std::size_t e = 0; e < la.slot.size(); ++e) {
      ASSERT_EQ(la.slot[e] == kNoSlot, lb.slot[e] == kNoSlot) << e;
      if (la.slot[e] == kNoSlot) continue;
      for (int q = 0; q < 3; ++q) EXPECT_TRUE(same_bits(la.spring(e)[q], lb.spring(e)[q])) << e;
    }
  }
}
