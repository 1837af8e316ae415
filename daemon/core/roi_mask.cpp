#include "daemon/core/roi_mask.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>

#include "daemon/core/input_error.hpp"
#include "daemon/core/mat_fill.hpp"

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

// One rectified camera: world -> camera frame, intrinsics and the clipping planes.
struct RoiMaskRenderer::View {
  cv::Matx33d A;
  cv::Vec3d a;
  double fx, fy, cx, cy;
  std::array<cv::Vec4d, 5> planes;

  cv::Vec3d to_camera(const cv::Vec3d& X) const { return A * X + a; }
};

// Sets every pixel that a convex polygon (image coordinates, pixel centres at integers) touches:
// row r covers y in [r - 0.5, r + 0.5], and within it the polygon's horizontal extent is taken
// over the whole strip, so adjacent faces never leave a gap between them and the mask errs on
// the side of inside by at most one pixel. Each edge visits only the rows it spans.
// (cv::fillConvexPoly would copy the vertices into a std::vector on every call.)
void RoiMaskRenderer::fill_convex(cv::Mat& mask, const cv::Point2d* p, int n, uint8_t value) {
  double y_lo = p[0].y, y_hi = p[0].y;
  for (int i = 1; i < n; ++i) {
    y_lo = std::min(y_lo, p[i].y);
    y_hi = std::max(y_hi, p[i].y);
  }
  const int r0 = std::max(0, static_cast<int>(std::ceil(y_lo - 0.5)));
  const int r1 = std::min(mask.rows - 1, static_cast<int>(std::floor(y_hi + 0.5)));
  if (r0 > r1) return;
  std::fill(row_lo_.begin() + r0, row_lo_.begin() + r1 + 1, INFINITY);
  std::fill(row_hi_.begin() + r0, row_hi_.begin() + r1 + 1, -INFINITY);
  for (int i = 0; i < n; ++i) {
    cv::Point2d a = p[i], b = p[(i + 1) % n];
    if (a.y > b.y) std::swap(a, b);
    const double dy = b.y - a.y;
    const int ra = std::max(r0, static_cast<int>(std::ceil(a.y - 0.5)));
    const int rb = std::min(r1, static_cast<int>(std::floor(b.y + 0.5)));
    for (int r = ra; r <= rb; ++r) {
      // The part of the edge inside the strip: its end points bound the extent there.
      const double ya = std::max(a.y, r - 0.5), yb = std::min(b.y, r + 0.5);
      const double xa = dy > 0 ? a.x + (b.x - a.x) * (ya - a.y) / dy : a.x;
      const double xb = dy > 0 ? a.x + (b.x - a.x) * (yb - a.y) / dy : b.x;
      row_lo_[r] = std::min({row_lo_[r], xa, xb});
      row_hi_[r] = std::max({row_hi_[r], xa, xb});
    }
  }
  for (int r = r0; r <= r1; ++r) {
    if (!(row_lo_[r] <= row_hi_[r])) continue;
    const int c0 = std::max(0, static_cast<int>(std::ceil(row_lo_[r] - 0.5)));
    const int c1 = std::min(mask.cols - 1, static_cast<int>(std::floor(row_hi_[r] + 0.5)));
    if (c0 <= c1) std::memset(mask.ptr<uint8_t>(r) + c0, value, static_cast<size_t>(c1 - c0 + 1));
  }
}

RoiMaskRenderer::RoiMaskRenderer(const Rectifier& rect) : RoiMaskRenderer(rect, Params{}) {}

RoiMaskRenderer::RoiMaskRenderer(const Rectifier& rect, const Params& p)
    : rect_(rect), params_(p) {
  params_.cone_segments = std::clamp(params_.cone_segments, 8, kMaxSegments);
  if (!(params_.near_m > 0)) params_.near_m = 1e-3;
  params_.margin_px = std::max(0, params_.margin_px);
  row_lo_.assign(rect.size().height, 0.0);
  row_hi_.assign(rect.size().height, 0.0);
}

void RoiMaskRenderer::draw_face(const cv::Vec3d* verts, int n, const cv::Vec3d& interior,
                                const View& view, cv::Mat& mask, uint8_t value) {
  Polygon poly, tmp;
  for (int i = 0; i < n; ++i) poly[i] = view.to_camera(verts[i]);
  // Outward normal of the planar face; only faces turned away from the camera are drawn, since
  // every ray through the (convex, closed) volume leaves it through one of them.
  cv::Vec3d normal = (poly[1] - poly[0]).cross(poly[n - 1] - poly[0]);
  if (normal.dot(poly[0] - view.to_camera(interior)) < 0) normal = -normal;
  if (!(normal.dot(poly[0]) > 0)) return;
  for (const cv::Vec4d& plane : view.planes) {
    n = clip(poly, n, plane, tmp);
    if (n < 3) return;
    std::copy(tmp.begin(), tmp.begin() + n, poly.begin());
  }
  std::array<cv::Point2d, kMaxPolygon> px;
  for (int i = 0; i < n; ++i) {
    const double iz = 1.0 / poly[i][2];
    px[i] = {view.fx * poly[i][0] * iz + view.cx, view.fy * poly[i][1] * iz + view.cy};
  }
  fill_convex(mask, px.data(), n, value);
}

void RoiMaskRenderer::draw_cone(const RoiCone& c, const View& view, cv::Mat& mask,
                                uint8_t value) {
  const double norm = cv::norm(c.axis);
  if (!(norm > 0) || !(c.half_angle_deg > 0 && c.half_angle_deg < 90) || !(c.length_m > 0)) return;
  const cv::Vec3d axis = c.axis * (1.0 / norm);
  // Any two unit vectors orthogonal to the axis span the base circle.
  const cv::Vec3d helper = std::abs(axis[0]) < 0.9 ? cv::Vec3d(1, 0, 0) : cv::Vec3d(0, 1, 0);
  const cv::Vec3d e1 = cv::normalize(axis.cross(helper));
  const cv::Vec3d e2 = axis.cross(e1);
  const int n = params_.cone_segments;
  // Circumscribed polygon: the pyramid contains the cone.
  const double radius = c.length_m * std::tan(c.half_angle_deg * CV_PI / 180.0) / std::cos(CV_PI / n);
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

void RoiMaskRenderer::draw_box(const RoiBox& b, const View& view, cv::Mat& mask,
                               uint8_t value) {
  if (!(b.min[0] <= b.max[0] && b.min[1] <= b.max[1] && b.min[2] <= b.max[2])) return;
  auto corner = [&](int i) {
    return cv::Vec3d(i & 1 ? b.max[0] : b.min[0], i & 2 ? b.max[1] : b.min[1],
                     i & 4 ? b.max[2] : b.min[2]);
  };
  const cv::Vec3d interior = (b.min + b.max) * 0.5;
  // Faces as corner indices in cyclic order.
  static constexpr int kFaces[6][4] = {{0, 2, 6, 4}, {1, 3, 7, 5}, {0, 1, 5, 4},
                                       {2, 3, 7, 6}, {0, 1, 3, 2}, {4, 5, 7, 6}};
  for (const auto& f : kFaces) {
    const cv::Vec3d quad[4] = {corner(f[0]), corner(f[1]), corner(f[2]), corner(f[3])};
    draw_face(quad, 4, interior, view, mask, value);
  }
}

void RoiMaskRenderer::render(const Roi& roi, const cv::Matx44d& T_world_camera,
                             cv::Mat& mask_left, cv::Mat& mask_right) {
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
  const cv::Matx33d R_cw(T_cw(0, 0), T_cw(0, 1), T_cw(0, 2), T_cw(1, 0), T_cw(1, 1), T_cw(1, 2),
                         T_cw(2, 0), T_cw(2, 1), T_cw(2, 2));
  const cv::Vec3d t_cw(T_cw(0, 3), T_cw(1, 3), T_cw(2, 3));
  const uint8_t base = any_volume ? 0 : 255;
  const cv::Matx34d* Ps[2] = {&rect_.P1(), &rect_.P2()};
  cv::Mat* masks[2] = {&mask_left, &mask_right};
  const double m = params_.margin_px;
  for (int i = 0; i < 2; ++i) {
    const cv::Matx34d& P = *Ps[i];
    View view;
    view.fx = P(0, 0);
    view.fy = P(1, 1);
    view.cx = P(0, 2);
    view.cy = P(1, 2);
    // P = K [I | t]: t = K^-1 p4 moves rectified-left coordinates into this camera's frame.
    const cv::Matx33d K(P(0, 0), P(0, 1), P(0, 2), P(1, 0), P(1, 1), P(1, 2), P(2, 0), P(2, 1),
                        P(2, 2));
    const cv::Vec3d t = K.inv() * cv::Vec3d(P(0, 3), P(1, 3), P(2, 3));
    view.A = rect_.R1() * R_cw;
    view.a = rect_.R1() * t_cw + t;
    const double w = size.width - 1 + m, h = size.height - 1 + m;
    view.planes = {cv::Vec4d(0, 0, 1, -params_.near_m),
                   cv::Vec4d(view.fx, 0, view.cx + m, 0),   // u >= -m
                   cv::Vec4d(-view.fx, 0, w - view.cx, 0),  // u <= W - 1 + m
                   cv::Vec4d(0, view.fy, view.cy + m, 0),   // v >= -m
                   cv::Vec4d(0, -view.fy, h - view.cy, 0)};  // v <= H - 1 + m
    cv::Mat& mask = *masks[i];
    fill_bytes(mask, base);
    for (const RoiCone& c : roi.cones)
      if (roi_acts_on(c.apply, kStage)) draw_cone(c, view, mask, 255);
    for (const RoiBox& b : roi.boxes)
      if (roi_acts_on(b.apply, kStage)) draw_box(b, view, mask, 255);
    for (const RoiBox& e : roi.exclusions)
      if (roi_acts_on(e.apply, kStage)) draw_box(e, view, mask, 0);
  }
}

}  // namespace stereoflow
