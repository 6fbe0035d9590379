#include "granflow/tracking/TruthScore.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <cmath>

#include "granflow/schema/Error.hpp"
#include "granflow/schema/TrajectoryReader.hpp"

namespace granflow::tracking {

std::string TruthScore::describe() const {
  return fmt::format(
      "{} frames; recall {:.4f} ({} of {} well-cut particles), precision {:.4f} ({} of {} detections)\n"
      "position error (row, col): rms {:.4f}, {:.4f} px, bias {:+.4f}, {:+.4f} px, pixel locking {:.4f}, "
      "{:.4f} px "
      "(over {} matches)\n"
      "reported uncertainty: median {:.4f} px, pull rms {:.2f} (1 = honest)\n"
      "links: {:.5f} correct ({} of {}; {} with an unmatched end), {:.5f} of true links found ({} of {})",
      frames, recall(), well_cut_found, well_cut, precision(), true_detections, detections, rms[0], rms[1],
      bias[0], bias[1], locking[0], locking[1], matched, median_sigma, pull_rms, link_accuracy(),
      correct_links, links, unmatched_links, link_recall(), found_links, truth_links);
}

TruthScorer::TruthScorer(double px_per_d, int rows, int cols, double min_section_radius,
                         double match_radius_d)
    : ppd_(px_per_d),
      min_r_(min_section_radius),
      match_(match_radius_d * px_per_d),
      rows_(rows),
      cols_(cols) {}

void TruthScorer::add(std::int64_t frame, std::span<const SheetTruth> truth, std::span<const Detection> det,
                      std::span<const std::int64_t> ids) {
  s_.frames += 1;
  s_.detections += static_cast<std::int64_t>(det.size());
  // Candidate pairs within the match radius, nearest first (a grid of cells of the match radius).
  const double cell = std::max(1.0, match_);
  const int gr = static_cast<int>(rows_ / cell) + 3, gc = static_cast<int>(cols_ / cell) + 3;
  auto key = [&](double r, double c) {
    const int a = std::clamp(static_cast<int>(std::floor(r / cell)) + 1, 0, gr - 1);
    const int b = std::clamp(static_cast<int>(std::floor(c / cell)) + 1, 0, gc - 1);
    return std::pair<int, int>{a, b};
  };
  std::vector<std::vector<int>> grid(static_cast<std::size_t>(gr) * gc);
  for (std::size_t t = 0; t < truth.size(); ++t) {
    auto [a, b] = key(truth[t].row, truth[t].col);
    grid[static_cast<std::size_t>(a) * gc + b].push_back(static_cast<int>(t));
  }
  struct Pair {
    double d2;
    int det, truth;
  };
  std::vector<Pair> pairs;
  for (std::size_t k = 0; k < det.size(); ++k) {
    auto [a, b] = key(det[k].row, det[k].col);
    for (int x = std::max(0, a - 1); x <= std::min(gr - 1, a + 1); ++x)
      for (int y = std::max(0, b - 1); y <= std::min(gc - 1, b + 1); ++y)
        for (int t : grid[static_cast<std::size_t>(x) * gc + y]) {
          const double dr = det[k].row - truth[t].row, dc = det[k].col - truth[t].col, d2 = dr * dr + dc * dc;
          if (d2 <= match_ * match_) pairs.push_back({d2, static_cast<int>(k), t});
        }
  }
  std::sort(pairs.begin(), pairs.end(), [](const Pair& p, const Pair& q) { return p.d2 < q.d2; });
  std::vector<int> det_truth(det.size(), -1), truth_det(truth.size(), -1);
  for (const Pair& p : pairs)
    if (det_truth[p.det] < 0 && truth_det[p.truth] < 0)
      det_truth[p.det] = p.truth, truth_det[p.truth] = p.det;

  for (std::size_t k = 0; k < det.size(); ++k) s_.true_detections += det_truth[k] >= 0;
  for (std::size_t t = 0; t < truth.size(); ++t) {
    const SheetTruth& tr = truth[t];
    const double R = tr.section_radius * ppd_;
    const bool inside =
        tr.row - R >= -0.5 && tr.row + R <= rows_ - 0.5 && tr.col - R >= -0.5 && tr.col + R <= cols_ - 0.5;
    if (tr.section_radius < min_r_ || !inside) continue;
    s_.well_cut += 1;
    const int k = truth_det[t];
    if (k < 0) continue;
    s_.well_cut_found += 1;
    s_.matched += 1;
    const double e[2] = {det[k].row - tr.row, det[k].col - tr.col};
    const double sig[2] = {det[k].sigma_row, det[k].sigma_col};
    const double sub[2] = {tr.row - std::floor(tr.row + 0.5) + 0.5, tr.col - std::floor(tr.col + 0.5) + 0.5};
    for (int a = 0; a < 2; ++a) {
      sum_e[a] += e[a], sum_e2[a] += e[a] * e[a];
      if (sig[a] > 0) sum_pull2 += (e[a] / sig[a]) * (e[a] / sig[a]);
      const int bin = std::clamp(static_cast<int>(sub[a] * kBins), 0, kBins - 1);
      lock_sum[a][bin] += e[a], lock_n[a][bin] += 1;
    }
    sigmas_.push_back(0.5 * (sig[0] + sig[1]));
    errors_.push_back(std::hypot(e[0], e[1]));
  }
  // Links against the previous frame (consecutive frame numbers only), counting every detection: a link is a
  // tracker id present in both frames; it is correct only when both of its detections are matched to the
  // same truth particle, so a link with an end matched to no truth particle (a duplicate detection of one
  // particle, or a false one) is incorrect.
  std::unordered_map<std::int64_t, std::int64_t> id_truth, truth_id;
  if (!ids.empty())
    for (std::size_t k = 0; k < det.size(); ++k) {
      const std::int64_t tid = det_truth[k] >= 0 ? truth[det_truth[k]].id : kUnmatched;
      id_truth[ids[k]] = tid;
      if (tid != kUnmatched) truth_id[tid] = ids[k];
    }
  if (!ids.empty() && frame == prev_frame_ + 1) {
    for (const auto& [id, tid] : id_truth) {
      auto it = prev_id_truth_.find(id);
      if (it == prev_id_truth_.end()) continue;
      s_.links += 1;
      const bool unmatched = tid == kUnmatched || it->second == kUnmatched;
      s_.unmatched_links += unmatched;
      s_.correct_links += !unmatched && it->second == tid;
    }
    for (const auto& [tid, id] : truth_id) {
      auto it = prev_truth_id_.find(tid);
      if (it == prev_truth_id_.end()) continue;
      s_.truth_links += 1;
      s_.found_links += it->second == id;
    }
  }
  prev_frame_ = frame;
  prev_id_truth_ = std::move(id_truth);
  prev_truth_id_ = std::move(truth_id);
}

TruthScore TruthScorer::score() const {
  TruthScore s = s_;
  if (s.matched > 0) {
    const double n = static_cast<double>(s.matched);
    for (int a = 0; a < 2; ++a) {
      s.bias[a] = sum_e[a] / n;
      s.rms[a] = std::sqrt(sum_e2[a] / n);
      double lo = 1e300, hi = -1e300;
      for (int b = 0; b < kBins; ++b)
        if (lock_n[a][b] > 0)
          lo = std::min(lo, lock_sum[a][b] / lock_n[a][b]), hi = std::max(hi, lock_sum[a][b] / lock_n[a][b]);
      s.locking[a] = hi >= lo ? 0.5 * (hi - lo) : 0;
    }
    s.rms_total = std::hypot(s.rms[0], s.rms[1]);
    s.pull_rms = std::sqrt(sum_pull2 / (2 * n));
    std::vector<double> v = sigmas_;
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
    s.median_sigma = v[v.size() / 2];
    std::vector<double> e = errors_;
    std::sort(e.begin(), e.end());
    s.error_p50 = e[e.size() / 2];
    s.error_p99 = e[std::min(e.size() - 1, static_cast<std::size_t>(0.99 * static_cast<double>(e.size())))];
  }
  return s;
}

std::unordered_map<std::int64_t, std::vector<SheetTruth>> read_render_truth(const std::string& path,
                                                                            const Calibration& camera) {
  schema::TrajectoryReader rd(path);
  const schema::Metadata& m = rd.metadata();
  if (m.source != schema::Source::Rendered || !m.fields.quality || m.axes != camera.plane)
    throw InputError(
        path, "source / measured_axes / quality",
        fmt::format("{} / {} / {}", schema::to_string(m.source), schema::to_string(m.axes),
                    m.fields.quality ? "present" : "absent"),
        fmt::format("a truth.h5 written by granflow render for a {} sheet", schema::to_string(camera.plane)));
  // The truth is in d (a render's); scoring places it in the images through this calibration, so the
  // calibration must be in d as well (px per d), not another unit.
  if (camera.unit != m.length_unit || !camera.laser_sheet)
    throw InputError(path, "length_unit", m.length_unit,
                     fmt::format("the tracking calibration's unit (now {}{}): score a render's truth with "
                                 "its render.yaml's calibration",
                                 camera.unit, camera.laser_sheet ? "" : ", no laser sheet"));
  std::unordered_map<std::int64_t, std::vector<SheetTruth>> truth;
  for (std::size_t k = 0; k < rd.frame_count(); ++k) {
    const schema::Frame f = rd.read_frame(k);
    auto& v = truth[f.index];
    for (std::size_t i = 0; i < f.size(); ++i) {
      const auto rc = camera.to_image(f.position[2 * i], f.position[2 * i + 1]);
      v.push_back({f.id[i], rc[0], rc[1], f.quality[i], f.diameter.empty() ? 0.5 : 0.5 * f.diameter[i]});
    }
  }
  return truth;
}

}  // namespace granflow::tracking
