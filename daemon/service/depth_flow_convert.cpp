#include "daemon/service/depth_flow_convert.hpp"

#include <cmath>
#include <string>

#include "daemon/service/proto_convert.hpp"

namespace stereoflow {
namespace {

using Code = v1::Error::Code;

void set_vec(const cv::Vec3f& v, v1::Vec3* out) {
  out->set_x(v[0]);
  out->set_y(v[1]);
  out->set_z(v[2]);
}

const char* ego_source(const RelativeFlow& r) {
  if (!r.has_motion) return "none";
  return r.estimated ? "estimated" : "odometry";
}

cv::Vec3d finite_vec(const v1::Vec3& v, const std::string& path, double limit, const char* unit) {
  const cv::Vec3d out(v.x(), v.y(), v.z());
  for (int i = 0; i < 3; ++i) {
    if (!std::isfinite(out[i]))
      throw RequestError(Code::Error_Code_INVALID_ARGUMENT, path + "." + std::string(1, "xyz"[i]),
                         "must be a finite number");
  }
  if (cv::norm(out) > limit)
    throw RequestError(Code::Error_Code_OUT_OF_RANGE, path,
                       "magnitude above " + std::to_string(static_cast<int>(limit)) + " " + unit);
  return out;
}

}  // namespace

void depth_flow_grid_to_proto(const DepthFlowFrame& f, int step_px, v1::PointCloud& out) {
  out.set_frame_id(kRectifiedLeftFrame);
  out.set_point_stride(4 * kGridFields);
  if (out.fields_size() != kGridFields) {
    out.clear_fields();
    for (int i = 0; i < kGridFields; ++i) {
      v1::PackedField* fd = out.add_fields();
      fd->set_name(kGridFieldNames[i]);
      fd->set_offset(static_cast<uint32_t>(4 * i));
      fd->set_type(v1::PackedField::FLOAT32);
    }
  }
  std::string* data = out.mutable_data();
  data->clear();
  uint32_t count = 0;
  const DepthFlowField& d = f.field;
  const bool usable = f.has_flow && !d.valid.empty() && !f.relative.velocity_mps.empty() &&
                      d.valid.size() == f.relative.velocity_mps.size();
  if (usable) {
    const int step = std::max(1, step_px);
    const int w = d.valid.cols, h = d.valid.rows;
    // Capacity for every grid point: one reservation, then the string's buffer is reused.
    data->reserve(static_cast<size_t>((w + step - 1) / step) *
                  static_cast<size_t>((h + step - 1) / step) * 4 * kGridFields);
    float rec[kGridFields];
    for (int v = step / 2; v < h; v += step) {
      const uint8_t* ok = d.valid.ptr<uint8_t>(v);
      const cv::Vec3f* pos = d.position_m.ptr<cv::Vec3f>(v);
      const cv::Vec3f* vel = f.relative.velocity_mps.ptr<cv::Vec3f>(v);
      const cv::Vec3f* mv = d.motion_px.ptr<cv::Vec3f>(v);
      for (int u = step / 2; u < w; u += step) {
        if (!ok[u]) continue;
        rec[0] = static_cast<float>(u);
        rec[1] = static_cast<float>(v);
        for (int k = 0; k < 3; ++k) rec[2 + k] = pos[u][k];
        for (int k = 0; k < 3; ++k) rec[5 + k] = vel[u][k];
        rec[8] = mv[u][0];
        rec[9] = mv[u][1];
        // x86-64 and aarch64 are little-endian, as the wire format requires.
        data->append(reinterpret_cast<const char*>(rec), sizeof rec);
        ++count;
      }
    }
  }
  out.set_count(count);
}

void depth_flow_to_proto(const DepthFlowFrame& f, int step_px, const cv::Matx44d& T_base_rect,
                         bool with_grid, v1::DepthFlowFrame& out) {
  out.set_has_flow(f.has_flow);
  out.set_dt_s(f.has_flow ? f.field.dt_s : 0.0);
  out.set_grid_step_px(static_cast<uint32_t>(std::max(1, step_px)));
  out.set_image_width(static_cast<uint32_t>(f.disparity_px.cols));
  out.set_image_height(static_cast<uint32_t>(f.disparity_px.rows));
  if (with_grid)
    depth_flow_grid_to_proto(f, step_px, *out.mutable_grid());
  else
    out.clear_grid();
  out.set_n_valid(static_cast<uint32_t>(f.has_flow ? f.field.n_valid : 0));
  v1::EgoMotion* e = out.mutable_ego_motion();
  e->set_source(f.has_flow ? ego_source(f.relative) : "none");
  e->clear_rotation();
  for (int i = 0; i < 9; ++i) e->add_rotation(f.relative.motion.R.val[i]);
  e->mutable_translation()->set_x(f.relative.motion.t[0]);
  e->mutable_translation()->set_y(f.relative.motion.t[1]);
  e->mutable_translation()->set_z(f.relative.motion.t[2]);
  e->set_inliers(static_cast<uint32_t>(std::max(0, f.relative.inliers)));
  e->set_samples(static_cast<uint32_t>(std::max(0, f.relative.samples)));
  const bool odo = f.has_flow && f.relative.has_odometry;
  e->set_has_odometry(odo);
  e->clear_odometry_rotation();
  for (int i = 0; i < 9; ++i) e->add_odometry_rotation(f.relative.odometry_motion.R.val[i]);
  e->mutable_odometry_translation()->set_x(f.relative.odometry_motion.t[0]);
  e->mutable_odometry_translation()->set_y(f.relative.odometry_motion.t[1]);
  e->mutable_odometry_translation()->set_z(f.relative.odometry_motion.t[2]);
  e->set_refined(odo && f.relative.refined);
  e->set_correction_m(odo ? f.relative.correction_m : 0.0);
  e->set_correction_deg(odo ? f.relative.correction_deg : 0.0);
  matx_to_proto(T_base_rect, *out.mutable_t_base_rectified());
}

void objects_to_proto(const DepthFlowFrame& f, v1::ObjectsFrame& out) {
  out.clear_objects();
  for (const TrackedObject& t : f.objects) {
    v1::TrackedObject* o = out.add_objects();
    o->set_id(static_cast<uint32_t>(t.id));
    set_vec(t.position_m, o->mutable_centroid());
    set_vec(t.velocity_mps, o->mutable_velocity());
    set_vec(t.min_m, o->mutable_extent_min());
    set_vec(t.max_m, o->mutable_extent_max());
    v1::ImageRect* r = o->mutable_bbox();
    r->set_x(t.bbox_px.x);
    r->set_y(t.bbox_px.y);
    r->set_width(t.bbox_px.width);
    r->set_height(t.bbox_px.height);
    o->set_points(static_cast<uint32_t>(std::max(0, t.points)));
    o->set_confidence(t.confidence);
    o->set_age_frames(static_cast<uint32_t>(std::max(0, t.age_frames)));
    o->set_misses(static_cast<uint32_t>(std::max(0, t.misses)));
    o->set_confirmed(t.confirmed);
  }
  out.set_detections(static_cast<uint32_t>(f.detections.size()));
}

void avoidance_to_proto(const AvoidanceResult& a, const cv::Vec3f& robot_position_m,
                        v1::AvoidanceMsg& out) {
  set_vec(a.direction, out.mutable_direction());
  out.set_magnitude(a.magnitude);
  out.set_potential(a.potential);
  set_vec(a.gradient, out.mutable_gradient());
  out.set_points(static_cast<uint32_t>(std::max(0, a.points)));
  set_vec(robot_position_m, out.mutable_robot_position());
}

std::vector<OdometryInput> odometry_from_proto(const v1::StreamOdometry& m, int64_t last_t_ns,
                                               int64_t now_ns) {
  const std::string base = "stream_odometry.samples";
  if (m.samples_size() == 0)
    throw RequestError(Code::Error_Code_INVALID_ARGUMENT, base,
                       "at least one sample (a pose or a twist)");
  if (m.samples_size() > kMaxOdometrySamples)
    throw RequestError(Code::Error_Code_OUT_OF_RANGE, base,
                       "at most " + std::to_string(kMaxOdometrySamples) + " samples per request");
  std::vector<OdometryInput> out;
  out.reserve(static_cast<size_t>(m.samples_size()));
  int64_t prev = last_t_ns;
  for (int i = 0; i < m.samples_size(); ++i) {
    const v1::OdometrySample& s = m.samples(i);
    const std::string p = base + "[" + std::to_string(i) + "]";
    if (s.t_ns() < 0)
      throw RequestError(Code::Error_Code_OUT_OF_RANGE, p + ".t_ns", "must be >= 0 (0 = now)");
    OdometryInput in;
    in.t_ns = s.t_ns() == 0 ? now_ns : s.t_ns();
    check_not_far_ahead(in.t_ns, now_ns, p + ".t_ns");
    if (in.t_ns <= prev)
      throw RequestError(
          Code::Error_Code_OUT_OF_RANGE, p + ".t_ns",
          "must be later than the previous odometry sample (t_ns " + std::to_string(prev) + ")");
    switch (s.motion_case()) {
      case v1::OdometrySample::kPose:
        in.is_pose = true;
        in.T_odom_base = pose_from_proto(s.pose().m(), p + ".pose.m", 1e6);
        break;
      case v1::OdometrySample::kTwist:
        in.v_mps = finite_vec(s.twist().linear_mps(), p + ".twist.linear_mps", 100.0, "m/s");
        in.omega_radps =
            finite_vec(s.twist().angular_radps(), p + ".twist.angular_radps", 100.0, "rad/s");
        break;
      case v1::OdometrySample::MOTION_NOT_SET:
      default:
        throw RequestError(Code::Error_Code_INVALID_ARGUMENT, p, "needs a pose or a twist");
    }
    prev = in.t_ns;
    out.push_back(in);
  }
  return out;
}

}  // namespace stereoflow
