// Smooth bodies particles collide with (m_eff = the particle's mass, the body at rest; LAMMPS fix wall/gran).
//
// Planar walls: the plane `axis = position`, with the particles on the `upper` (coordinate > position)
// or lower side. A particle touches the wall when its distance to the plane is below its radius; the contact
// law is the pair law with m_eff = the particle's mass and the wall at rest (LAMMPS fix wall/gran).
#pragma once

#include <vector>

namespace granflow::simulation {

struct PlaneWall {
  int axis = 0;                 // 0 = x, 1 = y, 2 = z
  double position = 0;          // d
  bool particles_above = true;  // particles live at coordinate > position
};

// A solid axis-aligned block [lo, hi] (a body particles cannot enter): a sphere touches it when the distance
// from its centre to the nearest point of the block (the centre clamped into the block per axis) is below its
// radius. The same rule covers the block's faces, edges (line contacts) and corners, with the contact normal
// from that nearest point to the centre. The paper's slit orifice is two blocks: -5 d < x < 0 with
// |z - 30 d| > 3 d, so particles meet its top faces, the slit's side walls and the two edges at x = 0.
struct Block {
  double lo[3] = {0, 0, 0}, hi[3] = {0, 0, 0};
};

}  // namespace granflow::simulation
