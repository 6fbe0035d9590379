// The same initial state run by LAMMPS (Debian `lammps`, pair gran/hooke/history and gran/hertz/history with
// the mapped parameters; input written and run by this test) and by granflow's engine: a few hundred
// polydisperse spheres with random velocities under gravity on a floor between side walls, friction on. After
// 1000 steps the positions agree to 1e-6 d (round-off differs only through the order in which forces are
// summed).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>

#include "DemSupport.hpp"
#include "TestSupport.hpp"

#ifndef GRANFLOW_LMP
#error "GRANFLOW_LMP must be defined by the build"
#endif

using namespace granflow;
using namespace granflow::simulation;

namespace {

void write_data_file(const std::string& path, const Particles& p, double lx, double ly, double lz) {
  std::ofstream o(path);
  o.precision(17);
  o << "granflow test state\n\n" << p.size() << " atoms\n1 atom types\n\n";
  o << "0 " << lx << " xlo xhi\n0 " << ly << " ylo yhi\n0 " << lz << " zlo zhi\n\nAtoms # sphere\n\n";
  for (std::size_t i = 0; i < p.size(); ++i)
    o << p.id[i] << " 1 " << 2 * p.radius[i] << " 1.0 " << p.x[i] << " " << p.y[i] << " " << p.z[i] << "\n";
  o << "\nVelocities\n\n";
  for (std::size_t i = 0; i < p.size(); ++i)
    o << p.id[i] << " " << p.vx[i] << " " << p.vy[i] << " " << p.vz[i] << " " << p.wx[i] << " " << p.wy[i]
      << " " << p.wz[i] << "\n";
}

// Runs LAMMPS on `data`, returns id -> (x, y, z) after `steps`.
// `scale` multiplies k_n, k_t, gamma_n and gamma_t (Hertz mapping, see compare()).
std::map<std::int64_t, std::array<double, 3>> run_lammps(const test::ScratchDir& dir,
                                                         const std::string& style, const ContactParameters& k,
                                                         double scale, double gravity, double ly, double lz,
                                                         int steps) {
  std::ofstream in(dir.file("in.run"));
  char args[256];
  std::snprintf(args, sizeof args, "%.17g %.17g %.17g %.17g %.17g 1", scale * k.kn, scale * k.kt,
                scale * k.gamma_n, scale * k.gamma_t, k.mu);
  in << "units lj\natom_style sphere\natom_modify map array sort 0 0.0\nboundary f f f\nnewton off\n"
        "comm_modify vel yes\nread_data state.data\n"
     << "pair_style gran/" << style << "/history " << args << "\npair_coeff * *\n"
     << "fix wx all wall/gran " << style << "/history " << args << " xplane 0 NULL\n"
     << "fix wy all wall/gran " << style << "/history " << args << " yplane 0 " << ly << "\n"
     << "fix wz all wall/gran " << style << "/history " << args << " zplane 0 " << lz << "\n"
     << (gravity != 0 ? "fix grav all gravity 1.0 vector -1 0 0\n" : "")
     << "fix integ all nve/sphere\n"
        "neighbor 0.2 bin\nneigh_modify delay 0 every 1 check yes\ntimestep 0.0001\nthermo 1000\n"
     << "run " << steps << "\nwrite_dump all custom final.txt id x y z modify format float %.17g\n";
  in.close();
  const std::string cmd =
      "cd '" + dir.path().string() + "' && '" GRANFLOW_LMP "' -in in.run -log none -screen none";
  EXPECT_EQ(std::system(cmd.c_str()), 0) << cmd;
  std::map<std::int64_t, std::array<double, 3>> out;
  std::ifstream f(dir.file("final.txt"));
  std::string line;
  for (int k = 0; k < 9 && std::getline(f, line); ++k) {
  }
  std::int64_t id;
  double x, y, z;
  while (f >> id >> x >> y >> z) out[id] = {x, y, z};
  return out;
}

void compare(NormalLaw law) {
  test::ScratchDir dir;
  const bool hertz = law == NormalLaw::Hertz;
  // Hooke: 216 polydisperse spheres (0.9-1.1 d) dropped on the floor between side walls, under gravity.
  // Hertz: LAMMPS multiplies by sqrt(delta R_eff), granflow (the paper) by sqrt(delta / d). For two unit
  // spheres R_eff = 1/4, so LAMMPS with k_n, k_t, gamma_n, gamma_t all doubled is the same law; wall contacts
  // (R_eff = 1/2) and polydisperse pairs would differ, so the Hertz run is monodisperse, without gravity, in
  // a box it does not reach within 1000 steps.
  const double lx = 30, ly = hertz ? 30 : 7.5, lz = hertz ? 30 : 7.5;
  auto p = hertz ? test::lattice_block(6, 6, 6, 1.01, 1.0, 1.0, 1.5, 23)
                 : test::lattice_block(6, 6, 6, 1.105, 0.9, 1.1, 1.5, 21);
  if (hertz)
    for (std::size_t i = 0; i < p.size(); ++i) p.x[i] += 10, p.y[i] += 10, p.z[i] += 10;
  write_data_file(dir.file("state.data"), p, lx, ly, lz);
  EngineConfig cfg;
  cfg.law = law;
  cfg.gravity = hertz ? 0 : 1;
  cfg.contact.kn = 2e5;
  cfg.contact.kt = 2.0 / 7.0 * 2e5;
  cfg.contact.gamma_n = 50;
  cfg.contact.gamma_t = hertz ? 50 : 0;
  cfg.contact.mu = 0.3;
  cfg.walls = {PlaneWall{0, 0, true}, PlaneWall{1, 0, true}, PlaneWall{1, ly, false}, PlaneWall{2, 0, true},
               PlaneWall{2, lz, false}};
  Engine e(p, cfg);
  std::size_t most = 0;
  for (int s = 0; s < 100; ++s) {
    e.run(10);
    most = std::max(most, e.contact_count());
  }
  auto lammps =
      run_lammps(dir, hertz ? "hertz" : "hooke", cfg.contact, hertz ? 2.0 : 1.0, cfg.gravity, ly, lz, 1000);
  ASSERT_EQ(lammps.size(), p.size());
  const auto& q = e.particles();
  double worst = 0, moved = 0;
  for (std::size_t i = 0; i < q.size(); ++i) {
    const auto& l = lammps.at(q.id[i]);
    worst = std::max({worst, std::fabs(q.x[i] - l[0]), std::fabs(q.y[i] - l[1]), std::fabs(q.z[i] - l[2])});
    moved = std::max(moved, std::hypot(q.x[i] - p.x[i], q.y[i] - p.y[i], q.z[i] - p.z[i]));
  }
  std::printf(
      "vs LAMMPS (%s): max |dx| = %.3g d after 1000 steps; max displacement %.3g d; up to %zu contacts\n",
      hertz ? "Hertz" : "Hooke", worst, moved, most);
  EXPECT_LT(worst, 1e-6);
  EXPECT_GT(most, 20u);    // contacts happened
  EXPECT_GT(moved, 0.05);  // and particles moved
}

}  // namespace

TEST(DemVsLammps, HookeHistoryPositionsAgreeAfter1000Steps) {
  compare(NormalLaw::Hooke);
}
TEST(DemVsLammps, HertzHistoryPositionsAgreeAfter1000Steps) {
  compare(NormalLaw::Hertz);
}
