#include "granflow/tracking/Refiner.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

#include <Eigen/Dense>

#include "granflow/schema/Error.hpp"

namespace granflow::tracking {

const char* to_string(Refinement r) {
  return r == Refinement::Centroid ? "centroid" : "least_squares";
}

namespace {

// Logistic step E(x) = 1 / (1 + exp(-1.702 x)) and its derivative, tabulated on x in [-8, 8] (linear
// interpolation, error < 2e-5): the least-squares loop evaluates it ~10^6 times per frame.
struct Step {
  static constexpr double kLo = -8, kHi = 8;
  static constexpr int kN = 1024;
  std::array<float, kN + 2> e{}, de{};
  Step() {
    for (int i = 0; i <= kN + 1; ++i) {
      const double x = kLo + (kHi - kLo) * i / kN, v = 1.0 / (1.0 + std::exp(-1.702 * x));
      e[i] = static_cast<float>(v);
      de[i] = static_cast<float>(1.702 * v * (1 - v));
    }
  }
  void operator()(double x, double& v, double& dv) const {
    if (x <= kLo) {
      v = 0, dv = 0;
      return;
    }
    if (x >= kHi) {
      v = 1, dv = 0;
      return;
    }
    const double t = (x - kLo) * (kN / (kHi - kLo));
    const int i = static_cast<int>(t);
    const double w = t - i;
    v = e[i] + w * (e[i + 1] - e[i]);
    dv = de[i] + w * (de[i + 1] - de[i]);
  }
};
const Step kStep;

}  // namespace

Refiner::Refiner(RefineOptions o) : options_(o), edge_width_(o.edge_width) {
  auto bad = [](const char* f, double v, const char* a) {
    throw InputError("tracking configuration", f, fmt::format("{}", v), a);
  };
  if (!(o.diameter_px >= 4 && o.diameter_px <= 1000)) bad("px_per_d", o.diameter_px, "4 to 1000 px per d");
  if (o.centroid_iterations < 1 || o.centroid_iterations > 100)
    bad("refine.centroid_iterations", o.centroid_iterations, "1 to 100");
  if (!(o.tolerance > 0 && o.tolerance < 1)) bad("refine.tolerance", o.tolerance, "0 < tolerance < 1 px");
  if (!(o.mask_margin >= 0 && o.mask_margin <= o.diameter_px))
    bad("refine.mask_margin", o.mask_margin, "0 px to one particle diameter");
  if (o.sweeps < 1 || o.sweeps > 20) bad("refine.sweeps", o.sweeps, "1 to 20");
  if (o.iterations < 1 || o.iterations > 50) bad("refine.iterations", o.iterations, "1 to 50");
  if (!(o.edge_width >= 0 && o.edge_width <= 0.25 * o.diameter_px))
    bad("refine.edge_width", o.edge_width, "0 (fit it) or up to a quarter of a particle diameter, px");
}

// Labels each pixel with the particle whose power distance |p - c|^2 - R^2 is smallest among those whose mask
// (radius R + mask_margin) covers it; -1 where no mask reaches. The power diagram's boundary between two
// touching discs is their common tangent, whatever their radii: every pixel of a disc belongs to it.
void Refiner::paint(const Detections& det, int rows, int cols) {
  labels_.create(rows, cols, CV_32S);
  labels_.setTo(-1);
  power_.create(rows, cols, CV_32F);
  power_.setTo(std::numeric_limits<float>::max());
  for (int i = 0; i < static_cast<int>(det.size()); ++i) {
    const Detection& d = det[i];
    const double R = d.radius, rm = R + options_.mask_margin + 0.5;
    const int r0 = std::max(0, static_cast<int>(std::floor(d.row - rm))),
              r1 = std::min(rows - 1, static_cast<int>(std::ceil(d.row + rm)));
    const int c0 = std::max(0, static_cast<int>(std::floor(d.col - rm))),
              c1 = std::min(cols - 1, static_cast<int>(std::ceil(d.col + rm)));
    const double rm2 = rm * rm;
    for (int r = r0; r <= r1; ++r) {
      int* lab = labels_.ptr<int>(r);
      float* pw = power_.ptr<float>(r);
      const double dr = r - d.row;
      for (int c = c0; c <= c1; ++c) {
        const double dc = c - d.col, rho2 = dr * dr + dc * dc;
        if (rho2 > rm2) continue;
        const float pd = static_cast<float>(rho2 - R * R);
        if (pd < pw[c]) pw[c] = pd, lab[c] = i;
      }
    }
  }
}

// One centroid step of particle i over the pixels it owns (labels_), mask radius R + mask_margin with an
// anti-aliased edge. Updates position, radius (R^2 = 2 <rho^2> for a flat disc) and uncertainty.
void Refiner::centroid_step(const cv::Mat& f, int i, double noise, Detection& d) const {
  const double rm = d.radius + options_.mask_margin;
  const int r0 = std::max(0, static_cast<int>(std::floor(d.row - rm - 1)));
  const int r1 = std::min(f.rows - 1, static_cast<int>(std::ceil(d.row + rm + 1)));
  const int c0 = std::max(0, static_cast<int>(std::floor(d.col - rm - 1)));
  const int c1 = std::min(f.cols - 1, static_cast<int>(std::ceil(d.col + rm + 1)));
  const double in2 = (rm - 0.5) * (rm - 0.5), out2 = (rm + 0.5) * (rm + 0.5);
  double S0 = 0, Sr = 0, Sc = 0, S2 = 0, Wrr = 0, Wcc = 0;
  for (int r = r0; r <= r1; ++r) {
    const float* row = f.ptr<float>(r);
    const int* lab = labels_.ptr<int>(r);
    const double dr = r - d.row;
    for (int c = c0; c <= c1; ++c) {
      if (lab[c] != i) continue;
      const double dc = c - d.col, rho2 = dr * dr + dc * dc;
      if (rho2 >= out2) continue;
      const double w = rho2 <= in2 ? 1.0 : rm + 0.5 - std::sqrt(rho2);
      const double wf = w * row[c];
      S0 += wf, Sr += wf * dr, Sc += wf * dc, S2 += wf * rho2;
      Wrr += w * w * dr * dr, Wcc += w * w * dc * dc;
    }
  }
  if (!(S0 > 0)) return;  // nothing bright under the mask: keep the peak position
  const double mr = Sr / S0, mc = Sc / S0;
  d.row += mr, d.col += mc;
  const double m2 = S2 / S0 - (mr * mr + mc * mc);
  d.radius = std::clamp(m2 > 0 ? std::sqrt(2 * m2) : d.radius, 0.05 * options_.diameter_px,
                        0.55 * options_.diameter_px);
  d.sigma_row = noise * std::sqrt(Wrr) / S0;
  d.sigma_col = noise * std::sqrt(Wcc) / S0;
}

// Normal equations of the disc model at one parameter point, over a particle's pixel list.
struct Refiner::Fit {
  double p[5];       // centre row, centre col, radius R, contrast A, background B
  double H[5][5]{};  // J^T J (lower triangle used)
  double g[5]{};     // J^T r
  double rss = 0;
};

namespace {

struct Pixel {
  float r, c, y;  // position (px) and target: the feature value minus the neighbours' model there
};

void accumulate(const std::vector<Pixel>& px, double inv_s, Refiner::Fit& q) {
  double H[15]{}, g[5]{}, rss = 0;
  const double cr = q.p[0], cc = q.p[1], R = q.p[2], A = q.p[3], B = q.p[4];
  for (const Pixel& x : px) {
    const double dr = x.r - cr, dc = x.c - cc, rho = std::sqrt(dr * dr + dc * dc);
    double e, de;
    kStep((R - rho) * inv_s, e, de);
    const double res = x.y - (B + A * e);
    rss += res * res;
    const double gs = A * de * inv_s, ir = rho > 1e-9 ? gs / rho : 0.0;
    const double J[5] = {ir * dr, ir * dc, gs, e, 1.0};
    int k = 0;
    for (int u = 0; u < 5; ++u) {
      g[u] += J[u] * res;
      for (int v = 0; v <= u; ++v) H[k++] += J[u] * J[v];
    }
  }
  int k = 0;
  for (int u = 0; u < 5; ++u) {
    q.g[u] = g[u];
    for (int v = 0; v <= u; ++v) q.H[u][v] = q.H[v][u] = H[k++];
  }
  q.rss = rss;
}

}  // namespace

// Gauss–Seidel least-squares sweeps (see the header). det holds centres and radii, contrast and background
// the A and B of each particle; all are updated. rss_out (optional) receives the summed squared residual of
// the last sweep.
void Refiner::least_squares(const cv::Mat& f, Detections& det, std::vector<double>& contrast,
                            std::vector<double>& background, double s, int sweeps, double* rss_out) const {
  const double D = options_.diameter_px, inv_s = 1.0 / s;
  const double band = 2.5 * s + 1.0;  // half-width of the fitted annulus around the rim, px
  const int n = static_cast<int>(det.size());
  // Neighbours: a grid of cells of one diameter.
  const double cell = D;
  const int gr = static_cast<int>(f.rows / cell) + 1, gc = static_cast<int>(f.cols / cell) + 1;
  std::vector<std::vector<int>> grid(static_cast<std::size_t>(gr) * gc);
  auto cell_of = [&](const Detection& x, int& a, int& b) {
    a = std::clamp(static_cast<int>(x.row / cell), 0, gr - 1);
    b = std::clamp(static_cast<int>(x.col / cell), 0, gc - 1);
  };
  for (int i = 0; i < n; ++i) {
    int a, b;
    cell_of(det[i], a, b);
    grid[static_cast<std::size_t>(a) * gc + b].push_back(i);
  }
  std::vector<int> nb;
  std::vector<Pixel> px;
  double rss_total = 0;
  for (int sweep = 0; sweep < sweeps; ++sweep) {
    rss_total = 0;
    for (int i = 0; i < n; ++i) {
      Detection& di = det[i];
      Fit cur;
      cur.p[0] = di.row, cur.p[1] = di.col, cur.p[2] = std::clamp(di.radius, 0.1 * D, 0.55 * D);
      cur.p[3] = contrast[i], cur.p[4] = background[i];
      const double reach = cur.p[2] + band + 0.5;
      nb.clear();
      int a, b;
      cell_of(di, a, b);
      for (int x = std::max(0, a - 2); x <= std::min(gr - 1, a + 2); ++x)
        for (int y = std::max(0, b - 2); y <= std::min(gc - 1, b + 2); ++y)
          for (int j : grid[static_cast<std::size_t>(x) * gc + y]) {
            if (j == i) continue;
            const double dr = det[j].row - cur.p[0], dc = det[j].col - cur.p[1];
            const double lim = reach + det[j].radius + 3 * s;
            if (dr * dr + dc * dc < lim * lim) nb.push_back(j);
          }
      // The annulus pixels, with the neighbours' discs subtracted from the data.
      px.clear();
      const int r0 = std::max(0, static_cast<int>(std::floor(cur.p[0] - reach)));
      const int r1 = std::min(f.rows - 1, static_cast<int>(std::ceil(cur.p[0] + reach)));
      const double lo = std::max(0.0, cur.p[2] - band - 0.5), lo2 = lo * lo, hi2 = reach * reach;
      for (int r = r0; r <= r1; ++r) {
        const double dr = r - cur.p[0];
        if (dr * dr > hi2) continue;
        const double half = std::sqrt(hi2 - dr * dr);
        const int c0 = std::max(0, static_cast<int>(std::ceil(cur.p[1] - half)));
        const int c1 = std::min(f.cols - 1, static_cast<int>(std::floor(cur.p[1] + half)));
        const float* row = f.ptr<float>(r);
        for (int c = c0; c <= c1; ++c) {
          const double dc = c - cur.p[1];
          if (dr * dr + dc * dc < lo2) continue;
          double o = 0;
          for (int j : nb) {
            const double er = r - det[j].row, ec = c - det[j].col;
            const double u = (det[j].radius - std::sqrt(er * er + ec * ec)) * inv_s;
            if (u <= Step::kLo) continue;
            double e, de;
            kStep(u, e, de);
            o += contrast[j] * e;
          }
          px.push_back({static_cast<float>(r), static_cast<float>(c), static_cast<float>(row[c] - o)});
        }
      }
      const int m = static_cast<int>(px.size());
      if (m < 12) continue;
      accumulate(px, inv_s, cur);
      const Fit start = cur;
      double lambda = 1e-3;
      bool ok = true;
      for (int it = 0; it < options_.iterations; ++it) {
        Eigen::Matrix<double, 5, 5> H;
        Eigen::Matrix<double, 5, 1> g;
        for (int u = 0; u < 5; ++u) {
          g[u] = cur.g[u];
          for (int v = 0; v < 5; ++v) H(u, v) = cur.H[u][v];
          H(u, u) *= 1 + lambda;
        }
        const Eigen::Matrix<double, 5, 1> step = H.ldlt().solve(g);
        if (!step.allFinite()) {
          ok = false;
          break;
        }
        const double move = std::hypot(step[0], step[1]), scale = move > 1.0 ? 1.0 / move : 1.0;
        Fit trial;
        for (int u = 0; u < 5; ++u) trial.p[u] = cur.p[u] + scale * step[u];
        accumulate(px, inv_s, trial);
        if (trial.rss <= cur.rss) {
          cur = trial;
          lambda = std::max(1e-7, lambda * 0.1);
          if (move * scale < 1e-4) break;
        } else {
          lambda *= 10;
        }
      }
      const double moved = std::hypot(cur.p[0] - start.p[0], cur.p[1] - start.p[1]);
      if (!ok || !(cur.p[3] > 0) || cur.p[2] < 0.05 * D || cur.p[2] > 0.6 * D || moved > 0.3 * D) continue;
      rss_total += cur.rss;
      // Covariance s_res^2 (J^T J)^-1 at the solution.
      Eigen::Matrix<double, 5, 5> H;
      for (int u = 0; u < 5; ++u)
        for (int v = 0; v < 5; ++v) H(u, v) = cur.H[u][v];
      const Eigen::Matrix<double, 5, 5> cov = H.inverse() * (cur.rss / std::max(1, m - 5));
      di.row = cur.p[0], di.col = cur.p[1], di.radius = cur.p[2];
      di.sigma_row = std::sqrt(std::max(0.0, cov(0, 0)));
      di.sigma_col = std::sqrt(std::max(0.0, cov(1, 1)));
      contrast[i] = cur.p[3];
      background[i] = cur.p[4];
    }
  }
  if (rss_out) *rss_out = rss_total;
}

Detections Refiner::refine(const cv::Mat& f, const std::vector<Peak>& peaks, double noise) {
  CV_Assert(f.type() == CV_32F);
  Detections det(peaks.size());
  for (std::size_t i = 0; i < peaks.size(); ++i) {
    det[i].row = peaks[i].row, det[i].col = peaks[i].col, det[i].radius = 0.45 * options_.diameter_px;
    det[i].sigma_row = det[i].sigma_col = 0.5 * options_.diameter_px;
    det[i].quality = peaks[i].snr;
  }
  for (int it = 0; it < options_.centroid_iterations; ++it) {
    paint(det, f.rows, f.cols);
    double moved = 0;
    for (std::size_t i = 0; i < det.size(); ++i) {
      const double r = det[i].row, c = det[i].col;
      centroid_step(f, static_cast<int>(i), noise, det[i]);
      moved = std::max(moved, std::hypot(det[i].row - r, det[i].col - c));
    }
    if (moved < options_.tolerance) break;
  }
  if (options_.method == Refinement::Centroid || det.empty()) return det;

  // Initial contrast: the feature image at the centroid (a flat disc).
  std::vector<double> contrast(det.size()), background(det.size(), 0.0);
  for (std::size_t i = 0; i < det.size(); ++i) {
    const int r = std::clamp(static_cast<int>(std::lround(det[i].row)), 0, f.rows - 1);
    const int c = std::clamp(static_cast<int>(std::lround(det[i].col)), 0, f.cols - 1);
    contrast[i] = std::max(0.05, static_cast<double>(f.at<float>(r, c)));
  }
  if (edge_width_ <= 0) {
    // Edge width: golden-section search for the s minimising the summed residual of a one-sweep fit of
    // every particle, on this (first) frame.
    auto cost = [&](double s) {
      Detections d = det;
      std::vector<double> a = contrast, b = background;
      double rss = 0;
      least_squares(f, d, a, b, s, 1, &rss);
      return rss;
    };
    double lo = 0.2, hi = std::max(0.5, 0.15 * options_.diameter_px);
    const double g = 0.5 * (std::sqrt(5.0) - 1);
    double x1 = hi - g * (hi - lo), x2 = lo + g * (hi - lo), f1 = cost(x1), f2 = cost(x2);
    for (int it = 0; it < 14; ++it) {
      if (f1 < f2)
        hi = x2, x2 = x1, f2 = f1, x1 = hi - g * (hi - lo), f1 = cost(x1);
      else
        lo = x1, x1 = x2, f1 = f2, x2 = lo + g * (hi - lo), f2 = cost(x2);
    }
    edge_width_ = 0.5 * (lo + hi);
  }
  least_squares(f, det, contrast, background, edge_width_, options_.sweeps, nullptr);
  return det;
}

}  // namespace granflow::tracking
