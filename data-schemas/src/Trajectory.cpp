#include "granflow/schema/Trajectory.hpp"

#include <fmt/format.h>

#include "granflow/schema/Error.hpp"

namespace granflow::schema {

const char* to_string(Source s) {
  switch (s) {
    case Source::Experiment:
      return "experiment";
    case Source::Simulation:
      return "simulation";
    case Source::Rendered:
      return "rendered";
  }
  return "?";
}

std::optional<Source> source_from_string(const std::string& s) {
  if (s == "experiment") return Source::Experiment;
  if (s == "simulation") return Source::Simulation;
  if (s == "rendered") return Source::Rendered;
  return std::nullopt;
}

const char* to_string(Axes a) {
  switch (a) {
    case Axes::XYZ:
      return "xyz";
    case Axes::XZ:
      return "xz";
    case Axes::XY:
      return "xy";
  }
  return "?";
}

bool is_length_unit(const std::string& u) {
  return u == "d" || u == "um" || u == "mm" || u == "m" || u == "px";
}

bool is_time_unit(const std::string& u) {
  return u == "tau" || u == "s" || u == "ms" || u == "frame";
}

double fixed_unit_size(const std::string& u) {
  if (u == "um") return 1e-6;
  if (u == "mm" || u == "ms") return 1e-3;
  if (u == "m" || u == "s") return 1.0;
  return 0.0;
}

bool unit_size_unknown(const std::string& u) {
  return u == "px" || u == "frame";
}

std::string units_text(const Metadata& m) {
  auto one = [](const char* what, const std::string& unit, double size, const char* si) {
    if (unit_size_unknown(unit)) return fmt::format("{} {} (size unknown)", what, unit);
    return fmt::format("{} {} = {:g} {}", what, unit, size, si);
  };
  return one("length", m.length_unit, m.d_metres, "m") + ", " + one("time", m.time_unit, m.tau_seconds, "s");
}

std::optional<Axes> axes_from_string(const std::string& s) {
  if (s == "xyz") return Axes::XYZ;
  if (s == "xz") return Axes::XZ;
  if (s == "xy") return Axes::XY;
  return std::nullopt;
}

const char* axes_columns(Axes a) {
  switch (a) {
    case Axes::XYZ:
      return "x,y,z";
    case Axes::XZ:
      return "x,z";
    case Axes::XY:
      return "x,y";
  }
  return "";
}

int axis_count(Axes a) {
  return a == Axes::XYZ ? 3 : 2;
}

int physical_axis(Axes a, int c) {
  switch (a) {
    case Axes::XYZ:
      return c;
    case Axes::XZ:
      return c == 0 ? 0 : 2;
    case Axes::XY:
      return c;
  }
  return c;
}

char unmeasured_axis(Axes a) {
  switch (a) {
    case Axes::XZ:
      return 'y';
    case Axes::XY:
      return 'z';
    default:
      return 0;
  }
}

void Frame::clear() {
  id.clear();
  position.clear();
  velocity.clear();
  angular_velocity.clear();
  diameter.clear();
  flags.clear();
  uncertainty.clear();
  quality.clear();
}

void Frame::push_row(const Frame& o, std::size_t r, int a) {
  const auto A = static_cast<std::size_t>(a);
  id.push_back(o.id[r]);
  position.insert(position.end(), o.position.begin() + r * A, o.position.begin() + (r + 1) * A);
  if (!o.velocity.empty())
    velocity.insert(velocity.end(), o.velocity.begin() + r * A, o.velocity.begin() + (r + 1) * A);
  if (!o.angular_velocity.empty())
    angular_velocity.insert(angular_velocity.end(), o.angular_velocity.begin() + r * 3,
                            o.angular_velocity.begin() + (r + 1) * 3);
  if (!o.diameter.empty()) diameter.push_back(o.diameter[r]);
  if (!o.flags.empty()) flags.push_back(o.flags[r]);
  if (!o.uncertainty.empty())
    uncertainty.insert(uncertainty.end(), o.uncertainty.begin() + r * A, o.uncertainty.begin() + (r + 1) * A);
  if (!o.quality.empty()) quality.push_back(o.quality[r]);
}

}  // namespace granflow::schema
