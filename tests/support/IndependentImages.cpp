// The independent image generator (IndependentImages.hpp: the formulas). Written without tracking/.
#include "IndependentImages.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <random>

#include <opencv2/imgcodecs.hpp>

#include "granflow/schema/Error.hpp"

namespace granflow::independent {

namespace {

// splitmix64 finaliser: independent generator seeds from (seed, stream).
std::uint64_t hash2(std::uint64_t a, std::uint64_t b) {
  std::uint64_t z = a * 0xd1b54a32d192ed03ULL + 0x9e3779b97f4a7c15ULL * (b + 0x632be59bd9b4e019ULL);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

void refuse(bool bad, const std::string& source, const std::string& field, double value,
            const std::string& allowed) {
  if (bad) throw InputError(source, field, fmt::format("{}", value), allowed);
}

// Normal CDF.
double Phi(double x) {
  return 0.5 * (1.0 + std::erf(x / std::numbers::sqrt2));
}

// S(x) = integral_0^x sqrt(a^2 - t^2) dt for |x| <= a.
double S(double a, double x) {
  x = std::clamp(x, -a, a);
  return 0.5 *
         (x * std::sqrt(std::max(0.0, a * a - x * x)) + a * a * std::asin(std::clamp(x / a, -1.0, 1.0)));
}

// Area of the disc of radius a at the origin inside the quadrant {X <= x, Y <= y}.
double quadrant_area(double a, double x, double y) {
  if (x <= -a || y <= -a) return 0;
  x = std::min(x, a);
  y = std::min(y, a);
  // Integrand over X in [-a, x]: min(y, s) + s, clipped at 0, with s = sqrt(a^2 - X^2). With w = sqrt(a^2 -
  // y^2), |X| < w has s > |y| (integrand y + s); |X| >= w has s <= |y| (integrand 2 s if y >= 0, else 0).
  const double w = std::sqrt(std::max(0.0, a * a - y * y));
  double A = 0;
  if (x > -w) {
    const double hi = std::min(x, w);
    A += y * (hi + w) + S(a, hi) - S(a, -w);
  }
  if (y >= 0) {
    A += 2 * (S(a, std::min(x, -w)) - S(a, -a));
    if (x > w) A += 2 * (S(a, x) - S(a, w));
  }
  return A;
}

// Sampled Gaussian kernel of standard deviation s, half-width ceil(4 s), normalised to sum 1.
std::vector<double> gaussian_kernel(double s) {
  const int h = static_cast<int>(std::ceil(4 * s));
  std::vector<double> k(2 * h + 1);
  double sum = 0;
  for (int i = -h; i <= h; ++i) sum += k[i + h] = std::exp(-0.5 * i * i / (s * s));
  for (double& v : k) v /= sum;
  return k;
}

// Adds the exact pixel coverage of the disc (r0, c0, a), convolved with a Gaussian of standard deviation
// sigma (0: none), times `weight`, to P (CV_64F, the image).
void add_blurred_disc(cv::Mat& P, double r0, double c0, double a, double sigma, double weight) {
  const int h = sigma > 0 ? static_cast<int>(std::ceil(4 * sigma)) : 0;
  const int H = static_cast<int>(std::ceil(a)) + h + 1;
  const int pr = static_cast<int>(std::lround(r0)), pc = static_cast<int>(std::lround(c0));
  const int n = 2 * H + 1;
  if (pr + H < 0 || pr - H >= P.rows || pc + H < 0 || pc - H >= P.cols) return;
  cv::Mat cov(n, n, CV_64F, cv::Scalar(0.0));
  for (int i = 0; i < n; ++i) {
    const double y0 = pr - H + i - 0.5 - r0, y1 = y0 + 1;  // pixel rows relative to the centre
    const double ny = y0 > 0 ? y0 : (y1 < 0 ? -y1 : 0.0), fy = std::max(std::abs(y0), std::abs(y1));
    for (int j = 0; j < n; ++j) {
      const double x0 = pc - H + j - 0.5 - c0, x1 = x0 + 1;
      const double nx = x0 > 0 ? x0 : (x1 < 0 ? -x1 : 0.0), fx = std::max(std::abs(x0), std::abs(x1));
      double v;
      if (nx * nx + ny * ny >= a * a)
        v = 0;  // the pixel's nearest point is outside
      else if (fx * fx + fy * fy <= a * a)
        v = 1;  // its farthest corner is inside
      else
        v = disc_rectangle_area(a, x0, x1, y0, y1);
      cov.at<double>(i, j) = v;
    }
  }
  cv::Mat out = cov;
  if (sigma > 0) {
    const std::vector<double> k = gaussian_kernel(sigma);
    cv::Mat tmp(n, n, CV_64F, cv::Scalar(0.0));
    out = cv::Mat(n, n, CV_64F, cv::Scalar(0.0));
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < n; ++j) {
        double s = 0;
        for (int t = -h; t <= h; ++t)
          if (j + t >= 0 && j + t < n) s += k[t + h] * cov.at<double>(i, j + t);
        tmp.at<double>(i, j) = s;
      }
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < n; ++j) {
        double s = 0;
        for (int t = -h; t <= h; ++t)
          if (i + t >= 0 && i + t < n) s += k[t + h] * tmp.at<double>(i + t, j);
        out.at<double>(i, j) = s;
      }
  }
  for (int i = 0; i < n; ++i) {
    const int r = pr - H + i;
    if (r < 0 || r >= P.rows) continue;
    double* row = P.ptr<double>(r);
    for (int j = 0; j < n; ++j) {
      const int c = pc - H + j;
      if (c >= 0 && c < P.cols) row[c] += weight * out.at<double>(i, j);
    }
  }
}

// Adds the pixel-integrated Gaussian spot (peak 1, standard deviation s) at (r0, c0) times weight to P.
void add_spot(cv::Mat& P, double r0, double c0, double s, double weight) {
  const int H = static_cast<int>(std::ceil(5 * s)) + 1;
  const int pr = static_cast<int>(std::lround(r0)), pc = static_cast<int>(std::lround(c0));
  std::vector<double> fr(2 * H + 1), fc(2 * H + 1);
  for (int i = -H; i <= H; ++i) {
    fr[i + H] = Phi((pr + i + 0.5 - r0) / s) - Phi((pr + i - 0.5 - r0) / s);
    fc[i + H] = Phi((pc + i + 0.5 - c0) / s) - Phi((pc + i - 0.5 - c0) / s);
  }
  const double norm = 2 * std::numbers::pi * s * s * weight;
  for (int i = -H; i <= H; ++i) {
    const int r = pr + i;
    if (r < 0 || r >= P.rows) continue;
    double* row = P.ptr<double>(r);
    for (int j = -H; j <= H; ++j) {
      const int c = pc + j;
      if (c >= 0 && c < P.cols) row[c] += norm * fr[i + H] * fc[j + H];
    }
  }
}

// How far beyond its radius a particle's image reaches, for the truth's visibility.
double reach(const Optics& o, double a) {
  return o.look == Look::BrightSpot ? std::max(a, 3 * o.spot_sigma * a) : a;
}

// Keeps the particles whose reach meets the image rectangle.
Truth visible(const Truth& all, const Optics& o) {
  Truth v;
  for (const Disc& d : all) {
    const double dr = std::max({-0.5 - d.row, 0.0, d.row - (o.rows - 0.5)});
    const double dc = std::max({-0.5 - d.col, 0.0, d.col - (o.cols - 0.5)});
    const double R = reach(o, d.radius);
    if (dr * dr + dc * dc < R * R) v.push_back(d);
  }
  return v;
}

void check_population(const Population& p, const std::string& src) {
  refuse(!(p.diameter >= 1 && p.diameter <= 1000), src, "diameter", p.diameter, "1 to 1000 px");
  refuse(!(p.spread >= 0 && p.spread < 1), src, "spread", p.spread, "[0, 1)");
  refuse(!(p.gap >= 0 && p.gap <= p.diameter), src, "gap", p.gap, "0 to the diameter");
}

double draw_radius(std::mt19937_64& rng, const Population& p) {
  std::uniform_real_distribution<double> u(1 - p.spread, 1 + p.spread);
  return 0.5 * p.diameter * u(rng);
}

// A uniform cell list over [r_lo, r_lo + Lr) x [c_lo, c_lo + Lc) (optionally periodic).
struct Cells {
  double r_lo, c_lo, size;
  int nr, nc;
  std::vector<std::vector<int>> cell;
  Cells(double r_lo_, double c_lo_, double Lr, double Lc, double min_size)
      : r_lo(r_lo_), c_lo(c_lo_), size(min_size) {
    nr = std::max(1, static_cast<int>(Lr / min_size));
    nc = std::max(1, static_cast<int>(Lc / min_size));
    size = std::min(Lr / nr, Lc / nc);  // >= min_size
    size = std::max(size, min_size);
    nr = std::max(1, static_cast<int>(std::ceil(Lr / size)));
    nc = std::max(1, static_cast<int>(std::ceil(Lc / size)));
    cell.resize(static_cast<std::size_t>(nr) * nc);
  }
  int index(double r, double c) const {
    const int a = std::clamp(static_cast<int>(std::floor((r - r_lo) / size)), 0, nr - 1);
    const int b = std::clamp(static_cast<int>(std::floor((c - c_lo) / size)), 0, nc - 1);
    return a * nc + b;
  }
};

}  // namespace

const char* to_string(Look look) {
  switch (look) {
    case Look::DarkDisc:
      return "dark_disc";
    case Look::BrightDisc:
      return "bright_disc";
    case Look::BrightSpot:
      return "bright_spot";
  }
  return "?";
}

double disc_rectangle_area(double a, double x0, double x1, double y0, double y1) {
  if (x1 <= x0 || y1 <= y0 || a <= 0) return 0;
  return quadrant_area(a, x1, y1) - quadrant_area(a, x0, y1) - quadrant_area(a, x1, y0) +
         quadrant_area(a, x0, y0);
}

void Optics::check(const std::string& src) const {
  refuse(!(rows >= 8 && rows <= 20000), src, "rows", rows, "8 to 20000");
  refuse(!(cols >= 8 && cols <= 20000), src, "cols", cols, "8 to 20000");
  refuse(!(background > 0 && background <= 1), src, "background", background, "(0, 1]");
  refuse(!(contrast > 0 && contrast <= 1), src, "contrast", contrast, "(0, 1]");
  if (look == Look::DarkDisc)
    refuse(contrast > background, src, "contrast", contrast, "at most the background for dark discs");
  else
    refuse(background + contrast > 1, src, "contrast", contrast,
           "at most 1 - background for bright particles");
  refuse(!(psf_sigma >= 0 && psf_sigma <= 20), src, "psf_sigma", psf_sigma, "0 to 20 px");
  refuse(!(spot_sigma > 0 && spot_sigma <= 5), src, "spot_sigma", spot_sigma, "(0, 5] particle radii");
  refuse(!(spot_core >= 0 && spot_core <= 1), src, "spot_core", spot_core, "[0, 1] particle radii");
  refuse(!(vignetting >= 0 && vignetting < 1), src, "vignetting", vignetting, "[0, 1)");
  for (double f : optical_centre) refuse(!(f >= 0 && f <= 1), src, "optical_centre", f, "[0, 1]");
  refuse(!(snr >= 0 && std::isfinite(snr)), src, "snr", snr, ">= 0 (0: no temporal noise)");
  refuse(!(read_noise >= 0 && read_noise <= 1e4), src, "read_noise", read_noise, "0 to 1e4 electrons");
  refuse(!(prnu >= 0 && prnu <= 0.2), src, "prnu", prnu, "0 to 0.2");
  refuse(!(dark_offset >= 0 && dark_offset <= 0.5), src, "dark_offset", dark_offset, "0 to 0.5");
  refuse(bit_depth != 8 && bit_depth != 16, src, "bit_depth", bit_depth, "8 or 16");
  if (snr > 0) {
    const double q = 1.0 / ((1 << bit_depth) - 1);
    const double T = (contrast / snr) * (contrast / snr) - q * q / 12;
    refuse(T <= 0, src, "snr", snr,
           fmt::format("below {:.4g}: the quantisation noise alone gives that at this contrast and bit depth",
                       contrast / (q / std::sqrt(12.0))));
  }
}

double Optics::full_well() const {
  if (snr <= 0) return 0;
  const double q = 1.0 / ((1 << bit_depth) - 1);
  const double T = (contrast / snr) * (contrast / snr) - q * q / 12;
  return (background + std::sqrt(background * background + 4 * T * read_noise * read_noise)) / (2 * T);
}

double Optics::background_noise() const {
  const double q = 1.0 / ((1 << bit_depth) - 1);
  if (snr <= 0) return q / std::sqrt(12.0);
  const double fw = full_well();
  return std::sqrt((background * fw + read_noise * read_noise) / (fw * fw) + q * q / 12);
}

cv::Mat scene_light(const Truth& particles, const Optics& o) {
  o.check("independent optics");
  cv::Mat P(o.rows, o.cols, CV_64F, cv::Scalar(0.0));
  for (const Disc& d : particles) {
    if (o.look != Look::BrightSpot)
      add_blurred_disc(P, d.row, d.col, d.radius, o.psf_sigma, 1.0);
    else if (o.spot_core > 0)
      add_blurred_disc(P, d.row, d.col, o.spot_core * d.radius, o.spot_sigma * d.radius, 1.0);
    else
      add_spot(P, d.row, d.col, o.spot_sigma * d.radius, 1.0);
  }
  // Vignetting: V = (1 + rho^2 / f^2)^-2, V = 1 - vignetting at the farthest corner.
  const double cr = o.optical_centre[0] * (o.rows - 1), cc = o.optical_centre[1] * (o.cols - 1);
  double rho_max2 = 0;
  for (double r : {0.0, o.rows - 1.0})
    for (double c : {0.0, o.cols - 1.0})
      rho_max2 = std::max(rho_max2, (r - cr) * (r - cr) + (c - cc) * (c - cc));
  const double inv_f2 = o.vignetting > 0 ? (1.0 / std::sqrt(1 - o.vignetting) - 1) / rho_max2 : 0;
  const double sign = o.look == Look::DarkDisc ? -1 : 1;
  cv::Mat L(o.rows, o.cols, CV_64F);
  for (int r = 0; r < o.rows; ++r) {
    const double* p = P.ptr<double>(r);
    double* l = L.ptr<double>(r);
    for (int c = 0; c < o.cols; ++c) {
      const double rho2 = (r - cr) * (r - cr) + (c - cc) * (c - cc), u = 1 + rho2 * inv_f2;
      l[c] = std::max(0.0, (o.background + sign * o.contrast * p[c]) / (u * u));
    }
  }
  return L;
}

cv::Mat render(const Truth& particles, const Optics& o, std::int64_t frame) {
  const cv::Mat L = scene_light(particles, o);
  const double fw = o.full_well();
  const int top = (1 << o.bit_depth) - 1;
  std::mt19937_64 fixed(hash2(o.seed, 0x50a7));  // the PRNU pattern: the same in every frame
  std::mt19937_64 rng(hash2(o.seed, 1000 + static_cast<std::uint64_t>(frame)));
  std::normal_distribution<double> n_fixed(0, 1), n01(0, 1);  // one each: a distribution caches a draw
  cv::Mat out(o.rows, o.cols, o.bit_depth == 16 ? CV_16U : CV_8U);
  for (int r = 0; r < o.rows; ++r) {
    const double* l = L.ptr<double>(r);
    for (int c = 0; c < o.cols; ++c) {
      const double g = o.prnu > 0 ? std::max(0.0, 1 + o.prnu * n_fixed(fixed)) : 1.0;
      double v = g * l[c];  // fraction of full scale, before the temporal noise
      if (fw > 0) {
        const double lambda = fw * v;
        double e = lambda > 0 ? static_cast<double>(std::poisson_distribution<long long>(lambda)(rng)) : 0.0;
        e += o.read_noise * n01(rng);
        v = e / fw;
      }
      const double dn = std::clamp(std::round((o.dark_offset + v) * top), 0.0, static_cast<double>(top));
      if (o.bit_depth == 16)
        out.at<std::uint16_t>(r, c) = static_cast<std::uint16_t>(dn);
      else
        out.at<std::uint8_t>(r, c) = static_cast<std::uint8_t>(dn);
    }
  }
  return out;
}

std::vector<Truth> drift_scene(const Optics& o, const Population& pop, const DriftSpec& s) {
  const std::string src = "independent drift scene";
  o.check(src);
  check_population(pop, src);
  refuse(!(s.frames >= 1 && s.frames <= 100000), src, "frames", s.frames, "1 to 100000");
  refuse(!(std::abs(s.v_row) <= 1000 && std::abs(s.v_col) <= 1000), src, "v_row / v_col",
         std::max(std::abs(s.v_row), std::abs(s.v_col)), "at most 1000 px per frame");
  refuse(!(std::abs(s.shear) * s.frames < 0.5), src, "shear", s.shear, "|shear| * frames < 0.5");
  refuse(!(s.area_fraction > 0 && s.area_fraction <= 0.55), src, "area_fraction", s.area_fraction,
         "(0, 0.55] (random sequential addition saturates near 0.54)");
  const double T = s.frames - 1, a_max = 0.5 * pop.diameter * (1 + pop.spread), m = 2 * a_max + 2;
  // Frame-0 region whose particles can be seen at some frame.
  const double travel_r =
      (std::abs(s.v_row) + std::abs(s.shear) * (0.5 * o.cols + m + std::abs(s.v_col) * T)) * T;
  const double travel_c = std::abs(s.v_col) * T;
  const double r_lo = -0.5 - m - travel_r, r_hi = o.rows - 0.5 + m + travel_r;
  const double c_lo = -0.5 - m - travel_c, c_hi = o.cols - 0.5 + m + travel_c;
  const double Lr = r_hi - r_lo, Lc = c_hi - c_lo;
  const double contact = 2 * a_max + pop.gap;
  const double search =
      contact / (1 - std::abs(s.shear) * T);  // frame-0 distance within which pairs can meet
  Cells cells(r_lo, c_lo, Lr, Lc, contact);
  const int reach_cells = static_cast<int>(std::ceil(search / cells.size));
  std::vector<Disc> all;
  std::mt19937_64 rng(hash2(s.seed, 0xd41f7));
  std::uniform_real_distribution<double> ur(r_lo, r_hi), uc(c_lo, c_hi);
  const double target = s.area_fraction * Lr * Lc;
  double area = 0;
  const std::int64_t max_attempts =
      static_cast<std::int64_t>(400 * target / (std::numbers::pi * a_max * a_max)) + 1000;
  for (std::int64_t attempt = 0; attempt < max_attempts && area < target; ++attempt) {
    const double a = draw_radius(rng, pop), r0 = ur(rng), c0 = uc(rng);
    const int ci = cells.index(r0, c0), ca = ci / cells.nc, cb = ci % cells.nc;
    bool ok = true;
    for (int x = std::max(0, ca - reach_cells); ok && x <= std::min(cells.nr - 1, ca + reach_cells); ++x)
      for (int y = std::max(0, cb - reach_cells); ok && y <= std::min(cells.nc - 1, cb + reach_cells); ++y)
        for (int k : cells.cell[static_cast<std::size_t>(x) * cells.nc + y]) {
          const Disc& q = all[k];
          // Relative position at frame t: (dr + shear * dc * t, dc); its smallest norm over t in [0, T].
          const double dr = r0 - q.row, dc = c0 - q.col, w = s.shear * dc;
          const double t = w != 0 ? std::clamp(-dr / w, 0.0, T) : 0.0;
          const double er = dr + w * t, need = a + q.radius + pop.gap;
          if (er * er + dc * dc < need * need) {
            ok = false;
            break;
          }
        }
    if (!ok) continue;
    cells.cell[ci].push_back(static_cast<int>(all.size()));
    all.push_back({static_cast<std::int64_t>(all.size()) + 1, r0, c0, a});
    area += std::numbers::pi * a * a;
  }
  std::vector<Truth> frames(s.frames);
  for (int t = 0; t < s.frames; ++t) {
    Truth moved;
    moved.reserve(all.size());
    for (const Disc& d : all)
      moved.push_back(
          {d.id, d.row + (s.v_row + s.shear * (d.col - 0.5 * o.cols)) * t, d.col + s.v_col * t, d.radius});
    frames[t] = visible(moved, o);
  }
  return frames;
}

std::vector<Truth> brownian_scene(const Optics& o, const Population& pop, const BrownianSpec& s) {
  const std::string src = "independent Brownian scene";
  o.check(src);
  check_population(pop, src);
  refuse(!(s.frames >= 1 && s.frames <= 100000), src, "frames", s.frames, "1 to 100000");
  refuse(!(s.D >= 0 && s.D <= 1e4), src, "D", s.D, "0 to 1e4 px^2 per frame");
  refuse(!(s.area_fraction > 0 && s.area_fraction <= 0.5), src, "area_fraction", s.area_fraction, "(0, 0.5]");
  refuse(!(s.substeps >= 0 && s.substeps <= 10000), src, "substeps", s.substeps, "0 (automatic) to 10000");
  const double step0 = 0.05 * pop.diameter;
  const int sub =
      s.substeps > 0 ? s.substeps : std::max(1, static_cast<int>(std::ceil(2 * s.D / (step0 * step0))));
  const double a_max = 0.5 * pop.diameter * (1 + pop.spread), m = 2 * a_max + 2;
  const double r_lo = -0.5 - m, c_lo = -0.5 - m, Lr = o.rows + 2 * m, Lc = o.cols + 2 * m;
  const double contact = 2 * a_max + pop.gap;
  Cells cells(r_lo, c_lo, Lr, Lc, contact);
  std::vector<Disc> p;
  std::vector<int> cell_of;
  std::mt19937_64 rng(hash2(s.seed, 0xb0b));
  std::uniform_real_distribution<double> u01(0, 1);
  auto wrap = [](double x, double lo, double L) {  // x itself when inside [lo, lo + L)
    if (x >= lo && x < lo + L) return x;
    double y = std::fmod(x - lo, L);
    if (y < 0) y += L;
    return lo + y;
  };
  auto min_image = [](double d, double L) { return d - L * std::round(d / L); };
  // No overlap of particle `self` (or none: -1) placed at (r, c) with radius a.
  auto free_at = [&](double r, double c, double a, int self) {
    const int ci = cells.index(r, c), ca = ci / cells.nc, cb = ci % cells.nc;
    for (int x = -1; x <= 1; ++x)
      for (int y = -1; y <= 1; ++y) {
        const int xa = (ca + x + cells.nr) % cells.nr, yb = (cb + y + cells.nc) % cells.nc;
        for (int k : cells.cell[static_cast<std::size_t>(xa) * cells.nc + yb]) {
          if (k == self) continue;
          const double dr = min_image(r - p[k].row, Lr), dc = min_image(c - p[k].col, Lc);
          const double need = a + p[k].radius + pop.gap;
          if (dr * dr + dc * dc < need * need) return false;
        }
      }
    return true;
  };
  // Initial positions: random sequential addition in the periodic box.
  const double target = s.area_fraction * Lr * Lc;
  double area = 0;
  const std::int64_t max_attempts =
      static_cast<std::int64_t>(400 * target / (std::numbers::pi * a_max * a_max)) + 1000;
  for (std::int64_t attempt = 0; attempt < max_attempts && area < target; ++attempt) {
    const double a = draw_radius(rng, pop), r = r_lo + Lr * u01(rng), c = c_lo + Lc * u01(rng);
    if (!free_at(r, c, a, -1)) continue;
    const int ci = cells.index(r, c);
    cells.cell[ci].push_back(static_cast<int>(p.size()));
    cell_of.push_back(ci);
    p.push_back({static_cast<std::int64_t>(p.size()) + 1, r, c, a});
    area += std::numbers::pi * a * a;
  }
  std::int64_t next_id = static_cast<std::int64_t>(p.size()) + 1;
  const double sd = std::sqrt(2 * s.D / sub);
  std::normal_distribution<double> step(0, sd);
  std::vector<int> order(p.size());
  for (std::size_t k = 0; k < order.size(); ++k) order[k] = static_cast<int>(k);
  std::vector<Truth> frames(s.frames);
  for (int t = 0; t < s.frames; ++t) {
    if (t > 0)
      for (int k = 0; k < sub; ++k) {
        std::shuffle(order.begin(), order.end(), rng);
        for (int i : order) {
          const double nr = p[i].row + step(rng), nc = p[i].col + step(rng);
          const double wr = wrap(nr, r_lo, Lr), wc = wrap(nc, c_lo, Lc);
          if (!free_at(wr, wc, p[i].radius, i)) continue;  // hard core: the move is rejected
          if (wr != nr || wc != nc) p[i].id = next_id++;   // crossed the periodic boundary: a new particle
          p[i].row = wr, p[i].col = wc;
          const int ci = cells.index(wr, wc);
          if (ci != cell_of[i]) {
            auto& old = cells.cell[cell_of[i]];
            old.erase(std::find(old.begin(), old.end(), i));
            cells.cell[ci].push_back(i);
            cell_of[i] = ci;
          }
        }
      }
    frames[t] = visible(p, o);
  }
  return frames;
}

void write_sequence(const std::string& dir, const std::vector<Truth>& truth, const Optics& optics) {
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw RuntimeFailure(fmt::format("{}: cannot create the directory: {}", dir, ec.message()));
  const std::string csv_path = (fs::path(dir) / "truth.csv").string();
  std::ofstream csv(csv_path);
  if (!csv) throw RuntimeFailure(fmt::format("{}: cannot write", csv_path));
  csv << "frame,id,row,col,radius_px,x,y\n";
  for (std::size_t k = 0; k < truth.size(); ++k) {
    const std::string png = (fs::path(dir) / fmt::format("frame_{:05d}.png", k)).string();
    if (!cv::imwrite(png, render(truth[k], optics, static_cast<std::int64_t>(k))))
      throw RuntimeFailure(fmt::format("{}: cannot write the image", png));
    for (const Disc& d : truth[k])
      csv << fmt::format("{},{},{:.6f},{:.6f},{:.6f},{:.6f},{:.6f}\n", k, d.id, d.row, d.col, d.radius, d.col,
                         d.row);
  }
  csv.close();
  if (!csv) throw RuntimeFailure(fmt::format("{}: write failed", csv_path));
}

}  // namespace granflow::independent
