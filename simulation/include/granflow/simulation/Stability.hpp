// Contact time, restitution and timestep stability of the contact laws (DESIGN.md "Timestep").
//
// Linear spring-dashpot in LAMMPS's convention (damping force m_eff gamma_n v_n), no gravity:
//   m_eff delta'' = -k_n delta - m_eff gamma_n delta'
//   omega_0^2 = k_n / m_eff,  omega_d^2 = omega_0^2 - gamma_n^2 / 4
//   t_c = pi / omega_d,  e = exp(-gamma_n t_c / 2)     (underdamped: gamma_n / 2 < omega_0)
// Overdamped (gamma_n / 2 >= omega_0): the overlap never returns to zero by itself; e = 0, t_c infinite.
// For k_n = 2e5, gamma_n = 50: two unit spheres (m_eff = pi/12) t_c = 0.00360 tau, e = 0.914; sphere on a
// wall (m_eff = pi/6) t_c = 0.00509 tau, e = 0.881.
//
// Hertz (f = sqrt(delta/d), d = 1), undamped, impact speed v0:
//   delta_max = (5 m_eff v0^2 / (4 k_n))^(2/5),  t_c = 2 (delta_max / v0) * integral_0^1 du / sqrt(1 -
//   u^(5/2)) with the integral = (2/5) B(2/5, 1/2) = 1.4716...  (energy conservation; e.g. Landau & Lifshitz,
//   Elasticity)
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

double hertz_contact_time(double kn, double meff, double v0);
double hertz_max_overlap(double kn, double meff, double v0);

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
// whichever is stiffer). For Hertz the stiffness is taken at 5 % overlap, dF/ddelta = 1.5 k_n sqrt(0.05),
// beyond which a soft-sphere model is no longer meaningful.
TimestepAdvice advise_timestep(const EngineConfig& config, const Particles& particles);

}  // namespace granflow::simulation
