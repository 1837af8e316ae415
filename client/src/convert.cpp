#include "convert.hpp"

#include <algorithm>
#include <cstring>

namespace stereoflow::client::detail {
namespace {

Vec3 from_proto(const v1::Vec3& v) { return {v.x(), v.y(), v.z()}; }

void to_proto(const Vec3& v, v1::Vec3& out) {
  out.set_x(v.x);
  out.set_y(v.y);
  out.set_z(v.z);
}

ImageRect from_proto(const v1::ImageRect& r) { return {r.x(), r.y(), r.width(), r.height()}; }

LatencyStat from_proto(const v1::LatencyStat& l) {
  return {l.name(), l.p50_ms(), l.p99_ms(), l.max_ms(), l.count()};
}

RoiApply from_proto(v1::RoiApply a) {
  switch (a) {
    case v1::ROI_APPLY_IMAGE:
      return RoiApply::kImage;
    case v1::ROI_APPLY_POINTS:
      return RoiApply::kPoints;
    default:
      return RoiApply::kBoth;
  }
}

v1::RoiApply to_proto(RoiApply a) {
  switch (a) {
    case RoiApply::kImage:
      return v1::ROI_APPLY_IMAGE;
    case RoiApply::kPoints:
      return v1::ROI_APPLY_POINTS;
    case RoiApply::kBoth:
      break;
  }
  return v1::ROI_APPLY_BOTH;
}

RoiFrame from_proto(v1::RoiFrame f) {
  return f == v1::ROI_FRAME_CONTAINER ? RoiFrame::kContainer : RoiFrame::kWorld;
}
v1::RoiFrame to_proto(RoiFrame f) {
  return f == RoiFrame::kContainer ? v1::ROI_FRAME_CONTAINER : v1::ROI_FRAME_WORLD;
}

RoiBox from_proto(const v1::RoiBox& b) {
  RoiBox out{from_proto(b.min()), from_proto(b.max()), std::nullopt, from_proto(b.frame())};
  if (b.has_apply()) out.apply = from_proto(b.apply());
  return out;
}

void to_proto(const RoiBox& b, v1::RoiBox& out) {
  to_proto(b.min, *out.mutable_min());
  to_proto(b.max, *out.mutable_max());
  if (b.apply) out.set_apply(to_proto(*b.apply));
  out.set_frame(to_proto(b.frame));
}

// Reads one coordinate of a point whose field is FLOAT32 or FLOAT64 (checked by the caller).
float read_coord(const std::string& data, size_t at, v1::PackedField::NumericType type) {
  if (type == v1::PackedField::FLOAT64) {
    double d;
    std::memcpy(&d, data.data() + at, sizeof d);
    return static_cast<float>(d);
  }
  float f;
  std::memcpy(&f, data.data() + at, sizeof f);
  return f;
}

}  // namespace

FlowHeader from_proto(const v1::Header& h) {
  FlowHeader out;
  out.sequence = h.sequence();
  out.t_left_ns = h.t_left_ns();
  out.t_right_ns = h.t_right_ns();
  out.t_done_ns = h.t_done_ns();
  out.frame_id = h.frame_id();
  out.camera_id = h.camera_id();
  out.roi_version = h.roi_version();
  out.left_sequence = h.left_sequence();
  out.right_sequence = h.right_sequence();
  out.params_version = h.params_version();
  out.paired = h.paired();
  return out;
}

FlowSummary from_proto(const v1::FlowSummary& s) {
  FlowSummary out;
  out.flow = s.flow();
  out.n_points = s.n_points();
  out.n_points_avg = s.n_points_avg();
  out.avg = from_proto(s.avg());
  for (int i = 0; i < std::min(9, s.covariance_size()); ++i) out.covariance[i] = s.covariance(i);
  out.principal_axis = from_proto(s.principal_axis());
  out.width_m = s.width_m();
  out.length_m = s.length_m();
  out.image_extent_left = from_proto(s.image_extent_left());
  out.image_extent_right = from_proto(s.image_extent_right());
  out.opening_fitted = s.opening_fitted();
  out.avg_rel_opening = from_proto(s.avg_rel_opening());
  out.inside_opening = s.inside_opening();
  out.avg_height_above_opening_m = s.avg_height_above_opening_m();
  const v1::FlowDynamics& d = s.flow_dynamics();
  FlowDynamics& o = out.dynamics;
  o.fit = d.fit();
  o.n_points = d.n_points();
  o.n_inliers = d.n_inliers();
  o.inlier_share = d.inlier_share();
  o.residual_rms_m = d.residual_rms_m();
  o.height_span_m = d.height_span_m();
  o.exit_point = from_proto(d.exit_point());
  o.exit_velocity = from_proto(d.exit_velocity());
  o.exit_speed_mps = d.exit_speed_mps();
  o.exit_from_spout = d.exit_from_spout();
  o.horizontal_speed_mps = d.horizontal_speed_mps();
  o.direction = from_proto(d.direction());
  o.landing_valid = d.landing_valid();
  o.landing_point = from_proto(d.landing_point());
  o.landing_sigma_m = d.landing_sigma_m();
  o.landing_speed_mps = d.landing_speed_mps();
  o.fall_time_s = d.fall_time_s();
  o.landing_extrapolated = d.landing_extrapolated();
  o.landing_plane = d.landing_plane();
  o.landing_inside_opening = d.landing_inside_opening();
  o.speed_source = d.speed_source();
  o.flow_speed_mps = d.flow_speed_mps();
  o.texture_speed_ratio = d.texture_speed_ratio();
  o.texture_score = d.texture_score();
  o.rate_valid = d.rate_valid();
  o.stream_diameter_m = d.stream_diameter_m();
  o.rate_m3ps = d.rate_m3ps();
  return out;
}

Status from_proto(const v1::Status& s) {
  Status out;
  out.sequence = s.sequence();
  out.t_ns = s.t_ns();
  out.uptime_s = s.uptime_s();
  for (const auto& c : s.cameras()) {
    out.cameras.push_back({c.side(), c.name(), c.up(), c.state(), c.fps(), c.frames(),
                           c.source_drops(), c.queue_drops(), c.flow_drops()});
  }
  out.pair_skew = from_proto(s.pair_skew());
  for (const auto& st : s.stages()) out.stages.push_back(from_proto(st));
  out.capture_to_publish = from_proto(s.capture_to_publish());
  out.pairs_per_s = s.pairs_per_s();
  out.pairs = s.pairs();
  out.publish_drops = s.publish_drops();
  out.cpu_percent = s.cpu_percent();
  out.rss_kb = s.rss_kb();
  out.heap_in_use_kb = s.heap_in_use_kb();
  out.heap_held_kb = s.heap_held_kb();
  out.paused = s.paused();
  out.recording = s.recording();
  out.recording_dir = s.recording_dir();
  out.roi_version = s.roi_version();
  out.params_version = s.params_version();
  out.control_requests = s.control_requests();
  out.control_errors = s.control_errors();
  out.version = s.version();
  out.pairs_skipped = s.pairs_skipped();
  out.pipeline = s.pipeline();
  out.depth_flow_updates = s.depth_flow_updates();
  out.depth_flow_per_s = s.depth_flow_per_s();
  out.depth_flow_drops = s.depth_flow_drops();
  out.depth_flow_capture_to_publish = from_proto(s.depth_flow_capture_to_publish());
  out.odometry_samples = s.odometry_samples();
  out.ego_motion_source = s.ego_motion_source();
  out.objects = s.objects();
  const v1::EgoMotionStatus& e = s.ego_motion();
  out.ego_motion = {e.updates(),
                    e.odometry_updates(),
                    e.refined_updates(),
                    e.estimated_updates(),
                    e.correction_m_p50(),
                    e.correction_m_p99(),
                    e.correction_m_max(),
                    e.correction_deg_p50(),
                    e.correction_deg_p99(),
                    e.correction_deg_max(),
                    e.last_correction_m(),
                    e.last_correction_deg()};
  return out;
}

ParamInfo from_proto(const v1::ParamInfo& p) {
  return {p.name(), p.value(), p.min(), p.max(), p.unit(), p.integer(), p.live(), p.description()};
}

RecordingState from_proto(const v1::RecordingReply& r) {
  return {r.recording(), r.dir(), r.pairs_written(), r.pairs_dropped()};
}

Roi from_proto(const v1::SetRoi& r) {
  Roi out;
  for (const auto& c : r.cones()) {
    RoiCone cone{from_proto(c.apex()), from_proto(c.axis()), c.half_angle_deg(),
                 c.length_m(),         std::nullopt,         from_proto(c.frame())};
    if (c.has_apply()) cone.apply = from_proto(c.apply());
    out.cones.push_back(cone);
  }
  for (const auto& b : r.boxes()) out.boxes.push_back(from_proto(b));
  for (const auto& b : r.exclusions()) out.exclusions.push_back(from_proto(b));
  out.apply = from_proto(r.apply());
  return out;
}

void to_proto(const Roi& roi, v1::SetRoi& out) {
  out.Clear();
  for (const auto& c : roi.cones) {
    auto* pc = out.add_cones();
    to_proto(c.apex, *pc->mutable_apex());
    to_proto(c.axis, *pc->mutable_axis());
    pc->set_half_angle_deg(c.half_angle_deg);
    pc->set_length_m(c.length_m);
    if (c.apply) pc->set_apply(to_proto(*c.apply));
    pc->set_frame(to_proto(c.frame));
  }
  for (const auto& b : roi.boxes) to_proto(b, *out.add_boxes());
  for (const auto& b : roi.exclusions) to_proto(b, *out.add_exclusions());
  out.set_apply(to_proto(roi.apply));
}

bool from_proto(const v1::Image& img, Image& out, const char* what, std::string& error) {
  out = Image{};
  if (img.width() == 0 && img.height() == 0 && img.data().empty()) return true;  // not sent
  if (img.encoding() != "mono8" && !img.encoding().empty()) {
    error = std::string(what) + ": unsupported encoding \"" + img.encoding() + "\"";
    return false;
  }
  const size_t expected = static_cast<size_t>(img.width()) * img.height();
  if (img.data().size() != expected) {
    error = std::string(what) + ": " + std::to_string(img.data().size()) + " bytes for " +
            std::to_string(img.width()) + "x" + std::to_string(img.height()) + " mono8";
    return false;
  }
  out.width = static_cast<int>(img.width());
  out.height = static_cast<int>(img.height());
  out.channels = 1;
  out.pixels.assign(img.data().begin(), img.data().end());
  return true;
}

bool from_proto(const v1::SnapshotReply& s, Snapshot& out, std::string& error) {
  if (!from_proto(s.frame(), out.frame, error) || !from_proto(s.left(), out.left, "left", error) ||
      !from_proto(s.right(), out.right, "right", error) ||
      !from_proto(s.flow_left(), out.flow_left, "flow_left", error) ||
      !from_proto(s.flow_right(), out.flow_right, "flow_right", error)) {
    return false;
  }
  if (s.p1_size() != 12 || s.p2_size() != 12 || s.t_rectified_world_size() != 16) {
    error = "snapshot: p1/p2 need 12 values and t_rectified_world 16";
    return false;
  }
  std::copy(s.p1().begin(), s.p1().end(), out.p_left.begin());
  std::copy(s.p2().begin(), s.p2().end(), out.p_right.begin());
  std::copy(s.t_rectified_world().begin(), s.t_rectified_world().end(),
            out.t_rectified_world.begin());
  out.roi = from_proto(s.roi());
  out.opening.clear();
  for (int i = 0; i + 2 < s.opening_size(); i += 3)
    out.opening.push_back({s.opening(i), s.opening(i + 1), s.opening(i + 2)});
  out.depth_flow.reset();
  out.objects.reset();
  if (s.has_depth_flow()) {
    DepthFlowUpdate d;
    if (!from_proto(s.depth_flow(), d, error)) return false;
    out.depth_flow = std::move(d);
  }
  if (s.has_objects()) out.objects = from_proto(s.objects());
  return true;
}

bool decode_fields(const v1::PointCloud& cloud, const char* const* names, size_t n_names,
                   const char* what, std::vector<float>& out, size_t& count, std::string& error) {
  out.clear();
  count = 0;
  // GetLatestFlow without points leaves the blob empty (count may still say how many exist).
  if (cloud.count() == 0 || cloud.data().empty()) return true;
  std::vector<const v1::PackedField*> found(n_names, nullptr);
  for (const auto& f : cloud.fields()) {
    for (size_t k = 0; k < n_names; ++k)
      if (f.name() == names[k]) found[k] = &f;
  }
  const size_t stride = cloud.point_stride();
  for (size_t k = 0; k < n_names; ++k) {
    if (!found[k]) {
      error = std::string(what) + ": no field \"" + names[k] + "\"";
      return false;
    }
    const auto type = found[k]->type();
    const size_t width = type == v1::PackedField::FLOAT64 ? 8 : 4;
    if (type != v1::PackedField::FLOAT32 && type != v1::PackedField::FLOAT64) {
      error = std::string(what) + ": field " + found[k]->name() + " is not FLOAT32/FLOAT64";
      return false;
    }
    if (found[k]->offset() + width > stride) {
      error = std::string(what) + ": field " + found[k]->name() + " extends past point_stride";
      return false;
    }
  }
  const size_t n = cloud.count();
  if (stride == 0 || cloud.data().size() != n * stride) {
    error = std::string(what) + ": data holds " + std::to_string(cloud.data().size()) +
            " bytes, expected count " + std::to_string(n) + " * stride " + std::to_string(stride);
    return false;
  }
  out.resize(n * n_names);
  for (size_t i = 0; i < n; ++i) {
    const size_t base = i * stride;
    for (size_t k = 0; k < n_names; ++k)
      out[i * n_names + k] = read_coord(cloud.data(), base + found[k]->offset(), found[k]->type());
  }
  count = n;
  return true;
}

bool decode_points(const v1::PointCloud& cloud, std::vector<Point3f>& out, std::string& error) {
  static const char* const kNames[] = {"x", "y", "z"};
  std::vector<float> v;
  size_t n = 0;
  out.clear();
  if (!decode_fields(cloud, kNames, 3, "points", v, n, error)) return false;
  out.resize(n);
  for (size_t i = 0; i < n; ++i) out[i] = {v[3 * i], v[3 * i + 1], v[3 * i + 2]};
  return true;
}

bool from_proto(const v1::DepthFlowFrame& f, DepthFlowUpdate& out, std::string& error) {
  static const char* const kNames[] = {"u", "v", "x", "y", "z", "vx", "vy", "vz", "du", "dv"};
  out.header = from_proto(f.header());
  out.has_flow = f.has_flow();
  out.dt_s = f.dt_s();
  out.grid_step_px = static_cast<int>(f.grid_step_px());
  out.image_width = static_cast<int>(f.image_width());
  out.image_height = static_cast<int>(f.image_height());
  out.n_valid = f.n_valid();
  out.ego_motion_source = f.ego_motion().source();
  if (f.ego_motion().rotation_size() == 9)
    std::copy(f.ego_motion().rotation().begin(), f.ego_motion().rotation().end(),
              out.ego_rotation.begin());
  out.ego_translation = from_proto(f.ego_motion().translation());
  out.ego_refined = f.ego_motion().refined();
  out.ego_correction_m = f.ego_motion().correction_m();
  out.ego_correction_deg = f.ego_motion().correction_deg();
  if (f.t_base_rectified_size() == 16)
    std::copy(f.t_base_rectified().begin(), f.t_base_rectified().end(),
              out.t_base_rectified.begin());
  std::vector<float> v;
  size_t n = 0;
  out.grid.clear();
  if (!decode_fields(f.grid(), kNames, 10, "depth_flow.grid", v, n, error)) return false;
  out.grid.resize(n);
  for (size_t i = 0; i < n; ++i) {
    const float* r = &v[10 * i];
    out.grid[i] = {r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8], r[9]};
  }
  return true;
}

ObjectsMessage from_proto(const v1::ObjectsFrame& f) {
  ObjectsMessage out;
  out.header = from_proto(f.header());
  out.detections = f.detections();
  for (const auto& o : f.objects()) {
    out.objects.push_back({o.id(), from_proto(o.centroid()), from_proto(o.velocity()),
                           from_proto(o.extent_min()), from_proto(o.extent_max()),
                           from_proto(o.bbox()), o.points(), o.confidence(), o.age_frames(),
                           o.misses(), o.confirmed()});
  }
  return out;
}

AvoidanceMessage from_proto(const v1::AvoidanceMsg& a) {
  return {from_proto(a.header()),
          from_proto(a.direction()),
          a.magnitude(),
          a.potential(),
          from_proto(a.gradient()),
          a.points(),
          from_proto(a.robot_position())};
}

bool from_proto(const v1::FlowFrame& f, FlowFrame& out, std::string& error) {
  out.header = from_proto(f.header());
  out.summary = from_proto(f.summary());
  return decode_points(f.points(), out.points, error);
}

ErrorCode from_proto(v1::Error::Code code) {
  switch (code) {
    case v1::Error::DECODE:
      return ErrorCode::kDecode;
    case v1::Error::UNKNOWN_REQUEST:
      return ErrorCode::kUnknownRequest;
    case v1::Error::INVALID_ARGUMENT:
      return ErrorCode::kInvalidArgument;
    case v1::Error::OUT_OF_RANGE:
      return ErrorCode::kOutOfRange;
    case v1::Error::FAILED_PRECONDITION:
      return ErrorCode::kFailedPrecondition;
    case v1::Error::NOT_FOUND:
      return ErrorCode::kNotFound;
    case v1::Error::INTERNAL:
      return ErrorCode::kInternal;
    case v1::Error::UNAVAILABLE:
      return ErrorCode::kUnavailable;
    default:
      return ErrorCode::kUnspecified;
  }
}

void to_proto(const SourceContainer& c, v1::SetSourceContainer& out) {
  out.Clear();
  switch (c.shape) {
    case SourceContainer::Shape::kBox:
      to_proto(c.box_min, *out.mutable_box()->mutable_min());
      to_proto(c.box_max, *out.mutable_box()->mutable_max());
      break;
    case SourceContainer::Shape::kCylinder:
      out.mutable_cylinder()->set_radius_m(c.radius_m);
      out.mutable_cylinder()->set_z_min_m(c.z_min_m);
      out.mutable_cylinder()->set_z_max_m(c.z_max_m);
      break;
    case SourceContainer::Shape::kPrism:
      for (const auto& v : c.polygon) {
        out.mutable_prism()->add_polygon(v[0]);
        out.mutable_prism()->add_polygon(v[1]);
      }
      out.mutable_prism()->set_z_min_m(c.z_min_m);
      out.mutable_prism()->set_z_max_m(c.z_max_m);
      break;
  }
  to_proto(c.spout, *out.mutable_spout());
  if (c.margin_px) out.set_margin_px(*c.margin_px);
  if (c.margin_m) out.set_margin_m(*c.margin_m);
  if (c.keep_radius_m) out.set_keep_radius_m(*c.keep_radius_m);
  if (c.keep_length_m) out.set_keep_length_m(*c.keep_length_m);
  if (c.exit_velocity) to_proto(*c.exit_velocity, *out.mutable_exit_velocity());
}

}  // namespace stereoflow::client::detail
