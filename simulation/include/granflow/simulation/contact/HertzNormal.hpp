// Normal elastic sub-model: Hertz with the pair's effective radius, in LAMMPS's gran/hertz/history
// convention: the whole Hookean contact expression (spring, damping, tangential) is multiplied by
//   f(delta) = sqrt(delta R_eff / R_ref)
// with R_eff = r_i r_j / (r_i + r_j) for a pair (R_ref = d/4, the unit pair) and R_eff = r_i against a wall
// or block (R_ref = d/2), so F_n,el = k_n sqrt(delta R_eff / R_ref) delta ~ sqrt(R_eff) delta^(3/2), and for
// unit spheres the paper's sqrt(delta / d) unchanged. ContactInput::hertz_scale carries R_eff / R_ref.
// Elastic energy (2/5) k_n sqrt(R_eff / R_ref) delta^(5/2) (m g d). Source: Rycroft, Orpe & Kudrolli 2009,
// eq. 1 with the Hertz factor; LAMMPS pair_gran_hertz_history.cpp (polyhertz = sqrt(delta R_eff)) and fix
// wall/gran hertz/history (sqrt(delta r_i)): LAMMPS's coefficients are granflow's times sqrt(1 / R_ref), 2
// for pairs and sqrt(2) for walls (ContactLaw.hpp).
#pragma once

#include <cmath>

#include "granflow/simulation/contact/ContactTypes.hpp"

namespace granflow::simulation {

struct HertzNormal {
  static constexpr const char* kKey = "hertz";  // contact.law
  static constexpr bool kHertz = true;          // reads hertz_scale
  // f(delta) = sqrt(delta R_eff / R_ref), `scale` = R_eff / R_ref (1 for unit spheres).
  static double factor(double delta, double scale) { return std::sqrt(delta > 0 ? delta * scale : 0.0); }
  // The elastic normal force magnitude before the factor: k_n delta.
  static double spring(const ContactParameters& p, double delta) { return p.kn * delta; }
  // Force for two coincident centres (delta = r_i + r_j, no normal): the full elastic force.
  static double coincident(const ContactParameters& p, double delta, double scale) {
    return p.kn * factor(delta, scale) * delta;
  }
  static double energy(const ContactParameters& p, double delta, double scale) {
    return 0.4 * p.kn * std::sqrt(scale) * std::pow(delta, 2.5);
  }
};

}  // namespace granflow::simulation
