#include "depth_flow_render.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include <opencv2/imgproc.hpp>

namespace stereoflow::plot {
namespace {

constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;

void label(cv::Mat& img, const std::string& text, cv::Point at, double scale,
           const cv::Scalar& color) {
  // Dark outline first so the label reads on any background.
  cv::putText(img, text, at, kFont, scale, cv::Scalar::all(0), 3, cv::LINE_AA);
  cv::putText(img, text, at, kFont, scale, color, 1, cv::LINE_AA);
}

// Green (static) -> yellow -> red (full scale and above).
cv::Scalar speed_color(float speed, float full) {
  const float t = std::clamp(full > 0 ? speed / full : 1.f, 0.f, 1.f);
  return t < 0.5f ? cv::Scalar(0, 255, 510 * t) : cv::Scalar(0, 255 * (2 - 2 * t), 255);
}

}  // namespace

double render_depth_flow_view(const DepthFlowScene& scene, cv::Mat& out) {
  const cv::Size src = scene.left.empty() ? scene.image_size : scene.left.size();
  const cv::Size base = src.width > 0 && src.height > 0 ? src : cv::Size(640, 480);
  const double scale = base.width < 640 ? std::ceil(640.0 / base.width) : 1.0;
  const cv::Size size(static_cast<int>(base.width * scale), static_cast<int>(base.height * scale));
  if (scene.left.empty()) {
    out.create(size, CV_8UC3);
    out.setTo(cv::Scalar::all(40));
  } else {
    cv::Mat big;
    cv::resize(scene.left, big, size, 0, 0, cv::INTER_NEAREST);
    cv::cvtColor(big, out, cv::COLOR_GRAY2BGR);
  }
  const float g = scene.vector_gain * static_cast<float>(scale);
  for (const MotionVector& v : scene.vectors) {
    const cv::Point2f tip = v.at * static_cast<float>(scale);
    const cv::Point2f tail = tip - v.motion_px * g;
    const cv::Scalar c = speed_color(v.speed_mps, scene.speed_full_scale_mps);
    if (cv::norm(tip - tail) < 1.5) {
      cv::circle(out, tip, 1, c, cv::FILLED, cv::LINE_AA);
    } else {
      cv::arrowedLine(out, tail, tip, c, 1, cv::LINE_AA, 0, 0.3);
    }
  }
  for (const ObjectBox& o : scene.objects) {
    const cv::Rect r(static_cast<int>(o.bbox_px.x * scale), static_cast<int>(o.bbox_px.y * scale),
                     static_cast<int>(o.bbox_px.width * scale),
                     static_cast<int>(o.bbox_px.height * scale));
    cv::rectangle(out, r, cv::Scalar(255, 0, 255), o.confirmed ? 2 : 1, cv::LINE_AA);
    char text[64];
    std::snprintf(text, sizeof text, "id %d%s  %.2f m/s  %.1f m", o.id, o.confirmed ? "" : "?",
                  o.speed_mps, o.distance_m);
    label(out, text, {r.x, std::max(14, r.y - 6)}, 0.5, cv::Scalar(255, 0, 255));
  }
  // Avoidance direction seen from above: x right, z forward (up in the inset).
  const cv::Point centre(size.width - 50, size.height - 50);
  cv::circle(out, centre, 40, cv::Scalar::all(200), 1, cv::LINE_AA);
  const cv::Vec3f d = scene.avoidance_direction;
  if (std::hypot(d[0], d[2]) > 1e-6f) {
    const double n = std::hypot(d[0], d[2]);
    const cv::Point tip(centre.x + static_cast<int>(std::lround(36 * d[0] / n)),
                        centre.y - static_cast<int>(std::lround(36 * d[2] / n)));
    cv::arrowedLine(out, centre, tip, cv::Scalar(255, 255, 0), 2, cv::LINE_AA, 0, 0.25);
  }
  label(out, "avoid", {centre.x - 22, centre.y + 56 > size.height ? centre.y - 44 : centre.y + 56},
        0.45, cv::Scalar(255, 255, 0));
  if (!scene.caption.empty()) label(out, scene.caption, {8, 20}, 0.55, cv::Scalar::all(255));
  return scale;
}

}  // namespace stereoflow::plot
