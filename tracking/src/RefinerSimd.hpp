// The least-squares refinement's (Refiner.cpp) explicitly vectorised pixel kernels, each with its plain
// scalar reference (tests/unit/test_refiner_simd.cpp compares them bit for bit on random inputs). They do the
// same IEEE float operations in the same order as the reference: only the data movement is vectorised, so
// every path gives the same bits. The AVX2 path is compiled with a target attribute and chosen at run time
// (cpuid, __builtin_cpu_supports), the SSE2 one is x86-64's baseline: one build runs on any x86-64.
#pragma once

#include <cstddef>

namespace granflow::tracking::detail {

// One fit's per-pixel values for the sector-robust variance (Refiner.cpp sector_robust_variance), structure
// of arrays over m pixels (m a multiple of 8): the residual rs, the Jacobian J0 .. J3 (J4 = 1), the
// background's standard error sb (nullptr: 0 at every pixel), z0 = (H^-1 J)_row and z1 = (H^-1 J)_col, and
// where the pixel's sector's sums start: kSectorSums x its sector (0 <= sector < the number of sectors).
struct SectorLanes {
  const float* rs;
  const float* J0;
  const float* J1;
  const float* J2;
  const float* J3;
  const float* sb;
  const float* z0;
  const float* z1;
  const int* at;  // kSectorSums x the sector
};
inline constexpr int kSectorSums = 16;  // per sector: z_row (r, J_0 .. J_4, sb, 0), then z_col (the same)

// For each pixel k in order, with a_k = (rs, J0, J1, J2, J3, 1, sb, 0)_k: adds z0_k a_k to
// sums[at_k .. at_k + 7] and z1_k a_k to sums[at_k + 8 .. at_k + 15] (at_k = 16 x its sector), each product
// and sum one float operation per element. The vector paths transpose each block of 8 pixels' lanes into 8
// pixel records (8 x 8 float transpose) instead of storing them one float at a time.
void sector_scatter_scalar(std::size_t m, const SectorLanes& in, float* sums);
void sector_scatter_sse2(std::size_t m, const SectorLanes& in, float* sums);
void sector_scatter_avx2(std::size_t m, const SectorLanes& in, float* sums);  // only where the CPU has AVX2
void sector_scatter(std::size_t m, const SectorLanes& in, float* sums);       // the CPU's best of the three
bool cpu_has_avx2();

// One image row's run of pixels [from, from + len) for a fit (Refiner.cpp append_run): writes r[k] = fr,
// c[k] = rel + k (whole numbers, exact in float), y[k] = src[from + k], w[k] = 1 and, where sb_src is not
// nullptr, sb[k] = sb_src[from + k], k = 0 .. len - 1. The vector path writes whole blocks of 8: up to 7
// entries past len in each output (the caller's buffers have room for them; they are overwritten by the
// next run or the padding) and reads src and sb_src only below row_end (the row's length: the last block
// that would read past it goes pixel by pixel).
struct RunOut {
  float* r;
  float* c;
  float* y;
  float* w;
  float* sb;  // nullptr: not written
};
void append_run_scalar(const RunOut& out, const float* src, const float* sb_src, float fr, int rel, int from,
                       int len);
void append_run_blocks(const RunOut& out, const float* src, const float* sb_src, float fr, int rel, int from,
                       int len, int row_end);

// The first radius' rays (Refiner.cpp initial_radius): along each of the 8 directions kRayDir from (row,
// col), samples of the image every 1 px (x = 1, 2, .. <= rmax; bilinear; with each position clamped to
// [0, rows - 1.001] x [0, cols - 1.001] unless inside, the caller's promise that every ray stays within
// it), and d[k] = x - 1 + (prev - half) / max(1e-12, prev - v) at the first sample v below half (prev: the
// sample before it, the centre's at x = 1), or rmax where none is. The AVX2 path runs the 8 rays as 8
// lanes (the positions in double, 4 lanes a register; the 4 neighbours gathered): the same operations as the
// scalar one, lane by lane.
struct RayImage {
  const float* base;  // row 0 of a float image
  std::size_t stride;  // floats per row
  int rows, cols;
};
inline constexpr double kRayDir[8][2] = {{0, 1},  {0.70710678, 0.70710678},   {1, 0},  {0.70710678, -0.70710678},
                                         {0, -1}, {-0.70710678, -0.70710678}, {-1, 0}, {-0.70710678, 0.70710678}};
void ray_edges_scalar(const RayImage& im, bool inside, double row, double col, double rmax, float half,
                      double d[8]);
void ray_edges_avx2(const RayImage& im, bool inside, double row, double col, double rmax, float half,
                    double d[8]);  // only where the CPU has AVX2
void ray_edges(const RayImage& im, bool inside, double row, double col, double rmax, float half, double d[8]);

}  // namespace granflow::tracking::detail
