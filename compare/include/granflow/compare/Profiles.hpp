// Profiles of the flow (paper section III, Figs. 3, 4, 14 and III A):
//  - velocity_profile: mean of one velocity component binned along one coordinate (Fig. 3a: v_x(y) in
//    80 d < x < 100 d; Fig. 3b,c: v_z(z), v_x(z) within a layer), optionally normalised (Figs. 3a, 6);
//  - number_density: number of particle centres per unit volume n(y) (Fig. 4), optionally volume weighted;
//  - shear_rates: the local shear rate |dv_x/dy|(y) and its density-weighted mean over each layer (Fig. 14,
//    section V A);
//  - top_surface: height of the free surface x_top(t) and a linear fit (section III A).
// Every value carries a block-bootstrap uncertainty (Bootstrap.hpp): contributions are credited to the time
// block of their start frame, and every derived quantity (a normalisation, a regression, a fit) is recomputed
// inside the bootstrap statistic, so its error includes the noise of everything it depends on.
// Units: lengths d, times tau, velocities d/tau, densities 1/d^3, shear rates 1/tau.
#pragma once

#include <limits>
#include <string>
#include <vector>

#include "granflow/compare/Bootstrap.hpp"
#include "granflow/compare/Dataset.hpp"
#include "granflow/compare/Layer.hpp"
#include "granflow/compare/Region.hpp"
#include "granflow/schema/StatsFile.hpp"

namespace granflow::compare {

// ---------------------------------------------------------------------------------------------------------
// Velocity profile

enum class ProfileNormalisation {
  None,   // v, d/tau
  Bulk,   // v / |<v> over the bulk range of the coordinate| (paper III D: 6 d < y < 10 d)
  Max,    // v / max_bins |<v>|
  Value,  // v / value
};
const char* to_string(ProfileNormalisation n);  // "none", "bulk", "max", "value"

struct ProfileOptions {
  Region region;       // displacements whose midpoint lies here (a layer: region.with_layer(y_i, 0.3))
  int coordinate = 1;  // axis binned along: 0 x, 1 y (Fig. 3a), 2 z (Fig. 3b,c)
  int component = 0;   // velocity component: 0 v_x, 1 v_y, 2 v_z
  double bin = 0;      // d; 0 = default: 0.25 d along y (Fig. 3a), 0.5 d along x or z (Fig. 3b,c)
  // Binned range of the coordinate; unbounded = the region's extent along it if bounded, else the extent of
  // the displacement midpoints (rounded outwards to whole bins).
  Interval range;
  bool include_frozen = false;  // frozen (wall) particles do not flow: excluded by default
  ProfileNormalisation normalisation = ProfileNormalisation::None;
  Interval bulk{6, 10};  // coordinate range of the bulk velocity (Bulk), d
  double value = 1;      // divisor for Value, d/tau
};

struct VelocityProfile {
  bool available = true;
  std::string unavailable_reason;
  int coordinate = 1, component = 0;
  double bin = 0;
  Interval range;
  ProfileNormalisation normalisation = ProfileNormalisation::None;
  std::vector<double> centre;  // bin centres, d
  std::vector<double> value;   // mean velocity in the bin (normalised), NaN for an empty bin
  std::vector<double> error;   // bootstrap standard deviation, NaN for an empty bin
  std::vector<double> count;   // displacements in the bin
  // The divisor of the normalisation (1 for None) with its bootstrap error (0 for None and Value).
  Estimate scale{1, 0};
  std::string region;              // Region::describe()
  std::string normalisation_text;  // e.g. "v / |<v>| over 6 < y < 10 (= 0.0756 d/tau)"
  std::string method;              // describe_bootstrap()
  int blocks = 0;                  // bootstrap blocks that hold any displacement
};

// v = (x_{k+1} - x_k) / (t_{k+1} - t_k) for every pair of successive frames of a particle (row r and
// data.next_row[r]), attributed to the midpoint of the two positions (paper III A: "velocities calculated
// based on the displacements of particles between successive snapshots"); the value of a bin is the mean of
// the v whose midpoint falls in it and in the region. Unmeasured coordinate or component, or fewer than two
// frames: available = false with the reason. Throws InputError for invalid options.
VelocityProfile velocity_profile(const Dataset& data, const ProfileOptions& options,
                                 const BootstrapOptions& bootstrap = {});

// Columns "<coordinate>" (d), "v<component>" (d/tau, or 1 when normalised), "v<component>_err", "count";
// attributes region, normalisation, method, bin, scale, scale_err.
schema::StatsTable to_table(const VelocityProfile& profile, const std::string& path);

// ---------------------------------------------------------------------------------------------------------
// Number density n(y)

struct DensityOptions {
  Region region;      // must be bounded in x and z (the volume of a bin is bin * Lx * Lz)
  double bin = 0.02;  // d, along y (Fig. 4: 0.02 d flowing, 0.08 d for the single static snapshot)
  Interval range;     // along y; unbounded = region's y extent if bounded, else the data's (whole bins)
  bool volume_weighted = false;  // polydisperse: each centre weighs (diameter / 1 d)^3 (Fig. 4)
  bool include_frozen = true;    // the paper includes them (the large peak at y = 0.5 d)
};

struct DensityProfile {
  bool available = true;
  std::string unavailable_reason;
  double bin = 0.02;
  Interval range;
  bool volume_weighted = false;
  std::vector<double> centre;  // bin centres along y, d
  std::vector<double> value;   // n(y), 1/d^3
  std::vector<double> error;   // bootstrap standard deviation, 1/d^3
  std::vector<double> count;   // particle centres counted in the bin, summed over frames (unweighted)
  double volume = 0;           // volume of one bin, bin * Lx * Lz, d^3 (Lz = sheet thickness for an xy sheet)
  int frames = 0;
  bool spatial_blocks = false;  // bootstrap over strips of the region instead of time blocks
  // Mean y of the frozen centres counted (the wall peak; NaN when none was counted), d.
  double frozen_y = std::numeric_limits<double>::quiet_NaN();
  std::string region, method;
  int blocks = 0;
  // The additive sums behind the profile, for statistics derived from it (layer fits refit inside the
  // bootstrap): per cell (time block b, strip g) at block b * groups + g, [i] = weighted count of bin i,
  // [centre.size()] = exposure of the cell (frames * area of the strip perpendicular to y, d^2).
  // n_i = sums[i] / (sums[exposure] * bin). Resampled by density_bootstrap (two-way: time x strips).
  BlockSums sums;
  int time_blocks = 1, groups = 1;
  BootstrapOptions bootstrap;  // resamples and seed (blocks = cells)
};

// n(y) = sum over frames and centres in the bin of w / (frames * bin * Lx * Lz), w = 1 or (diameter/d)^3
// (paper Fig. 4: "the number of particle centres per unit volume"). Errors: two-way bootstrap over time
// blocks and strips of the region along z (along x for an xy sheet), named in `method`; a single frame (a
// static packing) has one time block, so strips alone. A dataset that does not measure y: available = false.
DensityProfile number_density(const Dataset& data, const DensityOptions& options,
                              const BootstrapOptions& bootstrap = {});

// The two-way bootstrap (time blocks x strips) of a statistic of the profile's sums: what number_density
// uses for n(y) and the layer fits for their parameters.
BootstrapResult density_bootstrap(const DensityProfile& profile, const Statistic& statistic);

// The density of given block sums (the statistic of number_density; used by the layer fits).
std::vector<double> density_from_sums(const DensityProfile& profile, const std::vector<double>& sums);

// Columns "y" (d), "n", "n_err" (1/d^3), "count"; attributes region, weighting, method, bin, volume, frames.
schema::StatsTable to_table(const DensityProfile& profile, const std::string& path);

// ---------------------------------------------------------------------------------------------------------
// Shear rate per layer (Fig. 14, section V A)

enum class ShearMethod {
  Auto,         // LocalLinear for simulations, Polynomial for experiments and rendered (tracked) images
  LocalLinear,  // gamma(y) = slope of v_x over y +- half_range by a count-weighted linear regression
  Polynomial,   // polynomial of `order` fitted to the profile points, differentiated at each point
};
const char* to_string(ShearMethod m);  // "auto", "local linear", "polynomial"

struct ShearOptions {
  ShearMethod method = ShearMethod::Auto;
  Region region;            // displacements whose midpoint lies here (paper: 80 d < x < 100 d)
  double bin = 0;           // d; 0 = default: 0.02 d (LocalLinear), 0.25 d (Polynomial, the Fig. 3a bins)
  Interval range;           // y range of the profile (as ProfileOptions::range)
  double half_range = 1.0;  // d, local regression over y +- 1 d (a particle's contact distance)
  int order = 8;            // polynomial order (paper: eighth)
  bool include_frozen = false;
};

struct LayerShear {
  Layer layer;
  Estimate shear_rate;  // |<dv_x/dy>|, 1/tau
  Estimate dvx_dy;      // <dv_x/dy> (signed; negative next to the rough wall), 1/tau
  double count = 0;     // displacements in the layer
};

struct ShearRates {
  bool available = true;
  std::string unavailable_reason;
  ShearMethod method = ShearMethod::LocalLinear;  // the method used (never Auto)
  double bin = 0, half_range = 1;
  int order = 8;
  // gamma(y) at every profile point (mean y of the bin's midpoints): dv_x/dy, signed, 1/tau.
  std::vector<double> y, dvx_dy, dvx_dy_err, count;
  std::vector<LayerShear> layers;
  std::string region, method_text, bootstrap_method;
};

// Per layer: gamma_i = sum_b n_b gamma(y_b) / sum_b n_b over the profile bins with |y_b - y_i| < half_width,
// n_b the number of displacements in the bin (proportional to the number density n(y) there: every particle
// in the region contributes one displacement per frame interval). gamma(y) from a local linear regression
// (LocalLinear; bins whose centre lies within half_range of the bin's, each weighted by its count) or the
// derivative of a count-weighted least-squares polynomial (Polynomial; the layer value is the count-weighted
// mean of p'(y_b) over its bins, or p'(y_i) when no bin centre lies in the layer). Reported as the shear rate
// |dv_x/dy| (1/tau) and signed. Unavailable when x or y is not measured. Throws InputError for invalid
// options or an empty layer list.
ShearRates shear_rates(const Dataset& data, const std::vector<Layer>& layers, const ShearOptions& options,
                       const BootstrapOptions& bootstrap = {});

// Two tables: "<path>/layers" (columns "layer", "y", "shear_rate", "shear_rate_err", "dvx_dy", "dvx_dy_err",
// "count") and "<path>/profile" (columns "y", "dvx_dy", "dvx_dy_err", "count").
std::vector<schema::StatsTable> to_tables(const ShearRates& rates, const std::string& path);

// ---------------------------------------------------------------------------------------------------------
// Top surface height versus time (section III A: x_top = 163 d - 0.0584 t over 300 tau < t < 2000 tau)

struct SurfaceOptions {
  Region region;            // horizontal extent considered (default everywhere)
  Interval fit{300, 2000};  // time window of the linear fit, tau (paper III A)
  double bin = 0.5;         // d, histogram along x that locates the surface
  double slab = 5;          // d, bulk slab below the surface that sets the count per unit height
  double margin = 2;        // d, distance of the reference level below the half-density height
  bool include_frozen = false;
};

struct TopSurface {
  bool available = true;
  std::string unavailable_reason;
  // Per frame: tau, d (NaN when undefined), particles of the packing (within its extent: escaped or
  // detached ones more than 2 d beyond it are not counted).
  std::vector<double> time, height, count;
  // Fit height = intercept + slope * t over the frames in options.fit. value and error: error by the block
  // bootstrap over time (blocks of frames); *_residual_error: the ordinary least-squares standard error from
  // the residuals (assumes independent residuals; smaller when the surface height is correlated in time).
  Estimate intercept, slope;
  double intercept_residual_error = 0, slope_residual_error = 0;
  int fitted_frames = 0;
  Interval fit;  // times of the first and last fitted frames, tau
  std::string definition, method;
};

// Per frame: the count histogram h(x) in bins of `bin` locates the half-density height x_half (the highest
// crossing of half the median occupied-bin count), then x_top = x_ref + N(x > x_ref) / lambda with
// x_ref = x_half - margin and lambda = N(x_ref - slab < x < x_ref) / slab the particles per unit height of
// the bulk just below: the height of the packing if its top were levelled at the bulk density (a curved or
// cratered surface gives its mean level). Particles above the first empty bin over x_half (detached,
// bouncing) are not counted. It does not depend on the bin position (x_ref enters only through the bulk
// count) and needs no cross-section. Needs all three axes (a file that sees the whole packing); otherwise
// available = false.
TopSurface top_surface(const Dataset& data, const SurfaceOptions& options,
                       const BootstrapOptions& bootstrap = {});

// Columns "t" (tau), "x_top" (d), "count"; numeric attributes intercept, intercept_err,
// intercept_residual_err, slope, slope_err, slope_residual_err, fit_t0, fit_t1 (first and last fitted
// frames), fitted_frames; text definition, method.
schema::StatsTable to_table(const TopSurface& surface, const std::string& path);

}  // namespace granflow::compare
