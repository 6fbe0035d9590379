#include "granflow/schema/LammpsDump.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <charconv>
#include <cmath>
#include <fstream>
#include <numeric>
#include <sstream>

#include "granflow/schema/Error.hpp"

namespace granflow::schema {

namespace {

struct LineReader {
  std::ifstream in;
  std::string file, line;
  std::size_t number = 0;
  bool next() {
    if (!std::getline(in, line)) return false;
    ++number;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    return true;
  }
  [[noreturn]] void fail(const std::string& value, const std::string& allowed) const {
    throw InputError(file, fmt::format("line {}", number), value, allowed);
  }
  void expect_item(const char* item) {
    if (!next())
      fail(fmt::format("file ends where 'ITEM: {}' was expected (truncated dump?)", item),
           "a complete dump frame");
    if (line.rfind(std::string("ITEM: ") + item, 0) != 0)
      fail(fmt::format("'{}' where 'ITEM: {}' was expected", line.substr(0, 60), item),
           "the LAMMPS text dump layout");
  }
};

std::vector<std::string_view> split(const std::string& s) {
  std::vector<std::string_view> out;
  std::size_t i = 0;
  while (i < s.size()) {
    while (i < s.size() && (s[i] == ' ' || s[i] == '\t')) ++i;
    std::size_t j = i;
    while (j < s.size() && s[j] != ' ' && s[j] != '\t') ++j;
    if (j > i) out.emplace_back(s.data() + i, j - i);
    i = j;
  }
  return out;
}

template <class T>
bool parse(std::string_view s, T& v) {
  auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  return ec == std::errc() && p == s.data() + s.size();
}

}  // namespace

std::vector<Frame> read_lammps_dumps(const std::vector<std::string>& files, const LammpsDumpOptions& opt,
                                     Fields& fields, LammpsDumpColumns& columns) {
  if (files.empty()) throw InputError("", "LAMMPS dump files", "none given", "one or more dump files");
  if (!(opt.length_per_d > 0) || !std::isfinite(opt.length_per_d))
    throw InputError("", "length_per_d", fmt::format("{}", opt.length_per_d), "> 0");
  if (!(opt.time_per_tau > 0) || !std::isfinite(opt.time_per_tau))
    throw InputError("", "time_per_tau", fmt::format("{}", opt.time_per_tau), "> 0");
  if (opt.dt_tau && (!(*opt.dt_tau > 0) || !std::isfinite(*opt.dt_tau)))
    throw InputError("", "dt (tau per LAMMPS step)", fmt::format("{}", *opt.dt_tau), "> 0");

  std::vector<Frame> frames;
  bool have_layout = false;
  std::vector<std::string> header;  // ATOMS column names of the first frame
  int c_id = -1, c_pos[3] = {-1, -1, -1}, c_vel[3] = {-1, -1, -1}, c_omega[3] = {-1, -1, -1}, c_radius = -1,
      c_diameter = -1, c_type = -1;
  bool scaled = false;
  const double L = opt.length_per_d, T = opt.time_per_tau;

  for (const auto& file : files) {
    LineReader lr;
    lr.file = file;
    lr.in.open(file);
    if (!lr.in) throw InputError(file, "(file)", "cannot be opened", "a readable LAMMPS text dump");
    bool any = false;
    while (lr.next()) {
      if (lr.line.empty()) continue;
      any = true;
      std::optional<double> time;
      if (lr.line.rfind("ITEM: UNITS", 0) == 0) {  // dump_modify units yes
        if (!lr.next()) lr.fail("file ends after ITEM: UNITS", "the units style");
        if (!lr.next()) lr.fail("file ends after the units", "ITEM: TIME or ITEM: TIMESTEP");
      }
      if (lr.line.rfind("ITEM: TIMESTEP", 0) != 0 && lr.line.rfind("ITEM: TIME", 0) == 0) {
        if (!lr.next()) lr.fail("file ends after ITEM: TIME", "a number");
        double t;
        auto tok = split(lr.line);
        if (tok.size() != 1 || !parse(tok[0], t))
          lr.fail("'" + lr.line + "'", "the simulation time as one number");
        time = t;
        lr.expect_item("TIMESTEP");
      } else if (lr.line.rfind("ITEM: TIMESTEP", 0) != 0) {
        lr.fail("'" + lr.line.substr(0, 60) + "'",
                "'ITEM: TIMESTEP' (is this a LAMMPS text dump? binary and "
                "compressed dumps are not read)");
      }
      if (!lr.next()) lr.fail("file ends after ITEM: TIMESTEP", "the timestep number");
      std::int64_t step;
      {
        auto tok = split(lr.line);
        if (tok.size() != 1 || !parse(tok[0], step)) lr.fail("'" + lr.line + "'", "an integer timestep");
      }
      lr.expect_item("NUMBER OF ATOMS");
      if (!lr.next()) lr.fail("file ends after ITEM: NUMBER OF ATOMS", "the atom count");
      std::int64_t n;
      {
        auto tok = split(lr.line);
        if (tok.size() != 1 || !parse(tok[0], n) || n < 0) lr.fail("'" + lr.line + "'", "an atom count >= 0");
      }
      lr.expect_item("BOX BOUNDS");
      double lo[3], hi[3];
      for (int a = 0; a < 3; ++a) {
        if (!lr.next()) lr.fail("file ends inside BOX BOUNDS", "three lines 'lo hi [tilt]'");
        auto tok = split(lr.line);
        if (tok.size() < 2 || tok.size() > 3 || !parse(tok[0], lo[a]) || !parse(tok[1], hi[a]))
          lr.fail("'" + lr.line + "'", "'lo hi' or 'lo hi tilt' numbers");
        if (tok.size() == 3)
          lr.fail("a triclinic box", "orthogonal boxes only (granflow's silo is orthogonal)");
      }
      lr.expect_item("ATOMS");
      const std::string atoms_header = lr.line.substr(std::string("ITEM: ATOMS").size());
      auto names_sv = split(atoms_header);
      std::vector<std::string> names(names_sv.begin(), names_sv.end());
      if (!have_layout) {
        columns = LammpsDumpColumns{};  // the caller's may hold a previous read's
        header = names;
        auto col = [&](const char* nm) {
          auto it = std::find(names.begin(), names.end(), nm);
          return it == names.end() ? -1 : static_cast<int>(it - names.begin());
        };
        c_id = col("id");
        if (c_id < 0) lr.fail("no 'id' column", "dumps with an id column (dump custom ... id x y z)");
        const char* kinds[][3] = {
            {"x", "y", "z"}, {"xu", "yu", "zu"}, {"xs", "ys", "zs"}, {"xsu", "ysu", "zsu"}};
        for (auto& k : kinds) {
          int a = col(k[0]), b = col(k[1]), c = col(k[2]);
          if (a >= 0 && b >= 0 && c >= 0) {
            c_pos[0] = a, c_pos[1] = b, c_pos[2] = c;
            columns.position_kind = fmt::format("{} {} {}", k[0], k[1], k[2]);
            scaled = k[0][1] == 's';
            break;
          }
        }
        if (c_pos[0] < 0) lr.fail("no position columns", "x y z, xu yu zu, xs ys zs or xsu ysu zsu");
        const char* v[] = {"vx", "vy", "vz"};
        const char* w[] = {"omegax", "omegay", "omegaz"};
        for (int a = 0; a < 3; ++a) c_vel[a] = col(v[a]), c_omega[a] = col(w[a]);
        columns.velocity = c_vel[0] >= 0 && c_vel[1] >= 0 && c_vel[2] >= 0;
        columns.angular_velocity = c_omega[0] >= 0 && c_omega[1] >= 0 && c_omega[2] >= 0;
        c_radius = col("radius");
        c_diameter = col("diameter");
        columns.radius = c_radius >= 0;
        columns.diameter = c_diameter >= 0;
        if (!opt.frozen_types.empty()) {
          c_type = col("type");
          if (c_type < 0)
            lr.fail("no 'type' column, but frozen atom types were given",
                    "a dump with a type column (dump custom ... id type x y z ...), or no --frozen-types");
          columns.frozen_from_type = true;
        }
        std::vector<int> used{c_id, c_pos[0], c_pos[1], c_pos[2]};
        if (columns.velocity) used.insert(used.end(), {c_vel[0], c_vel[1], c_vel[2]});
        if (columns.angular_velocity) used.insert(used.end(), {c_omega[0], c_omega[1], c_omega[2]});
        if (columns.radius)
          used.push_back(c_radius);
        else if (columns.diameter)
          used.push_back(c_diameter);
        if (c_type >= 0) used.push_back(c_type);
        for (int i = 0; i < static_cast<int>(names.size()); ++i)
          if (std::find(used.begin(), used.end(), i) == used.end())
            columns.ignored.push_back(names[static_cast<std::size_t>(i)]);
        fields = Fields{};
        fields.velocity = columns.velocity;
        fields.angular_velocity = columns.angular_velocity;
        fields.diameter = columns.radius || columns.diameter;
        fields.flags = columns.frozen_from_type;
        have_layout = true;
      } else if (names != header) {
        lr.fail(fmt::format("ATOMS columns '{}' differ from the first frame's '{}'", fmt::join(names, " "),
                            fmt::join(header, " ")),
                "the same columns in every frame and file");
      }

      Frame f;
      f.index = step;
      if (time) {
        f.time = *time / T;
      } else if (opt.dt_tau) {
        f.time = static_cast<double>(step) * *opt.dt_tau;
      } else {
        lr.fail("no ITEM: TIME in the dump and no timestep given",
                "--dt TAU (time per LAMMPS step in tau), or dump_modify time yes in LAMMPS");
      }
      const auto N = static_cast<std::size_t>(n);
      std::vector<std::int64_t> ids(N);
      std::vector<double> pos(3 * N), vel(fields.velocity ? 3 * N : 0),
          om(fields.angular_velocity ? 3 * N : 0), dia(fields.diameter ? N : 0);
      std::vector<std::uint8_t> flg(fields.flags ? N : 0);
      for (std::size_t i = 0; i < N; ++i) {
        if (!lr.next())
          lr.fail(fmt::format("file ends after {} of {} atoms of timestep {} (truncated dump?)", i, N, step),
                  "as many atom lines as ITEM: NUMBER OF ATOMS says");
        auto tok = split(lr.line);
        if (tok.size() != names.size())
          lr.fail(fmt::format("{} values on an atom line", tok.size()),
                  fmt::format("{} ({})", names.size(), fmt::join(names, " ")));
        auto num = [&](int c) {
          double v;
          if (!parse(tok[static_cast<std::size_t>(c)], v) || !std::isfinite(v))
            lr.fail(fmt::format("'{}' in column {}", tok[static_cast<std::size_t>(c)],
                                names[static_cast<std::size_t>(c)]),
                    "a finite number");
          return v;
        };
        if (!parse(tok[static_cast<std::size_t>(c_id)], ids[i]))
          lr.fail(fmt::format("'{}' in column id", tok[static_cast<std::size_t>(c_id)]), "an integer id");
        for (int a = 0; a < 3; ++a) {
          double p = num(c_pos[a]);
          if (scaled) p = lo[a] + p * (hi[a] - lo[a]);
          pos[3 * i + a] = p / L;
          if (fields.velocity) vel[3 * i + a] = num(c_vel[a]) * T / L;
          if (fields.angular_velocity) om[3 * i + a] = num(c_omega[a]) * T;
        }
        if (fields.diameter) dia[i] = (c_radius >= 0 ? 2.0 * num(c_radius) : num(c_diameter)) / L;
        if (fields.flags) {
          long long type = 0;
          if (!parse(tok[static_cast<std::size_t>(c_type)], type))
            lr.fail(fmt::format("'{}' in column type", tok[static_cast<std::size_t>(c_type)]),
                    "an integer atom type");
          const auto& ft = opt.frozen_types;
          flg[i] = std::find(ft.begin(), ft.end(), type) != ft.end() ? kFrozen : 0;
        }
      }
      // Sort rows by id (LAMMPS writes them in rank order).
      std::vector<std::size_t> order(N);
      std::iota(order.begin(), order.end(), 0);
      std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return ids[a] < ids[b]; });
      for (std::size_t i = 0; i < N; ++i) {
        const std::size_t k = order[i];
        if (i > 0 && ids[k] == ids[order[i - 1]])
          lr.fail(fmt::format("atom id {} twice in timestep {}", ids[k], step), "unique atom ids");
        f.id.push_back(ids[k]);
        f.position.insert(f.position.end(), pos.begin() + 3 * k, pos.begin() + 3 * k + 3);
        if (fields.velocity)
          f.velocity.insert(f.velocity.end(), vel.begin() + 3 * k, vel.begin() + 3 * k + 3);
        if (fields.angular_velocity)
          f.angular_velocity.insert(f.angular_velocity.end(), om.begin() + 3 * k, om.begin() + 3 * k + 3);
        if (fields.diameter) f.diameter.push_back(dia[k]);
        if (fields.flags) f.flags.push_back(flg[k]);
      }
      if (!frames.empty() && !(f.time > frames.back().time))
        lr.fail(fmt::format("timestep {} (t = {} tau) does not come after timestep {} (t = {} tau)", step,
                            f.time, frames.back().index, frames.back().time),
                "increasing timesteps across frames and files (list the files in time order)");
      frames.push_back(std::move(f));
    }
    if (!any) throw InputError(file, "(file)", "is empty", "a LAMMPS text dump with at least one frame");
  }
  return frames;
}

}  // namespace granflow::schema
