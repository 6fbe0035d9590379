#include "GreyPng.hpp"

#include <libdeflate.h>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <vector>

// Why this exists (issue 17, "the whole `granflow track` command within 20 % of its compute"): decoding a
// 512 x 480 16-bit grey PNG through cv::imdecode (libpng, zlib) and Mat::convertTo took ~3.5 ms, more than
// the tracking of the frame; zlib's inflate was half of it, libpng's row handling and the conversion the
// rest. libdeflate (already loaded by OpenCV's libtiff; Debian libdeflate-dev) inflates the same stream in
// ~60 % of zlib's time, and the rows are unfiltered and converted here in one pass (bench/README.md
// "Tracking: the whole command against its compute").
//
// The format (ISO/IEC 15948:2003, the PNG specification): an 8-byte signature, then chunks of
// length (4 bytes, big-endian), type (4), data (length), CRC-32 of type and data (4); IHDR first (width,
// height, bit depth, colour type, compression 0, filter 0, interlace), the image data as the concatenation of
// the IDAT chunks' data, one zlib stream (RFC 1950, Adler-32 at its end) that inflates to `height` rows of a
// filter-type byte followed by width x (bit depth / 8) bytes, 16-bit samples big-endian; IEND last.

namespace granflow::tracking::detail {

namespace {

std::uint32_t be32(const unsigned char* p) {
  return (std::uint32_t{p[0]} << 24) | (std::uint32_t{p[1]} << 16) | (std::uint32_t{p[2]} << 8) | p[3];
}

struct DecompressorDeleter {
  void operator()(libdeflate_decompressor* d) const { libdeflate_free_decompressor(d); }
};

// One decompressor and two buffers per thread (the decode thread and the background's readers), reused from
// frame to frame.
struct Scratch {
  std::unique_ptr<libdeflate_decompressor, DecompressorDeleter> inflater{libdeflate_alloc_decompressor()};
  std::vector<unsigned char> compressed, rows;
};

Scratch& scratch() {
  thread_local Scratch s;
  return s;
}

// The PNG spec.'s Paeth predictor (9.4): of left a, above b and upper-left c, the one closest to a + b - c
// (ties: a, then b).
inline unsigned char paeth(int a, int b, int c) {
  const int p = a + b - c, pa = std::abs(p - a), pb = std::abs(p - b), pc = std::abs(p - c);
  if (pa <= pb && pa <= pc) return static_cast<unsigned char>(a);
  return static_cast<unsigned char>(pb <= pc ? b : c);
}

// Reverses filter `type` on one row of n bytes in place (PNG spec. 9.2): x += a (Sub), b (Up),
// floor((a + b) / 2) (Average), Paeth(a, b, c), a the byte bpp to the left, b the byte above (the previous
// row, already unfiltered; zeros for the first row), c the one above a. False for an unknown type.
bool unfilter(unsigned char type, unsigned char* x, const unsigned char* above, std::size_t n,
              std::size_t bpp) {
  switch (type) {
    case 0:
      return true;
    case 1: {
      std::size_t i = bpp;
#if defined(__SSE2__)
      // 16 bytes at a time: a prefix sum of the block's bytes at lag bpp (shifted adds, lags bpp, 2 bpp,
      // 4 bpp, 8 bpp, modulo 256 per byte as the scalar loop), plus the last pixel before the block repeated.
      if (bpp <= 2) {
        for (i = 0; i + 16 <= n; i += 16) {
          __m128i v = _mm_loadu_si128(reinterpret_cast<const __m128i*>(x + i));
          if (bpp == 1) {
            v = _mm_add_epi8(v, _mm_slli_si128(v, 1));
            v = _mm_add_epi8(v, _mm_slli_si128(v, 2));
          } else {
            v = _mm_add_epi8(v, _mm_slli_si128(v, 2));
          }
          v = _mm_add_epi8(v, _mm_slli_si128(v, 4));
          v = _mm_add_epi8(v, _mm_slli_si128(v, 8));
          if (i > 0) {
            std::uint16_t last = 0;
            std::memcpy(&last, x + i - 2, 2);
            v = _mm_add_epi8(v, bpp == 1 ? _mm_set1_epi8(static_cast<char>(x[i - 1]))
                                         : _mm_set1_epi16(static_cast<short>(last)));
          }
          _mm_storeu_si128(reinterpret_cast<__m128i*>(x + i), v);
        }
        i = std::max(i, bpp);
      }
#endif
      for (; i < n; ++i) x[i] = static_cast<unsigned char>(x[i] + x[i - bpp]);
      return true;
    }
    case 2:
      if (above)
        for (std::size_t i = 0; i < n; ++i) x[i] = static_cast<unsigned char>(x[i] + above[i]);
      return true;
    case 3:
      for (std::size_t i = 0; i < n; ++i) {
        const unsigned a = i >= bpp ? x[i - bpp] : 0, b = above ? above[i] : 0;
        x[i] = static_cast<unsigned char>(x[i] + ((a + b) >> 1));
      }
      return true;
    case 4:
      for (std::size_t i = 0; i < n; ++i) {
        const int a = i >= bpp ? x[i - bpp] : 0, b = above ? above[i] : 0,
                  c = above && i >= bpp ? above[i - bpp] : 0;
        x[i] = static_cast<unsigned char>(x[i] + paeth(a, b, c));
      }
      return true;
    default:
      return false;
  }
}

}  // namespace

bool decode_grey_png(const unsigned char* data, std::size_t size, cv::Mat& out, int& bits) {
  static const unsigned char signature[8] = {0x89, 'P', 'N', 'G', 0x0D, 0x0A, 0x1A, 0x0A};
  if (size < 8 + 25 || std::memcmp(data, signature, 8) != 0) return false;
  Scratch& s = scratch();
  if (!s.inflater) return false;
  // Buffers of a huge frame (up to 512 MiB for 2^28 16-bit pixels) are not kept for the thread's lifetime.
  struct Trim {
    Scratch& s;
    ~Trim() {
      constexpr std::size_t kKeep = std::size_t{64} << 20;
      if (s.rows.capacity() > kKeep) std::vector<unsigned char>().swap(s.rows);
      if (s.compressed.capacity() > kKeep) std::vector<unsigned char>().swap(s.compressed);
    }
  } trim{s};
  s.compressed.clear();
  std::uint32_t width = 0, height = 0;
  int depth = 0;
  bool header = false, end = false;
  for (std::size_t at = 8; !end;) {
    if (size - at < 12) return false;  // a chunk runs past the end of the file
    const std::uint32_t n = be32(data + at);
    if (n > 0x7FFFFFFFu || n > size - at - 12) return false;
    const unsigned char* type = data + at + 4;
    const unsigned char* body = type + 4;
    const bool critical = (type[0] & 0x20) == 0;  // PNG spec. 5.4: an upper-case first letter
    // A damaged critical chunk is refused (by libpng, below); a damaged ancillary one is ignored, as libpng
    // ignores it. None of the ancillary chunks changes the grey values but tRNS (checked below).
    const bool intact = libdeflate_crc32(0, type, std::size_t{n} + 4) == be32(body + n);
    if (critical && !intact) return false;
    if (!header) {
      if (std::memcmp(type, "IHDR", 4) != 0 || n != 13) return false;
      width = be32(body), height = be32(body + 4), depth = body[8];
      const int colour = body[9], compression = body[10], filter = body[11], interlace = body[12];
      // At most 2^28 pixels, as ImageSequence allows (it refuses larger ones from this header before).
      if (width == 0 || height == 0 || std::uint64_t{width} * height > (std::uint64_t{1} << 28)) return false;
      if (colour != 0 || (depth != 8 && depth != 16) || compression != 0 || filter != 0 || interlace != 0)
        return false;
      header = true;
    } else if (std::memcmp(type, "IDAT", 4) == 0) {
      s.compressed.insert(s.compressed.end(), body, body + n);
    } else if (std::memcmp(type, "IEND", 4) == 0) {
      end = true;
    } else if (critical || (intact && std::memcmp(type, "tRNS", 4) == 0)) {
      return false;  // PLTE, an unknown critical chunk, or a transparent grey level: libpng decides
    }
    at += std::size_t{n} + 12;
  }
  if (s.compressed.empty()) return false;
  const std::size_t bpp = static_cast<std::size_t>(depth / 8);
  const std::size_t row_bytes = std::size_t{width} * bpp, stride = row_bytes + 1;
  s.rows.resize(stride * height);
  std::size_t inflated = 0;
  if (libdeflate_zlib_decompress(s.inflater.get(), s.compressed.data(), s.compressed.size(), s.rows.data(),
                                 s.rows.size(), &inflated) != LIBDEFLATE_SUCCESS ||
      inflated != s.rows.size())
    return false;
  cv::Mat grey(static_cast<int>(height), static_cast<int>(width), CV_32F);
  // The scale as Mat::convertTo applies it: the double 1/255 or 1/65535 rounded to float, times the sample.
  const float scale = static_cast<float>(depth == 8 ? 1.0 / 255.0 : 1.0 / 65535.0);
  const unsigned char* above = nullptr;
  for (std::uint32_t r = 0; r < height; ++r) {
    unsigned char* row = s.rows.data() + std::size_t{r} * stride;
    unsigned char* x = row + 1;
    if (!unfilter(row[0], x, above, row_bytes, bpp)) return false;
    float* o = grey.ptr<float>(static_cast<int>(r));
    if (depth == 8) {
      for (std::uint32_t c = 0; c < width; ++c) o[c] = static_cast<float>(x[c]) * scale;
    } else {
      std::uint32_t c = 0;
#if defined(__SSE2__)
      // 8 samples at a time: big-endian to native 16 bits, widened to 32, to float (exact below 2^24), times
      // the scale: the scalar loop's float(v) * scale.
      const __m128i zero = _mm_setzero_si128();
      const __m128 k = _mm_set1_ps(scale);
      for (; c + 8 <= width; c += 8) {
        __m128i v = _mm_loadu_si128(reinterpret_cast<const __m128i*>(x + 2 * c));
        v = _mm_or_si128(_mm_slli_epi16(v, 8), _mm_srli_epi16(v, 8));
        _mm_storeu_ps(o + c, _mm_mul_ps(_mm_cvtepi32_ps(_mm_unpacklo_epi16(v, zero)), k));
        _mm_storeu_ps(o + c + 4, _mm_mul_ps(_mm_cvtepi32_ps(_mm_unpackhi_epi16(v, zero)), k));
      }
#endif
      for (; c < width; ++c) o[c] = static_cast<float>((unsigned{x[2 * c]} << 8) | x[2 * c + 1]) * scale;
    }
    above = x;
  }
  out = grey;
  bits = depth;
  return true;
}

}  // namespace granflow::tracking::detail
