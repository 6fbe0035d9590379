// Reading laser-sheet image sequences (OpenCV underneath) and writing images safely.
//
// A sequence is named by one string:
//   - a folder: every image file in it (png, tif, tiff, bmp, pgm, jpg, jpeg) whose name ends in a number
//     before the extension (img_00012.png); frames are ordered by that number, which is the camera frame
//     number;
//   - a printf pattern with one integer conversion (frames/img_%05d.png): the files that exist, numbered;
//   - a video file (avi, mp4, mkv, mov): frames numbered 0, 1, 2, ... in order.
// Numbers absent between the first and last frame are gaps (missing()), never an error.
// Every frame is returned as a single-channel CV_32F image with values in [0, 1] (8-bit / 255, 16-bit /
// 65535; colour images converted to grey, noted in warnings()). A file that cannot be decoded, is empty, is
// truncated, has more than 2^28 pixels (from its header, before decoding), or has another size or bit depth
// than the first readable frame is an InputError naming that file (the tracker makes such a frame a gap).
// The first frame that can be read (frame 0 unless it is damaged) fixes the size and the depth; a sequence
// with no readable frame is an InputError naming the sequence.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace granflow::tracking {

class ImageSequence {
 public:
  // Throws InputError(spec, ...) for a folder without numbered images, a pattern matching no file, an
  // unreadable video, or an unsupported extension.
  explicit ImageSequence(const std::string& spec);
  ~ImageSequence();
  ImageSequence(ImageSequence&&) noexcept;
  ImageSequence& operator=(ImageSequence&&) noexcept;

  std::size_t size() const;                        // frames present
  std::int64_t frame_number(std::size_t k) const;  // camera frame number of the k-th present frame
  const std::string& name(std::size_t k) const;    // file name (video: "<file>#<n>")
  std::vector<std::int64_t> missing() const;       // frame numbers absent between first and last
  bool is_video() const;
  const std::vector<std::string>& inputs() const;  // files the frames come from (provenance)

  // Size (rows, cols) and bit depth (8, 16, or 32 for float) of the first readable frame (found once).
  cv::Size frame_size() const;
  int bit_depth() const;

  // The k-th present frame, CV_32F in [0, 1]. Sequential reading of a video is efficient; random access
  // seeks. Throws InputError naming the file for an undecodable, empty, truncated or too large frame, or one
  // of another size or bit depth than the first readable frame.
  cv::Mat read(std::size_t k) const;

  const std::vector<std::string>& warnings() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Writes a CV_8U or CV_16U single-channel image to `path` (format from the extension: png, tif, tiff, pgm)
// via "<path>.partial" and a rename, so a crash never leaves a half-written image. Throws RuntimeFailure on
// an I/O error and InputError for an unsupported extension or depth.
void write_image_atomic(const std::string& path, const cv::Mat& image);

}  // namespace granflow::tracking
