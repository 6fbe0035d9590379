// The flags that several ranks agree on without blocking (Engine::run) are computed at the end of the step
// before, from engine::drift_ahead: the positions, half-kicked velocities and Drift the next
// engine::initial_integrate will produce. They decide rebuilds, failures and impact checks, so they must be
// the step's own bit for bit: here drift_ahead against initial_integrate on a state with frozen particles, a
// fast one and a non-finite force, and the state left as it was.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <vector>

#include "engine/Integrator.hpp"
#include "engine/Safeguards.hpp"
#include "engine/State.hpp"

using namespace granflow::simulation;
using namespace granflow::simulation::engine;

namespace {

bool same_bits(double a, double b) {
  return std::memcmp(&a, &b, sizeof a) == 0;
}

State random_state(std::size_t n, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  State s;
  for (std::size_t i = 0; i < n; ++i)
    s.p.add(static_cast<std::int64_t>(i + 1), 5 * u(rng), 5 * u(rng), 5 * u(rng), 1.0 + 0.05 * u(rng));
  for (std::size_t i = 0; i < n; ++i) {
    s.p.vx[i] = u(rng), s.p.vy[i] = u(rng), s.p.vz[i] = u(rng);
    s.p.wx[i] = u(rng), s.p.wy[i] = u(rng), s.p.wz[i] = u(rng);
    s.p.fx[i] = 1e3 * u(rng), s.p.fy[i] = 1e3 * u(rng), s.p.fz[i] = 1e3 * u(rng);
    s.p.tx[i] = u(rng), s.p.ty[i] = u(rng), s.p.tz[i] = u(rng);
    s.p.mass[i] *= 1.0 + 0.1 * u(rng);
    s.p.frozen[i] = i % 7 == 3;
  }
  s.nlocal = n;
  zero_frozen(s.p);  // as the engine holds them: frozen particles at rest
  s.refresh_inverse_masses();
  return s;
}

void expect_ahead_is_the_step(State s, double dt) {
  const State before = s;
  Ahead a;
  const Drift predicted = drift_ahead(s, dt, a);
  for (std::size_t i = 0; i < s.nlocal; ++i)  // the state is left alone
    ASSERT_TRUE(same_bits(s.p.x[i], before.p.x[i]) && same_bits(s.p.vx[i], before.p.vx[i]) &&
                same_bits(s.p.vz[i], before.p.vz[i]));
  const Drift actual = initial_integrate(s, dt);
  EXPECT_TRUE(same_bits(predicted.worst_s2, actual.worst_s2))
      << predicted.worst_s2 << " vs " << actual.worst_s2;
  EXPECT_EQ(predicted.worst_i, actual.worst_i);
  for (std::size_t i = 0; i < s.nlocal; ++i) {
    SCOPED_TRACE("particle " + std::to_string(i));
    EXPECT_TRUE(same_bits(a.x[i], s.p.x[i]));
    EXPECT_TRUE(same_bits(a.y[i], s.p.y[i]));
    EXPECT_TRUE(same_bits(a.z[i], s.p.z[i]));
    EXPECT_TRUE(same_bits(a.vx[i], s.p.vx[i]));
    EXPECT_TRUE(same_bits(a.vy[i], s.p.vy[i]));
    EXPECT_TRUE(same_bits(a.vz[i], s.p.vz[i]));
  }
}

}  // namespace

TEST(StepFlagsAhead, DriftAheadIsTheNextDriftBitForBit) {
  State s = random_state(500, 7);
  s.p.vx[10] = 40.0;  // the fastest: the worst step
  expect_ahead_is_the_step(s, 1e-4);
  expect_ahead_is_the_step(s, 3.7e-3);
}

TEST(StepFlagsAhead, ANonFiniteForceAsInTheDrift) {
  State s = random_state(50, 11);
  s.p.frozen[49] = 0;
  s.refresh_inverse_masses();
  s.p.fy[49] = std::numeric_limits<double>::quiet_NaN();  // the last particle: its NaN step is the worst
  Ahead a;
  const Drift d = drift_ahead(s, 1e-4, a);
  EXPECT_EQ(d.worst_i, 49u);
  EXPECT_TRUE(std::isnan(d.worst_s2));
  expect_ahead_is_the_step(s, 1e-4);
  s.p.fy[17] = std::numeric_limits<double>::quiet_NaN(), s.p.frozen[17] = 0;
  s.refresh_inverse_masses();
  expect_ahead_is_the_step(s, 1e-4);
}

// A NaN step stays the worst when moving particles follow it (a later finite step compares unordered with
// NaN and must not replace it), in the drift and in its prediction alike.
TEST(StepFlagsAhead, ANonFiniteStepIsNotHiddenByLaterParticles) {
  State s = random_state(50, 17);
  s.p.frozen[5] = 0;
  s.refresh_inverse_masses();
  s.p.fx[5] = std::numeric_limits<double>::quiet_NaN();
  Ahead a;
  const Drift d = drift_ahead(s, 1e-4, a);
  EXPECT_EQ(d.worst_i, 5u);
  EXPECT_TRUE(std::isnan(d.worst_s2));
  expect_ahead_is_the_step(s, 1e-4);
}

// Ghosts after the local particles are neither read nor predicted.
TEST(StepFlagsAhead, OnlyLocalParticles) {
  State s = random_state(40, 13);
  s.nlocal = 30;
  expect_ahead_is_the_step(s, 2e-4);
  Ahead a;
  drift_ahead(s, 2e-4, a);
  EXPECT_EQ(a.x.size(), 30u);
}
