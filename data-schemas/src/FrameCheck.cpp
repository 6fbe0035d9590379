#include "FrameCheck.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <cmath>
#include <vector>

#include "Layout.hpp"
#include "granflow/schema/Error.hpp"

namespace granflow::schema::detail {

namespace {
void expect_size(const std::string& file, const char* field, std::size_t have, std::size_t want,
                 bool declared) {
  if (have == want) return;
  if (!declared)
    throw InputError(file, field,
                     fmt::format("{} values given but the file does not declare this field", have),
                     "no values (declare the field in Metadata::fields)");
  throw InputError(file, field, fmt::format("{} values", have), fmt::format("{} (rows x components)", want));
}

std::string where(std::uint64_t frame_no, std::uint64_t row, std::int64_t id) {
  return fmt::format("frame {}, row {} (particle id {})", frame_no, row, id);
}
}  // namespace

void check_metadata(const Metadata& m, const std::string& file) {
  const int A = axis_count(m.axes);
  // A two-axis file is a laser-sheet section (sheet attributes) or, from an experiment only, a plain
  // image-plane trajectory file (a microscope's; no 3-D scene). A rendered file always has its sheet.
  if (A == 2 && !m.sheet && m.source != Source::Experiment)
    throw InputError(file, "sheet", fmt::format("missing for a two-axis {} file", to_string(m.source)),
                     fmt::format("sheet position and thickness along {} (only an experiment's image-plane "
                                 "file has no sheet)",
                                 unmeasured_axis(m.axes)));
  if (A == 3 && m.sheet)
    throw InputError(file, "sheet", "given for a file that measures x, y and z",
                     "no sheet for measured_axes xyz");
  if (m.sheet) {
    if (!std::isfinite(m.sheet->position))
      throw InputError(file, layout::kAttrSheetPosition, fmt::format("{}", m.sheet->position),
                       fmt::format("a finite number ({})", m.length_unit));
    if (!(m.sheet->thickness > 0) || !std::isfinite(m.sheet->thickness))
      throw InputError(file, layout::kAttrSheetThickness, fmt::format("{}", m.sheet->thickness),
                       fmt::format("a finite thickness > 0 ({})", m.length_unit));
  }
  if (m.fields.angular_velocity && A != 3)
    throw InputError(file, layout::kAngularVelocity, "declared for a two-axis file",
                     "angular velocity only with measured_axes xyz");
  if (!is_length_unit(m.length_unit))
    throw InputError(file, layout::kAttrLengthUnit, "'" + m.length_unit + "'", "d, um, mm, m or px");
  if (!is_time_unit(m.time_unit))
    throw InputError(file, layout::kAttrTimeUnit, "'" + m.time_unit + "'", "tau, s, ms or frame");
  // The units' SI sizes: given (> 0) for d and tau, the unit's own for um, mm, m, s, ms, 0 (unknown) for px
  // and frame.
  auto size = [&](const char* attr, double v, const std::string& unit, const char* si) {
    if (unit_size_unknown(unit)) {
      if (v != 0)
        throw InputError(file, attr, fmt::format("{}", v),
                         fmt::format("0 (the size of one {} is unknown)", unit));
    } else if (const double fixed = fixed_unit_size(unit); fixed > 0) {
      if (!(std::abs(v - fixed) <= 1e-9 * fixed))
        throw InputError(file, attr, fmt::format("{}", v), fmt::format("{} (1 {} in {})", fixed, unit, si));
    } else if (!(v > 0) || !std::isfinite(v)) {
      throw InputError(file, attr, fmt::format("{}", v),
                       fmt::format("a finite size > 0 ({}) of 1 {}", si, unit));
    }
  };
  size(layout::kAttrDMetres, m.d_metres, m.length_unit, "m");
  size(layout::kAttrTauSeconds, m.tau_seconds, m.time_unit, "s");
  if (m.producer.empty())
    throw InputError(file, layout::kAttrProducer, "empty", "the name of the producing program");
  if (m.configuration_format != "yaml" && m.configuration_format != "json" &&
      m.configuration_format != "text")
    throw InputError(file, layout::kAttrConfigurationFormat, m.configuration_format, "yaml, json or text");
  if (m.fields.quality && m.quality_definition.empty())
    throw InputError(file, std::string(layout::kQuality) + "@" + layout::kAttrQualityDefinition, "empty",
                     "a sentence saying what the quality score measures");
}

void check_frame_shape(const Frame& f, const Metadata& m, const std::string& file) {
  const std::size_t n = f.id.size();
  const auto A = static_cast<std::size_t>(axis_count(m.axes));
  expect_size(file, layout::kPosition, f.position.size(), n * A, true);
  expect_size(file, layout::kVelocity, f.velocity.size(), m.fields.velocity ? n * A : 0, m.fields.velocity);
  expect_size(file, layout::kAngularVelocity, f.angular_velocity.size(),
              m.fields.angular_velocity ? n * 3 : 0, m.fields.angular_velocity);
  expect_size(file, layout::kDiameter, f.diameter.size(), m.fields.diameter ? n : 0, m.fields.diameter);
  expect_size(file, layout::kFlags, f.flags.size(), m.fields.flags ? n : 0, m.fields.flags);
  expect_size(file, layout::kUncertainty, f.uncertainty.size(), m.fields.uncertainty ? n * A : 0,
              m.fields.uncertainty);
  expect_size(file, layout::kQuality, f.quality.size(), m.fields.quality ? n : 0, m.fields.quality);
}

void check_frame_values(const Frame& f, const Metadata& m, const std::string& file, std::uint64_t first_row,
                        std::uint64_t frame_no) {
  const std::size_t n = f.id.size();
  const auto A = static_cast<std::size_t>(axis_count(m.axes));
  auto finite_rows = [&](const auto& v, std::size_t comps, const char* field, const std::string& unit) {
    for (std::size_t i = 0; i < v.size(); ++i)
      if (!std::isfinite(v[i])) {
        std::size_t r = i / comps;
        throw InputError(file, field,
                         fmt::format("{} at {}, component {}", static_cast<double>(v[i]),
                                     where(frame_no, first_row + r, f.id[r]), i % comps),
                         fmt::format("finite numbers ({})", unit));
      }
  };
  finite_rows(f.position, A, layout::kPosition, m.length_unit);
  finite_rows(f.velocity, A, layout::kVelocity, m.length_unit + "/" + m.time_unit);
  finite_rows(f.angular_velocity, 3, layout::kAngularVelocity, "rad/" + m.time_unit);
  for (std::size_t r = 0; r < f.diameter.size(); ++r)
    if (!(f.diameter[r] > 0) || !std::isfinite(f.diameter[r]))
      throw InputError(file, layout::kDiameter,
                       fmt::format("{} at {}", f.diameter[r], where(frame_no, first_row + r, f.id[r])),
                       "finite diameters > 0 (d)");
  for (std::size_t r = 0; r < f.flags.size(); ++r)
    if (f.flags[r] & ~kKnownFlags)
      throw InputError(file, layout::kFlags,
                       fmt::format("{:#04x} at {}", f.flags[r], where(frame_no, first_row + r, f.id[r])),
                       "bit 0 (frozen) and bit 1 (removed) only");
  for (std::size_t i = 0; i < f.uncertainty.size(); ++i)
    if (!(f.uncertainty[i] >= 0) || !std::isfinite(f.uncertainty[i]))
      throw InputError(
          file, layout::kUncertainty,
          fmt::format("{} at {}", f.uncertainty[i], where(frame_no, first_row + i / A, f.id[i / A])),
          "finite standard deviations >= 0 (d)");
  for (std::size_t r = 0; r < f.quality.size(); ++r)
    if (!(f.quality[r] >= 0) || !std::isfinite(f.quality[r]))
      throw InputError(file, layout::kQuality,
                       fmt::format("{} at {}", f.quality[r], where(frame_no, first_row + r, f.id[r])),
                       "finite scores >= 0");
  if (n > 1) {
    std::vector<std::int64_t> ids(f.id);
    std::sort(ids.begin(), ids.end());
    auto dup = std::adjacent_find(ids.begin(), ids.end());
    if (dup != ids.end())
      throw InputError(file, layout::kId,
                       fmt::format("particle id {} appears twice in frame {}", *dup, frame_no),
                       "each id at most once per frame");
  }
}

}  // namespace granflow::schema::detail
