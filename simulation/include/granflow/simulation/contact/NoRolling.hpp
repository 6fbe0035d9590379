// Rolling resistance sub-model: none (the paper's model and LAMMPS gran/hooke/history, gran/hertz/history):
// no rolling torque, no rolling history. A rolling model adds a torque from the relative rotation of the two
// spheres; this interface is where it goes (ContactModel.hpp calls apply() after the tangential force). The
// rolling model granflow has, RollingSds.hpp (LAMMPS rolling sds), is composed with the law hertz_material
// (HertzMindlinMaterial.hpp), the LAMMPS pair granular law it belongs to.
#pragma once

#include "granflow/simulation/contact/ContactTypes.hpp"

namespace granflow::simulation {

struct NoRolling {
  static constexpr bool kHistory = false;
  static constexpr bool kRolling = false;  // no rolling torque (ContactOutput::rtor unused)
  static void apply(const ContactParameters& /*p*/, const ContactInput& /*in*/, double /*fn*/,
                    ContactOutput& /*out*/) {}
};

}  // namespace granflow::simulation
