// The statistics file (`stats.h5`, schema granflow.stats v1, data-schemas/stats.md): what `granflow compare`
// writes and `granflow plot` reads. Every statistic is a table: a group of equal-length 1-D float64 columns,
// each with a unit, plus attributes. A statistic an input cannot provide (an axis its file does not measure)
// is written as a table with available = 0 and the reason, never as zeros.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace granflow::schema {

inline constexpr const char* kStatsSchemaName = "granflow.stats";
inline constexpr int kStatsSchemaVersion = 1;

struct StatsColumn {
  std::string name;  // dataset name, e.g. "y", "vx", "vx_err", "count"
  std::string unit;  // "d", "tau", "d/tau", "1/tau", "d^2", "1/d^3", "1", ...
  std::vector<double> values;
};

// One statistic. `path` is its group inside the file, e.g. "inputs/sim/profile/velocity_y".
struct StatsTable {
  std::string path;
  std::string description;  // one sentence: what it is, from which rows, how the error is estimated
  bool available = true;
  std::string
      unavailable_reason;  // when !available, e.g. "the file measures x,z only (laser sheet at y = 3.5 d)"
  std::vector<StatsColumn> columns;
  std::map<std::string, std::string> text;  // string attributes (method, region, normalisation, ...)
  std::map<std::string, double> numbers;    // numeric attributes (bin width, blocks, fitted parameters, ...)

  StatsColumn& add(std::string name, std::string unit, std::vector<double> values = {});
  const StatsColumn* find(const std::string& name) const;
};

// File-level attributes.
struct StatsMetadata {
  std::string configuration;  // the complete compare configuration (YAML) that made the file
  std::vector<std::string> inputs;
  std::vector<std::string> labels;  // one per input, in the same order
  // Set by the writer:
  std::string software_version;
  std::string created_utc;
};

// Writes <path>.partial and renames it to <path> on finish(); an unfinished writer removes its .partial.
// Throws InputError (path not writable, two tables at one path, unequal column lengths, an empty unit)
// or RuntimeFailure (HDF5 write errors).
class StatsWriter {
 public:
  StatsWriter(std::string path, StatsMetadata metadata);
  ~StatsWriter();
  StatsWriter(const StatsWriter&) = delete;
  StatsWriter& operator=(const StatsWriter&) = delete;

  void write(const StatsTable& table);
  void finish();

 private:
  struct Impl;
  Impl* impl_;
};

struct StatsContent {
  StatsMetadata metadata;
  int schema_version = 0;
  std::vector<StatsTable> tables;  // in path order
  const StatsTable* find(const std::string& path) const;
};

// Reads a complete stats file; throws InputError naming the file and what is wrong.
StatsContent read_stats(const std::string& path);

}  // namespace granflow::schema
