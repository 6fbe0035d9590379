// The virtual laser sheet: images of an index-matched packing, made from simulated particle positions, with
// the exact positions kept as ground truth, so the tracker's errors are measured rather than assumed.
//
// Image formation (paper section II A: a laser sheet through a fluorescent, index-matched fluid; the glass
// beads do not fluoresce and appear dark with a flat intensity on a bright background):
//   - the sheet is a slab of thickness t centred on the sheet position along the unmeasured axis (y for an xz
//     sheet) with uniform intensity across it (a top hat);
//   - at an in-plane point p, a sphere of radius r centred at distance h from the sheet's mid-plane and at
//     in-plane distance rho from p occupies the chord |n - n_c| <= sqrt(r^2 - rho^2) of the line through p
//     normal to the sheet; the fraction of the sheet's light it removes is the overlap of that chord with the
//     slab divided by t ("occupancy", 0..1). For t -> 0 a particle is a disc of radius sqrt(r^2 - h^2).
//   - brightness = illumination(p) * (background - (background - particle) * occupancy) + index-mismatch
//   spots,
//     integrated over each pixel (supersampled where a disc edge crosses the pixel), blurred by a Gaussian
//     point-spread function, then photo-electron shot noise (Poisson), Gaussian read noise, quantisation.
// The ground truth of a frame is every particle whose occupancy is non-zero somewhere in the image, at its
// exact in-plane centre (the disc centre, whatever h is).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "granflow/schema/Trajectory.hpp"
#include "granflow/tracking/Calibration.hpp"

namespace granflow::tracking {

struct SheetImaging {
  // Camera geometry, sheet plane, position and thickness, and the frame interval: the same calibration the
  // tracker uses to convert back to d and tau.
  Calibration camera;
  int rows = 480, cols = 512;  // image size, px (the paper's CCD: 512 x 480)
  double background = 0.6;     // brightness of the lit fluid, fraction of full scale (0, 1]; 0.6 leaves room
                               // for the noise: < 0.01 % of pixels clip at SNR 5
  double particle = 0.1;  // brightness where a particle blocks the whole sheet thickness, [0, background)
  double blur = 0.6;      // px, standard deviation of the Gaussian point-spread function (0 = none)
  // Illumination non-uniformity: brightness multiplied by 1 + illumination * g(row, col), g a smooth field in
  // [-1, 1] (a gradient across the image plus streaks along the beam, which runs along the columns), fixed
  // by the seed.
  double illumination = 0;
  // Refractive-index mismatch: on average `spots` small bright spots per particle (light leaking through), at
  // fixed places on each particle (they move with it), Gaussian of `spot_radius` px, peak brightness
  // spot_contrast * (background - particle).
  double spots = 0;
  double spot_contrast = 0.3;
  double spot_radius = 1.5;
  // Noise. snr > 0 sets full_well so that (background - particle) / (noise standard deviation at the
  // background level) = snr, given read_noise; otherwise full_well (electrons at full scale, 0 = no shot
  // noise) and read_noise (electrons) are used as given.
  double snr = 0;
  double full_well = 0;
  double read_noise = 0;
  int bit_depth = 8;    // 8 or 16
  int supersample = 8;  // subsamples per pixel side where a disc edge crosses a pixel, 1..32
  std::uint64_t seed = 1;

  // Throws InputError(source, field, value, allowed).
  void check(const std::string& source) const;
  // full_well in electrons implied by snr (or full_well itself when snr = 0).
  double effective_full_well() const;
  std::string describe() const;  // YAML block "imaging:"
};

// A particle as the renderer sees it: its centre in d (x, y, z) and radius in d.
struct SheetParticle {
  std::int64_t id = 0;
  double x = 0, y = 0, z = 0;
  double radius = 0.5;
};

// The ground truth of one frame: the visible particles and their in-plane centres.
struct SheetTruth {
  std::int64_t id = 0;
  double row = 0, col = 0;    // px
  double section_radius = 0;  // radius of the particle's cross-section with the sheet's mid-plane, d (0 if
                              // the mid-plane misses it but the slab does not)
  double radius = 0;          // particle radius, d
};

// Renders one frame (CV_16U for bit_depth 16, else CV_8U). `frame` selects the noise realisation. Appends the
// visible particles to *truth when given.
cv::Mat render_sheet(const std::vector<SheetParticle>& particles, const SheetImaging& imaging,
                     std::int64_t frame, std::vector<SheetTruth>* truth = nullptr);

// Which simulation frames to image, and when.
struct RenderTiming {
  double start = -1;        // tau of the first image; < 0: the file's first frame
  std::int64_t frames = 0;  // images to make (0: as many as the file's time range holds)
  // Interval between images: exactly one of these is > 0. interval_drop is the mean distance (d) the
  // particles in the image window drop between images, measured on the file's first two frames there.
  double interval_tau = 0;
  double interval_drop = 0;
};

struct RenderSummary {
  std::int64_t images = 0;
  double interval_tau = 0;         // the interval used (from interval_drop when given)
  double mean_drop_per_frame = 0;  // d, measured in the window
  double mean_visible = 0;         // visible particles per image
  std::string truth_path;
  double seconds = 0;
};

// A render configuration as YAML: the blocks `calibration` (camera and sheet; the time unit and interval come
// from the simulation file and `timing`), `imaging` (the SheetImaging keys) and `timing` (start, frames,
// interval_tau | interval_drop) -- the layout of the render.yaml that render_sequence writes, so a render can
// be repeated from its own record. Unknown keys are refused with file, line and key.
struct RenderConfig {
  SheetImaging imaging;
  RenderTiming timing;
};
RenderConfig parse_render_config(const std::string& text, const std::string& file);

// Renders images of a simulation trajectory file (3 measured axes, with diameters or a uniform diameter of
// 1 d) into `out_dir` as img_00000.png, ... (frame numbers from 0), writes the ground truth `truth.h5`
// (schema v1, source = rendered, axes = the sheet plane, quality = cross-section radius in d) and
// `render.yaml` (the imaging, timing and calibration, which `granflow track` reads). Positions between the
// file's frames are interpolated linearly (a particle missing from either bracketing frame is left out).
// Every image and the truth file are written atomically; the truth file last.
RenderSummary render_sequence(const std::string& simulation_path, const SheetImaging& imaging,
                              const RenderTiming& timing, const std::string& out_dir);

}  // namespace granflow::tracking
