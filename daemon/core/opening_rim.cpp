#include "daemon/core/opening_rim.hpp"

namespace stereoflow {

std::vector<cv::Point3d> opening_rim_world(const OpeningShape& shape, const OpeningFit& fit) {
  const cv::Point3d c = shape.centre();
  std::vector<cv::Point3d> out;
  out.reserve(shape.polyline_m.size());
  for (const cv::Point3d& p : shape.polyline_m) {
    const cv::Point3d q = c + (p - c) * fit.scale;
    const cv::Vec4d w = fit.T_world_container * cv::Vec4d(q.x, q.y, q.z, 1.0);
    out.emplace_back(w[0], w[1], w[2]);
  }
  return out;
}

}  // namespace stereoflow
