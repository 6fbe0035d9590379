#include "granflow/simulation/Stability.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

namespace granflow::simulation {

LinearContact linear_contact(double kn, double gamma_n, double meff) {
  LinearContact c;
  c.omega0 = std::sqrt(kn / meff);
  const double wd2 = kn / meff - 0.25 * gamma_n * gamma_n;
  if (wd2 <= 0) {
    c.overdamped = true;
    c.contact_time = std::numeric_limits<double>::infinity();
    c.restitution = 0;
    return c;
  }
  c.contact_time = std::numbers::pi / std::sqrt(wd2);
  c.restitution = std::exp(-0.5 * gamma_n * c.contact_time);
  return c;
}

double hertz_max_overlap(double kn, double meff, double v0) {
  return std::pow(1.25 * meff * v0 * v0 / kn, 0.4);
}

double hertz_contact_time(double kn, double meff, double v0) {
  // integral_0^1 (1 - u^(5/2))^(-1/2) du = (2/5) B(2/5, 1/2)
  const double integral = 0.4 * std::tgamma(0.4) * std::tgamma(0.5) / std::tgamma(0.9);
  return 2.0 * hertz_max_overlap(kn, meff, v0) / v0 * integral;
}

TimestepAdvice advise_timestep(const EngineConfig& config, const Particles& particles) {
  TimestepAdvice a;
  double mmin = std::numeric_limits<double>::infinity();
  for (double m : particles.mass) mmin = std::min(mmin, m);
  if (!std::isfinite(mmin)) mmin = std::numbers::pi / 6;  // no particles yet: unit sphere
  // Pair of the two lightest particles: m_eff = m/2 (stiffer than a wall contact, m_eff = m).
  const double meff = 0.5 * mmin;
  const double k =
      config.law == NormalLaw::Hooke ? config.contact.kn : 1.5 * config.contact.kn * std::sqrt(0.05);
  const LinearContact lc = linear_contact(k, config.contact.gamma_n, meff);
  a.omega = lc.omega0;
  a.contact_time = lc.overdamped ? std::numbers::pi / lc.omega0 : lc.contact_time;
  a.omega_dt = a.omega * config.dt;
  a.recommended_dt = a.contact_time / 50;
  a.stable = a.omega_dt < 1.0;
  a.accurate = config.dt <= a.contact_time / 30;
  a.summary = fmt::format(
      "stiffest contact ({}, m_eff = {:.4g} m): t_c = {:.4g} tau, omega dt = {:.3g}; dt = {:.3g} tau is {}; "
      "recommended dt = t_c/50 = {:.3g} tau",
      config.law == NormalLaw::Hooke ? "Hooke" : "Hertz at 5 % overlap", meff, a.contact_time, a.omega_dt,
      config.dt,
      !a.stable     ? "UNSTABLE"
      : !a.accurate ? "stable but inaccurate (> t_c/30)"
                    : "fine",
      a.recommended_dt);
  return a;
}

}  // namespace granflow::simulation
