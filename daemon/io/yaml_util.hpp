// Helpers for reading YAML (config, control.yaml) with errors that name the file, line and key
// path, and that reject unknown keys instead of silently ignoring them (the original
// implementation turned missing keys into 0).
#pragma once

#include <initializer_list>
#include <string>
#include <utility>

#include <yaml-cpp/yaml.h>
#include <opencv2/core.hpp>

#include "daemon/core/input_error.hpp"

namespace stereoflow {

/// Where a node is: "file:line: key.path".
std::string yaml_where(const std::string& file, const YAML::Node& node, const std::string& path);

/// Throws InputError for keys of map `node` not in `allowed`, suggesting the closest one.
void yaml_reject_unknown(const YAML::Node& node, std::initializer_list<const char*> allowed,
                         const std::string& file, const std::string& path);

/// Reads a finite double / int / bool / string / 3-vector at `node[key]` into `out` if present
/// (out keeps its default otherwise). Range checks are inclusive; violations and type errors
/// throw InputError naming file, line and path.
void yaml_read(const YAML::Node& node, const char* key, double& out, const std::string& file,
               const std::string& path, double lo = -1e300, double hi = 1e300);
void yaml_read(const YAML::Node& node, const char* key, float& out, const std::string& file,
               const std::string& path, double lo = -1e300, double hi = 1e300);
void yaml_read(const YAML::Node& node, const char* key, int& out, const std::string& file,
               const std::string& path, long lo = -2147483647L, long hi = 2147483647L);
void yaml_read(const YAML::Node& node, const char* key, bool& out, const std::string& file,
               const std::string& path);
void yaml_read(const YAML::Node& node, const char* key, std::string& out, const std::string& file,
               const std::string& path);
void yaml_read_vec3(const YAML::Node& node, const char* key, cv::Vec3d& out,
                    const std::string& file, const std::string& path, bool required);

/// An enum's names as a configuration spells them. One table serves read_enum and enum_name,
/// so what a reader takes and what an emitter writes cannot drift apart.
template <typename E>
using EnumNames = std::initializer_list<std::pair<const char*, E>>;

/// The name of `value` in `names`; the first name when none has that value.
template <typename E>
const char* enum_name(EnumNames<E> names, E value) {
  for (const auto& [name, v] : names)
    if (v == value) return name;
  return names.begin()->first;
}

/// Reads `node[key]` (if present) as one of `names`; anything else throws InputError naming
/// file, line, path and the accepted names.
template <typename E>
void read_enum(const YAML::Node& n, const char* key, E& out, EnumNames<E> names,
               const std::string& file, const std::string& path) {
  const YAML::Node v = n[key];
  if (!v) return;
  const std::string p = path + "." + key;
  std::string all;
  for (const auto& [name, value] : names) {
    if (v.IsScalar() && v.Scalar() == name) {
      out = value;
      return;
    }
    all += (all.empty() ? "" : ", ") + std::string(name);
  }
  throw InputError(yaml_where(file, v, p), "expected one of: " + all);
}

/// Edit distance, for "did you mean" suggestions.
size_t edit_distance(const std::string& a, const std::string& b);

}  // namespace stereoflow
