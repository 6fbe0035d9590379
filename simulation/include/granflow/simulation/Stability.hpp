// Contact time, restitution and timestep stability of the contact laws (docs/architecture.md "The contact law").
//
// Linear spring-dashpot in LAMMPS's convention (damping force m_eff gamma_n v_n), no gravity:
//   m_eff delta'' = -k_n delta - m_eff gamma_n delta'
//   omega_0^2 = k_n / m_eff,  omega_d^2 = omega_0^2 - gamma_n^2 / 4
//   t_c = pi / omega_d,  e = exp(-gamma_n t_c / 2)     (underdamped: gamma_n / 2 < omega_0)
// Overdamped (gamma_n / 2 >= omega_0): the overlap never returns to zero by itself; e = 0, t_c infinite.
// For k_n = 2e5, gamma_n = 50: two unit spheres (m_eff = pi/12) t_c = 0.00360 tau, e = 0.914; sphere on a
// wall (m_eff = pi/6) t_c = 0.00509 tau, e = 0.881.
//
// Hertz (F = k_n sqrt(s delta) delta, s = R_eff / R_ref the convention of ContactLaw.hpp, 1 for unit
// spheres), undamped, impact speed v0: energy conservation, m_eff v0^2 / 2 = (2/5) k_n sqrt(s)
// delta_max^(5/2):
//   delta_max = (5 m_eff v0^2 / (4 k_n sqrt(s)))^(2/5),  t_c = 2 (delta_max / v0) * integral_0^1 du / sqrt(1
//   - u^(5/2)) with the integral = (2/5) B(2/5, 1/2) = 1.4716...  (e.g. Landau & Lifshitz, Elasticity)
// (s = 1: the paper's f = sqrt(delta / d), delta_max = (5 m_eff v0^2 / (4 k_n))^(2/5)).
//
// Velocity Verlet integrates a linear oscillator stably for omega_0 dt < 2 and accurately for dt <~ t_c / 30.
#pragma once

#include <string>

#include "granflow/simulation/Engine.hpp"

namespace granflow::simulation {

struct LinearContact {
  double omega0 = 0;        // 1/tau
  double contact_time = 0;  // tau (infinite when overdamped)
  double restitution = 0;
  bool overdamped = false;
};
LinearContact linear_contact(double kn, double gamma_n, double meff);

double hertz_contact_time(double kn, double meff, double v0, double scale = 1.0);

// The k_n of the run's law in the convention above (Hooke, or Hertz F = k_n sqrt(s delta) delta): contact.kn
// for the paper's laws; for Hertz-Mindlin from material constants (contact/HertzMindlinMaterial.hpp), whose
// elastic force is F = (4/3) E* sqrt(R_eff delta) delta, the pair's equivalent k_n = (4/3) E* sqrt(R_eff / s)
// = (2/3) E* (s = 4 R_eff). Against a wall (s = 2 r_i) the law's own k_n would be (4/3) E* / sqrt(2), so this
// value overestimates wall-impact overlaps by 2^(1/5) (~15 %): a conservative bound for the impact criterion.
double equivalent_kn(const EngineConfig& config);
double hertz_max_overlap(double kn, double meff, double v0, double scale = 1.0);

// Impact criterion: how deep a contact goes. A contact at overlap delta0 >= 0 closing at normal speed u
// reaches, undamped (damping only makes it shallower), by energy conservation
//   Hooke: delta_max = sqrt(delta0^2 + m_eff u^2 / k_n)              (= u sqrt(m_eff / k_n) from first touch)
//   Hertz: delta_max = (delta0^(5/2) + 5 m_eff u^2 / (4 k_n sqrt(s)))^(2/5)
// and a time-stepped contact can overshoot that by up to one step's approach u dt (the force acts only once
// the overlap is there): impact_overlap returns delta_max + u dt, in d. The engine and the start check use it
// from first touch (delta0 = 0): the criterion is about speed, an overlap already there is a static load or
// an allowed initial overlap, whose relaxation makes impacts about as deep as itself (checked as they come).
double impact_overlap(NormalLaw law, double kn, double meff, double u, double scale, double delta0,
                      double dt);

// Limits on impact_overlap, as fractions of the smaller radius of the two bodies (the particle's own radius
// against a wall or block):
// - above kImpactWarnFraction (0.2 r, 10 % of the diameter) the overlap is no longer small: the contact laws
//   (Hertz's theory in particular) assume delta << R, and results start to depend on the contact model. The
//   paper's pour (a fall of ~200 d, 20 d/tau onto the base at k_n = 2e5) reaches 0.07 r: below by a factor
//   of 3, so ordinary pours and settling are not warned about.
// - above kImpactStopFraction (0.5 r) the run stops (the scene is refused at the start): a sphere's centre
//   comes within half a radius of a wall plane, or of the other sphere's surface, and another step's
//   approach or the spread of a real impact lets centres pass through a wall or each other (at k_n = 2e5,
//   dt = 1e-4 a unit sphere reaches the wall plane at ~310 d/tau, two unit spheres pass through each other at
//   +-440 d/tau); silently, in LAMMPS too.
inline constexpr double kImpactWarnFraction = 0.2;
inline constexpr double kImpactStopFraction = 0.5;

// What would keep an impact of speed u (m_eff, Hertz scale s, smaller radius r) below the warning limit: the
// k_n it needs and the timestep that stiffness needs (t_c / 50, at that impact speed for Hertz). One
// sentence.
std::string impact_remedy(const EngineConfig& config, const Particles& particles, double meff, double u,
                          double scale, double radius);

struct ImpactAdvice {
  double overlap = 0;   // impact_overlap of the worst case, d
  double ratio = 0;     // overlap / smaller radius
  bool warn = false;    // ratio > kImpactWarnFraction
  bool refuse = false;  // ratio > kImpactStopFraction
  std::string summary;  // which particle(s), speed, overlap and the remedy (empty when fine)
};

// The impact criterion at the start, from the velocities alone: the two fastest moving particles meeting
// head-on (relative speed the sum of their speeds), and the fastest one straight onto a wall, block or frozen
// particle (m_eff its own mass). An upper bound on the velocities given: speeds gained later (a pour falling)
// are checked by the engine during the run. A particle with a negative id is named "a poured particle".
ImpactAdvice advise_impact(const EngineConfig& config, const Particles& particles);

struct TimestepAdvice {
  double contact_time = 0;  // of the stiffest contact in the scene, tau
  double omega = 0;         // its angular frequency, 1/tau
  double omega_dt = 0;
  double recommended_dt = 0;  // t_c / 50
  bool stable = true;         // omega dt < 1 (half the Verlet limit of 2, as margin)
  bool accurate = true;       // dt <= t_c / 30
  std::string summary;        // one sentence for the log
};

// The stiffest contact of the scene: the two lightest particles (or the lightest on a wall/frozen particle,
// whichever is stiffer). For Hertz the stiffness is taken at an overlap of 5 % of their diameter D, dF/ddelta
// = 1.5 k_n sqrt(s delta) with s = D (two equal spheres: R_eff = D/4) = 1.5 k_n sqrt(0.05) D, beyond which a
// soft-sphere model is no longer meaningful.
TimestepAdvice advise_timestep(const EngineConfig& config, const Particles& particles);

}  // namespace granflow::simulation
