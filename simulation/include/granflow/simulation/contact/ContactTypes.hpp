// What every contact model reads and writes: the run's contact parameters, one contact's input (separation,
// relative velocity, masses, radii) and output (force and torque), in granflow's units (lengths in d, masses
// in m, time in tau = sqrt(d/g); k in m g / d, gamma in 1/tau, forces in m g). Shared by the sub-models in
// this directory, the composed ContactModel (ContactModel.hpp) and the engines' kernels.
#pragma once

namespace granflow::simulation {

// Contact parameters shared by every pair and wall contact of a run.
struct ContactParameters {
  double kn = 2e5;  // m g / d
  double kt = 2e5 * 2.0 / 7.0;
  double gamma_n = 50;  // 1/tau
  double gamma_t = 0;   // 1/tau
  double mu = 0.3;
};

// What one contact evaluation needs and gives. del = x_i - x_j (or particle minus its projection on a wall),
// vr = v_i - v_j, wsum = r_i w_i + r_j w_j (r_i w_i for a wall; divided by |del| inside, as LAMMPS's wr: the
// rotational part of the contact-point velocity before the cross product), radsum = r_i + r_j (or r_i).
struct ContactInput {
  double del[3];
  double rsq;
  double radsum;
  double vr[3];
  double wsum[3];
  double meff;
  double hertz_scale;  // R_eff / R_ref (filled when the model's kScale; hertz_scale_pair / hertz_scale_wall)
  double dt;
  bool update_history;  // false on the set-up force evaluation (as LAMMPS's setupflag)
  // R_eff in d: r_i r_j / (r_i + r_j) for a pair, r_i against a wall or block. Filled only for a model with
  // kReff (a law with a contact radius sqrt(delta R_eff): contact/HertzMindlinMaterial.hpp).
  double reff = 0;
  // w_i - w_j (w_i for a wall or block), rad / tau. Filled only for a model with kRolling (RollingSds.hpp).
  double wrel[3] = {0, 0, 0};
};

struct ContactOutput {
  double force[3];  // on i (minus on j)
  double tor[3];    // rinv (del x F_t): torque on i is -r_i tor, on j -r_j tor (LAMMPS convention)
  // d: the lever arm's shortening, read only for a model with kReff: a pair's torque on i is -(r_i -
  // arm_shift) tor, on j -(r_j - arm_shift) tor (LAMMPS pair granular puts the contact point delta/2 inside
  // each surface); a wall or block contact keeps the arm r_i.
  double arm_shift = 0;
  // m g d: the rolling-resistance torque on i (minus on j), written only by a model with kRolling
  // (RollingSds.hpp: R n x F_r, the same arm for both particles).
  double rtor[3] = {0, 0, 0};
};

// A contact's separation vector del as three components, each a double or Zero (below): Vec3<double, double,
// double> for any direction, a plane wall's normal along axis a with the other two components Zero
// (axis_del<a>). The sub-models that take one (ContactModel.hpp, TangentialHistory.hpp) are written once for
// both; with Zero components the zero products and sums drop out at compile time.
template <class X, class Y, class Z>
struct Vec3 {
  X x;
  Y y;
  Z z;
};
template <class X, class Y, class Z>
Vec3(X, Y, Z) -> Vec3<X, Y, Z>;

// A component known to be zero at compile time: the arithmetic of +0.0 with its trivial operations left out
// (0 a -> 0, a + 0 -> a, a - 0 -> a, 0 - a -> -a). For finite operands this gives the same doubles as the
// full expression with 0.0 in that place, up to the sign of a result that is zero (IEEE: -0 + 0 = +0), and a
// signed zero added to a nonzero number leaves it unchanged, so a trajectory stays bit for bit the same.
struct Zero {
  constexpr operator double() const { return 0.0; }
};
constexpr Zero operator*(Zero, double) {
  return {};
}
constexpr Zero operator*(double, Zero) {
  return {};
}
constexpr Zero operator*(Zero, Zero) {
  return {};
}
constexpr double operator+(double a, Zero) {
  return a;
}
constexpr double operator+(Zero, double a) {
  return a;
}
constexpr Zero operator+(Zero, Zero) {
  return {};
}
constexpr double operator-(double a, Zero) {
  return a;
}
constexpr double operator-(Zero, double a) {
  return -a;
}
constexpr Zero operator-(Zero, Zero) {
  return {};
}
constexpr double& operator+=(double& a, Zero) {
  return a;
}
constexpr double& operator-=(double& a, Zero) {
  return a;
}

// del = (x_i - x_wall) e_a of a sphere on a plane wall along axis a (0, 1, 2 for x, y, z), `s` the signed
// coordinate difference.
template <int A>
constexpr auto axis_del(double s) {
  static_assert(A >= 0 && A < 3, "axis x, y or z");
  if constexpr (A == 0) return Vec3{s, Zero{}, Zero{}};
  if constexpr (A == 1) return Vec3{Zero{}, s, Zero{}};
  if constexpr (A == 2) return Vec3{Zero{}, Zero{}, s};
}

// R_eff / R_ref of the Hertz convention (HertzNormal.hpp; radii in d): a pair, R_eff = r_i r_j / (r_i + r_j),
// R_ref = 1/4; a sphere on a wall or block, R_eff = r_i, R_ref = 1/2. Both are 1 for unit spheres.
inline double hertz_scale_pair(double ri, double rj) {
  return 4.0 * ri * rj / (ri + rj);
}
inline double hertz_scale_wall(double ri) {
  return 2.0 * ri;
}

}  // namespace granflow::simulation
