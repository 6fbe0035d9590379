// The SIMD lanes of Hertz-Mindlin from material constants with the tangential history and Coulomb cap, no
// rolling (HertzMindlinMaterialModel<true, false>, contact/HertzMindlinMaterial.hpp: LAMMPS pair granular
// hertz/material + damping tsuji + tangential mindlin): step B of pair_forces_avx2 and pair_forces_avx512
// (PairKernelSimd.hpp), which run steps A (overlap test, compaction), S (slots) and C (the sums in entry
// order) for this law as for the paper's laws, through simd_detail::Block. The paper's Hertz law
// (PaperContact<HertzNormal, true>) needs no lanes of its own: it is the Hooke lanes times f
// (PairKernelSimd.hpp, `if constexpr (Model::kScale)`).
//
// The same bits as pair_forces (ForceKernels.hpp) with evaluate_hertz_mindlin: per contact the same IEEE
// operations in the same order on each lane (no FMA: "avx2" enables none, the AVX-512F function has
// fp-contract=off; sqrt and division correctly rounded in both), the evaluator's branches as masked selects
// of the two values it picks between: (a) the spring's projection into the tangent plane where |s.n| k_t >
// 1e-10 mu |F_n|, with its rescale to the former length (0 where the projected spring is 0), (d) the cap
// where |F_t| > mu |F_n| (the spring reset where |s| != 0, else F_t = 0); two centres at one point go the
// scalar way (Block::scalar_law). Per contact, with n = del / r, delta = r_i + r_j - r, R = r_i r_j /
// (r_i + r_j), a = sqrt(delta R) (units: HertzMindlinMaterial.hpp, lengths in d, forces in m g):
//   k_n = (4/3 E*) a, F_ne = (4/3 E*) delta a, eta_n = alpha sqrt(m_eff k_n), F_n = F_ne - eta_n v_n,
//   k_t = 8 G* a, eta_t = x_gt eta_n, F_t = -k_t xi - eta_t v_t, |F_t| <= mu |F_n|,
// force on i n F_n + F_t, torques -(r_i - delta/2) (n x F_t) on i and -(r_j - delta/2) (n x F_t) on j.
#pragma once

#include <cstddef>
#include <cstdint>

#include "PairKernelSimd.hpp"
#include "granflow/simulation/contact/HertzMindlinMaterial.hpp"

#ifdef GRANFLOW_PAIR_SIMD

namespace granflow::simulation::engine::simd_detail {

#define GRANFLOW_SIMD_INLINE __attribute__((target("avx2"), always_inline)) inline
// (a0 b0 + a1 b1) + a2 b2, the scalar code's order
GRANFLOW_SIMD_INLINE __m256d dot3(__m256d a0, __m256d a1, __m256d a2, __m256d b0, __m256d b1, __m256d b2) {
  return _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(a0, b0), _mm256_mul_pd(a1, b1)), _mm256_mul_pd(a2, b2));
}
// (d)'s spring: (-1 / k_t) ((mu |F_n|) F_t / |F_t| + eta_t v_t), one component (minv = -1 / k_t)
GRANFLOW_SIMD_INLINE __m256d reset_spring(__m256d minv, __m256d fscrit, __m256d f, __m256d fsmag, __m256d eta_t,
                                          __m256d vtr) {
  return _mm256_mul_pd(minv, _mm256_add_pd(_mm256_div_pd(_mm256_mul_pd(fscrit, f), fsmag), _mm256_mul_pd(eta_t, vtr)));
}
#undef GRANFLOW_SIMD_INLINE
#define GRANFLOW_SIMD512_INLINE __attribute__((target("avx512f"), always_inline)) inline
GRANFLOW_SIMD512_INLINE __m512d dot3(__m512d a0, __m512d a1, __m512d a2, __m512d b0, __m512d b1, __m512d b2) {
  return _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(a0, b0), _mm512_mul_pd(a1, b1)), _mm512_mul_pd(a2, b2));
}
GRANFLOW_SIMD512_INLINE __m512d reset_spring(__m512d minv, __m512d fscrit, __m512d f, __m512d fsmag, __m512d eta_t,
                                             __m512d vtr) {
  return _mm512_mul_pd(minv, _mm512_add_pd(_mm512_div_pd(_mm512_mul_pd(fscrit, f), fsmag), _mm512_mul_pd(eta_t, vtr)));
}
#undef GRANFLOW_SIMD512_INLINE

// GCC 12's avx512fintrin.h: see PairKernelSimd.hpp (undefined source registers of unmasked intrinsics).
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"

template <>
struct SimdLanes<HertzMindlinMaterialModel<true, false>> {
  using Model = HertzMindlinMaterialModel<true, false>;

  // Contacts k .. k + 3 of the block (those below go; the lanes past it repeat contact 0: Block::pad).
  template <class Blk>
  __attribute__((target("avx2"), always_inline)) static inline void avx2(const Model& model, const ParticleView& v,
                                                                         const PairListView& l, double dt,
                                                                         bool update_history, Blk& blk,
                                                                         std::size_t k, std::size_t go) {
    const HertzMindlinCoefficients& c = model.c;
    double* __restrict SHEAR = l.shear;
    const __m256d sign = _mm256_set1_pd(-0.0), one = _mm256_set1_pd(1.0), zero = _mm256_setzero_pd();
    const __m128i iv = _mm_loadu_si128(reinterpret_cast<const __m128i*>(blk.bi + k));
    const __m128i jv = _mm_loadu_si128(reinterpret_cast<const __m128i*>(blk.bj + k));
    const __m256i sv = _mm256_cvtepu32_epi64(_mm_loadu_si128(reinterpret_cast<const __m128i*>(blk.bs + k)));
    const __m256i s3 = _mm256_add_epi64(_mm256_slli_epi64(sv, 1), sv);  // 3 slot
    const __m256d d0 = _mm256_load_pd(blk.dx + k), d1 = _mm256_load_pd(blk.dy + k), d2 = _mm256_load_pd(blk.dz + k);
    const __m256d rr = _mm256_load_pd(blk.rsq + k), rs = _mm256_load_pd(blk.rad + k);
    const __m256d ri = _mm256_load_pd(blk.rib + k), rj = _mm256_load_pd(blk.rjb + k);
    // the inputs as pair_forces forms them: m_eff, v_r, wsum = r_i w_i + r_j w_j, R = r_i r_j / (r_i + r_j)
    const __m256d meff = _mm256_div_pd(one, _mm256_add_pd(gather(v.inv_mass, iv), gather(v.inv_mass, jv)));
    const __m256d vr0 = _mm256_sub_pd(gather(v.vx, iv), gather(v.vx, jv));
    const __m256d vr1 = _mm256_sub_pd(gather(v.vy, iv), gather(v.vy, jv));
    const __m256d vr2 = _mm256_sub_pd(gather(v.vz, iv), gather(v.vz, jv));
    const __m256d w0 = _mm256_add_pd(_mm256_mul_pd(ri, gather(v.wx, iv)), _mm256_mul_pd(rj, gather(v.wx, jv)));
    const __m256d w1 = _mm256_add_pd(_mm256_mul_pd(ri, gather(v.wy, iv)), _mm256_mul_pd(rj, gather(v.wy, jv)));
    const __m256d w2 = _mm256_add_pd(_mm256_mul_pd(ri, gather(v.wz, iv)), _mm256_mul_pd(rj, gather(v.wz, jv)));
    const __m256d reff = _mm256_div_pd(_mm256_mul_pd(ri, rj), rs);
    __m256d s0 = gather(SHEAR, s3), s1 = gather(SHEAR + 1, s3), s2 = gather(SHEAR + 2, s3);
    const std::size_t lanes = go - k < 4 ? go - k : 4;
    // evaluate_hertz_mindlin: r, n, v_n, the overlap, a, the normal force
    const __m256d r = _mm256_sqrt_pd(rr);
    const int coincident =
        _mm256_movemask_pd(_mm256_cmp_pd(r, _mm256_mul_pd(_mm256_set1_pd(1e-12), rs), _CMP_LT_OQ)) &
        ((1 << lanes) - 1);
    const __m256d rinv = _mm256_div_pd(one, r);
    const __m256d nx = _mm256_mul_pd(d0, rinv), ny = _mm256_mul_pd(d1, rinv), nz = _mm256_mul_pd(d2, rinv);
    const __m256d vnnr = dot3(vr0, vr1, vr2, nx, ny, nz);
    const __m256d delta = _mm256_sub_pd(rs, r);
    const __m256d a = _mm256_sqrt_pd(_mm256_mul_pd(delta, reff));
    const __m256d knpa = _mm256_set1_pd(c.kn_per_a);
    const __m256d kn = _mm256_mul_pd(knpa, a);                                              // (2)
    const __m256d fne = _mm256_mul_pd(_mm256_mul_pd(knpa, delta), a);                       // (2)
    const __m256d eta_n = _mm256_mul_pd(_mm256_set1_pd(c.alpha), _mm256_sqrt_pd(_mm256_mul_pd(meff, kn)));  // (3)
    const __m256d fntot = _mm256_sub_pd(fne, _mm256_mul_pd(eta_n, vnnr));                   // (3)
    // v_t at the contact point: v_r - n v_n - n x wsum
    const __m256d vt0 = _mm256_sub_pd(vr0, _mm256_mul_pd(nx, vnnr));
    const __m256d vt1 = _mm256_sub_pd(vr1, _mm256_mul_pd(ny, vnnr));
    const __m256d vt2 = _mm256_sub_pd(vr2, _mm256_mul_pd(nz, vnnr));
    const __m256d vtr0 = _mm256_sub_pd(vt0, _mm256_sub_pd(_mm256_mul_pd(nz, w1), _mm256_mul_pd(ny, w2)));
    const __m256d vtr1 = _mm256_sub_pd(vt1, _mm256_sub_pd(_mm256_mul_pd(nx, w2), _mm256_mul_pd(nz, w0)));
    const __m256d vtr2 = _mm256_sub_pd(vt2, _mm256_sub_pd(_mm256_mul_pd(ny, w0), _mm256_mul_pd(nx, w1)));
    const __m256d fscrit = _mm256_mul_pd(_mm256_set1_pd(c.mu), _mm256_andnot_pd(sign, fntot));  // (5)
    const __m256d kt = _mm256_mul_pd(_mm256_set1_pd(c.kt_per_a), a);                           // (4)
    const __m256d eta_t = _mm256_mul_pd(_mm256_set1_pd(c.xgt), eta_n);                         // (4)
    if (update_history) {
      // (a) where |xi . n| k_t > 1e-10 mu |F_n|: xi projected on the tangent plane, its length kept
      const __m256d rsht = dot3(s0, s1, s2, nx, ny, nz);
      const __m256d rot = _mm256_cmp_pd(_mm256_mul_pd(_mm256_andnot_pd(sign, rsht), kt),
                                        _mm256_mul_pd(_mm256_set1_pd(1e-10), fscrit), _CMP_GT_OQ);
      if (_mm256_movemask_pd(rot) != 0) {
        const __m256d before = _mm256_sqrt_pd(dot3(s0, s1, s2, s0, s1, s2));
        const __m256d p0 = _mm256_sub_pd(s0, _mm256_mul_pd(rsht, nx));
        const __m256d p1 = _mm256_sub_pd(s1, _mm256_mul_pd(rsht, ny));
        const __m256d p2 = _mm256_sub_pd(s2, _mm256_mul_pd(rsht, nz));
        const __m256d after = _mm256_sqrt_pd(dot3(p0, p1, p2, p0, p1, p2));
        const __m256d scale = _mm256_and_pd(_mm256_cmp_pd(after, zero, _CMP_GT_OQ), _mm256_div_pd(before, after));
        s0 = _mm256_blendv_pd(s0, _mm256_mul_pd(p0, scale), rot);
        s1 = _mm256_blendv_pd(s1, _mm256_mul_pd(p1, scale), rot);
        s2 = _mm256_blendv_pd(s2, _mm256_mul_pd(p2, scale), rot);
      }
      // (b) xi += v_t dt
      const __m256d vdt = _mm256_set1_pd(dt);
      s0 = _mm256_add_pd(s0, _mm256_mul_pd(vtr0, vdt));
      s1 = _mm256_add_pd(s1, _mm256_mul_pd(vtr1, vdt));
      s2 = _mm256_add_pd(s2, _mm256_mul_pd(vtr2, vdt));
    }
    // (c) F_t = (-k_t) xi - eta_t v_t
    const __m256d mkt = _mm256_xor_pd(sign, kt);
    __m256d fs0 = _mm256_sub_pd(_mm256_mul_pd(mkt, s0), _mm256_mul_pd(eta_t, vtr0));
    __m256d fs1 = _mm256_sub_pd(_mm256_mul_pd(mkt, s1), _mm256_mul_pd(eta_t, vtr1));
    __m256d fs2 = _mm256_sub_pd(_mm256_mul_pd(mkt, s2), _mm256_mul_pd(eta_t, vtr2));
    const __m256d fsmag = _mm256_sqrt_pd(dot3(fs0, fs1, fs2, fs0, fs1, fs2));
    const __m256d slide = _mm256_cmp_pd(fsmag, fscrit, _CMP_GT_OQ);
    if (_mm256_movemask_pd(slide) != 0) {
      // (d) sliding: xi = (-1 / k_t) (mu |F_n| F_t / |F_t| + eta_t v_t) where |xi| != 0, F_t scaled to the cap
      // (F_t = 0 where |xi| = 0)
      const __m256d shrmag = _mm256_sqrt_pd(dot3(s0, s1, s2, s0, s1, s2));
      const __m256d nonzero = _mm256_cmp_pd(shrmag, zero, _CMP_NEQ_UQ);
      const __m256d rescale = _mm256_and_pd(slide, nonzero);
      const __m256d minv = _mm256_div_pd(_mm256_set1_pd(-1.0), kt);
      const __m256d ratio = _mm256_div_pd(fscrit, fsmag);
      s0 = _mm256_blendv_pd(s0, reset_spring(minv, fscrit, fs0, fsmag, eta_t, vtr0), rescale);
      s1 = _mm256_blendv_pd(s1, reset_spring(minv, fscrit, fs1, fsmag, eta_t, vtr1), rescale);
      s2 = _mm256_blendv_pd(s2, reset_spring(minv, fscrit, fs2, fsmag, eta_t, vtr2), rescale);
      fs0 = capped_force(fs0, ratio, nonzero, slide), fs1 = capped_force(fs1, ratio, nonzero, slide);
      fs2 = capped_force(fs2, ratio, nonzero, slide);
    }
    // outputs: F = n F_n + F_t on i; tor = n x F_t with the arms r_i - delta/2, r_j - delta/2
    _mm256_store_pd(blk.f0 + k, _mm256_add_pd(_mm256_mul_pd(nx, fntot), fs0));
    _mm256_store_pd(blk.f1 + k, _mm256_add_pd(_mm256_mul_pd(ny, fntot), fs1));
    _mm256_store_pd(blk.f2 + k, _mm256_add_pd(_mm256_mul_pd(nz, fntot), fs2));
    const __m256d tor0 = _mm256_sub_pd(_mm256_mul_pd(ny, fs2), _mm256_mul_pd(nz, fs1));
    const __m256d tor1 = _mm256_sub_pd(_mm256_mul_pd(nz, fs0), _mm256_mul_pd(nx, fs2));
    const __m256d tor2 = _mm256_sub_pd(_mm256_mul_pd(nx, fs1), _mm256_mul_pd(ny, fs0));
    const __m256d shift = _mm256_mul_pd(_mm256_set1_pd(0.5), delta);  // arm_shift
    const __m256d ai = _mm256_sub_pd(ri, shift), aj = _mm256_sub_pd(rj, shift);
    _mm256_store_pd(blk.ti0 + k, _mm256_mul_pd(ai, tor0)), _mm256_store_pd(blk.tj0 + k, _mm256_mul_pd(aj, tor0));
    _mm256_store_pd(blk.ti1 + k, _mm256_mul_pd(ai, tor1)), _mm256_store_pd(blk.tj1 + k, _mm256_mul_pd(aj, tor1));
    _mm256_store_pd(blk.ti2 + k, _mm256_mul_pd(ai, tor2)), _mm256_store_pd(blk.tj2 + k, _mm256_mul_pd(aj, tor2));
    alignas(32) double sp[3][4];
    _mm256_store_pd(sp[0], s0), _mm256_store_pd(sp[1], s1), _mm256_store_pd(sp[2], s2);
    for (std::size_t q = 0; q < lanes; ++q) {
      double* s = SHEAR + 3 * std::size_t{blk.bs[k + q]};
      s[0] = sp[0][q], s[1] = sp[1][q], s[2] = sp[2][q];
    }
    for (int q = 0; coincident >> q; ++q)  // rare: the scalar law
      if (coincident >> q & 1) blk.scalar_law(model, v, l, dt, update_history, k + static_cast<std::size_t>(q));
  }

  // avx2() 8 lanes wide: contacts k .. k + 7, the selects under k masks.
  template <class Blk>
  __attribute__((target("avx512f"), optimize("fp-contract=off"), always_inline)) static inline void avx512(
      const Model& model, const ParticleView& v, const PairListView& l, double dt, bool update_history, Blk& blk,
      std::size_t k, std::size_t go) {
    const HertzMindlinCoefficients& c = model.c;
    double* __restrict SHEAR = l.shear;
    const __m512d one = _mm512_set1_pd(1.0), zero = _mm512_setzero_pd();
    const __m256i iv = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(blk.bi + k));
    const __m256i jv = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(blk.bj + k));
    const __m512i sv =
        _mm512_maskz_cvtepu32_epi64(0xff, _mm256_loadu_si256(reinterpret_cast<const __m256i*>(blk.bs + k)));
    const __m512i s3 = _mm512_add_epi64(_mm512_add_epi64(sv, sv), sv);  // 3 slot
    const __m512d d0 = _mm512_load_pd(blk.dx + k), d1 = _mm512_load_pd(blk.dy + k), d2 = _mm512_load_pd(blk.dz + k);
    const __m512d rr = _mm512_load_pd(blk.rsq + k), rs = _mm512_load_pd(blk.rad + k);
    const __m512d ri = _mm512_load_pd(blk.rib + k), rj = _mm512_load_pd(blk.rjb + k);
    const __m512d meff = _mm512_div_pd(one, _mm512_add_pd(g32(v.inv_mass, iv), g32(v.inv_mass, jv)));
    const __m512d vr0 = _mm512_sub_pd(g32(v.vx, iv), g32(v.vx, jv));
    const __m512d vr1 = _mm512_sub_pd(g32(v.vy, iv), g32(v.vy, jv));
    const __m512d vr2 = _mm512_sub_pd(g32(v.vz, iv), g32(v.vz, jv));
    const __m512d w0 = _mm512_add_pd(_mm512_mul_pd(ri, g32(v.wx, iv)), _mm512_mul_pd(rj, g32(v.wx, jv)));
    const __m512d w1 = _mm512_add_pd(_mm512_mul_pd(ri, g32(v.wy, iv)), _mm512_mul_pd(rj, g32(v.wy, jv)));
    const __m512d w2 = _mm512_add_pd(_mm512_mul_pd(ri, g32(v.wz, iv)), _mm512_mul_pd(rj, g32(v.wz, jv)));
    const __m512d reff = _mm512_div_pd(_mm512_mul_pd(ri, rj), rs);
    __m512d s0 = g64(SHEAR, s3), s1 = g64(SHEAR + 1, s3), s2 = g64(SHEAR + 2, s3);
    const std::size_t lanes = go - k < 8 ? go - k : 8;
    const __m512d r = _mm512_sqrt_pd(rr);
    const unsigned coincident =
        static_cast<unsigned>(_mm512_cmp_pd_mask(r, _mm512_mul_pd(_mm512_set1_pd(1e-12), rs), _CMP_LT_OQ)) &
        ((1u << lanes) - 1u);
    const __m512d rinv = _mm512_div_pd(one, r);
    const __m512d nx = _mm512_mul_pd(d0, rinv), ny = _mm512_mul_pd(d1, rinv), nz = _mm512_mul_pd(d2, rinv);
    const __m512d vnnr = dot3(vr0, vr1, vr2, nx, ny, nz);
    const __m512d delta = _mm512_sub_pd(rs, r);
    const __m512d a = _mm512_sqrt_pd(_mm512_mul_pd(delta, reff));
    const __m512d knpa = _mm512_set1_pd(c.kn_per_a);
    const __m512d kn = _mm512_mul_pd(knpa, a);
    const __m512d fne = _mm512_mul_pd(_mm512_mul_pd(knpa, delta), a);
    const __m512d eta_n = _mm512_mul_pd(_mm512_set1_pd(c.alpha), _mm512_sqrt_pd(_mm512_mul_pd(meff, kn)));
    const __m512d fntot = _mm512_sub_pd(fne, _mm512_mul_pd(eta_n, vnnr));
    const __m512d vt0 = _mm512_sub_pd(vr0, _mm512_mul_pd(nx, vnnr));
    const __m512d vt1 = _mm512_sub_pd(vr1, _mm512_mul_pd(ny, vnnr));
    const __m512d vt2 = _mm512_sub_pd(vr2, _mm512_mul_pd(nz, vnnr));
    const __m512d vtr0 = _mm512_sub_pd(vt0, _mm512_sub_pd(_mm512_mul_pd(nz, w1), _mm512_mul_pd(ny, w2)));
    const __m512d vtr1 = _mm512_sub_pd(vt1, _mm512_sub_pd(_mm512_mul_pd(nx, w2), _mm512_mul_pd(nz, w0)));
    const __m512d vtr2 = _mm512_sub_pd(vt2, _mm512_sub_pd(_mm512_mul_pd(ny, w0), _mm512_mul_pd(nx, w1)));
    const __m512d fscrit = _mm512_mul_pd(_mm512_set1_pd(c.mu), abs512(fntot));
    const __m512d kt = _mm512_mul_pd(_mm512_set1_pd(c.kt_per_a), a);
    const __m512d eta_t = _mm512_mul_pd(_mm512_set1_pd(c.xgt), eta_n);
    if (update_history) {
      const __m512d rsht = dot3(s0, s1, s2, nx, ny, nz);
      const __mmask8 rot = _mm512_cmp_pd_mask(_mm512_mul_pd(abs512(rsht), kt),
                                              _mm512_mul_pd(_mm512_set1_pd(1e-10), fscrit), _CMP_GT_OQ);
      if (rot != 0) {
        const __m512d before = _mm512_sqrt_pd(dot3(s0, s1, s2, s0, s1, s2));
        const __m512d p0 = _mm512_sub_pd(s0, _mm512_mul_pd(rsht, nx));
        const __m512d p1 = _mm512_sub_pd(s1, _mm512_mul_pd(rsht, ny));
        const __m512d p2 = _mm512_sub_pd(s2, _mm512_mul_pd(rsht, nz));
        const __m512d after = _mm512_sqrt_pd(dot3(p0, p1, p2, p0, p1, p2));
        const __m512d scale = _mm512_maskz_div_pd(_mm512_cmp_pd_mask(after, zero, _CMP_GT_OQ), before, after);
        s0 = _mm512_mask_mul_pd(s0, rot, p0, scale);
        s1 = _mm512_mask_mul_pd(s1, rot, p1, scale);
        s2 = _mm512_mask_mul_pd(s2, rot, p2, scale);
      }
      const __m512d vdt = _mm512_set1_pd(dt);
      s0 = _mm512_add_pd(s0, _mm512_mul_pd(vtr0, vdt));
      s1 = _mm512_add_pd(s1, _mm512_mul_pd(vtr1, vdt));
      s2 = _mm512_add_pd(s2, _mm512_mul_pd(vtr2, vdt));
    }
    const __m512d mkt = neg512(kt);
    __m512d fs0 = _mm512_sub_pd(_mm512_mul_pd(mkt, s0), _mm512_mul_pd(eta_t, vtr0));
    __m512d fs1 = _mm512_sub_pd(_mm512_mul_pd(mkt, s1), _mm512_mul_pd(eta_t, vtr1));
    __m512d fs2 = _mm512_sub_pd(_mm512_mul_pd(mkt, s2), _mm512_mul_pd(eta_t, vtr2));
    const __m512d fsmag = _mm512_sqrt_pd(dot3(fs0, fs1, fs2, fs0, fs1, fs2));
    const __mmask8 slide = _mm512_cmp_pd_mask(fsmag, fscrit, _CMP_GT_OQ);
    if (slide != 0) {
      const __m512d shrmag = _mm512_sqrt_pd(dot3(s0, s1, s2, s0, s1, s2));
      const __mmask8 nonzero = _mm512_cmp_pd_mask(shrmag, zero, _CMP_NEQ_UQ);
      const __mmask8 rescale = slide & nonzero;
      const __m512d minv = _mm512_div_pd(_mm512_set1_pd(-1.0), kt);
      const __m512d ratio = _mm512_div_pd(fscrit, fsmag);
      s0 = _mm512_mask_mov_pd(s0, rescale, reset_spring(minv, fscrit, fs0, fsmag, eta_t, vtr0));
      s1 = _mm512_mask_mov_pd(s1, rescale, reset_spring(minv, fscrit, fs1, fsmag, eta_t, vtr1));
      s2 = _mm512_mask_mov_pd(s2, rescale, reset_spring(minv, fscrit, fs2, fsmag, eta_t, vtr2));
      fs0 = capped_force512(fs0, ratio, nonzero, slide), fs1 = capped_force512(fs1, ratio, nonzero, slide);
      fs2 = capped_force512(fs2, ratio, nonzero, slide);
    }
    _mm512_store_pd(blk.f0 + k, _mm512_add_pd(_mm512_mul_pd(nx, fntot), fs0));
    _mm512_store_pd(blk.f1 + k, _mm512_add_pd(_mm512_mul_pd(ny, fntot), fs1));
    _mm512_store_pd(blk.f2 + k, _mm512_add_pd(_mm512_mul_pd(nz, fntot), fs2));
    const __m512d tor0 = _mm512_sub_pd(_mm512_mul_pd(ny, fs2), _mm512_mul_pd(nz, fs1));
    const __m512d tor1 = _mm512_sub_pd(_mm512_mul_pd(nz, fs0), _mm512_mul_pd(nx, fs2));
    const __m512d tor2 = _mm512_sub_pd(_mm512_mul_pd(nx, fs1), _mm512_mul_pd(ny, fs0));
    const __m512d shift = _mm512_mul_pd(_mm512_set1_pd(0.5), delta);
    const __m512d ai = _mm512_sub_pd(ri, shift), aj = _mm512_sub_pd(rj, shift);
    _mm512_store_pd(blk.ti0 + k, _mm512_mul_pd(ai, tor0)), _mm512_store_pd(blk.tj0 + k, _mm512_mul_pd(aj, tor0));
    _mm512_store_pd(blk.ti1 + k, _mm512_mul_pd(ai, tor1)), _mm512_store_pd(blk.tj1 + k, _mm512_mul_pd(aj, tor1));
    _mm512_store_pd(blk.ti2 + k, _mm512_mul_pd(ai, tor2)), _mm512_store_pd(blk.tj2 + k, _mm512_mul_pd(aj, tor2));
    alignas(64) double sp[3][8];
    _mm512_store_pd(sp[0], s0), _mm512_store_pd(sp[1], s1), _mm512_store_pd(sp[2], s2);
    for (std::size_t q = 0; q < lanes; ++q) {
      double* s = SHEAR + 3 * std::size_t{blk.bs[k + q]};
      s[0] = sp[0][q], s[1] = sp[1][q], s[2] = sp[2][q];
    }
    for (int q = 0; coincident >> q; ++q)  // rare: the scalar law
      if (coincident >> q & 1) blk.scalar_law(model, v, l, dt, update_history, k + static_cast<std::size_t>(q));
  }
};

#pragma GCC diagnostic pop

}  // namespace granflow::simulation::engine::simd_detail

#endif  // GRANFLOW_PAIR_SIMD
