// Tangential sub-model: none. Frictionless contacts (mu = 0 or k_t = 0): no tangential force, no torque and
// no history storage (the kernels then keep no shear springs at all).
#pragma once

#include "granflow/simulation/contact/ContactTypes.hpp"

namespace granflow::simulation {

struct NoTangential {
  static constexpr bool kHistory = false;
  template <class Del, class Vn>
  static void apply(const ContactParameters& /*p*/, const ContactInput& /*in*/, const Del& /*del*/,
                    double /*f*/, double /*ccel*/, double /*r*/, double /*rinv*/, double /*rsqinv*/,
                    const Vn& /*vn*/, double* /*shear*/, ContactOutput& /*out*/) {}
  static double energy(const ContactParameters& /*p*/, double /*f*/, const double* /*shear*/) { return 0.0; }
};

}  // namespace granflow::simulation
