// Imports a dump written by LAMMPS itself (Debian `lammps`) and checks the result against numbers LAMMPS
// prints from its own state: the final positions of chosen atoms and the total translational kinetic energy
// (which tests velocities and diameters/masses together).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <numbers>
#include <sstream>

#include "TestSupport.hpp"
#include "granflow/schema/LammpsDump.hpp"
#include "granflow/schema/TrajectoryReader.hpp"
#include "granflow/schema/TrajectoryWriter.hpp"

#ifndef GRANFLOW_LMP
#error "GRANFLOW_LMP (path of the lmp executable) must be defined by the build"
#endif

using namespace granflow;
using namespace granflow::schema;
using granflow::test::ScratchDir;

TEST(LammpsImport, DumpWrittenByLammpsMatchesLammpsState) {
  ScratchDir dir;
  std::ofstream(dir.file("in.test")) << R"LMP(units lj
atom_style sphere
atom_modify map array
boundary f f f
comm_modify vel yes
newton off
region box block 0 10 0 5 0 5 units box
create_box 1 box
lattice sc 0.8
region fill block 0.6 9.4 0.6 4.4 0.6 4.4 units box
create_atoms 1 region fill
set type 1 diameter 1.0
set atom 5 diameter 0.9
set type 1 density 1.0
velocity all create 0.05 4928 loop geom
pair_style gran/hooke/history 200000 NULL 50.0 0.0 0.3 1
pair_coeff * *
fix wx all wall/gran hooke/history 200000 NULL 50.0 0.0 0.3 1 xplane 0 NULL
fix wy all wall/gran hooke/history 200000 NULL 50.0 0.0 0.3 1 yplane 0 5
fix wz all wall/gran hooke/history 200000 NULL 50.0 0.0 0.3 1 zplane 0 5
fix grav all gravity 1.0 vector -1 0 0
fix integ all nve/sphere
neighbor 0.2 bin
timestep 0.0001
compute k all ke
thermo_style custom step c_k
thermo 1000
dump d all custom 250 dump.txt id type x y z vx vy vz omegax omegay omegaz radius
dump_modify d format float %.17g
run 1000
variable x1 equal x[1]
variable y1 equal y[1]
variable z1 equal z[1]
variable x5 equal x[5]
variable vz5 equal vz[5]
variable ke equal c_k
print "$(v_x1:%.17g) $(v_y1:%.17g) $(v_z1:%.17g) $(v_x5:%.17g) $(v_vz5:%.17g) $(v_ke:%.17g) $(atoms)" file state.txt
)LMP";
  const std::string cmd = std::string("cd '") + dir.path().string() +
                          "' && '" GRANFLOW_LMP "' -in in.test -log none -screen none";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << "LAMMPS failed: " << cmd;

  double x1, y1, z1, x5, vz5, ke;
  std::size_t natoms;
  std::ifstream(dir.file("state.txt")) >> x1 >> y1 >> z1 >> x5 >> vz5 >> ke >> natoms;
  ASSERT_GT(natoms, 100u);

  LammpsDumpOptions o;
  o.dt_tau = 1e-4;
  Fields fields;
  LammpsDumpColumns cols;
  auto frames = read_lammps_dumps({dir.file("dump.txt")}, o, fields, cols);
  Metadata m;
  m.fields = fields;
  m.tau_seconds = 0.0101;
  m.producer = "test";
  write_trajectories(dir.file("t.h5"), m, frames);
  validate_trajectories(dir.file("t.h5"));

  TrajectoryReader r(dir.file("t.h5"));
  ASSERT_EQ(r.frame_count(), 5u);  // steps 0, 250, ..., 1000
  EXPECT_DOUBLE_EQ(r.times().back(), 0.1);
  EXPECT_EQ(r.frame_indices().back(), 1000);
  EXPECT_EQ(r.particle_count(), natoms);
  Frame last = r.read_frame(4);
  ASSERT_EQ(last.size(), natoms);
  ASSERT_EQ(last.id[0], 1);
  EXPECT_NEAR(last.position[0], x1, 1e-13);
  EXPECT_NEAR(last.position[1], y1, 1e-13);
  EXPECT_NEAR(last.position[2], z1, 1e-13);
  EXPECT_NEAR(last.position[3 * 4], x5, 1e-13);
  EXPECT_NEAR(last.velocity[3 * 4 + 2], vz5, 1e-13);
  EXPECT_DOUBLE_EQ(last.diameter[4], 0.9);
  // Translational KE with m = rho pi d^3 / 6, rho = 1 (LAMMPS `set density 1.0`, applied after the diameters:
  // LAMMPS's `set diameter` does not rescale an existing mass). LAMMPS prints ~15 significant digits.
  double sum = 0;
  for (std::size_t i = 0; i < last.size(); ++i) {
    const double d = last.diameter[i];
    const double mass = std::numbers::pi / 6 * d * d * d;
    double v2 = 0;
    for (int c = 0; c < 3; ++c) v2 += last.velocity[3 * i + c] * last.velocity[3 * i + c];
    sum += 0.5 * mass * v2;
  }
  EXPECT_NEAR(sum, ke, 1e-12 * ke);
  // Particles fell under gravity along -x: the mean height dropped between the first and last frames.
  Frame first = r.read_frame(0);
  double h0 = 0, h1 = 0;
  for (std::size_t i = 0; i < natoms; ++i) h0 += first.position[3 * i], h1 += last.position[3 * i];
  EXPECT_LT(h1, h0);
}
