#include "granflow/simulation/Stability.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

#include "granflow/simulation/contact/HertzMindlinMaterial.hpp"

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

double hertz_max_overlap(double kn, double meff, double v0, double scale) {
  return std::pow(1.25 * meff * v0 * v0 / (kn * std::sqrt(scale)), 0.4);
}

double hertz_contact_time(double kn, double meff, double v0, double scale) {
  // integral_0^1 (1 - u^(5/2))^(-1/2) du = (2/5) B(2/5, 1/2)
  const double integral = 0.4 * std::tgamma(0.4) * std::tgamma(0.5) / std::tgamma(0.9);
  return 2.0 * hertz_max_overlap(kn, meff, v0, scale) / v0 * integral;
}

double equivalent_kn(const EngineConfig& config) {
  if (config.law != NormalLaw::HertzMaterial) return config.contact.kn;
  return (2.0 / 3.0) * hertz_effective_modulus(config.material.youngs_modulus, config.material.poisson_ratio);
}

double impact_overlap(NormalLaw law, double kn, double meff, double u, double scale, double delta0,
                      double dt) {
  const double d0 = std::max(delta0, 0.0);
  const double deepest =
      law == NormalLaw::Hooke
          ? std::sqrt(d0 * d0 + meff * u * u / kn)
          : std::pow(std::pow(d0, 2.5) + 1.25 * meff * u * u / (kn * std::sqrt(scale)), 0.4);
  return deepest + u * dt;
}

std::string impact_remedy(const EngineConfig& config, const Particles& particles, double meff, double u,
                          double scale, double radius) {
  // k_n for which delta_max (from first touch, without the step's overshoot) is the warning limit.
  const double target = kImpactWarnFraction * radius;
  const double kn = config.law == NormalLaw::Hooke
                        ? meff * u * u / (target * target)
                        : 1.25 * meff * u * u / (std::sqrt(scale) * std::pow(target, 2.5));
  EngineConfig stiff = config;
  const double kn_now = equivalent_kn(config), kn_needed = std::max(kn, kn_now);
  if (config.law == NormalLaw::HertzMaterial)  // E = 2 (1 - nu^2) E*, E* = 3/2 k_n (equivalent_kn)
    stiff.material.youngs_modulus *= kn_needed / kn_now;
  else
    stiff.contact.kn = kn_needed;
  double dt = advise_timestep(stiff, particles).recommended_dt;
  if (config.law != NormalLaw::Hooke) dt = std::min(dt, hertz_contact_time(kn_needed, meff, u, scale) / 50);
  if (config.law == NormalLaw::HertzMaterial)
    return fmt::format(
        "contact.youngs_modulus >= {:.3g} m g/d^2 keeps it below {:.0f} % of the radius (with timestep <= "
        "{:.3g} tau, t_c/50 at that stiffness); or slow the particles down. A smaller timestep alone does not "
        "make the contact stiffer",
        stiff.material.youngs_modulus, 100 * kImpactWarnFraction, dt);
  return fmt::format(
      "contact.kn >= {:.3g} m g/d keeps it below {:.0f} % of the radius (with timestep <= {:.3g} tau, t_c/50 "
      "at that "
      "stiffness); or slow the particles down. A smaller timestep alone does not make the contact stiffer",
      stiff.contact.kn, 100 * kImpactWarnFraction, dt);
}

ImpactAdvice advise_impact(const EngineConfig& config, const Particles& p) {
  ImpactAdvice a;
  // The two fastest moving particles.
  std::size_t first = p.size(), second = p.size();
  auto speed = [&](std::size_t i) {
    return std::sqrt(p.vx[i] * p.vx[i] + p.vy[i] * p.vy[i] + p.vz[i] * p.vz[i]);
  };
  for (std::size_t i = 0; i < p.size(); ++i) {
    if (p.frozen[i]) continue;
    if (first == p.size() || speed(i) > speed(first)) {
      second = first, first = i;
    } else if (second == p.size() || speed(i) > speed(second)) {
      second = i;
    }
  }
  if (first == p.size() || speed(first) == 0) return a;
  const double kn = equivalent_kn(config), dt = config.dt;
  auto consider = [&](double u, double meff, double scale, double radius, const std::string& what) {
    const double overlap = impact_overlap(config.law, kn, meff, u, scale, 0.0, dt);
    if (overlap / radius <= a.ratio) return;
    a.overlap = overlap, a.ratio = overlap / radius;
    a.warn = a.ratio > kImpactWarnFraction, a.refuse = a.ratio > kImpactStopFraction;
    a.summary = fmt::format(
        "{} would reach an overlap of {:.3g} d = {:.0f} % of the radius {:.3g} d (m_eff = {:.4g} m, k_n = "
        "{:.4g} "
        "m "
        "g/d, impact criterion: warning above {:.0f} %, refused above {:.0f} %, where centres can pass "
        "through a "
        "wall or each other). {}",
        what, overlap, 100 * a.ratio, radius, meff, kn, 100 * kImpactWarnFraction, 100 * kImpactStopFraction,
        impact_remedy(config, p, meff, u, scale, radius));
  };
  // A negative id stands for a particle still to be poured (SceneRun adds one at the pour velocity).
  auto name = [&](std::size_t i) {
    return p.id[i] < 0 ? std::string("a poured particle") : fmt::format("particle id {}", p.id[i]);
  };
  const double u1 = speed(first);
  consider(u1, p.mass[first], hertz_scale_wall(p.radius[first]), p.radius[first],
           fmt::format("{} moves at {:.4g} d/tau: straight onto a wall, block or frozen particle, it",
                       name(first), u1));
  if (second != p.size()) {
    const double u2 = speed(second), m1 = p.mass[first], m2 = p.mass[second];
    consider(u1 + u2, m1 * m2 / (m1 + m2), hertz_scale_pair(p.radius[first], p.radius[second]),
             std::min(p.radius[first], p.radius[second]),
             fmt::format(
                 "{} moves at {:.4g} d/tau and {} at {:.4g} d/tau: meeting head-on (at {:.4g} d/tau), they",
                 name(first), u1, name(second), u2, u1 + u2));
  }
  if (!a.warn) a.summary.clear();
  return a;
}

TimestepAdvice advise_timestep(const EngineConfig& config, const Particles& particles) {
  TimestepAdvice a;
  double mmin = std::numeric_limits<double>::infinity(), rlight = 0.5;
  for (std::size_t i = 0; i < particles.size(); ++i)
    if (particles.mass[i] < mmin) mmin = particles.mass[i], rlight = particles.radius[i];
  if (!std::isfinite(mmin)) mmin = std::numbers::pi / 6, rlight = 0.5;  // no particles yet: unit sphere
  // Pair of the two lightest particles: m_eff = m/2 (stiffer than a wall contact, m_eff = m). Hertz: two
  // equal spheres of diameter D = 2 r have s = R_eff / R_ref = D; at delta = 0.05 D, sqrt(s delta) =
  // sqrt(0.05) D.
  const double meff = 0.5 * mmin;
  const double k = config.law == NormalLaw::Hooke ? config.contact.kn
                                                  : 1.5 * equivalent_kn(config) * std::sqrt(0.05) * 2 * rlight;
  // Hertz-Mindlin's damping eta_n = alpha sqrt(m_eff k) is m_eff gamma with gamma = alpha sqrt(k / m_eff).
  const double gamma = config.law == NormalLaw::HertzMaterial
                           ? hertz_mindlin_pair(config.material).alpha * std::sqrt(k / meff)
                           : config.contact.gamma_n;
  const LinearContact lc = linear_contact(k, gamma, meff);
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
