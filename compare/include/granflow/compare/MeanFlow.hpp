// The background (mean) flow subtracted before fluctuations are measured (paper section V A):
//  - none;
//  - homogeneous: one mean velocity per frame interval (all particles of the region alike);
//  - spatial: a time-averaged field on boxes (5 d in x by 3 d in z by default) over the region, bilinearly
//    interpolated between box centres, plus a per-frame temporal correction (the mean over the region of
//    the velocity minus the field) that follows the velocity waves.
// Velocities are those of displacements between successive frames, v = (x_{k+1} - x_k)/(t_{k+1} - t_k), in
// d/tau, attributed to the midpoint of the two positions.
#pragma once

#include <array>
#include <cstddef>
#include <vector>

#include "granflow/compare/Dataset.hpp"
#include "granflow/compare/Region.hpp"

namespace granflow::compare {

enum class MeanFlowKind { None, Homogeneous, Spatial };

struct MeanFlow {
  MeanFlowKind kind = MeanFlowKind::None;
  // Per frame interval k -> k+1 of the dataset (frames() - 1 entries): the homogeneous mean velocity, or the
  // temporal correction of the spatial field. Components of unmeasured axes are 0. d/tau.
  std::vector<Vec3> temporal;
  // Spatial field: nodes at box centres of a grid over physical axes a0 (vertical, x) and a1 (in-plane
  // horizontal: z for an xz layer, y for an xy sheet), origin = centre of box (0, 0), spacing = box size.
  int a0 = 0, a1 = 2;
  double origin0 = 0, origin1 = 0, spacing0 = 5, spacing1 = 3;
  int n0 = 0, n1 = 0;
  std::vector<Vec3> field;  // [n0 * n1], index i0 * n1 + i1; d/tau

  // Bilinear interpolation of the field at p (clamped to the outer box centres); zero without a field.
  Vec3 spatial(const Vec3& p) const;
  // Background velocity at p during frame interval k.
  Vec3 velocity(const Vec3& p, std::size_t k) const {
    Vec3 v = spatial(p);
    if (k < temporal.size())
      for (int a = 0; a < 3; ++a) v[a] += temporal[k][a];
    return v;
  }
  // Displacement of a point starting at p in frame i when advected by the background to frame f >= i:
  //   spatial(p) (t_f - t_i) + sum_{k=i}^{f-1} temporal[k] (t_{k+1} - t_k)
  // The field is taken at the start point (first order in its gradient: the field varies by ~5 % over the
  // test region, so over 8 d of drop the neglected term moves the advected point by ~0.1 d for all pairs
  // alike, which cancels in variances). This is what keeps MSD by FFT exact (compare/README.md).
  Vec3 advect(const Vec3& p, std::size_t i, std::size_t f, const std::vector<double>& time) const;
};

struct MeanFlowOptions {
  MeanFlowKind kind = MeanFlowKind::Homogeneous;
  Region region;              // particles whose midpoint lies here define the flow
  int a1 = 2;                 // horizontal axis of the spatial grid
  double box0 = 5, box1 = 3;  // box size, d (paper: 5 d x 3 d)
  bool include_frozen = false;
};

// Estimates the background flow from the dataset's successive-frame displacements in options.region.
// Frame intervals without any particle in the region get a zero correction.
MeanFlow estimate_mean_flow(const Dataset& data, const MeanFlowOptions& options);

}  // namespace granflow::compare
