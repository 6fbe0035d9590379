// Normal damping sub-model: viscous, F_n,d = -m_eff gamma_n v_n (m g; gamma_n in 1/tau, m_eff = m_i m_j /
// (m_i + m_j), or the moving particle's mass against a frozen partner or a body, v_n the normal relative
// velocity in d/tau), multiplied by the elastic law's factor f(delta) like the rest of the contact. No clamp:
// the normal force can turn slightly attractive at the end of a strongly damped contact (LAMMPS's default,
// limit_damping off). Source: Rycroft, Orpe & Kudrolli 2009, eq. 1; LAMMPS pair gran/hooke/history.
#pragma once

#include "granflow/simulation/contact/ContactTypes.hpp"

namespace granflow::simulation {

struct ViscousDamping {
  // m_eff gamma_n (v_r . del) / |del|^2: the damping force per unit |del| along del (LAMMPS's damp), from
  // vnnr = v_r . del and rsqinv = 1 / |del|^2.
  static double rate(const ContactParameters& p, double meff, double vnnr, double rsqinv) {
    return meff * p.gamma_n * vnnr * rsqinv;
  }
};

}  // namespace granflow::simulation
