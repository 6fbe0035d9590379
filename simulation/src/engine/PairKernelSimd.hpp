// An explicit-SIMD pair kernel (AVX2, 4 doubles a register; AVX-512F, 8) for the laws with the tangential
// history spring of kSimdPairLaw: Hooke (PaperContact<HookeNormal, true>: LAMMPS pair gran/hooke/history, the
// law of bench/compare_lammps.sh), Hertz (PaperContact<HertzNormal, true>: gran/hertz/history) and Hertz-Mindlin
// from material constants without rolling (its lanes in PairKernelSimdHertz.hpp), chosen at run time: pair_forces_dispatch() runs the AVX-512F one where the CPU has
// AVX-512F, the AVX2 one where it has AVX2 (cpuid, once), and the scalar pair_forces (ForceKernels.hpp)
// otherwise, for every other law, and when the environment variable GRANFLOW_SCALAR_PAIRS is set;
// GRANFLOW_PAIRS_AVX2 keeps the AVX2 one on an AVX-512F CPU (both switches compare kernels in one binary). Only
// these functions are compiled for AVX2 / AVX-512F (`__attribute__((target(...)))`), so the build runs on any
// x86-64. The AVX-512F kernel (pair_forces_avx512, below) is the AVX2 one's steps 8 lanes wide, with k masks:
// the touching entries compacted by vcompress under the comparison's mask instead of the shuffle table.
//
// The same result, bit for bit, as pair_forces: per contact the same IEEE operations in the same order on
// each lane (no FMA: "avx2" does not enable it, so GCC cannot contract a * b + c; "avx512f" has FMA, so that function
// carries optimize("fp-contract=off"); no reassociation), the
// Coulomb cap as a masked select of the two values pair_forces would pick between, new contacts' slots handed
// out in entry order by a scalar pass, and the forces and torques added to i and j in entry order, scalar,
// so every sum is formed in the same order (test_pair_simd checks all bits against pair_forces). Per block of
// up to kBlock touching contacts:
//   A. the overlap test 4 entries at a time within a row (gathers of x, y, z, r of the partners), apart
//      entries marked kNoSlot by a masked store, the touching ones compacted (a shuffle from a table indexed
//      by the 4-bit mask, no branch) with del, |del|^2, r_i + r_j, r_i, r_j into the block's arrays;
//   S. the block's touching contacts in order: a new one takes the next slot of the pool with a zero spring
//      (or the pass stops there, as pair_forces does, KernelPass), each counted;
//   B. the law 4 contacts at a time (gathers of 1/m, v, w of i and j and of the spring), its outputs stored
//      (the paper's laws below, Hertz-Mindlin in simd_detail::SimdLanes);
//   C. the forces and torques added, contact by contact in entry order.
// A pass that stops in S (no slot left) evaluates and adds the contacts before the stop and returns there:
// the entries after it in the block that are apart were already marked kNoSlot, which pair_forces would do
// on its resumed pass anyway (a slot released early is freed by the host's compaction a pass sooner; the
// forces and springs do not depend on slot numbers). Units and formulas: ContactModel.hpp, ViscousDamping.hpp,
// TangentialHistory.hpp (m g, d, tau).
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <type_traits>

#include "ForceKernels.hpp"
#include "granflow/simulation/ContactLaw.hpp"
#include "granflow/simulation/contact/HertzMindlinMaterial.hpp"

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__)) && !defined(GRANFLOW_NO_CLONES)
#define GRANFLOW_PAIR_SIMD 1
#include <immintrin.h>
#endif

namespace granflow::simulation::engine {

// The laws the SIMD kernels evaluate, each with the history spring and Coulomb cap: the paper's Hooke and
// Hertz laws (ContactModel: the law's lanes below, Hertz's factor f under `if constexpr (Model::kScale)`),
// and Hertz-Mindlin from material constants without rolling (its lanes in PairKernelSimdHertz.hpp). The
// other instantiations of the contact table (no friction: no history; rolling resistance) run pair_forces.
template <class Model>
inline constexpr bool kSimdHertzMindlin = std::is_same_v<Model, HertzMindlinMaterialModel<true, false>>;
template <class Model>
inline constexpr bool kSimdPairLaw = std::is_same_v<Model, PaperContact<HookeNormal, true>> ||
                                     std::is_same_v<Model, PaperContact<HertzNormal, true>> ||
                                     kSimdHertzMindlin<Model>;

#ifdef GRANFLOW_PAIR_SIMD

namespace simd_detail {

// The lanes of a law that is not a ContactModel (kSimdHertzMindlin): avx2() and avx512() evaluate the
// block's contacts k to k + 3 (k + 7) as the kernels' step B does (PairKernelSimdHertz.hpp).
template <class Model>
struct SimdLanes;

// A ContactModel's parameters; a law without them (SimdLanes) gets the defaults, which its lanes do not read.
template <class Model>
const ContactParameters& law_parameters(const Model& model) {
  if constexpr (requires { model.p; }) {
    return model.p;
  } else {
    static const ContactParameters unused{};
    return unused;
  }
}

// Shuffle tables indexed by a 4-bit mask of touching lanes: the selected lanes moved to the front, in order.
// k32: bytes for _mm_shuffle_epi8 on 4 x 32-bit; k64: 32-bit lane indices for _mm256_permutevar8x32_epi32
// on 4 x 64-bit.
struct CompactTables {
  alignas(16) std::uint8_t k32[16][16];
  alignas(32) std::int32_t k64[16][8];
  constexpr CompactTables() : k32{}, k64{} {
    for (int m = 0; m < 16; ++m) {
      int out = 0;
      for (int q = 0; q < 4; ++q) {
        if (!(m >> q & 1)) continue;
        for (int b = 0; b < 4; ++b) k32[m][4 * out + b] = static_cast<std::uint8_t>(4 * q + b);
        k64[m][2 * out] = 2 * q, k64[m][2 * out + 1] = 2 * q + 1;
        ++out;
      }
      for (; out < 4; ++out) {  // the rest: anything (overwritten by the next group or never read)
        for (int b = 0; b < 4; ++b) k32[m][4 * out + b] = static_cast<std::uint8_t>(b);
        k64[m][2 * out] = 0, k64[m][2 * out + 1] = 1;
      }
    }
  }
};
inline constexpr CompactTables kCompact{};

#define GRANFLOW_SIMD_INLINE __attribute__((target("avx2"), always_inline)) inline
// The lanes of `a` selected by the table row `sh` stored from dst on (4 doubles written).
GRANFLOW_SIMD_INLINE void put(double* dst, __m256d a, __m256i sh) {
  _mm256_storeu_pd(dst, _mm256_castsi256_pd(_mm256_permutevar8x32_epi32(_mm256_castpd_si256(a), sh)));
}
// TangentialHistory's rescaled spring (cap / |F_t|) (s + g v_t) - g v_t where `rescale`, else s.
GRANFLOW_SIMD_INLINE __m256d capped_spring(__m256d s, __m256d vtr, __m256d g, __m256d ratio, __m256d rescale) {
  const __m256d gv = _mm256_mul_pd(g, vtr);
  return _mm256_blendv_pd(s, _mm256_sub_pd(_mm256_mul_pd(ratio, _mm256_add_pd(s, gv)), gv), rescale);
}
// The capped force: where `slide`, F_t (cap / |F_t|) with a nonzero spring (`nz`), 0 with a zero one.
GRANFLOW_SIMD_INLINE __m256d capped_force(__m256d f, __m256d ratio, __m256d nz, __m256d slide) {
  return _mm256_blendv_pd(f, _mm256_and_pd(nz, _mm256_mul_pd(f, ratio)), slide);
}
// a[idx] for 4 indices (32-bit, 64-bit); the masked form with every lane on (the unmasked intrinsic reads an
// undefined source register in GCC's header, which -Wmaybe-uninitialized reports).
GRANFLOW_SIMD_INLINE __m256d gather(const double* a, __m128i idx) {
  return _mm256_mask_i32gather_pd(_mm256_setzero_pd(), a, idx, _mm256_castsi256_pd(_mm256_set1_epi64x(-1)), 8);
}
GRANFLOW_SIMD_INLINE __m256d gather(const double* a, __m256i idx) {
  return _mm256_mask_i64gather_pd(_mm256_setzero_pd(), a, idx, _mm256_castsi256_pd(_mm256_set1_epi64x(-1)), 8);
}
#undef GRANFLOW_SIMD_INLINE

// The block of touching contacts a SIMD kernel works on (kPad entries): per contact its row, partner, entry,
// slot; del, |del|^2, r_i + r_j, r_i, r_j; and the law's outputs (force on i, torques r_i tor and r_j tor);
// with the kernels' scalar steps.
template <std::size_t kPad>
struct Block {
  alignas(64) std::uint32_t bi[kPad], bj[kPad], be[kPad], bs[kPad];
  alignas(64) double dx[kPad], dy[kPad], dz[kPad], rsq[kPad], rad[kPad], rib[kPad], rjb[kPad];
  alignas(64) double f0[kPad], f1[kPad], f2[kPad], ti0[kPad], ti1[kPad], ti2[kPad], tj0[kPad], tj1[kPad],
      tj2[kPad];

  // S: the slots of the first cnt contacts in entry order, a new one given the pool's next slot with a zero
  // spring, each counted in touching2; returns how many have a slot (< cnt with `stopped` where the pool has
  // no slot left, as pair_forces stops).
  std::size_t assign_slots(std::size_t cnt, const PairListView& l, std::size_t n, std::size_t ghost2,
                           std::size_t& touching2, bool& stopped) {
    for (std::size_t k = 0; k < cnt; ++k) {
      std::uint32_t slot = l.slot[be[k]];
      if (slot == kNoSlot) {
        if (*l.used == l.capacity) {
          stopped = true;
          return k;
        }
        slot = l.slot[be[k]] = (*l.used)++;
        double* s = l.shear + 3 * std::size_t{slot};
        s[0] = s[1] = s[2] = 0.0;
      }
      bs[k] = slot;
      touching2 += bj[k] < n ? 2 : ghost2;
    }
    return cnt;
  }
  // The `extra` entries after the first go: copies of contact 0 (the law's lanes past go, dropped).
  void pad(std::size_t go, std::size_t extra) {
    if (go == 0) return;
    for (std::size_t k = go; k < go + extra; ++k) {
      bi[k] = bi[0], bj[k] = bj[0], bs[k] = bs[0];
      dx[k] = dx[0], dy[k] = dy[0], dz[k] = dz[0], rsq[k] = rsq[0], rad[k] = rad[0];
      rib[k] = rib[0], rjb[k] = rjb[0];
    }
  }
  // Contact c by the scalar law (two centres at one point), its inputs formed as pair_forces forms them.
  template <class Model>
  void scalar_law(const Model& model, const ParticleView& v, const PairListView& l, double dt, bool update_history,
                  std::size_t c) {
    const std::uint32_t ii = bi[c], jj = bj[c];
    ContactInput in{};
    ContactOutput out{};
    in.hertz_scale = 1.0, in.dt = dt, in.update_history = update_history;
    if constexpr (Model::kScale) in.hertz_scale = hertz_scale_pair(rib[c], rjb[c]);
    if constexpr (Model::kReff) in.reff = rib[c] * rjb[c] / (rib[c] + rjb[c]);
    in.del[0] = dx[c], in.del[1] = dy[c], in.del[2] = dz[c], in.rsq = rsq[c], in.radsum = rad[c];
    in.meff = 1.0 / (v.inv_mass[ii] + v.inv_mass[jj]);
    in.vr[0] = v.vx[ii] - v.vx[jj], in.vr[1] = v.vy[ii] - v.vy[jj], in.vr[2] = v.vz[ii] - v.vz[jj];
    in.wsum[0] = rib[c] * v.wx[ii] + rjb[c] * v.wx[jj];
    in.wsum[1] = rib[c] * v.wy[ii] + rjb[c] * v.wy[jj];
    in.wsum[2] = rib[c] * v.wz[ii] + rjb[c] * v.wz[jj];
    double* s = l.shear + 3 * std::size_t{bs[c]};
    model.evaluate(in, s, out);
    f0[c] = out.force[0], f1[c] = out.force[1], f2[c] = out.force[2];
    // lever arms as pair_forces: r_i and r_j, shortened by arm_shift for a kReff law
    const double ai = Model::kReff ? rib[c] - out.arm_shift : rib[c];
    const double aj = Model::kReff ? rjb[c] - out.arm_shift : rjb[c];
    ti0[c] = ai * out.tor[0], ti1[c] = ai * out.tor[1], ti2[c] = ai * out.tor[2];
    tj0[c] = aj * out.tor[0], tj1[c] = aj * out.tor[1], tj2[c] = aj * out.tor[2];
  }
  // C: the first go contacts' forces and torques added to i and j, contact by contact in entry order.
  void add(const ParticleView& v, std::size_t go) const {
    double* __restrict FX = v.fx;
    double* __restrict FY = v.fy;
    double* __restrict FZ = v.fz;
    double* __restrict TX = v.tx;
    double* __restrict TY = v.ty;
    double* __restrict TZ = v.tz;
    for (std::size_t k = 0; k < go; ++k) {
      const std::uint32_t ii = bi[k], jj = bj[k];
      FX[ii] += f0[k], FY[ii] += f1[k], FZ[ii] += f2[k];
      FX[jj] -= f0[k], FY[jj] -= f1[k], FZ[jj] -= f2[k];
      TX[ii] -= ti0[k], TY[ii] -= ti1[k], TZ[ii] -= ti2[k];
      TX[jj] -= tj0[k], TY[jj] -= tj1[k], TZ[jj] -= tj2[k];
    }
  }
};

}  // namespace simd_detail

// pair_forces (ForceKernels.hpp) for a kSimdPairLaw model on the half list, 4 contacts a time; the same
// arguments, the same results bit for bit, the same stops.
template <class Model>
__attribute__((target("avx2"))) KernelPass pair_forces_avx2(const Model& model, const ParticleView& v,
                                                            const PairListView& l, double dt,
                                                            bool update_history, const KernelPass& from) {
  static_assert(kSimdPairLaw<Model>, "the SIMD kernels implement the laws of kSimdPairLaw only");
  constexpr std::size_t kBlock = 128;  // touching contacts a block (A fills it to kBlock - 3 at least)
  constexpr std::size_t kPad = kBlock + 4;
  const std::size_t n = v.nlocal;
  const std::size_t ghost2 = l.newton ? 2 : 1;
  const ContactParameters& p = simd_detail::law_parameters(model);
  const double* __restrict X = v.x;
  const double* __restrict Y = v.y;
  const double* __restrict Z = v.z;
  const double* __restrict R = v.radius;
  const double* __restrict IM = v.inv_mass;
  const std::uint32_t* __restrict OFF = l.offset;
  const std::uint32_t* __restrict J = l.j;
  std::uint32_t* __restrict SLOT = l.slot;
  double* __restrict SHEAR = l.shear;

  simd_detail::Block<kPad> blk;
  auto &bi = blk.bi, &bj = blk.bj, &be = blk.be;
  auto &dx = blk.dx, &dy = blk.dy, &dz = blk.dz, &rsq = blk.rsq, &rad = blk.rad, &rib = blk.rib, &rjb = blk.rjb;
  auto &f0 = blk.f0, &f1 = blk.f1, &f2 = blk.f2, &ti0 = blk.ti0, &ti1 = blk.ti1, &ti2 = blk.ti2;
  auto &tj0 = blk.tj0, &tj1 = blk.tj1, &tj2 = blk.tj2;
  const std::uint32_t* bs = blk.bs;

  using simd_detail::gather;
  const __m128i lane = _mm_setr_epi32(0, 1, 2, 3);
  const __m256i even = _mm256_setr_epi32(0, 2, 4, 6, 0, 2, 4, 6);
  const __m256d sign = _mm256_set1_pd(-0.0);
  const __m256d kn = _mm256_set1_pd(p.kn), kt = _mm256_set1_pd(p.kt), gn = _mm256_set1_pd(p.gamma_n);
  const __m256d gt = _mm256_set1_pd(p.gamma_t), mu = _mm256_set1_pd(p.mu), vdt = _mm256_set1_pd(dt);
  const __m256d one = _mm256_set1_pd(1.0), zero = _mm256_setzero_pd(), tiny = _mm256_set1_pd(1e-12);

  std::size_t touching2 = 0;
  std::size_t i = from.row;
  std::uint32_t e = from.row < n ? from.entry : 0;  // entries run on from row to row (e == OFF[i] at a start)
  while (i < n) {
    // A: fill the block.
    std::size_t cnt = 0;
    for (; i < n; ++i) {
      const std::uint32_t end = OFF[i + 1];
      if (e < end) {
        const __m256d xi = _mm256_set1_pd(X[i]), yi = _mm256_set1_pd(Y[i]), zi = _mm256_set1_pd(Z[i]);
        const __m256d ri = _mm256_set1_pd(R[i]);
        const __m128i iv = _mm_set1_epi32(static_cast<std::int32_t>(i));
        for (; e < end && cnt + 4 <= kBlock; e += 4) {
          const std::uint32_t rem = end - e;
          const __m128i valid = _mm_cmpgt_epi32(_mm_set1_epi32(static_cast<std::int32_t>(rem < 4 ? rem : 4)), lane);
          const __m128i jv = _mm_maskload_epi32(reinterpret_cast<const int*>(J + e), valid);  // 0 past the row
          const __m256d xj = gather(X, jv), yj = gather(Y, jv);
          const __m256d zj = gather(Z, jv), rj = gather(R, jv);
          const __m256d ddx = _mm256_sub_pd(xi, xj), ddy = _mm256_sub_pd(yi, yj), ddz = _mm256_sub_pd(zi, zj);
          const __m256d rr = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(ddx, ddx), _mm256_mul_pd(ddy, ddy)),
                                           _mm256_mul_pd(ddz, ddz));
          const __m256d rs = _mm256_add_pd(ri, rj);
          // touching: !(rsq >= radsum^2), as pair_forces tests apart
          const __m256d touch = _mm256_cmp_pd(rr, _mm256_mul_pd(rs, rs), _CMP_NGE_UQ);
          // the 4 comparison masks (64-bit lanes) as 32-bit lanes, restricted to the row's entries
          const __m128i tmask = _mm_and_si128(
              valid, _mm256_castsi256_si128(_mm256_permutevar8x32_epi32(_mm256_castpd_si256(touch), even)));
          _mm_maskstore_epi32(reinterpret_cast<int*>(SLOT + e), _mm_andnot_si128(tmask, valid),
                              _mm_set1_epi32(static_cast<std::int32_t>(kNoSlot)));
          const int m = _mm_movemask_ps(_mm_castsi128_ps(tmask));
          if (m == 0) continue;
          const __m128i sh32 = _mm_load_si128(reinterpret_cast<const __m128i*>(simd_detail::kCompact.k32[m]));
          const __m256i sh64 = _mm256_load_si256(reinterpret_cast<const __m256i*>(simd_detail::kCompact.k64[m]));
          const __m128i ev = _mm_add_epi32(_mm_set1_epi32(static_cast<std::int32_t>(e)), lane);
          _mm_storeu_si128(reinterpret_cast<__m128i*>(bi + cnt), iv);
          _mm_storeu_si128(reinterpret_cast<__m128i*>(bj + cnt), _mm_shuffle_epi8(jv, sh32));
          _mm_storeu_si128(reinterpret_cast<__m128i*>(be + cnt), _mm_shuffle_epi8(ev, sh32));
          using simd_detail::put;
          put(dx + cnt, ddx, sh64), put(dy + cnt, ddy, sh64), put(dz + cnt, ddz, sh64);
          put(rsq + cnt, rr, sh64), put(rad + cnt, rs, sh64), put(rjb + cnt, rj, sh64);
          _mm256_storeu_pd(rib + cnt, ri);
          cnt += static_cast<std::size_t>(__builtin_popcount(static_cast<unsigned>(m)));
        }
        if (e < end) break;  // the block is full: row i goes on in the next block
      }
      e = end;  // a group that ran past the row's end
    }
    // S: slots of new contacts, in entry order; a stop when the pool has none left.
    bool stopped = false;
    const std::size_t go = blk.assign_slots(cnt, l, n, ghost2, touching2, stopped);
    const std::uint32_t stop_row = stopped ? bi[go] : 0, stop_entry = stopped ? be[go] : 0;
    // B: the law, 4 contacts at a time; the lanes past `go` repeat contact 0 and are dropped.
    blk.pad(go, 3);
    for (std::size_t k = 0; k < go; k += 4) {
      if constexpr (kSimdHertzMindlin<Model>) {
        simd_detail::SimdLanes<Model>::avx2(model, v, l, dt, update_history, blk, k, go);
        continue;
      }
      const __m128i iv = _mm_loadu_si128(reinterpret_cast<const __m128i*>(bi + k));
      const __m128i jv = _mm_loadu_si128(reinterpret_cast<const __m128i*>(bj + k));
      const __m256i sv = _mm256_cvtepu32_epi64(_mm_loadu_si128(reinterpret_cast<const __m128i*>(bs + k)));
      const __m256i s3 = _mm256_add_epi64(_mm256_slli_epi64(sv, 1), sv);  // 3 slot
      const __m256d d0 = _mm256_load_pd(dx + k), d1 = _mm256_load_pd(dy + k), d2 = _mm256_load_pd(dz + k);
      const __m256d rr = _mm256_load_pd(rsq + k), rs = _mm256_load_pd(rad + k);
      const __m256d ri = _mm256_load_pd(rib + k), rj = _mm256_load_pd(rjb + k);
      // m_eff = 1 / (1/m_i + 1/m_j) (pair_forces)
      const __m256d meff =
          _mm256_div_pd(one, _mm256_add_pd(gather(IM, iv), gather(IM, jv)));
      const __m256d vr0 = _mm256_sub_pd(gather(v.vx, iv), gather(v.vx, jv));
      const __m256d vr1 = _mm256_sub_pd(gather(v.vy, iv), gather(v.vy, jv));
      const __m256d vr2 = _mm256_sub_pd(gather(v.vz, iv), gather(v.vz, jv));
      const __m256d ws0 = _mm256_add_pd(_mm256_mul_pd(ri, gather(v.wx, iv)),
                                        _mm256_mul_pd(rj, gather(v.wx, jv)));
      const __m256d ws1 = _mm256_add_pd(_mm256_mul_pd(ri, gather(v.wy, iv)),
                                        _mm256_mul_pd(rj, gather(v.wy, jv)));
      const __m256d ws2 = _mm256_add_pd(_mm256_mul_pd(ri, gather(v.wz, iv)),
                                        _mm256_mul_pd(rj, gather(v.wz, jv)));
      __m256d s0 = gather(SHEAR, s3), s1 = gather(SHEAR + 1, s3);
      __m256d s2 = gather(SHEAR + 2, s3);
      const std::size_t lanes = go - k < 4 ? go - k : 4;
      // ContactModel::evaluate: r, 1/r, 1/r^2, the overlap; two centres at one point go the scalar way below
      const __m256d r = _mm256_sqrt_pd(rr);
      const int coincident = _mm256_movemask_pd(_mm256_cmp_pd(r, _mm256_mul_pd(tiny, rs), _CMP_LT_OQ)) &
                             ((1 << lanes) - 1);
      const __m256d rinv = _mm256_div_pd(one, r), rsqinv = _mm256_div_pd(one, rr);
      const __m256d delta = _mm256_sub_pd(rs, r);
      // Hertz (HertzNormal::factor): f = sqrt(delta > 0 ? delta scale : 0), scale = R_eff / R_ref = 4 r_i r_j /
      // (r_i + r_j) (hertz_scale_pair; r_i + r_j is rs); Hooke: f = 1, left out
      [[maybe_unused]] __m256d hf = one;
      if constexpr (Model::kScale) {
        const __m256d scale = _mm256_div_pd(_mm256_mul_pd(_mm256_mul_pd(_mm256_set1_pd(4.0), ri), rj), rs);
        hf = _mm256_sqrt_pd(_mm256_and_pd(_mm256_cmp_pd(delta, zero, _CMP_GT_OQ), _mm256_mul_pd(delta, scale)));
      }
      // normal: vnnr = v_r . del, vn = del vnnr / r^2, damp = m_eff gamma_n vnnr / r^2,
      // ccel = k_n delta / r - damp (Hooke: f = 1), F_n = del ccel
      const __m256d vnnr =
          _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(vr0, d0), _mm256_mul_pd(vr1, d1)), _mm256_mul_pd(vr2, d2));
      const __m256d vn0 = _mm256_mul_pd(_mm256_mul_pd(d0, vnnr), rsqinv);
      const __m256d vn1 = _mm256_mul_pd(_mm256_mul_pd(d1, vnnr), rsqinv);
      const __m256d vn2 = _mm256_mul_pd(_mm256_mul_pd(d2, vnnr), rsqinv);
      const __m256d damp = _mm256_mul_pd(_mm256_mul_pd(_mm256_mul_pd(meff, gn), vnnr), rsqinv);
      __m256d ccel = _mm256_sub_pd(_mm256_mul_pd(_mm256_mul_pd(kn, delta), rinv), damp);
      if constexpr (Model::kScale) ccel = _mm256_mul_pd(hf, ccel);  // f (k_n delta / r - damp)
      // TangentialHistory::apply: v_t at the contact point, the spring's increment and rotation
      const __m256d wr0 = _mm256_mul_pd(ws0, rinv), wr1 = _mm256_mul_pd(ws1, rinv), wr2 = _mm256_mul_pd(ws2, rinv);
      const __m256d vtr0 = _mm256_sub_pd(_mm256_sub_pd(vr0, vn0),
                                         _mm256_sub_pd(_mm256_mul_pd(d2, wr1), _mm256_mul_pd(d1, wr2)));
      const __m256d vtr1 = _mm256_sub_pd(_mm256_sub_pd(vr1, vn1),
                                         _mm256_sub_pd(_mm256_mul_pd(d0, wr2), _mm256_mul_pd(d2, wr0)));
      const __m256d vtr2 = _mm256_sub_pd(_mm256_sub_pd(vr2, vn2),
                                         _mm256_sub_pd(_mm256_mul_pd(d1, wr0), _mm256_mul_pd(d0, wr1)));
      if (update_history) {
        s0 = _mm256_add_pd(s0, _mm256_mul_pd(vtr0, vdt));
        s1 = _mm256_add_pd(s1, _mm256_mul_pd(vtr1, vdt));
        s2 = _mm256_add_pd(s2, _mm256_mul_pd(vtr2, vdt));
      }
      const __m256d shrmag2 =
          _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(s0, s0), _mm256_mul_pd(s1, s1)), _mm256_mul_pd(s2, s2));
      if (update_history) {
        const __m256d rsht = _mm256_mul_pd(
            _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(s0, d0), _mm256_mul_pd(s1, d1)), _mm256_mul_pd(s2, d2)),
            rsqinv);
        s0 = _mm256_sub_pd(s0, _mm256_mul_pd(rsht, d0));
        s1 = _mm256_sub_pd(s1, _mm256_mul_pd(rsht, d1));
        s2 = _mm256_sub_pd(s2, _mm256_mul_pd(rsht, d2));
      }
      // F_t = -(k_t s + m_eff gamma_t v_t) (f = 1: -f x is -x exactly), capped at mu |F_n|
      const __m256d mgt = _mm256_mul_pd(meff, gt);
      __m256d fs0 = _mm256_xor_pd(sign, _mm256_add_pd(_mm256_mul_pd(kt, s0), _mm256_mul_pd(mgt, vtr0)));
      __m256d fs1 = _mm256_xor_pd(sign, _mm256_add_pd(_mm256_mul_pd(kt, s1), _mm256_mul_pd(mgt, vtr1)));
      __m256d fs2 = _mm256_xor_pd(sign, _mm256_add_pd(_mm256_mul_pd(kt, s2), _mm256_mul_pd(mgt, vtr2)));
      if constexpr (Model::kScale) {  // Hertz: (-f) (k_t s + m_eff gamma_t v_t), -f x being -(f x) exactly
        fs0 = _mm256_mul_pd(hf, fs0), fs1 = _mm256_mul_pd(hf, fs1), fs2 = _mm256_mul_pd(hf, fs2);
      }
      const __m256d fsq =
          _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(fs0, fs0), _mm256_mul_pd(fs1, fs1)), _mm256_mul_pd(fs2, fs2));
      const __m256d fncap = _mm256_mul_pd(mu, _mm256_andnot_pd(sign, _mm256_mul_pd(ccel, r)));
      const __m256d slide = _mm256_cmp_pd(fsq, _mm256_mul_pd(fncap, fncap), _CMP_GT_OQ);
      if (_mm256_movemask_pd(slide) != 0) {
        // sliding: s = (cap/|F_t|)(s + g v_t) - g v_t with g = m_eff gamma_t / k_t, F_t scaled to the cap;
        // a zero spring (shrmag2 == 0): F_t = 0
        const __m256d ratio = _mm256_div_pd(fncap, _mm256_sqrt_pd(fsq));
        const __m256d g = _mm256_div_pd(mgt, kt);
        const __m256d nz = _mm256_cmp_pd(shrmag2, zero, _CMP_NEQ_UQ);
        const __m256d rescale = _mm256_and_pd(slide, nz);
        using simd_detail::capped_force;
        using simd_detail::capped_spring;
        s0 = capped_spring(s0, vtr0, g, ratio, rescale), s1 = capped_spring(s1, vtr1, g, ratio, rescale);
        s2 = capped_spring(s2, vtr2, g, ratio, rescale);
        fs0 = capped_force(fs0, ratio, nz, slide), fs1 = capped_force(fs1, ratio, nz, slide);
        fs2 = capped_force(fs2, ratio, nz, slide);
      }
      // outputs: F = F_n + F_t on i; tor = (del x F_t) / r, the torques -r_i tor on i and -r_j tor on j
      _mm256_store_pd(f0 + k, _mm256_add_pd(_mm256_mul_pd(d0, ccel), fs0));
      _mm256_store_pd(f1 + k, _mm256_add_pd(_mm256_mul_pd(d1, ccel), fs1));
      _mm256_store_pd(f2 + k, _mm256_add_pd(_mm256_mul_pd(d2, ccel), fs2));
      const __m256d tor0 = _mm256_mul_pd(rinv, _mm256_sub_pd(_mm256_mul_pd(d1, fs2), _mm256_mul_pd(d2, fs1)));
      const __m256d tor1 = _mm256_mul_pd(rinv, _mm256_sub_pd(_mm256_mul_pd(d2, fs0), _mm256_mul_pd(d0, fs2)));
      const __m256d tor2 = _mm256_mul_pd(rinv, _mm256_sub_pd(_mm256_mul_pd(d0, fs1), _mm256_mul_pd(d1, fs0)));
      _mm256_store_pd(ti0 + k, _mm256_mul_pd(ri, tor0)), _mm256_store_pd(tj0 + k, _mm256_mul_pd(rj, tor0));
      _mm256_store_pd(ti1 + k, _mm256_mul_pd(ri, tor1)), _mm256_store_pd(tj1 + k, _mm256_mul_pd(rj, tor1));
      _mm256_store_pd(ti2 + k, _mm256_mul_pd(ri, tor2)), _mm256_store_pd(tj2 + k, _mm256_mul_pd(rj, tor2));
      alignas(32) double sp[3][4];
      _mm256_store_pd(sp[0], s0), _mm256_store_pd(sp[1], s1), _mm256_store_pd(sp[2], s2);
      for (std::size_t q = 0; q < lanes; ++q) {
        double* s = SHEAR + 3 * std::size_t{bs[k + q]};
        s[0] = sp[0][q], s[1] = sp[1][q], s[2] = sp[2][q];
      }
      for (int q = 0; coincident >> q; ++q)  // rare: the scalar law
        if (coincident >> q & 1) blk.scalar_law(model, v, l, dt, update_history, k + static_cast<std::size_t>(q));
    }
    // C: the sums, in entry order (pair_forces's order for every particle).
    blk.add(v, go);
    if (stopped) {
      KernelPass stop;
      stop.touching2 = touching2, stop.row = stop_row, stop.entry = stop_entry;
      return stop;
    }
  }
  KernelPass done;
  done.touching2 = touching2, done.row = n;
  return done;
}

// GCC 12's avx512fintrin.h fills the unused source of many unmasked intrinsics (sqrt, andnot, the 256-bit
// halves) with an undefined register, which -Wmaybe-uninitialized reports where they are inlined.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
namespace simd_detail {
#define GRANFLOW_SIMD512_INLINE __attribute__((target("avx512f"), always_inline)) inline
// The AVX-512F forms of the helpers above (8 doubles; masks in k registers). Sign flips and |x| as integer
// bit operations (the _pd forms of xor / andnot need AVX-512DQ).
GRANFLOW_SIMD512_INLINE __m512d neg512(__m512d a) {
  return _mm512_castsi512_pd(_mm512_xor_epi64(_mm512_castpd_si512(a), _mm512_set1_epi64(INT64_MIN)));
}
GRANFLOW_SIMD512_INLINE __m512d abs512(__m512d a) {
  return _mm512_castsi512_pd(_mm512_andnot_epi64(_mm512_set1_epi64(INT64_MIN), _mm512_castpd_si512(a)));
}
GRANFLOW_SIMD512_INLINE __m512d capped_spring512(__m512d s, __m512d vtr, __m512d g, __m512d ratio,
                                                 __mmask8 rescale) {
  const __m512d gv = _mm512_mul_pd(g, vtr);
  return _mm512_mask_blend_pd(rescale, s, _mm512_sub_pd(_mm512_mul_pd(ratio, _mm512_add_pd(s, gv)), gv));
}
GRANFLOW_SIMD512_INLINE __m512d capped_force512(__m512d f, __m512d ratio, __mmask8 nz, __mmask8 slide) {
  return _mm512_mask_blend_pd(slide, f, _mm512_maskz_mul_pd(nz, f, ratio));
}
// The lanes of `a` selected by `m` stored from dst on, in order (8 doubles written: a compress in a
// register and a full store, not the memory form of vcompress, which is slow on AMD Zen 4).
GRANFLOW_SIMD512_INLINE void put512(double* dst, __m512d a, __mmask8 m) {
  _mm512_storeu_pd(dst, _mm512_maskz_compress_pd(m, a));
}
// a[idx] for 8 32-bit indices, 8 64-bit ones; the masked forms with every lane on (as gather above)
GRANFLOW_SIMD512_INLINE __m512d g32(const double* a, __m256i idx) {
  return _mm512_mask_i32gather_pd(_mm512_setzero_pd(), 0xff, idx, a, 8);
}
GRANFLOW_SIMD512_INLINE __m512d g64(const double* a, __m512i idx) {
  return _mm512_mask_i64gather_pd(_mm512_setzero_pd(), 0xff, idx, a, 8);
}
#undef GRANFLOW_SIMD512_INLINE
}  // namespace simd_detail

// pair_forces_avx2 with AVX-512F: 8 contacts a register, the touching entries compacted by vcompress under the
// comparison's mask (no table), the partial group at a row's end by masked loads and gathers. The same
// operations per lane as pair_forces_avx2 and pair_forces (AVX-512F has FMA instructions, so contraction is
// switched off for this function: fp-contract=off), hence the same bits (test_pair_simd).
template <class Model>
__attribute__((target("avx512f"), optimize("fp-contract=off"))) KernelPass pair_forces_avx512(
    const Model& model, const ParticleView& v, const PairListView& l, double dt, bool update_history,
    const KernelPass& from) {
  static_assert(kSimdPairLaw<Model>, "the SIMD kernels implement the laws of kSimdPairLaw only");
  constexpr std::size_t kBlock = 256;  // touching contacts a block (A fills it to kBlock - 7 at least)
  constexpr std::size_t kPad = kBlock + 8;
  const std::size_t n = v.nlocal;
  const std::size_t ghost2 = l.newton ? 2 : 1;
  const ContactParameters& p = simd_detail::law_parameters(model);
  const double* __restrict X = v.x;
  const double* __restrict Y = v.y;
  const double* __restrict Z = v.z;
  const double* __restrict R = v.radius;
  const double* __restrict IM = v.inv_mass;
  const std::uint32_t* __restrict OFF = l.offset;
  const std::uint32_t* __restrict J = l.j;
  std::uint32_t* __restrict SLOT = l.slot;
  double* __restrict SHEAR = l.shear;

  simd_detail::Block<kPad> blk;
  auto &bi = blk.bi, &bj = blk.bj, &be = blk.be;
  auto &dx = blk.dx, &dy = blk.dy, &dz = blk.dz, &rsq = blk.rsq, &rad = blk.rad, &rib = blk.rib, &rjb = blk.rjb;
  auto &f0 = blk.f0, &f1 = blk.f1, &f2 = blk.f2, &ti0 = blk.ti0, &ti1 = blk.ti1, &ti2 = blk.ti2;
  auto &tj0 = blk.tj0, &tj1 = blk.tj1, &tj2 = blk.tj2;
  const std::uint32_t* bs = blk.bs;

  using simd_detail::abs512;
  using simd_detail::neg512;
  const __m512i lane = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 0, 0, 0, 0, 0, 0, 0, 0);
  const __m512d kn = _mm512_set1_pd(p.kn), kt = _mm512_set1_pd(p.kt), gn = _mm512_set1_pd(p.gamma_n);
  const __m512d gt = _mm512_set1_pd(p.gamma_t), mu = _mm512_set1_pd(p.mu), vdt = _mm512_set1_pd(dt);
  const __m512d one = _mm512_set1_pd(1.0), zero = _mm512_setzero_pd(), tiny = _mm512_set1_pd(1e-12);
  using simd_detail::g32;
  using simd_detail::g64;

  std::size_t touching2 = 0;
  std::size_t i = from.row;
  std::uint32_t e = from.row < n ? from.entry : 0;
  while (i < n) {
    // A: fill the block, 8 entries at a time.
    std::size_t cnt = 0;
    for (; i < n; ++i) {
      const std::uint32_t end = OFF[i + 1];
      if (e < end) {
        const __m512d xi = _mm512_set1_pd(X[i]), yi = _mm512_set1_pd(Y[i]), zi = _mm512_set1_pd(Z[i]);
        const __m512d ri = _mm512_set1_pd(R[i]);
        const __m256i iv = _mm256_set1_epi32(static_cast<std::int32_t>(i));
        for (; e < end && cnt + 8 <= kBlock; e += 8) {
          const std::uint32_t rem = end - e;
          const __mmask8 valid = static_cast<__mmask8>(rem < 8 ? (1u << rem) - 1u : 0xffu);
          const __m256i jv =
              _mm512_castsi512_si256(_mm512_maskz_loadu_epi32(valid, J + e));  // 0 past the row
          const __m512d xj = _mm512_mask_i32gather_pd(zero, valid, jv, X, 8);
          const __m512d yj = _mm512_mask_i32gather_pd(zero, valid, jv, Y, 8);
          const __m512d zj = _mm512_mask_i32gather_pd(zero, valid, jv, Z, 8);
          const __m512d rj = _mm512_mask_i32gather_pd(zero, valid, jv, R, 8);
          const __m512d ddx = _mm512_sub_pd(xi, xj), ddy = _mm512_sub_pd(yi, yj), ddz = _mm512_sub_pd(zi, zj);
          const __m512d rr = _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(ddx, ddx), _mm512_mul_pd(ddy, ddy)),
                                           _mm512_mul_pd(ddz, ddz));
          const __m512d rs = _mm512_add_pd(ri, rj);
          // touching: !(rsq >= radsum^2), as pair_forces tests apart, restricted to the row's entries
          const __mmask8 m = _mm512_mask_cmp_pd_mask(valid, rr, _mm512_mul_pd(rs, rs), _CMP_NGE_UQ);
          _mm512_mask_storeu_epi32(SLOT + e, static_cast<__mmask16>(valid & ~m),
                                   _mm512_set1_epi32(static_cast<std::int32_t>(kNoSlot)));
          if (m == 0) continue;
          const __m512i ev = _mm512_add_epi32(_mm512_set1_epi32(static_cast<std::int32_t>(e)), lane);
          _mm256_storeu_si256(reinterpret_cast<__m256i*>(bi + cnt), iv);
          _mm256_storeu_si256(reinterpret_cast<__m256i*>(bj + cnt),
                              _mm512_castsi512_si256(_mm512_maskz_compress_epi32(m, _mm512_zextsi256_si512(jv))));
          _mm256_storeu_si256(reinterpret_cast<__m256i*>(be + cnt),
                              _mm512_castsi512_si256(_mm512_maskz_compress_epi32(m, ev)));
          using simd_detail::put512;
          put512(dx + cnt, ddx, m), put512(dy + cnt, ddy, m), put512(dz + cnt, ddz, m);
          put512(rsq + cnt, rr, m), put512(rad + cnt, rs, m), put512(rjb + cnt, rj, m);
          _mm512_storeu_pd(rib + cnt, ri);
          cnt += static_cast<std::size_t>(__builtin_popcount(static_cast<unsigned>(m)));
        }
        if (e < end) break;  // the block is full: row i goes on in the next block
      }
      e = end;
    }
    // S: slots of new contacts, in entry order; a stop when the pool has none left.
    bool stopped = false;
    const std::size_t go = blk.assign_slots(cnt, l, n, ghost2, touching2, stopped);
    const std::uint32_t stop_row = stopped ? bi[go] : 0, stop_entry = stopped ? be[go] : 0;
    // B: the law, 8 contacts at a time; the lanes past `go` repeat contact 0 and are dropped.
    blk.pad(go, 7);
    for (std::size_t k = 0; k < go; k += 8) {
      if constexpr (kSimdHertzMindlin<Model>) {
        simd_detail::SimdLanes<Model>::avx512(model, v, l, dt, update_history, blk, k, go);
        continue;
      }
      const __m256i iv = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(bi + k));
      const __m256i jv = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(bj + k));
      const __m512i sv =
          _mm512_maskz_cvtepu32_epi64(0xff, _mm256_loadu_si256(reinterpret_cast<const __m256i*>(bs + k)));
      const __m512i s3 = _mm512_add_epi64(_mm512_add_epi64(sv, sv), sv);  // 3 slot
      const __m512d d0 = _mm512_load_pd(dx + k), d1 = _mm512_load_pd(dy + k), d2 = _mm512_load_pd(dz + k);
      const __m512d rr = _mm512_load_pd(rsq + k), rs = _mm512_load_pd(rad + k);
      const __m512d ri = _mm512_load_pd(rib + k), rj = _mm512_load_pd(rjb + k);
      const __m512d meff = _mm512_div_pd(one, _mm512_add_pd(g32(IM, iv), g32(IM, jv)));
      const __m512d vr0 = _mm512_sub_pd(g32(v.vx, iv), g32(v.vx, jv));
      const __m512d vr1 = _mm512_sub_pd(g32(v.vy, iv), g32(v.vy, jv));
      const __m512d vr2 = _mm512_sub_pd(g32(v.vz, iv), g32(v.vz, jv));
      const __m512d ws0 = _mm512_add_pd(_mm512_mul_pd(ri, g32(v.wx, iv)), _mm512_mul_pd(rj, g32(v.wx, jv)));
      const __m512d ws1 = _mm512_add_pd(_mm512_mul_pd(ri, g32(v.wy, iv)), _mm512_mul_pd(rj, g32(v.wy, jv)));
      const __m512d ws2 = _mm512_add_pd(_mm512_mul_pd(ri, g32(v.wz, iv)), _mm512_mul_pd(rj, g32(v.wz, jv)));
      __m512d s0 = g64(SHEAR, s3), s1 = g64(SHEAR + 1, s3);
      __m512d s2 = g64(SHEAR + 2, s3);
      const std::size_t lanes = go - k < 8 ? go - k : 8;
      const __m512d r = _mm512_sqrt_pd(rr);
      const unsigned coincident =
          static_cast<unsigned>(_mm512_cmp_pd_mask(r, _mm512_mul_pd(tiny, rs), _CMP_LT_OQ)) & ((1u << lanes) - 1u);
      const __m512d rinv = _mm512_div_pd(one, r), rsqinv = _mm512_div_pd(one, rr);
      const __m512d delta = _mm512_sub_pd(rs, r);
      [[maybe_unused]] __m512d hf = one;  // Hertz's f, as in pair_forces_avx2
      if constexpr (Model::kScale) {
        const __m512d scale = _mm512_div_pd(_mm512_mul_pd(_mm512_mul_pd(_mm512_set1_pd(4.0), ri), rj), rs);
        hf = _mm512_sqrt_pd(_mm512_maskz_mul_pd(_mm512_cmp_pd_mask(delta, zero, _CMP_GT_OQ), delta, scale));
      }
      const __m512d vnnr =
          _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(vr0, d0), _mm512_mul_pd(vr1, d1)), _mm512_mul_pd(vr2, d2));
      const __m512d vn0 = _mm512_mul_pd(_mm512_mul_pd(d0, vnnr), rsqinv);
      const __m512d vn1 = _mm512_mul_pd(_mm512_mul_pd(d1, vnnr), rsqinv);
      const __m512d vn2 = _mm512_mul_pd(_mm512_mul_pd(d2, vnnr), rsqinv);
      const __m512d damp = _mm512_mul_pd(_mm512_mul_pd(_mm512_mul_pd(meff, gn), vnnr), rsqinv);
      __m512d ccel = _mm512_sub_pd(_mm512_mul_pd(_mm512_mul_pd(kn, delta), rinv), damp);
      if constexpr (Model::kScale) ccel = _mm512_mul_pd(hf, ccel);
      const __m512d wr0 = _mm512_mul_pd(ws0, rinv), wr1 = _mm512_mul_pd(ws1, rinv), wr2 = _mm512_mul_pd(ws2, rinv);
      const __m512d vtr0 = _mm512_sub_pd(_mm512_sub_pd(vr0, vn0),
                                         _mm512_sub_pd(_mm512_mul_pd(d2, wr1), _mm512_mul_pd(d1, wr2)));
      const __m512d vtr1 = _mm512_sub_pd(_mm512_sub_pd(vr1, vn1),
                                         _mm512_sub_pd(_mm512_mul_pd(d0, wr2), _mm512_mul_pd(d2, wr0)));
      const __m512d vtr2 = _mm512_sub_pd(_mm512_sub_pd(vr2, vn2),
                                         _mm512_sub_pd(_mm512_mul_pd(d1, wr0), _mm512_mul_pd(d0, wr1)));
      if (update_history) {
        s0 = _mm512_add_pd(s0, _mm512_mul_pd(vtr0, vdt));
        s1 = _mm512_add_pd(s1, _mm512_mul_pd(vtr1, vdt));
        s2 = _mm512_add_pd(s2, _mm512_mul_pd(vtr2, vdt));
      }
      const __m512d shrmag2 =
          _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(s0, s0), _mm512_mul_pd(s1, s1)), _mm512_mul_pd(s2, s2));
      if (update_history) {
        const __m512d rsht = _mm512_mul_pd(
            _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(s0, d0), _mm512_mul_pd(s1, d1)), _mm512_mul_pd(s2, d2)),
            rsqinv);
        s0 = _mm512_sub_pd(s0, _mm512_mul_pd(rsht, d0));
        s1 = _mm512_sub_pd(s1, _mm512_mul_pd(rsht, d1));
        s2 = _mm512_sub_pd(s2, _mm512_mul_pd(rsht, d2));
      }
      const __m512d mgt = _mm512_mul_pd(meff, gt);
      __m512d fs0 = neg512(_mm512_add_pd(_mm512_mul_pd(kt, s0), _mm512_mul_pd(mgt, vtr0)));
      __m512d fs1 = neg512(_mm512_add_pd(_mm512_mul_pd(kt, s1), _mm512_mul_pd(mgt, vtr1)));
      __m512d fs2 = neg512(_mm512_add_pd(_mm512_mul_pd(kt, s2), _mm512_mul_pd(mgt, vtr2)));
      if constexpr (Model::kScale) {
        fs0 = _mm512_mul_pd(hf, fs0), fs1 = _mm512_mul_pd(hf, fs1), fs2 = _mm512_mul_pd(hf, fs2);
      }
      const __m512d fsq =
          _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(fs0, fs0), _mm512_mul_pd(fs1, fs1)), _mm512_mul_pd(fs2, fs2));
      const __m512d fncap = _mm512_mul_pd(mu, abs512(_mm512_mul_pd(ccel, r)));
      const __mmask8 slide = _mm512_cmp_pd_mask(fsq, _mm512_mul_pd(fncap, fncap), _CMP_GT_OQ);
      if (slide != 0) {
        const __m512d ratio = _mm512_div_pd(fncap, _mm512_sqrt_pd(fsq));
        const __m512d g = _mm512_div_pd(mgt, kt);
        const __mmask8 nz = _mm512_cmp_pd_mask(shrmag2, zero, _CMP_NEQ_UQ);
        const __mmask8 rescale = slide & nz;
        using simd_detail::capped_force512;
        using simd_detail::capped_spring512;
        s0 = capped_spring512(s0, vtr0, g, ratio, rescale), s1 = capped_spring512(s1, vtr1, g, ratio, rescale);
        s2 = capped_spring512(s2, vtr2, g, ratio, rescale);
        fs0 = capped_force512(fs0, ratio, nz, slide), fs1 = capped_force512(fs1, ratio, nz, slide);
        fs2 = capped_force512(fs2, ratio, nz, slide);
      }
      _mm512_store_pd(f0 + k, _mm512_add_pd(_mm512_mul_pd(d0, ccel), fs0));
      _mm512_store_pd(f1 + k, _mm512_add_pd(_mm512_mul_pd(d1, ccel), fs1));
      _mm512_store_pd(f2 + k, _mm512_add_pd(_mm512_mul_pd(d2, ccel), fs2));
      const __m512d tor0 = _mm512_mul_pd(rinv, _mm512_sub_pd(_mm512_mul_pd(d1, fs2), _mm512_mul_pd(d2, fs1)));
      const __m512d tor1 = _mm512_mul_pd(rinv, _mm512_sub_pd(_mm512_mul_pd(d2, fs0), _mm512_mul_pd(d0, fs2)));
      const __m512d tor2 = _mm512_mul_pd(rinv, _mm512_sub_pd(_mm512_mul_pd(d0, fs1), _mm512_mul_pd(d1, fs0)));
      _mm512_store_pd(ti0 + k, _mm512_mul_pd(ri, tor0)), _mm512_store_pd(tj0 + k, _mm512_mul_pd(rj, tor0));
      _mm512_store_pd(ti1 + k, _mm512_mul_pd(ri, tor1)), _mm512_store_pd(tj1 + k, _mm512_mul_pd(rj, tor1));
      _mm512_store_pd(ti2 + k, _mm512_mul_pd(ri, tor2)), _mm512_store_pd(tj2 + k, _mm512_mul_pd(rj, tor2));
      alignas(64) double sp[3][8];
      _mm512_store_pd(sp[0], s0), _mm512_store_pd(sp[1], s1), _mm512_store_pd(sp[2], s2);
      for (std::size_t q = 0; q < lanes; ++q) {
        double* s = SHEAR + 3 * std::size_t{bs[k + q]};
        s[0] = sp[0][q], s[1] = sp[1][q], s[2] = sp[2][q];
      }
      for (int q = 0; coincident >> q; ++q)  // rare: the scalar law
        if (coincident >> q & 1) blk.scalar_law(model, v, l, dt, update_history, k + static_cast<std::size_t>(q));
    }
    // C: the sums, in entry order (pair_forces's order for every particle).
    blk.add(v, go);
    if (stopped) {
      KernelPass stop;
      stop.touching2 = touching2, stop.row = stop_row, stop.entry = stop_entry;
      return stop;
    }
  }
  KernelPass done;
  done.touching2 = touching2, done.row = n;
  return done;
}

#pragma GCC diagnostic pop

// The SIMD kernel pair_forces_dispatch uses: 0 the scalar pair_forces, 2 pair_forces_avx2, 5
// pair_forces_avx512. By the CPU (cpuid, asked once): AVX-512F -> 5, AVX2 -> 2, else 0;
// GRANFLOW_SCALAR_PAIRS set -> 0, GRANFLOW_PAIRS_AVX2 set -> at most 2.
inline int pair_simd_level() {
  static const int level = [] {
    if (std::getenv("GRANFLOW_SCALAR_PAIRS") != nullptr || !__builtin_cpu_supports("avx2")) return 0;
    if (std::getenv("GRANFLOW_PAIRS_AVX2") != nullptr || !__builtin_cpu_supports("avx512f")) return 2;
    return 5;
  }();
  return level;
}

// Whether pair_forces_dispatch uses a SIMD kernel.
inline bool pair_simd_enabled() {
  return pair_simd_level() > 0;
}

#else

inline int pair_simd_level() {
  return 0;
}
inline bool pair_simd_enabled() {
  return false;
}

#endif  // GRANFLOW_PAIR_SIMD

// The half list's pair kernel for the run: the SIMD one for its laws where the CPU has it, else pair_forces.
template <class Model>
KernelPass pair_forces_dispatch(const Model& model, const ParticleView& v, const PairListView& l, double dt,
                                bool update_history, const KernelPass& from) {
#ifdef GRANFLOW_PAIR_SIMD
  if constexpr (kSimdPairLaw<Model>) {
    const int level = pair_simd_level();
    if (level == 5) return pair_forces_avx512(model, v, l, dt, update_history, from);
    if (level == 2) return pair_forces_avx2(model, v, l, dt, update_history, from);
  }
#endif
  return pair_forces(model, v, l, dt, update_history, from);
}

}  // namespace granflow::simulation::engine

#include "PairKernelSimdHertz.hpp"  // SimdLanes of Hertz-Mindlin, which the kernels above instantiate
