// Internal to granflow::schema: thin RAII and error handling over the HDF5 C API (the C++ API is not built
// for parallel HDF5). Nothing outside data-schemas/src includes this.
#pragma once

#include <hdf5.h>

#include <string>
#include <utility>
#include <vector>

namespace granflow::schema::h5 {

// Switches off HDF5's automatic error printing (once per process); errors are turned into exceptions.
void silence_errors();

// The current HDF5 error stack as one line ("major: minor; ..."), innermost detail last; clears the stack.
// With `checksum_mismatch`: whether the failure is a checksum mismatch (Fletcher32 on data, or metadata).
std::string error_stack(bool* checksum_mismatch = nullptr);

// After a failed read of `what` (e.g. "rows 0..4096") from `dataset` of `file`: throws InputError; a
// checksum mismatch says "checksum mismatch in DATASET of FILE ...: the file is damaged".
[[noreturn]] void read_failed(const std::string& file, const std::string& dataset, const std::string& what);

// Every chunked dataset granflow writes carries HDF5's Fletcher32 checksum per chunk (after any
// compression); HDF5 verifies it on every read. Files written without it read as before.
void add_checksum(hid_t dcpl);

// Owns an hid_t and closes it with the matching H5?close.
class Handle {
 public:
  Handle() = default;
  Handle(hid_t id, herr_t (*close)(hid_t)) : id_(id), close_(close) {}
  ~Handle() { reset(); }
  Handle(Handle&& o) noexcept : id_(std::exchange(o.id_, H5I_INVALID_HID)), close_(o.close_) {}
  Handle& operator=(Handle&& o) noexcept {
    if (this != &o) {
      reset();
      id_ = std::exchange(o.id_, H5I_INVALID_HID);
      close_ = o.close_;
    }
    return *this;
  }
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  hid_t get() const { return id_; }
  explicit operator bool() const { return id_ >= 0; }
  // Gives up ownership without closing (for closes whose status must be checked).
  hid_t release() { return std::exchange(id_, H5I_INVALID_HID); }
  void reset() {
    if (id_ >= 0 && close_) close_(id_);
    id_ = H5I_INVALID_HID;
  }

 private:
  hid_t id_ = H5I_INVALID_HID;
  herr_t (*close_)(hid_t) = nullptr;
};

inline Handle file(hid_t id) {
  return {id, H5Fclose};
}
inline Handle group(hid_t id) {
  return {id, H5Gclose};
}
inline Handle dataset(hid_t id) {
  return {id, H5Dclose};
}
inline Handle dataspace(hid_t id) {
  return {id, H5Sclose};
}
inline Handle plist(hid_t id) {
  return {id, H5Pclose};
}
inline Handle attribute(hid_t id) {
  return {id, H5Aclose};
}
inline Handle datatype(hid_t id) {
  return {id, H5Tclose};
}

// Throws RuntimeFailure("<what>: <HDF5 error stack>") when status < 0; returns status.
hid_t check(hid_t status, const std::string& what);

// The HDF5 memory type for T.
template <class T>
hid_t native();
template <>
inline hid_t native<double>() {
  return H5T_NATIVE_DOUBLE;
}
template <>
inline hid_t native<float>() {
  return H5T_NATIVE_FLOAT;
}
template <>
inline hid_t native<std::int64_t>() {
  return H5T_NATIVE_INT64;
}
template <>
inline hid_t native<std::uint64_t>() {
  return H5T_NATIVE_UINT64;
}
template <>
inline hid_t native<std::uint8_t>() {
  return H5T_NATIVE_UINT8;
}
template <>
inline hid_t native<std::uint32_t>() {
  return H5T_NATIVE_UINT32;
}
template <>
inline hid_t native<int>() {
  return H5T_NATIVE_INT;
}

// Attributes on any object (file root, group, dataset).
bool has_attribute(hid_t obj, const char* name);
void write_attribute(hid_t obj, const char* name, const std::string& value);
void write_attribute(hid_t obj, const char* name, const std::vector<std::string>& values);
void write_attribute(hid_t obj, const char* name, double value);
void write_attribute(hid_t obj, const char* name, std::int64_t value);
// Readers return false when the attribute is missing; throw RuntimeFailure when it has the wrong type
// (the message says which type it has).
bool read_attribute(hid_t obj, const char* name, std::string& value);
bool read_attribute(hid_t obj, const char* name, std::vector<std::string>& values);
bool read_attribute(hid_t obj, const char* name, double& value);
bool read_attribute(hid_t obj, const char* name, std::int64_t& value);

bool has_link(hid_t loc, const char* path);

// Shape of a dataset (empty for a scalar) and its type class (H5T_FLOAT, H5T_INTEGER, ...).
std::vector<hsize_t> shape(hid_t dset);
H5T_class_t type_class(hid_t dset);

// Reads a whole 1-D dataset; returns false (and leaves `out` empty) when it cannot be opened or is not 1-D;
// a failed read throws read_failed(file_name, path, ...).
template <class T>
bool read_all(hid_t file, const char* path, std::vector<T>& out, const std::string& file_name) {
  out.clear();
  Handle d = dataset(H5Dopen2(file, path, H5P_DEFAULT));
  if (!d) return false;
  std::vector<hsize_t> dims = shape(d.get());
  if (dims.size() != 1) return false;
  out.resize(dims[0]);
  if (dims[0] == 0) return true;
  if (H5Dread(d.get(), native<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) < 0)
    read_failed(file_name, path, "all " + std::to_string(dims[0]) + " values");
  return true;
}

}  // namespace granflow::schema::h5
