// Internal: the Levenberg–Marquardt step of the five-parameter fits (Refiner.cpp's discs, SpotRefiner.cpp's
// spots). Solves (H + lambda diag(H)) step = g by Cholesky (Marquardt's scaling: the diagonal multiplied by
// 1 + lambda), with H = J^T W J and g = J^T W r from the fit's normal equations.
#pragma once

#include <cmath>

#include <Eigen/Dense>

namespace granflow::tracking::detail {

// The step, or false when it is not finite (a singular H). `move` is its length in the image plane (the
// first two parameters, px) and `scale` shortens a step of more than 1 px to 1 px.
inline bool damped_step(const double (&H)[5][5], const double (&g)[5], double lambda, double (&step)[5],
                        double& move, double& scale) {
  // A = H + lambda diag(H) is symmetric positive definite when J has full rank: Cholesky A = L L^T written
  // out, L y = g, L^T s = y (Eigen's pivoting LDLT with its solve cost ~900 instructions per step, 6 % of
  // the default refinement's instructions per frame by callgrind). A pivot that is not positive (J
  // rank-deficient, e.g. a contrast of 0) goes to the pivoting LDLT, as before.
  double L[5][5], y[5];
  bool spd = true;
  for (int i = 0; i < 5 && spd; ++i)
    for (int j = 0; j <= i; ++j) {
      double sum = i == j ? H[i][i] * (1 + lambda) : H[i][j];
      for (int k = 0; k < j; ++k) sum -= L[i][k] * L[j][k];
      if (i == j) {
        if (!(sum > 0)) {
          spd = false;
          break;
        }
        L[i][i] = std::sqrt(sum);
      } else {
        L[i][j] = sum / L[j][j];
      }
    }
  if (spd) {
    for (int i = 0; i < 5; ++i) {
      double sum = g[i];
      for (int k = 0; k < i; ++k) sum -= L[i][k] * y[k];
      y[i] = sum / L[i][i];
    }
    for (int i = 4; i >= 0; --i) {
      double sum = y[i];
      for (int k = i + 1; k < 5; ++k) sum -= L[k][i] * step[k];
      step[i] = sum / L[i][i];
    }
  } else {
    Eigen::Matrix<double, 5, 5> A;
    Eigen::Matrix<double, 5, 1> b;
    for (int u = 0; u < 5; ++u) {
      b[u] = g[u];
      for (int v = 0; v < 5; ++v) A(u, v) = H[u][v];
      A(u, u) *= 1 + lambda;
    }
    const Eigen::Matrix<double, 5, 1> s = A.ldlt().solve(b);
    for (int u = 0; u < 5; ++u) step[u] = s[u];
  }
  for (int u = 0; u < 5; ++u)
    if (!std::isfinite(step[u])) return false;
  move = std::hypot(step[0], step[1]);
  scale = move > 1.0 ? 1.0 / move : 1.0;
  return true;
}

}  // namespace granflow::tracking::detail
