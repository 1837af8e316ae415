#include "daemon/core/flow_summary.hpp"

#include <algorithm>
#include <cmath>

#include <Eigen/Eigenvalues>

namespace stereoflow {

namespace {

// Bounding box of integer pixels touched by [lo, hi] in each axis, clipped to the image.
cv::Rect pixel_box(double u_lo, double u_hi, double v_lo, double v_hi, const cv::Size& size) {
  const int x0 = std::max(0, static_cast<int>(std::floor(u_lo)));
  const int y0 = std::max(0, static_cast<int>(std::floor(v_lo)));
  const int x1 = std::min(size.width, static_cast<int>(std::floor(u_hi)) + 1);
  const int y1 = std::min(size.height, static_cast<int>(std::floor(v_hi)) + 1);
  if (x1 <= x0 || y1 <= y0) return {};
  return {x0, y0, x1 - x0, y1 - y0};
}

}  // namespace

FlowSummarizer::FlowSummarizer() : FlowSummarizer(Params{}) {}

FlowSummarizer::FlowSummarizer(const Params& p) : params_(p) {}

void FlowSummarizer::process(const std::vector<cv::Point3f>& points, const StereoMatches& matches,
                             const Rectifier& rect, FlowSummary& out) const {
  out = FlowSummary{};
  out.n_points = static_cast<int>(points.size());

  if (!matches.empty()) {
    double lu = INFINITY, hu = -INFINITY, ru = INFINITY, rhu = -INFINITY;
    double lv = INFINITY, hv = -INFINITY;
    for (const StereoMatch& m : matches) {
      lu = std::min<double>(lu, m.u);
      hu = std::max<double>(hu, m.u);
      ru = std::min<double>(ru, m.u - m.disparity);
      rhu = std::max<double>(rhu, m.u - m.disparity);
      lv = std::min<double>(lv, m.v);
      hv = std::max<double>(hv, m.v);
    }
    out.image_extent_left = pixel_box(lu, hu, lv, hv, rect.size());
    out.image_extent_right = pixel_box(ru, rhu, lv, hv, rect.size());
  }

  auto used = [&](const cv::Point3f& p) {
    return p.z >= params_.z_min_m && p.z <= params_.z_max_m;
  };
  // Two passes (mean, then centred moments) keep the covariance accurate far from the origin.
  cv::Vec3d sum(0, 0, 0);
  int n = 0;
  for (const cv::Point3f& p : points) {
    if (!used(p)) continue;
    sum += cv::Vec3d(p.x, p.y, p.z);
    ++n;
  }
  out.n_points_avg = n;
  // Paper IV: points outside the height band are the container or the operator, not flow; so
  // flow is present when enough points remain inside it, and an average then always exists.
  out.flow = n >= params_.min_points && n > 0;
  if (n == 0) return;
  out.avg = sum * (1.0 / n);
  Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
  for (const cv::Point3f& p : points) {
    if (!used(p)) continue;
    const Eigen::Vector3d d(p.x - out.avg[0], p.y - out.avg[1], p.z - out.avg[2]);
    C += d * d.transpose();
  }
  C /= n;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) out.covariance(r, c) = C(r, c);

  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(C);
  // Eigenvalues ascend: column 2 is the flow direction, the middle one is across the stream.
  Eigen::Vector3d axis = eig.eigenvectors().col(2);
  if (std::abs(axis.z()) > 1e-9) {
    if (axis.z() > 0) axis = -axis;
  } else {
    int k = 0;
    axis.cwiseAbs().maxCoeff(&k);
    if (axis[k] < 0) axis = -axis;
  }
  out.principal_axis = cv::Vec3d(axis.x(), axis.y(), axis.z());
  out.width_m = 2.0 * std::sqrt(std::max(0.0, eig.eigenvalues()[1]));
  double lo = INFINITY, hi = -INFINITY;
  for (const cv::Point3f& p : points) {
    if (!used(p)) continue;
    const double s = axis.x() * p.x + axis.y() * p.y + axis.z() * p.z;
    lo = std::min(lo, s);
    hi = std::max(hi, s);
  }
  out.length_m = hi - lo;
}

}  // namespace stereoflow
