// Typed errors shared by every granflow library. Libraries throw; only the CLI maps them to exit codes
// (docs/architecture.md "Conventions of the code"): InputError -> 3 (invalid input), anything else -> 1.
#pragma once

#include <stdexcept>
#include <string>

namespace granflow {

// Bad input a user can fix: names the file, the field (dataset, attribute, column, key), the value found and
// what is allowed. what() is the full sentence, ready to print.
class InputError : public std::runtime_error {
 public:
  InputError(std::string file, std::string field, std::string value, std::string allowed);

  const std::string& file() const noexcept { return file_; }
  const std::string& field() const noexcept { return field_; }
  const std::string& value() const noexcept { return value_; }
  const std::string& allowed() const noexcept { return allowed_; }

 private:
  std::string file_, field_, value_, allowed_;
};

// A failure that is not the user's input: an HDF5 write error, a full disk, an MPI failure.
class RuntimeFailure : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace granflow
