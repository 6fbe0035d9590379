// Rolling resistance sub-model: spring-dashpot-slider (SDS) on the relative rolling displacement, LAMMPS
//
//   pair_style granular ... rolling sds k_roll gamma_roll mu_roll
//   fix wall/gran granular ... rolling sds k_roll gamma_roll mu_roll      (walls and blocks)
//
// (LAMMPS 29 Sep 2021, the Debian `lammps` the tests run: src/GRANULAR/pair_granular.cpp compute(), the
// "rolling resistance" block, and fix_wall_gran.cpp granular(); documentation of pair_style granular,
// "rolling sds"; Luding, Granular Matter 10 (2008) 235, eqs. 17 and 23-26; Wang et al., Particuology 23
// (2015) 49, eq. 31 for the rolling velocity). Header-only, no allocation, no virtual call.
//
// Per touching contact, with n = (x_i - x_j) / |x_i - x_j| (the particle minus its nearest point on a wall
// or block), R = r_i r_j / (r_i + r_j) the effective radius (r_i against a body), w_i, w_j the angular
// velocities (w_j = 0 for a body) and F_nc = |F_n| the normal force magnitude (LAMMPS's Fncrit for a law
// without cohesion):
//
//   v_r   = R (w_i - w_j) x n                      rolling velocity (Wang et al. 2015, eq. 31)         (R1)
//   xi_r  : the rolling displacement (d), 3 doubles of history per contact, zero for a new contact;
//           (a) if |xi_r . n| k_roll > 1e-10 mu_roll F_nc, xi_r is projected on the tangent plane and
//               rescaled to its former length (the contact frame rotated; Luding 2008, eq. 17);
//           (b) xi_r += v_r dt                                                                         (R2)
//   F_r   = -k_roll xi_r - gamma_roll v_r          the rolling "force" (m g)                            (R3)
//   |F_r| <= mu_roll F_nc: above the cap, if xi_r != 0, xi_r = -(mu_roll F_nc F_r / |F_r| + gamma_roll
//           v_r) / k_roll and F_r is scaled to the cap (if xi_r = 0, F_r = 0)                           (R4)
//   M_r   = R n x F_r   on i, -M_r on j (equal and opposite; no force)                                  (R5)
//
// (a) and (b) are skipped on the set-up force evaluation (LAMMPS's setupflag). Units (granflow's,
// ContactLaw.hpp): k_roll in m g / d, gamma_roll in m g tau / d = m / tau (not multiplied by a mass: LAMMPS
// uses it as given), mu_roll dimensionless (the rolling torque is capped at mu_roll R |F_n|, so mu_roll is a
// rolling-friction coefficient per effective radius), xi_r in d, M_r in m g d. Elastic energy of the spring
// k_roll |xi_r|^2 / 2 (m g d).
//
// Symmetry: swapping i and j flips both w_i - w_j and n, so v_r, xi_r and F_r are the same seen from either
// particle, and the torque pair of (R5) changes sign with n: the history of a pair is stored unnegated for
// j's side (the tangential spring is negated). LAMMPS's fix neigh/history negates every history value when
// a pair changes orientation between neighbour-list builds; that never happens in the single-process,
// unsorted runs granflow is compared with (tests/validation/test_rolling_vs_lammps.cpp).
//
// Walls and blocks: LAMMPS applies the rolling model to walls through fix wall/gran granular only (its
// other wall styles have no rolling); granflow applies it to every wall and block contact with R = r_i and
// w_j = 0, as fix wall/gran granular does.
#pragma once

#include <cmath>

namespace granflow::simulation {

// The scene's contact.rolling (model sds); `on` false: no rolling resistance (NoRolling.hpp).
struct RollingSdsParameters {
  bool on = false;
  double k_roll = 0;      // m g / d, > 0
  double gamma_roll = 0;  // m / tau, >= 0
  double mu_roll = 0;     // >= 0
};

// One contact: n the unit normal (i minus j), wrel = w_i - w_j (rad / tau), reff = R (d), fnc = |F_n| (m g),
// roll the rolling displacement (3 doubles). Writes M_r of (R5), the torque on i (minus on j), to tor.
inline void rolling_sds(const RollingSdsParameters& p, const double* n, const double* wrel, double reff,
                        double fnc, double dt, bool update_history, double* roll, double* tor) {
  const double vr[3] = {reff * (wrel[1] * n[2] - wrel[2] * n[1]), reff * (wrel[2] * n[0] - wrel[0] * n[2]),
                        reff * (wrel[0] * n[1] - wrel[1] * n[0])};  // (R1)
  const double frcrit = p.mu_roll * fnc;
  if (update_history) {
    const double rdotn = roll[0] * n[0] + roll[1] * n[1] + roll[2] * n[2];
    if (std::fabs(rdotn) * p.k_roll > 1e-10 * frcrit) {  // (a)
      const double before = std::sqrt(roll[0] * roll[0] + roll[1] * roll[1] + roll[2] * roll[2]);
      roll[0] -= rdotn * n[0], roll[1] -= rdotn * n[1], roll[2] -= rdotn * n[2];
      const double after = std::sqrt(roll[0] * roll[0] + roll[1] * roll[1] + roll[2] * roll[2]);
      const double scale = after > 0 ? before / after : 0.0;
      roll[0] *= scale, roll[1] *= scale, roll[2] *= scale;
    }
    roll[0] += vr[0] * dt, roll[1] += vr[1] * dt, roll[2] += vr[2] * dt;  // (b)
  }
  double fr[3] = {-p.k_roll * roll[0] - p.gamma_roll * vr[0], -p.k_roll * roll[1] - p.gamma_roll * vr[1],
                  -p.k_roll * roll[2] - p.gamma_roll * vr[2]};  // (R3)
  const double frmag = std::sqrt(fr[0] * fr[0] + fr[1] * fr[1] + fr[2] * fr[2]);
  if (frmag > frcrit) {  // (R4)
    const double rollmag = std::sqrt(roll[0] * roll[0] + roll[1] * roll[1] + roll[2] * roll[2]);
    if (rollmag != 0.0) {
      for (int k = 0; k < 3; ++k) {
        roll[k] = -1.0 / p.k_roll * (frcrit * fr[k] / frmag + p.gamma_roll * vr[k]);
        fr[k] *= frcrit / frmag;
      }
    } else {
      fr[0] = fr[1] = fr[2] = 0;
    }
  }
  tor[0] = reff * (n[1] * fr[2] - n[2] * fr[1]);  // (R5)
  tor[1] = reff * (n[2] * fr[0] - n[0] * fr[2]);
  tor[2] = reff * (n[0] * fr[1] - n[1] * fr[0]);
}

// k_roll |xi_r|^2 / 2 (m g d).
inline double rolling_sds_energy(const RollingSdsParameters& p, const double* roll) {
  return 0.5 * p.k_roll * (roll[0] * roll[0] + roll[1] * roll[1] + roll[2] * roll[2]);
}

}  // namespace granflow::simulation
