// A particle layer parallel to the rough wall: particles with |y - centre| < half_width (paper: 0.3 d, the
// experiment's tolerance). Layer 1 is the one next to the frozen wall (paper, flowing: 1.41, 2.30, 3.18, 4.03
// d).
#pragma once

#include <vector>

#include "granflow/compare/Region.hpp"

namespace granflow::compare {

struct Layer {
  int number = 1;           // 1 = next to the rough wall
  double centre = 0;        // y_i, d
  double half_width = 0.3;  // d
  Interval y() const { return {centre - half_width, centre + half_width}; }
};

// The paper's flowing layer positions (section III B), the default when a file cannot measure its own
// (a laser sheet in the xz plane does not measure y).
inline std::vector<Layer> paper_flowing_layers(double half_width = 0.3) {
  return {{1, 1.41, half_width}, {2, 2.30, half_width}, {3, 3.18, half_width}, {4, 4.03, half_width}};
}

}  // namespace granflow::compare
