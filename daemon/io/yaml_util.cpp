#include "daemon/io/yaml_util.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

#include "daemon/core/input_error.hpp"

namespace stereoflow {

size_t edit_distance(const std::string& a, const std::string& b) {
  std::vector<size_t> prev(b.size() + 1), cur(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) prev[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    cur[0] = i;
    for (size_t j = 1; j <= b.size(); ++j)
      cur[j] =
          std::min({prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (a[i - 1] == b[j - 1] ? 0 : 1)});
    std::swap(prev, cur);
  }
  return prev[b.size()];
}

std::string yaml_where(const std::string& file, const YAML::Node& node, const std::string& path) {
  std::string w = file;
  const YAML::Mark m = node.Mark();
  if (m.line >= 0) w += ":" + std::to_string(m.line + 1);
  if (!path.empty()) w += ": " + path;
  return w;
}

void yaml_reject_unknown(const YAML::Node& node, std::initializer_list<const char*> allowed,
                         const std::string& file, const std::string& path) {
  if (!node.IsMap()) throw InputError(yaml_where(file, node, path), "expected a map of keys");
  for (const auto& kv : node) {
    const std::string key = kv.first.as<std::string>();
    bool ok = false;
    std::string best;
    size_t best_d = 1000;
    for (const char* a : allowed) {
      if (key == a) ok = true;
      const size_t d = edit_distance(key, a);
      if (d < best_d) {
        best_d = d;
        best = a;
      }
    }
    if (!ok) {
      std::string msg = "unknown key '" + key + "'";
      if (best_d <= 3) msg += " (did you mean '" + best + "'?)";
      throw InputError(yaml_where(file, kv.first, path.empty() ? key : path + "." + key), msg);
    }
  }
}

namespace {

std::string child(const std::string& path, const char* key) {
  return path.empty() ? std::string(key) : path + "." + key;
}

double read_number(const YAML::Node& v, const std::string& file, const std::string& p) {
  if (!v.IsScalar()) throw InputError(yaml_where(file, v, p), "expected a number");
  double d = 0;
  try {
    d = v.as<double>();
  } catch (const YAML::Exception&) {
    throw InputError(yaml_where(file, v, p), "expected a number, got '" + v.Scalar() + "'");
  }
  if (!std::isfinite(d)) throw InputError(yaml_where(file, v, p), "must be finite");
  return d;
}

}  // namespace

void yaml_read(const YAML::Node& node, const char* key, double& out, const std::string& file,
               const std::string& path, double lo, double hi) {
  const YAML::Node v = node[key];
  if (!v) return;
  const std::string p = child(path, key);
  const double d = read_number(v, file, p);
  if (d < lo || d > hi)
    throw InputError(yaml_where(file, v, p), "out of range [" + std::to_string(lo) + ", " +
                                                 std::to_string(hi) + "]: " + v.Scalar());
  out = d;
}

void yaml_read(const YAML::Node& node, const char* key, float& out, const std::string& file,
               const std::string& path, double lo, double hi) {
  double d = out;
  yaml_read(node, key, d, file, path, lo, hi);
  out = static_cast<float>(d);
}

void yaml_read(const YAML::Node& node, const char* key, int& out, const std::string& file,
               const std::string& path, long lo, long hi) {
  const YAML::Node v = node[key];
  if (!v) return;
  const std::string p = child(path, key);
  long i = 0;
  try {
    if (!v.IsScalar()) throw YAML::Exception(v.Mark(), "");
    i = v.as<long>();
  } catch (const YAML::Exception&) {
    throw InputError(yaml_where(file, v, p), "expected an integer");
  }
  if (i < lo || i > hi)
    throw InputError(yaml_where(file, v, p), "out of range [" + std::to_string(lo) + ", " +
                                                 std::to_string(hi) + "]: " + std::to_string(i));
  out = static_cast<int>(i);
}

void yaml_read(const YAML::Node& node, const char* key, bool& out, const std::string& file,
               const std::string& path) {
  const YAML::Node v = node[key];
  if (!v) return;
  try {
    if (!v.IsScalar()) throw YAML::Exception(v.Mark(), "");
    out = v.as<bool>();
  } catch (const YAML::Exception&) {
    throw InputError(yaml_where(file, v, child(path, key)), "expected true or false");
  }
}

void yaml_read(const YAML::Node& node, const char* key, std::string& out, const std::string& file,
               const std::string& path) {
  const YAML::Node v = node[key];
  if (!v) return;
  if (!v.IsScalar()) throw InputError(yaml_where(file, v, child(path, key)), "expected a string");
  out = v.Scalar();
}

void yaml_read_vec3(const YAML::Node& node, const char* key, cv::Vec3d& out,
                    const std::string& file, const std::string& path, bool required) {
  const YAML::Node v = node[key];
  const std::string p = child(path, key);
  if (!v) {
    if (required) throw InputError(yaml_where(file, node, p), "missing key");
    return;
  }
  if (!v.IsSequence() || v.size() != 3)
    throw InputError(yaml_where(file, v, p), "expected [x, y, z]");
  for (int i = 0; i < 3; ++i) out[i] = read_number(v[i], file, p + "[" + std::to_string(i) + "]");
}

}  // namespace stereoflow
