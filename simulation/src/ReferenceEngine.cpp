#include "granflow/simulation/ReferenceEngine.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <array>
#include <cmath>

#include "granflow/schema/Error.hpp"

namespace granflow::simulation {

namespace {
// The solid body (wall or block) whose inside holds particle i's centre, or -1 (walls first, then blocks).
int inside_body(const EngineConfig& c, const Particles& p, std::size_t i) {
  for (std::size_t w = 0; w < c.walls.size(); ++w)
    if (behind_wall(c.walls[w], p.x[i], p.y[i], p.z[i])) return static_cast<int>(w);
  for (std::size_t b = 0; b < c.blocks.size(); ++b)
    if (inside_block(c.blocks[b], p.x[i], p.y[i], p.z[i])) return static_cast<int>(c.walls.size() + b);
  return -1;
}
}  // namespace

ReferenceEngine::ReferenceEngine(Particles particles, EngineConfig config)
    : p_(std::move(particles)), c_(std::move(config)) {
  if (c_.rolling.on)  // the fast engine has it (contact/RollingSds.hpp); the reference keeps the paper's set
    throw InputError("reference engine", "contact.rolling", "sds",
                     "none (rolling resistance runs in the fast engine, Engine, only)");
  if (c_.law == NormalLaw::HertzMaterial) {  // the ranges of contact/HertzMindlinMaterial.hpp
    const auto& m = c_.material;
    auto need = [](bool ok, const char* field, double v, const char* allowed) {
      if (!ok) throw InputError("reference engine", field, fmt::format("{}", v), allowed);
    };
    need(std::isfinite(m.youngs_modulus) && m.youngs_modulus > 0, "contact.youngs_modulus", m.youngs_modulus,
         "> 0 (m g / d^2)");
    need(m.poisson_ratio > -1 && m.poisson_ratio <= 0.5, "contact.poisson_ratio", m.poisson_ratio,
         "-1 < nu <= 0.5");
    need(m.restitution > 0 && m.restitution <= 1, "contact.restitution", m.restitution, "0 < e <= 1");
    need(std::isfinite(m.mu) && m.mu >= 0, "contact.mu", m.mu, ">= 0");
    need(std::isfinite(m.tangential_damping) && m.tangential_damping >= 0, "contact.tangential_damping",
         m.tangential_damping, ">= 0");
  }
  for (std::size_t i = 0; i < p_.size(); ++i) {
    if (inside_body(c_, p_, i) >= 0)
      throw InputError("reference engine", fmt::format("particle id {} position", p_.id[i]),
                       fmt::format("({}, {}, {})", p_.x[i], p_.y[i], p_.z[i]),
                       "a centre outside every wall's half-space and every block");
    if (p_.frozen[i]) p_.vx[i] = p_.vy[i] = p_.vz[i] = p_.wx[i] = p_.wy[i] = p_.wz[i] = 0.0;
  }
}

void ReferenceEngine::forces(bool update_history) {
  const std::size_t n = p_.size();
  const bool material = c_.law == NormalLaw::HertzMaterial;
  const bool friction = material ? c_.material.mu > 0 : c_.contact.mu > 0 && c_.contact.kt > 0;
  // the law as the contact table will hold it (contact/HertzMindlinMaterial.hpp)
  const HertzMindlinMaterialModel<true> hm_pair{hertz_mindlin_pair(c_.material)},
      hm_wall{hertz_mindlin_wall(c_.material)};
  const HertzMindlinMaterialModel<false> hm_pair0{hm_pair.c}, hm_wall0{hm_wall.c};
  for (std::size_t i = 0; i < n; ++i) p_.fx[i] = p_.fy[i] = p_.fz[i] = p_.tx[i] = p_.ty[i] = p_.tz[i] = 0.0;
  // `wall`: a wall or block contact (only the Hertz-Mindlin law has other coefficients there).
  auto eval = [&](const ContactInput& in, double* shear, ContactOutput& out, bool wall) {
    if (material)
      friction ? (wall ? hm_wall : hm_pair).evaluate(in, shear, out)
               : (wall ? hm_wall0 : hm_pair0).evaluate(in, shear, out);
    else if (c_.law == NormalLaw::Hooke)
      friction ? evaluate_contact<HookeNormal, true>(c_.contact, in, shear, out)
               : evaluate_contact<HookeNormal, false>(c_.contact, in, shear, out);
    else
      friction ? evaluate_contact<HertzNormal, true>(c_.contact, in, shear, out)
               : evaluate_contact<HertzNormal, false>(c_.contact, in, shear, out);
  };
  // A wall or block contact, given the separation `in.del` (centre minus the body's nearest point) and
  // `in.rsq`: the pair law with the body at rest, m_eff = m_i, radsum = r_i (LAMMPS fix wall/gran).
  auto body_contact = [&](std::size_t i, ContactInput& in, std::array<double, 3>& shear) {
    in.radsum = p_.radius[i];
    in.meff = p_.mass[i];
    in.hertz_scale = hertz_scale_wall(p_.radius[i]);
    in.reff = p_.radius[i];
    in.vr[0] = p_.vx[i], in.vr[1] = p_.vy[i], in.vr[2] = p_.vz[i];
    in.wsum[0] = p_.radius[i] * p_.wx[i], in.wsum[1] = p_.radius[i] * p_.wy[i];
    in.wsum[2] = p_.radius[i] * p_.wz[i];
    in.dt = c_.dt;
    in.update_history = update_history;
    ContactOutput out{};
    eval(in, shear.data(), out, true);
    // the lever arm is r_i against a body for every law (LAMMPS fix wall/gran), out.arm_shift is for pairs
    p_.fx[i] += out.force[0], p_.fy[i] += out.force[1], p_.fz[i] += out.force[2];
    p_.tx[i] -= p_.radius[i] * out.tor[0], p_.ty[i] -= p_.radius[i] * out.tor[1],
        p_.tz[i] -= p_.radius[i] * out.tor[2];
  };
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t j = i + 1; j < n; ++j) {
      if (p_.frozen[i] && p_.frozen[j]) continue;
      const auto key = std::make_pair(p_.id[i], p_.id[j]);
      ContactInput in{};
      in.del[0] = p_.x[i] - p_.x[j], in.del[1] = p_.y[i] - p_.y[j], in.del[2] = p_.z[i] - p_.z[j];
      in.rsq = in.del[0] * in.del[0] + in.del[1] * in.del[1] + in.del[2] * in.del[2];
      in.radsum = p_.radius[i] + p_.radius[j];
      if (in.rsq >= in.radsum * in.radsum) {
        pair_shear_.erase(key);  // the history lives exactly as long as the contact
        continue;
      }
      // m_eff = 1 / (1/m_i + 1/m_j), 1/m = 0 for a frozen particle: the fast engine's arithmetic
      // (engine/State.hpp inv_mass), so that the two agree to round-off; LAMMPS is the independent check.
      const double imi = p_.frozen[i] ? 0.0 : 1.0 / p_.mass[i], imj = p_.frozen[j] ? 0.0 : 1.0 / p_.mass[j];
      in.meff = 1.0 / (imi + imj);
      in.hertz_scale = hertz_scale_pair(p_.radius[i], p_.radius[j]);
      in.reff = p_.radius[i] * p_.radius[j] / in.radsum;
      in.vr[0] = p_.vx[i] - p_.vx[j], in.vr[1] = p_.vy[i] - p_.vy[j], in.vr[2] = p_.vz[i] - p_.vz[j];
      in.wsum[0] = p_.radius[i] * p_.wx[i] + p_.radius[j] * p_.wx[j];
      in.wsum[1] = p_.radius[i] * p_.wy[i] + p_.radius[j] * p_.wy[j];
      in.wsum[2] = p_.radius[i] * p_.wz[i] + p_.radius[j] * p_.wz[j];
      in.dt = c_.dt;
      in.update_history = update_history;
      auto& shear = pair_shear_[key];  // zero-initialised when the contact is new
      ContactOutput out{};
      eval(in, shear.data(), out, false);
      p_.fx[i] += out.force[0], p_.fy[i] += out.force[1], p_.fz[i] += out.force[2];
      p_.fx[j] -= out.force[0], p_.fy[j] -= out.force[1], p_.fz[j] -= out.force[2];
      const double ai = p_.radius[i] - out.arm_shift, aj = p_.radius[j] - out.arm_shift;  // lever arms
      p_.tx[i] -= ai * out.tor[0], p_.ty[i] -= ai * out.tor[1], p_.tz[i] -= ai * out.tor[2];
      p_.tx[j] -= aj * out.tor[0], p_.ty[j] -= aj * out.tor[1], p_.tz[j] -= aj * out.tor[2];
    }
  for (std::size_t w = 0; w < c_.walls.size(); ++w) {
    const PlaneWall& wall = c_.walls[w];
    for (std::size_t i = 0; i < n; ++i) {
      if (p_.frozen[i]) continue;
      const double q = wall.axis == 0 ? p_.x[i] : wall.axis == 1 ? p_.y[i] : p_.z[i];
      const double dist = wall.particles_above ? q - wall.position : wall.position - q;
      const auto key = std::make_pair(w, p_.id[i]);
      if (dist > p_.radius[i]) {
        wall_shear_.erase(key);
        continue;
      }
      ContactInput in{};
      in.del[wall.axis] = wall.particles_above ? dist : -dist;
      in.rsq = dist * dist;
      body_contact(i, in, wall_shear_[key]);
    }
  }
  // Blocks: the contact with the block's nearest point to the centre (the centre is outside: checked every
  // step), histories keyed (walls + block index, particle id).
  for (std::size_t b = 0; b < c_.blocks.size(); ++b) {
    const Block& blk = c_.blocks[b];
    for (std::size_t i = 0; i < n; ++i) {
      if (p_.frozen[i]) continue;
      const double pos[3] = {p_.x[i], p_.y[i], p_.z[i]};
      ContactInput in{};
      for (int a = 0; a < 3; ++a) in.del[a] = pos[a] - std::clamp(pos[a], blk.lo[a], blk.hi[a]);
      in.rsq = in.del[0] * in.del[0] + in.del[1] * in.del[1] + in.del[2] * in.del[2];
      const auto key = std::make_pair(c_.walls.size() + b, p_.id[i]);
      if (in.rsq > p_.radius[i] * p_.radius[i]) {
        wall_shear_.erase(key);
        continue;
      }
      body_contact(i, in, wall_shear_[key]);
    }
  }
  for (std::size_t i = 0; i < n; ++i) p_.fx[i] -= p_.mass[i] * c_.gravity;
}

void ReferenceEngine::run(std::int64_t n) {
  if (!set_up_) {
    forces(false);
    set_up_ = true;
  }
  const double dt = c_.dt;
  // dt/2 / m and dt/2 / (2/5 m r^2) as the fast engine forms them (engine/Integrator.cpp)
  auto kick = [&](std::size_t i) { return 0.5 * dt * (1.0 / p_.mass[i]); };
  for (std::int64_t s = 0; s < n; ++s) {
    for (std::size_t i = 0; i < p_.size(); ++i) {
      if (p_.frozen[i]) {
        p_.vx[i] = p_.vy[i] = p_.vz[i] = p_.wx[i] = p_.wy[i] = p_.wz[i] = 0.0;
        continue;
      }
      const double a = kick(i), b = 2.5 * a / (p_.radius[i] * p_.radius[i]);
      p_.vx[i] += a * p_.fx[i], p_.vy[i] += a * p_.fy[i], p_.vz[i] += a * p_.fz[i];
      p_.x[i] += dt * p_.vx[i], p_.y[i] += dt * p_.vy[i], p_.z[i] += dt * p_.vz[i];
      p_.wx[i] += b * p_.tx[i], p_.wy[i] += b * p_.ty[i], p_.wz[i] += b * p_.tz[i];
      if (inside_body(c_, p_, i) >= 0)
        throw RuntimeFailure(fmt::format(
            "reference engine: step {}: particle id {} crossed into a wall or block", steps_ + 1, p_.id[i]));
    }
    forces(true);
    for (std::size_t i = 0; i < p_.size(); ++i) {
      if (p_.frozen[i]) continue;
      const double a = kick(i), b = 2.5 * a / (p_.radius[i] * p_.radius[i]);
      p_.vx[i] += a * p_.fx[i], p_.vy[i] += a * p_.fy[i], p_.vz[i] += a * p_.fz[i];
      p_.wx[i] += b * p_.tx[i], p_.wy[i] += b * p_.ty[i], p_.wz[i] += b * p_.tz[i];
    }
    if (c_.restriction) {  // the enforced velocity inside the restriction region (open box), as Engine
      const auto& r = *c_.restriction;
      for (std::size_t i = 0; i < p_.size(); ++i)
        if (!p_.frozen[i] && p_.x[i] > r[0][0] && p_.x[i] < r[0][1] && p_.y[i] > r[1][0] &&
            p_.y[i] < r[1][1] && p_.z[i] > r[2][0] && p_.z[i] < r[2][1])
          p_.vx[i] = c_.restriction_velocity[0], p_.vy[i] = c_.restriction_velocity[1],
          p_.vz[i] = c_.restriction_velocity[2];
    }
    ++steps_;
  }
}

}  // namespace granflow::simulation
