// The contact table (simulation/include/granflow/simulation/contact/ContactTable.hpp): which contact model a
// configuration instantiates, that the composed sub-models give the paper's law (Hertz's normal force against
// its closed form, the table's model equal to evaluate_contact bit for bit), that a frictionless run keeps
// no history storage for pairs, walls or blocks (memory per particle), that walls cost memory only for
// the particles near them, and that the plane-wall kernel gives the full-vector law bit for bit.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>

#include "TestSupport.hpp"
#include "engine/ForceKernels.hpp"
#include "granflow/simulation/Engine.hpp"
#include "granflow/simulation/ReferenceEngine.hpp"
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
namespace {
// The lattice of the test below on its 3 walls and under its block, with the contact keys of `c`.
Engine lattice_engine(EngineConfig c) {
  constexpr double a = 0.998;
  Particles p;
  std::int64_t id = 1;
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j)
      for (int k = 0; k < 6; ++k) p.add(id++, 0.499 + a * i, 0.499 + a * j, 0.499 + a * k, 1.0);
  c.gravity = 0;
  c.walls = {PlaneWall{0, 0, true}, PlaneWall{1, 0, true}, PlaneWall{2, 0, true}};
  Block top;  // above the top layer (centres at x = 0.499 + 5 a), overlapping it by 0.002 d
  top.lo[0] = 0.499 + 5 * a + 0.499, top.hi[0] = top.lo[0] + 2;
  top.lo[1] = top.lo[2] = 0, top.hi[1] = top.hi[2] = 6;
  c.blocks = {top};
  return Engine(std::move(p), c);
}
}  // namespace

TEST(ContactTable, FrictionlessRunsStoreNoHistoriesForPairsWallsOrBlocks) {
  auto engine = [&](double mu, double kt) { return lattice_engine(config(NormalLaw::Hooke, mu, kt)); };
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

namespace {
EngineConfig material(double mu, bool rolling) {
  EngineConfig c;
  c.law = NormalLaw::HertzMaterial;
  c.material.youngs_modulus = 1e5, c.material.poisson_ratio = 0.3, c.material.restitution = 0.7;
  c.material.mu = mu;
  c.rolling.on = rolling;
  c.rolling.k_roll = 1000, c.rolling.gamma_roll = 0.2, c.rolling.mu_roll = 0.1;
  return c;
}
}  // namespace

// Rolling resistance (contact/RollingSds.hpp) is a row of the table: 6 doubles of history per contact (the
// tangential spring, then the rolling displacement) only when contact.rolling is on, the paper's laws and
// hertz_material without it keep 3 (0 without friction); refused with the paper's laws.
TEST(ContactTable, RollingHistoryOnlyWithTheRollingModel) {
  EXPECT_EQ(contact_history_width(config(NormalLaw::Hooke, 0.3, 5e4)), 3u);
  EXPECT_EQ(contact_history_width(config(NormalLaw::Hertz, 0.0, 5e4)), 0u);
  EXPECT_EQ(contact_history_width(material(0.3, false)), 3u);
  EXPECT_EQ(contact_history_width(material(0.0, false)), 0u);
  EXPECT_EQ(contact_history_width(material(0.3, true)), 6u);
  EXPECT_EQ(contact_history_width(material(0.0, true)), 6u);  // the rolling spring without friction
  EXPECT_EQ(contact_law_key(material(0.3, false)), "hertz_material");
  EXPECT_EQ(contact_law_key(material(0.3, true)), "hertz_material+rolling_sds");
  EngineConfig hooke = config(NormalLaw::Hooke, 0.3, 5e4);
  hooke.rolling = material(0.3, true).rolling;
  granflow::test::expect_input_error([&] { Engine e(Particles{}, hooke); },
                                     {"engine configuration", "contact.rolling", "hertz_material only"});
  EngineConfig soft = material(0.3, true);
  soft.rolling.k_roll = 0;
  granflow::test::expect_input_error([&] { Engine e(Particles{}, soft); },
                                     {"engine configuration", "contact.rolling.k_roll", "> 0"});
  granflow::test::expect_input_error([&] { ReferenceEngine r(Particles{}, material(0.3, true)); },
                                     {"reference engine", "contact.rolling"});
  // Memory: the rolling model adds 3 doubles per touching pair, wall and block contact of the lattice; the
  // same law without it stores what it stored before (3 per contact). Measured after a step: pair histories
  // are held only for touching contacts, which the first step finds (ContactSlots).
  Engine with = lattice_engine(material(0.3, true)), without = lattice_engine(material(0.3, false));
  const std::size_t contacts = 540 + 3 * 36 + 36;
  for (Engine* e : {&with, &without}) {
    e->run(1);
    EXPECT_EQ(e->contact_count(), contacts);
  }
  ASSERT_GT(with.memory_bytes(), without.memory_bytes());
  EXPECT_GE(with.memory_bytes() - without.memory_bytes(), contacts * 3 * sizeof(double));
}

// The rolling torque of one contact against (R1)-(R5) of RollingSds.hpp by hand: a new contact of spheres
// r = 0.5 and 0.6 with w_i - w_j = (0.2, -1.5, 0.9) rad/tau along the normal x: v_r = R (w_i - w_j) x n,
// xi_r = v_r dt after one step, F_r = -k xi_r - gamma v_r, M_r = R n x F_r (below the cap), equal and
// opposite, no rolling force.
TEST(ContactTable, RollingTorqueOfOneContactIsTheFormula) {
  const HertzMindlinMaterialModel<true, true> model{[] {
    HertzMindlinCoefficients k = hertz_mindlin_pair(material(0.3, true).material);
    k.roll = material(0.3, true).rolling;
    return k;
  }()};
  ContactInput in = sample();
  in.reff = 0.5 * 0.6 / 1.1;
  in.wrel[0] = 0.2, in.wrel[1] = -1.5, in.wrel[2] = 0.9;
  double hist[6] = {0, 0, 0, 0, 0, 0};
  ContactOutput with{};
  model.evaluate(in, hist, with);
  const double R = in.reff, k = 1000, g = 0.2;
  // n = +x: v_r = R (0, wz, -wy)
  const double vr[3] = {0, R * 0.9, R * 1.5};
  for (int c = 0; c < 3; ++c) EXPECT_DOUBLE_EQ(hist[3 + c], vr[c] * in.dt);
  const double fr[3] = {0, -k * vr[1] * in.dt - g * vr[1], -k * vr[2] * in.dt - g * vr[2]};
  EXPECT_DOUBLE_EQ(with.rtor[0], 0.0);
  EXPECT_DOUBLE_EQ(with.rtor[1], R * -fr[2]);  // n x F_r = (0, -F_z, F_y)
  EXPECT_DOUBLE_EQ(with.rtor[2], R * fr[1]);
  // The rolling model adds a torque and nothing else: force and tangential torque as without it.
  const HertzMindlinMaterialModel<true> plain{hertz_mindlin_pair(material(0.3, false).material)};
  double shear[3] = {0, 0, 0};
  ContactOutput without{};
  plain.evaluate(in, shear, without);
  EXPECT_EQ(std::memcmp(with.force, without.force, sizeof with.force), 0);
  EXPECT_EQ(std::memcmp(with.tor, without.tor, sizeof with.tor), 0);
  EXPECT_EQ(std::memcmp(hist, shear, sizeof shear), 0);
  // Its elastic energy is the rolling spring's k |xi_r|^2 / 2 on top of the law's.
  double u_with = 0, u_without = 0;
  model.add_energy(u_with, 0.01, in.reff, hist);
  plain.add_energy(u_without, 0.01, in.reff, shear);
  const double spring = 0.5 * k * (hist[3] * hist[3] + hist[4] * hist[4] + hist[5] * hist[5]);
  ASSERT_GT(spring, 0.0);
  EXPECT_NEAR((u_with - u_without) / spring, 1.0, 1e-9);  // round-off of the difference of two sums
}

// The plane-wall kernel (engine/ForceKernels.hpp, wall_forces) evaluates a contact with del along the wall's
// axis and its two other components compile-time zeros (ContactModel::evaluate_along, Zero in
// contact/ContactTypes.hpp), r = |x_i - x_wall| instead of sqrt(rsq), and leaves out the torque about the
// normal. It must give the doubles of the law with the full vector (zeros in the other components) as the
// kernel computed them before: forces, torques and springs compared with ==, on each axis and side, over
// steps in which contacts start, slide (the Coulomb cap), end and start again, for every row of the table
// (hertz_material and its rolling model through the full-vector fallback).
TEST(WallKernel, AxisNormalGivesTheFullVectorLawBitForBit) {
  namespace E = granflow::simulation::engine;
  std::vector<EngineConfig> rows = {config(NormalLaw::Hooke, 0.3, 5e4), config(NormalLaw::Hertz, 0.5, 5e4),
                                    material(0.3, false), material(0.3, true)};
  rows[1].contact.gamma_t = 40;  // tangential damping in the spring's cap rescaling too
  const std::size_t n = 48;
  std::size_t touching = 0, capped = 0, stuck = 0;
  for (const EngineConfig& c : rows)
    for (int axis = 0; axis < 3; ++axis)
      for (bool above : {true, false}) {
        const PlaneWall wall{axis, above ? -0.25 : 3.5, above};
        // particles near the wall: distances from 0.3 to 0.75 d (radii 0.45-0.55: some touch, some not),
        // random velocities and spins, moved each step by twice their velocity times dt (centres stay
        // >= 0.18 d in front of the wall)
        std::vector<double> a[17];
        for (auto& v : a) v.assign(n, 0.0);
        auto& [x, y, z, vx, vy, vz, wx, wy, wz, r, im, fx, fy, fz, tx, ty, tz] = a;
        std::uint64_t seed = 12345 + 7 * axis + above;
        auto uniform = [&seed](double lo, double hi) {
          seed = seed * 6364136223846793005ULL + 1442695040888963407ULL;
          return lo + (hi - lo) * static_cast<double>(seed >> 11) * 0x1p-53;
        };
        for (std::size_t i = 0; i < n; ++i) {
          x[i] = uniform(0, 3), y[i] = uniform(0, 3), z[i] = uniform(0, 3);
          double* q = axis == 0 ? &x[i] : axis == 1 ? &y[i] : &z[i];
          *q = wall.position + (above ? 1 : -1) * uniform(0.3, 0.75);
          vx[i] = uniform(-2, 2), vy[i] = uniform(-2, 2), vz[i] = uniform(-2, 2);
          (axis == 0 ? vx[i] : axis == 1 ? vy[i] : vz[i]) *= 0.25;  // at most 0.12 d towards the wall
          wx[i] = uniform(-5, 5), wy[i] = uniform(-5, 5), wz[i] = uniform(-5, 5);
          r[i] = uniform(0.45, 0.55), im[i] = 1.0 / (r[i] * r[i] * r[i] * 8);  // 1/m, m set by hand
        }
        std::vector<std::uint32_t> list(n);
        for (std::size_t i = 0; i < n; ++i) list[i] = static_cast<std::uint32_t>(i);
        std::vector<double> shear(6 * n, 0.0), shear_ref(6 * n, 0.0), ref[6];
        E::ParticleView v{};
        v.nlocal = v.n = n;
        v.x = x.data(), v.y = y.data(), v.z = z.data(), v.vx = vx.data(), v.vy = vy.data(), v.vz = vz.data();
        v.wx = wx.data(), v.wy = wy.data(), v.wz = wz.data(), v.radius = r.data(), v.inv_mass = im.data();
        v.unit_density = false;  // m = 1 / inv_mass (State::mass)
        v.fx = fx.data(), v.fy = fy.data(), v.fz = fz.data(), v.tx = tx.data(), v.ty = ty.data(),
        v.tz = tz.data();
        with_contact_model(c, [&](const auto& model) {
          using Model = std::decay_t<decltype(model)>;
          constexpr unsigned W = Model::kHistoryWidth;
          const double dt = 2e-3;
          for (int step = 0; step < 60; ++step) {
            for (int k = 11; k < 17; ++k)
              std::fill(a[k].begin(), a[k].end(), 0.0), ref[k - 11].assign(n, 0.0);
            E::wall_forces(model, v, wall, E::BodyListView{list.data(), n, shear.data()}, dt, step > 0);
            // the kernel as it was: the law with the full vector del = (+-dist) e_axis, r = sqrt(dist^2)
            for (std::size_t i = 0; i < n; ++i) {
              const double q = axis == 0 ? x[i] : axis == 1 ? y[i] : z[i];
              const double dist = above ? q - wall.position : wall.position - q;
              double* s = &shear_ref[W * i];
              if (dist > r[i]) {
                std::fill(s, s + W, 0.0);
                continue;
              }
              ContactInput in{};
              in.del[axis] = above ? dist : -dist;
              in.rsq = dist * dist, in.radsum = r[i], in.meff = 1.0 / im[i];
              in.hertz_scale = Model::kScale ? hertz_scale_wall(r[i]) : 1.0;
              in.reff = Model::kReff ? r[i] : 0.0;
              in.vr[0] = vx[i], in.vr[1] = vy[i], in.vr[2] = vz[i];
              in.wsum[0] = r[i] * wx[i], in.wsum[1] = r[i] * wy[i], in.wsum[2] = r[i] * wz[i];
              if (Model::kRolling) in.wrel[0] = wx[i], in.wrel[1] = wy[i], in.wrel[2] = wz[i];
              in.dt = dt, in.update_history = step > 0;
              ContactOutput out{};
              model.evaluate(in, s, out);
              for (int k = 0; k < 3; ++k) ref[k][i] += out.force[k], ref[3 + k][i] -= r[i] * out.tor[k];
              if (Model::kRolling)
                for (int k = 0; k < 3; ++k) ref[3 + k][i] += out.rtor[k];
              ++touching;
              const double fn = std::fabs(out.force[axis]), ft2 = out.force[0] * out.force[0] +
                                                                  out.force[1] * out.force[1] +
                                                                  out.force[2] * out.force[2] - fn * fn;
              const double mu = c.law == NormalLaw::HertzMaterial ? c.material.mu : c.contact.mu;
              capped += ft2 > 0.99 * mu * mu * fn * fn, stuck += ft2 < 0.5 * mu * mu * fn * fn;
            }
            for (int k = 0; k < 6; ++k)
              for (std::size_t i = 0; i < n; ++i)
                ASSERT_EQ(a[11 + k][i], ref[k][i])
                    << contact_law_key(c) << " axis " << axis << (above ? " above" : " below") << " step "
                    << step << " particle " << i << " component " << k;
            for (std::size_t e = 0; e < W * n; ++e) ASSERT_EQ(shear[e], shear_ref[e]) << "spring entry " << e;
            for (std::size_t i = 0; i < n; ++i)  // move on: contacts start, deepen, end
              x[i] += vx[i] * dt * 2, y[i] += vy[i] * dt * 2, z[i] += vz[i] * dt * 2;
          }
        });
      }
  EXPECT_GT(touching, 1000u);
  EXPECT_GT(capped, 50u) << touching;  // sliding contacts (|F_t| at mu |F_n|)
  EXPECT_GT(stuck, 50u) << touching;   // and sticking ones
}
