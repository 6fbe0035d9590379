// The AVX2 and AVX-512F pair kernels (engine/PairKernelSimd.hpp, PairKernelSimdHertz.hpp) against the scalar
// one (ForceKernels.hpp pair_forces) on each law they cover, all with the history spring: Hooke, Hertz (the
// paper's laws) and Hertz-Mindlin from material constants. A jittered, squeezed block of spheres with ghosts
// and frozen particles, stepped while it is squeezed and released, so that contacts start (from an empty
// spring pool: the passes stop for room and resume), go on, end, and slide at the Coulomb cap. Every force,
// torque, spring and slot, and the touching count, must be the same bits after every step, with and without
// the history update.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <tuple>
#include <type_traits>
#include <random>
#include <string>
#include <vector>

#include "engine/ContactHistory.hpp"
#include "engine/ForceKernels.hpp"
#include "engine/NeighborList.hpp"
#include "engine/PairKernelSimd.hpp"
#include "engine/State.hpp"

using namespace granflow::simulation;
using namespace granflow::simulation::engine;

namespace {

using Hooke = PaperContact<HookeNormal, true>;
using Hertz = PaperContact<HertzNormal, true>;
using HertzMindlin = HertzMindlinMaterialModel<true, false>;
static_assert(kSimdPairLaw<Hooke> && kSimdPairLaw<Hertz> && kSimdPairLaw<HertzMindlin>);
static_assert(!kSimdPairLaw<PaperContact<HertzNormal, false>> && !kSimdPairLaw<HertzMindlinMaterialModel<true, true>>);

// The laws' parameters: the paper's with gamma_t > 0 (the cap's rescaling with m_eff gamma_t); Hertz-Mindlin
// with E* and G* giving k_n ~ 1e5 m g / d at the block's overlaps (a ~ 0.05 d), e = 0.7, mu = 0.3.
ContactParameters paper_parameters() {
  ContactParameters p;
  p.mu = 0.3, p.kt = 2e5 * 2.0 / 7.0, p.gamma_t = 20;
  return p;
}
template <class Law>
Law make_law() {
  if constexpr (std::is_same_v<Law, HertzMindlin>) {
    HertzMaterialParameters m;
    m.youngs_modulus = 2e6, m.poisson_ratio = 0.25, m.restitution = 0.7, m.mu = 0.3, m.tangential_damping = 0.5;
    return Law{hertz_mindlin_pair(m)};
  } else {
    return Law{paper_parameters()};
  }
}
template <class Law>
double law_mu(const Law& law) {
  if constexpr (std::is_same_v<Law, HertzMindlin>)
    return law.c.mu;
  else
    return law.p.mu;
}

bool same_bits(double a, double b) {
  return std::memcmp(&a, &b, sizeof a) == 0;
}

// side^3 spheres (diameters 1 +- 2 %) on a jittered cubic lattice of spacing a, random velocities and spins
// (|v| up to 1 d/tau: far above the sliding threshold for many contacts), the last `ghosts` of them ghosts,
// every 17th frozen.
State block(int side, double a, std::size_t ghosts, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  State s;
  std::int64_t id = 1;
  for (int i = 0; i < side; ++i)
    for (int j = 0; j < side; ++j)
      for (int k = 0; k < side; ++k)
        s.p.add(id++, a * i + 0.01 * u(rng), a * j + 0.01 * u(rng), a * k + 0.01 * u(rng), 1.0 + 0.02 * u(rng));
  for (std::size_t i = 0; i < s.p.size(); ++i) {
    s.p.vx[i] = u(rng), s.p.vy[i] = u(rng), s.p.vz[i] = u(rng);
    s.p.wx[i] = 3 * u(rng), s.p.wy[i] = 3 * u(rng), s.p.wz[i] = 3 * u(rng);
    s.p.frozen[i] = i % 17 == 5;
  }
  zero_frozen(s.p);
  s.nlocal = s.p.size() - ghosts;
  s.adopt_own();
  return s;
}

// The pair passes of one force evaluation (as Forces.cpp runs them): room made where a pass stops.
template <class Law, class Kernel>
std::size_t pairs(Kernel kernel, const Law& law, State& s, NeighborList& list, double dt, bool update,
                  int& stops) {
  const ParticleView v = view(s);
  clear_forces(v);
  std::size_t touching2 = 0;
  for (KernelPass from;;) {
    KernelPass pass = kernel(law, v, list.view(), dt, update, from);
    touching2 += pass.touching2;
    if (pass.row >= s.nlocal) return touching2;
    ++stops;
    list.make_room();
    from = pass;
    from.touching2 = 0;
  }
}

// Contacts of the list whose tangential force is at the Coulomb cap: the law on a copy of each touching
// contact's spring gives |F_t| = mu |F_n| to 1e-9 (F_n the force's part along del, F_t the rest).
template <class Law>
std::size_t sliding(const Law& law, State& s, const NeighborList& list, double dt) {
  std::size_t k = 0;
  for (std::size_t i = 0; i < s.nlocal; ++i)
    for (std::uint32_t e = list.offset[i]; e < list.offset[i + 1]; ++e) {
      const double* sp = list.spring(e);
      if (sp == nullptr) continue;
      const std::uint32_t j = list.j[e];
      ContactInput in{};
      in.hertz_scale = 1.0, in.dt = dt, in.update_history = true;
      const double ri = s.p.radius[i], rj = s.p.radius[j];
      if constexpr (Law::kScale) in.hertz_scale = hertz_scale_pair(ri, rj);
      if constexpr (Law::kReff) in.reff = ri * rj / (ri + rj);
      in.del[0] = s.p.x[i] - s.p.x[j], in.del[1] = s.p.y[i] - s.p.y[j], in.del[2] = s.p.z[i] - s.p.z[j];
      in.rsq = in.del[0] * in.del[0] + in.del[1] * in.del[1] + in.del[2] * in.del[2];
      in.radsum = s.p.radius[i] + s.p.radius[j];
      in.meff = 1.0 / (s.inv_mass[i] + s.inv_mass[j]);
      in.vr[0] = s.p.vx[i] - s.p.vx[j], in.vr[1] = s.p.vy[i] - s.p.vy[j], in.vr[2] = s.p.vz[i] - s.p.vz[j];
      in.wsum[0] = s.p.radius[i] * s.p.wx[i] + s.p.radius[j] * s.p.wx[j];
      in.wsum[1] = s.p.radius[i] * s.p.wy[i] + s.p.radius[j] * s.p.wy[j];
      in.wsum[2] = s.p.radius[i] * s.p.wz[i] + s.p.radius[j] * s.p.wz[j];
      double a[3] = {sp[0], sp[1], sp[2]};
      ContactOutput o{};
      law.evaluate(in, a, o);
      const double r = std::sqrt(in.rsq), n[3] = {in.del[0] / r, in.del[1] / r, in.del[2] / r};
      const double fn = o.force[0] * n[0] + o.force[1] * n[1] + o.force[2] * n[2];
      const double ft = std::hypot(o.force[0] - fn * n[0], o.force[1] - fn * n[1], o.force[2] - fn * n[2]);
      const double cap = law_mu(law) * std::fabs(fn);
      k += cap > 0 && std::fabs(ft - cap) <= 1e-9 * cap;
    }
  return k;
}

#ifdef GRANFLOW_PAIR_SIMD
template <class Law>
using Kernel = KernelPass (*)(const Law&, const ParticleView&, const PairListView&, double, bool,
                              const KernelPass&);
// The SIMD kernel of an instruction set, and whether this CPU has that set.
template <class Law>
Kernel<Law> variant_kernel(const std::string& isa) {
  return isa == "avx512f" ? &pair_forces_avx512<Law> : &pair_forces_avx2<Law>;
}
bool cpu_has(const std::string& isa) {
  return isa == "avx512f" ? __builtin_cpu_supports("avx512f") : __builtin_cpu_supports("avx2");
}
#endif

// Each law's SIMD kernel of each instruction set (AVX2, AVX-512F) is checked where the CPU has that set, else
// skipped: the parameter is (law, set).
class PairSimdVariant : public testing::TestWithParam<std::tuple<std::string, std::string>> {};

// Calls f(law) with the law named (hooke, hertz, hertz_material).
template <class F>
void with_law(const std::string& name, F&& f) {
  if (name == "hooke") return f(make_law<Hooke>());
  if (name == "hertz") return f(make_law<Hertz>());
  if (name == "hertz_material") return f(make_law<HertzMindlin>());
  FAIL() << "no law " << name;
}

#ifdef GRANFLOW_PAIR_SIMD
template <class Law>
void same_bits_over_steps(const Law& law, const std::string& isa) {
  const double dt = 1e-4;
  State a = block(8, 1.02, 40, 3);  // apart by ~0.02 d at the build: the pool starts empty
  NeighborList la;
  la.build(a, Histories::none(a.nlocal), 0.3, 3);
  State b = a;
  NeighborList lb = la;
  const auto scalar = [](const Law& m, const ParticleView& v, const PairListView& l, double t, bool u,
                         const KernelPass& f) { return pair_forces(m, v, l, t, u, f); };
  const Kernel<Law> simd = variant_kernel<Law>(isa);
  int stops_a = 0, stops_b = 0;
  std::size_t started = 0, ended = 0, slid = 0, max_touching = 0;
  for (int step = 0; step < 24; ++step) {
    // squeezed by 0.4 % a step for 12 steps (contacts form, a pool from empty), then released (they end)
    const double scale = step < 12 ? 0.996 : 1.0 / 0.996;
    for (State* s : {&a, &b})
      for (std::size_t i = 0; i < s->p.size(); ++i) {
        s->p.x[i] = s->p.x[i] * scale + s->p.vx[i] * dt;
        s->p.y[i] = s->p.y[i] * scale + s->p.vy[i] * dt;
        s->p.z[i] = s->p.z[i] * scale + s->p.vz[i] * dt;
      }
    const std::vector<std::uint32_t> before = la.slot;
    const bool update = step != 3;  // one evaluation without the history update (the set-up's)
    const std::size_t ta = pairs(scalar, law, a, la, dt, update, stops_a);
    const std::size_t tb = pairs(simd, law, b, lb, dt, update, stops_b);
    ASSERT_EQ(ta, tb) << "step " << step;
    std::size_t differ = 0;
    for (std::size_t i = 0; i < a.p.size(); ++i)
      differ += !(same_bits(a.p.fx[i], b.p.fx[i]) && same_bits(a.p.fy[i], b.p.fy[i]) &&
                  same_bits(a.p.fz[i], b.p.fz[i]) && same_bits(a.p.tx[i], b.p.tx[i]) &&
                  same_bits(a.p.ty[i], b.p.ty[i]) && same_bits(a.p.tz[i], b.p.tz[i]));
    EXPECT_EQ(differ, 0u) << "particles whose force or torque differ, step " << step;
    ASSERT_EQ(la.slot.size(), lb.slot.size());
    std::size_t springs_differ = 0, touching = 0;
    for (std::size_t e = 0; e < la.slot.size(); ++e) {
      ASSERT_EQ(la.slot[e] == kNoSlot, lb.slot[e] == kNoSlot) << "entry " << e << " step " << step;
      started += before[e] == kNoSlot && la.slot[e] != kNoSlot;
      ended += before[e] != kNoSlot && la.slot[e] == kNoSlot;
      if (la.slot[e] == kNoSlot) continue;
      ++touching;
      for (int q = 0; q < 3; ++q) springs_differ += !same_bits(la.spring(e)[q], lb.spring(e)[q]);
    }
    EXPECT_EQ(springs_differ, 0u) << "step " << step;
    max_touching = std::max(max_touching, touching);
    slid += sliding(law, a, la, dt);
  }
  EXPECT_EQ(stops_a, stops_b);
  // what the run went through (else the comparison would prove little)
  EXPECT_GT(stops_a, 0) << "no pass stopped for room";
  EXPECT_GT(max_touching, 1000u);
  EXPECT_GT(started, 1000u);
  EXPECT_GT(ended, 100u);
  EXPECT_GT(slid, 100u) << "contacts at the Coulomb cap";
  std::printf("touching at most %zu, started %zu, ended %zu, at the cap %zu (summed over steps), stops %d\n",
              max_touching, started, ended, slid, stops_a);
}

template <class Law>
void coincident_centres(const Law& law, const std::string& isa) {
  State a = block(2, 0.95, 0, 5);  // 8 spheres, every neighbour touching
  a.p.x[1] = a.p.x[0], a.p.y[1] = a.p.y[0], a.p.z[1] = a.p.z[0];  // 0 and 1 at one point
  NeighborList la;
  la.build(a, Histories::none(a.nlocal), 0.3, 3);
  la.springs.compact(la.slot.data(), la.slot.size(), la.j.size());  // room for every entry
  State b = a;
  NeighborList lb = la;
  int stops = 0;
  const std::size_t ta = pairs([](const Law& m, const ParticleView& v, const PairListView& l, double t, bool u,
                                  const KernelPass& f) { return pair_forces(m, v, l, t, u, f); },
                               law, a, la, 1e-4, true, stops);
  const std::size_t tb = pairs(variant_kernel<Law>(isa), law, b, lb, 1e-4, true, stops);
  EXPECT_EQ(ta, tb);
  EXPECT_GE(ta, 2u * 8);  // at least 8 touching pairs (the block's edges and more)
  EXPECT_EQ(stops, 0);
  EXPECT_NE(a.p.fx[0], 0.0);
  for (std::size_t i = 0; i < a.p.size(); ++i) {
    EXPECT_TRUE(same_bits(a.p.fx[i], b.p.fx[i]) && same_bits(a.p.fy[i], b.p.fy[i]) &&
                same_bits(a.p.fz[i], b.p.fz[i]) && same_bits(a.p.tx[i], b.p.tx[i]) &&
                same_bits(a.p.ty[i], b.p.ty[i]) && same_bits(a.p.tz[i], b.p.tz[i]))
        << "particle " << i;
  }
  for (std::size_t e = 0; e < la.slot.size(); ++e) {
    ASSERT_EQ(la.slot[e] == kNoSlot, lb.slot[e] == kNoSlot) << e;
    if (la.slot[e] == kNoSlot) continue;
    for (int q = 0; q < 3; ++q) EXPECT_TRUE(same_bits(la.spring(e)[q], lb.spring(e)[q])) << e;
  }
}
#endif

// The check of a (law, set) parameter where this build and CPU have that set's kernel, else skipped.
template <class Check>
void check_variant(const std::tuple<std::string, std::string>& param, const Check& check) {
#ifndef GRANFLOW_PAIR_SIMD
  (void)param, (void)check;
  GTEST_SKIP() << "no SIMD kernel in this build (not x86-64 GCC/clang)";
#else
  const auto& [name, isa] = param;
  if (!cpu_has(isa)) GTEST_SKIP() << "this CPU has no " << isa << ": its kernel is not checked here";
  with_law(name, [&](const auto& law) { check(law, isa); });
#endif
}

}  // namespace

TEST_P(PairSimdVariant, SameBitsAsTheScalarKernel) {
  check_variant(GetParam(), [](const auto& law, const std::string& isa) { same_bits_over_steps(law, isa); });
}

// Two centres at one point (no normal: the law pushes along +x, ContactModel.hpp) among ordinary contacts
// in the same group of lanes: that lane goes the scalar way, the others stay vector lanes; the same bits.
TEST_P(PairSimdVariant, CoincidentCentresInAGroupGiveTheScalarBits) {
  check_variant(GetParam(), [](const auto& law, const std::string& isa) { coincident_centres(law, isa); });
}

INSTANTIATE_TEST_SUITE_P(
    PairSimd, PairSimdVariant,
    testing::Combine(testing::Values("hooke", "hertz", "hertz_material"), testing::Values("avx2", "avx512f")),
    [](const testing::TestParamInfo<std::tuple<std::string, std::string>>& info) {
      return std::get<0>(info.param) + "_" + std::get<1>(info.param);
    });

// The engine's force evaluation (Forces.cpp) takes, for this law, the AVX-512F kernel where the CPU has
// AVX-512F, the AVX2 one where it has AVX2 (or GRANFLOW_PAIRS_AVX2 is set), the scalar loop where
// GRANFLOW_SCALAR_PAIRS is set or the CPU has neither.
TEST(PairSimd, DispatchChoosesTheKernelByTheCpu) {
#ifdef GRANFLOW_PAIR_SIMD
  const bool scalar = std::getenv("GRANFLOW_SCALAR_PAIRS") != nullptr || !__builtin_cpu_supports("avx2");
  const bool avx2 = std::getenv("GRANFLOW_PAIRS_AVX2") != nullptr || !__builtin_cpu_supports("avx512f");
  EXPECT_EQ(pair_simd_level(), scalar ? 0 : avx2 ? 2 : 5);
  EXPECT_EQ(pair_simd_enabled(), !scalar);
#else
  EXPECT_EQ(pair_simd_level(), 0);
  EXPECT_FALSE(pair_simd_enabled());
#endif
}
