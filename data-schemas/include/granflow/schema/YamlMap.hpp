// Reading YAML configuration files (scenes, tracking and rendering configurations) with errors a user can act
// on: every key read is remembered, so unknown keys are refused by name and line; wrong types and missing
// keys name the file, the line, the key and what is allowed. Header-only (yaml-cpp).
#pragma once

#include <yaml-cpp/yaml.h>

#include <fmt/format.h>
#include <initializer_list>
#include <set>
#include <string>

#include "granflow/schema/Error.hpp"

namespace granflow::schema {

// Reads one YAML mapping, remembering which keys were used, so unknown keys can be refused by name and line.
class YamlMap {
 public:
  YamlMap(const YAML::Node& node, std::string path, const std::string& file)
      : node_(node), path_(std::move(path)), file_(file) {
    if (!node_.IsMap())
      fail(path_.empty() ? "(top level)" : path_, node_, "is not a mapping", "key: value pairs");
  }

  bool has(const char* key) const { return node_[key].IsDefined() && !node_[key].IsNull(); }

  YAML::Node get(const char* key) {
    used_.insert(key);
    return node_[key];
  }

  template <class T>
  T required(const char* key, const char* allowed) {
    if (!has(key)) fail(full(key), node_, "is missing", allowed);
    return as<T>(key, allowed);
  }

  template <class T>
  T optional(const char* key, T fallback, const char* allowed) {
    if (!has(key)) {
      used_.insert(key);
      return fallback;
    }
    return as<T>(key, allowed);
  }

  YamlMap child(const char* key) {
    YAML::Node n = get(key);
    return YamlMap(n, full(key), file_);
  }

  // Keys that may appear here although this reading did not use them (alternatives of the keys it read):
  // listed as known when an unknown key is refused, and still refused themselves if present.
  void mention(std::initializer_list<const char*> keys) {
    for (const char* k : keys) mentioned_.insert(k);
  }

  std::string full(const char* key) const { return path_.empty() ? key : path_ + "." + key; }

  // Refuses every key not read.
  void finish() const {
    for (auto it = node_.begin(); it != node_.end(); ++it) {
      const std::string k = it->first.as<std::string>();
      if (!used_.count(k)) fail(full(k.c_str()), it->first, "is not a known key", known());
    }
  }

  [[noreturn]] void fail(const std::string& key, const YAML::Node& at, const std::string& value,
                         const std::string& allowed) const {
    const int line = at.Mark().line >= 0 ? at.Mark().line + 1 : 0;
    throw InputError(file_, fmt::format("line {}, {}", line, key), value, allowed);
  }

  const YAML::Node& node() const { return node_; }

 private:
  template <class T>
  T as(const char* key, const char* allowed) {
    YAML::Node n = get(key);
    try {
      return n.as<T>();
    } catch (const YAML::Exception&) {
      fail(full(key), n, fmt::format("'{}' has the wrong type", YAML::Dump(n)), allowed);
    }
  }
  std::string known() const {
    std::set<std::string> all = used_;
    all.insert(mentioned_.begin(), mentioned_.end());
    std::string s;
    for (const auto& k : all) s += (s.empty() ? "" : ", ") + k;
    return s.empty() ? "no keys here" : s;
  }

  YAML::Node node_;
  std::string path_;
  std::string file_;
  std::set<std::string> used_, mentioned_;
};

}  // namespace granflow::schema
