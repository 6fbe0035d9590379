// Detection of cross-sections of many sizes (issue 17, "sections"): laser-sheet chords much smaller than the
// particle, and polydisperse discs much larger than the nominal size, on images of the independent generator
// (tests/support/IndependentImages.hpp), which shares no code with granflow render or the refiner's model.
// The feature image is the ideal background correction (L_bg - L) / L_bg of the recorded light, so these
// tests see detection and refinement only.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <iostream>
#include <numbers>
#include <random>
#include <vector>

#include <opencv2/core.hpp>

#include "IndependentImages.hpp"
#include "granflow/tracking/Detection.hpp"
#include "granflow/tracking/PeakFinder.hpp"
#include "granflow/tracking/Refiner.hpp"
#include "granflow/tracking/VirtualSheet.hpp"

using namespace granflow::tracking;
namespace ind = granflow::independent;

namespace {

// The feature image of one recorded frame: (v_bg - v) / (v_bg - dark offset), particles bright, ~0 around.
cv::Mat feature_of(const cv::Mat& img, const ind::Optics& o) {
  cv::Mat f;
  img.convertTo(f, CV_32F, 1.0 / (o.bit_depth == 16 ? 65535.0 : 255.0));
  const double bg = o.dark_offset + o.background;
  f = (bg - f) / o.background;
  return f;
}

struct Score {
  int truth = 0, found = 0, detections = 0, false_det = 0, twins = 0;
  double recall = 0, precision = 0, rms = 0;
};

// Truth discs whose centre lies at least their radius + 1 px inside the image count; a truth disc is found
// by the nearest detection within half its radius; a detection is false when no disc centre (counted or not)
// lies within half that disc's radius; twins: two detections within half the radius of one disc.
Score score(const ind::Truth& truth, const Detections& det, int rows, int cols, double r_lo = 0,
            double r_hi = 1e9) {
  Score s;
  s.detections = static_cast<int>(det.size());
  double e2 = 0;
  for (const ind::Disc& d : truth) {
    const bool inside = d.row >= d.radius + 1 && d.col >= d.radius + 1 && d.row <= rows - 2 - d.radius &&
                        d.col <= cols - 2 - d.radius;
    int near = 0;
    double best = 1e300;
    for (const Detection& x : det) {
      const double e = std::hypot(x.row - d.row, x.col - d.col);
      if (e < 0.5 * d.radius) ++near, best = std::min(best, e);
    }
    if (near > 1) ++s.twins;
    if (!inside || d.radius < r_lo || d.radius > r_hi) continue;
    ++s.truth;
    if (near) ++s.found, e2 += best * best;
  }
  for (const Detection& x : det) {
    bool matched = false;
    for (const ind::Disc& d : truth) matched |= std::hypot(x.row - d.row, x.col - d.col) < 0.5 * d.radius;
    s.false_det += !matched;
  }
  s.recall = s.truth ? static_cast<double>(s.found) / s.truth : 0;
  s.precision = s.detections ? 1.0 - static_cast<double>(s.false_det) / s.detections : 0;
  s.rms = s.found ? std::sqrt(e2 / (2 * s.found)) : 0;
  return s;
}

Detections track(const cv::Mat& f, const ind::Optics& o, PeakOptions po, RefineOptions ro) {
  PeakFinder pf(po);
  pf.set_grey_step(1.0 / 255 / o.background);
  const std::vector<Peak> peaks = pf.find(f);
  Refiner refiner(ro);
  return refiner.refine(f, peaks, pf.pixel_noise());
}

}  // namespace

// A wide polydisperse range, d in [10, 40] px around the nominal 25 px (`particle: diameter_range_px: [10,
// 40]`): the nominal template (core 0.4 x 25 px, ring to 0.55 x 25 px) found discs of r 10..20 px all once
// (recall 1, no twins), but of the small end, r 5..10 px, only 0.66 (snr 20 and 5; issue 17: "one template
// cannot serve a range of 4x in diameter"): a disc smaller than the core sees its large neighbours' rims
// inside the core and the ring. The bank of smaller templates (PeakFinder.hpp "Small cross-sections"; here
// one, D 12.5 px) adds them: measured 0.995 and 0.995 (218 of 219), precision 1 (was 0.989, 0.986).
TEST(Sections, WidePolydisperseRange) {
  for (double snr : {20.0, 5.0}) {
    ind::Optics o;
    o.snr = snr, o.seed = 21;
    ind::Population pop;
    pop.diameter = 25, pop.spread = 0.6;  // [10, 40] px
    ind::DriftSpec spec;
    spec.frames = 1, spec.area_fraction = 0.5, spec.seed = 21;
    const auto scene = ind::drift_scene(o, pop, spec);
    const cv::Mat f = feature_of(ind::render(scene[0], o, 0), o);
    PeakOptions po;
    RefineOptions ro;
    po.diameter_px = ro.diameter_px = 25;
    po.diameter_min_px = ro.diameter_min_px = 10;
    po.diameter_max_px = ro.diameter_max_px = 40;
    const Detections det = track(f, o, po, ro);
    const Score small = score(scene[0], det, o.rows, o.cols, 5, 10),
                large = score(scene[0], det, o.rows, o.cols, 10, 20);
    const Score all = score(scene[0], det, o.rows, o.cols);
    std::cout << "[ measured ] d 10..40 px at nominal 25 px, snr " << snr << ": r 10..20 px: " << large.truth
              << " discs, recall " << large.recall << ", rms " << large.rms
              << " px; r 5..10 px: " << small.truth << " discs, recall " << small.recall << ", rms "
              << small.rms << " px; precision " << all.precision << " (" << all.false_det << " false), twins "
              << all.twins << "\n";
    EXPECT_GE(large.recall, 0.99);
    EXPECT_LE(large.rms, snr >= 20 ? 0.05 : 0.12);
    EXPECT_EQ(all.twins, 0);
    EXPECT_GE(all.precision, 0.995);
    EXPECT_GE(small.recall, 0.99);
  }
}

// Slice mode with default settings (issue 17): a laser sheet cuts spheres off-centre, so chords much smaller
// than the particle lie among full cross-sections. Full discs of d = 20 px +- 2 % (RSA, area fraction 0.45)
// and, in the gaps, chords of radius 4 to 5 px (0.2 to 0.25 d) at least 2 px from any disc; only the
// nominal diameter is configured (no diameter_range_px). Before: min_fraction's reference was a disc filling
// the template's core (r 0.4 d), so a chord passed only if (a / 0.4 d)^2 > 0.2 after blur and reduction
// (recall 0.425, 0.475); with the reference lowered to r 0.2 d, 0.80 and 0.80: the rest were maxima beside a
// full disc whose interpolated position is off the chord or not a local maximum of the nominal template. The
// bank's template of D / 2 (core 4 px, ring 5.5 px) is matched to these chords: measured 1 and 1.
TEST(Sections, SmallChordsAreFoundWithDefaultSettings) {
  for (double snr : {20.0, 5.0}) {
    ind::Optics o;
    o.snr = snr, o.seed = 31;
    ind::Population pop;
    pop.diameter = 20, pop.spread = 0.02;
    ind::DriftSpec spec;
    spec.frames = 1, spec.area_fraction = 0.45, spec.seed = 31;
    ind::Truth discs = ind::drift_scene(o, pop, spec)[0];
    std::mt19937_64 rng(32);
    std::uniform_real_distribution<double> u(0, 1);
    int added = 0;
    for (int tries = 0; tries < 40000 && added < 80; ++tries) {
      const double R = 4 + u(rng);
      const ind::Disc d{1000000 + added, R + 2 + (o.rows - 2 * R - 4) * u(rng),
                        R + 2 + (o.cols - 2 * R - 4) * u(rng), R};
      bool ok = true;
      for (const ind::Disc& e : discs)
        if (std::hypot(d.row - e.row, d.col - e.col) < d.radius + e.radius + 2) ok = false;
      if (ok) discs.push_back(d), ++added;
    }
    ASSERT_GE(added, 60);
    const cv::Mat f = feature_of(ind::render(discs, o, 0), o);
    PeakOptions po;
    RefineOptions ro;
    const Detections det = track(f, o, po, ro);
    const Score small = score(discs, det, o.rows, o.cols, 0, 5.01),
                full = score(discs, det, o.rows, o.cols, 9, 11);
    const Score all = score(discs, det, o.rows, o.cols);
    std::cout << "[ measured ] " << small.truth << " chords of r 4..5 px among " << full.truth
              << " discs of d 20 px, snr " << snr << ", defaults: chord recall " << small.recall << ", rms "
              << small.rms << " px; full discs recall " << full.recall << ", rms " << full.rms
              << " px; precision " << all.precision << " (" << all.false_det << " false), twins " << all.twins
              << "\n";
    EXPECT_GE(small.recall, 0.99);
    EXPECT_GE(full.recall, 0.99);
    EXPECT_GE(all.precision, 0.995);
    EXPECT_EQ(all.twins, 0);
    EXPECT_LE(full.rms, snr >= 20 ? 0.05 : 0.12);
  }
}

// Discs 20-35 % larger than nominal (r 12 to 13.5 px at d = 20 px) with `diameter_range_px` reaching 27 px
// (issue 17, tracking/README.md's known limitation): the template's ring (0.55 d = 11 px) lay inside them, so
// each gave a plateau of response with maxima off its centre, and fits from them failed (measured before: rms
// 0.316 px at snr 20, precision 0.987). The ring now reaches 0.55 x min(diameter_max_px, 1.15 d).
TEST(Sections, DiscsUpTo35PercentLargerThanNominal) {
  for (double snr : {20.0, 5.0}) {
    ind::Optics o;
    o.snr = snr, o.seed = 23;
    ind::Population pop;
    pop.diameter = 25.5, pop.spread = 0.06;  // [24, 27] px
    ind::DriftSpec spec;
    spec.frames = 1, spec.area_fraction = 0.5, spec.seed = 23;
    const auto scene = ind::drift_scene(o, pop, spec);
    const cv::Mat f = feature_of(ind::render(scene[0], o, 0), o);
    PeakOptions po;
    RefineOptions ro;
    po.diameter_px = ro.diameter_px = 20;
    po.diameter_max_px = ro.diameter_max_px = 27;
    const Score q = score(scene[0], track(f, o, po, ro), o.rows, o.cols);
    std::cout << "[ measured ] r 12..13.5 px at d 20 px, diameter_max_px 27, snr " << snr << ": " << q.truth
              << " discs, recall " << q.recall << ", rms " << q.rms << " px, precision " << q.precision
              << " (" << q.false_det << " false), twins " << q.twins << "\n";
    EXPECT_GE(q.recall, 0.99);
    EXPECT_GE(q.precision, 0.995);
    EXPECT_EQ(q.twins, 0);
    EXPECT_LE(q.rms, snr >= 20 ? 0.05 : 0.12);  // measured 0.0116, 0.047
  }
}

namespace {

// The cross-sections a thin laser sheet makes in a random packing of equal spheres of radius a (px): a sphere
// whose centre lies at distance h from the sheet's mid-plane, h uniform in [0, a) for the spheres the sheet
// cuts, shows a disc of radius sqrt(a^2 - h^2) (VirtualSheet.hpp: "For t -> 0 a particle is a disc of radius
// sqrt(r^2 - h^2)"). Cross-sections of non-overlapping spheres in one plane do not overlap; their centres are
// placed by random sequential addition (at least `gap` px apart at the rims) until the area fraction is
// reached or 200000 tries fail. Discs of radius below 1 px are not placed.
struct Section {
  double row, col, r, h;  // px
};

std::vector<Section> sheet_sections(int rows, int cols, double a, double area_fraction, double gap,
                                    std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<Section> out;
  double area = 0;
  const double target = area_fraction * (rows + 2 * a) * (cols + 2 * a);
  for (int tries = 0; tries < 200000 && area < target; ++tries) {
    const double h = a * u(rng), r = std::sqrt(a * a - h * h);
    if (r < 1) continue;
    const Section s{-a + (rows + 2 * a) * u(rng), -a + (cols + 2 * a) * u(rng), r, h};
    bool ok = true;
    for (const Section& e : out)
      if (std::hypot(s.row - e.row, s.col - e.col) < s.r + e.r + gap) {
        ok = false;
        break;
      }
    if (ok) out.push_back(s), area += std::numbers::pi * r * r;
  }
  return out;
}

// Recall per chord-radius bin (px), precision over all detections.
void report_bins(const char* generator, double snr, const ind::Truth& truth, const Detections& det, int rows,
                 int cols, const std::vector<double>& edges, std::vector<Score>& bins, Score& all) {
  bins.clear();
  std::cout << "[ measured ] " << generator << ", snr " << snr << ", defaults (d 20 px):";
  for (std::size_t i = 0; i + 1 < edges.size(); ++i) {
    bins.push_back(score(truth, det, rows, cols, edges[i], edges[i + 1] - 1e-9));
    std::cout << " r " << edges[i] << ".." << edges[i + 1] << " px: " << bins.back().found << "/"
              << bins.back().truth << " (" << bins.back().recall << ", rms " << bins.back().rms << ");";
  }
  all = score(truth, det, rows, cols);
  std::cout << " precision " << all.precision << " (" << all.false_det << " false of " << all.detections
            << "), twins " << all.twins << "\n";
}

// One sheet through a packing of spheres of d = 20 px (sheet_sections, area fraction 0.45) imaged by both
// generators at one SNR: the truth of each, the detections with the defaults (only the nominal diameter
// configured), and the peaks they came from.
struct SheetRun {
  ind::Truth truth[2];        // 0: independent, 1: granflow render
  Detections det[2];
  std::vector<Peak> peaks[2];
  std::size_t nominal[2] = {0, 0};  // the first peaks are the nominal template's, the rest the bank's
  cv::Mat feature[2];
};
constexpr const char* kGenerator[2] = {"independent", "granflow render"};

SheetRun sheet_run(int rows, int cols, double snr, std::uint64_t seed) {
  const std::vector<Section> sec = sheet_sections(rows, cols, 10, 0.45, 0.5, seed);
  SheetRun out;
  for (std::size_t i = 0; i < sec.size(); ++i)
    out.truth[0].push_back({static_cast<std::int64_t>(i), sec[i].row, sec[i].col, sec[i].r});
  auto detect = [&](int g, double step) {
    PeakFinder pf(PeakOptions{});
    pf.set_grey_step(step);
    out.peaks[g] = pf.find(out.feature[g]);
    PeakOptions p0;
    p0.small_templates = false;
    PeakFinder pf0(p0);
    pf0.set_grey_step(step);
    out.nominal[g] = pf0.find(out.feature[g]).size();
    Refiner refiner(RefineOptions{});
    out.det[g] = refiner.refine(out.feature[g], out.peaks[g], pf.pixel_noise());
  };
  {
    ind::Optics o;
    o.snr = snr, o.seed = seed, o.rows = rows, o.cols = cols;
    out.feature[0] = feature_of(ind::render(out.truth[0], o, 0), o);
    detect(0, 1.0 / 255 / o.background);
  }
  {
    // granflow render: the same spheres, centres at h from a sheet of thickness 0.01 d.
    SheetImaging im;
    im.camera.px_per_d = 20;
    im.camera.plane = granflow::schema::Axes::XZ;
    im.camera.sheet = {0.0, 0.01};
    im.camera.origin_row = 0, im.camera.origin_col = 0;
    im.camera.x_at_origin = rows / 20.0, im.camera.h_at_origin = 0;
    im.camera.frame_interval_tau = 1;
    im.rows = rows, im.cols = cols, im.snr = snr, im.seed = seed + 2;
    std::vector<SheetParticle> p;
    std::mt19937_64 sign(seed + 3);
    for (std::size_t i = 0; i < sec.size(); ++i) {
      const auto xz = im.camera.to_physical(sec[i].row, sec[i].col);
      const double h = (sign() & 1 ? 1 : -1) * sec[i].h / 20.0;
      p.push_back({static_cast<std::int64_t>(i), xz[0], h, xz[1], 0.5});
    }
    std::vector<SheetTruth> st;
    const cv::Mat img = render_sheet(p, im, 0, &st);
    img.convertTo(out.feature[1], CV_32F, 1.0 / 255);
    out.feature[1] = (im.background - out.feature[1]) / (im.background - im.particle);
    for (const SheetTruth& t : st) out.truth[1].push_back({t.id, t.row, t.col, t.section_radius * 20});
    detect(1, 1.0 / 255 / (im.background - im.particle));
  }
  return out;
}

}  // namespace

// Slice mode on both generators (issue 17): the sections of a thin sheet through a random packing of spheres
// of d = 20 px, chord radii from 1 px to d / 2 as the sheet cuts them (sheet_sections), area fraction 0.45,
// only the nominal diameter configured. Goal: recall >= 0.99 in every bin of chord radius >= 0.2 d (4 px),
// precision >= 0.995, no twins. Chords under 0.2 d are counted but not required (a disc of r 3 px is ~30
// pixels; the bank's smallest template, D / 2, is matched to r 4-5.5 px).
TEST(Sections, SheetThroughAPackingBothGenerators) {
  const int rows = 480, cols = 512;
  const std::vector<double> edges = {1, 4, 5, 6, 8, 10.01};
  for (double snr : {20.0, 5.0}) {
    const SheetRun run = sheet_run(rows, cols, snr, 41);
    for (int g = 0; g < 2; ++g) {
      std::vector<Score> bins;
      Score all;
      report_bins(kGenerator[g], snr, run.truth[g], run.det[g], rows, cols, edges, bins, all);
      for (std::size_t i = 1; i < bins.size(); ++i) EXPECT_GE(bins[i].recall, 0.99) << "bin " << i;
      EXPECT_GE(all.precision, 0.995);
      EXPECT_EQ(all.twins, 0);
    }
  }
}

// The sheet above on many sheets (seeds 41, 42, ...; slow: `slow.tracking_sheet_sections`): the recall per
// bin summed over the sheets, and each missed chord of r >= 0.2 d with what was near it (the nearest peak,
// nominal or bank, the nearest detection, the nearest truth disc, the border). Environment: SECTIONS_SHEETS
// (number of sheets, 20), SECTIONS_FALSE (also list each false detection), SECTIONS_DEBUG (the truth discs,
// peaks and fits within 16 px of each one listed). Before the pair and edge rule (PeakFinder.hpp "Small
// cross-sections"; c3491d2) r 4-5 px was found at 0.99326 / 0.994485 (independent, SNR 20 / 5) and
// 0.992034 / 0.990196 (render), now 0.995711 / 0.997549 and 0.995711 / 0.999387.
TEST(Sections, DISABLED_ManySheetsBothGenerators) {
  const int rows = 480, cols = 512;
  const int sheets = std::getenv("SECTIONS_SHEETS") ? std::atoi(std::getenv("SECTIONS_SHEETS")) : 20;
  const std::vector<double> edges = {1, 4, 5, 6, 8, 10.01};
  for (double snr : {20.0, 5.0}) {
    std::vector<Score> sum[2];
    for (auto& v : sum) v.resize(edges.size() - 1);
    Score all[2];
    for (int k = 0; k < sheets; ++k) {
      const SheetRun run = sheet_run(rows, cols, snr, 41 + k);
      for (int g = 0; g < 2; ++g) {
        for (std::size_t i = 0; i + 1 < edges.size(); ++i) {
          const Score s = score(run.truth[g], run.det[g], rows, cols, edges[i], edges[i + 1] - 1e-9);
          sum[g][i].truth += s.truth, sum[g][i].found += s.found;
          sum[g][i].rms += s.rms * s.rms * 2 * s.found;
        }
        const Score a = score(run.truth[g], run.det[g], rows, cols);
        all[g].detections += a.detections, all[g].false_det += a.false_det, all[g].twins += a.twins;
        if (std::getenv("SECTIONS_FALSE"))
          for (const Detection& x : run.det[g]) {
            double bt = 1e300, rt = 0;
            for (const ind::Disc& e : run.truth[g]) {
              const double q = std::hypot(e.row - x.row, e.col - x.col);
              if (q < bt) bt = q, rt = e.radius;
            }
            if (bt < 0.5 * rt) continue;
            double bp = 1e300;
            std::size_t ip = 0;
            for (std::size_t j = 0; j < run.peaks[g].size(); ++j) {
              const double e = std::hypot(run.peaks[g][j].row - x.row, run.peaks[g][j].col - x.col);
              if (e < bp) bp = e, ip = j;
            }
            const double edge = std::min({x.row, x.col, rows - 1 - x.row, cols - 1 - x.col});
            std::cout << "[ false ] " << kGenerator[g] << " snr " << snr << " sheet " << 41 + k << ": r "
                      << x.radius << " at (" << x.row << ", " << x.col << "), border " << edge
                      << "; nearest truth r " << rt << " at " << bt << "; peak " << bp << " "
                      << (ip < run.nominal[g] ? "nominal" : "bank") << "\n";
            if (std::getenv("SECTIONS_DEBUG")) {
              for (const ind::Disc& e : run.truth[g])
                if (std::hypot(e.row - x.row, e.col - x.col) < 16)
                  std::cout << "    truth " << e.row - x.row << " " << e.col - x.col << " r " << e.radius << "\n";
              for (const Detection& e : run.det[g])
                if (std::hypot(e.row - x.row, e.col - x.col) < 16)
                  std::cout << "    det " << e.row - x.row << " " << e.col - x.col << " r " << e.radius << "\n";
            }
          }
        for (const ind::Disc& d : run.truth[g]) {
          if (d.radius < 4 || d.row < d.radius + 1 || d.col < d.radius + 1 || d.row > rows - 2 - d.radius ||
              d.col > cols - 2 - d.radius)
            continue;
          double best = 1e300;
          for (const Detection& x : run.det[g]) best = std::min(best, std::hypot(x.row - d.row, x.col - d.col));
          if (best < 0.5 * d.radius) continue;
          double bp = 1e300;
          std::size_t ip = 0;
          for (std::size_t j = 0; j < run.peaks[g].size(); ++j) {
            const double e = std::hypot(run.peaks[g][j].row - d.row, run.peaks[g][j].col - d.col);
            if (e < bp) bp = e, ip = j;
          }
          double bt = 1e300, rt = 0;
          for (const ind::Disc& e : run.truth[g])
            if (&e != &d) {
              const double x = std::hypot(e.row - d.row, e.col - d.col) - e.radius - d.radius;
              if (x < bt) bt = x, rt = e.radius;
            }
          const double edge = std::min({d.row, d.col, rows - 1 - d.row, cols - 1 - d.col});
          std::cout << "[ missed ] " << kGenerator[g] << " snr " << snr << " sheet " << 41 + k << ": r "
                    << d.radius << " at (" << d.row << ", " << d.col << "), border " << edge
                    << " px; nearest peak " << bp << " px ("
                    << (ip < run.nominal[g] ? "nominal" : "bank") << ", snr "
                    << (run.peaks[g].empty() ? 0 : run.peaks[g][ip].snr) << "); nearest detection " << best
                    << " px; nearest disc r " << rt << " with a gap of " << bt << " px\n";
          if (std::getenv("SECTIONS_DEBUG")) {
            for (const ind::Disc& e : run.truth[g])
              if (std::hypot(e.row - d.row, e.col - d.col) < 16)
                std::cout << "    truth " << e.row - d.row << " " << e.col - d.col << " r " << e.radius << "\n";
            for (std::size_t j = 0; j < run.peaks[g].size(); ++j) {
              const Peak& e = run.peaks[g][j];
              if (std::hypot(e.row - d.row, e.col - d.col) < 16)
                std::cout << "    peak " << (j < run.nominal[g] ? "nom " : "bank ") << e.row - d.row << " "
                          << e.col - d.col << " snr " << e.snr << "\n";
            }
            for (const Detection& e : run.det[g])
              if (std::hypot(e.row - d.row, e.col - d.col) < 16)
                std::cout << "    det " << e.row - d.row << " " << e.col - d.col << " r " << e.radius << "\n";
          }
        }
      }
    }
    for (int g = 0; g < 2; ++g) {
      std::cout << "[ measured ] " << sheets << " sheets, " << kGenerator[g] << ", snr " << snr << ":";
      for (std::size_t i = 0; i < sum[g].size(); ++i) {
        const Score& s = sum[g][i];
        std::cout << " r " << edges[i] << ".." << edges[i + 1] << " px: " << s.found << "/" << s.truth << " ("
                  << static_cast<double>(s.found) / s.truth << ", rms "
                  << (s.found ? std::sqrt(s.rms / (2 * s.found)) : 0) << ");";
      }
      std::cout << " precision " << 1.0 - static_cast<double>(all[g].false_det) / all[g].detections << " ("
                << all[g].false_det << " false of " << all[g].detections << "), twins " << all[g].twins << "\n";
      for (std::size_t i = 1; i < sum[g].size(); ++i)
        EXPECT_GE(static_cast<double>(sum[g][i].found) / sum[g][i].truth, 0.995) << kGenerator[g] << " bin " << i;
      EXPECT_GE(1.0 - static_cast<double>(all[g].false_det) / all[g].detections, 0.995);
      EXPECT_EQ(all[g].twins, 0);
    }
  }
}

// The bank's cost (issue 17: the default not more than ~20 % slower): detection and refinement of one frame
// with the bank and without it (`detect: small_templates: false`, the nominal template alone, as before),
// alternating, 7 times each, median wall time, at snr 20 with the defaults: on the sheet's sections above
// and on full discs (d 20 px +- 10 %, area fraction 0.5, where the bank finds nothing to add: the same
// detections). Printed; asserted only that the full discs' detections are the same.
TEST(Sections, SmallTemplatesCost) {
  const int rows = 480, cols = 512;
  ind::Optics o;
  o.snr = 20, o.seed = 41, o.rows = rows, o.cols = cols;
  const std::vector<Section> sec = sheet_sections(rows, cols, 10, 0.45, 0.5, 41);
  ind::Truth sheet;
  for (std::size_t i = 0; i < sec.size(); ++i)
    sheet.push_back({static_cast<std::int64_t>(i), sec[i].row, sec[i].col, sec[i].r});
  ind::Population pop;
  ind::DriftSpec spec;
  spec.frames = 1, spec.seed = 42;
  const ind::Truth full = ind::drift_scene(o, pop, spec)[0];
  for (const auto& [name, truth] : {std::pair{"sheet sections", sheet}, std::pair{"full discs", full}}) {
    const cv::Mat f = feature_of(ind::render(truth, o, 0), o);
    std::vector<double> t[2];
    std::size_t n[2] = {0, 0};
    Detections last[2];
    for (int rep = 0; rep < 7; ++rep)
      for (int on = 0; on < 2; ++on) {
        PeakOptions po;
        po.small_templates = on;
        const auto t0 = std::chrono::steady_clock::now();
        last[on] = track(f, o, po, RefineOptions{});
        t[on].push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
        n[on] = last[on].size();
      }
    for (auto& v : t) std::sort(v.begin(), v.end());
    {
      PeakOptions po;
      PeakFinder pf(po);
      pf.set_grey_step(1.0 / 255 / o.background);
      pf.set_profiling(true);
      std::size_t added = 0;
      for (int rep = 0; rep < 20; ++rep) added = pf.find(f).size();
      PeakOptions p0;
      p0.small_templates = false;
      PeakFinder pf0(p0);
      pf0.set_grey_step(1.0 / 255 / o.background);
      pf0.set_profiling(true);
      std::size_t base = 0;
      for (int rep = 0; rep < 20; ++rep) base = pf0.find(f).size();
      const DetectTimes& a = pf.times();
      const DetectTimes& b = pf0.times();
      auto total = [](const DetectTimes& x) {
        return x.noise + x.reduce + x.convolve + x.level + x.maxima + x.separate + x.bank;
      };
      std::cout << "[ measured ] " << name << ": detection " << 1e3 * total(a) / a.frames << " ms per frame (bank "
                << 1e3 * a.bank / a.frames << " ms), without the bank " << 1e3 * total(b) / b.frames << " ms; peaks "
                << added << " against " << base << "\n";
    }
    std::cout << "[ measured ] " << name << ", snr 20, detection + refinement per frame (median of 7, "
              << "alternating): bank " << t[1][3] << " ms (" << n[1] << " detections), nominal template only "
              << t[0][3] << " ms (" << n[0] << "), ratio " << t[1][3] / t[0][3] << "\n";
    if (std::string(name) == "full discs") {
      ASSERT_EQ(n[1], n[0]);
      for (std::size_t i = 0; i < n[0]; ++i) {
        EXPECT_EQ(last[1][i].row, last[0][i].row);
        EXPECT_EQ(last[1][i].col, last[0][i].col);
      }
    }
  }
}

// The instruction-count harness of the detection (tracking/README.md "Known limitations": the bank's cost):
// three PeakFinder::find calls with the defaults on one frame of SECTIONS_SCENE (sheet: the sheet's sections
// above, seed 41; full: full discs d 20 px +- 10 %, area fraction 0.5, seed 42), SNR 20, run under
//   valgrind --tool=callgrind --toggle-collect='granflow::tracking::PeakFinder::find*'
// (with LD_PRELOAD of a stub for libhwy's timer, which valgrind 3.19 cannot run; bench/README.md).
TEST(Sections, DISABLED_DetectionInstructions) {
  const int rows = 480, cols = 512;
  ind::Optics o;
  o.snr = 20, o.seed = 41, o.rows = rows, o.cols = cols;
  const char* which = std::getenv("SECTIONS_SCENE");
  ind::Truth truth;
  if (which && std::string(which) == "full") {
    ind::Population pop;
    ind::DriftSpec spec;
    spec.frames = 1, spec.seed = 42;
    truth = ind::drift_scene(o, pop, spec)[0];
  } else {
    const std::vector<Section> sec = sheet_sections(rows, cols, 10, 0.45, 0.5, 41);
    for (std::size_t i = 0; i < sec.size(); ++i)
      truth.push_back({static_cast<std::int64_t>(i), sec[i].row, sec[i].col, sec[i].r});
  }
  const cv::Mat f = feature_of(ind::render(truth, o, 0), o);
  PeakFinder pf(PeakOptions{});
  pf.set_grey_step(1.0 / 255 / o.background);
  std::size_t n = 0;
  for (int rep = 0; rep < 3; ++rep) n = pf.find(f).size();
  std::cout << "[ measured ] " << (which ? which : "sheet") << ": " << n << " peaks\n";
  EXPECT_GT(n, 300u);  // both scenes hold more than 300 particles inside the frame
}
