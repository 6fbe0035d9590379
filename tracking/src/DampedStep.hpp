// Internal: the Levenberg–Marquardt step of the five-parameter fits (Refiner.cpp's discs, SpotRefiner.cpp's
// spots). Solves (H + lambda diag(H)) step = g by LDL^T (Marquardt's scaling: the diagonal multiplied by
// 1 + lambda), with H = J^T W J and g = J^T W r from the fit's normal equations.
#pragma once

#include <cmath>

#include <Eigen/Dense>

namespace granflow::tracking::detail {

// The step, or false when it is not finite (a singular H). `move` is its length in the image plane (the
// first two parameters, px) and `scale` shortens a step of more than 1 px to 1 px.
inline bool damped_step(const double (&H)[5][5], const double (&g)[5], double lambda, double (&step)[5],
                        double& move, double& scale) {
  Eigen::Matrix<double, 5, 5> A;
  Eigen::Matrix<double, 5, 1> b;
  for (int u = 0; u < 5; ++u) {
    b[u] = g[u];
    for (int v = 0; v < 5; ++v) A(u, v) = H[u][v];
    A(u, u) *= 1 + lambda;
  }
  const Eigen::Matrix<double, 5, 1> s = A.ldlt().solve(b);
  if (!s.allFinite()) return false;
  for (int u = 0; u < 5; ++u) step[u] = s[u];
  move = std::hypot(s[0], s[1]);
  scale = move > 1.0 ? 1.0 / move : 1.0;
  return true;
}

}  // namespace granflow::tracking::detail
