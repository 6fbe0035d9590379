// The pair kernel of the full neighbour list (EngineConfig::NeighborListKind::Full, NeighborList::build with
// full_list): every local particle i sums the contact forces and torques of all its partners itself, in its
// row's order (ascending partner id), and writes only its own force and torque: no write to a partner, so
// rows are independent (one GPU thread per particle, no atomics), and each particle's sum has a fixed order
// whatever the storage or the number of ranks. Each direction of a pair holds its own tangential spring (the
// entry in i's row, the entry in j's row) and integrates it with the same arithmetic: seen from j, del, the
// relative velocity, the normal and tangential velocities and the spring are the exact negatives of what i
// sees (IEEE negation and round-to-nearest are symmetric) and wsum, m_eff, the Hertz scale and r are the
// same bits (each computed symmetrically in i and j below), so the two springs stay exact negatives and a
// pair that separates loses both in the same step. The contact law is the same Model as the half list's
// (ForceKernels.hpp: its interface and units, forces in m g, torques in m g d); the force on i is out.force,
// the torque on i -a_i out.tor with a_i = r_i (or r_i - out.arm_shift for kReff laws), as in pair_forces.
// Evaluates each pair's law twice, from each side: on a CPU the pair kernel executes 1.7415 times the half
// list's instructions (bench/README.md, "Full neighbour list").
#pragma once

#include <cstddef>
#include <cstdint>

#include "ForceKernels.hpp"
#include "NeighborList.hpp"
#include "State.hpp"
#include "granflow/simulation/ContactLaw.hpp"

namespace granflow::simulation::engine {

// From `from` on (KernelPass: row, entry and the row's sums so far). Returns the touching directed entries
// (twice the touching pairs among local particles, once a pair with a ghost: the same count as pair_forces)
// and where it stopped, as pair_forces does: at a new contact while the pool has no free slot, with the
// row's partial sums, so that a pass resumed there is exact.
template <class Model>
KernelPass pair_forces_full(const Model& model, const ParticleView& v, const PairListView& l, double dt,
                            bool update_history, const KernelPass& from) {
  constexpr bool kHistory = Model::kHistory;
  constexpr std::size_t W = Model::kHistoryWidth;
  const std::size_t n = v.nlocal;
  std::size_t touching = 0;
  double dummy[6] = {0, 0, 0, 0, 0, 0};
  std::uint32_t used = kHistory ? *l.used : 0;
  for (std::size_t i = from.row; i < n; ++i) {
    const bool resumed = i == from.row;
    ContactInput in{};
    ContactOutput out{};
    in.hertz_scale = 1.0;
    in.dt = dt;
    in.update_history = update_history;
    const double xi = v.x[i], yi = v.y[i], zi = v.z[i], ri = v.radius[i], imi = v.inv_mass[i];
    double f[3] = {0, 0, 0}, t[3] = {0, 0, 0};
    if (resumed)
      for (int q = 0; q < 3; ++q) f[q] = from.f[q], t[q] = from.t[q];
    for (std::uint32_t e = resumed ? from.entry : l.offset[i]; e < l.offset[i + 1]; ++e) {
      const std::uint32_t j = l.j[e];
      const double rj = v.radius[j];
      in.del[0] = xi - v.x[j], in.del[1] = yi - v.y[j], in.del[2] = zi - v.z[j];
      in.rsq = in.del[0] * in.del[0] + in.del[1] * in.del[1] + in.del[2] * in.del[2];
      in.radsum = ri + rj;
      if (in.rsq >= in.radsum * in.radsum) {
        l.slot[e] = kNoSlot;  // apart; a contact that just ended loses its history (in j's row too, same step)
        continue;
      }
      double* shear = dummy;
      if constexpr (kHistory) {
        if (l.slot[e] == kNoSlot) {  // a new contact: the next slot, its history starting at zero
          if (used == l.capacity) {  // none left: stop here with the row's sums (pair_forces)
            *l.used = used;
            KernelPass stop;
            stop.touching2 = touching, stop.row = i, stop.entry = e;
            for (int q = 0; q < 3; ++q) stop.f[q] = f[q], stop.t[q] = t[q];
            return stop;
          }
          l.slot[e] = used++;
          shear = &l.shear[W * std::size_t{l.slot[e]}];
          std::fill(shear, shear + W, 0.0);
        } else {
          shear = &l.shear[W * std::size_t{l.slot[e]}];
        }
      } else {
        l.slot[e] = 0;  // touching (no history to index)
      }
      ++touching;
      in.meff = 1.0 / (imi + v.inv_mass[j]);  // 1/m = 0 for a frozen particle: m_eff = the other's mass
      in.vr[0] = v.vx[i] - v.vx[j], in.vr[1] = v.vy[i] - v.vy[j], in.vr[2] = v.vz[i] - v.vz[j];
      // 4 r_i r_j / (r_i + r_j): the same bits either way round (the factor 4 is exact)
      if constexpr (Model::kScale) in.hertz_scale = hertz_scale_pair(ri, rj);
      if constexpr (Model::kReff) in.reff = ri * rj / (ri + rj);
      in.wsum[0] = ri * v.wx[i] + rj * v.wx[j];
      in.wsum[1] = ri * v.wy[i] + rj * v.wy[j];
      in.wsum[2] = ri * v.wz[i] + rj * v.wz[j];
      if constexpr (Model::kRolling)
        in.wrel[0] = v.wx[i] - v.wx[j], in.wrel[1] = v.wy[i] - v.wy[j], in.wrel[2] = v.wz[i] - v.wz[j];
      model.evaluate(in, shear, out);
      f[0] += out.force[0], f[1] += out.force[1], f[2] += out.force[2];
      if constexpr (kHistory) {
        const double ai = Model::kReff ? ri - out.arm_shift : ri;
        t[0] -= ai * out.tor[0], t[1] -= ai * out.tor[1], t[2] -= ai * out.tor[2];
      }
      // j's row holds the same rolling displacement (it does not change sign with i and j: RollingSds.hpp)
      // and gives j minus this torque
      if constexpr (Model::kRolling) t[0] += out.rtor[0], t[1] += out.rtor[1], t[2] += out.rtor[2];
    }
    v.fx[i] += f[0], v.fy[i] += f[1], v.fz[i] += f[2];
    v.tx[i] += t[0], v.ty[i] += t[1], v.tz[i] += t[2];
  }
  if constexpr (kHistory) *l.used = used;
  KernelPass done;
  done.touching2 = touching, done.row = n;
  return done;
}

}  // namespace granflow::simulation::engine
