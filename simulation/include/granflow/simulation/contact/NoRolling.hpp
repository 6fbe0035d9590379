// Rolling resistance sub-model: none (the paper's model and LAMMPS gran/hooke/history, gran/hertz/history):
// no rolling torque, no rolling history. A rolling model adds a torque from the relative rotation of the two
// spheres; this interface is where it goes (ContactModel.hpp calls apply() after the tangential force).
#pragma once

#include "granflow/simulation/contact/ContactTypes.hpp"

namespace granflow::simulation {

struct NoRolling {
  static constexpr bool kHistory = false;
  static void apply(const ContactParameters& /*p*/, const ContactInput& /*in*/, double /*fn*/,
                    ContactOutput& /*out*/) {}
};

}  // namespace granflow::simulation
