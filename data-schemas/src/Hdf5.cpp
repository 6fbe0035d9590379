#include "Hdf5.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <mutex>

#include "granflow/schema/Error.hpp"

namespace granflow::schema::h5 {

namespace {
// HDF5 1.10 crashes in its exit handler when an H5Fclose failed: a full disk makes the close's flush fail,
// the half-closed file stays in HDF5's table of open files, and H5_term_library (atexit, or MPI_Finalize
// through an attribute on MPI_COMM_SELF) closes it again in H5F__close_cb: SIGSEGV, exit 139, right after
// the correct "No space left on device" message (a second H5Fclose crashes the same way). So the library
// is initialised here, before main and before MPI_Init (then no MPI_Finalize hook is installed), without
// its exit handler: every file granflow writes is closed explicitly (finished, or abandoned on an error),
// and the operating system reclaims the rest at exit.
[[maybe_unused]] const bool kLibraryWithoutExitHandler = [] {
  H5dont_atexit();
  H5open();
  return true;
}();
}  // namespace

void silence_errors() {
  static std::once_flag once;
  std::call_once(once, [] { H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr); });
}

namespace {
herr_t collect(unsigned n, const H5E_error2_t* err, void* data) {
  auto* out = static_cast<std::string*>(data);
  char maj[160] = "", min[160] = "";
  H5Eget_msg(err->maj_num, nullptr, maj, sizeof maj);
  H5Eget_msg(err->min_num, nullptr, min, sizeof min);
  if (!out->empty()) *out += "; ";
  std::string desc = err->desc ? err->desc : "";
  // The file driver's detail: "file write failed: time = ..., filename = ..., file descriptor = 3, errno =
  // 28, error message = 'No space left on device', buf = ..." -> "file write failed: No space left on device
  // (errno 28)".
  const auto e = desc.find(", errno = "), m = desc.find("error message = '"), t = desc.find(": time = ");
  if (e != std::string::npos && m != std::string::npos && t != std::string::npos && t < e) {
    const auto m0 = m + 17, m1 = desc.find('\'', m0);
    const std::string no = desc.substr(e + 10, desc.find(',', e + 10) - (e + 10));
    desc = desc.substr(0, t) + ": " + desc.substr(m0, m1 == std::string::npos ? std::string::npos : m1 - m0) +
           " (errno " + no + ")";
  }
  *out += desc;
  *out += " (";
  *out += min;
  *out += ")";
  (void)n;
  (void)maj;
  return 0;
}
}  // namespace

std::string error_stack(bool* checksum_mismatch) {
  std::string out;
  H5Ewalk2(H5E_DEFAULT, H5E_WALK_DOWNWARD, collect, &out);
  H5Eclear2(H5E_DEFAULT);
  // Fletcher32 on raw data ("data error detected by Fletcher32 checksum"), or a metadata checksum
  // ("incorrect metadata checksum after all read tries"), anywhere in the stack.
  if (checksum_mismatch)
    *checksum_mismatch =
        out.find("Fletcher32") != std::string::npos || out.find("checksum") != std::string::npos;
  if (out.empty()) return "no HDF5 error detail";
  // HDF5's file-driver details contain a newline ("time = ...\n, filename = ..."): one line per message.
  for (auto& c : out)
    if (c == '\n') c = ' ';
  // Keep the outermost and the innermost entries: what failed, and the detail that explains it.
  const auto first = out.find("; "), last = out.rfind("; ");
  if (first != std::string::npos && first != last)
    out = out.substr(0, first) + "; ...; " + out.substr(last + 2);
  return out;
}

void read_failed(const std::string& file, const std::string& dataset, const std::string& what) {
  bool checksum = false;
  const std::string stack = error_stack(&checksum);
  if (checksum)
    throw InputError(file, dataset,
                     fmt::format("checksum mismatch in {} of {} ({}): the file is damaged, its bytes are not "
                                 "those that were written",
                                 dataset, file, what),
                     "an intact copy of the file (copy it again, or rerun its producer)");
  throw InputError(file, dataset, fmt::format("{} cannot be read: {}", what, stack),
                   "readable data (file truncated or damaged?)");
}

void add_checksum(hid_t dcpl) {
  check(H5Pset_fletcher32(dcpl), "H5Pset_fletcher32");
}

hid_t check(hid_t status, const std::string& what) {
  if (status < 0) throw RuntimeFailure(what + ": " + error_stack());
  return status;
}

bool has_attribute(hid_t obj, const char* name) {
  return H5Aexists(obj, name) > 0;
}

namespace {
Handle scalar_space() {
  return dataspace(check(H5Screate(H5S_SCALAR), "H5Screate"));
}

// Fixed-length, null-padded UTF-8 strings of `size` bytes. Schema v1 stores no variable-length data:
// variable- length strings live in HDF5's global heap, whose reader in HDF5 1.10 overflows buffers on damaged
// files (found by tests/fuzz); fixed-length strings are read with plain bounds-checked copies.
Handle utf8_string_type(std::size_t size) {
  Handle t = datatype(check(H5Tcopy(H5T_C_S1), "H5Tcopy"));
  check(H5Tset_size(t.get(), std::max<std::size_t>(size, 1)), "H5Tset_size");
  check(H5Tset_strpad(t.get(), H5T_STR_NULLPAD), "H5Tset_strpad");
  check(H5Tset_cset(t.get(), H5T_CSET_UTF8), "H5Tset_cset");
  return t;
}

Handle recreate(hid_t obj, const char* name, hid_t type, hid_t space) {
  if (has_attribute(obj, name)) check(H5Adelete(obj, name), std::string("deleting attribute ") + name);
  return attribute(check(H5Acreate2(obj, name, type, space, H5P_DEFAULT, H5P_DEFAULT),
                         std::string("creating attribute ") + name));
}

template <class T>
void write_number(hid_t obj, const char* name, T value) {
  Handle space = scalar_space();
  Handle a = recreate(obj, name, native<T>(), space.get());
  check(H5Awrite(a.get(), native<T>(), &value), std::string("writing attribute ") + name);
}

template <class T>
bool read_number(hid_t obj, const char* name, T& value, H5T_class_t want) {
  if (!has_attribute(obj, name)) return false;
  Handle a = attribute(check(H5Aopen(obj, name, H5P_DEFAULT), std::string("opening attribute ") + name));
  Handle t = datatype(check(H5Aget_type(a.get()), "H5Aget_type"));
  Handle s = dataspace(check(H5Aget_space(a.get()), "H5Aget_space"));
  if (H5Tget_class(t.get()) != want || H5Sget_simple_extent_npoints(s.get()) != 1)
    throw RuntimeFailure(std::string("attribute ") + name + " is not a scalar " +
                         (want == H5T_FLOAT ? "floating-point number" : "integer"));
  check(H5Aread(a.get(), native<T>(), &value), std::string("reading attribute ") + name);
  return true;
}
}  // namespace

void write_attribute(hid_t obj, const char* name, const std::string& value) {
  Handle t = utf8_string_type(value.size());
  Handle space = scalar_space();
  Handle a = recreate(obj, name, t.get(), space.get());
  std::string buf = value.empty() ? std::string(1, '\0') : value;
  check(H5Awrite(a.get(), t.get(), buf.data()), std::string("writing attribute ") + name);
}

void write_attribute(hid_t obj, const char* name, const std::vector<std::string>& values) {
  std::size_t len = 1;
  for (const auto& v : values) len = std::max(len, v.size());
  Handle t = utf8_string_type(len);
  hsize_t n = values.size();
  Handle space = dataspace(check(H5Screate_simple(1, &n, nullptr), "H5Screate_simple"));
  Handle a = recreate(obj, name, t.get(), space.get());
  std::string buf(len * values.size(), '\0');
  for (std::size_t i = 0; i < values.size(); ++i) buf.replace(i * len, values[i].size(), values[i]);
  if (!values.empty())
    check(H5Awrite(a.get(), t.get(), buf.data()), std::string("writing attribute ") + name);
}

void write_attribute(hid_t obj, const char* name, double value) {
  write_number(obj, name, value);
}
void write_attribute(hid_t obj, const char* name, std::int64_t value) {
  write_number(obj, name, value);
}

bool read_attribute(hid_t obj, const char* name, double& value) {
  return read_number(obj, name, value, H5T_FLOAT);
}
bool read_attribute(hid_t obj, const char* name, std::int64_t& value) {
  return read_number(obj, name, value, H5T_INTEGER);
}

namespace {
std::vector<std::string> read_strings(hid_t obj, const char* name, bool scalar_only) {
  Handle a = attribute(check(H5Aopen(obj, name, H5P_DEFAULT), std::string("opening attribute ") + name));
  Handle ft = datatype(check(H5Aget_type(a.get()), "H5Aget_type"));
  Handle s = dataspace(check(H5Aget_space(a.get()), "H5Aget_space"));
  if (H5Tget_class(ft.get()) != H5T_STRING)
    throw RuntimeFailure(std::string("attribute ") + name + " is not a string");
  hssize_t n = H5Sget_simple_extent_npoints(s.get());
  if (n < 0 || (scalar_only && n != 1))
    throw RuntimeFailure(std::string("attribute ") + name + " is not a single string");
  std::vector<std::string> out;
  if (n == 0) return out;
  if (H5Tis_variable_str(ft.get()) != 0)
    throw RuntimeFailure(std::string("attribute ") + name +
                         " is a variable-length string (schema v1 stores fixed-length strings only)");
  const std::size_t len = H5Tget_size(ft.get());
  if (len == 0 || len > (std::size_t{1} << 26) || static_cast<std::size_t>(n) > (std::size_t{1} << 26) / len)
    throw RuntimeFailure(std::string("attribute ") + name + " has an implausible string size");
  Handle t = utf8_string_type(len);
  check(H5Tset_cset(t.get(), H5Tget_cset(ft.get())), "H5Tset_cset");  // ASCII or UTF-8, as stored
  std::vector<char> buf(len * static_cast<std::size_t>(n), '\0');
  check(H5Aread(a.get(), t.get(), buf.data()), std::string("reading attribute ") + name);
  for (hssize_t i = 0; i < n; ++i) {
    const char* p = buf.data() + static_cast<std::size_t>(i) * len;
    std::size_t l = 0;
    while (l < len && p[l] != '\0') ++l;
    out.emplace_back(p, l);
  }
  return out;
}
}  // namespace

bool read_attribute(hid_t obj, const char* name, std::string& value) {
  if (!has_attribute(obj, name)) return false;
  value = read_strings(obj, name, true).front();
  return true;
}

bool read_attribute(hid_t obj, const char* name, std::vector<std::string>& values) {
  if (!has_attribute(obj, name)) return false;
  values = read_strings(obj, name, false);
  return true;
}

bool has_link(hid_t loc, const char* path) {
  // Check each component so that a missing group is not an error.
  std::string p(path), partial;
  std::size_t start = (p.size() && p[0] == '/') ? 1 : 0;
  if (start) partial = "/";
  while (start <= p.size()) {
    std::size_t end = p.find('/', start);
    if (end == std::string::npos) end = p.size();
    partial += p.substr(start, end - start);
    if (H5Lexists(loc, partial.c_str(), H5P_DEFAULT) <= 0) return false;
    partial += "/";
    start = end + 1;
  }
  return true;
}

std::vector<hsize_t> shape(hid_t dset) {
  Handle s = dataspace(check(H5Dget_space(dset), "H5Dget_space"));
  int rank = H5Sget_simple_extent_ndims(s.get());
  if (rank < 0) throw RuntimeFailure("dataspace has no rank: " + error_stack());
  std::vector<hsize_t> dims(static_cast<std::size_t>(rank));
  if (rank > 0) H5Sget_simple_extent_dims(s.get(), dims.data(), nullptr);
  return dims;
}

H5T_class_t type_class(hid_t dset) {
  Handle t = datatype(check(H5Dget_type(dset), "H5Dget_type"));
  return H5Tget_class(t.get());
}

}  // namespace granflow::schema::h5
