// Hertz–Mindlin contact from material constants (Young's modulus E, Poisson ratio nu, restitution e, friction
// mu): the law of LAMMPS
//
//   pair_style granular
//   pair_coeff * * hertz/material E e' nu damping tsuji tangential mindlin NULL x_gt mu
//
// (LAMMPS 29 Sep 2021, the Debian `lammps` the tests run; src/GRANULAR/pair_granular.cpp, compute(), coeff(),
// mix_stiffnessE(), mix_stiffnessG(); documentation of pair_style granular). `damping tsuji` is the LAMMPS
// 2021 model that takes a restitution coefficient: the second hertz/material argument is then a restitution,
// not a damping coefficient. One difference, on purpose: LAMMPS turns its argument into Tsuji's alpha without
// a factor sqrt(2), so its spheres rebound with more than the e asked for (e = 0.3, 0.6, 0.9 give 0.440,
// 0.699, 0.928, measured with this evaluator without the sqrt(2), dt 1e-6 tau, and by an RK4 integration of
// (3); the missing sqrt(2) is discussed in LAMMPS pull request #5113). granflow uses alpha = sqrt(2)
// alpha_LAMMPS(e), which gives back e to 1e-3 (0.2999, 0.6006, 0.9002); the same law in LAMMPS 2021 is its
// tsuji with the argument e' solving alpha_LAMMPS(e') = sqrt(2) alpha_LAMMPS(e) (e' exists for e > 0.115;
// tests/validation/test_hertz_mindlin_vs_lammps.cpp). Header-only, no allocation, no virtual call: a kernel
// can call it as it is.
//
// Units (granflow's, see ContactLaw.hpp): lengths in d, masses in m (unit density: a particle of diameter 1
// has mass pi/6 m), time in tau = sqrt(d / g), forces in m g; so stresses and moduli in m g / d^2 = rho g d.
// A modulus in Pa becomes E / (rho_p g d) in granflow units. Glass beads (soda-lime glass, E = 70 GPa, nu =
// 0.22, rho_p = 2500 kg/m^3) of d = 3 mm: E = 7e10 / (2500 * 9.81 * 0.003) = 9.51e8 m g / d^2. The Hertz
// contact time of such a pair at 1 d/tau is ~ 7e-4 tau (formula (6) below): a timestep of ~ 1e-5 tau.
//
// Per contact, with delta = r_i + r_j - |x_i - x_j| > 0 the overlap, n = (x_i - x_j) / |x_i - x_j|,
// R = r_i r_j / (r_i + r_j) the effective radius, m_eff = m_i m_j / (m_i + m_j) (the moving particle's mass
// for a frozen partner), a = sqrt(delta R) the contact radius, v_n = (v_i - v_j) . n:
//
//   E*    = 1 / ((1 - nu^2)/E + (1 - nu^2)/E) = E / (2 (1 - nu^2))          (LAMMPS mix_stiffnessE)  (1)
//   G*    = 1 / (2 (2 - nu)(1 + nu)/E * 2)    = E / (4 (2 - nu)(1 + nu))    (LAMMPS mix_stiffnessG)
//   k_n   = 4/3 E* a,    F_ne = k_n delta = 4/3 E* sqrt(R) delta^(3/2)       (Hertz)                  (2)
//   eta_n = alpha sqrt(m_eff k_n),   F_n = F_ne - eta_n v_n                  (Tsuji et al. 1992)       (3)
//   alpha = sqrt(2) alpha_LAMMPS(e),
//   alpha_LAMMPS(e) = 1.2728 - 4.2783 e + 11.087 e^2 - 22.348 e^3 + 27.467 e^4 - 18.022 e^5 + 4.8218 e^6
//   k_t   = 8 G* a,   eta_t = x_gt eta_n                                     (Mindlin, no slip)        (4)
//   F_t   = -k_t xi - eta_t v_t,   |F_t| <= mu |F_n|                         (Coulomb cap)             (5)
//
// v_t = v_i - v_j - v_n n - n x (r_i w_i + r_j w_j) the tangential velocity at the contact point and xi the
// tangential displacement (the contact's history, 3 doubles). Order of operations each step, as LAMMPS:
// (a) if xi has a normal part s = xi . n with |s| k_t > 1e-10 mu |F_n|, xi is projected on the tangent plane
// and rescaled to its former length (the contact frame rotated); (b) xi += v_t dt; (c) F_t from (5); (d) if
// |F_t| > mu |F_n| and xi != 0, xi = -(mu |F_n| F_t / |F_t| + eta_t v_t) / k_t and F_t is scaled to the cap
// (if xi = 0, F_t = 0). (a) and (b) are skipped on the set-up force evaluation (LAMMPS's setupflag). No clamp
// of an attractive F_n (limit_damping off, LAMMPS's default). The force on i is F_n n + F_t (minus on j); the
// torque on i is -(r_i - delta/2) n x F_t, on j -(r_j - delta/2) n x F_t: LAMMPS pair granular puts the
// contact point delta/2 inside each surface (ContactOutput::arm_shift).
//
// Elastic limit (e = 1, alpha = sqrt(2) 3e-4 ~ 0): a head-on impact at relative speed v lasts
//   t_c = 2.868 (m_eff^2 / (R E*^2 v))^(1/5)   (Hertz; e.g. Johnson, Contact Mechanics, eq. 11.24 with the
//                                               4/3 E* of (2))                                          (6)
// and with alpha of (3) the pair rebounds with restitution e at every speed (the damping is ~ delta^(1/4), so
// e does not depend on v).
//
// Walls and blocks: a sphere of the same material on a flat body, R = r_i, m_eff = m_i, the same E* and G*
// as a pair of spheres of that material (hertz_mindlin_wall), torque arm r_i (LAMMPS fix wall/gran: the
// contact point on the sphere's surface, no delta/2 shift). LAMMPS 29 Sep 2021 fix wall/gran granular
// hertz/material computes E / (2 (1 - nu)) * 4/3 for k_n / a and E (2 - nu)(1 + nu) / 4 for k_t / a (NULL):
// measured with /usr/bin/lmp, not the pair formulas (1); tests/validation/test_hertz_mindlin_vs_lammps.cpp
// hands its walls E' = E / (1 + nu) and k_t / a = 8 G* explicitly, which is (1)-(4) above.
#pragma once

#include <cmath>

#include "granflow/simulation/ContactLaw.hpp"
#include "granflow/simulation/contact/RollingSds.hpp"

namespace granflow::simulation {

// The scene's material constants (contact.law: hertz_material). Units above.
struct HertzMaterialParameters {
  double youngs_modulus = 0;      // E, m g / d^2 (> 0)
  double poisson_ratio = 0.25;    // nu, -1 < nu <= 0.5
  double restitution = 0.9;       // e, 0 < e <= 1 (alpha of (3))
  double mu = 0.5;                // Coulomb friction coefficient >= 0
  double tangential_damping = 1;  // x_gt of (4), >= 0 (LAMMPS `tangential mindlin NULL x_gt mu`)
};

// What the evaluator needs per contact kind (pair or wall): k_n / a, k_t / a, alpha, x_gt, mu.
struct HertzMindlinCoefficients {
  double kn_per_a = 0;  // 4/3 E*, m g / d^2
  double kt_per_a = 0;  // 8 G*, m g / d^2
  double alpha = 0;     // alpha of (3): sqrt(2) tsuji_alpha(e), dimensionless
  double xgt = 1;       // eta_t / eta_n
  double mu = 0;
  RollingSdsParameters roll;  // rolling resistance (RollingSds.hpp), the same for pairs and bodies
};

// alpha_LAMMPS(e): the fit to Tsuji, Tanaka & Ishida (1992) in LAMMPS pair_granular.cpp coeff(), damping
// tsuji (without the sqrt(2) of (3)).
inline double tsuji_alpha(double e) {
  const double e2 = e * e, e3 = e2 * e, e4 = e2 * e2;
  return 1.2728 - 4.2783 * e + 11.087 * e2 - 22.348 * e3 + 27.467 * e4 - 18.022 * e4 * e + 4.8218 * e3 * e3;
}

// E* and G* of two bodies of the same material, (1).
inline double hertz_effective_modulus(double E, double nu) {
  return 1.0 / ((1 - nu * nu) / E + (1 - nu * nu) / E);
}
inline double mindlin_effective_shear_modulus(double E, double nu) {
  return 1.0 / ((2 * (2 - nu) * (1 + nu) / E) + (2 * (2 - nu) * (1 + nu) / E));
}

// Sphere-sphere contacts: LAMMPS pair_coeff hertz/material (4/3 E*, 8 G*).
inline HertzMindlinCoefficients hertz_mindlin_pair(const HertzMaterialParameters& m) {
  HertzMindlinCoefficients c;
  c.kn_per_a = (4.0 / 3.0) * hertz_effective_modulus(m.youngs_modulus, m.poisson_ratio);
  c.kt_per_a = 8 * mindlin_effective_shear_modulus(m.youngs_modulus, m.poisson_ratio);
  c.alpha = std::sqrt(2.0) * tsuji_alpha(m.restitution);  // (3): the rebound is e (see above)
  c.xgt = m.tangential_damping;
  c.mu = m.mu;
  return c;
}

// Sphere-wall (and block) contacts: the wall is of the particles' material, so the same moduli; R = r_i is
// passed in ContactInput::reff.
inline HertzMindlinCoefficients hertz_mindlin_wall(const HertzMaterialParameters& m) {
  return hertz_mindlin_pair(m);
}

// One contact. Reads in.del, in.rsq, in.radsum, in.vr, in.wsum (r_i w_i + r_j w_j, not divided by |del|),
// in.meff, in.reff, in.dt, in.update_history; `shear` is xi (3 doubles, zero for a new contact), ignored
// when !kFriction (mu = 0: LAMMPS then caps F_t at 0 every step, so no tangential force and no history).
// out.tor = n x F_t; out.arm_shift = delta / 2 (a pair: torque on i is -(r_i - arm_shift) out.tor; a wall
// contact uses the arm r_i, see above). With kRolling, shear holds 6 doubles: xi, then the rolling
// displacement xi_r of RollingSds.hpp (LAMMPS's order, pair_style granular with rolling sds), in.wrel is read
// and out.rtor written (the rolling torque on i, minus on j, arm R for both).
template <bool kFriction, bool kRolling = false>
inline void evaluate_hertz_mindlin(const HertzMindlinCoefficients& c, const ContactInput& in, double* shear,
                                   ContactOutput& out) {
  const double r = std::sqrt(in.rsq);
  out.tor[0] = out.tor[1] = out.tor[2] = 0;
  if (r < 1e-12 * in.radsum) {
    // Coincident centres: no normal. Push along +x with the elastic force of the full overlap, as the other
    // laws (ContactLaw.hpp), so the pair separates deterministically instead of producing NaN.
    const double delta = in.radsum;
    out.force[0] = c.kn_per_a * std::sqrt(delta * in.reff) * delta, out.force[1] = 0, out.force[2] = 0;
    out.arm_shift = 0.5 * delta;
    if constexpr (kFriction) shear[0] = shear[1] = shear[2] = 0;
    if constexpr (kRolling) {
      shear[3] = shear[4] = shear[5] = 0;
      out.rtor[0] = out.rtor[1] = out.rtor[2] = 0;
    }
    return;
  }
  const double rinv = 1.0 / r;
  const double nx = in.del[0] * rinv, ny = in.del[1] * rinv, nz = in.del[2] * rinv;
  const double vnnr = in.vr[0] * nx + in.vr[1] * ny + in.vr[2] * nz;
  const double delta = in.radsum - r;
  const double a = std::sqrt(delta * in.reff);
  const double kn = c.kn_per_a * a;                        // (2)
  const double fne = c.kn_per_a * delta * a;               // (2): LAMMPS's (E delta) a
  const double eta_n = c.alpha * std::sqrt(in.meff * kn);  // (3)
  const double fntot = fne - eta_n * vnnr;                 // (3)
  out.force[0] = nx * fntot, out.force[1] = ny * fntot, out.force[2] = nz * fntot;
  out.arm_shift = 0.5 * delta;
  if constexpr (kFriction) {
    const double vt[3] = {in.vr[0] - nx * vnnr, in.vr[1] - ny * vnnr, in.vr[2] - nz * vnnr};
    const double* w = in.wsum;
    const double vtr[3] = {vt[0] - (nz * w[1] - ny * w[2]), vt[1] - (nx * w[2] - nz * w[0]),
                           vt[2] - (ny * w[0] - nx * w[1])};
    const double fscrit = c.mu * std::fabs(fntot);  // (5)
    const double kt = c.kt_per_a * a;               // (4)
    const double eta_t = c.xgt * eta_n;             // (4)
    if (in.update_history) {
      // (a) the contact frame rotated: back into the tangent plane, length kept
      const double rsht = shear[0] * nx + shear[1] * ny + shear[2] * nz;
      if (std::fabs(rsht) * kt > 1e-10 * fscrit) {
        const double before = std::sqrt(shear[0] * shear[0] + shear[1] * shear[1] + shear[2] * shear[2]);
        shear[0] -= rsht * nx, shear[1] -= rsht * ny, shear[2] -= rsht * nz;
        const double after = std::sqrt(shear[0] * shear[0] + shear[1] * shear[1] + shear[2] * shear[2]);
        const double scale = after > 0 ? before / after : 0.0;
        shear[0] *= scale, shear[1] *= scale, shear[2] *= scale;
      }
      // (b) the displacement grows with the tangential velocity
      shear[0] += vtr[0] * in.dt, shear[1] += vtr[1] * in.dt, shear[2] += vtr[2] * in.dt;
    }
    double fs[3] = {-kt * shear[0] - eta_t * vtr[0], -kt * shear[1] - eta_t * vtr[1],
                    -kt * shear[2] - eta_t * vtr[2]};  // (c)
    const double fsmag = std::sqrt(fs[0] * fs[0] + fs[1] * fs[1] + fs[2] * fs[2]);
    if (fsmag > fscrit) {  // (d) sliding: the spring is reset so that (5) holds at the cap
      const double shrmag = std::sqrt(shear[0] * shear[0] + shear[1] * shear[1] + shear[2] * shear[2]);
      if (shrmag != 0.0) {
        for (int k = 0; k < 3; ++k) {
          shear[k] = -1.0 / kt * (fscrit * fs[k] / fsmag + eta_t * vtr[k]);
          fs[k] *= fscrit / fsmag;
        }
      } else {
        fs[0] = fs[1] = fs[2] = 0;
      }
    }
    out.force[0] += fs[0], out.force[1] += fs[1], out.force[2] += fs[2];
    out.tor[0] = ny * fs[2] - nz * fs[1];
    out.tor[1] = nz * fs[0] - nx * fs[2];
    out.tor[2] = nx * fs[1] - ny * fs[0];
  } else {
    (void)shear;
  }
  if constexpr (kRolling) {
    const double n[3] = {nx, ny, nz};
    rolling_sds(c.roll, n, in.wrel, in.reff, std::fabs(fntot), in.dt, in.update_history, shear + 3, out.rtor);
  }
}

// Elastic energy of one contact (m g d): the Hertz spring, integral of (2) over the overlap,
//   U_n = 2/5 (4/3 E*) sqrt(R) delta^(5/2) = 8/15 E* sqrt(R) delta^(5/2),
// plus the tangential spring as the paper's laws count it, 1/2 k_t |xi|^2 with k_t = 8 G* a of (4) at this
// overlap (Mindlin's stiffness changes with a, so this is the energy of the current spring, not a path
// integral). `reff` is R (ContactInput::reff); shear may be null without friction.
inline double hertz_mindlin_energy(const HertzMindlinCoefficients& c, double delta, double reff,
                                   const double* shear) {
  if (!(delta > 0)) return 0.0;
  const double a = std::sqrt(delta * reff);
  double u = 0.4 * c.kn_per_a * a * delta * delta;  // 2/5 (4/3 E*) sqrt(R delta) delta^2
  if (shear) u += 0.5 * c.kt_per_a * a * (shear[0] * shear[0] + shear[1] * shear[1] + shear[2] * shear[2]);
  return u;
}

// The law as a contact-table model (the interface of the fast engine's contact/ContactModel.hpp: kKey,
// kHistory, evaluate, add_energy), so that adding it to the table is one row. What the kernels must do for
// it, beyond the paper's laws: fill ContactInput::reff (R = r_i r_j / (r_i + r_j), r_i against a body)
// instead of hertz_scale (kScale false, kReff true); take pair torques with the arms r_i - out.arm_shift and
// r_j - out.arm_shift (bodies keep r_i); pass add_energy R instead of the Hertz scale. `c` holds the pair
// coefficients; bodies use the same ones (hertz_mindlin_wall is hertz_mindlin_pair). ReferenceEngine runs the
// law through this struct.
// With kRolling (the scene's contact.rolling, model sds) the rolling resistance of RollingSds.hpp is added:
// 6 doubles of history per touching contact (xi, then xi_r; xi stays zero when mu = 0), the kernels fill
// ContactInput::wrel and add ContactOutput::rtor to the torques (plus on i, minus on j).
template <bool kFriction, bool kRoll = false>
struct HertzMindlinMaterialModel {
  static constexpr const char* kKey = kRoll ? "hertz_material+rolling_sds" : "hertz_material";
  static constexpr bool kHistory = kFriction || kRoll;  // xi per touching contact when mu > 0, xi_r
  static constexpr unsigned kHistoryWidth = kRoll ? 6 : 3;
  static constexpr bool kRolling = kRoll;
  static constexpr bool kScale = false;  // ContactInput::hertz_scale unused
  static constexpr bool kReff = true;    // ContactInput::reff read, ContactOutput::arm_shift written
  HertzMindlinCoefficients c;

  void evaluate(const ContactInput& in, double* shear, ContactOutput& out) const {
    evaluate_hertz_mindlin<kFriction, kRoll>(c, in, shear, out);
  }
  void add_energy(double& elastic, double delta, double reff, const double* shear) const {
    elastic += hertz_mindlin_energy(c, delta, reff, kFriction ? shear : nullptr);
    if constexpr (kRoll) elastic += rolling_sds_energy(c.roll, shear + 3);
  }
};

}  // namespace granflow::simulation
