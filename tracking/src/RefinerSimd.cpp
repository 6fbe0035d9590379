#include "RefinerSimd.hpp"

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define GRANFLOW_REFINER_X86 1
#include <immintrin.h>
#endif

namespace granflow::tracking::detail {

void sector_scatter_scalar(std::size_t m, const SectorLanes& in, float* sums) {
  for (std::size_t k = 0; k < m; ++k) {
    const float a[8] = {in.rs[k], in.J0[k], in.J1[k], in.J2[k], in.J3[k], 1.f, in.sb ? in.sb[k] : 0.f, 0.f};
    float* s = sums + kSectorSums * in.sector[k];
    for (int v = 0; v < 8; ++v) s[v] += in.z0[k] * a[v];
    for (int v = 0; v < 8; ++v) s[8 + v] += in.z1[k] * a[v];
  }
}

#ifdef GRANFLOW_REFINER_X86

// Two 4 x 4 transposes per half block: pixel l's record is (rs, J0, J1, J2 | J3, 1, sb, 0)_l.
void sector_scatter_sse2(std::size_t m, const SectorLanes& lanes, float* __restrict sums) {
  const SectorLanes in = lanes;  // a local copy: the sums' stores cannot change it (no reloads)
  const __m128 one = _mm_set1_ps(1.f), zero = _mm_setzero_ps();
  for (std::size_t k0 = 0; k0 < m; k0 += 4) {
    __m128 a0 = _mm_loadu_ps(in.rs + k0), a1 = _mm_loadu_ps(in.J0 + k0), a2 = _mm_loadu_ps(in.J1 + k0),
           a3 = _mm_loadu_ps(in.J2 + k0);
    __m128 b0 = _mm_loadu_ps(in.J3 + k0), b1 = one, b2 = in.sb ? _mm_loadu_ps(in.sb + k0) : zero, b3 = zero;
    _MM_TRANSPOSE4_PS(a0, a1, a2, a3);
    _MM_TRANSPOSE4_PS(b0, b1, b2, b3);
    const __m128 lo[4] = {a0, a1, a2, a3}, hi[4] = {b0, b1, b2, b3};
    for (int l = 0; l < 4; ++l) {
      const std::size_t k = k0 + static_cast<std::size_t>(l);
      float* s = sums + kSectorSums * in.sector[k];
      const __m128 z0 = _mm_set1_ps(in.z0[k]), z1 = _mm_set1_ps(in.z1[k]);
      _mm_storeu_ps(s, _mm_add_ps(_mm_loadu_ps(s), _mm_mul_ps(z0, lo[l])));
      _mm_storeu_ps(s + 4, _mm_add_ps(_mm_loadu_ps(s + 4), _mm_mul_ps(z0, hi[l])));
      _mm_storeu_ps(s + 8, _mm_add_ps(_mm_loadu_ps(s + 8), _mm_mul_ps(z1, lo[l])));
      _mm_storeu_ps(s + 12, _mm_add_ps(_mm_loadu_ps(s + 12), _mm_mul_ps(z1, hi[l])));
    }
  }
}

// The 8 x 8 transpose of the rows (rs, J0, J1, J2, J3, 1, sb, 0): unpacks of row pairs, shuffles of their
// pairs, then the 128-bit halves exchanged; column l is pixel l's record.
__attribute__((target("avx2"))) void sector_scatter_avx2(std::size_t m, const SectorLanes& lanes,
                                                         float* __restrict sums) {
  const SectorLanes in = lanes;  // a local copy: the sums' stores cannot change it (no reloads)
  const __m256 one = _mm256_set1_ps(1.f), zero = _mm256_setzero_ps();
  for (std::size_t k0 = 0; k0 < m; k0 += 8) {
    const __m256 r0 = _mm256_loadu_ps(in.rs + k0), r1 = _mm256_loadu_ps(in.J0 + k0),
                 r2 = _mm256_loadu_ps(in.J1 + k0), r3 = _mm256_loadu_ps(in.J2 + k0),
                 r4 = _mm256_loadu_ps(in.J3 + k0), r6 = in.sb ? _mm256_loadu_ps(in.sb + k0) : zero;
    const __m256 t0 = _mm256_unpacklo_ps(r0, r1), t1 = _mm256_unpackhi_ps(r0, r1);
    const __m256 t2 = _mm256_unpacklo_ps(r2, r3), t3 = _mm256_unpackhi_ps(r2, r3);
    const __m256 t4 = _mm256_unpacklo_ps(r4, one), t5 = _mm256_unpackhi_ps(r4, one);
    const __m256 t6 = _mm256_unpacklo_ps(r6, zero), t7 = _mm256_unpackhi_ps(r6, zero);
    const __m256 u0 = _mm256_shuffle_ps(t0, t2, 0x44), u1 = _mm256_shuffle_ps(t0, t2, 0xEE);
    const __m256 u2 = _mm256_shuffle_ps(t1, t3, 0x44), u3 = _mm256_shuffle_ps(t1, t3, 0xEE);
    const __m256 u4 = _mm256_shuffle_ps(t4, t6, 0x44), u5 = _mm256_shuffle_ps(t4, t6, 0xEE);
    const __m256 u6 = _mm256_shuffle_ps(t5, t7, 0x44), u7 = _mm256_shuffle_ps(t5, t7, 0xEE);
    const __m256 c[8] = {_mm256_permute2f128_ps(u0, u4, 0x20), _mm256_permute2f128_ps(u1, u5, 0x20),
                         _mm256_permute2f128_ps(u2, u6, 0x20), _mm256_permute2f128_ps(u3, u7, 0x20),
                         _mm256_permute2f128_ps(u0, u4, 0x31), _mm256_permute2f128_ps(u1, u5, 0x31),
                         _mm256_permute2f128_ps(u2, u6, 0x31), _mm256_permute2f128_ps(u3, u7, 0x31)};
    for (int l = 0; l < 8; ++l) {
      const std::size_t k = k0 + static_cast<std::size_t>(l);
      float* s = sums + kSectorSums * in.sector[k];
      const __m256 z0 = _mm256_set1_ps(in.z0[k]), z1 = _mm256_set1_ps(in.z1[k]);
      _mm256_storeu_ps(s, _mm256_add_ps(_mm256_loadu_ps(s), _mm256_mul_ps(z0, c[l])));
      _mm256_storeu_ps(s + 8, _mm256_add_ps(_mm256_loadu_ps(s + 8), _mm256_mul_ps(z1, c[l])));
    }
  }
}

bool cpu_has_avx2() {
  static const bool has = __builtin_cpu_supports("avx2");
  return has;
}

void sector_scatter(std::size_t m, const SectorLanes& in, float* sums) {
  if (cpu_has_avx2())
    sector_scatter_avx2(m, in, sums);
  else
    sector_scatter_sse2(m, in, sums);
}

#else  // not x86-64: the reference everywhere

void sector_scatter_sse2(std::size_t m, const SectorLanes& in, float* sums) { sector_scatter_scalar(m, in, sums); }
void sector_scatter_avx2(std::size_t m, const SectorLanes& in, float* sums) { sector_scatter_scalar(m, in, sums); }
bool cpu_has_avx2() { return false; }
void sector_scatter(std::size_t m, const SectorLanes& in, float* sums) { sector_scatter_scalar(m, in, sums); }

#endif

void append_run_scalar(const RunOut& out, const float* src, const float* sb_src, float fr, int rel, int from,
                       int len) {
  for (int k = 0; k < len; ++k) {
    out.r[k] = fr, out.c[k] = static_cast<float>(rel + k), out.y[k] = src[from + k], out.w[k] = 1.f;
    if (sb_src) out.sb[k] = sb_src[from + k];
  }
}

// Blocks of 8 with GCC's vector extension (two SSE operations each on the baseline, one AVX one in the AVX2
// clone): the runs are ~3-8 px, so one block, where the scalar loop took ~8 instructions a pixel.
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
__attribute__((target_clones("avx2", "default")))
#endif
void append_run_blocks(const RunOut& out, const float* src, const float* sb_src, float fr, int rel, int from,
                       int len, int row_end) {
  typedef float v8 __attribute__((vector_size(32), aligned(4), may_alias));
  const v8 iota = {0.f, 1.f, 2.f, 3.f, 4.f, 5.f, 6.f, 7.f};
  const v8 vfr = {fr, fr, fr, fr, fr, fr, fr, fr}, ones = {1.f, 1.f, 1.f, 1.f, 1.f, 1.f, 1.f, 1.f};
  int k = 0;
  for (; k < len && from + k + 8 <= row_end; k += 8) {
    // rel + k + l, l = 0 .. 7: whole numbers below 2^24, so the float sum is exact (as the scalar cast).
    const float base = static_cast<float>(rel + k);
    *reinterpret_cast<v8*>(out.r + k) = vfr;
    *reinterpret_cast<v8*>(out.c + k) = base + iota;
    *reinterpret_cast<v8*>(out.y + k) = *reinterpret_cast<const v8*>(src + from + k);
    *reinterpret_cast<v8*>(out.w + k) = ones;
    if (sb_src) *reinterpret_cast<v8*>(out.sb + k) = *reinterpret_cast<const v8*>(sb_src + from + k);
  }
  if (k < len) {
    const RunOut rest{out.r + k, out.c + k, out.y + k, out.w + k, sb_src ? out.sb + k : nullptr};
    append_run_scalar(rest, src, sb_src, fr, rel + k, from + k, len - k);
  }
}

}  // namespace granflow::tracking::detail
