// Reading YAML configuration files (scenes, tracking, rendering and compare configurations) with errors a
// user can act on: every key read is remembered, so unknown keys are refused by name and line; duplicate
// keys, keys that are not names, wrong types and missing keys name the file, the line, the key, the value
// found and what is allowed. Header-only (yaml-cpp).
#pragma once

#include <yaml-cpp/yaml.h>

#include <fmt/format.h>
#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <map>
#include <set>
#include <string>
#include <type_traits>
#include <vector>

#include "granflow/schema/Error.hpp"

namespace granflow::schema {

namespace yaml_detail {

// A node as one line of YAML (flow style), shortened, for messages: `[1, 2]`, `{a: 1}`, `abc`.
inline std::string show(const YAML::Node& n) {
  if (!n.IsDefined() || n.IsNull()) return "(nothing)";
  std::string s;
  if (n.IsScalar()) {
    s = n.Scalar();
  } else {
    YAML::Emitter e;
    e << YAML::Flow << n;
    s = e.c_str();
  }
  for (char& c : s)
    if (c == '\n') c = ' ';
  return s.size() > 60 ? s.substr(0, 57) + "..." : s;
}

// 1-based line of a node, 0 where yaml-cpp has no mark (a key that is absent).
inline int line_of(const YAML::Node& n) {
  return n.IsDefined() && n.Mark().line >= 0 ? n.Mark().line + 1 : 0;
}

// What a conversion to T expects, in words.
template <class T>
const char* type_name() {
  if constexpr (std::is_same_v<T, bool>)
    return "true or false";
  else if constexpr (std::is_same_v<T, std::string>)
    return "a single value (text)";
  else if constexpr (std::is_same_v<T, std::vector<double>>)
    return "a list of numbers";
  else if constexpr (std::is_same_v<T, std::vector<std::string>>)
    return "a list of names";
  else if constexpr (std::is_floating_point_v<T>)
    return "a number";
  else if constexpr (std::is_integral_v<T> && std::is_unsigned_v<T>)
    return "a whole number >= 0";
  else if constexpr (std::is_integral_v<T>)
    return "a whole number";
  else
    return "a value of another type";
}

// Refuses, anywhere below `n`, a mapping key that is not a plain name (`[1, 2]: x`, `{a: 1}: x`) and a key
// given twice in one mapping: yaml-cpp keeps both pairs, and a lookup silently returns the first. `path`
// names `n` as YamlMap does (`a.b`, `a[3]`); `budget` bounds the walk (aliases can make a small file a huge
// tree).
inline void check_keys(const YAML::Node& n, const std::string& path, const std::string& file, int depth,
                       std::size_t& budget) {
  auto where = [&](const YAML::Node& at, const std::string& key) {
    const int line = line_of(at);
    return line ? fmt::format("line {}, {}", line, key) : key;
  };
  if (--budget == 0 || depth > 64)
    throw InputError(file, where(n, path.empty() ? "(top level)" : path),
                     depth > 64 ? "is nested more than 64 levels deep" : "has more than 10 million nodes",
                     "a configuration of ordinary size (scenes/README.md)");
  if (n.IsMap()) {
    std::map<std::string, std::pair<YAML::Node, YAML::Node>> seen;  // key -> (key node, value node)
    for (auto it = n.begin(); it != n.end(); ++it) {
      const YAML::Node k = it->first, v = it->second;  // copies: `it->` yields a temporary
      const std::string pos = path.empty() ? "(top level)" : path;
      if (!k.IsScalar())
        throw InputError(file, where(k, pos), fmt::format("has a key that is not a name: '{}'", show(k)),
                         "keys that are single names (key: value)");
      const std::string name = path.empty() ? k.Scalar() : path + "." + k.Scalar();
      auto [old, fresh] = seen.emplace(k.Scalar(), std::make_pair(k, v));
      if (!fresh) {
        const YAML::Node& first = old->second.first;
        const bool one_line = line_of(first) == line_of(k);  // a flow mapping: {mu: 1, mu: 2}
        auto at = [&](const YAML::Node& x) {
          return one_line ? fmt::format("line {} column {}", line_of(x), x.Mark().column + 1)
                          : fmt::format("line {}", line_of(x));
        };
        throw InputError(file, where(k, name),
                         fmt::format("is given twice, on {} ('{}') and on {} ('{}')", at(first),
                                     show(old->second.second), at(k), show(v)),
                         "each key once in a mapping (remove one of them)");
      }
      check_keys(v, name, file, depth + 1, budget);
    }
  } else if (n.IsSequence()) {
    for (std::size_t i = 0; i < n.size(); ++i)
      check_keys(n[i], fmt::format("{}[{}]", path, i), file, depth + 1, budget);
  }
}

}  // namespace yaml_detail

// Reads one YAML mapping, remembering which keys were used, so unknown keys can be refused by name and line.
// The top-level mapping (empty `path`) first checks the whole document for duplicate keys and keys that are
// not names (yaml_detail::check_keys), so every configuration read through a YamlMap refuses them.
class YamlMap {
 public:
  YamlMap(const YAML::Node& node, std::string path, const std::string& file)
      : node_(node), path_(std::move(path)), file_(file) {
    if (!node_.IsMap())
      fail(path_.empty() ? "(top level)" : path_, node_,
           fmt::format("is not a mapping: '{}'", yaml_detail::show(node_)), "key: value pairs");
    if (path_.empty()) {
      std::size_t budget = 10'000'000;
      yaml_detail::check_keys(node_, "", file_, 0, budget);
    }
  }

  bool has(const char* key) const { return node_[key].IsDefined() && !node_[key].IsNull(); }

  YAML::Node get(const char* key) {
    used_.insert(key);
    return node_[key];
  }

  template <class T>
  T required(const char* key, const char* allowed) {
    if (!has(key)) missing(key, allowed);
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

  // A list of exactly `n` finite numbers (coordinates, velocities, ranges); `fallback` when absent, or
  // refused as missing without one.
  std::vector<double> numbers(const char* key, std::size_t n, const char* allowed,
                              const std::vector<double>* fallback = nullptr) {
    if (!has(key)) {
      if (!fallback) missing(key, allowed);
      used_.insert(key);
      return *fallback;
    }
    const auto v = as<std::vector<double>>(key, allowed);
    const YAML::Node at = node_[key];
    if (v.size() != n)
      fail(full(key), at, fmt::format("'{}' has {} values, not {}", yaml_detail::show(at), v.size(), n),
           allowed);
    for (std::size_t i = 0; i < v.size(); ++i)
      if (!std::isfinite(v[i]))
        fail(full(key), at,
             fmt::format("'{}' is not finite (value {} is {})", yaml_detail::show(at), i + 1, v[i]), allowed);
    return v;
  }

  // The mapping under `key`; refused when absent (saying what it must contain) or not a mapping.
  YamlMap child(const char* key, const char* allowed = "key: value pairs") {
    if (!has(key)) missing(key, allowed);
    YAML::Node n = get(key);
    if (!n.IsMap()) fail(full(key), n, fmt::format("is not a mapping: '{}'", yaml_detail::show(n)), allowed);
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
      const std::string k = it->first.Scalar();  // keys are scalars (check_keys)
      if (!used_.count(k)) fail(full(k.c_str()), it->first, "is not a known key", known());
    }
  }

  // "FILE: line N, KEY: VALUE (allowed: ALLOWED)". The line is that of `at`; for a node yaml-cpp has no mark
  // for (an absent key) that of this mapping, unless it is the top level (then no line: the key is absent
  // from the whole file).
  [[noreturn]] void fail(const std::string& key, const YAML::Node& at, const std::string& value,
                         const std::string& allowed) const {
    int line = yaml_detail::line_of(at);
    if (!line && !path_.empty()) line = yaml_detail::line_of(node_);
    throw InputError(file_, line ? fmt::format("line {}, {}", line, key) : key, value, allowed);
  }

  // An absent required key: named with the mapping that lacks it.
  [[noreturn]] void missing(const char* key, const char* allowed) const {
    const YAML::Node n = node_[key];
    if (n.IsDefined()) fail(full(key), n, "has no value", allowed);  // `key:` with nothing after it
    fail(full(key), YAML::Node(YAML::NodeType::Undefined),
         path_.empty() ? "the key is missing" : fmt::format("the key is missing from {}", path_), allowed);
  }

  const YAML::Node& node() const { return node_; }

 private:
  template <class T>
  T as(const char* key, const char* allowed) {
    YAML::Node n = get(key);
    try {
      return n.as<T>();
    } catch (const YAML::Exception&) {
      fail(full(key), n,
           fmt::format("'{}' is not {} (wrong type)", yaml_detail::show(n), yaml_detail::type_name<T>()),
           allowed);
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
