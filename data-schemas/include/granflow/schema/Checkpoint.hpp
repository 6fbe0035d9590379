// Checkpoint files (schema `granflow.checkpoint` v1): a flat set of named 1-D arrays and scalar attributes
// that a producer (the DEM engine) fills with its complete state, written under "<path>.partial" and renamed
// when complete, so a crash mid-write leaves the previous checkpoint intact. Only this code knows the HDF5
// layout:
//   /                      attributes: schema, schema_version, complete, producer, created_utc,
//   software_version,
//                          and the producer's scalars
//   /arrays/<name>         1-D datasets: float64, int64, uint64, uint32 or uint8
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace granflow::schema {

class CheckpointWriter {
 public:
  CheckpointWriter(std::string path, std::string producer);
  ~CheckpointWriter();  // without commit(): the .partial file is removed
  CheckpointWriter(const CheckpointWriter&) = delete;
  CheckpointWriter& operator=(const CheckpointWriter&) = delete;

  void put(const std::string& name, const std::vector<double>& v);
  void put(const std::string& name, const std::vector<std::int64_t>& v);
  void put(const std::string& name, const std::vector<std::uint64_t>& v);
  void put(const std::string& name, const std::vector<std::uint32_t>& v);
  void put(const std::string& name, const std::vector<std::uint8_t>& v);
  void scalar(const std::string& name, double v);
  void scalar(const std::string& name, std::int64_t v);
  void text(const std::string& name, const std::string& v);
  // Flushes, marks complete and renames over any previous checkpoint at the path.
  void commit();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

class CheckpointReader {
 public:
  // Throws InputError for a missing, damaged, incomplete or foreign file.
  explicit CheckpointReader(const std::string& path);
  ~CheckpointReader();

  const std::string& path() const;
  // Throw InputError naming the file and the array/attribute when it is missing or of another type.
  std::vector<double> doubles(const std::string& name) const;
  std::vector<std::int64_t> int64s(const std::string& name) const;
  std::vector<std::uint64_t> uint64s(const std::string& name) const;
  std::vector<std::uint32_t> uint32s(const std::string& name) const;
  std::vector<std::uint8_t> uint8s(const std::string& name) const;
  double scalar_double(const std::string& name) const;
  std::int64_t scalar_int(const std::string& name) const;
  std::string text(const std::string& name) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace granflow::schema
