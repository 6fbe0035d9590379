// Cundall–Strack contact laws of the paper (Rycroft, Orpe & Kudrolli 2009, eqs. 1–2) in LAMMPS's convention
// (pair gran/hooke/history, gran/hertz/history), which is what the paper ran. Header-only sub-models, one a
// file in contact/ (normal elastic, normal damping, tangential, rolling), composed at compile time by
// contact/ContactModel.hpp; the scene's keys pick one instantiation per run (contact/ContactTable.hpp).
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

#include <type_traits>

#include "granflow/simulation/contact/ContactModel.hpp"
#include "granflow/simulation/contact/ContactTypes.hpp"
#include "granflow/simulation/contact/HertzNormal.hpp"
#include "granflow/simulation/contact/HookeNormal.hpp"
#include "granflow/simulation/contact/NoRolling.hpp"
#include "granflow/simulation/contact/NoTangential.hpp"
#include "granflow/simulation/contact/TangentialHistory.hpp"
#include "granflow/simulation/contact/ViscousDamping.hpp"

namespace granflow::simulation {

// The paper's law: normal law `Normal` (HookeNormal or HertzNormal), viscous normal damping, tangential
// spring with history when kFriction (mu > 0 and k_t > 0), no rolling resistance.
template <class Normal, bool kFriction>
using PaperContact = ContactModel<Normal, ViscousDamping,
                                  std::conditional_t<kFriction, TangentialHistory, NoTangential>, NoRolling>;

// One contact of the paper's law (PaperContact). `shear` (3 doubles) is the contact's history; ignored when
// !kFriction.
template <class Normal, bool kFriction>
inline void evaluate_contact(const ContactParameters& p, const ContactInput& in, double* shear,
                             ContactOutput& out) {
  PaperContact<Normal, kFriction>{p}.evaluate(in, shear, out);
}

}  // namespace granflow::simulation
