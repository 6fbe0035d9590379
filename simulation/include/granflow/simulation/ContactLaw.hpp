// Cundall–Strack contact laws of the paper (Rycroft, Orpe & Kudrolli 2009, eqs. 1–2) in LAMMPS's convention
// (pair gran/hooke/history, gran/hertz/history), which is what the paper ran. Header-only evaluators,
// composed at compile time; the scene picks one instantiation per run (see ContactKernel below).
//
// Units: lengths in d, masses in m (particle mass m_p = pi/6 m for d = 1, unit density), time in tau =
// sqrt(d/g); so k in m g / d, gamma in 1/tau, forces in m g.
//
//   F_n = f(delta) ( k_n delta n - m_eff gamma_n v_n )                       (1)
//   F_t = f(delta) (-k_t s      - m_eff gamma_t v_t ),   |F_t| <= mu |F_n|   (2)
//
// delta = r_i + r_j - |x_i - x_j| the overlap, n the unit normal from j to i, v_n and v_t the normal and
// tangential parts of the relative velocity at the contact point, s the tangential spring: the integral of
// v_t over the contact's life, kept in the tangent plane. When |F_t| > mu |F_n| the force is rescaled to the
// cap and s is reset so that (2) holds with the capped force (LAMMPS's rule). m_eff = m_i m_j / (m_i + m_j);
// for a frozen partner or a wall, m_eff = the moving particle's mass.
//
// f(delta) = 1 (Hooke) or, for Hertz, f = sqrt(delta R_eff / R_ref) ("Hertz convention"): R_eff = r_i r_j /
// (r_i + r_j) for a pair (R_ref = d/4, the unit pair) and R_eff = r_i against a wall or block (R_ref = d/2, a
// unit sphere on a wall), d = 1 the unit diameter. For unit spheres this is the paper's sqrt(delta / d)
// unchanged; for other sizes it is Hertz's scaling F ~ sqrt(R_eff) delta^(3/2). Source: LAMMPS's
// gran/hertz/history multiplies the Hooke expression by polyhertz = sqrt(delta R_eff) (LAMMPS documentation
// of pair_style gran/*; pair_gran_hertz_history.cpp; fix wall/gran hertz/history uses sqrt(delta r_i)), so it
// reproduces granflow's Hertz law with every coefficient (k_n, k_t, gamma_n, gamma_t) multiplied by
// sqrt(1 / R_ref): 2 for pairs (pair_style gran/hertz/history) and sqrt(2) for walls (fix wall/gran
// hertz/history). ContactInput::hertz_scale carries R_eff / R_ref (hertz_scale_pair / hertz_scale_wall).
//
// Damping as LAMMPS: m_eff gamma_n v_n with no clamp, so the normal force can turn slightly attractive at the
// end of a strongly damped contact (limit_damping off, LAMMPS's default).
#pragma once

#include <cmath>

namespace granflow::simulation {

// f(delta) for the Hookean law: 1.
struct HookeNormal {
  static constexpr bool kHertz = false;
  static double factor(double /*delta*/, double /*scale*/) { return 1.0; }
};

// f(delta) for the Hertzian law: sqrt(delta R_eff / R_ref), `scale` = R_eff / R_ref (1 for unit spheres: the
// paper's sqrt(delta / d)).
struct HertzNormal {
  static constexpr bool kHertz = true;
  static double factor(double delta, double scale) { return std::sqrt(delta > 0 ? delta * scale : 0.0); }
};

// R_eff / R_ref of the Hertz convention above (radii in d): a pair, R_eff = r_i r_j / (r_i + r_j), R_ref =
// 1/4; a sphere on a wall or block, R_eff = r_i, R_ref = 1/2. Both are 1 for unit spheres.
inline double hertz_scale_pair(double ri, double rj) {
  return 4.0 * ri * rj / (ri + rj);
}
inline double hertz_scale_wall(double ri) {
  return 2.0 * ri;
}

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
  double hertz_scale;  // R_eff / R_ref (Hertz only; hertz_scale_pair / hertz_scale_wall)
  double dt;
  bool update_history;  // false on the set-up force evaluation (as LAMMPS's setupflag)
  // R_eff in d: r_i r_j / (r_i + r_j) for a pair, r_i against a wall or block. Read by the laws with a
  // contact radius sqrt(delta R_eff) (contact/HertzMindlinMaterial.hpp); the laws above use hertz_scale.
  double reff = 0;
};

struct ContactOutput {
  double force[3];  // on i (minus on j)
  double tor[3];    // rinv (del x F_t): torque on i is -r_i tor, on j -r_j tor (LAMMPS convention)
  // d: the lever arm's shortening. 0 for the laws above; contact/HertzMindlinMaterial.hpp sets delta / 2 for
  // pairs (LAMMPS pair granular: torque on i is -(r_i - arm_shift) tor, on j -(r_j - arm_shift) tor).
  double arm_shift = 0;
};

// One contact: normal law `Normal`, tangential spring with history when kFriction (mu > 0 and k_t > 0).
// `shear` (3 doubles) is the contact's history; ignored when !kFriction.
template <class Normal, bool kFriction>
inline void evaluate_contact(const ContactParameters& p, const ContactInput& in, double* shear,
                             ContactOutput& out) {
  const double r = std::sqrt(in.rsq);
  // Two centres at the same point: no defined normal. Push along +x with the full elastic force so the
  // pair separates deterministically instead of producing NaN.
  if (r < 1e-12 * in.radsum) {
    const double delta = in.radsum;
    const double fn = p.kn * Normal::factor(delta, in.hertz_scale) * delta;
    out.force[0] = fn, out.force[1] = 0, out.force[2] = 0;
    out.tor[0] = out.tor[1] = out.tor[2] = 0;
    if constexpr (kFriction) shear[0] = shear[1] = shear[2] = 0;
    return;
  }
  const double rinv = 1.0 / r, rsqinv = 1.0 / in.rsq;
  const double delta = in.radsum - r;
  const double f = Normal::factor(delta, in.hertz_scale);

  // normal relative velocity and normal force magnitude per unit |del| (ccel as LAMMPS)
  const double vnnr = in.vr[0] * in.del[0] + in.vr[1] * in.del[1] + in.vr[2] * in.del[2];
  const double vn[3] = {in.del[0] * vnnr * rsqinv, in.del[1] * vnnr * rsqinv, in.del[2] * vnnr * rsqinv};
  const double damp = in.meff * p.gamma_n * vnnr * rsqinv;
  const double ccel = f * (p.kn * delta * rinv - damp);
  out.force[0] = in.del[0] * ccel, out.force[1] = in.del[1] * ccel, out.force[2] = in.del[2] * ccel;
  out.tor[0] = out.tor[1] = out.tor[2] = 0;
  if constexpr (!kFriction) {
    return;
  } else {
    // tangential relative velocity at the contact point: vt - (del x wr)
    const double vt[3] = {in.vr[0] - vn[0], in.vr[1] - vn[1], in.vr[2] - vn[2]};
    const double wr[3] = {in.wsum[0] * rinv, in.wsum[1] * rinv, in.wsum[2] * rinv};
    const double vtr[3] = {vt[0] - (in.del[2] * wr[1] - in.del[1] * wr[2]),
                           vt[1] - (in.del[0] * wr[2] - in.del[2] * wr[0]),
                           vt[2] - (in.del[1] * wr[0] - in.del[0] * wr[1])};
    if (in.update_history) {
      shear[0] += vtr[0] * in.dt, shear[1] += vtr[1] * in.dt, shear[2] += vtr[2] * in.dt;
    }
    // LAMMPS tests |s| != 0 below; |s|^2 != 0 is the same test without the square root.
    const double shrmag2 = shear[0] * shear[0] + shear[1] * shear[1] + shear[2] * shear[2];
    // keep the spring in the tangent plane (rotate with the contact)
    if (in.update_history) {
      const double rsht = (shear[0] * in.del[0] + shear[1] * in.del[1] + shear[2] * in.del[2]) * rsqinv;
      shear[0] -= rsht * in.del[0], shear[1] -= rsht * in.del[1], shear[2] -= rsht * in.del[2];
    }
    const double mgt = in.meff * p.gamma_t;
    double fs[3] = {-f * (p.kt * shear[0] + mgt * vtr[0]), -f * (p.kt * shear[1] + mgt * vtr[1]),
                    -f * (p.kt * shear[2] + mgt * vtr[2])};
    const double fsmag = std::sqrt(fs[0] * fs[0] + fs[1] * fs[1] + fs[2] * fs[2]);
    const double fncap = p.mu * std::fabs(ccel * r);
    if (fsmag > fncap) {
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
    out.tor[0] = rinv * (in.del[1] * fs[2] - in.del[2] * fs[1]);
    out.tor[1] = rinv * (in.del[2] * fs[0] - in.del[0] * fs[2]);
    out.tor[2] = rinv * (in.del[0] * fs[1] - in.del[1] * fs[0]);
  }
}

}  // namespace granflow::simulation
