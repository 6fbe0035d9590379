// Background velocity of a layer, frame by frame (paper section III B, Fig. 5; section IV, Figs. 7, 8).
//
// For each frame interval k -> k+1 the background velocity is the mean, over the non-frozen particles seen in
// both frames whose midpoint (x_k + x_{k+1})/2 lies in the region R with |y - y_i| < w (the layer), of the
// successive-frame displacement velocity
//   v = (x_{k+1} - x_k) / (t_{k+1} - t_k)       [d/tau]
// per measured component, attributed to the interval's midpoint time (t_k + t_{k+1})/2. Intervals with no
// particle give NaN and count 0.
//
// The overall layer velocity over a window [t0, t1] (paper: 300 tau < t < 900 tau gives -0.0372, -0.0617,
// -0.0718, -0.0756 d/tau in layers 1-4) is the time average of that series,
//   <v> = sum_k dt_k vbar_k / sum_k dt_k     over the intervals inside the window that hold a particle,
// i.e. every frame interval weighted by its duration (equally for uniform frames), not every particle: the
// paper "computed average velocities for each frame" (Fig. 5(a)) and then measured "the overall mean" of
// that curve over the window. The particle-weighted mean sum v / count is given beside it; the two differ
// only when the number of particles in the layer changes with the velocity. Both carry a block-bootstrap
// error (Bootstrap.hpp): each interval is credited to the time block of its start t_k with the sums
// (dt_k, dt_k vbar_k, count_k, sum of v over its particles).
//
// Laser-sheet files: an axis the file does not measure holds the sheet position, so the region's interval on
// that axis (the layer, for an xz sheet) is satisfied by the sheet itself (Dataset::sheet_within): all of
// the sheet's particles belong to the layer when the sheet lies inside it, and the series is unavailable
// (with the reason) when it does not. Components of unmeasured axes are NaN and left out of the tables.
#pragma once

#include <array>
#include <limits>
#include <string>
#include <vector>

#include "granflow/compare/Bootstrap.hpp"
#include "granflow/compare/Dataset.hpp"
#include "granflow/compare/Layer.hpp"
#include "granflow/compare/Region.hpp"
#include "granflow/schema/StatsFile.hpp"

namespace granflow::compare {

struct BackgroundOptions {
  // Test region; its y interval is replaced by the layer's |y - y_i| < half_width.
  Region region;
  // Window of the overall mean: intervals with t0 <= t_k and t_{k+1} <= t1 (tau). The series itself covers
  // every interval of the dataset.
  double t0 = -std::numeric_limits<double>::infinity();
  double t1 = std::numeric_limits<double>::infinity();
  bool include_frozen = false;
  BootstrapOptions bootstrap;
};

struct BackgroundSeries {
  std::string label;   // the dataset's label
  std::string source;  // the dataset's path
  Layer layer;
  Region region;  // the region used (layer applied)
  bool available = true;
  std::string unavailable_reason;
  std::array<bool, 3> measured{};
  std::array<std::string, 3> axis_reason;  // Dataset::unavailable_reason per axis ("" when measured)

  // One entry per frame interval k -> k+1 of the dataset.
  std::vector<double> time;        // (t_k + t_{k+1})/2, tau
  std::vector<double> dt;          // t_{k+1} - t_k, tau
  std::vector<Vec3> velocity;      // mean v, d/tau; NaN for unmeasured axes and empty intervals
  std::vector<Vec3> velocity_err;  // spread of the particles' v / sqrt(count) (NaN for count < 2): the
                                   // sampling error if particles were independent; a lower bound, since
                                   // neighbours move together
  std::vector<double> count;       // particles used

  // Overall mean over the window.
  double window_t0 = std::numeric_limits<double>::quiet_NaN();  // start of the first interval used, tau
  double window_t1 = std::numeric_limits<double>::quiet_NaN();  // end of the last one
  int intervals_used = 0;                                       // intervals in the window with a particle
  double velocities_used = 0;                                   // particle velocities in them
  std::array<Estimate, 3> mean;           // time (frame) weighted: the paper's overall layer velocity
  std::array<Estimate, 3> mean_particle;  // particle weighted, for comparison
  std::string method;                     // describe_bootstrap(...)
};

// Throws InputError for a bad window (t0 > t1, NaN). An unavailable series (sheet outside the region) is
// returned with available = false and the reason; it never throws for that.
BackgroundSeries background_velocity(const Dataset& data, const Layer& layer,
                                     const BackgroundOptions& options);

// Strips along one axis (paper Fig. 8(b): ten strips of 10 d in x from 0 to 100 d, layer 3, |z - 30 d| < 10
// d).
struct StripOptions {
  int axis = 0;             // 0 = x
  double lo = 0, hi = 100;  // d
  double width = 10;        // d; strips lo + [i w, (i+1) w] for i < floor((hi - lo)/w); the region's own
                            // interval on that axis is replaced by each strip's
};

struct StripBackground {
  StripOptions strips;
  std::vector<Interval> interval;        // one per strip, increasing
  std::vector<BackgroundSeries> series;  // one per strip
};

// Throws InputError for bad strip options (axis outside 0..2, width <= 0, hi - lo < width, non-finite).
StripBackground strip_background_velocity(const Dataset& data, const Layer& layer,
                                          const BackgroundOptions& options, const StripOptions& strips);

// Table at `path`: columns "t" (tau), "vx", "vx_err", "vy", ... (d/tau, measured axes only), "count";
// numeric attributes "mean_vx", "mean_vx_err", "mean_particle_weighted_vx", "..._err" (measured axes),
// "window_t0", "window_t1", "intervals", "layer", "layer_centre", "half_width"; text "region", "method",
// "mean_weighting", "unavailable_axes" (when an axis is not measured).
schema::StatsTable to_table(const BackgroundSeries& series, const std::string& path);
// One table per strip at "<path>/strip1", "<path>/strip2", ... (from the low end, data-schemas/stats.md) with
// the numbers "strip_axis" and "<axis>_lo", "<axis>_hi" ("x_lo", "x_hi" for strips along x) added.
std::vector<schema::StatsTable> to_tables(const StripBackground& strips, const std::string& path);

}  // namespace granflow::compare
