#include "granflow/tracking/TrackedCsvWriter.hpp"

#include <fmt/format.h>
#include <yaml-cpp/yaml.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "ConfigYaml.hpp"
#include "granflow/schema/Error.hpp"

namespace granflow::tracking {

std::optional<Calibration> recorded_calibration(const schema::Metadata& m, const std::string& path) {
  if (m.configuration_format != "yaml" || m.configuration.empty()) return std::nullopt;
  const std::string where = path + " (configuration attribute)";
  YAML::Node root;
  try {
    root = YAML::Load(m.configuration);
  } catch (const YAML::Exception&) {
    return std::nullopt;  // text that is not YAML records no calibration
  }
  if (!root.IsMap() || !root["calibration"].IsDefined() || root["calibration"].IsNull()) return std::nullopt;
  // The time keys may be absent (a render records its camera without a frame rate): export needs only space.
  Calibration c = detail::read_calibration(schema::YamlMap(root["calibration"], "calibration", where), false);
  if (c.plane != m.axes)
    throw InputError(where, "calibration.sheet_plane", schema::to_string(c.plane),
                     fmt::format("the file's measured axes ({})", schema::to_string(m.axes)));
  return c;
}

TrackedCsvExport write_tracked_csv(const schema::TrajectoryReader& r, const std::string& input_path,
                                   const std::string& csv_path) {
  const schema::Metadata& m = r.metadata();
  if (schema::axis_count(m.axes) != 2)
    throw InputError(input_path, "measured_axes", schema::axes_columns(m.axes),
                     "a two-axis file with a camera (granflow track, granflow render's truth.h5, an imported "
                     "CSV): a simulation has no image plane to express in pixels; export it to .xyz or "
                     ".xdmf, or render it (granflow render) and track the images");
  const auto cal = recorded_calibration(m, input_path);
  if (!cal)
    throw InputError(
        input_path, "configuration", "records no camera calibration (no calibration: block)",
        "a file made by granflow track, granflow render or granflow convert of a tracked CSV, "
        "which record px per length unit (px_per_unit or px_per_d), origin and axes; export this one to "
        ".xyz or .xdmf");
  if (!(cal->px_per_d > 0) || !std::isfinite(cal->px_per_d))
    throw InputError(input_path, "calibration.px_per_unit (px_per_d)", fmt::format("{}", cal->px_per_d),
                     "> 0");
  if (cal->unit != m.length_unit)
    throw InputError(input_path, "calibration.unit", cal->unit,
                     fmt::format("the file's length unit ({})", m.length_unit));

  TrackedCsvExport out;
  out.calibration = *cal;
  out.columns = {"frame", "particle", "x", "y"};
  if (m.fields.diameter) out.columns.push_back("size");
  if (m.fields.quality) out.columns.push_back("mass");
  if (m.fields.uncertainty) out.columns.push_back("ep");

  const std::string tmp = csv_path + ".partial";
  try {
    errno = 0;
    std::ofstream o(tmp, std::ios::binary);
    if (!o) throw InputError(csv_path, "(output)", "cannot be created", "a writable path");
    o << fmt::format("{}\n", fmt::join(out.columns, ","));
    std::string line;
    const double s = cal->px_per_d;
    for (std::size_t i = 0; i < r.frame_count(); ++i) {
      const schema::Frame f = r.read_frame(i);
      if (f.size() > 0) ++out.frames;
      for (std::size_t k = 0; k < f.size(); ++k) {
        // (x, h) in d -> (row, column) in px; trackpy's x is the column, y the row.
        const auto rc = cal->to_image(f.position[2 * k], f.position[2 * k + 1]);
        line.clear();
        // "{}" prints a double in its shortest round-trip form (fmt, like std::to_chars).
        fmt::format_to(std::back_inserter(line), "{},{},{},{}", f.index, f.id[k], rc[1], rc[0]);
        if (m.fields.diameter)  // radius of gyration of a uniform disc of diameter D: (D/2)/sqrt(2)
          fmt::format_to(std::back_inserter(line), ",{}", 0.5 * f.diameter[k] * s / std::sqrt(2.0));
        if (m.fields.quality) fmt::format_to(std::back_inserter(line), ",{}", f.quality[k]);
        if (m.fields.uncertainty) {
          const double u0 = f.uncertainty[2 * k], u1 = f.uncertainty[2 * k + 1];
          // The file stores uncertainties as floats: printed as a float (shortest form, ~7 digits).
          fmt::format_to(std::back_inserter(line), ",{}",
                         static_cast<float>(s * std::sqrt(0.5 * (u0 * u0 + u1 * u1))));
        }
        line += '\n';
        o << line;
        ++out.rows;
      }
    }
    o.flush();
    if (!o)
      throw RuntimeFailure(csv_path + ": writing failed: " +
                           (errno ? std::string(std::strerror(errno)) : std::string("stream error")) +
                           " (disk full or over the file-size limit?)");
    o.close();
    std::filesystem::rename(tmp, csv_path);
  } catch (...) {
    std::error_code ec;
    std::filesystem::remove(tmp, ec);  // never leave a half-written CSV
    throw;
  }
  return out;
}

}  // namespace granflow::tracking
