// Tracking accuracy and speed against the ground truth of the virtual laser sheet (bench/README.md
// "Tracking").
//
//   bench_tracking SIMULATION.h5 WORK_DIR [FRAMES]
//
// SIMULATION.h5: a dense flowing packing (bench/tracking_bench.sh makes one from
// bench/tracking/flow-silo.yaml). For three noise levels (clean 16-bit, SNR 20 and SNR 5 in 8 bits) it
// renders FRAMES images of the paper's camera (512 x 480 px, 20 px per d, sheet 0.05 d thick) at the
// experiment's drift (a mean drop of 0.01 d = 0.2 px per image), tracks them with each refinement option and
// scores them against the truth: RMS error, bias and pixel locking per axis, recall (cross-section radius >=
// 0.4 d) and precision, the honesty of the reported uncertainties, correct links, and the time per frame on
// one core. Then linking at 8 px per image: (a) the DEM itself near the orifice sampled every 0.4 d of drop
// (real relative motions, few frames; six sheets), with the oracle bound of a perfect local predictor on the
// same detections, and (b) the packing seen by a camera sliding up by 7.75 px per image
// over the slow flow (8 px per image of apparent drift with the DEM's own structure, many particles entering
// and leaving). Prints a Markdown report and writes it to WORK_DIR/tracking-bench.md.
#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <unordered_map>
#include <vector>

#include <opencv2/core.hpp>

#include "granflow/schema/TrajectoryReader.hpp"
#include "granflow/tracking/ImageSequence.hpp"
#include "granflow/tracking/Linker.hpp"
#include "granflow/tracking/Tracker.hpp"
#include "granflow/tracking/TruthScore.hpp"
#include "granflow/tracking/VirtualSheet.hpp"

using namespace granflow;
using namespace granflow::tracking;
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

namespace {

struct Option {
  std::string name;
  Refinement method;
  int centroid_iterations, sweeps;
};

using Truths = std::unordered_map<std::int64_t, std::vector<SheetTruth>>;

struct Result {
  TruthScore score;
  double ms_process = 0, ms_read = 0;  // per frame
  double edge_width = 0;
};

// Tracks the images of a render folder with `config` and scores them.
Result run(const std::string& dir, const TrackingConfig& config, const Truths& truth) {
  ImageSequence seq((fs::path(dir) / "img_%05d.png").string());
  FrameTracker ft(config);
  ft.background().prepare(seq);
  Linker linker(config.link);
  const cv::Size size = seq.frame_size();
  TruthScorer scorer(config.calibration.px_per_d, size.height, size.width);
  double read = 0, process = 0;
  for (std::size_t k = 0; k < seq.size(); ++k) {
    auto t0 = Clock::now();
    const cv::Mat img = seq.read(k);
    auto t1 = Clock::now();
    const Detections det = ft.process(img);
    const auto ids = linker.push(seq.frame_number(k), det);
    auto t2 = Clock::now();
    read += std::chrono::duration<double>(t1 - t0).count();
    process += std::chrono::duration<double>(t2 - t1).count();
    scorer.add(seq.frame_number(k), truth.at(seq.frame_number(k)), det, ids);
  }
  Result r;
  r.score = scorer.score();
  r.ms_process = 1e3 * process / seq.size();
  r.ms_read = 1e3 * read / seq.size();
  r.edge_width = ft.refiner().edge_width();
  return r;
}

// Labels each detection with the id of the truth particle it is matched to, or -1: one to one, nearest
// pairs first, within 0.25 d (TruthScorer's matching), so the twin of a double detection is unlabelled.
std::vector<std::int64_t> truth_labels(const Detections& d, const std::vector<SheetTruth>& t) {
  struct Pair {
    double d2;
    std::size_t det, truth;
  };
  std::vector<Pair> pairs;
  for (std::size_t a = 0; a < d.size(); ++a)
    for (std::size_t b = 0; b < t.size(); ++b) {
      const double d2 =
          (d[a].row - t[b].row) * (d[a].row - t[b].row) + (d[a].col - t[b].col) * (d[a].col - t[b].col);
      if (d2 <= 25) pairs.push_back({d2, a, b});  // (0.25 d)^2 in px^2
    }
  std::sort(pairs.begin(), pairs.end(), [](const Pair& p, const Pair& q) { return p.d2 < q.d2; });
  std::vector<std::int64_t> lab(d.size(), -1);
  std::vector<char> taken(t.size(), 0);
  for (const Pair& p : pairs)
    if (lab[p.det] < 0 && !taken[p.truth]) lab[p.det] = t[p.truth].id, taken[p.truth] = 1;
  return lab;
}

// One link between detections: the image row it starts from, and whether both ends are the same particle
// (a link with an unlabelled end, a double or false detection, is not: links count every detection).
struct LinkRecord {
  double row;
  bool correct;
};

// The links of image f -> f + 1 given each image's trajectory ids.
void record_links(const Detections& da, const std::vector<std::int64_t>& la,
                  const std::vector<std::int64_t>& lb, const std::vector<std::int64_t>& ia,
                  const std::vector<std::int64_t>& ib, std::vector<LinkRecord>& out) {
  std::unordered_map<std::int64_t, std::size_t> at;
  for (std::size_t a = 0; a < ia.size(); ++a) at[ia[a]] = a;
  for (std::size_t b = 0; b < ib.size(); ++b) {
    auto it = at.find(ib[b]);
    if (it == at.end()) continue;
    out.push_back({da[it->second].row, la[it->second] >= 0 && la[it->second] == lb[b]});
  }
}

// The oracle bound of linking on a tracker's detections: each detection of image f is moved by the mean true
// displacement, f -> f + 1, of the 4 particles nearest to it that are seen in both images (not its own
// particle: a perfect local field, which no tracker has), and linked to image f + 1's detections with the
// same cost, penalty and exact assignment (the Linker without its own predictor).
std::vector<LinkRecord> oracle_links(const std::vector<Detections>& det,
                                     const std::vector<std::vector<SheetTruth>>& truth, LinkerOptions lo) {
  lo.predict = false;
  std::vector<LinkRecord> links;
  for (std::size_t f = 0; f + 1 < det.size(); ++f) {
    const auto la = truth_labels(det[f], truth[f]), lb = truth_labels(det[f + 1], truth[f + 1]);
    std::unordered_map<std::int64_t, const SheetTruth*> next;
    for (const SheetTruth& x : truth[f + 1]) next[x.id] = &x;
    struct Moved {
      std::int64_t id;
      double r, c, dr, dc;
    };
    std::vector<Moved> both;
    for (const SheetTruth& x : truth[f])
      if (auto it = next.find(x.id); it != next.end())
        both.push_back({x.id, x.row, x.col, it->second->row - x.row, it->second->col - x.col});
    Detections pred = det[f];
    for (std::size_t a = 0; a < pred.size(); ++a) {
      std::vector<std::pair<double, std::size_t>> near;
      for (std::size_t m = 0; m < both.size(); ++m)
        if (both[m].id != la[a])
          near.push_back({std::hypot(both[m].r - pred[a].row, both[m].c - pred[a].col), m});
      const std::size_t k = std::min<std::size_t>(4, near.size());
      std::partial_sort(near.begin(), near.begin() + static_cast<std::ptrdiff_t>(k), near.end());
      double sr = 0, sc = 0;
      for (std::size_t m = 0; m < k; ++m) sr += both[near[m].second].dr, sc += both[near[m].second].dc;
      if (k > 0) pred[a].row += sr / k, pred[a].col += sc / k;
    }
    Linker linker(lo);
    const auto ia = linker.push(0, pred), ib = linker.push(1, det[f + 1]);
    record_links(det[f], la, lb, ia, ib, links);
  }
  return links;
}

TrackingConfig config_for(const std::string& render_yaml) {
  std::ifstream in(render_yaml);
  std::stringstream ss;
  ss << in.rdbuf();
  return parse_tracking_config(ss.str(), render_yaml);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: bench_tracking SIMULATION.h5 WORK_DIR [FRAMES]\n");
    return 2;
  }
  const std::string sim = argv[1], work = argv[2];
  const std::int64_t frames = argc > 3 ? std::atoll(argv[3]) : 100;
  fs::create_directories(work);
  std::string md;
  auto out = [&](const std::string& s) {
    md += s;
    std::fputs(s.c_str(), stdout);
    std::fflush(stdout);
  };
  try {
    // The paper's camera on the steady part of the flow (from 8.5 tau; see bench/README.md), sheet at y = 3.5
    // d.
    SheetImaging base;
    base.camera.px_per_d = 20;
    base.camera.sheet = {3.5, 0.05};
    base.camera.x_at_origin = 36, base.camera.h_at_origin = 1.2;
    base.rows = 480, base.cols = 512;
    RenderTiming timing;
    timing.start = 8.5;
    timing.frames = frames;
    timing.interval_drop = 0.01;

    const std::vector<Option> options = {
        {"centroid, 3 iterations", Refinement::Centroid, 3, 1},
        {"centroid, converged (<= 10 iterations)", Refinement::Centroid, 10, 1},
        {"least squares, 1 sweep", Refinement::LeastSquares, 2, 1},
        {"least squares, 2 sweeps (default)", Refinement::LeastSquares, 2, 2},
        {"least squares, 3 sweeps", Refinement::LeastSquares, 2, 3},
    };
    struct Level {
      const char* name;
      double snr;
      int bits;
    };
    const std::vector<Level> levels = {
        {"clean (16-bit, no noise)", 0, 16}, {"SNR 20 (8-bit)", 20, 8}, {"SNR 5 (8-bit)", 5, 8}};

    out(fmt::format("## Tracking accuracy and speed: {} images of {} x {} px per noise level\n\n", frames,
                    base.cols, base.rows));
    out(fmt::format(
        "Simulation `{}`, sheet y = {} d (thickness {} d), window x in [{}, {}] d, z in [{}, {}] d, "
        "drift 0.01 d = 0.2 px per image. Errors in px; time per frame on one core (background "
        "correction, detection, refinement, linking; decoding the PNG is extra).\n\n",
        sim, base.camera.sheet.position, base.camera.sheet.thickness, 36 - 23.95, 36, 1.2, 1.2 + 25.55));
    out("| noise | refinement | rms row / col | abs error median / 99 % | bias row / col | locking row / col "
        "| "
        "recall | precision | pull rms | links correct | ms / frame | frames/s |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for (const Level& lv : levels) {
      SheetImaging im = base;
      im.snr = lv.snr;
      im.bit_depth = lv.bits;
      const std::string dir = (fs::path(work) / fmt::format("snr{}", lv.snr)).string();
      const RenderSummary rs = render_sequence(sim, im, timing, dir);
      const TrackingConfig cfg0 = config_for(dir + "/render.yaml");
      const Truths truth = read_render_truth(rs.truth_path, cfg0.calibration);
      Result last;
      for (const Option& op : options) {
        TrackingConfig cfg = cfg0;
        cfg.refine.method = op.method;
        cfg.refine.centroid_iterations = op.centroid_iterations;
        cfg.refine.sweeps = op.sweeps;
        const Result r = run(dir, cfg, truth);
        const TruthScore& s = r.score;
        out(fmt::format(
            "| {} | {} | {:.4f} / {:.4f} | {:.4f} / {:.4f} | {:+.4f} / {:+.4f} | {:.4f} / {:.4f} | {:.4f} | "
            "{:.4f} | {:.2f} | {:.5f} | {:.2f} | {:.0f} |\n",
            lv.name, op.name, s.rms[0], s.rms[1], s.error_p50, s.error_p99, s.bias[0], s.bias[1],
            s.locking[0], s.locking[1], s.recall(), s.precision(), s.pull_rms, s.link_accuracy(),
            r.ms_process, 1e3 / r.ms_process));
        last = r;
      }
      out(fmt::format(
          "| | ({:.0f} particles visible per image, {:.0f} well-cut; PNG decoding {:.2f} ms per frame; "
          "fitted edge width {:.3f} px) | | | | | | | | | | | |\n",
          rs.mean_visible, double(last.score.well_cut) / std::max<std::int64_t>(1, last.score.frames),
          last.ms_read, last.edge_width));
    }

    // Linking at 8 px per image.
    std::string band_table;  // printed after the main table
    out("\n## Linking at 8 px per image (search range 25 px > the 20 px spacing; unlinked penalty L)\n\n");
    out("| sequence | images | links | correct | true links found | largest ambiguous group "
        "|\n|---|---|---|---|---|---|\n");
    {
      // (a) The DEM near the orifice, 0.4 d of mean drop per image, through six sheets (y = 1.5 ... 6.5 d:
      // six independent samples of the same flow), tracked with three linking settings; then the oracle
      // bound on the same detections.
      struct Setting {
        const char* name;
        double penalty, radius_weight;
      };
      const std::vector<Setting> settings = {{"L = 7 px (0.35 d, the default), radius weight 4", 7, 4},
                                             {"L = 5 px (0.25 d), radius weight 4", 5, 4},
                                             {"L = 5 px, radius weight 0 (positions only)", 5, 0}};
      std::vector<std::vector<Detections>> dets;  // per sheet, per image
      std::vector<std::vector<std::vector<SheetTruth>>> truths;
      std::vector<TrackingConfig> cfgs;
      double interval = 0;
      std::int64_t images = 0;
      RenderTiming t;
      t.start = 8.5;
      t.interval_drop = 0.4;  // measured on the first sheet (y = 3.5 d); the others use its interval
      const double sheets[] = {3.5, 1.5, 2.5, 4.5, 5.5, 6.5};  // 3.5 d first: its drop sets the interval
      for (int k = 0; k < 6; ++k) {
        SheetImaging im = base;
        im.snr = 20;
        im.rows = 240, im.cols = 320;
        im.camera.x_at_origin = 12, im.camera.h_at_origin = 6;
        im.camera.sheet.position = sheets[k];
        const std::string dir = (fs::path(work) / fmt::format("orifice-8px-y{}", sheets[k])).string();
        const RenderSummary rs = render_sequence(sim, im, t, dir);
        t.interval_drop = 0, t.interval_tau = rs.interval_tau;
        interval = rs.interval_tau, images += rs.images;
        TrackingConfig cfg = config_for(dir + "/render.yaml");
        cfg.link.search_range = 25;
        const Truths truth = read_render_truth(rs.truth_path, cfg.calibration);
        ImageSequence seq(dir + "/img_%05d.png");
        FrameTracker ft(cfg);
        ft.background().prepare(seq);
        dets.emplace_back(), truths.emplace_back();
        for (std::size_t f = 0; f < seq.size(); ++f) {
          dets.back().push_back(ft.process(seq.read(f)));
          truths.back().push_back(truth.at(seq.frame_number(f)));
        }
        cfgs.push_back(cfg);
      }
      // Links by height above the slit (x = 12 d - row / 20), for the L = 5 px setting and its oracle.
      const std::vector<double> bands = {0, 2, 4, 8, 12};
      auto band_of = [&](double row) {
        const double x = 12 - row / 20;
        for (std::size_t b = 0; b + 1 < bands.size(); ++b)
          if (x < bands[b + 1]) return b;
        return bands.size() - 2;
      };
      std::vector<LinkRecord> tracker5, oracle5;
      for (std::size_t si = 0; si < settings.size(); ++si) {
        const Setting& st = settings[si];
        TruthScore total;
        std::int64_t largest = 0;
        for (std::size_t k = 0; k < dets.size(); ++k) {
          LinkerOptions lo = cfgs[k].link;
          lo.unlinked_penalty = st.penalty, lo.radius_weight = st.radius_weight;
          Linker linker(lo);
          TruthScorer sc(20, 240, 320);
          std::vector<std::int64_t> prev_ids, prev_lab;
          for (std::size_t f = 0; f < dets[k].size(); ++f) {
            const auto fn = static_cast<std::int64_t>(f);
            const auto ids = linker.push(fn, dets[k][f]);
            sc.add(fn, truths[k][f], dets[k][f], ids);
            const auto lab = truth_labels(dets[k][f], truths[k][f]);
            if (si == 1 && f > 0) record_links(dets[k][f - 1], prev_lab, lab, prev_ids, ids, tracker5);
            prev_ids = ids, prev_lab = lab;
          }
          const TruthScore s = sc.score();
          total.links += s.links, total.correct_links += s.correct_links;
          total.truth_links += s.truth_links, total.found_links += s.found_links;
          largest = std::max(largest, linker.stats().largest_group);
        }
        out(fmt::format(
            "| DEM above the orifice (x 0..12 d, z 6..22 d), 6 sheets, {:.3f} tau per image; {} | "
            "{} | {} | {:.5f} | {:.5f} | {} |\n",
            interval, st.name, images, total.links, total.link_accuracy(), total.link_recall(), largest));
      }
      for (const double penalty : {7.0, 5.0}) {
        std::vector<LinkRecord> all;
        for (std::size_t k = 0; k < dets.size(); ++k) {
          LinkerOptions lo = cfgs[k].link;
          lo.unlinked_penalty = penalty;
          const auto r = oracle_links(dets[k], truths[k], lo);
          all.insert(all.end(), r.begin(), r.end());
        }
        const auto correct =
            std::count_if(all.begin(), all.end(), [](const LinkRecord& l) { return l.correct; });
        out(fmt::format(
            "| oracle on the same detections: each predicted by the mean true displacement of its "
            "4 nearest neighbours; L = {:.0f} px, radius weight 4 | {} | {} | {:.5f} | | |\n",
            penalty, images, all.size(), all.empty() ? 0.0 : double(correct) / all.size()));
        if (penalty == 5.0) oracle5 = all;
      }
      // True displacements per image by band (the particles seen in consecutive images).
      std::vector<std::vector<double>> disp(bands.size() - 1);
      for (const auto& sheet : truths)
        for (std::size_t f = 0; f + 1 < sheet.size(); ++f) {
          std::unordered_map<std::int64_t, const SheetTruth*> next;
          for (const SheetTruth& x : sheet[f + 1]) next[x.id] = &x;
          for (const SheetTruth& x : sheet[f])
            if (auto it = next.find(x.id); it != next.end())
              disp[band_of(x.row)].push_back(std::hypot(it->second->row - x.row, it->second->col - x.col));
        }
      band_table += std::string(
          "\nThe same links (L = 5 px, radius weight 4) by height above the slit, with the "
          "oracle's:\n\n"
          "| height above the slit | true displacement per image, median / 90 % | links | correct | "
          "oracle correct |\n|---|---|---|---|---|\n");
      for (std::size_t b = 0; b + 1 < bands.size(); ++b) {
        auto frac = [&](const std::vector<LinkRecord>& v, std::int64_t& n) {
          std::int64_t c = 0;
          n = 0;
          for (const LinkRecord& l : v)
            if (band_of(l.row) == b) ++n, c += l.correct;
          return n ? double(c) / n : 0.0;
        };
        std::int64_t nt = 0, no = 0;
        const double ft = frac(tracker5, nt), fo = frac(oracle5, no);
        auto& d = disp[b];
        std::sort(d.begin(), d.end());
        const double p50 = d.empty() ? 0 : d[d.size() / 2], p90 = d.empty() ? 0 : d[d.size() * 9 / 10];
        band_table += fmt::format("| {:.0f}–{:.0f} d | {:.1f} / {:.1f} px | {} | {:.5f} | {:.5f} |\n",
                                  bands[b], bands[b + 1], p50, p90, nt, ft, fo);
      }
    }
    {
      // (b) A camera sliding up over the slow flow: snapshots 0.05 tau apart (~0.25 px of drop each), the
      // window 7.75 px higher each image.
      schema::TrajectoryReader rd(sim);
      const auto& times = rd.times();
      SheetImaging im = base;
      im.snr = 20;
      im.rows = 240;
      im.camera.x_at_origin = 13;
      TrackingConfig cfg;
      cfg.calibration = im.camera;
      cfg.calibration.frame_interval_tau = 1, cfg.calibration.tau_seconds = 0.01;
      cfg.background.method = BackgroundMethod::Spatial;  // the background moves with the camera
      cfg.detect.diameter_px = cfg.refine.diameter_px = 20;
      cfg.link.search_range = 25;
      cfg.link.unlinked_penalty = 7;
      FrameTracker ft(cfg);
      Linker linker(cfg.link);
      TruthScorer sc(20, im.rows, im.cols);
      std::int64_t n = 0;
      for (std::size_t k = 0; k < rd.frame_count() && n < 60; ++k) {
        if (times[k] < 8.5) continue;
        const schema::Frame f = rd.read_frame(k);
        std::vector<SheetParticle> ps(f.size());
        for (std::size_t i = 0; i < f.size(); ++i)
          ps[i] = {f.id[i], f.position[3 * i], f.position[3 * i + 1], f.position[3 * i + 2],
                   0.5 * f.diameter[i]};
        im.camera.x_at_origin = 13 + 0.3875 * static_cast<double>(n);
        std::vector<SheetTruth> truth;
        const cv::Mat img = render_sheet(ps, im, n, &truth);
        cv::Mat f32;
        img.convertTo(f32, CV_32F, 1.0 / 255);
        const Detections d = ft.process(f32);
        sc.add(n, truth, d, linker.push(n, d));
        ++n;
      }
      const TruthScore s = sc.score();
      out(
          fmt::format("| camera sliding up 7.75 px per image over the slow flow (512 x 240 px); L = 7 px, "
                      "radius weight 4 | {} | {} | "
                      "{:.5f} | {:.5f} | {} |\n",
                      n, s.links, s.link_accuracy(), s.link_recall(), linker.stats().largest_group));
    }
    out(band_table);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_tracking: %s\n", e.what());
    return 1;
  }
  std::ofstream(fs::path(work) / "tracking-bench.md") << md;
  return 0;
}
