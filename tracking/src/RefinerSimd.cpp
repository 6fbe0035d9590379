#include "RefinerSimd.hpp"

#include <algorithm>
#include <limits>

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define GRANFLOW_REFINER_X86 1
#include <immintrin.h>
#endif

namespace granflow::tracking::detail {

void sector_scatter_scalar(std::size_t m, const SectorLanes& in, float* sums) {
  for (std::size_t k = 0; k < m; ++k) {
    const float a[8] = {in.rs[k], in.J0[k], in.J1[k], in.J2[k], in.J3[k], 1.f, in.sb ? in.sb[k] : 0.f, 0.f};
    float* s = sums + in.at[k];
    for (int v = 0; v < 8; ++v) s[v] += in.z0[k] * a[v];
    for (int v = 0; v < 8; ++v) s[8 + v] += in.z1[k] * a[v];
  }
}

namespace {
// One bilinear sample at (r, c), clamped into the image unless inside.
inline float ray_sample(const RayImage& im, bool inside, double r, double c) {
  if (!inside) r = std::clamp(r, 0.0, im.rows - 1.001), c = std::clamp(c, 0.0, im.cols - 1.001);
  const int i = static_cast<int>(r), j = static_cast<int>(c);
  const float u = static_cast<float>(r - i), v = static_cast<float>(c - j);
  const float* p = im.base + static_cast<std::size_t>(i) * im.stride + j;
  return (1 - u) * ((1 - v) * p[0] + v * p[1]) + u * ((1 - v) * p[im.stride] + v * p[im.stride + 1]);
}
}  // namespace

void ray_edges_scalar(const RayImage& im, bool inside, double row, double col, double rmax, float half,
                      double d[8]) {
  for (int k = 0; k < 8; ++k) {
    const double dr = kRayDir[k][0], dc = kRayDir[k][1];
    float prev = ray_sample(im, inside, row, col);
    d[k] = rmax;
    for (double x = 1; x <= rmax; x += 1) {
      const float v = ray_sample(im, inside, row + x * dr, col + x * dc);
      if (v < half) {
        d[k] = x - 1 + (prev - half) / std::max(1e-12f, prev - v);
        break;
      }
      prev = v;
    }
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
      float* s = sums + in.at[k];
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
      float* s = sums + in.at[k];
      const __m256 z0 = _mm256_set1_ps(in.z0[k]), z1 = _mm256_set1_ps(in.z1[k]);
      _mm256_storeu_ps(s, _mm256_add_ps(_mm256_loadu_ps(s), _mm256_mul_ps(z0, c[l])));
      _mm256_storeu_ps(s + 8, _mm256_add_ps(_mm256_loadu_ps(s + 8), _mm256_mul_ps(z1, c[l])));
    }
  }
}

// The 8 rays as lanes. Per step: the positions row + x dr, col + x dc in double (two registers of 4 each),
// clamped as std::clamp does (max(lo, v), then min(hi, v): the same value, -0 included), truncated to the
// pixel (cvttpd2dq, as static_cast<int>), the fractions rounded to float, the 4 neighbours gathered, the
// bilinear sum in the scalar order. A lane whose ray has found its edge keeps stepping (its samples stay
// inside the image: inside, or clamped) until every lane has.
__attribute__((target("avx2"))) void ray_edges_avx2(const RayImage& im, bool inside, double row, double col,
                                                    double rmax, float half, double d[8]) {
  // 32-bit gather offsets: the image must be small enough (it is: at most a few thousand pixels a side).
  if (static_cast<double>(im.rows + 1) * static_cast<double>(im.stride) >= 2147483647.0) {
    ray_edges_scalar(im, inside, row, col, rmax, half, d);
    return;
  }
  const __m256d dr_lo = _mm256_setr_pd(kRayDir[0][0], kRayDir[1][0], kRayDir[2][0], kRayDir[3][0]);
  const __m256d dr_hi = _mm256_setr_pd(kRayDir[4][0], kRayDir[5][0], kRayDir[6][0], kRayDir[7][0]);
  const __m256d dc_lo = _mm256_setr_pd(kRayDir[0][1], kRayDir[1][1], kRayDir[2][1], kRayDir[3][1]);
  const __m256d dc_hi = _mm256_setr_pd(kRayDir[4][1], kRayDir[5][1], kRayDir[6][1], kRayDir[7][1]);
  const __m256d vrow = _mm256_set1_pd(row), vcol = _mm256_set1_pd(col), zero = _mm256_setzero_pd();
  const __m256d rhi = _mm256_set1_pd(im.rows - 1.001), chi = _mm256_set1_pd(im.cols - 1.001);
  const __m256i vstride = _mm256_set1_epi32(static_cast<int>(im.stride));
  const __m256i one_i = _mm256_set1_epi32(1), below_i = _mm256_set1_epi32(static_cast<int>(im.stride) + 1);
  const __m256 one = _mm256_set1_ps(1.f), vhalf = _mm256_set1_ps(half), tiny = _mm256_set1_ps(1e-12f);
  __m256 prev = _mm256_set1_ps(ray_sample(im, inside, row, col));
  for (int k = 0; k < 8; ++k) d[k] = rmax;
  int done = 0;  // bit k: ray k has its edge
  for (double x = 1; x <= rmax && done != 0xFF; x += 1) {
    const __m256d vx = _mm256_set1_pd(x);
    __m256d r_lo = _mm256_add_pd(vrow, _mm256_mul_pd(vx, dr_lo)), r_hi = _mm256_add_pd(vrow, _mm256_mul_pd(vx, dr_hi));
    __m256d c_lo = _mm256_add_pd(vcol, _mm256_mul_pd(vx, dc_lo)), c_hi = _mm256_add_pd(vcol, _mm256_mul_pd(vx, dc_hi));
    if (!inside) {
      r_lo = _mm256_min_pd(rhi, _mm256_max_pd(zero, r_lo)), r_hi = _mm256_min_pd(rhi, _mm256_max_pd(zero, r_hi));
      c_lo = _mm256_min_pd(chi, _mm256_max_pd(zero, c_lo)), c_hi = _mm256_min_pd(chi, _mm256_max_pd(zero, c_hi));
    }
    const __m128i i_lo = _mm256_cvttpd_epi32(r_lo), i_hi = _mm256_cvttpd_epi32(r_hi);
    const __m128i j_lo = _mm256_cvttpd_epi32(c_lo), j_hi = _mm256_cvttpd_epi32(c_hi);
    const __m256 u = _mm256_set_m128(_mm256_cvtpd_ps(_mm256_sub_pd(r_hi, _mm256_cvtepi32_pd(i_hi))),
                                     _mm256_cvtpd_ps(_mm256_sub_pd(r_lo, _mm256_cvtepi32_pd(i_lo))));
    const __m256 v = _mm256_set_m128(_mm256_cvtpd_ps(_mm256_sub_pd(c_hi, _mm256_cvtepi32_pd(j_hi))),
                                     _mm256_cvtpd_ps(_mm256_sub_pd(c_lo, _mm256_cvtepi32_pd(j_lo))));
    const __m256i i8 = _mm256_set_m128i(i_hi, i_lo), j8 = _mm256_set_m128i(j_hi, j_lo);
    const __m256i at = _mm256_add_epi32(_mm256_mullo_epi32(i8, vstride), j8);
    const __m256 p0 = _mm256_i32gather_ps(im.base, at, 4);
    const __m256 p1 = _mm256_i32gather_ps(im.base, _mm256_add_epi32(at, one_i), 4);
    const __m256 p2 = _mm256_i32gather_ps(im.base, _mm256_add_epi32(at, vstride), 4);
    const __m256 p3 = _mm256_i32gather_ps(im.base, _mm256_add_epi32(at, below_i), 4);
    const __m256 omu = _mm256_sub_ps(one, u), omv = _mm256_sub_ps(one, v);
    const __m256 s = _mm256_add_ps(
        _mm256_mul_ps(omu, _mm256_add_ps(_mm256_mul_ps(omv, p0), _mm256_mul_ps(v, p1))),
        _mm256_mul_ps(u, _mm256_add_ps(_mm256_mul_ps(omv, p2), _mm256_mul_ps(v, p3))));
    const int below = _mm256_movemask_ps(_mm256_cmp_ps(s, vhalf, _CMP_LT_OQ)) & ~done;
    if (below) {
      alignas(32) float t[8];
      _mm256_store_ps(t, _mm256_div_ps(_mm256_sub_ps(prev, vhalf), _mm256_max_ps(_mm256_sub_ps(prev, s), tiny)));
      for (int k = 0; k < 8; ++k)
        if (below >> k & 1) d[k] = x - 1 + t[k];
      done |= below;
    }
    prev = s;
  }
}

bool cpu_has_avx2() {
  static const bool has = __builtin_cpu_supports("avx2");
  return has;
}

void ray_edges(const RayImage& im, bool inside, double row, double col, double rmax, float half, double d[8]) {
  if (cpu_has_avx2())
    ray_edges_avx2(im, inside, row, col, rmax, half, d);
  else
    ray_edges_scalar(im, inside, row, col, rmax, half, d);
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
void ray_edges_avx2(const RayImage& im, bool inside, double row, double col, double rmax, float half, double d[8]) {
  ray_edges_scalar(im, inside, row, col, rmax, half, d);
}
void ray_edges(const RayImage& im, bool inside, double row, double col, double rmax, float half, double d[8]) {
  ray_edges_scalar(im, inside, row, col, rmax, half, d);
}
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
