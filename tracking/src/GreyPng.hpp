#pragma once
// The fast path of ImageSequence for the images a laser-sheet camera writes (and `granflow render` makes):
// grey PNGs of 8 or 16 bits. Internal to the tracking library.

#include <cstddef>

#include <opencv2/core.hpp>

namespace granflow::tracking::detail {

// Decodes a grey (colour type 0) PNG of bit depth 8 or 16, not interlaced, straight into `out` as CV_32F in
// [0, 1] (v / 255, v / 65535: the values cv::imdecode then Mat::convertTo give, bit for bit); `bits` is set
// to 8 or 16. Every chunk's CRC-32 and the zlib stream's Adler-32 are checked (libdeflate); the rows are
// unfiltered (PNG spec. 9.2: None, Sub, Up, Average, Paeth) and converted one at a time, with no 8/16-bit
// image buffer and no second pass.
// Returns false, with `out` untouched, for anything it does not take whole: another colour type or depth,
// interlacing, a tRNS or PLTE chunk, an unknown critical chunk, a failed checksum, data that do not inflate
// to exactly the image's rows, a bad filter byte. The caller then decodes the file with libpng through
// OpenCV, which gives today's result or error for it.
bool decode_grey_png(const unsigned char* data, std::size_t size, cv::Mat& out, int& bits);

}  // namespace granflow::tracking::detail
