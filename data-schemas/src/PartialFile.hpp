// A half-written output file ("<path>.partial") goes whatever fails before it is renamed into place: the
// writers of the text sidecars (XDMF, extended XYZ) hold one while they write and call keep() after the
// rename.
#pragma once

#include <filesystem>
#include <string>
#include <system_error>

namespace granflow::schema::detail {

class RemoveUnlessKept {
 public:
  explicit RemoveUnlessKept(std::string path) : path_(std::move(path)) {}
  RemoveUnlessKept(const RemoveUnlessKept&) = delete;
  RemoveUnlessKept& operator=(const RemoveUnlessKept&) = delete;
  ~RemoveUnlessKept() {
    std::error_code ec;
    if (!kept_) std::filesystem::remove(path_, ec);
  }
  void keep() { kept_ = true; }

 private:
  std::string path_;
  bool kept_ = false;
};

}  // namespace granflow::schema::detail
