// An independent generator of particle images with exact ground truth, for testing the tracker on images it
// did not make. It shares no code with `granflow render` (tracking/VirtualSheet) or with the tracker's
// models: it includes nothing from tracking/, and it is written from the physics of the image with a
// different edge profile, noise model, illumination and particle population (see "Differences" at the end).
//
// Pixel convention (the tracker's, tracking/Detection.hpp): pixel (r, c) covers [r - 1/2, r + 1/2] x
// [c - 1/2, c + 1/2], its centre at integer (r, c); rows grow downwards. All lengths are in px, times in
// frames.
//
// Image formation, per frame, for particles i (centre (r_i, c_i), radius a_i px):
//   1. Profile P(r, c) in [0, 1], the particles' share of each pixel (summed over particles):
//      - disc models (DarkDisc, BrightDisc): the exact area coverage of pixel (r, c) by the disc, computed
//        analytically (the area of a disc inside a rectangle, from the antiderivative of sqrt(a^2 - x^2):
//        S(x) = (x sqrt(a^2 - x^2) + a^2 asin(x / a)) / 2), then convolved with a Gaussian point-spread
//        function of standard deviation psf_sigma px (separable, sampled and normalised to sum 1, so the
//        integrated coverage pi a^2 is kept exactly). Each disc is covered and blurred on its own patch,
//        which extends beyond the image where the disc does, so a disc cut by the border is blurred as the
//        camera would see it (the PSF is linear: the sum of blurred discs is the blurred scene).
//      - BrightSpot with spot_core = 0: a Gaussian spot of standard deviation s_i = spot_sigma * a_i,
//        integrated over the pixel with erf:
//          P = 2 pi s^2 * [Phi((r + 1/2 - r_i) / s) - Phi((r - 1/2 - r_i) / s)]
//                       * [Phi((c + 1/2 - c_i) / s) - Phi((c - 1/2 - c_i) / s)],   Phi the normal CDF,
//        the pixel average of exp(-rho^2 / (2 s^2)): peak 1 at the centre of the continuous spot, integral
//        2 pi s^2 px^2.
//      - BrightSpot with spot_core > 0: a flat-top spot: the exact coverage of a disc of radius
//        spot_core * a_i convolved with a Gaussian of standard deviation s_i (sampled, normalised),
//        integral pi (spot_core a_i)^2.
//   2. Scene light L = V(r, c) * (background + sign * contrast * P), sign = -1 for DarkDisc (beads blocking a
//      bright, fluorescent fluid), +1 for BrightDisc and BrightSpot (light from the particles on a dim
//      background), clamped at 0. V is the illumination (vignetting):
//          V = (1 + rho^2 / f^2)^-2   (the cos^4 law, tan(theta) = rho / f),
//      rho the distance from the optical centre (optical_centre, fractions of the image size), f chosen so
//      that V = 1 - vignetting at the image corner farthest from the optical centre. V = 1 at the optical
//      centre.
//   3. Sensor: expected photo-electrons lambda = FW * G(r, c) * L, with G = 1 + prnu * N(0, 1) a fixed
//      photo-response non-uniformity (one pattern per seed, the same in every frame). Electrons
//      e ~ Poisson(lambda) + N(0, read_noise^2) (read noise in electrons). Output, in fractions of full
//      scale:
//          v = dark_offset + e / FW,   quantised to round(v * (2^bits - 1)), clipped to [0, 2^bits - 1].
//      With snr = 0 there is no temporal noise (e = lambda); PRNU and the dark offset still apply.
//   4. SNR (documented definition): snr = contrast / sigma_bg, sigma_bg the temporal noise standard deviation
//      (shot + read + quantisation, without PRNU, which is fixed in time) at the background level at the
//      optical centre (V = 1, G = 1), in fractions of full scale:
//          sigma_bg^2 = (background * FW + read_noise^2) / FW^2 + q^2 / 12,   q = 1 / (2^bits - 1).
//      Given snr, FW is the positive root of T FW^2 - background FW - read_noise^2 = 0 with
//      T = (contrast / snr)^2 - q^2 / 12 (refused when T <= 0: the quantisation alone is noisier).
//
// Ground truth of a frame: every particle whose disc (radius a_i; for BrightSpot radius max(a_i, 3 s_i), the
// spot's reach) meets the image rectangle [-1/2, rows - 1/2] x [-1/2, cols - 1/2], with its exact centre and
// radius a_i in px.
//
// Particle population (polydisperse): diameters uniform in [diameter (1 - spread), diameter (1 + spread)].
//
// Motion (non-overlapping: centre distances >= a_i + a_j + gap at every frame):
//   - drift_scene: a random sequential addition (RSA) packing of the population at a target area fraction,
//     placed at frame 0 over the region the image sees during the sequence, moving as
//         r(t) = r0 + (v_row + shear * (c0 - cols / 2)) t,   c(t) = c0 + v_col t;
//     with shear the pairs are checked over all frames (the relative motion is linear in t), so particles
//     enter and leave through the borders and never overlap.
//   - brownian_scene: hard-core Brownian motion in a periodic box of the image extended by a margin
//     (diameter max + 2 px) on each side: each frame is `substeps` Monte Carlo sweeps; each sweep proposes
//     for every particle (random order) a Gaussian step of variance 2 D / substeps per axis and rejects it if
//     it would overlap another particle. D (px^2 / frame) is the free diffusion constant; rejections
//     (collisions) lower the short-time MSD at high density, so the exact MSD is that of the returned truth.
//     A particle crossing the periodic box boundary (outside the image) gets a new id, so no truth track
//     jumps.
//
// Differences from granflow render (so a tracker tuned to one does not pass the other by construction):
// analytic pixel coverage instead of supersampled occupancy; a sampled Gaussian PSF of another width;
// erf-integrated Gaussian spots; PRNU and a dark offset in the sensor, and an SNR defined with the
// quantisation; cos^4 vignetting instead of a gradient with streaks; polydisperse particles both larger and
// smaller than nominal in a random (RSA) packing instead of a lattice; Brownian motion.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace granflow::independent {

enum class Look { DarkDisc, BrightDisc, BrightSpot };
const char* to_string(Look look);

struct Optics {
  Look look = Look::DarkDisc;
  int rows = 480, cols = 512;
  double background = 0.7;  // scene light of the background, fraction of full scale (DarkDisc: the lit fluid)
  double contrast = 0.5;    // |particle - background| at the optical centre, fraction of full scale
  double psf_sigma = 0.8;   // px, Gaussian PSF of the disc models (0: none)
  double spot_sigma = 0.4;  // BrightSpot: Gaussian sigma as a fraction of the particle radius
  double spot_core = 0;     // BrightSpot: radius of a flat-top core as a fraction of the particle radius
  double vignetting = 0;    // fractional fall-off of the light at the farthest corner, [0, 1)
  double optical_centre[2] = {0.55, 0.42};  // (row, col) of the optical axis, fractions of rows, cols
  double snr = 0;             // contrast / temporal noise at the background (0: no temporal noise)
  double read_noise = 3;      // electrons rms
  double prnu = 0;            // rms relative pixel gain (fixed pattern)
  double dark_offset = 0.02;  // fraction of full scale
  int bit_depth = 8;          // 8 or 16
  std::uint64_t seed = 1;     // the PRNU pattern and each frame's noise (with the frame number)

  // Throws granflow::InputError(source, field, value, allowed) for impossible values.
  void check(const std::string& source) const;
  // Electrons at full scale implied by snr (0 when snr = 0).
  double full_well() const;
  // The temporal noise standard deviation at the background (fraction of full scale) that snr implies.
  double background_noise() const;
};

// One particle in one frame: exact centre and radius, px.
struct Disc {
  std::int64_t id = 0;
  double row = 0, col = 0, radius = 0;
};
using Truth = std::vector<Disc>;

struct Population {
  double diameter = 20;  // nominal image diameter, px
  double spread = 0.1;   // diameters uniform in [diameter (1 - spread), diameter (1 + spread)]
  double gap = 0.5;      // px, smallest surface-to-surface distance
};

struct DriftSpec {
  int frames = 20;
  double v_row = 0.2, v_col = 0;  // px / frame
  double shear = 0;               // d v_row / d col, 1 / frame (|shear| * frames < 0.5)
  double area_fraction = 0.5;     // target of the RSA packing (it saturates near 0.54)
  std::uint64_t seed = 1;
};

struct BrownianSpec {
  int frames = 50;
  double D = 1;                // px^2 / frame, free diffusion constant
  double area_fraction = 0.2;  // of the periodic box
  int substeps = 0;            // Monte Carlo sweeps per frame; 0: ceil(2 D / (0.05 diameter)^2), >= 1
  std::uint64_t seed = 1;
};

// The truth of every frame (index = frame number). Throws InputError for impossible specifications.
std::vector<Truth> drift_scene(const Optics& optics, const Population& pop, const DriftSpec& spec);
std::vector<Truth> brownian_scene(const Optics& optics, const Population& pop, const BrownianSpec& spec);

// The noise-free, un-quantised scene light L (CV_64F, fraction of full scale, before the sensor) of one
// frame.
cv::Mat scene_light(const Truth& particles, const Optics& optics);
// The image of one frame as the camera records it (CV_8U or CV_16U); `frame` selects the noise realisation.
cv::Mat render(const Truth& particles, const Optics& optics, std::int64_t frame);

// Exact area of the disc of radius a centred at the origin inside the rectangle [x0, x1] x [y0, y1].
double disc_rectangle_area(double a, double x0, double x1, double y0, double y1);

// Writes frame_00000.png, ... and truth.csv (columns frame,id,row,col,radius_px,x,y; x = col, y = row as
// trackpy names them) into `dir` (created). Throws granflow::RuntimeFailure when a file cannot be written.
void write_sequence(const std::string& dir, const std::vector<Truth>& truth, const Optics& optics);

}  // namespace granflow::independent
