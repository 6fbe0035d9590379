// Smooth planar walls: the plane `axis = position`, with the particles on the `upper` (coordinate > position)
// or lower side. A particle touches the wall when its distance to the plane is below its radius; the contact
// law is the pair law with m_eff = the particle's mass and the wall at rest (LAMMPS fix wall/gran).
#pragma once

#include <vector>

namespace granflow::simulation {

struct PlaneWall {
  int axis = 0;          // 0 = x, 1 = y, 2 = z
  double position = 0;   // d
  bool particles_above = true;  // particles live at coordinate > position
};

}  // namespace granflow::simulation
