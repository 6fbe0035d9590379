// The contact table (simulation/include/granflow/simulation/contact/ContactTable.hpp): which contact model a
// configuration instantiates, that the composed sub-models give the paper's law (Hertz's normal force against
// its closed form, the table's model equal to evaluate_contact bit for bit), that a frictionless run keeps
// no history storage for pairs, walls or blocks (memory per particle), and that walls cost memory only for
// the particles near them.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>

#include "granflow/simulation/Engine.hpp"
#include "granflow/simulation/contact/ContactTable.hpp"

using namespace granflow::simulation;

namespace {

EngineConfig config(NormalLaw law, double mu, double kt) {
  EngineConfig c;
  c.law = law;
  c.contact.mu = mu;
  c.contact.kt = kt;
  return c;
}

// A closing, sliding, spinning contact of two spheres r = 0.5 and 0.6 overlapping by 0.01 d.
ContactInput sample() {
  ContactInput in{};
  in.del[0] = 1.09, in.del[1] = 0, in.del[2] = 0;
  in.rsq = 1.09 * 1.09;
  in.radsum = 1.1;
  in.vr[0] = -0.3, in.vr[1] = 0.2, in.vr[2] = -0.1;
  in.wsum[0] = 0.05, in.wsum[1] = -0.4, in.wsum[2] = 0.7;
  in.meff = 0.3;
  in.hertz_scale = hertz_scale_pair(0.5, 0.6);
  in.dt = 1e-4;
  in.update_history = true;
  return in;
}

}  // namespace

TEST(ContactTable, HistoryOnlyWithFrictionAndTheSceneKey) {
  for (NormalLaw law : {NormalLaw::Hooke, NormalLaw::Hertz}) {
    EXPECT_TRUE(contact_has_history(config(law, 0.3, 5e4)));
    EXPECT_FALSE(contact_has_history(config(law, 0.0, 5e4)));  // mu = 0: no tangential part
    EXPECT_FALSE(contact_has_history(config(law, 0.3, 0.0)));  // k_t = 0: no tangential part
  }
  EXPECT_EQ(contact_law_key(config(NormalLaw::Hooke, 0.3, 5e4)), "hooke");
  EXPECT_EQ(contact_law_key(config(NormalLaw::Hertz, 0.0, 5e4)), "hertz");
}

TEST(ContactTable, RowsAreThePaperLawBitForBit) {
  for (NormalLaw law : {NormalLaw::Hooke, NormalLaw::Hertz})
    for (double mu : {0.0, 0.5}) {
      const EngineConfig c = config(law, mu, 5e4);
      ContactInput in = sample();
      double s_table[3] = {1e-3, 2e-3, -1e-3}, s_law[3] = {1e-3, 2e-3, -1e-3};
      ContactOutput a{}, b{};
      with_contact_model(c, [&](const auto& model) { model.evaluate(in, s_table, a); });
      const bool fr = mu > 0;
      if (law == NormalLaw::Hooke)
        fr ? evaluate_contact<HookeNormal, true>(c.contact, in, s_law, b)
           : evaluate_contact<HookeNormal, false>(c.contact, in, s_law, b);
      else
        fr ? evaluate_contact<HertzNormal, true>(c.contact, in, s_law, b)
           : evaluate_contact<HertzNormal, false>(c.contact, in, s_law, b);
      EXPECT_EQ(std::memcmp(&a, &b, sizeof a), 0) << contact_law_key(c) << " mu " << mu;
      EXPECT_EQ(std::memcmp(s_table, s_law, sizeof s_table), 0);
    }
}

// Hertz at rest (v = w = 0, no damping force): F_n = k_n sqrt(delta R_eff / R_ref) delta along the normal,
// R_eff / R_ref = 4 r_i r_j / (r_i + r_j) (HertzNormal.hpp), and no tangential force.
TEST(ContactTable, HertzNormalForceAtRestIsTheClosedForm) {
  ContactModel<HertzNormal, ViscousDamping, TangentialHistory, NoRolling> model{};
  model.p.kn = 2e5;
  ContactInput in = sample();
  in.vr[0] = in.vr[1] = in.vr[2] = 0, in.wsum[0] = in.wsum[1] = in.wsum[2] = 0;
  double shear[3] = {0, 0, 0};
  ContactOutput out{};
  model.evaluate(in, shear, out);
  const double delta = 0.01, scale = 4 * 0.5 * 0.6 / 1.1;
  EXPECT_NEAR(out.force[0], 2e5 * std::sqrt(delta * scale) * delta, 1e-9);
  EXPECT_EQ(out.force[1], 0.0);
  EXPECT_EQ(out.force[2], 0.0);
  EXPECT_EQ(out.tor[0] * out.tor[0] + out.tor[1] * out.tor[1] + out.tor[2] * out.tor[2], 0.0);
  double e = 0;
  model.add_energy(e, delta, scale, shear);
  EXPECT_NEAR(e, 0.4 * 2e5 * std::sqrt(scale) * std::pow(delta, 2.5), 1e-12);
}

// With mu = 0 or k_t = 0 the engine keeps no shear springs: none per pair, none per particle and wall, none
// per particle and block (the history storage follows the contact table's kHistory). A 6 x 6 x 6 cubic
// lattice 0.998 d apart (unit spheres, every lattice neighbour overlapping by 0.002 d: 3 x 36 x 5 = 540
// touching pairs, no diagonal within the 0.2 d skin), resting on 3 walls (x, y, z = 0: 36 contacts each) and
// touched by one block above it (36 contacts). Whatever the layout, a history holds at least 3 doubles per
// touching contact: a frictional engine holds at least 24 bytes x (540 + 3 x 36 + 36) more than a
// frictionless one, which is only met if no shear storage is allocated for pairs, walls or blocks without
// friction.
TEST(ContactTable, FrictionlessRunsStoreNoHistoriesForPairsWallsOrBlocks) {
  constexpr double a = 0.998;
  auto engine = [&](double mu, double kt) {
    Particles p;
    std::int64_t id = 1;
    for (int i = 0; i < 6; ++i)
      for (int j = 0; j < 6; ++j)
        for (int k = 0; k < 6; ++k) p.add(id++, 0.499 + a * i, 0.499 + a * j, 0.499 + a * k, 1.0);
    EngineConfig c = config(NormalLaw::Hooke, mu, kt);
    c.gravity = 0;
    c.walls = {PlaneWall{0, 0, true}, PlaneWall{1, 0, true}, PlaneWall{2, 0, true}};
    Block top;  // above the top layer (centres at x = 0.499 + 5 a), overlapping it by 0.002 d
    top.lo[0] = 0.499 + 5 * a + 0.499, top.hi[0] = top.lo[0] + 2;
    top.lo[1] = top.lo[2] = 0, top.hi[1] = top.hi[2] = 6;
    c.blocks = {top};
    return Engine(std::move(p), c);
  };
  const std::size_t pairs = 540, walls = 3 * 36, blocks = 36;
  Engine with = engine(0.3, 5e4), no_mu = engine(0.0, 5e4), no_kt = engine(0.3, 0.0);
  // The contacts the bound counts are there: every engine sees them on its first step (springs are stored
  // for touching contacts only, from the step they touch on: ContactSlots).
  for (Engine* e : {&with, &no_mu, &no_kt}) {
    e->run(1);
    EXPECT_EQ(e->contact_count(), pairs + walls + blocks);
  }
  const std::size_t b_with = with.memory_bytes(), b_no_mu = no_mu.memory_bytes();
  EXPECT_EQ(no_kt.memory_bytes(), b_no_mu);  // k_t = 0 stores what mu = 0 stores
  ASSERT_GT(b_with, b_no_mu);
  EXPECT_GE(b_with - b_no_mu, (pairs + walls + blocks) * 3 * sizeof(double))
      << "bytes per particle: " << static_cast<double>(b_with) / 216 << " with friction, "
      << static_cast<double>(b_no_mu) / 216 << " without";
}

// Wall and block contacts come from a sparse list of the particles within reach (BodyList.hpp): walls that no
// particle is near cost no memory (the dense histories they replace kept 3 doubles per particle and wall,
// 216 x 5 x 24 = 25,920 bytes here), and a floor under one layer keeps springs for that layer only.
TEST(BodyList, WallsCostMemoryOnlyForTheParticlesNearThem) {
  auto engine = [](std::vector<PlaneWall> walls) {
    Particles p;
    std::int64_t id = 1;
    for (int a = 0; a < 6; ++a)
      for (int b = 0; b < 6; ++b)
        for (int k = 0; k < 6; ++k) p.add(id++, 0.6 + 1.0 * a, 0.6 + 1.0 * b, 0.6 + 1.0 * k, 1.0);
    EngineConfig c = config(NormalLaw::Hooke, 0.3, 5e4);
    c.walls = std::move(walls);
    return Engine(std::move(p), c);
  };
  const std::size_t none = engine({}).memory_bytes();
  const std::size_t far = engine({PlaneWall{0, -5, true}, PlaneWall{1, -5, true}, PlaneWall{1, 20, false},
                                  PlaneWall{2, -5, true}, PlaneWall{2, 20, false}})
                              .memory_bytes();
  EXPECT_LE(far - none, 64u);  // the list's per-body offsets only
  Engine floor = engine({PlaneWall{0, 0, true}});
  const std::size_t layer = floor.memory_bytes() - none;
  EXPECT_GE(layer, 36u * 3u * sizeof(double));  // the 36 spheres of the bottom layer (x = 0.6 d)...
  EXPECT_LE(layer, 2u * 36u * (3u * sizeof(double) + 4u));  // ... and no other
  floor.run(30000);  // they settle onto the floor: 36 wall contacts, each found through the list
  std::size_t on_floor = 0;
  for (std::size_t i = 0; i < floor.local_count(); ++i)
    on_floor += floor.particles().x[i] < floor.particles().radius[i];
  EXPECT_EQ(on_floor, 36u) << "lowest centre " << *std::min_element(floor.particles().x.begin(), floor.particles().x.end());
}
