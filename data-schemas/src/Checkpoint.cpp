#include "granflow/schema/Checkpoint.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <chrono>
#include <ctime>
#include <filesystem>

#include "Hdf5.hpp"
#include "granflow/schema/Error.hpp"
#include "granflow/schema/Version.hpp"

namespace granflow::schema {

using h5::check;
using h5::Handle;

namespace {
constexpr const char* kName = "granflow.checkpoint";
constexpr std::int64_t kVersion = 1;
constexpr hsize_t kChunkValues = 1 << 16;  // values per checksummed chunk of an array

std::string now_utc() {
  std::time_t t = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

template <class T>
void write_array(hid_t file, const std::string& name, const std::vector<T>& v, hid_t file_type) {
  hsize_t n = v.size();
  Handle space = h5::dataspace(check(H5Screate_simple(1, &n, nullptr), "H5Screate_simple"));
  Handle lcpl = h5::plist(check(H5Pcreate(H5P_LINK_CREATE), "H5Pcreate"));
  check(H5Pset_create_intermediate_group(lcpl.get(), 1), "H5Pset_create_intermediate_group");
  const std::string path = "/arrays/" + name;
  // Chunked, so that every chunk carries a Fletcher32 checksum: a damaged checkpoint is refused, never
  // resumed into another trajectory (checkpoint.md).
  Handle dcpl = h5::plist(check(H5Pcreate(H5P_DATASET_CREATE), "H5Pcreate"));
  if (n > 0) {
    const hsize_t chunk = std::min<hsize_t>(n, kChunkValues);
    check(H5Pset_chunk(dcpl.get(), 1, &chunk), "H5Pset_chunk");
    h5::add_checksum(dcpl.get());
  }
  Handle d = h5::dataset(
      check(H5Dcreate2(file, path.c_str(), file_type, space.get(), lcpl.get(), dcpl.get(), H5P_DEFAULT),
            "creating checkpoint array " + name));
  if (n)
    check(H5Dwrite(d.get(), h5::native<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()),
          "writing checkpoint array " + name);
}
}  // namespace

struct CheckpointWriter::Impl {
  std::string path, partial;
  Handle file;
  bool committed = false;
};

CheckpointWriter::CheckpointWriter(std::string path, std::string producer) : impl_(std::make_unique<Impl>()) {
  h5::silence_errors();
  impl_->path = std::move(path);
  impl_->partial = impl_->path + ".partial";
  // HDF5 1.8 format or later: object headers (the scalars live in their attributes) carry checksums too.
  Handle fapl = h5::plist(check(H5Pcreate(H5P_FILE_ACCESS), "H5Pcreate"));
  check(H5Pset_libver_bounds(fapl.get(), H5F_LIBVER_V18, H5F_LIBVER_LATEST), "H5Pset_libver_bounds");
  hid_t f = H5Fcreate(impl_->partial.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, fapl.get());
  if (f < 0)
    throw InputError(impl_->partial, "(checkpoint)", "cannot be created: " + h5::error_stack(),
                     "a writable path");
  impl_->file = h5::file(f);
  h5::write_attribute(f, "schema", std::string(kName));
  h5::write_attribute(f, "schema_version", kVersion);
  h5::write_attribute(f, "complete", std::int64_t{0});
  h5::write_attribute(f, "producer", producer);
  h5::write_attribute(f, "created_utc", now_utc());
  h5::write_attribute(f, "software_version", std::string(version()));
}

CheckpointWriter::~CheckpointWriter() {
  if (!impl_ || impl_->committed) return;
  impl_->file.reset();
  std::error_code ec;
  std::filesystem::remove(impl_->partial, ec);
}

void CheckpointWriter::put(const std::string& n, const std::vector<double>& v) {
  write_array(impl_->file.get(), n, v, H5T_IEEE_F64LE);
}
void CheckpointWriter::put(const std::string& n, const std::vector<std::int64_t>& v) {
  write_array(impl_->file.get(), n, v, H5T_STD_I64LE);
}
void CheckpointWriter::put(const std::string& n, const std::vector<std::uint64_t>& v) {
  write_array(impl_->file.get(), n, v, H5T_STD_U64LE);
}
void CheckpointWriter::put(const std::string& n, const std::vector<std::uint32_t>& v) {
  write_array(impl_->file.get(), n, v, H5T_STD_U32LE);
}
void CheckpointWriter::put(const std::string& n, const std::vector<std::uint8_t>& v) {
  write_array(impl_->file.get(), n, v, H5T_STD_U8LE);
}
void CheckpointWriter::scalar(const std::string& n, double v) {
  h5::write_attribute(impl_->file.get(), ("v_" + n).c_str(), v);
}
void CheckpointWriter::scalar(const std::string& n, std::int64_t v) {
  h5::write_attribute(impl_->file.get(), ("v_" + n).c_str(), v);
}
void CheckpointWriter::text(const std::string& n, const std::string& v) {
  h5::write_attribute(impl_->file.get(), ("v_" + n).c_str(), v);
}

void CheckpointWriter::commit() {
  auto& I = *impl_;
  h5::write_attribute(I.file.get(), "complete", std::int64_t{1});
  check(H5Fflush(I.file.get(), H5F_SCOPE_GLOBAL), "flushing " + I.partial);
  check(H5Fclose(I.file.release()), "closing " + I.partial);
  std::filesystem::rename(I.partial, I.path);
  I.committed = true;
}

struct CheckpointReader::Impl {
  std::string path;
  Handle file;
  [[noreturn]] void bad(const std::string& field, const std::string& value,
                        const std::string& allowed) const {
    throw InputError(path, field, value, allowed);
  }
  template <class T>
  std::vector<T> array(const std::string& name, H5T_class_t cls, std::size_t size) const {
    const std::string p = "/arrays/" + name;
    if (!h5::has_link(file.get(), p.c_str())) bad(p, "missing", "a complete granflow checkpoint");
    Handle d = h5::dataset(H5Dopen2(file.get(), p.c_str(), H5P_DEFAULT));
    if (!d) bad(p, "cannot be opened: " + h5::error_stack(), "a readable array");
    auto dims = h5::shape(d.get());
    Handle t = h5::datatype(check(H5Dget_type(d.get()), "H5Dget_type"));
    if (dims.size() != 1 || H5Tget_class(t.get()) != cls || H5Tget_size(t.get()) != size)
      bad(p, "has another type or shape", "the array type this granflow writes");
    std::vector<T> v(dims[0]);
    if (!v.empty() && H5Dread(d.get(), h5::native<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()) < 0)
      h5::read_failed(path, p, fmt::format("its {} values", v.size()));
    return v;
  }
  template <class T>
  T attr(const std::string& name) const {
    T v{};
    bool have = false;
    try {
      have = h5::read_attribute(file.get(), ("v_" + name).c_str(), v);
    } catch (const RuntimeFailure& e) {
      bad("attribute v_" + name, e.what(), "the type this granflow writes");
    }
    if (!have) bad("attribute v_" + name, "missing", "a complete granflow checkpoint");
    return v;
  }
};

CheckpointReader::CheckpointReader(const std::string& path) : impl_(std::make_unique<Impl>()) {
  h5::silence_errors();
  auto& I = *impl_;
  I.path = path;
  if (!std::filesystem::exists(path)) I.bad("(file)", "does not exist", "a granflow checkpoint (.h5)");
  if (H5Fis_hdf5(path.c_str()) <= 0) I.bad("(file)", "is not an HDF5 file", "a granflow checkpoint");
  hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f < 0) I.bad("(file)", "cannot be opened: " + h5::error_stack(), "an intact checkpoint");
  I.file = h5::file(f);
  std::string schema;
  std::int64_t ver = 0, complete = 0;
  try {
    if (!h5::read_attribute(f, "schema", schema) || schema != kName)
      I.bad("attribute schema", "'" + schema + "'", std::string(kName));
    if (!h5::read_attribute(f, "schema_version", ver) || ver != kVersion)
      I.bad("attribute schema_version", std::to_string(ver), std::to_string(kVersion));
    if (!h5::read_attribute(f, "complete", complete) || complete != 1)
      I.bad("attribute complete", std::to_string(complete), "1 (a finished checkpoint)");
  } catch (const RuntimeFailure& e) {
    I.bad("(header)", e.what(), "a granflow checkpoint header");
  }
}

CheckpointReader::~CheckpointReader() = default;
const std::string& CheckpointReader::path() const {
  return impl_->path;
}
std::vector<double> CheckpointReader::doubles(const std::string& n) const {
  return impl_->array<double>(n, H5T_FLOAT, 8);
}
std::vector<std::int64_t> CheckpointReader::int64s(const std::string& n) const {
  return impl_->array<std::int64_t>(n, H5T_INTEGER, 8);
}
std::vector<std::uint64_t> CheckpointReader::uint64s(const std::string& n) const {
  return impl_->array<std::uint64_t>(n, H5T_INTEGER, 8);
}
std::vector<std::uint32_t> CheckpointReader::uint32s(const std::string& n) const {
  return impl_->array<std::uint32_t>(n, H5T_INTEGER, 4);
}
std::vector<std::uint8_t> CheckpointReader::uint8s(const std::string& n) const {
  return impl_->array<std::uint8_t>(n, H5T_INTEGER, 1);
}
double CheckpointReader::scalar_double(const std::string& n) const {
  return impl_->attr<double>(n);
}
std::int64_t CheckpointReader::scalar_int(const std::string& n) const {
  return impl_->attr<std::int64_t>(n);
}
std::string CheckpointReader::text(const std::string& n) const {
  return impl_->attr<std::string>(n);
}

}  // namespace granflow::schema
