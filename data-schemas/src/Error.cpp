#include "granflow/schema/Error.hpp"

namespace granflow {

namespace {
std::string sentence(const std::string& file, const std::string& field, const std::string& value,
                     const std::string& allowed) {
  std::string s = file.empty() ? std::string("input") : file;
  if (!field.empty()) s += ": " + field;
  if (!value.empty()) s += ": " + value;
  if (!allowed.empty()) s += " (allowed: " + allowed + ")";
  return s;
}
}  // namespace

InputError::InputError(std::string file, std::string field, std::string value, std::string allowed)
    : std::runtime_error(sentence(file, field, value, allowed)),
      file_(std::move(file)),
      field_(std::move(field)),
      value_(std::move(value)),
      allowed_(std::move(allowed)) {}

}  // namespace granflow
