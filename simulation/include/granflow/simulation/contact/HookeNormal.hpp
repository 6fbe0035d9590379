// Normal elastic sub-model: Hooke's linear spring, F_n,el = k_n delta (m g; k_n in m g / d, delta the overlap
// in d), elastic energy k_n delta^2 / 2 (m g d). f(delta) = 1: no factor on the rest of the contact. Source:
// Rycroft, Orpe & Kudrolli 2009, eq. 1; LAMMPS pair gran/hooke/history.
#pragma once

#include "granflow/simulation/contact/ContactTypes.hpp"

namespace granflow::simulation {

struct HookeNormal {
  static constexpr const char* kKey = "hooke";  // contact.law
  static constexpr bool kHertz = false;         // reads no hertz_scale
  // The factor f(delta) on the whole contact (damping and tangential included): 1.
  static double factor(double /*delta*/, double /*scale*/) { return 1.0; }
  // The elastic normal force magnitude before the factor: k_n delta.
  static double spring(const ContactParameters& p, double delta) { return p.kn * delta; }
  // Force for two coincident centres (delta = r_i + r_j, no normal): the full elastic force.
  static double coincident(const ContactParameters& p, double delta, double scale) {
    return p.kn * factor(delta, scale) * delta;
  }
  static double energy(const ContactParameters& p, double delta, double /*scale*/) {
    return 0.5 * p.kn * delta * delta;
  }
};

}  // namespace granflow::simulation
