#include "daemon/service/proto_convert.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>

namespace stereoflow {
namespace {

using Code = v1::Error::Code;

std::string idx(const std::string& path, const char* key, int i) {
  return path + "." + key + "[" + std::to_string(i) + "]";
}

cv::Vec3d vec_from(const v1::Vec3& v, bool present, const std::string& path) {
  if (!present) throw RequestError(Code::Error_Code_INVALID_ARGUMENT, path, "required");
  const cv::Vec3d out(v.x(), v.y(), v.z());
  for (int i = 0; i < 3; ++i) {
    if (!std::isfinite(out[i]))
      throw RequestError(Code::Error_Code_INVALID_ARGUMENT, path + "." + std::string(1, "xyz"[i]),
                         "must be a finite number");
  }
  return out;
}

RoiApply apply_from(int value, const std::string& path) {
  switch (value) {
    case v1::ROI_APPLY_BOTH:
      return RoiApply::kBoth;
    case v1::ROI_APPLY_IMAGE:
      return RoiApply::kImage;
    case v1::ROI_APPLY_POINTS:
      return RoiApply::kPoints;
    default:
      throw RequestError(
          Code::Error_Code_INVALID_ARGUMENT, path,
          "unknown value " + std::to_string(value) + " (expected BOTH, IMAGE or POINTS)");
  }
}

v1::RoiApply apply_to(RoiApply a) {
  switch (a) {
    case RoiApply::kBoth:
      return v1::ROI_APPLY_BOTH;
    case RoiApply::kImage:
      return v1::ROI_APPLY_IMAGE;
    case RoiApply::kPoints:
      return v1::ROI_APPLY_POINTS;
  }
  return v1::ROI_APPLY_BOTH;
}

RoiFrame frame_from(int value, const std::string& path) {
  switch (value) {
    case v1::ROI_FRAME_WORLD:
      return RoiFrame::kWorld;
    case v1::ROI_FRAME_CONTAINER:
      return RoiFrame::kContainer;
    default:
      throw RequestError(
          Code::Error_Code_INVALID_ARGUMENT, path,
          "unknown value " + std::to_string(value) + " (expected WORLD or CONTAINER)");
  }
}

v1::RoiFrame frame_to(RoiFrame f) {
  return f == RoiFrame::kContainer ? v1::ROI_FRAME_CONTAINER : v1::ROI_FRAME_WORLD;
}

double finite(double v, const std::string& path) {
  if (!std::isfinite(v))
    throw RequestError(Code::Error_Code_INVALID_ARGUMENT, path, "must be a finite number");
  return v;
}

RoiBox box_from(const v1::RoiBox& b, RoiApply dflt, const std::string& path) {
  RoiBox out;
  out.min = vec_from(b.min(), b.has_min(), path + ".min");
  out.max = vec_from(b.max(), b.has_max(), path + ".max");
  out.apply = b.has_apply() ? apply_from(b.apply(), path + ".apply") : dflt;
  out.frame = frame_from(b.frame(), path + ".frame");
  return out;
}

// A validator's "field.sub: message" as a RequestError under `path`.
[[noreturn]] void throw_validation(const std::string& err, const std::string& path) {
  const size_t colon = err.find(':');
  const std::string field = colon == std::string::npos ? path : path + "." + err.substr(0, colon);
  const std::string msg = colon == std::string::npos
                              ? err
                              : err.substr(colon + 2 <= err.size() ? colon + 2 : colon + 1);
  throw RequestError(Code::Error_Code_OUT_OF_RANGE, field, msg);
}

void set_vec(const cv::Vec3d& v, v1::Vec3* out) {
  out->set_x(v[0]);
  out->set_y(v[1]);
  out->set_z(v[2]);
}

}  // namespace

Roi roi_from_proto(const v1::SetRoi& m, const std::string& path) {
  Roi roi;
  roi.apply = apply_from(m.apply(), path + ".apply");
  const struct {
    const char* name;
    int n;
  } counts[] = {
      {"cones", m.cones_size()}, {"boxes", m.boxes_size()}, {"exclusions", m.exclusions_size()}};
  for (const auto& c : counts) {
    if (c.n > kMaxRoiVolumes)
      throw RequestError(
          Code::Error_Code_OUT_OF_RANGE, path + "." + c.name,
          std::to_string(c.n) + " volumes, at most " + std::to_string(kMaxRoiVolumes));
  }
  for (int i = 0; i < m.cones_size(); ++i) {
    const v1::RoiCone& c = m.cones(i);
    const std::string p = idx(path, "cones", i);
    RoiCone cone;
    cone.apex = vec_from(c.apex(), c.has_apex(), p + ".apex");
    cone.axis = vec_from(c.axis(), c.has_axis(), p + ".axis");
    finite(c.half_angle_deg(), p + ".half_angle_deg");
    finite(c.length_m(), p + ".length_m");
    cone.half_angle_deg = c.half_angle_deg();
    cone.length_m = c.length_m();
    cone.apply = c.has_apply() ? apply_from(c.apply(), p + ".apply") : roi.apply;
    cone.frame = frame_from(c.frame(), p + ".frame");
    roi.cones.push_back(cone);
  }
  for (int i = 0; i < m.boxes_size(); ++i)
    roi.boxes.push_back(box_from(m.boxes(i), roi.apply, idx(path, "boxes", i)));
  for (int i = 0; i < m.exclusions_size(); ++i)
    roi.exclusions.push_back(box_from(m.exclusions(i), roi.apply, idx(path, "exclusions", i)));
  // roi_validate says "cones[1].half_angle_deg: must be in (0, 90)".
  const std::string err = roi_validate(roi);
  if (!err.empty()) throw_validation(err, path);
  return roi;
}

void roi_to_proto(const Roi& roi, v1::SetRoi& out) {
  out.Clear();
  out.set_apply(apply_to(roi.apply));
  for (const RoiCone& c : roi.cones) {
    v1::RoiCone* m = out.add_cones();
    set_vec(c.apex, m->mutable_apex());
    set_vec(c.axis, m->mutable_axis());
    m->set_half_angle_deg(c.half_angle_deg);
    m->set_length_m(c.length_m);
    m->set_apply(apply_to(c.apply));
    m->set_frame(frame_to(c.frame));
  }
  auto box = [](const RoiBox& b, v1::RoiBox* m) {
    set_vec(b.min, m->mutable_min());
    set_vec(b.max, m->mutable_max());
    m->set_apply(apply_to(b.apply));
    m->set_frame(frame_to(b.frame));
  };
  for (const RoiBox& b : roi.boxes) box(b, out.add_boxes());
  for (const RoiBox& b : roi.exclusions) box(b, out.add_exclusions());
}

SourceContainerModel source_container_from_proto(const v1::SetSourceContainer& m,
                                                 const std::string& path) {
  SourceContainerModel c;
  switch (m.shape_case()) {
    case v1::SetSourceContainer::kBox:
      c.shape = SourceContainerModel::Shape::kBox;
      c.box_min = vec_from(m.box().min(), m.box().has_min(), path + ".box.min");
      c.box_max = vec_from(m.box().max(), m.box().has_max(), path + ".box.max");
      break;
    case v1::SetSourceContainer::kCylinder:
      c.shape = SourceContainerModel::Shape::kCylinder;
      c.radius_m = finite(m.cylinder().radius_m(), path + ".cylinder.radius_m");
      c.z_min_m = finite(m.cylinder().z_min_m(), path + ".cylinder.z_min_m");
      c.z_max_m = finite(m.cylinder().z_max_m(), path + ".cylinder.z_max_m");
      break;
    case v1::SetSourceContainer::kPrism: {
      const v1::ContainerPrism& p = m.prism();
      c.shape = SourceContainerModel::Shape::kPrism;
      if (p.polygon_size() % 2 != 0 || p.polygon_size() < 6 ||
          p.polygon_size() > 2 * static_cast<int>(SourceContainerModel::kMaxPolygon))
        throw RequestError(Code::Error_Code_INVALID_ARGUMENT, path + ".prism.polygon",
                           "expected 3..64 vertices as x,y pairs, got " +
                               std::to_string(p.polygon_size()) + " values");
      for (int i = 0; i < p.polygon_size(); i += 2)
        c.polygon.emplace_back(
            finite(p.polygon(i), path + ".prism.polygon[" + std::to_string(i) + "]"),
            finite(p.polygon(i + 1), path + ".prism.polygon[" + std::to_string(i + 1) + "]"));
      c.z_min_m = finite(p.z_min_m(), path + ".prism.z_min_m");
      c.z_max_m = finite(p.z_max_m(), path + ".prism.z_max_m");
      break;
    }
    case v1::SetSourceContainer::SHAPE_NOT_SET:
      throw RequestError(Code::Error_Code_INVALID_ARGUMENT, path + ".shape",
                         "required: box, cylinder or prism");
  }
  c.spout = vec_from(m.spout(), m.has_spout(), path + ".spout");
  if (m.has_margin_px()) c.margin_px = finite(m.margin_px(), path + ".margin_px");
  if (m.has_margin_m()) c.margin_m = finite(m.margin_m(), path + ".margin_m");
  if (m.has_keep_radius_m()) c.keep_radius_m = finite(m.keep_radius_m(), path + ".keep_radius_m");
  if (m.has_keep_length_m()) c.keep_length_m = finite(m.keep_length_m(), path + ".keep_length_m");
  if (m.has_exit_velocity())
    c.exit_velocity = vec_from(m.exit_velocity(), true, path + ".exit_velocity");
  const std::string err = source_container_validate(c);
  if (!err.empty()) throw_validation(err, path);
  return c;
}

void source_container_to_proto(const SourceContainerModel& c, v1::SetSourceContainer& out) {
  out.Clear();
  switch (c.shape) {
    case SourceContainerModel::Shape::kBox:
      set_vec(c.box_min, out.mutable_box()->mutable_min());
      set_vec(c.box_max, out.mutable_box()->mutable_max());
      break;
    case SourceContainerModel::Shape::kCylinder:
      out.mutable_cylinder()->set_radius_m(c.radius_m);
      out.mutable_cylinder()->set_z_min_m(c.z_min_m);
      out.mutable_cylinder()->set_z_max_m(c.z_max_m);
      break;
    case SourceContainerModel::Shape::kPrism:
      for (const cv::Vec2d& v : c.polygon) {
        out.mutable_prism()->add_polygon(v[0]);
        out.mutable_prism()->add_polygon(v[1]);
      }
      out.mutable_prism()->set_z_min_m(c.z_min_m);
      out.mutable_prism()->set_z_max_m(c.z_max_m);
      break;
  }
  set_vec(c.spout, out.mutable_spout());
  out.set_margin_px(c.margin_px);
  out.set_margin_m(c.margin_m);
  out.set_keep_radius_m(c.keep_radius_m);
  out.set_keep_length_m(c.keep_length_m);
  set_vec(c.exit_velocity, out.mutable_exit_velocity());
}

cv::Matx44d pose_from_proto(const google::protobuf::RepeatedField<double>& m,
                            const std::string& path, double max_translation_m) {
  if (m.size() != 16)
    throw RequestError(Code::Error_Code_INVALID_ARGUMENT, path,
                       "expected 16 values (row-major 4x4), got " + std::to_string(m.size()));
  cv::Matx44d T;
  for (int i = 0; i < 16; ++i) {
    if (!std::isfinite(m[i]))
      throw RequestError(Code::Error_Code_INVALID_ARGUMENT, path + "[" + std::to_string(i) + "]",
                         "must be a finite number");
    T.val[i] = m[i];
  }
  constexpr double kTol = 1e-3;
  if (std::abs(T(3, 0)) > 1e-9 || std::abs(T(3, 1)) > 1e-9 || std::abs(T(3, 2)) > 1e-9 ||
      std::abs(T(3, 3) - 1.0) > 1e-9)
    throw RequestError(Code::Error_Code_OUT_OF_RANGE, path, "last row must be 0 0 0 1");
  const cv::Matx33d R(T(0, 0), T(0, 1), T(0, 2), T(1, 0), T(1, 1), T(1, 2), T(2, 0), T(2, 1),
                      T(2, 2));
  const cv::Matx33d E = R.t() * R - cv::Matx33d::eye();
  double worst = 0;
  for (int i = 0; i < 9; ++i) worst = std::max(worst, std::abs(E.val[i]));
  if (worst > kTol || cv::determinant(R) < 0)
    throw RequestError(Code::Error_Code_OUT_OF_RANGE, path,
                       "the rotation part is not a rotation (orthonormal, det +1, tolerance 1e-3)");
  for (int i = 0; i < 3; ++i) {
    if (std::abs(T(i, 3)) > max_translation_m)
      throw RequestError(
          Code::Error_Code_OUT_OF_RANGE, path + "[" + std::to_string(4 * i + 3) + "]",
          "translation beyond " + std::to_string(static_cast<long long>(max_translation_m)) + " m");
  }
  return T;
}

void check_not_far_ahead(int64_t t_ns, int64_t now_ns, const std::string& field) {
  if (t_ns > now_ns && t_ns - now_ns > kMaxTimeAheadNs)
    throw RequestError(v1::Error::OUT_OF_RANGE, field,
                       "more than " + std::to_string(kMaxTimeAheadNs / 1'000'000'000LL) +
                           " s ahead of the daemon's clock (CLOCK_MONOTONIC, now " +
                           std::to_string(now_ns) + " ns)");
}

std::string printable(const std::string& text, size_t max_len) {
  std::string out;
  const size_t n = std::min(text.size(), max_len);
  out.reserve(n + 8);
  for (size_t i = 0; i < n; ++i) {
    const auto c = static_cast<unsigned char>(text[i]);
    if (c == '\\') {
      out += "\\\\";
    } else if (c == '\n') {
      out += "\\n";
    } else if (c < 0x20 || c >= 0x7f) {
      char buf[5];
      std::snprintf(buf, sizeof buf, "\\x%02x", c);
      out += buf;
    } else {
      out += static_cast<char>(c);
    }
  }
  if (text.size() > n) out += "...";
  return out;
}

void matx_to_proto(const cv::Matx44d& T, google::protobuf::RepeatedField<double>& out) {
  out.Clear();
  for (int i = 0; i < 16; ++i) out.Add(T.val[i]);
}

void summary_to_proto(const FlowSummary& s, v1::FlowSummary& out) {
  out.set_flow(s.flow);
  out.set_n_points(static_cast<uint32_t>(std::max(0, s.n_points)));
  out.set_n_points_avg(static_cast<uint32_t>(std::max(0, s.n_points_avg)));
  set_vec(s.avg, out.mutable_avg());
  out.clear_covariance();
  for (int i = 0; i < 9; ++i) out.add_covariance(s.covariance.val[i]);
  set_vec(s.principal_axis, out.mutable_principal_axis());
  out.set_width_m(s.width_m);
  out.set_length_m(s.length_m);
  auto rect = [](const cv::Rect& r, v1::ImageRect* m) {
    m->set_x(r.x);
    m->set_y(r.y);
    m->set_width(r.width);
    m->set_height(r.height);
  };
  rect(s.image_extent_left, out.mutable_image_extent_left());
  rect(s.image_extent_right, out.mutable_image_extent_right());
}

void dynamics_to_proto(const FlowDynamics& d, v1::FlowDynamics& out) {
  const StreamFit& f = d.fit;
  out.set_fit(to_string(f.status));
  out.set_n_points(static_cast<uint32_t>(std::max(0, f.n_points)));
  out.set_n_inliers(static_cast<uint32_t>(std::max(0, f.n_inliers)));
  out.set_inlier_share(f.inlier_share);
  out.set_residual_rms_m(f.residual_rms_m);
  out.set_height_span_m(f.height_span_m);
  set_vec(f.exit_point, out.mutable_exit_point());
  set_vec(f.exit_velocity, out.mutable_exit_velocity());
  out.set_exit_speed_mps(f.exit_speed_mps);
  out.set_exit_from_spout(f.exit_from_spout);
  out.set_horizontal_speed_mps(f.horizontal_speed_mps);
  set_vec(f.direction, out.mutable_direction());
  out.set_landing_valid(f.landing_valid);
  set_vec(f.landing_point, out.mutable_landing_point());
  out.set_landing_sigma_m(f.landing_sigma_m);
  out.set_landing_speed_mps(f.landing_speed_mps);
  out.set_fall_time_s(f.fall_time_s);
  out.set_landing_extrapolated(f.landing_extrapolated);
  out.set_landing_plane("");
  out.set_landing_inside_opening(false);
  out.set_speed_source(to_string(d.speed_source));
  out.set_flow_speed_mps(d.flow_speed_mps);
  out.set_texture_speed_ratio(d.texture_speed_ratio);
  out.set_texture_score(d.texture_score);
  out.set_rate_valid(d.rate_valid);
  out.set_stream_diameter_m(d.stream_diameter_m);
  out.set_rate_m3ps(d.rate_m3ps);
}

void points_to_proto(const std::vector<cv::Point3f>& points, v1::PointCloud& out) {
  out.set_frame_id("world");
  out.set_point_stride(12);
  if (out.fields_size() != 3) {
    out.clear_fields();
    const char* names[] = {"x", "y", "z"};
    for (int i = 0; i < 3; ++i) {
      v1::PackedField* f = out.add_fields();
      f->set_name(names[i]);
      f->set_offset(static_cast<uint32_t>(4 * i));
      f->set_type(v1::PackedField::FLOAT32);
    }
  }
  static_assert(sizeof(cv::Point3f) == 12, "Point3f must be three packed floats");
  std::string* data = out.mutable_data();
  // x86-64 and aarch64 are little-endian, as the wire format requires.
  data->assign(reinterpret_cast<const char*>(points.data()), points.size() * sizeof(cv::Point3f));
  out.set_count(static_cast<uint32_t>(points.size()));
}

}  // namespace stereoflow
