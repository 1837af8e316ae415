#include "daemon/core/opening_fit.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numeric>
#include <random>

#include <Eigen/Dense>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/core/input_error.hpp"
#include "daemon/core/rigid_transform.hpp"

namespace stereoflow {
namespace {

cv::Vec3d apply(const cv::Matx44d& T, const cv::Point3d& p) {
  return {T(0, 0) * p.x + T(0, 1) * p.y + T(0, 2) * p.z + T(0, 3),
          T(1, 0) * p.x + T(1, 1) * p.y + T(1, 2) * p.z + T(1, 3),
          T(2, 0) * p.x + T(2, 1) * p.y + T(2, 2) * p.z + T(2, 3)};
}

/// Bilinear lookup of a CV_32FC3 image; false outside the interpolable area.
inline bool lookup3(const cv::Mat& img, double x, double y, float out[3]) {
  if (!(x >= 0 && y >= 0 && x < img.cols - 1 && y < img.rows - 1)) return false;
  const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
  const float fx = static_cast<float>(x - x0), fy = static_cast<float>(y - y0);
  const float* r0 = img.ptr<float>(y0) + 3 * x0;
  const float* r1 = img.ptr<float>(y0 + 1) + 3 * x0;
  for (int c = 0; c < 3; ++c) {
    const float top = r0[c] + fx * (r0[c + 3] - r0[c]);
    const float bottom = r1[c] + fx * (r1[c + 3] - r1[c]);
    out[c] = top + fy * (bottom - top);
  }
  return true;
}

/// Median of v (reordered).
double median_of(std::vector<double>& v) {
  if (v.empty()) return 0.0;
  auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

}  // namespace

OpeningShape OpeningShape::circle(double radius_m, int n_points) {
  if (!(radius_m > 0) || n_points < 3)
    throw InputError("opening circle", "needs a radius > 0 and at least 3 points");
  OpeningShape s;
  s.axisymmetric = true;
  s.polyline_m.reserve(static_cast<size_t>(n_points));
  for (int i = 0; i < n_points; ++i) {
    const double a = 2.0 * CV_PI * i / n_points;
    s.polyline_m.emplace_back(radius_m * std::cos(a), radius_m * std::sin(a), 0.0);
  }
  return s;
}

cv::Point3d OpeningShape::centre() const {
  cv::Point3d c(0, 0, 0);
  for (const auto& p : polyline_m) c += p;
  return polyline_m.empty() ? c : c * (1.0 / static_cast<double>(polyline_m.size()));
}

OpeningRelative relate_to_opening(const OpeningShape& shape, const OpeningFit& fit,
                                  const cv::Vec3d& point_world_m) {
  OpeningRelative r;
  r.offset_m = point_world_m - fit.centre_m;
  // Into the container frame, where the rim polygon lives in (approximately) a z plane.
  const cv::Vec3d pc = apply(rigid_inverse(fit.T_world_container),
                             cv::Point3d(point_world_m[0], point_world_m[1], point_world_m[2]));
  const cv::Point3d c = shape.centre();
  r.in_plane_m = {pc[0] - c.x, pc[1] - c.y};
  // Test against the fitted size: the point, unscaled about the centre, against the polyline.
  const double k = fit.scale > 0 ? 1.0 / fit.scale : 1.0;
  const double qx = c.x + k * (pc[0] - c.x), qy = c.y + k * (pc[1] - c.y);
  r.height_m = pc[2] - c.z;
  r.radial_m = std::hypot(r.in_plane_m[0], r.in_plane_m[1]);
  // Even-odd rule on the polygon projected along the axis.
  bool inside = false;
  const auto& poly = shape.polyline_m;
  for (size_t i = 0, j = poly.size() - 1; i < poly.size(); j = i++) {
    const double xi = poly[i].x, yi = poly[i].y, xj = poly[j].x, yj = poly[j].y;
    if ((yi > qy) != (yj > qy) && qx < (xj - xi) * (qy - yi) / (yj - yi) + xi) inside = !inside;
  }
  r.inside = poly.size() >= 3 && inside;
  return r;
}

OpeningFitter::OpeningFitter(const cv::Matx34d& P1, const cv::Matx34d& P2, const cv::Matx33d& R1,
                             const cv::Matx44d& T_world_camera, const Params& params)
    : R1_(R1), params_(params) {
  P_[0] = P1;
  P_[1] = P2;
  set_camera_pose(T_world_camera);
  if (params.coarse_gauss_px < 1 || params.coarse_gauss_px % 2 == 0 ||
      (params.fine_gauss_px != 0 && (params.fine_gauss_px < 1 || params.fine_gauss_px % 2 == 0)))
    throw InputError("opening_fit.gauss_px",
                     "Gaussian kernels must be odd and positive (0 disables fine)");
  if (params.population < 4) throw InputError("opening_fit.population", "must be >= 4");
  if (params.box_blur_px < 1 || params.fine_box_blur_px < 1)
    throw InputError("opening_fit.box_blur_px", "must be >= 1");
}

OpeningFitter::OpeningFitter(const Rectifier& rect, const cv::Matx44d& T_world_camera,
                             const Params& params)
    : OpeningFitter(rect.P1(), rect.P2(), rect.R1(), T_world_camera, params) {}

OpeningFitter::OpeningFitter(const Rectifier& rect, const cv::Matx44d& T_world_camera)
    : OpeningFitter(rect, T_world_camera, Params{}) {}

void OpeningFitter::set_camera_pose(const cv::Matx44d& T_world_camera) {
  T_camera_world_ = rigid_inverse(T_world_camera);
  // The rectified left camera has the raw left camera's centre.
  camera_centre_w_ = {T_world_camera(0, 3), T_world_camera(1, 3), T_world_camera(2, 3)};
}

namespace {
/// Sub-pixel position (offset from p along x, within ±window px) of the strongest horizontal
/// gradient of gx around p, and its signed value; false without an interior peak above thr.
bool edge_along_x(const cv::Mat& gx, const cv::Point2d& p, int window, double thr, double& dx,
                  double& value) {
  const int y0 = static_cast<int>(std::floor(p.y));
  if (y0 < 0 || y0 + 1 >= gx.rows || p.x - window - 1 < 0 || p.x + window + 2 >= gx.cols)
    return false;
  const double fy = p.y - y0;
  double g[16];
  const int n = 2 * window + 1;
  int best = -1;
  for (int i = 0; i < n; ++i) {
    const double x = p.x + i - window;
    const int x0 = static_cast<int>(x);
    const double fx = x - x0;
    const float* r0 = gx.ptr<float>(y0) + x0;
    const float* r1 = gx.ptr<float>(y0 + 1) + x0;
    g[i] = (1 - fy) * ((1 - fx) * r0[0] + fx * r0[1]) + fy * ((1 - fx) * r1[0] + fx * r1[1]);
    if (best < 0 || std::abs(g[i]) > std::abs(g[best])) best = i;
  }
  if (best <= 0 || best >= n - 1 || std::abs(g[best]) < thr) return false;
  const double a = std::abs(g[best - 1]), b = std::abs(g[best]), c = std::abs(g[best + 1]);
  const double den = a - 2 * b + c;
  dx = best - window + (den < 0 ? 0.5 * (a - c) / den : 0.0);
  value = g[best];
  return true;
}
}  // namespace

int OpeningFitter::measure_depth(const double* xc) {
  double scale, wall;
  cv::Matx44d T;
  pose_from_params(xc, T, scale, wall);
  project_rings(*shape_, T, scale, wall);
  // Each rim point's disparity, measured where the rim crosses the epipolar line (its image
  // normal mostly horizontal): the same edge located in both images, sub-pixel.
  depth_ratios_.clear();
  rim_points_.clear();
  const size_t n = ring_size_;
  for (size_t k = 0; k < rim_px_[0].size(); ++k) {
    const size_t next = (k / n) * n + (k % n + 1) % n;
    const cv::Point2d dl = rim_px_[0][next] - rim_px_[0][k], dr = rim_px_[1][next] - rim_px_[1][k];
    const double len = std::sqrt(dl.dot(dl));
    if (!(len > 1e-9) || std::abs(dl.y / len) < params_.depth_min_normal_x) continue;
    const int m = samples_per_segment_[0][k];
    for (int j = 0; j < m; ++j) {
      const double t = static_cast<double>(j) / m;
      const cv::Point2d pl = rim_px_[0][k] + t * dl, pr = rim_px_[1][k] + t * dr;
      double xl, xr, gl, gr;
      if (!edge_along_x(gx_fine_[0], pl, params_.depth_window_px, params_.edge_threshold, xl, gl) ||
          !edge_along_x(gx_fine_[1], pr, params_.depth_window_px, params_.edge_threshold, xr, gr))
        continue;
      // The same edge: same polarity and similar strength in both images.
      if (gl * gr <= 0 || std::abs(gl) > 2 * std::abs(gr) || std::abs(gr) > 2 * std::abs(gl))
        continue;
      const double d_model = pl.x - pr.x, d = d_model + xl - xr;
      if (d_model > 1 && d > 1) {
        depth_ratios_.push_back(d_model / d - 1.0);  // Z'/Z - 1
        // The rim point (3D) seen there by the left camera, at its measured depth.
        const double xr_rect[3] = {(pl.x + xl - P_[0](0, 2)) / P_[0](0, 0),
                                   (pl.y - P_[0](1, 2)) / P_[0](1, 1), 1.0};
        const double z = (P_[0](0, 3) - P_[1](0, 3)) / d;  // f * baseline / disparity
        rim_points_.push_back(cv::Vec3d(xr_rect[0] * z, xr_rect[1] * z, z));
      }
    }
  }
  return static_cast<int>(depth_ratios_.size());
}

void OpeningFitter::refine_depth(double* x) {
  if (gx_fine_[0].empty()) return;
  for (int it = 0; it < params_.depth_iterations; ++it) {
    double xc[8], penalty, scale, wall;
    clamp_to_bounds(x, xc, penalty);
    cv::Matx44d T;
    pose_from_params(xc, T, scale, wall);
    measure_depth(xc);
    if (depth_ratios_.size() < 8) return;
    sorted_ratios_ = depth_ratios_;
    auto mid = sorted_ratios_.begin() + static_cast<std::ptrdiff_t>(sorted_ratios_.size() / 2);
    std::nth_element(sorted_ratios_.begin(), mid, sorted_ratios_.end());
    const double k = std::clamp(*mid, -0.05, 0.05);
    // The rim's plane from its triangulated points (those agreeing with the median depth):
    // the axis from stereo, where the mono ellipse constrains the tilt only weakly.
    cv::Vec3d new_axis(0, 0, 0);
    if (params_.stereo_axis) {
      for (double& r : sorted_ratios_) r = std::abs(r - *mid);
      auto q = sorted_ratios_.begin() + static_cast<std::ptrdiff_t>(sorted_ratios_.size() / 2);
      std::nth_element(sorted_ratios_.begin(), q, sorted_ratios_.end());
      const double tol = 3.0 * 1.4826 * *q + 1e-4;
      Eigen::Vector3d mean = Eigen::Vector3d::Zero();
      int cnt = 0;
      for (size_t i = 0; i < rim_points_.size(); ++i)
        if (std::abs(depth_ratios_[i] - *mid) <= tol)
          mean += Eigen::Vector3d(rim_points_[i][0], rim_points_[i][1], rim_points_[i][2]), ++cnt;
      if (cnt >= 20) {
        mean /= cnt;
        Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
        for (size_t i = 0; i < rim_points_.size(); ++i)
          if (std::abs(depth_ratios_[i] - *mid) <= tol) {
            const Eigen::Vector3d d3 =
                Eigen::Vector3d(rim_points_[i][0], rim_points_[i][1], rim_points_[i][2]) - mean;
            C += d3 * d3.transpose();
          }
        Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(C);
        // A plane only when the points span two directions (not one arc).
        if (eig.eigenvalues()[1] > 25.0 * eig.eigenvalues()[0]) {
          const Eigen::Vector3d nr = eig.eigenvectors().col(0);
          // Rectified left frame -> world: X_world = T_camera_world^-1 * R1^T * X_rect.
          const cv::Matx33d R_wr = rotation_of(rigid_inverse(T_camera_world_)) * R1_.t();
          new_axis = R_wr * cv::Vec3d(nr[0], nr[1], nr[2]);
        }
      }
    }
    // Move the rim along the left camera's rays (its left image stays put) by k.
    const cv::Vec3d centre = apply(T, shape_->centre());
    const cv::Vec3d moved = camera_centre_w_ + (1.0 + k) * (centre - camera_centre_w_);
    for (int i = 0; i < 3; ++i) x[i] = xc[i] + (moved[i] - centre[i]) / bounds_.translation_m;
    if (cv::norm(new_axis) > 0.5) {
      const cv::Matx33d R = rotation_of(T);
      const cv::Vec3d a(R(0, 2), R(1, 2), R(2, 2));
      if (new_axis.dot(a) < 0) new_axis = -new_axis;
      const cv::Vec3d w = a.cross(new_axis);
      const double ang = std::atan2(cv::norm(w), a.dot(new_axis));
      if (ang > 1e-6 && ang < bounds_.rotation_rad) {
        cv::Matx33d Q, dR;
        cv::Rodrigues(cv::normalize(w) * ang, Q);
        // Current rotation vector (relative to the initial orientation), turned by Q.
        cv::Vec3d rvec(0, 0, 0);
        for (int i = 0; i < n_rot_; ++i) rvec += rot_basis_[i] * (xc[3 + i] * bounds_.rotation_rad);
        cv::Rodrigues(rvec, dR);
        cv::Vec3d rnew;
        cv::Rodrigues(Q * dR, rnew);
        for (int i = 0; i < n_rot_; ++i) x[3 + i] = rnew.dot(rot_basis_[i]) / bounds_.rotation_rad;
      }
    }
    if (fit_scale_) x[3 + n_rot_] = (scale * (1.0 + k) - 1.0) / bounds_.scale;
    if (std::abs(k) < 1e-4) return;
  }
}

void OpeningFitter::compute_edges(const cv::Mat& gray, int box_px, int gauss_px, cv::Mat& feature) {
  cv::blur(gray, blurred_, cv::Size(box_px, box_px));
  cv::Sobel(blurred_, gx_, CV_32F, 1, 0, 3);
  cv::Sobel(blurred_, gy_, CV_32F, 0, 1, 3);
  const cv::Size k(gauss_px, gauss_px);
  if (params_.score == Score::kTensor) {
    // Squared gradients survive the blur without the cancellation of opposite signs, and
    // keep the orientation unambiguous (|gx|, |gy| cannot tell 45° from 135°).
    cv::multiply(gx_, gx_, prod_[0]);
    cv::multiply(gx_, gy_, prod_[1]);
    cv::multiply(gy_, gy_, prod_[2]);
    for (int c = 0; c < 3; ++c)
      cv::GaussianBlur(prod_[c], prod_blur_[c], k, 0, 0, cv::BORDER_REPLICATE);
  } else {
    prod_[0] = cv::abs(gx_);
    prod_[1] = cv::abs(gy_);
    cv::GaussianBlur(prod_[0], prod_blur_[0], k, 0, 0, cv::BORDER_REPLICATE);
    cv::GaussianBlur(prod_[1], prod_blur_[1], k, 0, 0, cv::BORDER_REPLICATE);
    prod_blur_[2].create(gray.size(), CV_32F);
    prod_blur_[2].setTo(0);
  }
  cv::merge(prod_blur_, 3, feature);
}

void OpeningFitter::set_images(const cv::Mat& left_rect, const cv::Mat& right_rect) {
  const cv::Mat* img[2] = {&left_rect, &right_rect};
  for (int s = 0; s < 2; ++s) {
    if (img[s]->empty() || img[s]->type() != CV_8UC1)
      throw InputError("opening_fit.set_images", "expected two 8-bit gray rectified images");
  }
  if (left_rect.size() != right_rect.size())
    throw InputError("opening_fit.set_images", "left and right images differ in size");
  size_ = left_rect.size();
  for (int s = 0; s < 2; ++s) {
    compute_edges(*img[s], params_.box_blur_px, params_.coarse_gauss_px, coarse_.feature[s]);
    if (params_.score == Score::kTensor && params_.fine_gauss_px > 0) {
      compute_edges(*img[s], params_.fine_box_blur_px, params_.fine_gauss_px, fine_.feature[s]);
      gx_.copyTo(gx_fine_[s]);  // the unblurred gradient: disparity and borders of the rim
      gy_.copyTo(gy_fine_[s]);
    }
  }
  has_images_ = true;
}

namespace {
/// Rectified point -> pixel of image P; behind the camera: far outside any image.
inline cv::Point2d to_pixel(const cv::Matx34d& P, const cv::Vec3d& xr) {
  const double u = P(0, 0) * xr[0] + P(0, 1) * xr[1] + P(0, 2) * xr[2] + P(0, 3);
  const double v = P(1, 0) * xr[0] + P(1, 1) * xr[1] + P(1, 2) * xr[2] + P(1, 3);
  const double w = P(2, 0) * xr[0] + P(2, 1) * xr[1] + P(2, 2) * xr[2] + P(2, 3);
  return w > 1e-9 ? cv::Point2d(u / w, v / w) : cv::Point2d(-1e9, -1e9);
}
}  // namespace

void OpeningFitter::project(const OpeningShape& shape, const cv::Matx44d& T_world_container,
                            std::vector<cv::Point2d>& left_px, std::vector<cv::Point2d>& right_px,
                            double scale) const {
  const cv::Point3d c = shape.centre();
  // World -> rectified left frame: X_rect = R1 * (T_camera_world * X_world).
  const cv::Matx44d T = T_camera_world_ * T_world_container;
  left_px.resize(shape.polyline_m.size());
  right_px.resize(shape.polyline_m.size());
  for (size_t i = 0; i < shape.polyline_m.size(); ++i) {
    const cv::Vec3d xr = R1_ * apply(T, c + (shape.polyline_m[i] - c) * scale);
    left_px[i] = to_pixel(P_[0], xr);
    right_px[i] = to_pixel(P_[1], xr);
  }
}

void OpeningFitter::project_rings(const OpeningShape& shape, const cv::Matx44d& T_world_container,
                                  double scale, double wall_m) {
  const size_t n = shape.polyline_m.size();
  ring_size_ = n;
  rings_ = wall_m > 0 ? 2 : 1;
  const cv::Point3d c = shape.centre();
  const cv::Matx44d T = T_camera_world_ * T_world_container;
  for (int s = 0; s < 2; ++s) rim_px_[s].resize(n * static_cast<size_t>(rings_));
  rim_weight_.resize(n * static_cast<size_t>(rings_));
  const double near_w = std::clamp(params_.near_side_weight, 0.0, 1.0);
  const double ramp = std::max(params_.near_side_ramp, 1e-3);
  const cv::Matx33d R_rect = R1_ * rotation_of(T);
  for (int r = 0; r < rings_; ++r)
    for (size_t i = 0; i < n; ++i) {
      cv::Point3d d = (shape.polyline_m[i] - c) * scale;
      if (r == 1) {
        // The inner border: the wall's thickness in from the (scaled) outer one.
        const double len = std::sqrt(d.dot(d));
        d *= len > wall_m ? (len - wall_m) / len : 0.0;
      }
      const cv::Vec3d xr = R1_ * apply(T, c + d);
      rim_px_[0][r * n + i] = to_pixel(P_[0], xr);
      rim_px_[1][r * n + i] = to_pixel(P_[1], xr);
      // The near side: the rim's outward direction faces the (left) camera, so its borders lie
      // over the cup's own outer wall and over the inside seen past the rim (opening_fit.md).
      // In the rectified left frame the camera is the origin: the view direction is -xr.
      const cv::Vec3d out = R_rect * cv::Vec3d(d.x, d.y, d.z);
      const double no = cv::norm(out), nv = cv::norm(xr);
      const double facing = no > 1e-12 && nv > 1e-12 ? -out.dot(xr) / (no * nv) : 0.0;
      rim_weight_[r * n + i] = 1.0 - (1.0 - near_w) * std::clamp(facing / ramp, 0.0, 1.0);
    }
}

void OpeningFitter::prepare_samples(const OpeningShape& shape, const cv::Matx44d& T,
                                    double wall_m) {
  project_rings(shape, T, 1.0, wall_m);
  const size_t n = ring_size_, total = rim_px_[0].size();
  for (int s = 0; s < 2; ++s) {
    samples_per_segment_[s].assign(total, 1);
    if (params_.sample_spacing_px <= 0) continue;
    // Fixed for the whole fit so that the objective does not jump when a count would change.
    for (size_t k = 0; k < total; ++k) {
      const size_t next = (k / n) * n + (k % n + 1) % n;
      const double len = cv::norm(rim_px_[s][next] - rim_px_[s][k]);
      samples_per_segment_[s][k] =
          std::clamp(static_cast<int>(std::lround(len / params_.sample_spacing_px)), 1, 200);
    }
  }
}

double OpeningFitter::image_score(int side, const Edges& edges, double& matched, double* alignment,
                                  bool robust) const {
  const cv::Mat& f = edges.feature[side];
  const auto& px = rim_px_[side];
  const size_t n = ring_size_;
  const double thr2 = params_.edge_threshold * params_.edge_threshold;
  const bool tensor = params_.score == Score::kTensor;
  const double sat = params_.saturation;
  double sum = 0, align_sum = 0, total_w = 0;
  int total = 0, hits = 0;
  float v[3];
  for (size_t k = 0; k < px.size(); ++k) {
    const cv::Point2d a = px[k], d = px[(k / n) * n + (k % n + 1) % n] - px[k];
    const double len = std::sqrt(d.dot(d));
    const int m = samples_per_segment_[side][k];
    const double w = tensor ? rim_weight_[k] : 1.0;
    total += m;
    total_w += w * m;
    if (!(len > 1e-9)) continue;
    // A straight 3D segment projects to a straight image segment: its normal is exact.
    const double nx = -d.y / len, ny = d.x / len;
    for (int j = 0; j < m; ++j) {
      const double t = static_cast<double>(j) / m;
      if (!lookup3(f, a.x + t * d.x, a.y + t * d.y, v)) continue;
      if (tensor) {
        const double tr = v[0] + v[2];
        if (tr <= thr2) continue;
        // RMS gradient across the rim, unnormalized: edges crossing the rim (texture) add
        // nothing across it, whereas dividing by the trace (the original's alignment) would
        // push the rim away from crossings and bias it (opening_fit.md).
        // Saturating: g / (g + sat), so strong texture cannot outweigh a complete rim.
        const double nJn = nx * nx * v[0] + 2 * nx * ny * v[1] + ny * ny * v[2];
        const double g = std::sqrt(std::max(0.0, nJn));
        if (robust)
          sum += w * g / (g + sat) * (nJn / tr);
        else
          sum += w * g / params_.edge_threshold;
        align_sum += nJn / tr;
      } else {
        const double s2 = static_cast<double>(v[0]) * v[0] + static_cast<double>(v[1]) * v[1];
        if (s2 <= thr2) continue;
        const double s = std::sqrt(s2);
        const double align = (std::abs(nx) * v[0] + std::abs(ny) * v[1]) / s;
        sum += align * std::log(s);
        align_sum += align;
      }
      ++hits;
    }
  }
  matched = total > 0 ? static_cast<double>(hits) / total : 0.0;
  if (alignment) *alignment = total > 0 ? align_sum / total : 0.0;
  if (tensor) return total_w > 0 ? sum / total_w : 0.0;
  return hits > 0 ? sum / hits : 0.0;
}

double OpeningFitter::stereo_support(const Edges& edges) const {
  // The same parameter along a short 3D segment is (to first order) the same rim point in
  // both images: count the points with an edge in both.
  const double thr2 = params_.edge_threshold * params_.edge_threshold;
  const bool tensor = params_.score == Score::kTensor;
  const size_t n = ring_size_;
  int total = 0, both = 0;
  float v[3];
  for (size_t k = 0; k < rim_px_[0].size(); ++k) {
    const size_t next = (k / n) * n + (k % n + 1) % n;
    const int m = std::max(samples_per_segment_[0][k], samples_per_segment_[1][k]);
    total += m;
    for (int j = 0; j < m; ++j) {
      const double t = static_cast<double>(j) / m;
      bool on[2];
      for (int s = 0; s < 2; ++s) {
        const cv::Point2d p = rim_px_[s][k] + t * (rim_px_[s][next] - rim_px_[s][k]);
        on[s] =
            lookup3(edges.feature[s], p.x, p.y, v) &&
            (tensor ? v[0] + v[2]
                    : static_cast<double>(v[0]) * v[0] + static_cast<double>(v[1]) * v[1]) > thr2;
      }
      both += on[0] && on[1];
    }
  }
  return total > 0 ? static_cast<double>(both) / total : 0.0;
}

void OpeningFitter::evaluate(const OpeningShape& shape, const cv::Matx44d& T_world_container,
                             bool fine, double& score_left, double& score_right,
                             double& matched_left, double& matched_right, double scale) {
  if (!has_images_) throw InputError("opening_fit", "evaluate() before set_images()");
  evaluate_rings(shape, T_world_container, fine, score_left, score_right, matched_left,
                 matched_right, scale, shape.wall_m);
}

void OpeningFitter::evaluate_rings(const OpeningShape& shape, const cv::Matx44d& T_world_container,
                                   bool fine, double& score_left, double& score_right,
                                   double& matched_left, double& matched_right, double scale,
                                   double wall_m) {
  if (samples_per_segment_[0].size() != shape.polyline_m.size() * (wall_m > 0 ? 2 : 1))
    prepare_samples(shape, T_world_container, wall_m);
  project_rings(shape, T_world_container, scale, wall_m);
  const Edges& e = fine && !fine_.feature[0].empty() ? fine_ : coarse_;
  score_left = image_score(0, e, matched_left, nullptr, robust_);
  score_right = image_score(1, e, matched_right, nullptr, robust_);
}

void OpeningFitter::pose_from_params(const double* x, cv::Matx44d& T, double& scale,
                                     double& wall) const {
  cv::Vec3d rvec(0, 0, 0);
  for (int i = 0; i < n_rot_; ++i) rvec += rot_basis_[i] * (x[3 + i] * bounds_.rotation_rad);
  scale = fit_scale_ ? 1.0 + x[3 + n_rot_] * bounds_.scale : 1.0;
  wall = wall_now_m_;
  // Both borders modelled: the outer one is the given polyline, to within outer_tolerance.
  if (wall > 0)
    scale = std::clamp(scale, 1.0 - params_.outer_tolerance, 1.0 + params_.outer_tolerance);
  cv::Matx33d dR;
  cv::Rodrigues(rvec, dR);
  const cv::Matx33d R0 = rotation_of(T_init_);
  const cv::Matx33d R = dR * R0;
  // Rotate about the opening centre, so rotation and translation bounds are independent.
  const cv::Point3d c = shape_->centre();
  const cv::Vec3d cw = apply(T_init_, c);
  const cv::Vec3d t =
      cw + cv::Vec3d(x[0], x[1], x[2]) * bounds_.translation_m - R * cv::Vec3d(c.x, c.y, c.z);
  T = cv::Matx44d(R(0, 0), R(0, 1), R(0, 2), t[0], R(1, 0), R(1, 1), R(1, 2), t[1], R(2, 0),
                  R(2, 1), R(2, 2), t[2], 0, 0, 0, 1);
}

void OpeningFitter::clamp_to_bounds(const double* x_raw, double* x, double& penalty) const {
  penalty = 0;
  // Translation and scale: a box; rotation: a ball (the bound is on the angle).
  for (int i = 0; i < dof_; ++i) {
    if (i >= 3 && i < 3 + n_rot_) continue;
    x[i] = std::clamp(x_raw[i], -1.0, 1.0);
    penalty += (x_raw[i] - x[i]) * (x_raw[i] - x[i]);
  }
  double r2 = 0;
  for (int i = 3; i < 3 + n_rot_; ++i) r2 += x_raw[i] * x_raw[i];
  const double k = r2 > 1.0 ? 1.0 / std::sqrt(r2) : 1.0;
  for (int i = 3; i < 3 + n_rot_; ++i) x[i] = x_raw[i] * k;
  if (r2 > 1.0) penalty += (std::sqrt(r2) - 1.0) * (std::sqrt(r2) - 1.0);
}

double OpeningFitter::objective(const double* x_raw, bool fine) {
  // Box constraint by projection plus a quadratic penalty, so CMA-ES is pulled back inside.
  double x[8];
  double penalty;
  clamp_to_bounds(x_raw, x, penalty);
  cv::Matx44d T;
  double scale, wall;
  pose_from_params(x, T, scale, wall);
  double sl, sr, ml, mr;
  robust_ = !fine;
  evaluate_rings(*shape_, T, fine, sl, sr, ml, mr, scale, wall);
  robust_ = false;
  ++evaluations_;
  const double worst = std::min(ml, mr);
  // Infeasible poses rank behind every feasible one (feasible values are <= 0) but still
  // point toward more matched samples.
  const double f = worst < params_.min_matched ? 1.0 + (params_.min_matched - worst) : -(sl + sr);
  return f + 10.0 * penalty;
}

void OpeningFitter::run_cmaes(double* x_io, int iterations, double sigma, bool fine,
                              uint32_t seed) {
  using Vec = Eigen::VectorXd;
  using Mat = Eigen::MatrixXd;
  const int n = dof_;
  const int lambda = params_.population;
  const int mu = lambda / 2;
  Vec w(mu);
  for (int i = 0; i < mu; ++i) w[i] = std::log(mu + 0.5) - std::log(i + 1.0);
  w /= w.sum();
  const double mueff = 1.0 / w.squaredNorm();
  const double cc = (4.0 + mueff / n) / (n + 4.0 + 2.0 * mueff / n);
  const double cs = (mueff + 2.0) / (n + mueff + 5.0);
  const double c1 = 2.0 / ((n + 1.3) * (n + 1.3) + mueff);
  const double cmu =
      std::min(1.0 - c1, 2.0 * (mueff - 2.0 + 1.0 / mueff) / ((n + 2.0) * (n + 2.0) + mueff));
  const double damps = 1.0 + 2.0 * std::max(0.0, std::sqrt((mueff - 1.0) / (n + 1.0)) - 1.0) + cs;
  const double chi_n =
      std::sqrt(static_cast<double>(n)) * (1.0 - 1.0 / (4.0 * n) + 1.0 / (21.0 * n * n));

  std::mt19937 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  Vec mean = Eigen::Map<Vec>(x_io, n);
  Vec pc = Vec::Zero(n), ps = Vec::Zero(n), D = Vec::Ones(n);
  Mat C = Mat::Identity(n, n), B = Mat::Identity(n, n);
  Mat ys(n, lambda), xs(n, lambda);
  std::vector<double> fs(static_cast<size_t>(lambda));
  std::vector<int> order(static_cast<size_t>(lambda));
  Vec best_x = mean;
  double best_f = objective(mean.data(), fine);
  for (int gen = 0; gen < iterations; ++gen) {
    for (int k = 0; k < lambda; ++k) {
      Vec z(n);
      for (int i = 0; i < n; ++i) z[i] = normal(rng);
      ys.col(k) = B * D.cwiseProduct(z);
      xs.col(k) = mean + sigma * ys.col(k);
      fs[k] = objective(xs.col(k).data(), fine);
      if (fs[k] < best_f) {
        best_f = fs[k];
        best_x = xs.col(k);
      }
    }
    std::iota(order.begin(), order.end(), 0);
    std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return fs[a] < fs[b]; });
    Vec yw = Vec::Zero(n);
    for (int i = 0; i < mu; ++i) yw += w[i] * ys.col(order[i]);
    mean += sigma * yw;
    const Mat C_inv_sqrt = B * D.cwiseInverse().asDiagonal() * B.transpose();
    ps = (1 - cs) * ps + std::sqrt(cs * (2 - cs) * mueff) * (C_inv_sqrt * yw);
    const double ps_norm = ps.norm();
    const bool hsig =
        ps_norm / std::sqrt(1 - std::pow(1 - cs, 2.0 * (gen + 1))) / chi_n < 1.4 + 2.0 / (n + 1);
    pc = (1 - cc) * pc + (hsig ? std::sqrt(cc * (2 - cc) * mueff) : 0.0) * yw;
    Mat rank_mu = Mat::Zero(n, n);
    for (int i = 0; i < mu; ++i) rank_mu += w[i] * ys.col(order[i]) * ys.col(order[i]).transpose();
    C = (1 - c1 - cmu) * C + c1 * (pc * pc.transpose() + (hsig ? 0.0 : cc * (2 - cc)) * C) +
        cmu * rank_mu;
    sigma *= std::exp((cs / damps) * (ps_norm / chi_n - 1));
    C = 0.5 * (C + C.transpose());
    Eigen::SelfAdjointEigenSolver<Mat> eig(C);
    B = eig.eigenvectors();
    D = eig.eigenvalues().cwiseMax(1e-20).cwiseSqrt();
    // Converged well below the precision that matters (1e-4 of the bounds is 10 µm / 20 µrad).
    if (sigma * D.maxCoeff() < 1e-4) break;
  }
  // The mean is the better estimate of a noisy optimum than the luckiest sample.
  if (objective(mean.data(), fine) <= best_f) best_x = mean;
  for (int i = 0; i < n; ++i) x_io[i] = best_x[i];
}

OpeningFit OpeningFitter::fit(const OpeningShape& shape, const cv::Matx44d& T_world_container_init,
                              const OpeningBounds& bounds) {
  if (!has_images_) throw InputError("opening_fit", "fit() before set_images()");
  if (shape.polyline_m.size() < 3)
    throw InputError("opening_fit.polyline", "needs at least 3 points");
  if (!(bounds.translation_m > 0) || !(bounds.rotation_rad > 0) || bounds.rotation_rad > CV_PI ||
      !(bounds.scale >= 0 && bounds.scale < 0.9) || !(bounds.wall_min_m > 0) ||
      !(bounds.wall_max_m == 0 || bounds.wall_max_m > bounds.wall_min_m) || !(shape.wall_m >= 0))
    throw InputError("opening_fit.bounds",
                     "translation must be > 0 m, rotation in (0, pi] rad, scale in [0, 0.9), "
                     "0 < wall_min_m < wall_max_m (or wall_max_m 0), wall_m >= 0");
  shape_ = &shape;
  T_init_ = T_world_container_init;
  bounds_ = bounds;
  n_rot_ = shape.axisymmetric ? 2 : 3;
  fit_scale_ = bounds.scale > 0;
  wall_now_m_ = shape.wall_m;
  dof_ = 3 + n_rot_ + (fit_scale_ ? 1 : 0);
  shape_radius_m_ = 0;
  for (const auto& p : shape.polyline_m) shape_radius_m_ += cv::norm(p - shape.centre());
  shape_radius_m_ /= static_cast<double>(shape.polyline_m.size());
  const cv::Matx33d R0 = rotation_of(T_init_);
  const cv::Vec3d axis0(R0(0, 2), R0(1, 2), R0(2, 2));
  if (shape.axisymmetric) {
    // Tilts about two world directions perpendicular to the initial axis; no spin.
    const cv::Vec3d u(R0(0, 0), R0(1, 0), R0(2, 0));
    rot_basis_[0] = u;
    rot_basis_[1] = axis0.cross(u);
  } else {
    rot_basis_[0] = {1, 0, 0};
    rot_basis_[1] = {0, 1, 0};
    rot_basis_[2] = {0, 0, 1};
  }
  evaluations_ = 0;
  prepare_samples(shape, T_init_, wall_now_m_);

  // Coarse stage from several starts (the initial pose, and moved along each world axis):
  // each converges to a local optimum; optima closer than the mode separation are one mode.
  modes_.clear();
  const int restarts = std::max(1, params_.restarts);
  int feasible_modes = 0;
  for (int k = 0; k < restarts; ++k) {
    Mode m{};
    if (k > 0) m.x[((k - 1) / 2) % 3] = (k % 2 ? 1.0 : -1.0) * params_.restart_offset;
    run_cmaes(m.x, params_.coarse_iterations, params_.coarse_sigma, false,
              params_.seed + static_cast<uint32_t>(k));
    m.f = objective(m.x, false);
    describe(m);
    bool merged = false;
    // Coarse optima of one basin scatter more than refined ones: merged on a wider radius.
    for (Mode& e : modes_)
      if (same_mode(e, m, params_.coarse_merge)) {
        if (m.f < e.f) e = m;
        merged = true;
        break;
      }
    if (!merged) {
      modes_.push_back(m);
      feasible_modes += m.f < 0;
    }
  }
  std::stable_sort(modes_.begin(), modes_.end(),
                   [](const Mode& a, const Mode& b) { return a.f < b.f; });
  // Fine stage on the best few modes; they are then compared on the fine edges.
  const bool has_fine = !fine_.feature[0].empty() && params_.fine_iterations > 0;
  modes_.resize(std::min(modes_.size(), static_cast<size_t>(std::max(1, params_.fine_modes))));
  const bool scan_wall = !(shape.wall_m > 0) && bounds.wall_max_m > 0;
  auto refine_mode = [&](Mode& m, uint32_t seed) {
    wall_now_m_ = shape.wall_m;
    if (has_fine) run_cmaes(m.x, params_.fine_iterations, params_.fine_sigma, true, seed);
    if (params_.depth_iterations > 0) refine_depth(m.x);
    // One border found; look for the other one and refit the rim as both.
    double outer_scale, wall;
    if (has_fine && scan_wall && find_second_border(m.x, outer_scale, wall)) {
      wall_now_m_ = wall;
      if (fit_scale_) m.x[3 + n_rot_] = (outer_scale - 1.0) / bounds_.scale;
      run_cmaes(m.x, params_.fine_iterations, params_.fine_sigma, true, seed + 1000u);
      if (params_.depth_iterations > 0) refine_depth(m.x);
    }
    m.wall_m = wall_now_m_;
    describe(m);
    m.f = robust_objective(m.x, has_fine);
  };
  for (size_t i = 0; i < modes_.size(); ++i) {
    Mode& m = modes_[i];
    refine_mode(m, params_.seed + 1000u + static_cast<uint32_t>(i));
  }
  // A mode on the bounds is something outside the search box: ranked after those inside, and
  // no competitor of theirs.
  std::stable_sort(modes_.begin(), modes_.end(), [](const Mode& a, const Mode& b) {
    return a.at_bound != b.at_bound ? !a.at_bound : a.f < b.f;
  });
  // The opening is the container's top end: a coaxial circle of the rim's size above the best
  // mode (the rim above the cup's base, a printed band or the liquid surface) replaces it.
  {
    Mode top = modes_[0];
    wall_now_m_ = top.wall_m;
    if (params_.top_scan_max_m > 0 && climb_to_top(top.x)) {
      refine_mode(top, params_.seed + 3000u);
      // Kept only when it stays above, scores comparably and aligns with the edges as a rim does.
      if (top.f < 0 && !top.at_bound && top.f <= params_.top_min_ratio * modes_[0].f &&
          (top.centre - modes_[0].centre).dot(modes_[0].axis) > 0.5 * params_.top_scan_min_m &&
          mode_quality(top, has_fine) >= params_.min_quality)
        modes_.insert(modes_.begin(), top);
    }
  }
  const Mode& best = modes_[0];
  wall_now_m_ = best.wall_m;
  // A coaxial circle below the opening is explained (base, band, liquid): not a competitor.
  auto below_best = [&](const Mode& m) {
    const cv::Vec3d d = best.centre - m.centre;
    const double up = d.dot(best.axis);
    return up > 0.5 * params_.top_scan_min_m &&
           cv::norm(d - up * best.axis) < 0.25 * shape_radius_m_ &&
           best.axis.dot(m.axis) > std::cos(params_.top_axis_deg * CV_PI / 180.0);
  };
  const Mode* rival = nullptr;
  for (size_t i = 1; i < modes_.size() && !rival; ++i)
    if (modes_[i].f < 0 && !modes_[i].at_bound && !same_mode(best, modes_[i]) &&
        !below_best(modes_[i]))
      rival = &modes_[i];

  OpeningFit out;
  // Report the pose actually scored (inside the bounds).
  double xc[8], unused_penalty;
  clamp_to_bounds(best.x, xc, unused_penalty);
  pose_from_params(xc, out.T_world_container, out.scale, out.wall_m);
  evaluate_rings(shape, out.T_world_container, has_fine, out.score_left, out.score_right,
                 out.matched_left, out.matched_right, out.scale, out.wall_m);
  const cv::Matx33d R = rotation_of(out.T_world_container);
  out.axis = cv::Vec3d(R(0, 2), R(1, 2), R(2, 2));
  out.centre_m = apply(out.T_world_container, shape.centre());
  out.modes = std::max(1, feasible_modes);
  if (rival && best.f < 0) {
    out.margin = 1.0 - rival->f / best.f;
    out.competitor_centre_m = rival->centre;
  }

  // Quality: mean alignment over all samples of both images, on the edges last optimized.
  {
    const Edges& e = has_fine ? fine_ : coarse_;
    double m, align_l, align_r;
    image_score(0, e, m, &align_l);
    image_score(1, e, m, &align_r);
    out.quality = 0.5 * (align_l + align_r);
    out.stereo_support = stereo_support(e);
  }
  out.evaluations = evaluations_;
  out.at_bound = at_bound(xc);
  // How well the stereo points fix the rim's depth at the reported pose: the standard error
  // of their median depth, from their own scatter (opening_fit.md, "Trust").
  if (!gx_fine_[0].empty() && measure_depth(xc) >= 8) {
    out.depth_points = static_cast<int>(depth_ratios_.size());
    sorted_ratios_ = depth_ratios_;
    const double med = median_of(sorted_ratios_);
    for (double& r : sorted_ratios_) r = std::abs(r - med);
    const double sigma = 1.4826 * median_of(sorted_ratios_) *
                         cv::norm(out.centre_m - camera_centre_w_);  // per point, m
    out.depth_error_m = 1.2533 * sigma / std::sqrt(static_cast<double>(out.depth_points));
  }

  char buf[240];
  if (out.matched_left < params_.min_matched || out.matched_right < params_.min_matched) {
    std::snprintf(buf, sizeof buf,
                  "rim on edges at only %.0f%% (left) / %.0f%% (right) of its samples, need %.0f%%",
                  100 * out.matched_left, 100 * out.matched_right, 100 * params_.min_matched);
    out.reason = buf;
  } else if (out.at_bound) {
    out.reason = "best pose lies on the search bounds: the opening is probably outside them";
  } else if (out.quality < params_.min_quality) {
    std::snprintf(buf, sizeof buf, "quality %.2f below the minimum %.2f", out.quality,
                  params_.min_quality);
    out.reason = buf;
  } else if (out.stereo_support < params_.min_stereo_support) {
    std::snprintf(buf, sizeof buf,
                  "ambiguous: only %.0f%% of the rim is on edges in both images, need %.0f%%",
                  100 * out.stereo_support, 100 * params_.min_stereo_support);
    out.reason = buf;
  } else if (params_.max_depth_error_m > 0 && out.depth_error_m > params_.max_depth_error_m) {
    std::snprintf(buf, sizeof buf,
                  "ambiguous depth: the rim's %d stereo points fix its depth to +-%.1f mm, need "
                  "%.1f mm (two edges at different depths?)",
                  out.depth_points, 1000 * out.depth_error_m, 1000 * params_.max_depth_error_m);
    out.reason = buf;
  } else if (out.margin < params_.min_margin) {
    std::snprintf(buf, sizeof buf,
                  "ambiguous: a pose %.1f mm away scores within %.1f%% (margin %.3f, need %.3f)",
                  1000 * cv::norm(out.competitor_centre_m - out.centre_m), 100 * out.margin,
                  out.margin, params_.min_margin);
    out.reason = buf;
  }
  out.fitted = out.reason.empty();
  return out;
}

bool OpeningFitter::find_second_border(const double* x, double& outer_scale, double& wall_m) {
  double xc[8], penalty, scale, wall;
  clamp_to_bounds(x, xc, penalty);
  cv::Matx44d T;
  pose_from_params(xc, T, scale, wall);
  // Score of one ring of each size around the fitted one, at the fitted pose (its depth from
  // stereo, so the sizes are metric), on the unblurred gradient.
  const double step = params_.wall_scan_step_m / shape_radius_m_;
  const int half = static_cast<int>(std::ceil(bounds_.wall_max_m / params_.wall_scan_step_m)) + 2;
  const int count = 2 * half + 1;
  profile_.assign(static_cast<size_t>(count), 0.0);
  if (samples_per_segment_[0].size() != shape_->polyline_m.size()) prepare_samples(*shape_, T, 0.0);
  for (int i = 0; i < count; ++i) {
    project_rings(*shape_, T, scale + (i - half) * step, 0.0);
    profile_[static_cast<size_t>(i)] = sharp_ring_score();
  }
  auto is_peak = [&](int i) {
    return i > 0 && i + 1 < count && profile_[i] >= profile_[i - 1] &&
           profile_[i] >= profile_[i + 1];
  };
  // Borders closer than min_wall_px in the image are one edge under the blur: no pair then.
  project_rings(*shape_, T, scale, 0.0);
  cv::Point2d mean(0, 0);
  for (const cv::Point2d& p : rim_px_[0]) mean += p;
  mean *= 1.0 / static_cast<double>(rim_px_[0].size());
  double semi_px = 0;
  for (const cv::Point2d& p : rim_px_[0]) semi_px = std::max(semi_px, cv::norm(p - mean));
  const double px_per_m = semi_px / (shape_radius_m_ * scale);
  const double min_gap_m =
      std::max(bounds_.wall_min_m, params_.min_wall_px / std::max(px_per_m, 1e-9));
  // The fitted border is the strongest peak near the fitted size; the other border is the
  // best clear peak a wall's thickness (within the bounds' range) inside or outside it.
  int first = half;
  for (int i = half - 2; i <= half + 2; ++i)
    if (profile_[i] > profile_[first]) first = i;
  int second = -1;
  for (int i = 1; i + 1 < count; ++i) {
    const double gap_m = std::abs(i - first) * params_.wall_scan_step_m;
    if (!is_peak(i) || gap_m < min_gap_m || gap_m > bounds_.wall_max_m) continue;
    if (profile_[i] < params_.second_border_min * profile_[first]) continue;
    if (second < 0 || profile_[i] > profile_[second]) second = i;
  }
  if (second < 0) return false;
  outer_scale = scale + (std::max(first, second) - half) * step;
  wall_m = std::abs(first - second) * params_.wall_scan_step_m;
  return true;
}

double OpeningFitter::sharp_ring_score() const {
  // Mean |gradient . normal| of the unblurred Sobel over the ring's samples, both images.
  const size_t n = ring_size_;
  double sum = 0, total = 0;
  for (int s = 0; s < 2; ++s) {
    const cv::Mat& gx = gx_fine_[s];
    const cv::Mat& gy = gy_fine_[s];
    for (size_t k = 0; k < rim_px_[s].size(); ++k) {
      const cv::Point2d a = rim_px_[s][k], d = rim_px_[s][(k / n) * n + (k % n + 1) % n] - a;
      const double len = std::sqrt(d.dot(d));
      const int m = samples_per_segment_[s][k];
      const double w = rim_weight_[k];
      total += w * m;
      if (!(len > 1e-9)) continue;
      const double nx = -d.y / len, ny = d.x / len;
      for (int j = 0; j < m; ++j) {
        const double t = static_cast<double>(j) / m;
        const double x = a.x + t * d.x, y = a.y + t * d.y;
        if (!(x >= 0 && y >= 0 && x < gx.cols - 1 && y < gx.rows - 1)) continue;
        const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
        const float fx = static_cast<float>(x - x0), fy = static_cast<float>(y - y0);
        auto bil = [&](const cv::Mat& g) {
          const float* r0 = g.ptr<float>(y0) + x0;
          const float* r1 = g.ptr<float>(y0 + 1) + x0;
          return (1 - fy) * ((1 - fx) * r0[0] + fx * r0[1]) + fy * ((1 - fx) * r1[0] + fx * r1[1]);
        };
        sum += w * std::abs(nx * bil(gx) + ny * bil(gy));
      }
    }
  }
  return total > 0 ? sum / total : 0.0;
}

double OpeningFitter::robust_objective(const double* x, bool fine) {
  robust_ = true;
  double xc[8], penalty, scale, wall, sl, sr, ml, mr;
  clamp_to_bounds(x, xc, penalty);
  cv::Matx44d T;
  pose_from_params(xc, T, scale, wall);
  evaluate_rings(*shape_, T, fine, sl, sr, ml, mr, scale, wall);
  robust_ = false;
  // Both borders explained score twice one border.
  return std::min(ml, mr) < params_.min_matched ? 1.0 : -(sl + sr) * rings_;
}

double OpeningFitter::mode_quality(const Mode& m, bool fine) {
  double xc[8], penalty, scale, wall, sl, sr, ml, mr, align_l, align_r;
  clamp_to_bounds(m.x, xc, penalty);
  cv::Matx44d T;
  const double wall_before = wall_now_m_;
  wall_now_m_ = m.wall_m;
  pose_from_params(xc, T, scale, wall);
  evaluate_rings(*shape_, T, fine, sl, sr, ml, mr, scale, wall);
  const Edges& e = fine && !fine_.feature[0].empty() ? fine_ : coarse_;
  image_score(0, e, ml, &align_l);
  image_score(1, e, mr, &align_r);
  wall_now_m_ = wall_before;
  return 0.5 * (align_l + align_r);
}

void OpeningFitter::describe(Mode& m) const {
  double xc[8], penalty, scale, wall;
  clamp_to_bounds(m.x, xc, penalty);
  cv::Matx44d T;
  pose_from_params(xc, T, scale, wall);
  m.centre = apply(T, shape_->centre());
  m.axis = cv::Vec3d(T(0, 2), T(1, 2), T(2, 2));
  m.at_bound = at_bound(xc);
}

bool OpeningFitter::at_bound(const double* xc) const {
  double r_norm = 0;
  for (int i = 3; i < 3 + n_rot_; ++i) r_norm += xc[i] * xc[i];
  const double edge = 1.0 - params_.bound_margin;
  bool out = std::sqrt(r_norm) > edge;
  for (int i = 0; i < dof_; ++i)
    if ((i < 3 || i >= 3 + n_rot_) && std::abs(xc[i]) > edge) out = true;
  return out;
}

bool OpeningFitter::climb_to_top(double* x) {
  double xc[8], penalty, scale, wall;
  clamp_to_bounds(x, xc, penalty);
  cv::Matx44d T;
  pose_from_params(xc, T, scale, wall);
  const cv::Vec3d axis(T(0, 2), T(1, 2), T(2, 2));
  // Robust score (coarse edges) of the rim model moved up along its axis; 0 where an image has
  // too few matched samples.
  auto ring_score = [&](double h) {
    cv::Matx44d Th = T;
    for (int i = 0; i < 3; ++i) Th(i, 3) += h * axis[i];
    double sl, sr, ml, mr;
    robust_ = true;
    evaluate_rings(*shape_, Th, false, sl, sr, ml, mr, scale, wall);
    robust_ = false;
    return std::min(ml, mr) < params_.min_matched ? 0.0 : sl + sr;
  };
  const double step = params_.top_scan_step_m;
  const int n = static_cast<int>(params_.top_scan_max_m / step);
  profile_.assign(static_cast<size_t>(n + 2), 0.0);
  profile_[0] = ring_score(0.0);
  int last = 0;
  for (int i = 1; i <= n + 1; ++i) {
    bool inside = true;  // within the search box
    for (int j = 0; j < 3; ++j)
      inside &= std::abs(xc[j] + i * step * axis[j] / bounds_.translation_m) <= 1.0;
    if (!inside) break;
    profile_[static_cast<size_t>(i)] = ring_score(i * step);
    last = i;
  }
  // The highest clear peak: at least top_scan_min_m up, top_min_ratio of the start's score,
  // and separated from the start by a dip (not the start's own shoulder).
  int top = -1;
  double dip = profile_[0];
  for (int i = 1; i < last; ++i) {
    const double v = profile_[static_cast<size_t>(i)];
    if (i * step >= params_.top_scan_min_m && v >= profile_[i - 1] && v >= profile_[i + 1] &&
        v >= params_.top_min_ratio * profile_[0] && dip <= params_.top_dip * v)
      top = i;
    dip = std::min(dip, v);
  }
  if (top < 0) return false;
  for (int j = 0; j < 3; ++j) x[j] = xc[j] + top * step * axis[j] / bounds_.translation_m;
  for (int j = 3; j < dof_; ++j) x[j] = xc[j];
  return true;
}

bool OpeningFitter::same_mode(const Mode& a, const Mode& b, double widen) const {
  const double cos_sep = std::cos(widen * params_.mode_separation_deg * CV_PI / 180.0);
  return cv::norm(a.centre - b.centre) < widen * params_.mode_separation_m &&
         a.axis.dot(b.axis) > cos_sep;
}

}  // namespace stereoflow
