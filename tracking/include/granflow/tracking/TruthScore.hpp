// Scoring a tracker against the ground truth of the virtual laser sheet (VirtualSheet.hpp), in pixels:
// position error and bias per image axis, pixel locking, recall and precision of the detections, the fraction
// of correct links, and whether the reported uncertainties are honest (the pull: error / reported sigma).
//
// Matching: in each frame every detection is matched to the nearest truth particle within match_radius (one
// to one, nearest pairs first). Position statistics use the "well-cut" particles: truth with cross-section
// radius >= min_section_radius (d) whose disc lies inside the image. Recall counts well-cut truth with a
// match; precision counts detections matched to any truth particle (a small cut of a real particle is not a
// false detection). A link is a trajectory id present in consecutive frames (consecutive frame numbers),
// counting every detection: it is correct when both ends match the same truth particle, and incorrect when
// they match different ones or when either end matches none (a duplicate detection of one particle, or a
// false detection), so double detections linked into tracks of their own lower the link score.
#pragma once

#include <cstdint>
#include <limits>
#include <span>
#include <string>
#include <unordered_map>
#include <vector>

#include "granflow/tracking/Detection.hpp"
#include "granflow/tracking/VirtualSheet.hpp"

namespace granflow::tracking {

struct TruthScore {
  std::int64_t frames = 0;
  std::int64_t well_cut = 0, well_cut_found = 0;     // recall = found / well_cut
  std::int64_t detections = 0, true_detections = 0;  // precision = true / detections
  std::int64_t matched = 0;                          // well-cut matches used for the position statistics
  double rms[2] = {0, 0}, bias[2] = {0, 0};          // px, (row, col)
  double rms_total = 0;                              // px, sqrt(rms_row^2 + rms_col^2)
  double error_p50 = 0, error_p99 = 0;               // px, median and 99th percentile of |error| (outliers)
  double locking[2] = {0, 0};  // px: half the peak-to-peak of the mean error versus the sub-pixel position
  double pull_rms = 0;         // rms of error / reported sigma over both axes (1 = honest uncertainties)
  double median_sigma = 0;     // px, median reported sigma (mean of both axes)
  std::int64_t links = 0, correct_links = 0;      // links made by the tracker, between any two detections
  std::int64_t unmatched_links = 0;               // of those, links with an end matched to no truth particle
  std::int64_t truth_links = 0, found_links = 0;  // truth particles matched in consecutive frames / linked
  double recall() const { return well_cut ? double(well_cut_found) / well_cut : 0; }
  double precision() const { return detections ? double(true_detections) / detections : 0; }
  double link_accuracy() const { return links ? double(correct_links) / links : 0; }
  double link_recall() const { return truth_links ? double(found_links) / truth_links : 0; }
  std::string describe() const;  // a few lines, for logs
};

class TruthScorer {
 public:
  // px_per_d converts min_section_radius; image size (rows, cols) decides which discs are inside.
  TruthScorer(double px_per_d, int rows, int cols, double min_section_radius = 0.4,
              double match_radius_d = 0.25);

  // One frame: its truth, its detections and their trajectory ids (may be empty: no link statistics).
  void add(std::int64_t frame_number, std::span<const SheetTruth> truth,
           std::span<const Detection> detections, std::span<const std::int64_t> ids = {});

  TruthScore score() const;

 private:
  double ppd_, min_r_, match_;
  int rows_, cols_;
  TruthScore s_;
  double sum_e[2] = {0, 0}, sum_e2[2] = {0, 0}, sum_pull2 = 0;
  static constexpr int kBins = 10;
  double lock_sum[2][kBins] = {}, lock_n[2][kBins] = {};
  std::vector<double> sigmas_, errors_;
  // previous frame: tracker id -> truth id of the matched detection; truth id -> tracker id
  std::int64_t prev_frame_ = -2;
  // (kUnmatched: the detection matched no truth particle)
  static constexpr std::int64_t kUnmatched = std::numeric_limits<std::int64_t>::min();
  std::unordered_map<std::int64_t, std::int64_t> prev_id_truth_, prev_truth_id_;
};

// The ground truth of a render (truth.h5 written by render_sequence) by frame number, in pixels of `camera`.
// Throws InputError unless the file is a rendered two-axis file of the camera's sheet plane with its quality
// (cross-section radius) field.
std::unordered_map<std::int64_t, std::vector<SheetTruth>> read_render_truth(const std::string& path,
                                                                            const Calibration& camera);

}  // namespace granflow::tracking
