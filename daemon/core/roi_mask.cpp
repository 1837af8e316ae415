#include "daemon/core/roi_mask.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>

#include "daemon/core/input_error.hpp"
#include "daemon/core/mat_fill.hpp"
#include "daemon/core/rigid_transform.hpp"

namespace stereoflow {

namespace {

constexpr int kMaxSegments = 64;
// A face has at most kMaxSegments vertices and each of the five clip planes adds at most one.
constexpr int kMaxPolygon = kMaxSegments + 8;

using Polygon = std::array<cv::Vec3d, kMaxPolygon>;

// Sutherland-Hodgman against the half-space plane·[X 1] >= 0. A planar convex polygon gains at
// most one vertex; the bound only guards against rounding on nearly degenerate faces.
int clip(const Polygon& in, int n, const cv::Vec4d& plane, Polygon& out) {
  int m = 0;
  for (int i = 0; i < n && m + 2 <= kMaxPolygon; ++i) {
    const cv::Vec3d& a = in[i];
    const cv::Vec3d& b = in[(i + 1) % n];
    const double da = plane[0] * a[0] + plane[1] * a[1] + plane[2] * a[2] + plane[3];
    const double db = plane[0] * b[0] + plane[1] * b[1] + plane[2] * b[2] + plane[3];
    if (da >= 0) out[m++] = a;
    if ((da >= 0) != (db >= 0)) out[m++] = a + (b - a) * (da / (da - db));
  }
  return m;
}

}  // namespace

RectifiedView RectifiedView::of(const Rectifier& rect, int camera, const cv::Matx44d& T_cw) {
  const cv::Matx34d& P = camera == 0 ? rect.P1() : rect.P2();
  RectifiedView v;
  v.fx = P(0, 0);
  v.fy = P(1, 1);
  v.cx = P(0, 2);
  v.cy = P(1, 2);
  // P = K [I | t]: t = K^-1 p4 moves rectified-left coordinates into this camera's frame.
  const cv::Matx33d K(P(0, 0), P(0, 1), P(0, 2), P(1, 0), P(1, 1), P(1, 2), P(2, 0), P(2, 1),
                      P(2, 2));
  const cv::Vec3d t = K.inv() * cv::Vec3d(P(0, 3), P(1, 3), P(2, 3));
  const cv::Matx33d R_cw(T_cw(0, 0), T_cw(0, 1), T_cw(0, 2), T_cw(1, 0), T_cw(1, 1), T_cw(1, 2),
                         T_cw(2, 0), T_cw(2, 1), T_cw(2, 2));
  v.A = rect.R1() * R_cw;
  v.a = rect.R1() * cv::Vec3d(T_cw(0, 3), T_cw(1, 3), T_cw(2, 3)) + t;
  return v;
}

// One rectified camera and its clipping planes.
struct RoiMaskRenderer::View {
  RectifiedView cam;
  std::array<cv::Vec4d, 5> planes;
};

ConvexRowFill::ConvexRowFill(cv::Size size)
    : size_(size), x_lo_(size.height), x_hi_(size.height), lo_(size.height), hi_(size.height) {}

// Each edge visits only the rows it spans. (cv::fillConvexPoly would copy the vertices into a
// std::vector on every call.)
bool ConvexRowFill::spans(const cv::Point2d* p, int n) {
  double y_lo = p[0].y, y_hi = p[0].y;
  for (int i = 1; i < n; ++i) {
    y_lo = std::min(y_lo, p[i].y);
    y_hi = std::max(y_hi, p[i].y);
  }
  r0_ = std::max(0, static_cast<int>(std::ceil(std::max(y_lo, -1.0) - 0.5)));
  r1_ = std::min(size_.height - 1,
                 static_cast<int>(std::floor(std::min(y_hi, 1.0 * size_.height) + 0.5)));
  if (r0_ > r1_) return false;
  std::fill(x_lo_.begin() + r0_, x_lo_.begin() + r1_ + 1, INFINITY);
  std::fill(x_hi_.begin() + r0_, x_hi_.begin() + r1_ + 1, -INFINITY);
  for (int i = 0; i < n; ++i) {
    cv::Point2d a = p[i], b = p[(i + 1) % n];
    if (a.y > b.y) std::swap(a, b);
    const double dy = b.y - a.y;
    const int ra = std::max(r0_, static_cast<int>(std::ceil(std::max(a.y, -1.0) - 0.5)));
    const int rb =
        std::min(r1_, static_cast<int>(std::floor(std::min(b.y, 1.0 * size_.height) + 0.5)));
    for (int r = ra; r <= rb; ++r) {
      // The part of the edge inside the strip: its end points bound the extent there.
      const double ya = std::max(a.y, r - 0.5), yb = std::min(b.y, r + 0.5);
      const double xa = dy > 0 ? a.x + (b.x - a.x) * (ya - a.y) / dy : a.x;
      const double xb = dy > 0 ? a.x + (b.x - a.x) * (yb - a.y) / dy : b.x;
      x_lo_[r] = std::min({x_lo_[r], xa, xb});
      x_hi_[r] = std::max({x_hi_[r], xa, xb});
    }
  }
  for (int r = r0_; r <= r1_; ++r) {
    if (!(x_lo_[r] <= x_hi_[r])) {
      lo_[r] = 0;
      hi_[r] = -1;
      continue;
    }
    lo_[r] = static_cast<int>(std::ceil(std::clamp(x_lo_[r], -1.0, 1.0 * size_.width) - 0.5));
    hi_[r] = static_cast<int>(std::floor(std::clamp(x_hi_[r], -1.0, 1.0 * size_.width) + 0.5));
    lo_[r] = std::max(0, lo_[r]);
    hi_[r] = std::min(size_.width - 1, hi_[r]);
  }
  return true;
}

void ConvexRowFill::fill(cv::Mat& mask, const cv::Point2d* p, int n, uint8_t value) {
  if (!spans(p, n)) return;
  for (int r = r0_; r <= r1_; ++r)
    if (lo_[r] <= hi_[r])
      std::memset(mask.ptr<uint8_t>(r) + lo_[r], value, static_cast<size_t>(hi_[r] - lo_[r] + 1));
}

RoiMaskRenderer::RoiMaskRenderer(const Rectifier& rect) : RoiMaskRenderer(rect, Params{}) {}

RoiMaskRenderer::RoiMaskRenderer(const Rectifier& rect, const Params& p)
    : rect_(rect), params_(p), fill_(rect.size()) {
  params_.cone_segments = std::clamp(params_.cone_segments, 8, kMaxSegments);
  if (!(params_.near_m > 0)) params_.near_m = 1e-3;
  params_.margin_px = std::max(0, params_.margin_px);
}

void RoiMaskRenderer::draw_face(const cv::Vec3d* verts, int n, const cv::Vec3d& interior,
                                const View& view, cv::Mat& mask, uint8_t value) {
  Polygon poly, tmp;
  for (int i = 0; i < n; ++i) poly[i] = view.cam.to_camera(verts[i]);
  // Outward normal of the planar face; only faces turned away from the camera are drawn, since
  // every ray through the (convex, closed) volume leaves it through one of them.
  cv::Vec3d normal = (poly[1] - poly[0]).cross(poly[n - 1] - poly[0]);
  if (normal.dot(poly[0] - view.cam.to_camera(interior)) < 0) normal = -normal;
  if (!(normal.dot(poly[0]) > 0)) return;
  for (const cv::Vec4d& plane : view.planes) {
    n = clip(poly, n, plane, tmp);
    if (n < 3) return;
    std::copy(tmp.begin(), tmp.begin() + n, poly.begin());
  }
  std::array<cv::Point2d, kMaxPolygon> px;
  for (int i = 0; i < n; ++i) px[i] = view.cam.pixel(poly[i]);
  fill_.fill(mask, px.data(), n, value);
}

void RoiMaskRenderer::draw_cone(const RoiCone& cone_in_frame, const cv::Matx44d& T,
                                const View& view, cv::Mat& mask, uint8_t value) {
  const RoiCone c = roi_cone_to_world(cone_in_frame, T);
  const double norm = cv::norm(c.axis);
  if (!(norm > 0) || !(c.half_angle_deg > 0 && c.half_angle_deg < 90) || !(c.length_m > 0)) return;
  const cv::Vec3d axis = c.axis * (1.0 / norm);
  // Any two unit vectors orthogonal to the axis span the base circle.
  const cv::Vec3d helper = std::abs(axis[0]) < 0.9 ? cv::Vec3d(1, 0, 0) : cv::Vec3d(0, 1, 0);
  const cv::Vec3d e1 = cv::normalize(axis.cross(helper));
  const cv::Vec3d e2 = axis.cross(e1);
  const int n = params_.cone_segments;
  // Circumscribed polygon: the pyramid contains the cone.
  const double radius =
      c.length_m * std::tan(c.half_angle_deg * CV_PI / 180.0) / std::cos(CV_PI / n);
  const cv::Vec3d centre = c.apex + axis * c.length_m;
  const cv::Vec3d interior = c.apex + axis * (0.75 * c.length_m);
  std::array<cv::Vec3d, kMaxSegments> ring;
  for (int i = 0; i < n; ++i) {
    const double phi = 2.0 * CV_PI * i / n;
    ring[i] = centre + (e1 * std::cos(phi) + e2 * std::sin(phi)) * radius;
  }
  for (int i = 0; i < n; ++i) {
    const cv::Vec3d tri[3] = {c.apex, ring[i], ring[(i + 1) % n]};
    draw_face(tri, 3, interior, view, mask, value);
  }
  draw_face(ring.data(), n, interior, view, mask, value);
}

void RoiMaskRenderer::draw_box(const RoiBox& b, const cv::Matx44d& T, const View& view,
                               cv::Mat& mask, uint8_t value) {
  if (!(b.min[0] <= b.max[0] && b.min[1] <= b.max[1] && b.min[2] <= b.max[2])) return;
  // Corners in the box's frame, then in the world (a container-frame box is axis-aligned there).
  auto corner = [&](int i) {
    return transform_point(T, cv::Vec3d(i & 1 ? b.max[0] : b.min[0], i & 2 ? b.max[1] : b.min[1],
                                        i & 4 ? b.max[2] : b.min[2]));
  };
  const cv::Vec3d interior = transform_point(T, (b.min + b.max) * 0.5);
  // Faces as corner indices in cyclic order.
  static constexpr int kFaces[6][4] = {{0, 2, 6, 4}, {1, 3, 7, 5}, {0, 1, 5, 4},
                                       {2, 3, 7, 6}, {0, 1, 3, 2}, {4, 5, 7, 6}};
  for (const auto& f : kFaces) {
    const cv::Vec3d quad[4] = {corner(f[0]), corner(f[1]), corner(f[2]), corner(f[3])};
    draw_face(quad, 4, interior, view, mask, value);
  }
}

void RoiMaskRenderer::render(const Roi& roi, const cv::Matx44d& T_world_camera, cv::Mat& mask_left,
                             cv::Mat& mask_right) {
  const cv::Size size = rect_.size();
  mask_left.create(size, CV_8UC1);
  mask_right.create(size, CV_8UC1);
  constexpr RoiApply kStage = RoiApply::kImage;
  bool any_volume = false, any_exclusion = false;
  for (const RoiCone& c : roi.cones) any_volume |= roi_acts_on(c.apply, kStage);
  for (const RoiBox& b : roi.boxes) any_volume |= roi_acts_on(b.apply, kStage);
  for (const RoiBox& e : roi.exclusions) any_exclusion |= roi_acts_on(e.apply, kStage);
  if (!any_volume && !any_exclusion) {
    fill_bytes(mask_left, 255);
    fill_bytes(mask_right, 255);
    return;
  }
  const double det = cv::determinant(T_world_camera);
  if (!(std::abs(det) > 1e-12) || !std::isfinite(det))
    throw InputError("roi_mask: T_world_camera", "must be an invertible transform");
  const cv::Matx44d T_cw = T_world_camera.inv(cv::DECOMP_LU);
  const uint8_t base = any_volume ? 0 : 255;
  cv::Mat* masks[2] = {&mask_left, &mask_right};
  const double m = params_.margin_px;
  for (int i = 0; i < 2; ++i) {
    View view;
    view.cam = RectifiedView::of(rect_, i, T_cw);
    const RectifiedView& c = view.cam;
    const double w = size.width - 1 + m, h = size.height - 1 + m;
    view.planes = {cv::Vec4d(0, 0, 1, -params_.near_m), cv::Vec4d(c.fx, 0, c.cx + m, 0),  // u >= -m
                   cv::Vec4d(-c.fx, 0, w - c.cx, 0),   // u <= W - 1 + m
                   cv::Vec4d(0, c.fy, c.cy + m, 0),    // v >= -m
                   cv::Vec4d(0, -c.fy, h - c.cy, 0)};  // v <= H - 1 + m
    cv::Mat& mask = *masks[i];
    fill_bytes(mask, base);
    for (const RoiCone& c : roi.cones)
      if (roi_acts_on(c.apply, kStage)) draw_cone(c, roi.frame_to_world(c.frame), view, mask, 255);
    for (const RoiBox& b : roi.boxes)
      if (roi_acts_on(b.apply, kStage)) draw_box(b, roi.frame_to_world(b.frame), view, mask, 255);
    for (const RoiBox& e : roi.exclusions)
      if (roi_acts_on(e.apply, kStage)) draw_box(e, roi.frame_to_world(e.frame), view, mask, 0);
  }
}

}  // namespace stereoflow
