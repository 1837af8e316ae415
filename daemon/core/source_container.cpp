#include "daemon/core/source_container.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "daemon/core/rigid_transform.hpp"

namespace stereoflow {
namespace {

constexpr double kNearM = 1e-3;  // near clipping plane in front of each rectified camera
constexpr double kMaxSizeM = 10.0;
constexpr double kMaxMarginPx = 1000.0;
constexpr double kGravity = 9.81;     // m/s², along the world's -z
constexpr double kArcStepS = 2.5e-4;  // time step of the arc-length integration

bool finite(const cv::Vec3d& v) {
  return std::isfinite(v[0]) && std::isfinite(v[1]) && std::isfinite(v[2]);
}

double cross(const cv::Point2d& o, const cv::Point2d& a, const cv::Point2d& b) {
  return (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x);
}

// Andrew's monotone chain, in place: p[0..n) becomes the hull (counter-clockwise in a y-up
// sense), returns its size. `out` needs n + 1 slots. No allocation.
int convex_hull(cv::Point2d* p, int n, cv::Point2d* out) {
  if (n < 3) {
    std::copy(p, p + n, out);
    return n;
  }
  std::sort(p, p + n, [](const cv::Point2d& a, const cv::Point2d& b) {
    return a.x < b.x || (a.x == b.x && a.y < b.y);
  });
  int k = 0;
  for (int i = 0; i < n; ++i) {
    while (k >= 2 && cross(out[k - 2], out[k - 1], p[i]) <= 0) --k;
    out[k++] = p[i];
  }
  for (int i = n - 2, t = k + 1; i >= 0; --i) {
    while (k >= t && cross(out[k - 2], out[k - 1], p[i]) <= 0) --k;
    out[k++] = p[i];
  }
  return k - 1;
}

// Twice the signed area of a polygon (> 0: counter-clockwise).
double signed_area2(const std::vector<cv::Vec2d>& poly) {
  double a = 0;
  for (size_t i = 0; i < poly.size(); ++i) {
    const cv::Vec2d& p = poly[i];
    const cv::Vec2d& q = poly[(i + 1) % poly.size()];
    a += p[0] * q[1] - q[0] * p[1];
  }
  return a;
}

}  // namespace

std::string source_container_validate(const SourceContainerModel& c) {
  auto size_ok = [](double v) { return std::isfinite(v) && v > 0 && v <= 2 * kMaxSizeM; };
  auto z_range = [&](const char* name) -> std::string {
    if (!std::isfinite(c.z_min_m) || !std::isfinite(c.z_max_m))
      return std::string(name) + ".z_min_m/z_max_m: must be finite";
    if (std::abs(c.z_min_m) > kMaxSizeM || std::abs(c.z_max_m) > kMaxSizeM)
      return std::string(name) + ".z_min_m/z_max_m: must be within 10 m of the container origin";
    if (!(c.z_max_m > c.z_min_m)) return std::string(name) + ": z_max_m must be > z_min_m";
    return "";
  };
  switch (c.shape) {
    case SourceContainerModel::Shape::kBox: {
      if (!finite(c.box_min)) return "box.min: must be finite";
      if (!finite(c.box_max)) return "box.max: must be finite";
      static const char* kAxis[3] = {"x", "y", "z"};
      for (int i = 0; i < 3; ++i) {
        if (std::abs(c.box_min[i]) > kMaxSizeM || std::abs(c.box_max[i]) > kMaxSizeM)
          return std::string("box: must be within 10 m of the container origin (") + kAxis[i] + ")";
        if (!(c.box_max[i] > c.box_min[i]))
          return std::string("box: min must be < max (") + kAxis[i] + ")";
      }
      break;
    }
    case SourceContainerModel::Shape::kCylinder: {
      if (!size_ok(c.radius_m) || c.radius_m > kMaxSizeM)
        return "cylinder.radius_m: must be in (0, 10] m";
      const std::string e = z_range("cylinder");
      if (!e.empty()) return e;
      break;
    }
    case SourceContainerModel::Shape::kPrism: {
      const size_t n = c.polygon.size();
      if (n < 3 || n > SourceContainerModel::kMaxPolygon)
        return "prism.polygon: expected 3..64 x,y vertices";
      for (size_t i = 0; i < n; ++i)
        if (!std::isfinite(c.polygon[i][0]) || !std::isfinite(c.polygon[i][1]) ||
            std::abs(c.polygon[i][0]) > kMaxSizeM || std::abs(c.polygon[i][1]) > kMaxSizeM)
          return "prism.polygon[" + std::to_string(i) +
                 "]: must be finite, within 10 m of the container origin";
      // Strictly convex and simple: every turn the same way, and one turn in total.
      const double sign = signed_area2(c.polygon) >= 0 ? 1.0 : -1.0;
      double turning = 0;
      for (size_t i = 0; i < n; ++i) {
        const cv::Vec2d a = c.polygon[(i + 1) % n] - c.polygon[i];
        const cv::Vec2d b = c.polygon[(i + 2) % n] - c.polygon[(i + 1) % n];
        const double z = a[0] * b[1] - a[1] * b[0];
        if (!(cv::norm(a) > 1e-6))
          return "prism.polygon[" + std::to_string(i) + "]: repeats the previous vertex";
        if (!(sign * z > 1e-12))
          return "prism.polygon: must be strictly convex (vertex " + std::to_string((i + 1) % n) +
                 ")";
        turning += std::atan2(z, a.dot(b));
      }
      if (std::abs(std::abs(turning) - 2 * CV_PI) > 1e-6)
        return "prism.polygon: must be a simple convex polygon (it winds more than once)";
      const std::string e = z_range("prism");
      if (!e.empty()) return e;
      break;
    }
    default:
      return "shape: must be box, cylinder or prism";
  }
  if (!finite(c.spout) || cv::norm(c.spout) > kMaxSizeM)
    return "spout: must be finite, within 10 m of the container origin";
  if (!(c.margin_px >= 0 && c.margin_px <= kMaxMarginPx))
    return "margin_px: must be in [0, 1000] px";
  if (!(c.margin_m >= 0 && c.margin_m <= 1.0)) return "margin_m: must be in [0, 1] m";
  if (!(c.keep_radius_m > 0 && c.keep_radius_m <= 1.0)) return "keep_radius_m: must be in (0, 1] m";
  if (!(c.keep_length_m > 0 && c.keep_length_m <= 1.0)) return "keep_length_m: must be in (0, 1] m";
  if (!finite(c.exit_velocity) ||
      cv::norm(c.exit_velocity) > SourceContainerModel::kMaxExitSpeedMps)
    return "exit_velocity: must be finite, at most 10 m/s";
  return "";
}

SourceContainerExclusion::SourceContainerExclusion(const Rectifier& rect)
    : rect_(rect),
      px_(kMaxPixels * kGrowDirs),
      hull_(kMaxPixels * kGrowDirs + 1),
      keep_px_(kTubeNodes * kGrowDirs),
      keep_hull_(kTubeNodes * kGrowDirs + 1),
      fill_(rect.size()),
      keep_fill_(rect.size()) {}

void SourceContainerExclusion::set(const SourceContainerModel& c) {
  c_ = c;
  const double m = c.margin_m;
  std::vector<cv::Vec2d> poly;
  switch (c.shape) {
    case SourceContainerModel::Shape::kBox:
      poly = {{c.box_min[0], c.box_min[1]},
              {c.box_max[0], c.box_min[1]},
              {c.box_max[0], c.box_max[1]},
              {c.box_min[0], c.box_max[1]}};
      z0_ = c.box_min[2] - m;
      z1_ = c.box_max[2] + m;
      break;
    case SourceContainerModel::Shape::kCylinder:
      // In the images: the 32-gon that circumscribes the grown circle (it contains it).
      for (int i = 0; i < kCylinderSides; ++i) {
        const double a = 2 * CV_PI * i / kCylinderSides,
                     r = (c.radius_m + m) / std::cos(CV_PI / kCylinderSides);
        poly.emplace_back(r * std::cos(a), r * std::sin(a));
      }
      z0_ = c.z_min_m - m;
      z1_ = c.z_max_m + m;
      break;
    case SourceContainerModel::Shape::kPrism:
      poly = c.polygon;
      if (signed_area2(poly) < 0) std::reverse(poly.begin(), poly.end());
      z0_ = c.z_min_m - m;
      z1_ = c.z_max_m + m;
      break;
  }
  const int n = static_cast<int>(std::min(poly.size(), ring_.size()));
  ring_n_ = n;
  if (c.shape == SourceContainerModel::Shape::kCylinder) {
    std::copy(poly.begin(), poly.begin() + n, ring_.begin());
  } else {
    // Each side moved out by m along its normal; a vertex moves to where its two sides meet.
    auto normal = [&](int i) {  // outward normal of side i -> i+1 (counter-clockwise)
      const cv::Vec2d d = poly[(i + 1) % n] - poly[i];
      return cv::Vec2d(d[1], -d[0]) * (1.0 / cv::norm(d));
    };
    for (int i = 0; i < n; ++i) {
      const cv::Vec2d n_prev = normal((i + n - 1) % n), n_next = normal(i);
      ring_[i] = poly[i] + (n_prev + n_next) * (m / (1.0 + n_prev.dot(n_next)));
      side_[i] = {n_next[0], n_next[1], n_next.dot(poly[i]) + m};
    }
  }
  active_ = true;
}

bool SourceContainerExclusion::inside_grown(const cv::Vec3d& p) const {
  if (p[2] < z0_ || p[2] > z1_) return false;
  if (c_.shape == SourceContainerModel::Shape::kCylinder) {
    const double r = c_.radius_m + c_.margin_m;
    return p[0] * p[0] + p[1] * p[1] <= r * r;
  }
  for (int i = 0; i < ring_n_; ++i)
    if (side_[i][0] * p[0] + side_[i][1] * p[1] > side_[i][2]) return false;
  return true;
}

SourceContainerExclusion::KeepTube SourceContainerExclusion::keep_tube(
    const cv::Matx44d& T_world_container) const {
  // The ballistic arc p(t) = S + v t + g t²/2, sampled at equal arc lengths by integrating |p'|.
  KeepTube tube;
  tube.radius = c_.keep_radius_m;
  const cv::Vec3d S = transform_point(T_world_container, c_.spout);
  const cv::Vec3d v = rotation_of(T_world_container) * c_.exit_velocity;
  const cv::Vec3d g(0, 0, -kGravity);
  const double L = c_.keep_length_m;
  auto at = [&](double t) { return S + v * t + g * (0.5 * t * t); };
  // The tangent p'(t) = v + g t (straight down where the stream starts from rest).
  auto tangent = [&](double t) {
    const cv::Vec3d d = v + g * t;
    const double n = cv::norm(d);
    return n > 1e-9 ? cv::Vec3d(d * (1.0 / n)) : cv::Vec3d(0, 0, -1);
  };
  tube.node[0] = S;
  tube.dir[0] = tangent(0);
  double s = 0, t = 0;
  cv::Vec3d prev = S;
  for (int k = 1; k < kTubeNodes; ++k) {
    const double target = L * k / (kTubeNodes - 1);
    while (s < target) {
      t += kArcStepS;
      const cv::Vec3d p = at(t);
      s += cv::norm(p - prev);
      prev = p;
    }
    tube.node[k] = prev;
    tube.dir[k] = tangent(t);
  }
  return tube;
}

bool SourceContainerExclusion::KeepTube::contains(const cv::Vec3d& p) const {
  // Flat ends: nothing behind the spout, nothing past the last node.
  if ((p - node[0]).dot(dir[0]) < 0) return false;
  if ((p - node[kTubeNodes - 1]).dot(dir[kTubeNodes - 1]) > 0) return false;
  const double r2 = radius * radius;
  for (int k = 0; k + 1 < kTubeNodes; ++k) {
    const cv::Vec3d ab = node[k + 1] - node[k], ap = p - node[k];
    const double lam = std::clamp(ap.dot(ab) / ab.dot(ab), 0.0, 1.0);
    const cv::Vec3d e = ap - ab * lam;
    if (e.dot(e) <= r2) return true;
  }
  return false;
}

bool SourceContainerExclusion::excludes(const cv::Matx44d& T_world_container,
                                        const cv::Vec3d& p_world) const {
  if (!active_) return false;
  if (keep_tube(T_world_container).contains(p_world)) return false;
  return inside_grown(transform_point(rigid_inverse(T_world_container), p_world));
}

void SourceContainerExclusion::filter_points(const cv::Matx44d& T_world_container,
                                             std::vector<cv::Point3f>& pts) const {
  if (!active_) return;
  const KeepTube tube = keep_tube(T_world_container);
  const cv::Matx44d T_cw = rigid_inverse(T_world_container);
  size_t kept = 0;
  for (size_t i = 0; i < pts.size(); ++i) {
    const cv::Vec3d p(pts[i].x, pts[i].y, pts[i].z);
    if (!inside_grown(transform_point(T_cw, p)) || tube.contains(p)) pts[kept++] = pts[i];
  }
  pts.resize(kept);
}

void SourceContainerExclusion::cut_masks(const cv::Matx44d& T_world_camera,
                                         const cv::Matx44d& T_world_container, cv::Mat& mask_left,
                                         cv::Mat& mask_right) {
  if (!active_) return;
  const cv::Matx44d T_cw = rigid_inverse(T_world_camera);
  cv::Mat* masks[2] = {&mask_left, &mask_right};
  const KeepTube tube = keep_tube(T_world_container);
  for (int i = 0; i < 2; ++i) {
    const RectifiedView view = RectifiedView::of(rect_, i, T_cw);
    // Container frame -> this rectified camera's frame.
    cv::Matx44d T = cv::Matx44d::eye();
    const cv::Matx33d R = view.A * rotation_of(T_world_container);
    const cv::Vec3d t = view.to_camera(
        cv::Vec3d(T_world_container(0, 3), T_world_container(1, 3), T_world_container(2, 3)));
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) T(r, c) = R(r, c);
      T(r, 3) = t[r];
    }
    cut(view, T, tube, *masks[i]);
  }
}

void SourceContainerExclusion::cut(const RectifiedView& view, const cv::Matx44d& T,
                                   const KeepTube& tube, cv::Mat& mask) {
  const int n = ring_n_;
  std::array<cv::Vec3d, 2 * kMaxRing> v;
  for (int i = 0; i < n; ++i) {
    v[i] = transform_point(T, cv::Vec3d(ring_[i][0], ring_[i][1], z0_));
    v[n + i] = transform_point(T, cv::Vec3d(ring_[i][0], ring_[i][1], z1_));
  }
  // The prism clipped at the near plane: its corners in front, and where its edges cross.
  int k = 0;
  for (int i = 0; i < 2 * n; ++i)
    if (v[i][2] >= kNearM) px_[k++] = view.pixel(v[i]);
  auto edge = [&](int a, int b) {
    const double za = v[a][2] - kNearM, zb = v[b][2] - kNearM;
    if ((za >= 0) != (zb >= 0)) px_[k++] = view.pixel(v[a] + (v[b] - v[a]) * (za / (za - zb)));
  };
  for (int i = 0; i < n; ++i) {
    edge(i, (i + 1) % n);
    edge(n + i, n + (i + 1) % n);
    edge(i, n + i);
  }
  if (k == 0) return;  // wholly behind the camera
  int h = convex_hull(px_.data(), k, hull_.data());
  if (c_.margin_px > 0 && h > 0) {
    // Minkowski sum with the margin's disc (a circumscribed polygon, so it contains the disc).
    const double r = c_.margin_px / std::cos(CV_PI / kGrowDirs);
    k = 0;
    for (int j = 0; j < h; ++j)
      for (int d = 0; d < kGrowDirs; ++d) {
        const double a = 2 * CV_PI * d / kGrowDirs;
        px_[k++] = hull_[j] + cv::Point2d(r * std::cos(a), r * std::sin(a));
      }
    h = convex_hull(px_.data(), k, hull_.data());
  }
  if (h < 3 || !fill_.spans(hull_.data(), h)) return;
  // The keep tube's image: the hull of its circles (each node's, across its tangent, as the
  // circumscribed kGrowDirs-gon) projected; the tube between two circles is their hull.
  int nk = 0;
  const double rc = tube.radius / std::cos(CV_PI / kGrowDirs);
  for (int j = 0; j < kTubeNodes; ++j) {
    const cv::Vec3d& d = tube.dir[j];
    const cv::Vec3d a = std::abs(d[0]) < 0.9 ? cv::Vec3d(1, 0, 0) : cv::Vec3d(0, 1, 0);
    const cv::Vec3d e1 = cv::normalize(d.cross(a)), e2 = d.cross(e1);
    for (int k2 = 0; k2 < kGrowDirs; ++k2) {
      const double ang = 2 * CV_PI * k2 / kGrowDirs;
      const cv::Vec3d q =
          view.to_camera(tube.node[j] + (e1 * std::cos(ang) + e2 * std::sin(ang)) * rc);
      if (q[2] < kNearM) return;  // the tube reaches the camera: keep everything
      keep_px_[nk++] = view.pixel(q);
    }
  }
  const int hk = convex_hull(keep_px_.data(), nk, keep_hull_.data());
  const bool keep = hk >= 3 && keep_fill_.spans(keep_hull_.data(), hk);
  for (int r = fill_.first_row(); r <= fill_.last_row(); ++r) {
    const int lo = fill_.lo(r), hi = fill_.hi(r);
    if (lo > hi) continue;
    uint8_t* row = mask.ptr<uint8_t>(r);
    const bool in_keep = keep && r >= keep_fill_.first_row() && r <= keep_fill_.last_row() &&
                         keep_fill_.lo(r) <= keep_fill_.hi(r);
    if (!in_keep) {
      std::memset(row + lo, 0, static_cast<size_t>(hi - lo + 1));
      continue;
    }
    const int a1 = std::min(hi, keep_fill_.lo(r) - 1), b0 = std::max(lo, keep_fill_.hi(r) + 1);
    if (a1 >= lo) std::memset(row + lo, 0, static_cast<size_t>(a1 - lo + 1));
    if (hi >= b0) std::memset(row + b0, 0, static_cast<size_t>(hi - b0 + 1));
  }
}

}  // namespace stereoflow
