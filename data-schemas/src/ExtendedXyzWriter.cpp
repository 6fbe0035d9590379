#include <fmt/format.h>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "PartialFile.hpp"
#include "granflow/schema/Error.hpp"
#include "granflow/schema/Export.hpp"

namespace granflow::schema {

void write_extended_xyz(const TrajectoryReader& r, const std::string& xyz_path, XyzOptions options) {
  const Metadata& m = r.metadata();
  const int A = axis_count(m.axes);
  if (options.frame_stride == 0) throw InputError(xyz_path, "frame_stride", "0", ">= 1");
  std::string props = "id:I:1:pos:R:3";
  if (m.fields.velocity) props += A == 3 ? ":velo:R:3" : ":velo:R:2";
  if (m.fields.angular_velocity) props += ":omega:R:3";
  if (m.fields.diameter) props += ":radius:R:1";
  if (m.fields.flags) props += ":flags:I:1";
  if (m.fields.uncertainty) props += A == 3 ? ":uncertainty:R:3" : ":uncertainty:R:2";
  if (m.fields.quality) props += ":quality:R:1";
  std::string extra;
  if (m.sheet)
    extra = fmt::format(" measured_axes={} unmeasured_axis={} sheet_position={} sheet_thickness={}",
                        to_string(m.axes), unmeasured_axis(m.axes), m.sheet->position, m.sheet->thickness);
  else if (A == 2)  // an image-plane file: the third coordinate is not a position, written 0 and said so
    extra = fmt::format(" measured_axes={} unmeasured_axis={} image_plane=1 unmeasured_written_as=0",
                        to_string(m.axes), unmeasured_axis(m.axes));
  // The comment line names the file's units (d,tau for the DEM and the laser sheet).
  const std::string units = m.length_unit + "," + m.time_unit;
  const double third = m.sheet ? m.sheet->position : 0.0;

  const std::string tmp = xyz_path + ".partial";
  // Whatever fails below (a write error, a damaged input frame), the half-written file goes.
  detail::RemoveUnlessKept guard(tmp);
  {
    errno = 0;
    std::ofstream o(tmp);
    if (!o) throw InputError(xyz_path, "(output)", "cannot be created", "a writable path");
    std::string line;
    for (std::size_t i = 0; i < r.frame_count(); i += options.frame_stride) {
      Frame f = r.read_frame(i);
      o << f.size() << '\n';
      o << fmt::format("Properties={} Time={} frame={} source={} units={}{}\n", props, f.time, f.index,
                       to_string(m.source), units, extra);
      for (std::size_t k = 0; k < f.size(); ++k) {
        line.clear();
        double p[3];
        if (A == 3) {
          p[0] = f.position[3 * k], p[1] = f.position[3 * k + 1], p[2] = f.position[3 * k + 2];
        } else {  // put measured axes in place and the sheet position in the unmeasured one
          p[0] = f.position[2 * k];
          const double second = f.position[2 * k + 1];
          if (m.axes == Axes::XZ)
            p[1] = third, p[2] = second;
          else
            p[1] = second, p[2] = third;
        }
        fmt::format_to(std::back_inserter(line), "{} {:.10g} {:.10g} {:.10g}", f.id[k], p[0], p[1], p[2]);
        for (int c = 0; c < (m.fields.velocity ? A : 0); ++c)
          fmt::format_to(std::back_inserter(line), " {:.10g}", f.velocity[A * k + c]);
        for (int c = 0; c < (m.fields.angular_velocity ? 3 : 0); ++c)
          fmt::format_to(std::back_inserter(line), " {:.10g}", f.angular_velocity[3 * k + c]);
        if (m.fields.diameter) fmt::format_to(std::back_inserter(line), " {:.10g}", 0.5 * f.diameter[k]);
        if (m.fields.flags) fmt::format_to(std::back_inserter(line), " {}", static_cast<int>(f.flags[k]));
        for (int c = 0; c < (m.fields.uncertainty ? A : 0); ++c)
          fmt::format_to(std::back_inserter(line), " {:.6g}", f.uncertainty[A * k + c]);
        if (m.fields.quality) fmt::format_to(std::back_inserter(line), " {:.6g}", f.quality[k]);
        line += '\n';
        o << line;
      }
    }
    o.flush();
    if (!o)
      throw RuntimeFailure(xyz_path + ": writing failed: " +
                           (errno ? std::string(std::strerror(errno)) : std::string("stream error")) +
                           " (disk full or over the file-size limit?)");
  }
  std::filesystem::rename(tmp, xyz_path);
  guard.keep();
}

}  // namespace granflow::schema
