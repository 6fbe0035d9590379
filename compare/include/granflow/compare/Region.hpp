// Boxes in physical coordinates (d): the test regions, start and continuing regions R_s / R_c of the paper
// (section V A) and layers |y - y_i| < w. Axes as in docs/architecture.md: x vertical, y across from the rough wall, z
// along it.
#pragma once

#include <array>
#include <cmath>
#include <limits>
#include <string>

namespace granflow::compare {

using Vec3 = std::array<double, 3>;

// lo < v < hi (open, like the paper's 80d < x < 100d); an unbounded side is +-infinity.
struct Interval {
  double lo = -std::numeric_limits<double>::infinity();
  double hi = std::numeric_limits<double>::infinity();
  bool contains(double v) const { return v > lo && v < hi; }
  bool bounded() const { return std::isfinite(lo) && std::isfinite(hi); }
  double width() const { return hi - lo; }
};

struct Region {
  std::array<Interval, 3> axis;  // x, y, z
  bool contains(const Vec3& p) const {
    return axis[0].contains(p[0]) && axis[1].contains(p[1]) && axis[2].contains(p[2]);
  }
  // "80 < x < 100, 20 < z < 40" (unbounded axes left out; "everywhere" when none is bounded).
  std::string describe() const;
  // The same region with y restricted to |y - centre| < half_width (a layer).
  Region with_layer(double centre, double half_width) const {
    Region r = *this;
    r.axis[1] = {centre - half_width, centre + half_width};
    return r;
  }
};

}  // namespace granflow::compare
