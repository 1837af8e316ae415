#include "daemon/core/roi.hpp"

#include <array>
#include <cmath>

#include "daemon/core/rigid_transform.hpp"

namespace stereoflow {

namespace {

// A cone in the form the inside test wants: unit axis and cos^2 of the half angle, so the test
// needs neither a square root nor a trigonometric call per point.
struct PreparedCone {
  cv::Vec3d apex;
  cv::Vec3d axis;
  double length = 0;
  double cos2 = 1;
  bool valid = false;  // an unusable cone (zero axis, NaN) contains nothing
};

PreparedCone prepare(const RoiCone& in_frame, const Roi& roi) {
  const RoiCone c = roi_cone_to_world(in_frame, roi.frame_to_world(in_frame.frame));
  PreparedCone p;
  const double n = cv::norm(c.axis);
  if (!(n > 0) || !std::isfinite(n) || !(c.half_angle_deg > 0 && c.half_angle_deg < 90)) return p;
  p.apex = c.apex;
  p.axis = c.axis * (1.0 / n);
  p.length = c.length_m;
  const double ca = std::cos(c.half_angle_deg * CV_PI / 180.0);
  p.cos2 = ca * ca;
  p.valid = true;
  return p;
}

bool in_cone(const PreparedCone& c, const cv::Vec3d& p) {
  if (!c.valid) return false;
  const cv::Vec3d d = p - c.apex;
  const double t = d.dot(c.axis);
  if (t < 0 || t > c.length) return false;
  return t * t >= c.cos2 * d.dot(d);
}

// `T_container_world` places world points in the container frame (for container-frame boxes).
bool in_box(const RoiBox& b, const cv::Matx44d& T_container_world, const cv::Vec3d& p_world) {
  const cv::Vec3d p =
      b.frame == RoiFrame::kContainer ? transform_point(T_container_world, p_world) : p_world;
  return p[0] >= b.min[0] && p[0] <= b.max[0] && p[1] >= b.min[1] && p[1] <= b.max[1] &&
         p[2] >= b.min[2] && p[2] <= b.max[2];
}

bool has_volume(const Roi& roi, RoiApply stage) {
  for (const RoiCone& c : roi.cones)
    if (roi_acts_on(c.apply, stage)) return true;
  for (const RoiBox& b : roi.boxes)
    if (roi_acts_on(b.apply, stage)) return true;
  return false;
}

bool has_exclusion(const Roi& roi, RoiApply stage) {
  for (const RoiBox& e : roi.exclusions)
    if (roi_acts_on(e.apply, stage)) return true;
  return false;
}

// `cones` holds the prepared cones of roi.cones, or is null to prepare them on the fly.
bool contains(const Roi& roi, RoiApply stage, bool any_volume, const PreparedCone* cones,
              const cv::Matx44d& T_cw, const cv::Vec3d& p) {
  for (const RoiBox& e : roi.exclusions)
    if (roi_acts_on(e.apply, stage) && in_box(e, T_cw, p)) return false;
  if (!any_volume) return true;
  for (size_t i = 0; i < roi.cones.size(); ++i) {
    if (!roi_acts_on(roi.cones[i].apply, stage)) continue;
    if (in_cone(cones != nullptr ? cones[i] : prepare(roi.cones[i], roi), p)) return true;
  }
  for (const RoiBox& b : roi.boxes)
    if (roi_acts_on(b.apply, stage) && in_box(b, T_cw, p)) return true;
  return false;
}

bool finite(const cv::Vec3d& v) {
  return std::isfinite(v[0]) && std::isfinite(v[1]) && std::isfinite(v[2]);
}

bool valid_apply(RoiApply a) {
  return a == RoiApply::kBoth || a == RoiApply::kImage || a == RoiApply::kPoints;
}

bool valid_frame(RoiFrame f) { return f == RoiFrame::kWorld || f == RoiFrame::kContainer; }

std::string validate_box(const RoiBox& b, const std::string& name) {
  if (!finite(b.min)) return name + ".min: must be finite";
  if (!finite(b.max)) return name + ".max: must be finite";
  static const char* kAxis[3] = {"x", "y", "z"};
  for (int i = 0; i < 3; ++i)
    if (b.min[i] > b.max[i]) return name + ": min must be <= max (" + kAxis[i] + ")";
  if (!valid_apply(b.apply)) return name + ".apply: must be both, image or points";
  if (!valid_frame(b.frame)) return name + ".frame: must be world or container";
  return "";
}

}  // namespace

RoiCone roi_cone_to_world(const RoiCone& c, const cv::Matx44d& T) {
  RoiCone w = c;
  w.apex = transform_point(T, c.apex);
  w.axis = rotation_of(T) * c.axis;
  return w;
}

bool roi_spout_cone(const Roi& roi, RoiCone& cone_world) {
  const RoiCone* found = nullptr;
  for (const RoiCone& c : roi.cones) {
    if (c.apply != RoiApply::kBoth) continue;
    if (found) return false;
    found = &c;
  }
  if (!found) return false;
  cone_world = roi_cone_to_world(*found, roi.frame_to_world(found->frame));
  return true;
}

bool roi_contains(const Roi& roi, const cv::Vec3d& p_world, RoiApply stage) {
  return contains(roi, stage, has_volume(roi, stage), nullptr, rigid_inverse(roi.T_world_container),
                  p_world);
}

void roi_filter_points(const Roi& roi, std::vector<cv::Point3f>& pts) {
  const RoiApply stage = RoiApply::kPoints;
  const bool any_volume = has_volume(roi, stage);
  if (!any_volume && !has_exclusion(roi, stage)) return;
  // Cones are prepared once per call; an ROI with more cones than fit here is still handled,
  // preparing them per point.
  constexpr size_t kMaxPrepared = 32;
  std::array<PreparedCone, kMaxPrepared> prepared;
  const bool fast = roi.cones.size() <= kMaxPrepared;
  if (fast)
    for (size_t i = 0; i < roi.cones.size(); ++i) prepared[i] = prepare(roi.cones[i], roi);
  const cv::Matx44d T_cw = rigid_inverse(roi.T_world_container);
  size_t kept = 0;
  for (size_t i = 0; i < pts.size(); ++i) {
    const cv::Point3f& q = pts[i];
    if (contains(roi, stage, any_volume, fast ? prepared.data() : nullptr, T_cw,
                 cv::Vec3d(q.x, q.y, q.z)))
      pts[kept++] = q;
  }
  pts.resize(kept);
}

std::string roi_validate(const Roi& roi) {
  for (size_t i = 0; i < roi.cones.size(); ++i) {
    const RoiCone& c = roi.cones[i];
    const std::string name = "cones[" + std::to_string(i) + "]";
    if (!finite(c.apex)) return name + ".apex: must be finite";
    if (!finite(c.axis) || !(cv::norm(c.axis) > 1e-9))
      return name + ".axis: must be a finite non-zero vector";
    if (!(c.half_angle_deg > 0 && c.half_angle_deg < 90))
      return name + ".half_angle_deg: must be in (0, 90)";
    if (!(c.length_m > 0) || !std::isfinite(c.length_m))
      return name + ".length_m: must be a positive finite number";
    if (!valid_apply(c.apply)) return name + ".apply: must be both, image or points";
    if (!valid_frame(c.frame)) return name + ".frame: must be world or container";
  }
  for (size_t i = 0; i < roi.boxes.size(); ++i) {
    std::string e = validate_box(roi.boxes[i], "boxes[" + std::to_string(i) + "]");
    if (!e.empty()) return e;
  }
  for (size_t i = 0; i < roi.exclusions.size(); ++i) {
    std::string e = validate_box(roi.exclusions[i], "exclusions[" + std::to_string(i) + "]");
    if (!e.empty()) return e;
  }
  if (!valid_apply(roi.apply)) return "apply: must be both, image or points";
  return "";
}

}  // namespace stereoflow
