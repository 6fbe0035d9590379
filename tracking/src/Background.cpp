#include "granflow/tracking/Background.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <cmath>
#include <cstdint>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "granflow/schema/Error.hpp"
#include "granflow/tracking/ImageSequence.hpp"

namespace granflow::tracking {

const char* to_string(Polarity p) {
  return p == Polarity::DarkOnBright ? "dark_on_bright" : "bright_on_dark";
}
const char* to_string(BackgroundMethod m) {
  switch (m) {
    case BackgroundMethod::Temporal:
      return "temporal";
    case BackgroundMethod::Spatial:
      return "spatial";
    case BackgroundMethod::File:
      return "file";
    case BackgroundMethod::None:
      return "none";
  }
  return "?";
}

std::optional<BackgroundMethod> background_method_from_string(const std::string& s) {
  for (BackgroundMethod m : {BackgroundMethod::Temporal, BackgroundMethod::Spatial, BackgroundMethod::File,
                             BackgroundMethod::None})
    if (s == to_string(m)) return m;
  return std::nullopt;
}

// Smallest background brightness used as a divisor (fraction of full scale): darker pixels are outside the
// sheet or masked, and give feature 0 instead of amplified noise.
static constexpr float kMinBackground = 0.02f;

Background::Background(BackgroundOptions options, Polarity polarity, double diameter_px)
    : options_(std::move(options)), polarity_(polarity), diameter_px_(diameter_px) {
  if (!(options_.percentile >= 50 && options_.percentile <= 100))
    throw InputError("tracking configuration", "background.percentile",
                     fmt::format("{}", options_.percentile),
                     "50 to 100 (a high percentile of each pixel's values: the fluid between particles)");
  if (options_.samples < 3 || options_.samples > 100000)
    throw InputError("tracking configuration", "background.samples", fmt::format("{}", options_.samples),
                     "3 to 100000 frames");
  if (!(options_.radius_px >= 0) || !std::isfinite(options_.radius_px))
    throw InputError("tracking configuration", "background.radius_px", fmt::format("{}", options_.radius_px),
                     ">= 0 px (0: 0.75 particle diameters)");
  if (!(diameter_px > 0))
    throw InputError("tracking configuration", "px_per_d", fmt::format("{}", diameter_px), "> 0");
  if (options_.method == BackgroundMethod::File && options_.file.empty())
    throw InputError("tracking configuration", "background.file", "(empty)",
                     "the path of a background image");
}

void Background::prepare(const std::vector<cv::Mat>& frames) {
  if (options_.method != BackgroundMethod::Temporal) return;
  if (frames.empty()) throw InputError("background", "frames", "none", "at least one frame");
  const int rows = frames[0].rows, cols = frames[0].cols, n = static_cast<int>(frames.size());
  const double pct = polarity_ == Polarity::DarkOnBright ? options_.percentile : 100 - options_.percentile;
  const int k = std::clamp(static_cast<int>(std::lround(pct / 100.0 * (n - 1))), 0, n - 1);
  background_.create(rows, cols, CV_32F);
  std::vector<float> v(n);
  for (int r = 0; r < rows; ++r) {
    float* out = background_.ptr<float>(r);
    for (int c = 0; c < cols; ++c) {
      for (int i = 0; i < n; ++i) v[i] = frames[i].ptr<float>(r)[c];
      std::nth_element(v.begin(), v.begin() + k, v.end());
      out[c] = v[k];
    }
  }
  // Pixels covered by a particle in every sampled frame (a slow or static region) still show that particle:
  // a grey-level closing (opening for bright-on-dark) with a disc larger than a particle replaces such holes
  // by the fluid around them.
  // Only holes are filled: pixels more than 25 % darker (dark-on-bright; brighter for bright-on-dark) than
  // the closing -- a particle's level, not the gentle change of the illumination, which the closing itself
  // does not follow near the image border.
  const double radius = options_.radius_px > 0 ? options_.radius_px : 0.75 * diameter_px_;
  const int kc = 2 * static_cast<int>(std::ceil(radius)) + 1;
  cv::Mat closed;
  const bool dark = polarity_ == Polarity::DarkOnBright;
  cv::morphologyEx(background_, closed, dark ? cv::MORPH_CLOSE : cv::MORPH_OPEN,
                   cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(kc, kc)), cv::Point(-1, -1), 1,
                   cv::BORDER_REFLECT);
  cv::Mat hole(rows, cols, CV_8U, cv::Scalar(0));
  for (int r = 0; r < rows; ++r) {
    const float* b = background_.ptr<float>(r);
    const float* c = closed.ptr<float>(r);
    std::uint8_t* h = hole.ptr<std::uint8_t>(r);
    for (int x = 0; x < cols; ++x)
      h[x] = (dark ? b[x] < 0.75f * c[x] : b[x] > c[x] + 0.25f * (1.f - c[x])) ? 255 : 0;
  }
  // The hole's blurred rim too: grow the mask by 0.15 d.
  const int g = 2 * static_cast<int>(std::ceil(0.15 * diameter_px_)) + 1;
  cv::dilate(hole, hole, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(g, g)));
  closed.copyTo(background_, hole);
  if (polarity_ == Polarity::DarkOnBright) {
    cv::max(background_, kMinBackground, background_);
    inverse_ = 1.0 / background_;
  }
}

void Background::prepare(const ImageSequence& seq) {
  if (options_.method == BackgroundMethod::File) {
    ImageSequence one(options_.file);
    background_ = one.read(0);
    if (background_.size() != seq.frame_size())
      throw InputError(
          options_.file, "background image size", fmt::format("{} x {}", background_.cols, background_.rows),
          fmt::format("the frames' size, {} x {} px", seq.frame_size().width, seq.frame_size().height));
    if (polarity_ == Polarity::DarkOnBright) {
      cv::max(background_, kMinBackground, background_);
      inverse_ = 1.0 / background_;
    }
    return;
  }
  if (options_.method != BackgroundMethod::Temporal) return;
  const std::size_t n = seq.size(), m = std::min<std::size_t>(n, static_cast<std::size_t>(options_.samples));
  std::vector<cv::Mat> frames;
  frames.reserve(m);
  // An unreadable frame (damaged, other size or depth) is left out of the sample, as the tracker leaves it
  // out of the sequence (a gap; issue 17). ImageSequence throws when no frame at all can be read.
  for (std::size_t i = 0; i < m; ++i) {
    try {
      frames.push_back(seq.read(m > 1 ? i * (n - 1) / (m - 1) : 0));
    } catch (const InputError&) {
    }
  }
  if (frames.empty()) {
    (void)seq.frame_size();  // throws "has no readable frame" when none can be read
    for (std::size_t k = 0; k < n && frames.empty(); ++k) {
      try {
        frames.push_back(seq.read(k));
      } catch (const InputError&) {
      }
    }
  }
  prepare(frames);
}

void Background::spatial(const cv::Mat& frame, cv::Mat& b) const {
  // Closing (dark-on-bright) = dilation then erosion with a disc larger than a particle: the particles vanish
  // and the fluid's brightness between them remains. Then a box blur of the same size smooths the noise.
  const double radius = options_.radius_px > 0 ? options_.radius_px : 0.75 * diameter_px_;
  const int k = 2 * static_cast<int>(std::ceil(radius)) + 1;
  const cv::Mat disc = cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(k, k));
  cv::morphologyEx(frame, b, polarity_ == Polarity::DarkOnBright ? cv::MORPH_CLOSE : cv::MORPH_OPEN, disc);
  cv::blur(b, b, cv::Size(k, k), cv::Point(-1, -1), cv::BORDER_REFLECT);
}

double Background::feature_gain() const {
  if (polarity_ == Polarity::DarkOnBright && !inverse_.empty()) return cv::mean(inverse_)[0];
  return 1.0;
}

void Background::feature(const cv::Mat& frame, cv::Mat& out) const {
  CV_Assert(frame.type() == CV_32F);
  const bool dark = polarity_ == Polarity::DarkOnBright;
  switch (options_.method) {
    case BackgroundMethod::None:
      if (dark)
        cv::subtract(1.0, frame, out);
      else
        frame.copyTo(out);
      return;
    case BackgroundMethod::Spatial: {
      cv::Mat b;
      spatial(frame, b);
      if (dark) {
        cv::max(b, kMinBackground, b);
        cv::divide(frame, b, out);
        cv::subtract(1.0, out, out);
      } else
        cv::subtract(frame, b, out);
      return;
    }
    case BackgroundMethod::Temporal:
    case BackgroundMethod::File:
      if (background_.empty()) throw std::logic_error("Background::feature before prepare()");
      if (frame.size() != background_.size())
        throw InputError("background", "frame size", fmt::format("{} x {}", frame.cols, frame.rows),
                         fmt::format("the background's size, {} x {}", background_.cols, background_.rows));
      if (dark) {
        cv::multiply(frame, inverse_, out);
        cv::subtract(1.0, out, out);
      } else
        cv::subtract(frame, background_, out);
      return;
  }
}

}  // namespace granflow::tracking
