// One particle image found in one frame, in image coordinates.
// Pixel convention (used throughout tracking/): pixel (r, c) covers [r - 1/2, r + 1/2] x [c - 1/2, c + 1/2],
// so its centre is at integer (r, c); rows grow downwards, columns to the right. Calibration converts to d.
#pragma once

#include <vector>

namespace granflow::tracking {

struct Detection {
  double row = 0, col = 0;              // sub-pixel centre, px
  double radius = 0;                    // radius of the particle's cross-section disc, px (0 = not estimated)
  double sigma_row = 0, sigma_col = 0;  // one-standard-deviation uncertainty of row and col, px
  double quality = 0;                   // signal-to-noise ratio of the detection (>= 0, larger is better)
};

using Detections = std::vector<Detection>;

}  // namespace granflow::tracking
