#include <fmt/format.h>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "Layout.hpp"
#include "PartialFile.hpp"
#include "granflow/schema/Error.hpp"
#include "granflow/schema/Export.hpp"

namespace granflow::schema {

namespace L = layout;

namespace {
struct Item {
  const char* path;
  const char* number_type;
  int precision;
  int cols;  // 0: 1-D dataset
};

// A hyperslab DataItem selecting rows [first, first+n) of dataset `it` in `h5`.
std::string slab(const std::string& h5, const Item& it, std::uint64_t first, std::uint64_t n,
                 std::uint64_t total) {
  if (it.cols == 0)
    return fmt::format(
        "<DataItem ItemType=\"HyperSlab\" Dimensions=\"{n}\" Type=\"HyperSlab\">"
        "<DataItem Dimensions=\"3 1\" Format=\"XML\">{first} 1 {n}</DataItem>"
        "<DataItem Dimensions=\"{total}\" NumberType=\"{nt}\" Precision=\"{p}\" "
        "Format=\"HDF\">{h5}:{path}</DataItem>"
        "</DataItem>",
        fmt::arg("n", n), fmt::arg("first", first), fmt::arg("total", total), fmt::arg("nt", it.number_type),
        fmt::arg("p", it.precision), fmt::arg("h5", h5), fmt::arg("path", it.path));
  return fmt::format(
      "<DataItem ItemType=\"HyperSlab\" Dimensions=\"{n} {c}\" Type=\"HyperSlab\">"
      "<DataItem Dimensions=\"3 2\" Format=\"XML\">{first} 0 1 1 {n} {c}</DataItem>"
      "<DataItem Dimensions=\"{total} {c}\" NumberType=\"{nt}\" Precision=\"{p}\" "
      "Format=\"HDF\">{h5}:{path}</DataItem>"
      "</DataItem>",
      fmt::arg("n", n), fmt::arg("c", it.cols), fmt::arg("first", first), fmt::arg("total", total),
      fmt::arg("nt", it.number_type), fmt::arg("p", it.precision), fmt::arg("h5", h5),
      fmt::arg("path", it.path));
}

std::string xml_escape(const std::string& s) {
  std::string o;
  for (char c : s) switch (c) {
      case '&':
        o += "&amp;";
        break;
      case '<':
        o += "&lt;";
        break;
      case '>':
        o += "&gt;";
        break;
      case '"':
        o += "&quot;";
        break;
      default:
        o += c;
    }
  return o;
}
}  // namespace

void write_xdmf(const TrajectoryReader& r, const std::string& xdmf_path) {
  namespace fs = std::filesystem;
  const Metadata& m = r.metadata();
  const int A = axis_count(m.axes);
  fs::path dir = fs::absolute(fs::path(xdmf_path)).parent_path();
  std::string h5 = xml_escape(fs::relative(fs::absolute(r.path()), dir).generic_string());
  const std::uint64_t R = r.row_count();

  std::vector<std::pair<std::string, Item>> attrs;
  attrs.push_back({"id", {L::kId, "Int", 8, 0}});
  if (m.fields.velocity) attrs.push_back({"velocity", {L::kVelocity, "Float", 8, A}});
  if (m.fields.angular_velocity) attrs.push_back({"angular_velocity", {L::kAngularVelocity, "Float", 8, 3}});
  if (m.fields.diameter) attrs.push_back({"diameter", {L::kDiameter, "Float", 8, 0}});
  if (m.fields.flags) attrs.push_back({"flags", {L::kFlags, "UChar", 1, 0}});
  if (m.fields.uncertainty) attrs.push_back({"uncertainty", {L::kUncertainty, "Float", 4, A}});
  if (m.fields.quality) attrs.push_back({"quality", {L::kQuality, "Float", 4, 0}});
  const Item pos{L::kPosition, "Float", 8, A};

  const std::string tmp = xdmf_path + ".partial";
  // Whatever fails below (a write error, a damaged input frame), the half-written file goes.
  detail::RemoveUnlessKept guard(tmp);
  {
    errno = 0;
    std::ofstream o(tmp);
    if (!o) throw InputError(xdmf_path, "(output)", "cannot be created", "a writable path");
    o << "<?xml version=\"1.0\" ?>\n<!DOCTYPE Xdmf SYSTEM \"Xdmf.dtd\" []>\n<Xdmf Version=\"2.0\">\n "
         "<Domain>\n";
    o << "  <Grid Name=\"trajectories\" GridType=\"Collection\" CollectionType=\"Temporal\">\n";
    o << fmt::format("   <Information Name=\"source\" Value=\"{}\"/>\n", to_string(m.source));
    o << fmt::format("   <Information Name=\"units\" Value=\"{}\"/>\n", units_text(m));
    if (m.sheet)
      o << fmt::format(
          "   <Information Name=\"sheet\" Value=\"laser sheet at {} = {} {}, thickness {} {}; geometry X = "
          "x, "
          "Y = {}\"/>\n",
          unmeasured_axis(m.axes), m.sheet->position, m.length_unit, m.sheet->thickness, m.length_unit,
          m.axes == Axes::XZ ? 'z' : 'y');
    const auto& off = r.row_offsets();
    for (std::size_t i = 0; i < r.frame_count(); ++i) {
      const std::uint64_t first = off[i], n = off[i + 1] - off[i];
      if (n == 0) continue;  // XDMF readers do not accept empty grids
      o << fmt::format("   <Grid Name=\"frame_{}\" GridType=\"Uniform\">\n    <Time Value=\"{:.17g}\"/>\n", i,
                       r.times()[i]);
      o << fmt::format(
          "    <Topology TopologyType=\"Polyvertex\" NumberOfElements=\"{}\" NodesPerElement=\"1\"/>\n", n);
      o << fmt::format("    <Geometry GeometryType=\"{}\">{}</Geometry>\n", A == 3 ? "XYZ" : "XY",
                       slab(h5, pos, first, n, R));
      for (const auto& [name, it] : attrs)
        o << fmt::format("    <Attribute Name=\"{}\" AttributeType=\"{}\" Center=\"Node\">{}</Attribute>\n",
                         name, it.cols == 0 ? "Scalar" : "Vector", slab(h5, it, first, n, R));
      o << "   </Grid>\n";
    }
    o << "  </Grid>\n </Domain>\n</Xdmf>\n";
    o.flush();
    if (!o)
      throw RuntimeFailure(xdmf_path + ": writing failed: " +
                           (errno ? std::string(std::strerror(errno)) : std::string("stream error")) +
                           " (disk full or over the file-size limit?)");
  }
  std::filesystem::rename(tmp, xdmf_path);
  guard.keep();
}

}  // namespace granflow::schema
