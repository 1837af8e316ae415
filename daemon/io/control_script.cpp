#include "daemon/io/control_script.hpp"

#include <cmath>
#include <fstream>

#include "daemon/core/input_error.hpp"
#include "daemon/io/path_check.hpp"
#include "daemon/io/tunables.hpp"
#include "daemon/io/yaml_util.hpp"

namespace stereoflow {
namespace {

YAML::Node load_yaml_file(const std::filesystem::path& path) {
  if (const std::string why = file_problem(path); !why.empty())
    throw InputError(path.string(), why);
  try {
    return YAML::LoadFile(path.string());
  } catch (const YAML::Exception& e) {
    throw InputError(path.string() + ":" + std::to_string(e.mark.line + 1), e.msg);
  }
}

std::string idx(const std::string& path, const char* key, size_t i) {
  return path + (path.empty() ? "" : ".") + key + "[" + std::to_string(i) + "]";
}

const EnumNames<RoiFrame> kFrameNames = {{"world", RoiFrame::kWorld},
                                         {"container", RoiFrame::kContainer}};
const EnumNames<SourceContainerModel::Shape> kShapeNames = {
    {"box", SourceContainerModel::Shape::kBox},
    {"cylinder", SourceContainerModel::Shape::kCylinder},
    {"prism", SourceContainerModel::Shape::kPrism}};

RoiBox parse_box(const YAML::Node& n, RoiApply dflt, const std::string& file,
                 const std::string& p) {
  yaml_reject_unknown(n, {"min", "max", "apply", "frame"}, file, p);
  RoiBox b;
  yaml_read_vec3(n, "min", b.min, file, p, true);
  yaml_read_vec3(n, "max", b.max, file, p, true);
  for (int i = 0; i < 3; ++i)
    if (b.min[i] > b.max[i])
      throw InputError(yaml_where(file, n, p), "min must be <= max on every axis");
  b.apply = n["apply"] ? parse_roi_apply(n["apply"], file, p + ".apply") : dflt;
  read_enum(n, "frame", b.frame, kFrameNames, file, p);
  return b;
}

// A rigid 4x4 at node[key]: 16 finite numbers, row-major, orthonormal rotation, last row 0 0 0 1.
cv::Matx44d parse_pose(const YAML::Node& node, const char* key, const std::string& file,
                       const std::string& pp) {
  cv::Matx44d T;
  const YAML::Node m = node[key];
  const std::string path = pp + "." + key;
  if (!m || !m.IsSequence() || m.size() != 16)
    throw InputError(yaml_where(file, node, path), "expected 16 numbers (row-major 4x4)");
  for (int k = 0; k < 16; ++k) {
    double v = 0;
    try {
      v = m[k].as<double>();
    } catch (const YAML::Exception&) {
      v = NAN;
    }
    if (!std::isfinite(v))
      throw InputError(yaml_where(file, m[k], path + "[" + std::to_string(k) + "]"),
                       "expected a finite number");
    T(k / 4, k % 4) = v;
  }
  // A pose must be rigid: the rotation block orthonormal and the last row 0 0 0 1.
  cv::Matx33d R;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) R(r, c) = T(r, c);
  const double err = cv::norm(R * R.t() - cv::Matx33d::eye());
  const cv::Matx14d last(T(3, 0), T(3, 1), T(3, 2), T(3, 3));
  if (err > 1e-3 || cv::determinant(R) < 0 || cv::norm(last - cv::Matx14d(0, 0, 0, 1)) > 1e-9)
    throw InputError(yaml_where(file, m, path), "not a rigid transform");
  return T;
}

void emit_pose(YAML::Emitter& out, const char* entry, const char* key, const cv::Matx44d& T) {
  out << YAML::Key << entry << YAML::Value << YAML::Flow << YAML::BeginMap << YAML::Key << key
      << YAML::Value << YAML::Flow << YAML::BeginSeq;
  for (int k = 0; k < 16; ++k) out << T(k / 4, k % 4);
  out << YAML::EndSeq << YAML::EndMap;
}

SourceContainerModel parse_container(const YAML::Node& n, const std::string& file,
                                     const std::string& p) {
  yaml_reject_unknown(n,
                      {"shape", "min", "max", "radius_m", "z_min_m", "z_max_m", "polygon", "spout",
                       "margin_px", "margin_m", "keep_radius_m", "keep_length_m", "exit_velocity"},
                      file, p);
  SourceContainerModel c;
  if (!n["shape"])
    throw InputError(yaml_where(file, n, p + ".shape"), "missing key (box, cylinder or prism)");
  read_enum(n, "shape", c.shape, kShapeNames, file, p);
  yaml_read_vec3(n, "spout", c.spout, file, p, true);
  if (c.shape == SourceContainerModel::Shape::kBox) {
    yaml_read_vec3(n, "min", c.box_min, file, p, true);
    yaml_read_vec3(n, "max", c.box_max, file, p, true);
  } else {
    for (const char* k : {"z_min_m", "z_max_m"})
      if (!n[k]) throw InputError(yaml_where(file, n, p + "." + k), "missing key");
    yaml_read(n, "z_min_m", c.z_min_m, file, p);
    yaml_read(n, "z_max_m", c.z_max_m, file, p);
  }
  if (c.shape == SourceContainerModel::Shape::kCylinder) {
    if (!n["radius_m"]) throw InputError(yaml_where(file, n, p + ".radius_m"), "missing key");
    yaml_read(n, "radius_m", c.radius_m, file, p);
  }
  if (c.shape == SourceContainerModel::Shape::kPrism) {
    const YAML::Node poly = n["polygon"];
    if (!poly || !poly.IsSequence())
      throw InputError(yaml_where(file, n, p + ".polygon"), "expected a list of [x, y]");
    for (size_t i = 0; i < poly.size(); ++i) {
      const std::string pi = p + ".polygon[" + std::to_string(i) + "]";
      cv::Vec2d v(NAN, NAN);
      try {
        if (poly[i].IsSequence() && poly[i].size() == 2)
          v = {poly[i][0].as<double>(), poly[i][1].as<double>()};
      } catch (const YAML::Exception&) {
      }
      if (!std::isfinite(v[0]) || !std::isfinite(v[1]))
        throw InputError(yaml_where(file, poly[i], pi), "expected [x, y]");
      c.polygon.push_back(v);
    }
  }
  yaml_read(n, "margin_px", c.margin_px, file, p);
  yaml_read(n, "margin_m", c.margin_m, file, p);
  yaml_read(n, "keep_radius_m", c.keep_radius_m, file, p);
  yaml_read(n, "keep_length_m", c.keep_length_m, file, p);
  yaml_read_vec3(n, "exit_velocity", c.exit_velocity, file, p, false);
  const std::string err = source_container_validate(c);
  if (!err.empty()) throw InputError(yaml_where(file, n, p), err);
  return c;
}

void emit_container(YAML::Emitter& out, const SourceContainerModel& c) {
  auto vec = [&](const cv::Vec3d& v) {
    out << YAML::Flow << YAML::BeginSeq << v[0] << v[1] << v[2] << YAML::EndSeq;
  };
  out << YAML::BeginMap << YAML::Key << "shape" << YAML::Value << enum_name(kShapeNames, c.shape);
  if (c.shape == SourceContainerModel::Shape::kBox) {
    out << YAML::Key << "min" << YAML::Value;
    vec(c.box_min);
    out << YAML::Key << "max" << YAML::Value;
    vec(c.box_max);
  } else {
    if (c.shape == SourceContainerModel::Shape::kCylinder)
      out << YAML::Key << "radius_m" << YAML::Value << c.radius_m;
    if (c.shape == SourceContainerModel::Shape::kPrism) {
      out << YAML::Key << "polygon" << YAML::Value << YAML::Flow << YAML::BeginSeq;
      for (const cv::Vec2d& v : c.polygon)
        out << YAML::Flow << YAML::BeginSeq << v[0] << v[1] << YAML::EndSeq;
      out << YAML::EndSeq;
    }
    out << YAML::Key << "z_min_m" << YAML::Value << c.z_min_m << YAML::Key << "z_max_m"
        << YAML::Value << c.z_max_m;
  }
  out << YAML::Key << "spout" << YAML::Value;
  vec(c.spout);
  out << YAML::Key << "margin_px" << YAML::Value << c.margin_px << YAML::Key << "margin_m"
      << YAML::Value << c.margin_m << YAML::Key << "keep_radius_m" << YAML::Value << c.keep_radius_m
      << YAML::Key << "keep_length_m" << YAML::Value << c.keep_length_m << YAML::Key
      << "exit_velocity" << YAML::Value;
  vec(c.exit_velocity);
  out << YAML::EndMap;
}

}  // namespace

const char* roi_apply_name(RoiApply a) {
  switch (a) {
    case RoiApply::kImage:
      return "image";
    case RoiApply::kPoints:
      return "points";
    default:
      return "both";
  }
}

RoiApply parse_roi_apply(const YAML::Node& node, const std::string& file, const std::string& path) {
  const std::string s = node.IsScalar() ? node.Scalar() : "";
  if (s == "both") return RoiApply::kBoth;
  if (s == "image") return RoiApply::kImage;
  if (s == "points") return RoiApply::kPoints;
  throw InputError(yaml_where(file, node, path), "expected both, image or points");
}

Roi parse_roi(const YAML::Node& node, const std::string& file, const std::string& path) {
  Roi roi;
  if (!node || node.IsNull()) return roi;
  yaml_reject_unknown(node, {"cones", "boxes", "exclusions", "apply"}, file, path);
  if (node["apply"]) roi.apply = parse_roi_apply(node["apply"], file, path + ".apply");
  auto seq = [&](const char* key) {
    const YAML::Node s = node[key];
    if (s && !s.IsSequence())
      throw InputError(yaml_where(file, s, path + "." + key), "expected a list");
    return s;
  };
  if (const YAML::Node cones = seq("cones")) {
    for (size_t i = 0; i < cones.size(); ++i) {
      const YAML::Node c = cones[i];
      const std::string p = idx(path, "cones", i);
      yaml_reject_unknown(c, {"apex", "axis", "half_angle_deg", "length_m", "apply", "frame"}, file,
                          p);
      RoiCone cone;
      yaml_read_vec3(c, "apex", cone.apex, file, p, true);
      yaml_read_vec3(c, "axis", cone.axis, file, p, true);
      const double n = cv::norm(cone.axis);
      if (!(n > 1e-9)) throw InputError(yaml_where(file, c, p + ".axis"), "must be non-zero");
      cone.axis /= n;
      if (!c["half_angle_deg"])
        throw InputError(yaml_where(file, c, p + ".half_angle_deg"), "missing key");
      if (!c["length_m"]) throw InputError(yaml_where(file, c, p + ".length_m"), "missing key");
      yaml_read(c, "half_angle_deg", cone.half_angle_deg, file, p, 1e-6, 89.999);
      yaml_read(c, "length_m", cone.length_m, file, p, 1e-6, 100.0);
      cone.apply = c["apply"] ? parse_roi_apply(c["apply"], file, p + ".apply") : roi.apply;
      read_enum(c, "frame", cone.frame, kFrameNames, file, p);
      roi.cones.push_back(cone);
    }
  }
  if (const YAML::Node boxes = seq("boxes"))
    for (size_t i = 0; i < boxes.size(); ++i)
      roi.boxes.push_back(parse_box(boxes[i], roi.apply, file, idx(path, "boxes", i)));
  if (const YAML::Node ex = seq("exclusions"))
    for (size_t i = 0; i < ex.size(); ++i)
      roi.exclusions.push_back(parse_box(ex[i], roi.apply, file, idx(path, "exclusions", i)));
  return roi;
}

void emit_roi(YAML::Emitter& out, const Roi& roi) {
  auto vec = [&](const cv::Vec3d& v) {
    out << YAML::Flow << YAML::BeginSeq << v[0] << v[1] << v[2] << YAML::EndSeq;
  };
  auto boxes = [&](const char* key, const std::vector<RoiBox>& bs) {
    if (bs.empty()) return;
    out << YAML::Key << key << YAML::Value << YAML::BeginSeq;
    for (const auto& b : bs) {
      out << YAML::Flow << YAML::BeginMap << YAML::Key << "min" << YAML::Value;
      vec(b.min);
      out << YAML::Key << "max" << YAML::Value;
      vec(b.max);
      out << YAML::Key << "apply" << YAML::Value << roi_apply_name(b.apply);
      if (b.frame != RoiFrame::kWorld)
        out << YAML::Key << "frame" << YAML::Value << enum_name(kFrameNames, b.frame);
      out << YAML::EndMap;
    }
    out << YAML::EndSeq;
  };
  out << YAML::BeginMap;
  if (!roi.cones.empty()) {
    out << YAML::Key << "cones" << YAML::Value << YAML::BeginSeq;
    for (const auto& c : roi.cones) {
      out << YAML::Flow << YAML::BeginMap << YAML::Key << "apex" << YAML::Value;
      vec(c.apex);
      out << YAML::Key << "axis" << YAML::Value;
      vec(c.axis);
      out << YAML::Key << "half_angle_deg" << YAML::Value << c.half_angle_deg;
      out << YAML::Key << "length_m" << YAML::Value << c.length_m;
      out << YAML::Key << "apply" << YAML::Value << roi_apply_name(c.apply);
      if (c.frame != RoiFrame::kWorld)
        out << YAML::Key << "frame" << YAML::Value << enum_name(kFrameNames, c.frame);
      out << YAML::EndMap;
    }
    out << YAML::EndSeq;
  }
  boxes("boxes", roi.boxes);
  boxes("exclusions", roi.exclusions);
  out << YAML::Key << "apply" << YAML::Value << roi_apply_name(roi.apply);
  out << YAML::EndMap;
}

std::vector<ControlEntry> load_control_script(const std::filesystem::path& path) {
  const std::string file = path.string();
  const YAML::Node root = load_yaml_file(path);
  std::vector<ControlEntry> out;
  if (root.IsNull()) return out;
  if (!root.IsSequence())
    throw InputError(yaml_where(file, root, ""), "expected a list of entries");
  for (size_t i = 0; i < root.size(); ++i) {
    const YAML::Node e = root[i];
    const std::string p = "[" + std::to_string(i) + "]";
    yaml_reject_unknown(
        e,
        {"t_ns", "set_roi", "clear_roi", "set_camera_pose", "set_params", "restart_flow", "stage",
         "set_source_container", "clear_source_container", "set_container_pose"},
        file, p);
    ControlEntry ce;
    if (!e["t_ns"]) throw InputError(yaml_where(file, e, p + ".t_ns"), "missing key");
    try {
      ce.t_ns = e["t_ns"].as<int64_t>();
    } catch (const YAML::Exception&) {
      throw InputError(yaml_where(file, e["t_ns"], p + ".t_ns"), "expected an integer (ns)");
    }
    int n = 0;
    for (const char* k : {"set_roi", "clear_roi", "set_camera_pose", "set_params", "restart_flow",
                          "set_source_container", "clear_source_container", "set_container_pose"})
      n += e[k] ? 1 : 0;
    if (n != 1)
      throw InputError(
          yaml_where(file, e, p),
          "needs exactly one of set_roi, clear_roi, set_camera_pose, set_params, restart_flow, "
          "set_source_container, clear_source_container, set_container_pose");
    if (e["stage"]) {
      if (!e["set_params"] && !e["restart_flow"] && !e["set_camera_pose"])
        throw InputError(yaml_where(file, e["stage"], p + ".stage"),
                         "only set_params, restart_flow and set_camera_pose take a stage");
      const std::string st = e["stage"].IsScalar() ? e["stage"].Scalar() : "";
      if (st == "all")
        ce.stage = ControlEntry::Stage::kAll;
      else if (st == "left")
        ce.stage = ControlEntry::Stage::kLeft;
      else if (st == "right")
        ce.stage = ControlEntry::Stage::kRight;
      else if (st == "stereo")
        ce.stage = ControlEntry::Stage::kStereo;
      else
        throw InputError(yaml_where(file, e["stage"], p + ".stage"),
                         "expected all, left, right or stereo");
    }
    if (e["set_params"]) {
      ce.kind = ControlEntry::Kind::kSetParams;
      const YAML::Node sp = e["set_params"];
      const std::string pp = p + ".set_params";
      if (!sp.IsMap() || sp.size() == 0)
        throw InputError(yaml_where(file, sp, pp), "expected a map of parameter names to values");
      for (const auto& kv : sp) {
        const std::string name = kv.first.Scalar();
        std::string suggestion;
        const Tunable* t = find_tunable(name, &suggestion);
        if (!t)
          throw InputError(yaml_where(file, kv.first, pp + "." + name),
                           "unknown parameter" +
                               (suggestion.empty() ? "" : " (did you mean '" + suggestion + "'?)"));
        double v = NAN;
        try {
          v = kv.second.as<double>();
        } catch (const YAML::Exception&) {
        }
        const std::string problem = tunable_value_problem(*t, v);
        if (!problem.empty())
          throw InputError(yaml_where(file, kv.second, pp + "." + name), problem);
        ce.params.emplace_back(name, v);
      }
    } else if (e["restart_flow"]) {
      ce.kind = ControlEntry::Kind::kRestartFlow;
      if (ce.stage == ControlEntry::Stage::kStereo)
        throw InputError(yaml_where(file, e["stage"], p + ".stage"),
                         "restart_flow is for a flow stage (all, left, right)");
    } else if (e["set_roi"]) {
      ce.kind = ControlEntry::Kind::kSetRoi;
      ce.roi = parse_roi(e["set_roi"], file, p + ".set_roi");
    } else if (e["clear_roi"]) {
      ce.kind = ControlEntry::Kind::kClearRoi;
    } else if (e["set_source_container"]) {
      ce.kind = ControlEntry::Kind::kSetSourceContainer;
      ce.container = parse_container(e["set_source_container"], file, p + ".set_source_container");
    } else if (e["clear_source_container"]) {
      ce.kind = ControlEntry::Kind::kClearSourceContainer;
    } else if (e["set_container_pose"]) {
      ce.kind = ControlEntry::Kind::kSetContainerPose;
      const YAML::Node sp = e["set_container_pose"];
      yaml_reject_unknown(sp, {"T_world_container"}, file, p + ".set_container_pose");
      ce.T_world_container = parse_pose(sp, "T_world_container", file, p + ".set_container_pose");
    } else {
      ce.kind = ControlEntry::Kind::kSetCameraPose;
      const YAML::Node sp = e["set_camera_pose"];
      yaml_reject_unknown(sp, {"T_world_camera"}, file, p + ".set_camera_pose");
      ce.T_world_camera = parse_pose(sp, "T_world_camera", file, p + ".set_camera_pose");
    }
    if (!out.empty() && ce.t_ns < out.back().t_ns)
      throw InputError(yaml_where(file, e, p + ".t_ns"), "entries must be in time order");
    out.push_back(std::move(ce));
  }
  return out;
}

const char* control_stage_name(ControlEntry::Stage s) {
  switch (s) {
    case ControlEntry::Stage::kLeft:
      return "left";
    case ControlEntry::Stage::kRight:
      return "right";
    case ControlEntry::Stage::kStereo:
      return "stereo";
    case ControlEntry::Stage::kAll:
      break;
  }
  return "all";
}

void save_control_script(const std::filesystem::path& path,
                         const std::vector<ControlEntry>& entries) {
  YAML::Emitter out;
  out.SetDoublePrecision(17);  // values read back bit for bit (a replay sets what the live run set)
  out << YAML::BeginSeq;
  for (const auto& e : entries) {
    out << YAML::BeginMap << YAML::Key << "t_ns" << YAML::Value << e.t_ns;
    switch (e.kind) {
      case ControlEntry::Kind::kSetRoi:
        out << YAML::Key << "set_roi" << YAML::Value;
        emit_roi(out, e.roi);
        break;
      case ControlEntry::Kind::kClearRoi:
        out << YAML::Key << "clear_roi" << YAML::Value << YAML::Flow << YAML::BeginMap
            << YAML::EndMap;
        break;
      case ControlEntry::Kind::kSetCameraPose:
        if (e.stage != ControlEntry::Stage::kAll)
          out << YAML::Key << "stage" << YAML::Value << control_stage_name(e.stage);
        emit_pose(out, "set_camera_pose", "T_world_camera", e.T_world_camera);
        break;
      case ControlEntry::Kind::kSetSourceContainer:
        out << YAML::Key << "set_source_container" << YAML::Value;
        emit_container(out, e.container);
        break;
      case ControlEntry::Kind::kClearSourceContainer:
        out << YAML::Key << "clear_source_container" << YAML::Value << YAML::Flow << YAML::BeginMap
            << YAML::EndMap;
        break;
      case ControlEntry::Kind::kSetContainerPose:
        emit_pose(out, "set_container_pose", "T_world_container", e.T_world_container);
        break;
      case ControlEntry::Kind::kSetParams:
        if (e.stage != ControlEntry::Stage::kAll)
          out << YAML::Key << "stage" << YAML::Value << control_stage_name(e.stage);
        out << YAML::Key << "set_params" << YAML::Value << YAML::BeginMap;
        for (const auto& [name, v] : e.params) out << YAML::Key << name << YAML::Value << v;
        out << YAML::EndMap;
        break;
      case ControlEntry::Kind::kRestartFlow:
        if (e.stage != ControlEntry::Stage::kAll)
          out << YAML::Key << "stage" << YAML::Value << control_stage_name(e.stage);
        out << YAML::Key << "restart_flow" << YAML::Value << YAML::Flow << YAML::BeginMap
            << YAML::EndMap;
        break;
    }
    out << YAML::EndMap;
  }
  out << YAML::EndSeq;
  std::ofstream f(path);
  if (!f) throw InputError(path.string(), "cannot open for writing");
  f << out.c_str() << "\n";
}

}  // namespace stereoflow
