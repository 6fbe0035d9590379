// Tangential sub-model: Cundall–Strack history spring with a Coulomb cap, in LAMMPS's convention
// (pair gran/hooke/history, gran/hertz/history):
//   F_t = f(delta) (-k_t s - m_eff gamma_t v_t),   |F_t| <= mu |F_n|                (2)
// v_t the tangential relative velocity at the contact point (translation minus the normal part, minus
// del x (wsum / |del|)), s the tangential spring: the integral of v_t over the contact's life (d), kept in
// the tangent plane (rotated with the contact). When |F_t| > mu |F_n| the force is rescaled to the cap and s
// is reset so that (2) holds with the capped force (LAMMPS's rule). The torque output is rinv (del x F_t).
// Units: k_t in m g / d, gamma_t in 1/tau, s in d, forces in m g. Energy of the spring k_t f |s|^2 / 2.
// Source: Rycroft, Orpe & Kudrolli 2009, eq. 2; Cundall & Strack 1979; LAMMPS pair_gran_hooke_history.cpp.
#pragma once

#include <cmath>

#include "granflow/simulation/contact/ContactTypes.hpp"

namespace granflow::simulation {

struct TangentialHistory {
  static constexpr bool kHistory = true;  // 3 doubles per contact: the spring s
  // `del` the separation (Vec3 of doubles or Zero: ContactTypes.hpp; in.del is not read), `f` the elastic
  // law's factor, `ccel` the normal force per unit |del| (so |F_n| = |ccel| r), `vn` the normal relative
  // velocity vector (a Vec3 like del). Adds F_t to out.force and sets out.tor.
  template <class Del, class Vn>
  static void apply(const ContactParameters& p, const ContactInput& in, const Del& del, double f, double ccel,
                    double r, double rinv, double rsqinv, const Vn& vn, double* shear, ContactOutput& out) {
    // tangential relative velocity at the contact point: vt - (del x wr)
    const double vt[3] = {in.vr[0] - vn.x, in.vr[1] - vn.y, in.vr[2] - vn.z};
    const double wr[3] = {in.wsum[0] * rinv, in.wsum[1] * rinv, in.wsum[2] * rinv};
    const double vtr[3] = {vt[0] - (del.z * wr[1] - del.y * wr[2]), vt[1] - (del.x * wr[2] - del.z * wr[0]),
                           vt[2] - (del.y * wr[0] - del.x * wr[1])};
    if (in.update_history) {
      shear[0] += vtr[0] * in.dt, shear[1] += vtr[1] * in.dt, shear[2] += vtr[2] * in.dt;
    }
    // LAMMPS tests |s| != 0 below; |s|^2 != 0 is the same test without the square root.
    const double shrmag2 = shear[0] * shear[0] + shear[1] * shear[1] + shear[2] * shear[2];
    // keep the spring in the tangent plane (rotate with the contact)
    if (in.update_history) {
      const double rsht = (shear[0] * del.x + shear[1] * del.y + shear[2] * del.z) * rsqinv;
      shear[0] -= rsht * del.x, shear[1] -= rsht * del.y, shear[2] -= rsht * del.z;
    }
    const double mgt = in.meff * p.gamma_t;
    double fs[3] = {-f * (p.kt * shear[0] + mgt * vtr[0]), -f * (p.kt * shear[1] + mgt * vtr[1]),
                    -f * (p.kt * shear[2] + mgt * vtr[2])};
    // The cap test |F_t| > mu |F_n| as |F_t|^2 > (mu |F_n|)^2: the square root only for a sliding contact.
    const double fs2 = fs[0] * fs[0] + fs[1] * fs[1] + fs[2] * fs[2];
    const double fncap = p.mu * std::fabs(ccel * r);
    if (fs2 > fncap * fncap) {
      const double fsmag = std::sqrt(fs2);
      if (shrmag2 != 0.0) {
        // rescale the spring so that (2) holds with the capped force: s = (cap/|F_t|)(s + m gt vt/kt) - m gt
        // vt/kt
        const double ratio = fncap / fsmag;
        const double g = mgt / p.kt;
        for (int c = 0; c < 3; ++c) {
          shear[c] = ratio * (shear[c] + g * vtr[c]) - g * vtr[c];
          fs[c] *= ratio;
        }
      } else {
        fs[0] = fs[1] = fs[2] = 0;
      }
    }
    out.force[0] += fs[0], out.force[1] += fs[1], out.force[2] += fs[2];
    out.tor[0] = rinv * (del.y * fs[2] - del.z * fs[1]);
    out.tor[1] = rinv * (del.z * fs[0] - del.x * fs[2]);
    out.tor[2] = rinv * (del.x * fs[1] - del.y * fs[0]);
  }
  // k_t f |s|^2 / 2 (m g d), f the elastic law's factor.
  static double energy(const ContactParameters& p, double f, const double* shear) {
    return 0.5 * p.kt * f * (shear[0] * shear[0] + shear[1] * shear[1] + shear[2] * shear[2]);
  }
};

}  // namespace granflow::simulation
