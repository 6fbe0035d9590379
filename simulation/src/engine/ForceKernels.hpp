// The force kernels: contact forces and torques of the neighbour list's pairs, of planar walls and of solid
// blocks, and gravity, each a loop over plain arrays (ParticleView, PairListView, BodyListView) that
// allocates nothing and calls nothing virtual. The contact law is a template argument `Model` (one
// instantiation per run, chosen by the table in contact/ContactTable.hpp) with
//   static constexpr bool kHistory;  // uses kHistoryWidth doubles of history per contact
//   static constexpr unsigned kHistoryWidth;  // 3 (tangential spring) or 6 (and rolling displacement)
//   static constexpr bool kRolling;  // reads ContactInput::wrel (w_i - w_j), writes ContactOutput::rtor (the
//                                    // rolling torque on i, minus on j: contact/RollingSds.hpp)
//   static constexpr bool kScale;    // reads ContactInput::hertz_scale (R_eff / R_ref)
//   static constexpr bool kReff;     // reads ContactInput::reff (R_eff); pair torques use the arms
//                                    // r - ContactOutput::arm_shift
//   void evaluate(const ContactInput&, double* shear, ContactOutput&) const;
//   (optional) evaluate_along(del, r, in, shear, out): del with compile-time zero components (plane walls)
// Forces are summed straight into memory in list order (as LAMMPS and the reference engine do): the order of
// the loops here is part of the engine's bit-for-bit agreement with them. Each returns twice the number of
// touching contacts it saw (a pair with a ghost counts once, its owner counts the other half; twice with
// newton on, the only rank that sees it); the pair kernels within a KernelPass, which also says where a pass
// stopped for want of a history slot. Units: forces
// in m g, torques in m g d (ContactLaw.hpp).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>

#include "BodyList.hpp"
#include "CpuDispatch.hpp"
#include "NeighborList.hpp"
#include "State.hpp"
#include "granflow/simulation/ContactLaw.hpp"
#include "granflow/simulation/Walls.hpp"

namespace granflow::simulation::engine {

// Forces and torques of local and ghost slots to zero.
inline void clear_forces(const ParticleView& v) {
  std::fill(v.fx, v.fx + v.n, 0.0), std::fill(v.fy, v.fy + v.n, 0.0), std::fill(v.fz, v.fz + v.n, 0.0);
  std::fill(v.tx, v.tx + v.n, 0.0), std::fill(v.ty, v.ty + v.n, 0.0), std::fill(v.tz, v.tz + v.n, 0.0);
}

// Where a pair kernel's pass begins or stopped: row i at entry e (e == offset[i] for a row's start), with
// the row's partial sums of a full-list pass (which writes a row's force and torque at its end). A pass
// stops only at a contact that starts touching while every slot of the spring pool is handed out
// (ContactSlots), before anything of that entry is written; forces are summed in the same order either way,
// so the host makes room outside the kernel (NeighborList::make_room) and a pass resumed there does the
// same arithmetic in the same order as one that never stopped. `touching2`: twice the touching contacts the
// pass saw (as the kernels count them); row == nlocal when it finished.
struct KernelPass {
  std::size_t touching2 = 0, row = 0;
  std::uint32_t entry = 0;
  double f[3] = {0, 0, 0}, t[3] = {0, 0, 0};  // full list: row `row`'s sums so far
};

// Pairs of the half list, from `from` (KernelPass: its row and entry) on. A partner j >= nlocal is a ghost.
// Newton off: its force is computed here for our particle only (its owner computes the mirrored pair for its
// own), so what is added to ghost slots is never used. Newton on (l.newton): the pair is on this rank's list
// only, and what is added to the ghost's slot is sent back to its owner after the loop
// (Domain::reverse_forces). A pair that starts touching takes the next slot of the pool
// with a zero history; one that stops touching gives its slot up and with it its history (no write for pairs
// apart). Raw pointers, declared non-aliasing, so the compiler keeps them in registers across the history
// stores.
template <class Model>
GRANFLOW_HOT_LOOP KernelPass pair_forces(const Model& model, const ParticleView& v, const PairListView& l,
                                         double dt, bool update_history, const KernelPass& from) {
  constexpr bool kHistory = Model::kHistory;
  constexpr std::size_t W = Model::kHistoryWidth;
  const std::size_t n = v.nlocal;
  const std::size_t ghost2 = l.newton ? 2 : 1;  // a pair with a ghost: all of it here, or our half
  std::size_t touching2 = 0;
  ContactInput in{};
  ContactOutput out{};
  in.hertz_scale = 1.0;
  in.dt = dt;
  in.update_history = update_history;
  double dummy[6] = {0, 0, 0, 0, 0, 0};
  const double* __restrict X = v.x;
  const double* __restrict Y = v.y;
  const double* __restrict Z = v.z;
  const double* __restrict VX = v.vx;
  const double* __restrict VY = v.vy;
  const double* __restrict VZ = v.vz;
  const double* __restrict WX = v.wx;
  const double* __restrict WY = v.wy;
  const double* __restrict WZ = v.wz;
  const double* __restrict R = v.radius;
  const double* __restrict IM = v.inv_mass;
  double* __restrict FX = v.fx;
  double* __restrict FY = v.fy;
  double* __restrict FZ = v.fz;
  double* __restrict TX = v.tx;
  double* __restrict TY = v.ty;
  double* __restrict TZ = v.tz;
  const std::uint32_t* __restrict OFF = l.offset;
  const std::uint32_t* __restrict J = l.j;
  std::uint32_t* __restrict SLOT = l.slot;
  double* __restrict SHEAR = kHistory ? l.shear : nullptr;
  std::uint32_t* __restrict USED = l.used;  // in memory, not a register: read and written at new contacts only
  for (std::size_t i = from.row; i < n; ++i) {
    const double xi = X[i], yi = Y[i], zi = Z[i], ri = R[i], imi = IM[i];
    for (std::uint32_t e = i == from.row ? from.entry : OFF[i]; e < OFF[i + 1]; ++e) {
      const std::uint32_t j = J[e];
      in.del[0] = xi - X[j], in.del[1] = yi - Y[j], in.del[2] = zi - Z[j];
      in.rsq = in.del[0] * in.del[0] + in.del[1] * in.del[1] + in.del[2] * in.del[2];
      in.radsum = ri + R[j];
      if (in.rsq >= in.radsum * in.radsum) {
        SLOT[e] = kNoSlot;  // apart (or the contact just ended: its history ends with it)
        continue;
      }
      std::uint32_t slot = SLOT[e];
      if constexpr (kHistory) {
        if (slot == kNoSlot) {  // a new contact: the next slot, its history starting at zero
          if (*USED == l.capacity) {  // none left: stop here, the host makes room and resumes at this entry
            KernelPass stop;
            stop.touching2 = touching2, stop.row = i, stop.entry = e;
            return stop;
          }
          slot = SLOT[e] = (*USED)++;
          std::fill(SHEAR + W * slot, SHEAR + W * (slot + 1), 0.0);
        }
      } else {
        SLOT[e] = 0;  // touching (no history to index)
      }
      touching2 += j < n ? 2 : ghost2;
      // m_eff = m_i m_j / (m_i + m_j) as 1 / (1/m_i + 1/m_j): a frozen particle has 1/m = 0, so against
      // one m_eff is the moving partner's mass, without a branch (two frozen particles are never listed).
      in.meff = 1.0 / (imi + IM[j]);
      in.vr[0] = VX[i] - VX[j], in.vr[1] = VY[i] - VY[j], in.vr[2] = VZ[i] - VZ[j];
      const double rj = R[j];
      if constexpr (Model::kScale) in.hertz_scale = hertz_scale_pair(ri, rj);
      if constexpr (Model::kReff) in.reff = ri * rj / (ri + rj);
      in.wsum[0] = ri * WX[i] + rj * WX[j];
      in.wsum[1] = ri * WY[i] + rj * WY[j];
      in.wsum[2] = ri * WZ[i] + rj * WZ[j];
      if constexpr (Model::kRolling)
        in.wrel[0] = WX[i] - WX[j], in.wrel[1] = WY[i] - WY[j], in.wrel[2] = WZ[i] - WZ[j];
      model.evaluate(in, kHistory ? &SHEAR[W * std::size_t{slot}] : dummy, out);
      FX[i] += out.force[0], FY[i] += out.force[1], FZ[i] += out.force[2];
      FX[j] -= out.force[0], FY[j] -= out.force[1], FZ[j] -= out.force[2];
      if constexpr (kHistory) {
        // lever arms: r_i and r_j, or shortened by the model's arm_shift (kReff laws)
        const double ai = Model::kReff ? ri - out.arm_shift : ri, aj = Model::kReff ? rj - out.arm_shift : rj;
        TX[i] -= ai * out.tor[0], TY[i] -= ai * out.tor[1], TZ[i] -= ai * out.tor[2];
        TX[j] -= aj * out.tor[0], TY[j] -= aj * out.tor[1], TZ[j] -= aj * out.tor[2];
      }
      if constexpr (Model::kRolling) {  // the rolling torque: equal and opposite (RollingSds.hpp, (R5))
        TX[i] += out.rtor[0], TY[i] += out.rtor[1], TZ[i] += out.rtor[2];
        TX[j] -= out.rtor[0], TY[j] -= out.rtor[1], TZ[j] -= out.rtor[2];
      }
    }
  }
  KernelPass done;
  done.touching2 = touching2, done.row = n;
  return done;
}

// Whether a model evaluates a contact with del given component by component (ContactModel::evaluate_along:
// a plane wall's normal with compile-time zeros) and reads nothing else of del (no rolling model).
template <class Model>
concept EvaluatesAlong =
    !Model::kRolling && requires(const Model& m, const ContactInput& in, double* s, ContactOutput& o) {
  m.evaluate_along(axis_del<0>(1.0), 1.0, in, s, o);
};

// One planar wall along axis A: the pair law with the wall at rest, m_eff = m_i, radsum = r_i (LAMMPS fix
// wall/gran), over the wall's entries of the sparse body list (BodyList.hpp: the moving particles within
// reach, ascending, so each particle's force is summed in the same order as over all particles). A contact
// that ends loses its spring. del = (x_i - x_wall) e_A, the same double for either side (fl(a - b) = -fl(b -
// a)); a model with evaluate_along gets it with the two other components Zero and r = |del| (what
// sqrt(del^2) gives), the others the full vector.
template <int A, class Model>
GRANFLOW_HOT_LOOP std::size_t wall_forces_along(const Model& model, const ParticleView& v,
                                                const PlaneWall& wall, const BodyListView& l, double dt,
                                                bool update_history) {
  constexpr bool kHistory = Model::kHistory;
  constexpr unsigned W = Model::kHistoryWidth;
  std::size_t touching2 = 0;
  ContactInput in{};
  ContactOutput out{};
  in.hertz_scale = 1.0;
  in.dt = dt;
  in.update_history = update_history;
  double dummy[6] = {0, 0, 0, 0, 0, 0};
  const double* __restrict Q = A == 0 ? v.x : A == 1 ? v.y : v.z;
  const double* __restrict VX = v.vx;
  const double* __restrict VY = v.vy;
  const double* __restrict VZ = v.vz;
  const double* __restrict WX = v.wx;
  const double* __restrict WY = v.wy;
  const double* __restrict WZ = v.wz;
  const double* __restrict R = v.radius;
  const double* __restrict IM = v.inv_mass;
  const bool unit = v.unit_density;
  double* __restrict FX = v.fx;
  double* __restrict FY = v.fy;
  double* __restrict FZ = v.fz;
  double* __restrict TX = v.tx;
  double* __restrict TY = v.ty;
  double* __restrict TZ = v.tz;
  const std::uint32_t* __restrict P = l.particle;
  double* __restrict SHEAR = kHistory ? l.shear : nullptr;
  const double at = wall.position;
  const bool above = wall.particles_above;
  for (std::size_t e = 0; e < l.count; ++e) {
    const std::uint32_t i = P[e];
    const double s = Q[i] - at;  // del along A
    const double dist = above ? s : -s;
    double* shear = kHistory ? &SHEAR[W * e] : dummy;
    const double ri = R[i];
    if (dist > ri) {
      if constexpr (kHistory) std::fill(shear, shear + W, 0.0);
      continue;
    }
    touching2 += 2;
    in.rsq = dist * dist;
    in.radsum = ri;
    // m_eff = m_i against a body at rest: State::mass of a particle that is never frozen (BodyList)
    in.meff = unit ? unit_sphere_mass(2.0 * ri) : 1.0 / IM[i];
    if constexpr (Model::kScale) in.hertz_scale = hertz_scale_wall(ri);
    if constexpr (Model::kReff) in.reff = ri;
    in.vr[0] = VX[i], in.vr[1] = VY[i], in.vr[2] = VZ[i];
    in.wsum[0] = ri * WX[i], in.wsum[1] = ri * WY[i], in.wsum[2] = ri * WZ[i];
    if constexpr (Model::kRolling) in.wrel[0] = WX[i], in.wrel[1] = WY[i], in.wrel[2] = WZ[i];
    if constexpr (EvaluatesAlong<Model>) {
      model.evaluate_along(axis_del<A>(s), std::fabs(s), in, shear, out);
    } else {
      in.del[0] = in.del[1] = in.del[2] = 0.0;
      in.del[A] = s;
      model.evaluate(in, shear, out);
    }
    FX[i] += out.force[0], FY[i] += out.force[1], FZ[i] += out.force[2];
    if constexpr (kHistory) {
      // tor = del x F_t / |del| has no part along del: with evaluate_along tor[A] is the constant +0, and t -
      // r_i (+0) = t, the same double, so that component is left out
      constexpr bool kSkip = EvaluatesAlong<Model>;
      if constexpr (A != 0 || !kSkip) TX[i] -= ri * out.tor[0];
      if constexpr (A != 1 || !kSkip) TY[i] -= ri * out.tor[1];
      if constexpr (A != 2 || !kSkip) TZ[i] -= ri * out.tor[2];
    }
    if constexpr (Model::kRolling)  // rolling resistance against the body at rest (fix wall/gran granular)
      TX[i] += out.rtor[0], TY[i] += out.rtor[1], TZ[i] += out.rtor[2];
  }
  return touching2;
}

// One planar wall: the kernel of its axis.
template <class Model>
std::size_t wall_forces(const Model& model, const ParticleView& v, const PlaneWall& wall,
                        const BodyListView& l, double dt, bool update_history) {
  switch (wall.axis) {
    case 0:
      return wall_forces_along<0>(model, v, wall, l, dt, update_history);
    case 1:
      return wall_forces_along<1>(model, v, wall, l, dt, update_history);
    default:
      return wall_forces_along<2>(model, v, wall, l, dt, update_history);
  }
}

// One solid block: contact with the nearest point of the block (faces, edges, corners alike), over the
// block's entries of the sparse body list. The centre is outside the closed block (refused at set-up, a run
// stops when a centre enters: Safeguards.hpp), so the nearest point is a distinct point of its surface and
// the normal is defined.
template <class Model>
GRANFLOW_HOT_LOOP std::size_t block_forces(const Model& model, const ParticleView& v, const Block& blk, const BodyListView& l,
                         double dt, bool update_history) {
  constexpr bool kHistory = Model::kHistory;
  std::size_t touching2 = 0;
  ContactInput in{};
  ContactOutput out{};
  in.hertz_scale = 1.0;
  in.dt = dt;
  in.update_history = update_history;
  double dummy[6] = {0, 0, 0, 0, 0, 0};
  for (std::size_t e = 0; e < l.count; ++e) {
    const std::uint32_t i = l.particle[e];
    const double ri = v.radius[i];
    const double pos[3] = {v.x[i], v.y[i], v.z[i]};
    double d[3];
    for (int a = 0; a < 3; ++a) d[a] = pos[a] - std::clamp(pos[a], blk.lo[a], blk.hi[a]);
    double* shear = kHistory ? &l.shear[Model::kHistoryWidth * e] : dummy;
    const double rsq = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    in.radsum = ri;
    if (rsq > ri * ri) {
      if constexpr (kHistory) std::fill(shear, shear + Model::kHistoryWidth, 0.0);
      continue;
    }
    touching2 += 2;
    in.del[0] = d[0], in.del[1] = d[1], in.del[2] = d[2];
    in.rsq = rsq;
    // m_eff = m_i against a body at rest: State::mass of a particle that is never frozen (BodyList)
    in.meff = v.unit_density ? unit_sphere_mass(2.0 * ri) : 1.0 / v.inv_mass[i];
    if constexpr (Model::kScale) in.hertz_scale = hertz_scale_wall(ri);
    if constexpr (Model::kReff) in.reff = ri;
    in.vr[0] = v.vx[i], in.vr[1] = v.vy[i], in.vr[2] = v.vz[i];
    in.wsum[0] = ri * v.wx[i], in.wsum[1] = ri * v.wy[i], in.wsum[2] = ri * v.wz[i];
    if constexpr (Model::kRolling) in.wrel[0] = v.wx[i], in.wrel[1] = v.wy[i], in.wrel[2] = v.wz[i];
    model.evaluate(in, shear, out);
    v.fx[i] += out.force[0], v.fy[i] += out.force[1], v.fz[i] += out.force[2];
    if constexpr (kHistory)
      v.tx[i] -= ri * out.tor[0], v.ty[i] -= ri * out.tor[1], v.tz[i] -= ri * out.tor[2];
    if constexpr (Model::kRolling)  // rolling resistance against the body at rest (fix wall/gran granular)
      v.tx[i] += out.rtor[0], v.ty[i] += out.rtor[1], v.tz[i] += out.rtor[2];
  }
  return touching2;
}

// Gravity along -x on the local particles: F = -m g (Forces.cpp).
void gravity_forces(const ParticleView& v, double g);

}  // namespace granflow::simulation::engine
