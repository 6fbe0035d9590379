#include "granflow/simulation/Scene.hpp"

#include <yaml-cpp/yaml.h>

#include <unistd.h>

#include <fmt/format.h>
#include <algorithm>
#include <array>
#include <cmath>
#include <fstream>
#include <random>
#include <set>
#include <sstream>

#include "granflow/schema/Error.hpp"
#include "granflow/schema/TrajectoryReader.hpp"
#include "granflow/schema/YamlMap.hpp"
#include "granflow/simulation/Packing.hpp"

namespace granflow::simulation {

namespace {

using Map = schema::YamlMap;

void check(bool ok, Map& m, const char* key, double value, const char* allowed) {
  if (!ok)
    m.fail(m.full(key), m.node()[key].IsDefined() ? m.node()[key] : m.node(), fmt::format("{}", value),
           allowed);
}

const std::string kCoordinates = fmt::format("within +-{:g} d", kMaxCoordinate);

bool coordinate(double v) {
  return std::abs(v) <= kMaxCoordinate;
}  // false for NaN

// A coordinate (a plane's position, an axis): finite and within +-kMaxCoordinate.
double read_coordinate(Map& m, const char* key, const char* what) {
  const std::string allowed = fmt::format("{}: a number {}", what, kCoordinates);
  const double v = m.required<double>(key, allowed.c_str());
  check(coordinate(v), m, key, v, allowed.c_str());
  return v;
}

// [low, high] in d with low < high, both finite and within +-kMaxCoordinate.
std::array<double, 2> read_range(Map& m, const char* key, const std::string& what) {
  const std::string allowed = fmt::format("{}: [low, high] in d, low < high, {}", what, kCoordinates);
  const auto v = m.numbers(key, 2, allowed.c_str());
  if (!coordinate(v[0]) || !coordinate(v[1]))
    m.fail(m.full(key), m.node()[key], fmt::format("[{}, {}] is out of range", v[0], v[1]), allowed);
  if (!(v[0] < v[1]))
    m.fail(m.full(key), m.node()[key], fmt::format("[{}, {}] is inverted or empty (low >= high)", v[0], v[1]),
           allowed);
  return {v[0], v[1]};
}

Box read_box(Map m, const std::string& file) {
  Box b;
  const char* names[3] = {"x", "y", "z"};
  for (int a = 0; a < 3; ++a) {
    const auto v = read_range(m, names[a], std::string(names[a]) + " range");
    b.lo[static_cast<std::size_t>(a)] = v[0], b.hi[static_cast<std::size_t>(a)] = v[1];
  }
  m.finish();
  (void)file;
  return b;
}

// [x, y, z]: three finite numbers (a velocity, an angular velocity; `bound` also bounds their size).
std::array<double, 3> read_vector(Map& m, const char* key, const char* what, double bound,
                                  const std::vector<double>* fallback = nullptr) {
  const std::string allowed = fmt::format("{}: [x, y, z], 3 finite numbers within +-{:g}", what, bound);
  const auto v = m.numbers(key, 3, allowed.c_str(), fallback);
  for (double c : v)
    if (!(std::abs(c) <= bound))
      m.fail(m.full(key), m.node()[key], fmt::format("[{}, {}, {}] is out of range", v[0], v[1], v[2]),
             allowed);
  return {v[0], v[1], v[2]};
}

double physical_memory() {  // bytes; 0 where the system does not say
  const long pages = sysconf(_SC_PHYS_PAGES), page = sysconf(_SC_PAGE_SIZE);
  return pages > 0 && page > 0 ? static_cast<double>(pages) * static_cast<double>(page) : 0;
}

std::string gigabytes(double bytes) {
  return fmt::format("{:.3g} GB", bytes / 1e9);
}

// Refuses a particle count above particle_limit() before anything is allocated: says how many particles, how
// much memory they would need and the limit.
void check_count(Map& m, const char* key, const YAML::Node& at, double count, const std::string& what) {
  const double limit = particle_limit();
  if (count <= limit) return;
  m.fail(m.full(key), at,
         fmt::format("{} {:.4g} particles, which would need {} ({:g} bytes each)", what, count,
                     gigabytes(count * kBytesPerParticle), kBytesPerParticle),
         fmt::format("at most {:.4g} particles: the smaller of {:g} and what this machine's memory ({}) "
                     "holds at {:g} bytes per particle (Engine::memory_bytes)",
                     limit, kMaxParticles, gigabytes(physical_memory()), kBytesPerParticle));
}

// `diameter: 1.0` or `diameter: {uniform: [min, max]}` (default 1 d) under `m`.
const std::string kDiameters = fmt::format("{:g} to {:g} d", kMinDiameter, kMaxDiameter);

bool diameter_ok(double d) {
  return d >= kMinDiameter && d <= kMaxDiameter;
}  // false for NaN

void read_diameters(Map& m, const std::string& file, double& dmin, double& dmax) {
  dmin = dmax = 1.0;
  YAML::Node dn = m.get("diameter");
  if (!dn.IsDefined() || dn.IsNull()) return;
  const std::string allowed = "a diameter in d or {uniform: [min, max]}, " + kDiameters;
  if (dn.IsScalar()) {
    dmin = dmax = m.optional<double>("diameter", 1.0, allowed.c_str());
    check(diameter_ok(dmin), m, "diameter", dmin, allowed.c_str());
  } else {
    Map dm(dn, m.full("diameter"), file);
    const std::string range = "[min, max] with min <= max, " + kDiameters;
    auto v = dm.numbers("uniform", 2, range.c_str());
    if (!diameter_ok(v[0]) || !diameter_ok(v[1]) || !(v[0] <= v[1]))
      dm.fail(dm.full("uniform"), dn["uniform"], fmt::format("[{}, {}]", v[0], v[1]), range);
    dmin = v[0], dmax = v[1];
    dm.finish();
  }
}

int axis_index(Map& m, const char* key) {
  const auto s = m.required<std::string>(key, "x, y or z");
  if (s == "x") return 0;
  if (s == "y") return 1;
  if (s == "z") return 2;
  m.fail(m.full(key), m.node()[key], "'" + s + "'", "x, y or z");
}

// The last frame of a trajectory file as the initial state (a scene that starts from another run's end).
Particles particles_from_trajectory(const std::string& path, const std::string& scene_file) {
  schema::TrajectoryReader r(path);
  const auto& m = r.metadata();
  if (m.axes != schema::Axes::XYZ || !m.fields.velocity || !m.fields.angular_velocity || !m.fields.diameter)
    throw InputError(scene_file, "particles.from",
                     path + " lacks x, y, z positions, velocity, angular_velocity or diameter",
                     "a simulation output written with fields [velocity, angular_velocity, diameter]");
  if (r.frame_count() == 0)
    throw InputError(scene_file, "particles.from", path + " has no frames", "a file with frames");
  schema::Frame f = r.read_frame(r.frame_count() - 1);
  Particles p;
  for (std::size_t i = 0; i < f.size(); ++i) {
    if (m.fields.flags && (f.flags[i] & schema::kRemoved)) continue;
    p.add(f.id[i], f.position[3 * i], f.position[3 * i + 1], f.position[3 * i + 2], f.diameter[i]);
    const std::size_t k = p.size() - 1;
    p.vx[k] = f.velocity[3 * i], p.vy[k] = f.velocity[3 * i + 1], p.vz[k] = f.velocity[3 * i + 2];
    p.wx[k] = f.angular_velocity[3 * i], p.wy[k] = f.angular_velocity[3 * i + 1],
    p.wz[k] = f.angular_velocity[3 * i + 2];
    p.frozen[k] = m.fields.flags && (f.flags[i] & schema::kFrozen) ? 1 : 0;
  }
  return p;
}

}  // namespace

Scene parse_scene(const std::string& text, const std::string& file) {
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::ParserException& e) {
    throw InputError(file, fmt::format("line {}", e.mark.line + 1), "is not valid YAML: " + e.msg,
                     "a YAML scene");
  }
  if (!root.IsDefined() || root.IsNull())
    throw InputError(file, "(file)", "is empty", "a YAML scene (scenes/README.md)");
  Scene s;
  s.path = file;
  s.text = text;
  Map top(root, "", file);
  s.name = top.required<std::string>("scene", "a name for the scene");
  s.seed = top.optional<std::uint64_t>("seed", 1, "an integer >= 0");
  if (top.has("units")) {
    Map u = top.child("units");
    s.d_metres = u.required<double>("d_metres", "the particle diameter in metres");
    check(s.d_metres > 0 && std::isfinite(s.d_metres), u, "d_metres", s.d_metres, "> 0 (m)");
    u.finish();
  } else {
    top.get("units");
  }
  auto& e = s.engine;
  e.gravity = top.optional<double>("gravity", 1.0, "g along -x (1 = full gravity, 0 = none)");
  check(std::isfinite(e.gravity), top, "gravity", e.gravity, "a finite number (g)");
  e.dt = top.required<double>("timestep", "the timestep in tau (the paper: 1e-4)");
  check(e.dt > 0 && std::isfinite(e.dt), top, "timestep", e.dt, "> 0 (tau)");
  const bool has_steps = top.has("steps"), has_duration = top.has("duration");
  if (has_steps && has_duration)
    top.fail("duration", top.node()["duration"], "and steps both given",
             "one of steps (count) or duration (tau)");
  if (!has_steps && !has_duration) top.missing("steps", "one of steps (count) or duration (tau)");
  const std::string steps_allowed = fmt::format("a whole number of steps, 0 to {:g}", double(kMaxSteps));
  if (has_steps) {
    s.steps = top.required<std::int64_t>("steps", steps_allowed.c_str());
    check(s.steps >= 0 && s.steps <= kMaxSteps, top, "steps", static_cast<double>(s.steps),
          steps_allowed.c_str());
    top.get("duration");
  } else {
    const std::string allowed = fmt::format(
        "simulated time in tau, 0 or at least half a timestep, at most {:g} timesteps", double(kMaxSteps));
    const double dur = top.required<double>("duration", allowed.c_str());
    check(dur >= 0 && std::isfinite(dur), top, "duration", dur, allowed.c_str());
    const double n = std::round(dur / e.dt);  // in double: a huge ratio must not overflow the cast
    if (!(n <= static_cast<double>(kMaxSteps)) || (dur > 0 && n < 1))
      top.fail("duration", top.node()["duration"],
               fmt::format("{} tau at timestep {} tau is {:.4g} steps", dur, e.dt, dur / e.dt), allowed);
    s.steps = static_cast<std::int64_t>(n);
    top.get("steps");
  }

  {  // contact law
    Map c = top.child("contact",
                      "contact: {law: hooke or hertz, kn, mu; optional kt, gamma_n, gamma_t} or {law: "
                      "hertz_material, youngs_modulus, poisson_ratio, restitution, mu; optional "
                      "tangential_damping, rolling}");
    const auto law = c.required<std::string>("law", "hooke, hertz or hertz_material");
    if (law == "hooke")
      e.law = NormalLaw::Hooke;
    else if (law == "hertz")
      e.law = NormalLaw::Hertz;
    else if (law == "hertz_material")
      e.law = NormalLaw::HertzMaterial;
    else
      c.fail(c.full("law"), c.node()["law"], "'" + law + "'", "hooke, hertz or hertz_material");
    // The other law's keys: refused by name (not as unknown keys) so that the message says which law they
    // belong to.
    const bool material = e.law == NormalLaw::HertzMaterial;
    static constexpr std::array<const char*, 4> kStiffnessKeys{"kn", "kt", "gamma_n", "gamma_t"};
    static constexpr std::array<const char*, 4> kMaterialKeys{"youngs_modulus", "poisson_ratio",
                                                              "restitution", "tangential_damping"};
    for (const char* k : material ? kStiffnessKeys : kMaterialKeys)
      if (c.has(k))
        c.fail(c.full(k), c.node()[k],
               material ? "is a key of law hooke and hertz" : "is a key of law hertz_material",
               material ? "with law hertz_material: youngs_modulus, poisson_ratio, restitution, mu, "
                          "tangential_damping, rolling"
                        : "with law " + law + ": kn, mu, kt, gamma_n, gamma_t");
    // Rolling resistance (contact/RollingSds.hpp; LAMMPS pair granular ... rolling sds k_roll gamma_roll
    // mu_roll), with law hertz_material only: {model: none} or {model: sds, k_roll, gamma_roll, mu_roll}.
    if (c.has("rolling")) {
      if (!material)
        c.fail(c.full("rolling"), c.node()["rolling"], "is a key of law hertz_material",
               "no rolling with law " + law + " (rolling resistance needs law hertz_material)");
      Map r = c.child("rolling", "rolling: {model: sds, k_roll, gamma_roll, mu_roll} or {model: none}");
      const auto model = r.required<std::string>("model", "none or sds");
      auto& k = e.rolling;
      if (model == "sds") {
        k.on = true;
        k.k_roll = r.required<double>("k_roll", "rolling stiffness in m g / d, > 0");
        check(k.k_roll > 0 && std::isfinite(k.k_roll), r, "k_roll", k.k_roll, "> 0 (m g / d)");
        k.gamma_roll = r.required<double>("gamma_roll", "rolling damping in m / tau, >= 0");
        check(k.gamma_roll >= 0 && std::isfinite(k.gamma_roll), r, "gamma_roll", k.gamma_roll,
              ">= 0 (m / tau)");
        k.mu_roll = r.required<double>("mu_roll", "rolling friction coefficient, >= 0");
        check(k.mu_roll >= 0 && std::isfinite(k.mu_roll), r, "mu_roll", k.mu_roll, ">= 0");
      } else if (model != "none") {
        r.fail(r.full("model"), r.node()["model"], "'" + model + "'", "none or sds");
      }
      r.finish();
    }
    if (material) {
      // Hertz-Mindlin from material constants (contact/HertzMindlinMaterial.hpp; LAMMPS pair granular
      // hertz/material E e nu damping tsuji tangential mindlin NULL x_gt mu). Moduli in m g / d^2 = rho g d:
      // E [Pa] / (rho_p g d); glass beads of 3 mm: 9.5e8.
      auto& m = e.material;
      m.youngs_modulus =
          c.required<double>("youngs_modulus", "Young's modulus in m g / d^2 (E [Pa] / (rho_p g d)), > 0");
      check(m.youngs_modulus > 0 && std::isfinite(m.youngs_modulus), c, "youngs_modulus", m.youngs_modulus,
            "> 0 (m g / d^2)");
      m.poisson_ratio = c.required<double>("poisson_ratio", "Poisson ratio nu, -1 < nu <= 0.5 (glass: 0.22)");
      check(m.poisson_ratio > -1 && m.poisson_ratio <= 0.5, c, "poisson_ratio", m.poisson_ratio,
            "-1 < nu <= 0.5");
      m.restitution = c.required<double>("restitution", "normal coefficient of restitution e, 0 < e <= 1");
      check(m.restitution > 0 && m.restitution <= 1, c, "restitution", m.restitution, "0 < e <= 1");
      m.mu = c.required<double>("mu", "Coulomb friction coefficient >= 0");
      check(m.mu >= 0 && std::isfinite(m.mu), c, "mu", m.mu, ">= 0");
      m.tangential_damping = c.optional<double>(
          "tangential_damping", 1.0, "tangential over normal damping, >= 0 (default 1, LAMMPS's x_gamma,t)");
      check(m.tangential_damping >= 0 && std::isfinite(m.tangential_damping), c, "tangential_damping",
            m.tangential_damping, ">= 0");
      c.finish();
    } else {
      auto& k = e.contact;
      k.kn = c.required<double>("kn", "normal stiffness in m g / d (the paper: 2e5; model D 2e6)");
      check(k.kn > 0 && std::isfinite(k.kn), c, "kn", k.kn, "> 0 (m g / d)");
      k.kt = c.optional<double>("kt", 2.0 / 7.0 * k.kn, "tangential stiffness in m g / d (default 2/7 kn)");
      check(k.kt >= 0 && std::isfinite(k.kt), c, "kt", k.kt, ">= 0 (m g / d)");
      k.gamma_n = c.optional<double>("gamma_n", 50.0, "normal damping in 1/tau (default 50)");
      check(k.gamma_n >= 0 && std::isfinite(k.gamma_n), c, "gamma_n", k.gamma_n, ">= 0 (1/tau)");
      k.gamma_t = c.optional<double>("gamma_t", e.law == NormalLaw::Hertz ? k.gamma_n : 0.0,
                                     "tangential damping in 1/tau (default 0 for hooke, gamma_n for hertz)");
      check(k.gamma_t >= 0 && std::isfinite(k.gamma_t), c, "gamma_t", k.gamma_t, ">= 0 (1/tau)");
      k.mu = c.required<double>("mu", "Coulomb friction coefficient >= 0 (the paper: 0.2, 0.3, 0.4)");
      check(k.mu >= 0 && std::isfinite(k.mu), c, "mu", k.mu, ">= 0");
      c.finish();
    }
  }

  std::string source_key = "particles";  // where the initial particles come from (for the refusal of none)
  if (!top.has("particles") && top.has("pour")) {  // an empty container filled by pouring
    top.get("particles");
  } else {  // particles
    Map p =
        top.child("particles",
                  "a mapping with one of lattice, list, random or from (scenes/README.md); or no particles "
                  "and a pour block that fills an empty container");
    const int sources =
        int(p.has("lattice")) + int(p.has("list")) + int(p.has("random")) + int(p.has("from"));
    if (sources != 1)
      p.fail("particles", p.node(), sources ? "has more than one source" : "has no source",
             "exactly one of lattice, list, random or from");
    for (const char* k : {"lattice", "list", "random", "from"})
      if (p.has(k)) source_key = p.full(k);
    if (p.has("rotate_about_x") && !p.has("from"))
      p.fail(p.full("rotate_about_x"), p.node()["rotate_about_x"], "is given without particles.from",
             "rotate_about_x only with from: the packing of another run turned about an axis along x");
    const bool lattice = p.has("lattice");
    // Initial overlaps above 10 % of the smaller diameter are refused unless the scene asks for a relaxation.
    e.allow_overlap = p.optional<bool>("allow_overlap", false,
                                       "true or false (start from overlaps deeper than 10 % of a diameter)");
    if (p.has("random")) {
      Map r = p.child("random");
      Box region = read_box(r.child("region"), file);
      const auto count = r.required<std::int64_t>("count", "number of spheres (> 0)");
      check(count > 0, r, "count", static_cast<double>(count), "> 0");
      check_count(r, "count", r.node()["count"], static_cast<double>(count), "asks for");
      double dmin = 1, dmax = 1;
      read_diameters(r, file, dmin, dmax);
      r.finish();
      const double capacity = random_capacity(region, dmax);
      if (static_cast<double>(count) > capacity)
        r.fail(r.full("count"), r.node()["count"],
               fmt::format("{} spheres of up to {} d do not fit the region", count, dmax),
               fmt::format("at most {:.0f} here (random insertion up to a packing fraction of {}): fewer "
                           "spheres or a larger region",
                           capacity, kRandomInsertionFraction));
      try {
        s.particles = random_packing(region, static_cast<std::size_t>(count), dmin, dmax, s.seed);
      } catch (const InputError& ex) {  // jammed before the last sphere: name the scene's key
        r.fail(r.full("count"), r.node()["count"], ex.value(), ex.allowed());
      }
      p.get("lattice"), p.get("list"), p.get("from");
    } else if (p.has("from")) {
      const auto src =
          p.required<std::string>("from", "a trajectory file (.h5) whose last frame is the start");
      s.particles = particles_from_trajectory(src, file);
      if (p.has("rotate_about_x")) {
        // The paper's second drainage packing (Sec. V C): the settled packing turned by 180 degrees about
        // the line (y, z) = (y_c, z_c) parallel to x (gravity's axis), so that other particles end up in the
        // rough wall. A proper rotation: (x, y, z) -> (x, 2 y_c - y, 2 z_c - z), and velocities and angular
        // velocities (an axial vector transforms like a vector under rotations) -> (a_x, -a_y, -a_z).
        Map r = p.child("rotate_about_x");
        const double yc =
            read_coordinate(r, "y", "the axis' y (d): the middle of the box, e.g. 7 for 0 < y < 14");
        const double zc = read_coordinate(r, "z", "the axis' z (d): the middle of the box");
        r.finish();
        auto& q = s.particles;
        for (std::size_t i = 0; i < q.size(); ++i) {
          q.y[i] = 2 * yc - q.y[i], q.z[i] = 2 * zc - q.z[i];
          q.vy[i] = -q.vy[i], q.vz[i] = -q.vz[i], q.wy[i] = -q.wy[i], q.wz[i] = -q.wz[i];
        }
      }
      p.get("lattice"), p.get("list"), p.get("random");
    } else if (lattice) {
      Map l = p.child("lattice");
      Box region = read_box(l.child("region"), file);
      const double spacing = l.required<double>("spacing", "lattice spacing in d (>= the largest diameter)");
      double dmin = 1, dmax = 1;
      read_diameters(l, file, dmin, dmax);
      check(spacing >= dmax && std::isfinite(spacing), l, "spacing", spacing,
            ">= the largest diameter (no initial overlaps)");
      const double vrms = l.optional<double>("velocity_rms", 0.0, "random velocity per component, d/tau");
      check(vrms >= 0 && std::isfinite(vrms), l, "velocity_rms", vrms, ">= 0 (d/tau)");
      const double jitter = l.optional<double>("jitter", 0.0, "random displacement of lattice sites, d");
      check(jitter >= 0 && 2 * jitter <= spacing - dmax + 1e-12, l, "jitter", jitter,
            ">= 0 and at most (spacing - largest diameter) / 2");
      l.finish();
      const double o = 0.5 * dmax + jitter;
      double sites = 1;  // counted before any is allocated (the loops below find the same number)
      for (std::size_t a = 0; a < 3; ++a) {
        const double room = region.hi[a] - region.lo[a] - 2 * o + 1e-12;
        sites *= room >= 0 ? std::floor(room / spacing) + 1 : 0;
      }
      check_count(l, "region", l.node()["region"], sites, "fills the lattice with");
      std::mt19937_64 rng(s.seed);
      std::uniform_real_distribution<double> u(-1, 1), du(dmin, dmax);
      std::normal_distribution<double> g(0, vrms > 0 ? vrms : 1);
      std::int64_t id = 1;
      for (double x = region.lo[0] + o; x <= region.hi[0] - o + 1e-12; x += spacing)
        for (double y = region.lo[1] + o; y <= region.hi[1] - o + 1e-12; y += spacing)
          for (double z = region.lo[2] + o; z <= region.hi[2] - o + 1e-12; z += spacing) {
            const double jx = jitter * u(rng), jy = jitter * u(rng), jz = jitter * u(rng);
            const double dia = dmin == dmax ? dmin : du(rng);
            s.particles.add(id++, x + jx, y + jy, z + jz, dia);
            const std::size_t i = s.particles.size() - 1;
            if (vrms > 0) s.particles.vx[i] = g(rng), s.particles.vy[i] = g(rng), s.particles.vz[i] = g(rng);
          }
      if (s.particles.size() == 0)
        l.fail(l.full("region"), l.node(), "holds no lattice site", "a region larger than one spacing");
      p.get("list"), p.get("random"), p.get("from");
    } else {
      YAML::Node items = p.get("list");
      if (!items.IsSequence()) p.fail(p.full("list"), items, "is not a list", "a list of particles");
      std::set<std::int64_t> ids;
      for (std::size_t k = 0; k < items.size(); ++k) {
        Map it(items[k], fmt::format("particles.list[{}]", k), file);
        const auto id = it.required<std::int64_t>("id", "an integer id, unique");
        if (!ids.insert(id).second) it.fail(it.full("id"), items[k]["id"], std::to_string(id), "unique ids");
        const std::vector<double> zero{0, 0, 0};
        const auto pos = read_vector(it, "position", "the centre, d", kMaxCoordinate);
        const auto vel = read_vector(it, "velocity", "d/tau", kMaxCoordinate, &zero);
        const auto om = read_vector(it, "angular_velocity", "rad/tau", kMaxCoordinate, &zero);
        const std::string dia_allowed = "diameter in d, " + kDiameters;
        const double dia = it.optional<double>("diameter", 1.0, dia_allowed.c_str());
        check(diameter_ok(dia), it, "diameter", dia, dia_allowed.c_str());
        const bool frozen = it.optional<bool>("frozen", false, "true or false");
        it.finish();
        s.particles.add(id, pos[0], pos[1], pos[2], dia);
        const std::size_t i = s.particles.size() - 1;
        s.particles.vx[i] = vel[0], s.particles.vy[i] = vel[1], s.particles.vz[i] = vel[2];
        s.particles.wx[i] = om[0], s.particles.wy[i] = om[1], s.particles.wz[i] = om[2];
        s.particles.frozen[i] = frozen ? 1 : 0;
        if (frozen)  // held fixed: no velocity or spin, whatever the list says (as the freeze region)
          s.particles.vx[i] = s.particles.vy[i] = s.particles.vz[i] = s.particles.wx[i] = s.particles.wy[i] =
              s.particles.wz[i] = 0;
      }
      p.get("lattice"), p.get("random"), p.get("from");
    }
    p.finish();
  }

  if (top.has("freeze")) {  // the rough wall: particles in the region are held fixed from the start
    Map f = top.child("freeze");
    Box region = read_box(f.child("region"), file);
    f.finish();
    for (std::size_t i = 0; i < s.particles.size(); ++i)
      if (region.contains(s.particles.x[i], s.particles.y[i], s.particles.z[i])) {
        s.particles.frozen[i] = 1;
        s.particles.vx[i] = s.particles.vy[i] = s.particles.vz[i] = 0;
        s.particles.wx[i] = s.particles.wy[i] = s.particles.wz[i] = 0;
      }
  } else {
    top.get("freeze");
  }
  if (top.has("pour")) {
    Map pm = top.child("pour");
    PourSpec ps;
    ps.region = read_box(pm.child("region"), file);
    ps.rate = pm.required<double>("rate", "particles per tau (> 0; the paper: 201)");
    check(ps.rate > 0 && std::isfinite(ps.rate), pm, "rate", ps.rate, "> 0 per tau");
    ps.count = pm.required<std::int64_t>("count", "total number of particles to pour (> 0)");
    check(ps.count > 0, pm, "count", static_cast<double>(ps.count), "> 0");
    check_count(pm, "count", pm.node()["count"],
                static_cast<double>(s.particles.size()) + static_cast<double>(ps.count),
                s.particles.size() ? "with the initial particles pours up to" : "pours");
    read_diameters(pm, file, ps.dmin, ps.dmax);
    const std::vector<double> zero{0, 0, 0};
    ps.velocity = read_vector(pm, "velocity", "the initial velocity, d/tau", kMaxCoordinate, &zero);
    const std::string interval_allowed = fmt::format(
        "tau between insertion batches (default 0.1), > 0 and at most {:g} timesteps", double(kMaxSteps));
    ps.interval = pm.optional<double>("interval", 0.1, interval_allowed.c_str());
    check(ps.interval > 0 && ps.interval / e.dt <= static_cast<double>(kMaxSteps), pm, "interval",
          ps.interval, interval_allowed.c_str());
    pm.finish();
    // Every batch must fit the region (random insertion up to kRandomInsertionFraction), and the pour must
    // insert a particle before the run ends: the region is checked by axis, then the batch, then the end.
    const char* names[3] = {"x", "y", "z"};
    const YAML::Node region_node = pm.node()["region"];
    for (std::size_t a = 0; a < 3; ++a)
      if (!(ps.region.hi[a] - ps.region.lo[a] > ps.dmax))
        pm.fail(
            pm.full("region"), region_node,
            fmt::format("{} range [{}, {}] is not wider than the largest diameter, {} d: no particle fits",
                        names[a], ps.region.lo[a], ps.region.hi[a], ps.dmax),
            "a region wider than the largest diameter along x, y and z");
    const double capacity = random_capacity(ps.region, ps.dmax);
    const double every = std::max(1.0, std::round(ps.interval / e.dt));  // steps between batches
    const double batch = ps.rate * every * e.dt;
    if (batch > capacity)
      pm.fail(pm.full("rate"), pm.node()["rate"],
              fmt::format("{} per tau asks for {:.4g} particles in each batch (every {} tau)", ps.rate, batch,
                          every * e.dt),
              fmt::format("rate x interval at most {:.0f}, what the pour region holds at a packing fraction "
                          "of {} (random insertion): a lower rate, a shorter interval or a larger region",
                          capacity, kRandomInsertionFraction));
    if (pour_target(ps, s.steps, e.dt) < 1)
      pm.fail(pm.full("rate"), pm.node()["rate"],
              fmt::format("{} per tau in batches every {} tau inserts no particle in the run's {:.6g} tau "
                          "(the first would be inserted at {:.6g} tau)",
                          ps.rate, every * e.dt, static_cast<double>(s.steps) * e.dt,
                          std::ceil((1 - 1e-9) / batch) * every * e.dt),
              "a rate, interval and duration that insert at least one particle before the run ends");
    s.pour = ps;
  } else {
    top.get("pour");
  }
  if (s.particles.size() == 0 && !s.pour) {  // a run that can never hold a particle
    const bool from = source_key == "particles.from";
    throw InputError(
        file, source_key,
        from ? "the file's last frame holds no particle, and there is no pour"
             : "holds no particle, and there is no pour",
        "at least one particle: a non-empty particles source, or a pour block that inserts some");
  }
  if (top.has("stop_when")) {
    Map st = top.child("stop_when");
    const double ke =
        st.required<double>("kinetic_energy_per_particle", "m g d per particle (e.g. 1e-6: at rest)");
    check(ke > 0 && std::isfinite(ke), st, "kinetic_energy_per_particle", ke, "> 0 (m g d)");
    st.finish();
    s.stop_below_ke = ke;
  } else {
    top.get("stop_when");
  }
  if (top.has("removal")) {
    Map r = top.child("removal");
    const double below = read_coordinate(r, "below_x", "the removal plane's x in d (the paper: -10)");
    s.removal_below_x = below;
    r.finish();
  } else {
    top.get("removal");
  }

  {  // walls (optional: no wall loop without walls)
    YAML::Node walls = top.get("walls");
    if (walls.IsDefined() && !walls.IsNull()) {
      if (!walls.IsSequence()) top.fail("walls", walls, "is not a list", "a list of {axis, position, side}");
      for (std::size_t k = 0; k < walls.size(); ++k) {
        Map w(walls[k], fmt::format("walls[{}]", k), file);
        PlaneWall pw;
        pw.axis = axis_index(w, "axis");
        pw.position = read_coordinate(w, "position", "the plane's coordinate in d");
        const auto side = w.required<std::string>("side", "above or below (where the particles are)");
        if (side != "above" && side != "below")
          w.fail(w.full("side"), walls[k]["side"], "'" + side + "'", "above or below");
        pw.particles_above = side == "above";
        w.finish();
        for (const auto& o : e.walls)
          if (o.axis == pw.axis && o.particles_above != pw.particles_above &&
              (pw.particles_above ? pw.position >= o.position : pw.position <= o.position))
            w.fail(w.full("position"), walls[k]["position"],
                   fmt::format("{} overlaps the opposite wall at {}", pw.position, o.position),
                   "a lower wall below the upper wall on the same axis");
        e.walls.push_back(pw);
      }
    }
  }
  {  // solid blocks, and the slit orifice as two of them
    YAML::Node blocks = top.get("blocks");
    if (blocks.IsDefined() && !blocks.IsNull()) {
      if (!blocks.IsSequence())
        top.fail("blocks", blocks, "is not a list", "a list of {x: [lo, hi], y: [..], z: [..]}");
      for (std::size_t k = 0; k < blocks.size(); ++k) {
        Box b = read_box(Map(blocks[k], fmt::format("blocks[{}]", k), file), file);
        Block blk;
        for (int a = 0; a < 3; ++a)
          blk.lo[a] = b.lo[static_cast<std::size_t>(a)], blk.hi[a] = b.hi[static_cast<std::size_t>(a)];
        e.blocks.push_back(blk);
      }
    }
    if (top.has("orifice")) {
      Map o = top.child("orifice");
      const auto x = read_range(o, "x", "the base's bottom and top (the paper: [-5, 0])");
      const auto y = read_range(o, "y", "across the cell");
      const auto z = read_range(o, "z", "the container along z (the paper: [0, 60])");
      const double centre = read_coordinate(o, "slit_center", "z of the slit's centre in d (the paper: 30)");
      const double width = o.required<double>("slit_width", "the slit's width in d (the paper: 6)");
      check(width > 0 && centre - width / 2 > z[0] && centre + width / 2 < z[1], o, "slit_width", width,
            "> 0 with the slit inside the container's z range");
      o.finish();
      Block left, right;
      left.lo[0] = right.lo[0] = x[0], left.hi[0] = right.hi[0] = x[1];
      left.lo[1] = right.lo[1] = y[0], left.hi[1] = right.hi[1] = y[1];
      left.lo[2] = z[0], left.hi[2] = centre - width / 2;
      right.lo[2] = centre + width / 2, right.hi[2] = z[1];
      e.blocks.push_back(left);
      e.blocks.push_back(right);
    } else {
      top.get("orifice");
    }
  }
  if (top.has("restriction")) {
    Map r = top.child("restriction");
    Box b = read_box(r.child("region"), file);
    const auto v =
        read_vector(r, "velocity", "the enforced velocity, d/tau (the paper: [-0.2, 0, 0])", kMaxCoordinate);
    r.finish();
    e.restriction =
        std::array<std::array<double, 2>, 3>{{{b.lo[0], b.hi[0]}, {b.lo[1], b.hi[1]}, {b.lo[2], b.hi[2]}}};
    e.restriction_velocity = {v[0], v[1], v[2]};
  } else {
    top.get("restriction");
  }
  if (top.has("neighbor")) {
    Map n = top.child("neighbor");
    // The list holds every pair closer than 2 r + skin: its size grows as (1 + skin)^3 (d = 1).
    const char* skin_allowed = "neighbour skin in d (default 0.2), > 0 and at most 10";
    e.skin = n.optional<double>("skin", 0.2, skin_allowed);
    check(e.skin > 0 && e.skin <= 10, n, "skin", e.skin, skin_allowed);
    // half: each pair once (the default); full: each pair in both particles' rows, every particle summing its
    // own partners (engine/FullListKernels.hpp)
    const char* list_allowed = "half (the default) or full";
    const auto kind = n.optional<std::string>("list", "half", list_allowed);
    if (kind == "full")
      e.neighbor_list = EngineConfig::NeighborListKind::Full;
    else if (kind != "half")
      n.fail(n.full("list"), n.node()["list"], "'" + kind + "'", list_allowed);
    // on: a pair across ranks computed once, its ghost's force sent back (DomainConfig::newton); off: on both
    const char* newton_allowed = "on or off (pairs across ranks computed once or on both ranks)";
    const auto newton = n.optional<std::string>("newton", e.domain.newton ? "on" : "off", newton_allowed);
    if (newton != "on" && newton != "off")
      n.fail(n.full("newton"), n.node()["newton"], "'" + newton + "'", newton_allowed);
    e.domain.newton = newton == "on";
    n.finish();
  } else {
    top.get("neighbor");
  }
  {  // output
    Map o = top.child("output", "output: {every: steps, fields: [...]}");
    s.output.every = o.required<std::int64_t>("every", "steps between snapshots (> 0)");
    check(s.output.every > 0, o, "every", static_cast<double>(s.output.every), "> 0 steps");
    auto fields = o.optional<std::vector<std::string>>(
        "fields", {}, "a list of velocity, angular_velocity, diameter, flags");
    for (const auto& f : fields) {
      if (f == "velocity")
        s.output.fields.velocity = true;
      else if (f == "angular_velocity")
        s.output.fields.angular_velocity = true;
      else if (f == "diameter")
        s.output.fields.diameter = true;
      else if (f == "flags")
        s.output.fields.flags = true;
      else
        o.fail(o.full("fields"), o.node()["fields"], "'" + f + "'",
               "velocity, angular_velocity, diameter, flags");
    }
    s.output.compression = o.optional<int>("compression", 1, "gzip level 0 (off) to 9");
    check(s.output.compression >= 0 && s.output.compression <= 9, o, "compression", s.output.compression,
          "0 to 9");
    if (o.has("region"))
      s.output.region = read_box(o.child("region"), file);
    else
      o.get("region");
    o.finish();
  }
  top.finish();
  if (s.removal_below_x) s.output.fields.flags = true;  // removed particles are recorded with their flag
  return s;
}

double particle_limit() {
  const double memory = physical_memory();
  return memory > 0 ? std::min(kMaxParticles, std::floor(memory / kBytesPerParticle)) : kMaxParticles;
}

std::int64_t pour_target(const PourSpec& ps, std::int64_t steps, double dt) {
  const double every = std::max(1.0, std::round(ps.interval / dt));  // as run_scene: batches at multiples
  const double t = std::floor(static_cast<double>(steps) / every) * every * dt;  // the last batch's time
  return static_cast<std::int64_t>(
      std::min(static_cast<double>(ps.count), std::max(0.0, std::floor(ps.rate * t + 1e-9))));
}

Scene load_scene(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw InputError(path, "(file)", "cannot be opened", "a readable YAML scene");
  std::stringstream ss;
  ss << in.rdbuf();
  return parse_scene(ss.str(), path);
}

}  // namespace granflow::simulation
