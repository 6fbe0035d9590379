// The statistics file, schema granflow.stats v1 (data-schemas/stats.md is the human version of this file):
// every table is a group holding one float64 1-D dataset per column, in contiguous storage.
#include "granflow/schema/StatsFile.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <chrono>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <set>
#include <utility>

#include "Hdf5.hpp"
#include "granflow/schema/Error.hpp"
#include "granflow/schema/Version.hpp"

namespace granflow::schema {

using h5::check;
using h5::Handle;

namespace {

// Every name of schema granflow.stats v1 (stats.md).
constexpr const char* kAttrSchema = "schema";
constexpr const char* kAttrVersion = "schema_version";
constexpr const char* kAttrSoftwareVersion = "software_version";
constexpr const char* kAttrCreated = "created_utc";
constexpr const char* kAttrConfiguration = "configuration";
constexpr const char* kAttrInputs = "inputs";
constexpr const char* kAttrLabels = "labels";
constexpr const char* kAttrDescription = "description";
constexpr const char* kAttrAvailable = "available";
constexpr const char* kAttrReason = "unavailable_reason";
constexpr const char* kAttrColumns = "columns";
constexpr const char* kAttrUnit = "unit";

// Table attributes the writer sets itself; a table's own text or numbers may not use these names.
bool reserved(const std::string& name) {
  return name == kAttrDescription || name == kAttrAvailable || name == kAttrReason || name == kAttrColumns;
}

// The most values one column may hold when read (2 GiB of float64): a damaged file cannot make the reader
// allocate without bound.
constexpr hsize_t kMaxColumnLength = hsize_t{1} << 28;
// The most groups one file may hold when read.
constexpr std::size_t kMaxGroups = 1000000;

std::string utc_now() {
  std::time_t t = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

// "inputs/sim/layers" from "inputs/sim/layers" or "/inputs/sim/layers"; refuses empty components, "." and
// "..", control characters and the root itself. `what` names the thing in the error ("table path").
std::string normalise_path(const std::string& file, const std::string& what, const std::string& path) {
  const std::string allowed =
      "a group path such as inputs/<label>/layers: non-empty components separated by '/', no '.' or '..', "
      "no control characters";
  std::string p = path;
  if (!p.empty() && p.front() == '/') p.erase(0, 1);
  if (p.empty()) throw InputError(file, what, "'" + path + "'", allowed);
  std::size_t start = 0;
  while (start <= p.size()) {
    std::size_t end = p.find('/', start);
    if (end == std::string::npos) end = p.size();
    const std::string c = p.substr(start, end - start);
    if (c.empty() || c == "." || c == "..") throw InputError(file, what, "'" + path + "'", allowed);
    start = end + 1;
  }
  for (unsigned char ch : p)
    if (ch < 0x20 || ch == 0x7f)
      throw InputError(file, what, "'" + path + "' has a control character", allowed);
  return p;
}

// A single name (a column, an attribute, a label): non-empty, no '/', not "." or "..", no control character.
void check_name(const std::string& file, const std::string& what, const std::string& name) {
  bool ok = !name.empty() && name != "." && name != ".." && name.find('/') == std::string::npos;
  for (unsigned char ch : name) ok = ok && ch >= 0x20 && ch != 0x7f;
  if (!ok)
    throw InputError(file, what, "'" + name + "'", "a non-empty name without '/' or control characters");
}

// Is `prefix` equal to `path` or one of its parent groups?
bool is_group_prefix(const std::string& prefix, const std::string& path) {
  return path == prefix || (path.size() > prefix.size() && path.compare(0, prefix.size(), prefix) == 0 &&
                            path[prefix.size()] == '/');
}

}  // namespace

StatsColumn& StatsTable::add(std::string name, std::string unit, std::vector<double> values) {
  columns.push_back(StatsColumn{std::move(name), std::move(unit), std::move(values)});
  return columns.back();
}

const StatsColumn* StatsTable::find(const std::string& name) const {
  for (const auto& c : columns)
    if (c.name == name) return &c;
  return nullptr;
}

const StatsTable* StatsContent::find(const std::string& path) const {
  const std::string p = !path.empty() && path.front() == '/' ? path.substr(1) : path;
  for (const auto& t : tables)
    if (t.path == p) return &t;
  return nullptr;
}

// ---------------------------------------------------------------------------------------------------------
// Writer

struct StatsWriter::Impl {
  std::string path, partial;
  StatsMetadata meta;
  Handle file;
  std::set<std::string> tables;   // normalised paths of the tables written so far
  std::set<std::string> columns;  // normalised paths of their column datasets
  bool finished = false;

  void abandon() noexcept {
    try {
      file.reset();
    } catch (...) {
    }
    std::error_code ec;
    std::filesystem::remove(partial, ec);
  }

  // Refuses a table at `p` that collides with what is already in the file: the same table twice, a table
  // inside another table's column, or a column where another table's group is.
  void check_conflicts(const std::string& p, const StatsTable& t) const {
    if (tables.count(p))
      throw InputError(path, "table " + p, "written twice", "one table per path (each path written once)");
    for (const auto& c : columns)
      if (is_group_prefix(c, p))
        throw InputError(path, "table " + p, "lies inside column dataset " + c + " of another table",
                         "a path that no column occupies");
    for (const auto& c : t.columns) {
      const std::string q = p + "/" + c.name;
      auto it = tables.lower_bound(q);
      if (it != tables.end() && is_group_prefix(q, *it))
        throw InputError(path, "table " + p + ", column " + c.name, "collides with the group of table " + *it,
                         "column names that no other table's group uses");
    }
  }
};

StatsWriter::StatsWriter(std::string path, StatsMetadata metadata) : impl_(new Impl) {
  h5::silence_errors();
  auto& I = *impl_;
  try {
    I.path = std::move(path);
    I.partial = I.path + ".partial";
    I.meta = std::move(metadata);
    if (I.path.empty()) throw InputError("", "stats file path", "empty", "a file path such as out/stats.h5");
    if (I.meta.labels.size() != I.meta.inputs.size())
      throw InputError(I.path, "labels",
                       fmt::format("{} labels for {} inputs", I.meta.labels.size(), I.meta.inputs.size()),
                       "one label per input, in the same order");
    std::set<std::string> seen;
    for (const auto& l : I.meta.labels) {
      check_name(I.path, "label", l);
      if (!seen.insert(l).second)
        throw InputError(I.path, "labels", "'" + l + "' given twice", "a distinct label per input");
    }
    {
      std::error_code ec;
      const auto dir = std::filesystem::path(I.path).parent_path();
      if (!dir.empty() && !std::filesystem::is_directory(dir, ec))
        throw InputError(I.path, "(output)", "directory " + dir.string() + " does not exist",
                         "a path in an existing directory");
      if (std::filesystem::is_directory(I.path, ec))
        throw InputError(I.path, "(output)", "is a directory", "a file path such as out/stats.h5");
    }
    I.meta.software_version = version();
    I.meta.created_utc = utc_now();

    // Serial file driver (sec2): no MPI needed even though HDF5 is built for MPI. HDF5 1.8 format or later:
    // attributes larger than 64 KiB (a long configuration) are stored densely.
    Handle fapl = h5::plist(check(H5Pcreate(H5P_FILE_ACCESS), "H5Pcreate"));
    check(H5Pset_libver_bounds(fapl.get(), H5F_LIBVER_V18, H5F_LIBVER_LATEST), "H5Pset_libver_bounds");
    hid_t f = H5Fcreate(I.partial.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, fapl.get());
    if (f < 0)
      throw InputError(I.partial, "(output)", "cannot be created: " + h5::error_stack(),
                       "a writable path in an existing directory");
    I.file = h5::file(f);
    const hid_t F = I.file.get();
    h5::write_attribute(F, kAttrSchema, std::string(kStatsSchemaName));
    h5::write_attribute(F, kAttrVersion, std::int64_t{kStatsSchemaVersion});
    h5::write_attribute(F, kAttrSoftwareVersion, I.meta.software_version);
    h5::write_attribute(F, kAttrCreated, I.meta.created_utc);
    h5::write_attribute(F, kAttrConfiguration, I.meta.configuration);
    h5::write_attribute(F, kAttrInputs, I.meta.inputs);
    h5::write_attribute(F, kAttrLabels, I.meta.labels);
  } catch (...) {
    impl_->abandon();
    delete impl_;
    impl_ = nullptr;
    throw;
  }
}

StatsWriter::~StatsWriter() {
  if (!impl_) return;
  if (!impl_->finished) impl_->abandon();
  delete impl_;
}

void StatsWriter::write(const StatsTable& table) {
  auto& I = *impl_;
  if (I.finished) throw RuntimeFailure(I.path + ": StatsWriter::write after finish()");
  const std::string p = normalise_path(I.path, "table path", table.path);

  // Validate everything before touching the file.
  std::set<std::string> names;
  for (const auto& c : table.columns) {
    check_name(I.path, "table " + p + ", column name", c.name);
    if (!names.insert(c.name).second)
      throw InputError(I.path, "table " + p + ", column " + c.name, "appears twice", "distinct column names");
    if (c.unit.empty())
      throw InputError(I.path, "table " + p + ", column " + c.name + ", unit", "empty",
                       "a unit such as d, tau, d/tau, 1/tau, d^2, 1/d^3, or 1 for pure numbers and counts");
  }
  if (!table.columns.empty()) {
    const auto& first = table.columns.front();
    for (const auto& c : table.columns)
      if (c.values.size() != first.values.size())
        throw InputError(I.path, "table " + p + ", column " + c.name,
                         fmt::format("{} values", c.values.size()),
                         fmt::format("{} values, like column {} (the columns of a table have equal lengths)",
                                     first.values.size(), first.name));
  }
  if (!table.available) {
    if (table.unavailable_reason.empty())
      throw InputError(I.path, "table " + p + ", unavailable_reason", "empty",
                       "the reason the statistic is unavailable (e.g. the axis the file does not measure)");
    for (const auto& c : table.columns)
      if (!c.values.empty())
        throw InputError(I.path, "table " + p + ", column " + c.name,
                         fmt::format("{} values in an unavailable table", c.values.size()),
                         "no values (an unavailable statistic is never written as numbers)");
  }
  for (const auto& [k, v] : table.text) {
    check_name(I.path, "table " + p + ", attribute name", k);
    if (reserved(k))
      throw InputError(I.path, "table " + p + ", text attribute " + k, "uses a reserved name",
                       "a name other than description, available, unavailable_reason, columns");
  }
  for (const auto& [k, v] : table.numbers) {
    check_name(I.path, "table " + p + ", attribute name", k);
    if (reserved(k))
      throw InputError(I.path, "table " + p + ", numeric attribute " + k, "uses a reserved name",
                       "a name other than description, available, unavailable_reason, columns");
    if (table.text.count(k))
      throw InputError(I.path, "table " + p + ", attribute " + k, "is both a text and a numeric attribute",
                       "one attribute per name");
  }
  I.check_conflicts(p, table);

  const std::string where = I.partial + ", table " + p;
  Handle g;
  if (h5::has_link(I.file.get(), p.c_str())) {
    // Created earlier as the parent group of another table.
    g = h5::group(check(H5Gopen2(I.file.get(), p.c_str(), H5P_DEFAULT), "opening group " + where));
  } else {
    Handle lcpl = h5::plist(check(H5Pcreate(H5P_LINK_CREATE), "H5Pcreate"));
    check(H5Pset_create_intermediate_group(lcpl.get(), 1), "H5Pset_create_intermediate_group");
    // Track creation order so that tools can list the columns in the order they were written.
    Handle gcpl = h5::plist(check(H5Pcreate(H5P_GROUP_CREATE), "H5Pcreate"));
    check(H5Pset_link_creation_order(gcpl.get(), H5P_CRT_ORDER_TRACKED | H5P_CRT_ORDER_INDEXED),
          "H5Pset_link_creation_order");
    g = h5::group(check(H5Gcreate2(I.file.get(), p.c_str(), lcpl.get(), gcpl.get(), H5P_DEFAULT),
                        "creating group " + where));
  }
  const hid_t G = g.get();
  h5::write_attribute(G, kAttrDescription, table.description);
  h5::write_attribute(G, kAttrAvailable, std::int64_t{table.available ? 1 : 0});
  if (!table.available) h5::write_attribute(G, kAttrReason, table.unavailable_reason);
  std::vector<std::string> order;
  for (const auto& c : table.columns) order.push_back(c.name);
  h5::write_attribute(G, kAttrColumns, order);
  for (const auto& [k, v] : table.text) h5::write_attribute(G, k.c_str(), v);
  for (const auto& [k, v] : table.numbers) h5::write_attribute(G, k.c_str(), v);

  for (const auto& c : table.columns) {
    // Contiguous, uncompressed: tables are small (at most some 10^4 values), and any HDF5 reader, with or
    // without filters, reads them.
    hsize_t n = c.values.size();
    Handle space = h5::dataspace(check(H5Screate_simple(1, &n, nullptr), "H5Screate_simple"));
    Handle d = h5::dataset(check(
        H5Dcreate2(G, c.name.c_str(), H5T_IEEE_F64LE, space.get(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT),
        "creating column " + c.name + " in " + where));
    if (n > 0)
      check(H5Dwrite(d.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, c.values.data()),
            "writing column " + c.name + " in " + where);
    h5::write_attribute(d.get(), kAttrUnit, c.unit);
    I.columns.insert(p + "/" + c.name);
  }
  I.tables.insert(p);
}

void StatsWriter::finish() {
  auto& I = *impl_;
  if (I.finished) return;
  I.finished = true;
  try {
    check(H5Fflush(I.file.get(), H5F_SCOPE_GLOBAL), "flushing " + I.partial);
    check(H5Fclose(I.file.release()), "closing " + I.partial);
    std::error_code ec;
    std::filesystem::rename(I.partial, I.path, ec);
    if (ec) throw RuntimeFailure("renaming " + I.partial + " to " + I.path + ": " + ec.message());
  } catch (...) {
    I.abandon();
    throw;
  }
}

// ---------------------------------------------------------------------------------------------------------
// Reader

namespace {

struct Reader {
  std::string path;
  Handle file;

  [[noreturn]] void bad(const std::string& field, const std::string& value,
                        const std::string& allowed) const {
    throw InputError(path, field, value, allowed);
  }

  // A required attribute of `obj`; `field` names it in errors.
  template <class T>
  T attr(hid_t obj, const std::string& field, const char* name, const std::string& allowed) const {
    T v{};
    bool have = false;
    try {
      have = h5::read_attribute(obj, name, v);
    } catch (const RuntimeFailure& e) {
      bad(field, e.what(), allowed);
    }
    if (!have) bad(field, "missing", allowed);
    return v;
  }

  StatsTable table(const std::string& p, hid_t g) const {
    StatsTable t;
    t.path = p;
    const std::string f = "table " + p;
    t.description = attr<std::string>(g, f + ", attribute description", kAttrDescription, "a string");
    const auto avail =
        attr<std::int64_t>(g, f + ", attribute available", kAttrAvailable, "the integer 0 or 1");
    if (avail != 0 && avail != 1) bad(f + ", attribute available", std::to_string(avail), "0 or 1");
    t.available = avail == 1;
    if (!t.available)
      t.unavailable_reason = attr<std::string>(g, f + ", attribute unavailable_reason", kAttrReason,
                                               "the reason (required when available = 0)");
    const auto order = attr<std::vector<std::string>>(g, f + ", attribute columns", kAttrColumns,
                                                      "the list of column names (strings)");

    // Text and numeric attributes: everything that is not reserved.
    std::vector<std::string> names;
    hsize_t idx = 0;
    auto collect = [](hid_t, const char* name, const H5A_info_t*, void* data) -> herr_t {
      static_cast<std::vector<std::string>*>(data)->emplace_back(name);
      return 0;
    };
    if (H5Aiterate2(g, H5_INDEX_NAME, H5_ITER_INC, &idx, collect, &names) < 0)
      bad(f, "its attributes cannot be listed: " + h5::error_stack(), "an intact file");
    for (const auto& n : names) {
      if (reserved(n)) continue;
      Handle a = h5::attribute(H5Aopen(g, n.c_str(), H5P_DEFAULT));
      if (!a) bad(f + ", attribute " + n, "cannot be opened: " + h5::error_stack(), "an intact file");
      Handle type = h5::datatype(H5Aget_type(a.get()));
      const H5T_class_t cls = type ? H5Tget_class(type.get()) : H5T_NO_CLASS;
      a.reset();
      try {
        if (cls == H5T_STRING) {
          h5::read_attribute(g, n.c_str(), t.text[n]);
        } else if (cls == H5T_FLOAT) {
          h5::read_attribute(g, n.c_str(), t.numbers[n]);
        } else if (cls == H5T_INTEGER) {
          std::int64_t v = 0;
          h5::read_attribute(g, n.c_str(), v);
          t.numbers[n] = static_cast<double>(v);
        } else {
          bad(f + ", attribute " + n, "has neither string nor numeric type",
              "a fixed-length string or a scalar number");
        }
      } catch (const RuntimeFailure& e) {
        bad(f + ", attribute " + n, e.what(), "a fixed-length string or a scalar number");
      }
    }

    // Columns, in the order the `columns` attribute gives.
    std::set<std::string> seen;
    for (const auto& c : order) {
      const std::string cf = f + ", column " + c;
      if (c.empty() || c.find('/') != std::string::npos || !seen.insert(c).second)
        bad(f + ", attribute columns", "lists '" + c + "' (empty, nested or twice)", "distinct column names");
      if (H5Lexists(g, c.c_str(), H5P_DEFAULT) <= 0)
        bad(cf, "missing (listed in the columns attribute)", "a float64 1-D dataset per listed column");
      Handle d = h5::dataset(H5Dopen2(g, c.c_str(), H5P_DEFAULT));
      if (!d) bad(cf, "cannot be opened: " + h5::error_stack(), "a float64 1-D dataset (file damaged?)");
      std::vector<hsize_t> dims;
      H5T_class_t cls = H5T_NO_CLASS;
      try {
        dims = h5::shape(d.get());
        cls = h5::type_class(d.get());
      } catch (const RuntimeFailure& e) {
        bad(cf, e.what(), "a float64 1-D dataset (file damaged?)");
      }
      if (cls != H5T_FLOAT) bad(cf, "is not floating point", "float64 values");
      if (dims.size() != 1) bad(cf, fmt::format("has rank {}", dims.size()), "a 1-D dataset");
      if (dims[0] > kMaxColumnLength)
        bad(cf, fmt::format("claims {} values", dims[0]), fmt::format("at most {} values", kMaxColumnLength));
      StatsColumn col;
      col.name = c;
      col.unit =
          attr<std::string>(d.get(), cf + ", attribute unit", kAttrUnit, "the column's unit (a string)");
      col.values.resize(dims[0]);
      if (dims[0] > 0 &&
          H5Dread(d.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, col.values.data()) < 0)
        bad(cf, "cannot be read: " + h5::error_stack(), "readable data (file truncated or damaged?)");
      if (!t.columns.empty() && col.values.size() != t.columns.front().values.size())
        bad(cf, fmt::format("{} values", col.values.size()),
            fmt::format("{} values, like column {} (equal-length columns)", t.columns.front().values.size(),
                        t.columns.front().name));
      if (!t.available && !col.values.empty())
        bad(cf, fmt::format("{} values in an unavailable table", col.values.size()),
            "no values where available = 0");
      t.columns.push_back(std::move(col));
    }
    return t;
  }
};

}  // namespace

StatsContent read_stats(const std::string& path) {
  h5::silence_errors();
  Reader R;
  R.path = path;
  {
    std::error_code ec;
    if (!std::filesystem::exists(path, ec)) R.bad("(file)", "does not exist", "an existing stats file (.h5)");
    if (std::filesystem::is_directory(path, ec)) R.bad("(file)", "is a directory", "a stats file (.h5)");
    std::ifstream probe(path, std::ios::binary);
    if (!probe) R.bad("(file)", "cannot be read (permissions?)", "a readable file");
  }
  const std::string what_file = "an HDF5 statistics file written by granflow compare (schema granflow.stats)";
  if (H5Fis_hdf5(path.c_str()) <= 0) {
    h5::error_stack();
    R.bad("(file)", "is not an HDF5 file (no HDF5 signature)", what_file);
  }
  hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f < 0) {
    const std::string stack = h5::error_stack();
    if (stack.find("truncated") != std::string::npos)
      R.bad("(file)", "is truncated: " + stack,
            "a complete HDF5 file (copy it again, or rerun granflow compare)");
    R.bad("(file)", "cannot be opened as HDF5: " + stack, "an intact HDF5 file");
  }
  R.file = h5::file(f);
  StatsContent out;
  try {
    const hid_t F = R.file.get();
    const auto schema =
        R.attr<std::string>(F, "attribute schema", kAttrSchema,
                            std::string(kStatsSchemaName) + " (is this a granflow stats file?)");
    if (schema != kStatsSchemaName)
      R.bad("attribute schema", "'" + schema + "'",
            std::string(kStatsSchemaName) + " (this is another kind of granflow file)");
    const auto v =
        R.attr<std::int64_t>(F, "attribute schema_version", kAttrVersion, "an integer schema version");
    if (v > kStatsSchemaVersion)
      R.bad("attribute schema_version", std::to_string(v),
            fmt::format("up to {}: the file was written by a newer granflow; upgrade granflow to read it",
                        kStatsSchemaVersion));
    if (v < 1) R.bad("attribute schema_version", std::to_string(v), "1");
    out.schema_version = static_cast<int>(v);
    auto& m = out.metadata;
    m.software_version =
        R.attr<std::string>(F, "attribute software_version", kAttrSoftwareVersion, "the granflow version");
    m.created_utc = R.attr<std::string>(F, "attribute created_utc", kAttrCreated, "an ISO 8601 time");
    m.configuration =
        R.attr<std::string>(F, "attribute configuration", kAttrConfiguration, "the compare configuration");
    m.inputs = R.attr<std::vector<std::string>>(F, "attribute inputs", kAttrInputs, "a list of input files");
    m.labels = R.attr<std::vector<std::string>>(F, "attribute labels", kAttrLabels, "one label per input");
    if (m.labels.size() != m.inputs.size())
      R.bad("attribute labels", fmt::format("{} labels for {} inputs", m.labels.size(), m.inputs.size()),
            "one label per input");

    // Every group, visited once each (HDF5 follows hard links only, and each object once), in name order;
    // a group with an `available` attribute is a table, one without attributes is a parent group.
    struct Visit {
      std::vector<std::string> groups;
      bool too_many = false;
    } visit;
    auto cb = [](hid_t, const char* name, const H5O_info_t* info, void* data) -> herr_t {
      auto* v = static_cast<Visit*>(data);
      if (info->type != H5O_TYPE_GROUP || std::string(name) == ".") return 0;
      if (v->groups.size() >= kMaxGroups) {
        v->too_many = true;
        return 1;
      }
      v->groups.emplace_back(name);
      return 0;
    };
    if (H5Ovisit(F, H5_INDEX_NAME, H5_ITER_INC, cb, &visit) < 0)  // HDF5 1.8 API (Debian's default)
      R.bad("(file)", "its groups cannot be listed: " + h5::error_stack(), "an intact file (damaged?)");
    if (visit.too_many) R.bad("(file)", "holds too many groups", fmt::format("at most {}", kMaxGroups));
    for (const auto& name : visit.groups) {
      Handle g = h5::group(H5Gopen2(F, name.c_str(), H5P_DEFAULT));
      if (!g) R.bad("group " + name, "cannot be opened: " + h5::error_stack(), "an intact file (damaged?)");
      if (!h5::has_attribute(g.get(), kAttrAvailable)) {
        for (const char* a : {kAttrDescription, kAttrColumns})
          if (h5::has_attribute(g.get(), a))
            R.bad("table " + name + ", attribute available", "missing", "the integer 0 or 1 on every table");
        continue;
      }
      out.tables.push_back(R.table(name, g.get()));
    }
  } catch (const RuntimeFailure& e) {
    R.bad("(file)", e.what(), "an intact granflow stats file");
  }
  std::sort(out.tables.begin(), out.tables.end(),
            [](const StatsTable& a, const StatsTable& b) { return a.path < b.path; });
  return out;
}

}  // namespace granflow::schema
