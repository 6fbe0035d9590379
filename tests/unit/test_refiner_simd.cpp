// The least-squares refinement's vectorised pixel kernels (tracking/src/RefinerSimd.hpp) against their scalar
// references on random inputs, bit for bit: the sector sums' 8 x 8 transpose (SSE2 and, where the CPU has
// it, AVX2) and the annulus runs written in blocks of 8 (with the guard against reading past the row).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <random>
#include <vector>

#include "RefinerSimd.hpp"

using namespace granflow::tracking::detail;

namespace {

struct SectorCase {
  std::size_t m;
  int n_sect;
  std::vector<float> rs, J0, J1, J2, J3, sb, z0, z1;
  std::vector<int> sector, at;
  SectorLanes lanes(bool with_sb) const {
    return {rs.data(), J0.data(), J1.data(), J2.data(), J3.data(), with_sb ? sb.data() : nullptr,
            z0.data(), z1.data(), at.data()};
  }
};

SectorCase random_case(std::mt19937& rng, std::size_t m, int n_sect) {
  std::normal_distribution<float> g(0.f, 1.f);
  std::uniform_int_distribution<int> s(0, n_sect - 1);
  SectorCase c{m, n_sect, {}, {}, {}, {}, {}, {}, {}, {}, {}, {}};
  for (auto* v : {&c.rs, &c.J0, &c.J1, &c.J2, &c.J3, &c.sb, &c.z0, &c.z1}) {
    v->resize(m);
    for (float& x : *v) x = g(rng);
  }
  c.sector.resize(m);
  // Runs of the same sector (as along the annulus) and jumps between them.
  for (std::size_t k = 0; k < m; ++k) c.sector[k] = (k > 0 && rng() % 3 != 0) ? c.sector[k - 1] : s(rng);
  for (int x : c.sector) c.at.push_back(kSectorSums * x);
  return c;
}

void expect_same_bits(const std::vector<float>& a, const std::vector<float>& b, const char* what) {
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    std::uint32_t x, y;
    std::memcpy(&x, &a[i], 4), std::memcpy(&y, &b[i], 4);
    ASSERT_EQ(x, y) << what << ": sum " << i << " (sector " << i / kSectorSums << ", slot " << i % kSectorSums
                    << "): " << a[i] << " vs " << b[i];
  }
}

}  // namespace

TEST(RefinerSimd, SectorScatterMatchesScalarBitForBit) {
  std::mt19937 rng(17);
  for (int trial = 0; trial < 40; ++trial) {
    const std::size_t m = 8 * (1 + rng() % 40);
    const int n_sect = 8 + static_cast<int>(rng() % 30);
    const SectorCase c = random_case(rng, m, n_sect);
    for (bool with_sb : {true, false}) {
      std::vector<float> ref(static_cast<std::size_t>(n_sect) * kSectorSums), sse(ref.size()), avx(ref.size()),
          best(ref.size());
      std::normal_distribution<float> g(0.f, 1.f);
      for (float& x : ref) x = g(rng);  // sums that start from non-zero values: the adds' order shows
      sse = avx = best = ref;
      sector_scatter_scalar(m, c.lanes(with_sb), ref.data());
      sector_scatter_sse2(m, c.lanes(with_sb), sse.data());
      sector_scatter(m, c.lanes(with_sb), best.data());
      expect_same_bits(ref, sse, "SSE2");
      expect_same_bits(ref, best, "dispatched");
      if (cpu_has_avx2()) {
        sector_scatter_avx2(m, c.lanes(with_sb), avx.data());
        expect_same_bits(ref, avx, "AVX2");
      }
    }
  }
  if (!cpu_has_avx2()) GTEST_SKIP() << "no AVX2 on this CPU: its path is not compared";
}

TEST(RefinerSimd, AppendRunBlocksMatchesScalar) {
  std::mt19937 rng(5);
  std::normal_distribution<float> g(0.f, 1.f);
  const int cols = 37;
  // The image row at the end of its allocation, so that a read past the row would leave it (ASan).
  std::vector<float> row(cols), sb_row(cols);
  for (int trial = 0; trial < 400; ++trial) {
    for (float& x : row) x = g(rng);
    for (float& x : sb_row) x = g(rng);
    const int from = static_cast<int>(rng() % cols), len = 1 + static_cast<int>(rng() % (cols - from));
    const int rel = static_cast<int>(rng() % 41) - 20;
    const float fr = static_cast<float>(static_cast<int>(rng() % 21) - 10);
    const bool with_sb = trial % 2 == 0;
    const std::size_t room = static_cast<std::size_t>(len) + 7;
    std::vector<float> a[5], b[5];
    for (int q = 0; q < 5; ++q) a[q].assign(room, -99.f), b[q].assign(room, -99.f);
    const RunOut oa{a[0].data(), a[1].data(), a[2].data(), a[3].data(), with_sb ? a[4].data() : nullptr};
    const RunOut ob{b[0].data(), b[1].data(), b[2].data(), b[3].data(), with_sb ? b[4].data() : nullptr};
    append_run_scalar(oa, row.data(), with_sb ? sb_row.data() : nullptr, fr, rel, from, len);
    append_run_blocks(ob, row.data(), with_sb ? sb_row.data() : nullptr, fr, rel, from, len, cols);
    for (int q = 0; q < 5; ++q)
      for (int k = 0; k < len; ++k)
        ASSERT_EQ(a[q][static_cast<std::size_t>(k)], b[q][static_cast<std::size_t>(k)])
            << "output " << q << ", pixel " << k << " of a run of " << len << " from column " << from;
    if (!with_sb) {
      for (float x : b[4]) ASSERT_EQ(x, -99.f) << "the standard error was written without one";
    }
  }
}

TEST(RefinerSimd, RayEdgesMatchScalarBitForBit) {
  if (!cpu_has_avx2()) GTEST_SKIP() << "no AVX2 on this CPU: its path is not compared";
  std::mt19937 rng(11);
  const int rows = 61, cols = 70;
  // A smooth bright disc (and its neighbours' parts) on noise, so that the rays cross the half level at
  // various distances; random centres, some near the border (clamped samples: inside false).
  std::vector<float> img(static_cast<std::size_t>(rows) * cols);
  std::uniform_real_distribution<double> ur(0.0, 1.0);
  std::normal_distribution<float> g(0.f, 0.05f);
  int compared = 0;
  for (int trial = 0; trial < 300; ++trial) {
    const double cr = ur(rng) * (rows - 1), cc = ur(rng) * (cols - 1), R = 3 + 10 * ur(rng);
    for (int r = 0; r < rows; ++r)
      for (int c = 0; c < cols; ++c) {
        const double rho = std::hypot(r - cr, c - cc);
        img[static_cast<std::size_t>(r) * cols + c] = static_cast<float>(1 / (1 + std::exp(1.7 * (rho - R)))) + g(rng);
      }
    const RayImage im{img.data(), static_cast<std::size_t>(cols), rows, cols};
    const double row = cr + ur(rng) - 0.5, col = cc + ur(rng) - 0.5, rmax = 0.7 * 2 * R + 3 * ur(rng);
    const bool inside = row - rmax >= 0 && row + rmax <= rows - 1.001 && col - rmax >= 0 && col + rmax <= cols - 1.001;
    const float half = static_cast<float>(0.3 + 0.4 * ur(rng));
    double a[8], b[8];
    ray_edges_scalar(im, inside, row, col, rmax, half, a);
    ray_edges_avx2(im, inside, row, col, rmax, half, b);
    for (int k = 0; k < 8; ++k) {
      std::uint64_t x, y;
      std::memcpy(&x, &a[k], 8), std::memcpy(&y, &b[k], 8);
      ASSERT_EQ(x, y) << "ray " << k << " from (" << row << ", " << col << "), rmax " << rmax << ", inside "
                      << inside << ": " << a[k] << " vs " << b[k];
    }
    compared += inside ? 1 : 1000;
  }
  // Both kinds of rays were compared: whole rays inside the image and clamped ones.
  EXPECT_GT(compared % 1000, 10);
  EXPECT_GT(compared / 1000, 10);
}
