// Smooth bodies particles collide with (m_eff = the particle's mass, the body at rest; LAMMPS fix wall/gran).
//
// Planar walls: the plane `axis = position`, with the particles on the `upper` (coordinate > position)
// or lower side. A particle touches the wall when its distance to the plane is below its radius; the contact
// law is the pair law with m_eff = the particle's mass and the wall at rest (LAMMPS fix wall/gran).
//
// Walls and blocks are solid (a half-space, a solid box): a centre on or behind a wall plane, or in a block
// (its boundary included), has no meaningful contact (the normal is undefined or points the wrong way, and
// the penalty force would push the sphere further through or hold it inside). The engines refuse such a
// particle at set-up and stop the run when a centre gets there (Engine.hpp).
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

// Signed distance of a centre from the wall plane, positive on the particles' side (d).
inline double wall_distance(const PlaneWall& w, double x, double y, double z) {
  const double q = w.axis == 0 ? x : w.axis == 1 ? y : z;
  return w.particles_above ? q - w.position : w.position - q;
}

// A centre on or behind the plane (or NaN): outside the half-space particles may occupy.
inline bool behind_wall(const PlaneWall& w, double x, double y, double z) {
  return !(wall_distance(w, x, y, z) > 0);
}

// Squared distance from a centre to the nearest point of a block (the centre clamped into it per axis), d^2:
// 0 inside. A sphere of radius r touches the block when it is below r^2.
inline double block_distance_squared(const Block& b, double x, double y, double z) {
  const double pos[3] = {x, y, z};
  double r2 = 0;
  for (int a = 0; a < 3; ++a) {
    const double d = pos[a] - (pos[a] < b.lo[a] ? b.lo[a] : pos[a] > b.hi[a] ? b.hi[a] : pos[a]);
    r2 += d * d;
  }
  return r2;
}

// A centre in the closed block (on its boundary included).
inline bool inside_block(const Block& b, double x, double y, double z) {
  return x >= b.lo[0] && x <= b.hi[0] && y >= b.lo[1] && y <= b.hi[1] && z >= b.lo[2] && z <= b.hi[2];
}

}  // namespace granflow::simulation
