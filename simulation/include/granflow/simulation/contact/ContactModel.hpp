// A contact law composed of four sub-models at compile time: normal elastic (HookeNormal, HertzNormal),
// normal damping (ViscousDamping), tangential (NoTangential, TangentialHistory) and rolling resistance
// (NoRolling). One instantiation per run, chosen by ContactTable.hpp; no virtual call, no allocation.
//
//   F_n = f(delta) ( Elastic::spring(delta) n - Damping (m_eff gamma_n v_n) )        (1)
//   F_t = Tangential (f, F_n, v_t, history)                                          (2)
//
// in the Cundall–Strack form of Rycroft, Orpe & Kudrolli 2009 (eqs. 1–2) and LAMMPS (ContactLaw.hpp). The
// arithmetic, and its order, is that of LAMMPS's pair gran/hooke/history and gran/hertz/history, so that the
// engine agrees with LAMMPS bit for bit (test_dem_vs_lammps).
//
// The interface the kernels use (ForceKernels.hpp), which any other law must offer too:
//   static constexpr const char* kKey;  // the scene's contact.law value
//   static constexpr bool kHistory;  // kHistoryWidth doubles of history per contact
//   static constexpr unsigned kHistoryWidth;  // 3 (the tangential spring), 6 with a rolling history after it
//   static constexpr bool kRolling;  // ContactInput::wrel must be filled, ContactOutput::rtor is read
//   static constexpr bool kScale;    // ContactInput::hertz_scale must be filled
//   static constexpr bool kReff;     // ContactInput::reff must be filled, ContactOutput::arm_shift is read
//   void evaluate(const ContactInput&, double* shear, ContactOutput&) const;
//   void add_energy(double& elastic, double delta, double scale, const double* shear) const;
// and, optionally (the plane-wall kernel uses it where offered, and the full vector otherwise):
//   template <class Del> void evaluate_along(const Del& del, double r, const ContactInput&, double* shear,
//                                            ContactOutput&) const;  // del a Vec3 of doubles or Zero
#pragma once

#include <cmath>

#include "granflow/simulation/contact/ContactTypes.hpp"

namespace granflow::simulation {

template <class Elastic, class Damping, class Tangential, class Rolling>
struct ContactModel {
  static constexpr const char* kKey = Elastic::kKey;
  static constexpr bool kHistory = Tangential::kHistory || Rolling::kHistory;
  static constexpr bool kRolling = Rolling::kRolling;  // writes ContactOutput::rtor, reads ContactInput::wrel
  static constexpr unsigned kHistoryWidth = 3;         // doubles of history per contact (with kHistory)
  static constexpr bool kScale = Elastic::kHertz;
  static constexpr bool kReff = false;
  ContactParameters p;

  // One contact; `shear` (3 doubles) is its history, ignored without kHistory.
  void evaluate(const ContactInput& in, double* shear, ContactOutput& out) const {
    evaluate_along(Vec3{in.del[0], in.del[1], in.del[2]}, std::sqrt(in.rsq), in, shear, out);
  }

  // The same contact with del given as `del` (components double or Zero: a plane wall's normal along an axis,
  // ContactTypes.hpp) and r = |del| (for a wall |x_i - x_wall|, which is what sqrt(rsq) rounds to: sqrt of a
  // correctly rounded square is the number itself in IEEE double), in.rsq = |del|^2; in.del is not read.
  // Only for rolling models that do not read in.del (the kernels pass a full del to the others).
  template <class Del>
  void evaluate_along(const Del& del, double r, const ContactInput& in, double* shear,
                      ContactOutput& out) const {
    // Two centres at the same point: no defined normal. Push along +x with the full elastic force so the
    // pair separates deterministically instead of producing NaN.
    if (r < 1e-12 * in.radsum) {
      const double fn = Elastic::coincident(p, in.radsum, in.hertz_scale);
      out.force[0] = fn, out.force[1] = 0, out.force[2] = 0;
      out.tor[0] = out.tor[1] = out.tor[2] = 0;
      if constexpr (kHistory) shear[0] = shear[1] = shear[2] = 0;
      return;
    }
    const double rinv = 1.0 / r, rsqinv = 1.0 / in.rsq;
    const double delta = in.radsum - r;
    const double f = Elastic::factor(delta, in.hertz_scale);

    // normal relative velocity and normal force magnitude per unit |del| (ccel as LAMMPS)
    const double vnnr = in.vr[0] * del.x + in.vr[1] * del.y + in.vr[2] * del.z;
    const Vec3 vn{del.x * vnnr * rsqinv, del.y * vnnr * rsqinv, del.z * vnnr * rsqinv};
    const double damp = Damping::rate(p, in.meff, vnnr, rsqinv);
    const double ccel = f * (Elastic::spring(p, delta) * rinv - damp);
    out.force[0] = del.x * ccel, out.force[1] = del.y * ccel, out.force[2] = del.z * ccel;
    out.tor[0] = out.tor[1] = out.tor[2] = 0;
    Tangential::apply(p, in, del, f, ccel, r, rinv, rsqinv, vn, shear, out);
    Rolling::apply(p, in, ccel * r, out);
  }

  // Elastic energy of one contact at overlap delta > 0 (m g d): the normal spring, then the tangential one.
  void add_energy(double& elastic, double delta, double scale, const double* shear) const {
    elastic += Elastic::energy(p, delta, scale);
    if constexpr (Tangential::kHistory)
      elastic += Tangential::energy(p, Elastic::factor(delta, scale), shear);
  }
};

}  // namespace granflow::simulation
