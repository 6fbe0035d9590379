// The same initial state run by LAMMPS (Debian `lammps`, pair gran/hooke/history and gran/hertz/history with
// the mapped parameters; input written and run by this test) and by granflow's engine: a few hundred
// polydisperse spheres (0.9-1.1 d) with random velocities under gravity on a floor between side walls,
// friction on, some frozen (LAMMPS fix freeze). After 1000 steps the positions agree to 1e-10 d (round-off
// differs only through the order in which forces are summed).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>
#include <vector>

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
// `pair_scale` multiplies k_n, k_t, gamma_n and gamma_t of the pair style, `wall_scale` those of the walls
// (the Hertz mapping, see compare()). Particles with ids in `frozen` are held by fix freeze (LAMMPS's pair
// gran styles then take m_eff = the moving particle's mass, as granflow).
std::map<std::int64_t, std::array<double, 3>> run_lammps(const test::ScratchDir& dir,
                                                         const std::string& style, const ContactParameters& k,
                                                         double pair_scale, double wall_scale, double gravity,
                                                         double ly, double lz,
                                                         const std::vector<std::int64_t>& frozen, int steps) {
  std::ofstream in(dir.file("in.run"));
  auto args = [&](double scale) {
    char b[256];
    std::snprintf(b, sizeof b, "%.17g %.17g %.17g %.17g %.17g 1", scale * k.kn, scale * k.kt,
                  scale * k.gamma_n, scale * k.gamma_t, k.mu);
    return std::string(b);
  };
  const std::string pa = args(pair_scale), wa = args(wall_scale);
  in << "units lj\natom_style sphere\natom_modify map array sort 0 0.0\nboundary f f f\nnewton off\n"
        "comm_modify vel yes\nread_data state.data\n"
     << "pair_style gran/" << style << "/history " << pa << "\npair_coeff * *\n"
     << "fix wx all wall/gran " << style << "/history " << wa << " xplane 0 NULL\n"
     << "fix wy all wall/gran " << style << "/history " << wa << " yplane 0 " << ly << "\n"
     << "fix wz all wall/gran " << style << "/history " << wa << " zplane 0 " << lz << "\n"
     << (gravity != 0 ? "fix grav all gravity 1.0 vector -1 0 0\n" : "");
  if (!frozen.empty()) {
    in << "group frozen id";
    for (std::int64_t id : frozen) in << " " << id;
    in << "\nfix hold frozen freeze\n";  // after the walls and gravity: zeroes their forces on the group
  }
  in << "fix integ all nve/sphere\n"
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
  // 216 polydisperse spheres (0.9-1.1 d) dropped on the floor between side walls, under gravity, friction on,
  // a few of them frozen (fix freeze in LAMMPS). Hertz: LAMMPS multiplies the Hooke expression by
  // sqrt(delta R_eff), granflow by sqrt(delta R_eff / R_ref) with R_ref = 1/4 for pairs and 1/2 against a
  // wall (ContactLaw.hpp), so LAMMPS with k_n, k_t, gamma_n, gamma_t multiplied by 2 (pairs) and sqrt(2)
  // (walls) is the same law for every pair of radii.
  const double lx = 30, ly = 7.5, lz = 7.5;
  auto p = test::lattice_block(6, 6, 6, 1.105, 0.9, 1.1, 1.5, hertz ? 23 : 21);
  std::vector<std::int64_t> frozen;
  for (std::size_t i = 0; i < p.size(); i += 17) {  // 13 frozen spheres spread through the block
    p.frozen[i] = 1;
    p.vx[i] = p.vy[i] = p.vz[i] =
        0;  // (granflow zeroes a frozen particle's velocity; LAMMPS's data file too)
    frozen.push_back(p.id[i]);
  }
  write_data_file(dir.file("state.data"), p, lx, ly, lz);
  EngineConfig cfg;
  cfg.law = law;
  cfg.gravity = 1;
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
  auto lammps = run_lammps(dir, hertz ? "hertz" : "hooke", cfg.contact, hertz ? 2.0 : 1.0,
                           hertz ? std::sqrt(2.0) : 1.0, cfg.gravity, ly, lz, frozen, 1000);
  ASSERT_EQ(lammps.size(), p.size());
  const auto& q = e.particles();
  double worst = 0, moved = 0, frozen_moved = 0;
  for (std::size_t i = 0; i < q.size(); ++i) {
    const auto& l = lammps.at(q.id[i]);
    worst = std::max({worst, std::fabs(q.x[i] - l[0]), std::fabs(q.y[i] - l[1]), std::fabs(q.z[i] - l[2])});
    const std::size_t k = static_cast<std::size_t>(q.id[i] - 1);  // lattice ids are 1..N in order
    const double d = std::hypot(q.x[i] - p.x[k], q.y[i] - p.y[k], q.z[i] - p.z[k]);
    (q.frozen[i] ? frozen_moved : moved) = std::max(q.frozen[i] ? frozen_moved : moved, d);
  }
  std::printf(
      "vs LAMMPS (%s, 0.9-1.1 d, gravity, walls, %zu frozen): max |dx| = %.3g d after 1000 steps; max "
      "displacement %.3g d; up to %zu contacts\n",
      hertz ? "Hertz" : "Hooke", frozen.size(), worst, moved, most);
  EXPECT_LT(worst, 1e-10);
  EXPECT_GT(most, 15u);    // contacts happened
  EXPECT_GT(moved, 0.05);  // and particles moved
  EXPECT_EQ(frozen_moved, 0.0);
}

}  // namespace

TEST(DemVsLammps, HookeHistoryPositionsAgreeAfter1000Steps) {
  compare(NormalLaw::Hooke);
}
TEST(DemVsLammps, HertzHistoryPositionsAgreeAfter1000Steps) {
  compare(NormalLaw::Hertz);
}
