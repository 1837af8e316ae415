#include "daemon/core/triangulation.hpp"

#include <cmath>

namespace stereoflow {

namespace {
// |W| below this (in Q's units, 1/m for the usual layout) is a point at infinity.
constexpr double kMinW = 1e-9;
}  // namespace

Triangulator::Triangulator(const Rectifier& rect) : Q_(rect.Q()), R1t_(rect.R1().t()) {}

bool Triangulator::to_camera(const StereoMatch& m, cv::Vec3d& X_camera) const {
  const cv::Vec4d h = Q_ * cv::Vec4d(m.u, m.v, m.disparity, 1.0);
  // The sign of W follows the sign convention of P2 (and so of d); only the ratio matters, and
  // the depth Z/W must be positive for a point in front of the cameras.
  if (!(std::abs(h[3]) > kMinW)) return false;
  const double inv_w = 1.0 / h[3];
  const cv::Vec3d X_rect(h[0] * inv_w, h[1] * inv_w, h[2] * inv_w);
  if (!(X_rect[2] > 0) || !std::isfinite(X_rect[2])) return false;
  X_camera = R1t_ * X_rect;
  return true;
}

void Triangulator::process(const StereoMatches& m, const cv::Matx44d& T_world_camera,
                           std::vector<cv::Point3f>& world_out) const {
  world_out.clear();
  if (world_out.capacity() < m.size()) world_out.reserve(m.capacity());
  const cv::Matx33d Rw(T_world_camera(0, 0), T_world_camera(0, 1), T_world_camera(0, 2),
                       T_world_camera(1, 0), T_world_camera(1, 1), T_world_camera(1, 2),
                       T_world_camera(2, 0), T_world_camera(2, 1), T_world_camera(2, 2));
  const cv::Vec3d tw(T_world_camera(0, 3), T_world_camera(1, 3), T_world_camera(2, 3));
  for (const StereoMatch& s : m) {
    cv::Vec3d Xc;
    if (!to_camera(s, Xc)) continue;
    const cv::Vec3d Xw = Rw * Xc + tw;
    world_out.emplace_back(static_cast<float>(Xw[0]), static_cast<float>(Xw[1]),
                           static_cast<float>(Xw[2]));
  }
}

}  // namespace stereoflow
