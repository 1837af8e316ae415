#include "snapshot_render.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include <opencv2/imgproc.hpp>

#include "plot_render.hpp"

namespace stereoflow::plot {
namespace {

constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
const cv::Scalar kRoiColor{0, 220, 255};        // yellow
const cv::Scalar kExclusionColor{40, 40, 230};  // red
const cv::Scalar kAvgColor{255, 0, 255};        // magenta
const cv::Scalar kLabelColor{255, 255, 255};

void label(cv::Mat& tile, const std::string& text, cv::Point at, double scale = 0.5) {
  // Dark outline first so the label reads on any background.
  cv::putText(tile, text, at, kFont, scale, cv::Scalar::all(0), 3, cv::LINE_AA);
  cv::putText(tile, text, at, kFont, scale, kLabelColor, 1, cv::LINE_AA);
}

void gray_tile(const cv::Mat& gray, cv::Mat& tile, double gain) {
  if (gray.empty()) {
    tile.setTo(cv::Scalar::all(40));
    label(tile, "no image", {tile.cols / 2 - 40, tile.rows / 2});
    return;
  }
  cv::Mat g;
  if (gray.size() != tile.size()) {
    cv::resize(gray, g, tile.size(), 0, 0, cv::INTER_AREA);
  } else {
    g = gray;
  }
  cv::Mat scaled;
  g.convertTo(scaled, CV_8U, gain);
  cv::cvtColor(scaled, tile, cv::COLOR_GRAY2BGR);
}

// Image tiles may be scaled when an image is not the tile's size; points follow.
cv::Point2d to_tile(const cv::Point2d& px, const cv::Mat& image, const cv::Size& tile) {
  if (image.empty() || image.size() == tile) return px;
  return {px.x * tile.width / image.cols, px.y * tile.height / image.rows};
}

void draw_projected_edges(const std::vector<Segment3d>& edges, const cv::Matx34d& P,
                          const cv::Matx44d& T, const cv::Mat& image, cv::Mat& tile,
                          const cv::Scalar& color) {
  for (const auto& e : edges) {
    // Segments are sampled so that parts behind the camera are left out and curves bend.
    constexpr int kSteps = 16;
    cv::Point2d prev;
    bool have_prev = false;
    for (int i = 0; i <= kSteps; ++i) {
      const double t = static_cast<double>(i) / kSteps;
      const cv::Point3d X = e.a + (e.b - e.a) * t;
      cv::Point2d px;
      if (!project_point(P, T, X, px)) {
        have_prev = false;
        continue;
      }
      px = to_tile(px, image, tile.size());
      if (have_prev && std::abs(px.x) < 1e5 && std::abs(px.y) < 1e5 && std::abs(prev.x) < 1e5 &&
          std::abs(prev.y) < 1e5) {
        cv::line(tile, prev, px, color, 1, cv::LINE_AA);
      }
      prev = px;
      have_prev = true;
    }
  }
}

void draw_projected(const SnapshotScene& s, const cv::Matx34d& P, const cv::Mat& image,
                    cv::Mat& tile, double x_min, double x_max) {
  const cv::Rect bounds(0, 0, tile.cols, tile.rows);
  draw_projected_edges(s.roi_edges, P, s.t_rectified_world, image, tile, kRoiColor);
  draw_projected_edges(s.exclusion_edges, P, s.t_rectified_world, image, tile, kExclusionColor);
  draw_projected_edges(s.opening_edges, P, s.t_rectified_world, image, tile,
                       cv::Scalar(60, 220, 60));
  for (const auto& p : s.points_world) {
    cv::Point2d px;
    if (!project_point(P, s.t_rectified_world, cv::Point3d(p.x, p.y, p.z), px)) continue;
    px = to_tile(px, image, tile.size());
    const cv::Point ip(cvRound(px.x), cvRound(px.y));
    if (!bounds.contains(ip)) continue;
    cv::circle(tile, ip, 2, color_for_x(p.x, x_min, x_max), cv::FILLED);
  }
  if (s.flow) {
    cv::Point2d px;
    if (project_point(P, s.t_rectified_world, cv::Point3d(s.avg), px)) {
      px = to_tile(px, image, tile.size());
      if (bounds.contains(cv::Point(cvRound(px.x), cvRound(px.y))))
        cv::drawMarker(tile, px, kAvgColor, cv::MARKER_CROSS, 14, 2);
    }
  }
}

// An orthographic view: world point -> (right, up) coordinates.
struct OrthoView {
  cv::Vec3d right, up;
  const char* right_name;
  const char* title;
};

void draw_view(const SnapshotScene& s, const OrthoView& v, cv::Mat& tile, double x_min,
               double x_max) {
  tile.setTo(cv::Scalar::all(255));
  auto coords = [&](const cv::Point3d& X) {
    const cv::Vec3d p(X.x, X.y, X.z);
    return cv::Point2d(p.dot(v.right), p.dot(v.up));
  };
  // Fit the view to everything drawn, equal scale on both axes.
  double r0 = std::numeric_limits<double>::infinity(), r1 = -r0, u0 = r0, u1 = -r0;
  auto grow = [&](const cv::Point3d& X) {
    const cv::Point2d c = coords(X);
    if (!std::isfinite(c.x) || !std::isfinite(c.y)) return;
    r0 = std::min(r0, c.x);
    r1 = std::max(r1, c.x);
    u0 = std::min(u0, c.y);
    u1 = std::max(u1, c.y);
  };
  for (const auto& p : s.points_world) grow(cv::Point3d(p.x, p.y, p.z));
  for (const auto* edges : {&s.roi_edges, &s.exclusion_edges}) {
    for (const auto& e : *edges) {
      grow(e.a);
      grow(e.b);
    }
  }
  if (s.flow) grow(cv::Point3d(s.avg));
  if (!std::isfinite(r0)) r0 = -0.1, r1 = 0.1, u0 = 0.0, u1 = 0.3;
  const double span = std::max({r1 - r0, u1 - u0, 0.1}) * 1.15;
  const double rc = 0.5 * (r0 + r1), uc = 0.5 * (u0 + u1);
  const int margin = 40;
  const double scale = std::min(tile.cols - 2 * margin, tile.rows - 2 * margin) / span;
  const cv::Point2d centre(tile.cols / 2.0, tile.rows / 2.0);
  auto to_px = [&](const cv::Point3d& X) {
    const cv::Point2d c = coords(X);
    return cv::Point2d(centre.x + (c.x - rc) * scale, centre.y - (c.y - uc) * scale);
  };

  // Grid every "nice" step, labelled in metres.
  const double half_w = tile.cols / (2 * scale), half_h = tile.rows / (2 * scale);
  const auto rticks = nice_ticks(rc - half_w, rc + half_w, 6);
  const auto uticks = nice_ticks(uc - half_h, uc + half_h, 5);
  char buf[32];
  // Labels give the world coordinate: along a negated axis ("-y") that is minus the position.
  const double label_sign = v.right_name[0] == '-' ? -1.0 : 1.0;
  for (double t : rticks) {
    const int x = cvRound(centre.x + (t - rc) * scale);
    cv::line(tile, {x, 0}, {x, tile.rows - 1}, cv::Scalar::all(228), 1);
    std::snprintf(buf, sizeof buf, "%.2f", std::abs(t) < 1e-9 ? 0.0 : label_sign * t);
    cv::putText(tile, buf, {x + 2, tile.rows - 6}, kFont, 0.35, cv::Scalar::all(120), 1,
                cv::LINE_AA);
  }
  for (double t : uticks) {
    const int y = cvRound(centre.y - (t - uc) * scale);
    cv::line(tile, {0, y}, {tile.cols - 1, y}, cv::Scalar::all(228), 1);
    if (y < 36) continue;  // keep the title readable
    std::snprintf(buf, sizeof buf, "%.2f", std::abs(t) < 1e-9 ? 0.0 : t);
    cv::putText(tile, buf, {2, y - 2}, kFont, 0.35, cv::Scalar::all(120), 1, cv::LINE_AA);
  }
  for (const auto& e : s.roi_edges) {
    cv::line(tile, to_px(e.a), to_px(e.b), cv::Scalar(0, 170, 220), 1, cv::LINE_AA);
  }
  for (const auto& e : s.exclusion_edges) {
    cv::line(tile, to_px(e.a), to_px(e.b), kExclusionColor, 1, cv::LINE_AA);
  }
  for (const auto& p : s.points_world) {
    cv::circle(tile, to_px(cv::Point3d(p.x, p.y, p.z)), 2, color_for_x(p.x, x_min, x_max),
               cv::FILLED);
  }
  if (s.flow) cv::drawMarker(tile, to_px(cv::Point3d(s.avg)), kAvgColor, cv::MARKER_CROSS, 16, 2);

  // Axis glyph: which way world axes point in this view.
  const cv::Point o(tile.cols - 70, 60);
  cv::arrowedLine(tile, o, o + cv::Point(40, 0), cv::Scalar::all(60), 1, cv::LINE_AA, 0, 0.2);
  cv::arrowedLine(tile, o, o + cv::Point(0, -40), cv::Scalar::all(60), 1, cv::LINE_AA, 0, 0.2);
  cv::putText(tile, v.right_name, o + cv::Point(44, 5), kFont, 0.45, cv::Scalar::all(60), 1,
              cv::LINE_AA);
  cv::putText(tile, "z", o + cv::Point(-4, -46), kFont, 0.45, cv::Scalar::all(60), 1, cv::LINE_AA);
  cv::putText(tile, v.title, {8, 20}, kFont, 0.5, cv::Scalar::all(30), 1, cv::LINE_AA);
}

}  // namespace

bool project_point(const cv::Matx34d& P, const cv::Matx44d& t_rectified_world, const cv::Point3d& X,
                   cv::Point2d& pixel) {
  const cv::Vec4d Xc = t_rectified_world * cv::Vec4d(X.x, X.y, X.z, 1.0);
  if (Xc[2] <= 1e-6) return false;
  const cv::Vec3d h = P * Xc;
  if (std::abs(h[2]) < 1e-12) return false;
  pixel = {h[0] / h[2], h[1] / h[2]};
  return std::isfinite(pixel.x) && std::isfinite(pixel.y);
}

std::vector<Segment3d> cone_outline(const cv::Vec3d& apex, const cv::Vec3d& axis_in,
                                    double half_angle_deg, double length_m, int n_generators) {
  std::vector<Segment3d> out;
  const double n = cv::norm(axis_in);
  if (!(n > 0) || !(length_m > 0)) return out;
  const cv::Vec3d axis = axis_in / n;
  // Two unit vectors perpendicular to the axis span the base circle.
  const cv::Vec3d helper = std::abs(axis[2]) < 0.9 ? cv::Vec3d(0, 0, 1) : cv::Vec3d(1, 0, 0);
  const cv::Vec3d e1 = cv::normalize(axis.cross(helper));
  const cv::Vec3d e2 = axis.cross(e1);
  const double radius = length_m * std::tan(half_angle_deg * CV_PI / 180.0);
  const cv::Vec3d base = apex + axis * length_m;
  constexpr int kCircle = 32;
  auto rim = [&](double a) {
    const cv::Vec3d p = base + radius * (std::cos(a) * e1 + std::sin(a) * e2);
    return cv::Point3d(p[0], p[1], p[2]);
  };
  for (int i = 0; i < kCircle; ++i) {
    out.push_back({rim(2 * CV_PI * i / kCircle), rim(2 * CV_PI * (i + 1) / kCircle)});
  }
  const cv::Point3d a(apex[0], apex[1], apex[2]);
  for (int i = 0; i < std::max(1, n_generators); ++i) {
    out.push_back({a, rim(2 * CV_PI * i / std::max(1, n_generators))});
  }
  return out;
}

std::vector<Segment3d> box_outline(const cv::Vec3d& mn, const cv::Vec3d& mx) {
  std::vector<Segment3d> out;
  auto corner = [&](int i) {
    return cv::Point3d(i & 1 ? mx[0] : mn[0], i & 2 ? mx[1] : mn[1], i & 4 ? mx[2] : mn[2]);
  };
  // Edges join corners that differ in exactly one coordinate bit.
  for (int i = 0; i < 8; ++i) {
    for (int bit : {1, 2, 4}) {
      if (!(i & bit)) out.push_back({corner(i), corner(i | bit)});
    }
  }
  return out;
}

cv::Scalar color_for_x(double x, double x_min, double x_max) {
  double t = x_max > x_min ? (x - x_min) / (x_max - x_min) : 0.5;
  t = std::clamp(std::isfinite(t) ? t : 0.5, 0.0, 1.0);
  // Jet: blue -> cyan -> yellow -> red.
  auto ch = [&](double c) { return 255.0 * std::clamp(1.5 - std::abs(4.0 * t - c), 0.0, 1.0); };
  return {ch(1.0), ch(2.0), ch(3.0)};
}

SnapshotLayout render_snapshot(const SnapshotScene& s, cv::Mat& out) {
  SnapshotLayout L;
  L.tile = s.left.empty() ? cv::Size(640, 480) : s.left.size();
  const int w = L.tile.width, h = L.tile.height;
  L.left = {0, 0, w, h};
  L.right = {w, 0, w, h};
  L.view_y = {2 * w, 0, w, h};
  L.flow_left = {0, h, w, h};
  L.flow_right = {w, h, w, h};
  L.view_x = {2 * w, h, w, h};
  out.create(2 * h, 3 * w, CV_8UC3);
  out.setTo(cv::Scalar::all(0));

  double x_min = -0.05, x_max = 0.05;
  if (!s.points_world.empty()) {
    x_min = std::numeric_limits<double>::infinity();
    x_max = -x_min;
    for (const auto& p : s.points_world) {
      x_min = std::min<double>(x_min, p.x);
      x_max = std::max<double>(x_max, p.x);
    }
  }

  cv::Mat t_left = out(L.left), t_right = out(L.right);
  cv::Mat t_fl = out(L.flow_left), t_fr = out(L.flow_right);
  gray_tile(s.left, t_left, 1.0);
  gray_tile(s.right, t_right, 1.0);
  // The flow images are dimmed so that the coloured points stand out on them.
  gray_tile(s.flow_left, t_fl, 0.6);
  gray_tile(s.flow_right, t_fr, 0.6);
  draw_projected(s, s.p_left, s.left, t_left, x_min, x_max);
  draw_projected(s, s.p_right, s.right, t_right, x_min, x_max);
  draw_projected(s, s.p_left, s.flow_left, t_fl, x_min, x_max);
  draw_projected(s, s.p_right, s.flow_right, t_fr, x_min, x_max);
  label(t_left, "left", {8, 20});
  label(t_right, "right", {8, 20});
  label(t_fl, "flow left", {8, 20});
  label(t_fr, "flow right", {8, 20});
  if (!s.caption.empty()) label(t_left, s.caption, {8, h - 10}, 0.45);

  cv::Mat t_vy = out(L.view_y), t_vx = out(L.view_x);
  draw_view(s, {{1, 0, 0}, {0, 0, 1}, "x", "3D, view along +y (x, z in m)"}, t_vy, x_min, x_max);
  draw_view(s, {{0, -1, 0}, {0, 0, 1}, "-y", "3D, view along +x (y, z in m)"}, t_vx, x_min, x_max);
  // Tile borders.
  for (const cv::Rect& r : {L.left, L.right, L.view_y, L.flow_left, L.flow_right, L.view_x})
    cv::rectangle(out, r, cv::Scalar::all(90), 1);
  return L;
}

}  // namespace stereoflow::plot
