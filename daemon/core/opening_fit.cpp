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
    if ((yi > qy) != (yj > qy) && qx < (xj - xi) * (qy - yi) / (yj - yi) + xi)
      inside = !inside;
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
    throw InputError("opening_fit.gauss_px", "Gaussian kernels must be odd and positive (0 disables fine)");
  if (params.population < 4) throw InputError("opening_fit.population", "must be >= 4");
  if (params.box_blur_px < 1 || params.fine_box_blur_px < 1) throw InputError("opening_fit.box_blur_px", "must be >= 1");
}

OpeningFitter::OpeningFitter(const Rectifier& rect, const cv::Matx44d& T_world_camera,
                             const Params& params)
    : OpeningFitter(rect.P1(), rect.P2(), rect.R1(), T_world_camera, params) {}

OpeningFitter::OpeningFitter(const Rectifier& rect, const cv::Matx44d& T_world_camera)
    : OpeningFitter(rect, T_world_camera, Params{}) {}

void OpeningFitter::set_camera_pose(const cv::Matx44d& T_world_camera) {
  T_camera_world_ = rigid_inverse(T_world_camera);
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
    for (int c = 0; c < 3; ++c) cv::GaussianBlur(prod_[c], prod_blur_[c], k, 0, 0, cv::BORDER_REPLICATE);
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
    if (params_.score == Score::kTensor && params_.fine_gauss_px > 0)
      compute_edges(*img[s], params_.fine_box_blur_px, params_.fine_gauss_px, fine_.feature[s]);
  }
  has_images_ = true;
}

void OpeningFitter::project(const OpeningShape& shape, const cv::Matx44d& T_world_container,
                            std::vector<cv::Point2d>& left_px, std::vector<cv::Point2d>& right_px,
                            double scale) const {
  const cv::Point3d c = shape.centre();
  // World -> rectified left frame: X_rect = R1 * (T_camera_world * X_world).
  const cv::Matx44d T = T_camera_world_ * T_world_container;
  std::vector<cv::Point2d>* out[2] = {&left_px, &right_px};
  for (auto* o : out) o->resize(shape.polyline_m.size());
  for (size_t i = 0; i < shape.polyline_m.size(); ++i) {
    const cv::Vec3d xr = R1_ * apply(T, c + (shape.polyline_m[i] - c) * scale);
    for (int s = 0; s < 2; ++s) {
      const cv::Matx34d& P = P_[s];
      const double u = P(0, 0) * xr[0] + P(0, 1) * xr[1] + P(0, 2) * xr[2] + P(0, 3);
      const double v = P(1, 0) * xr[0] + P(1, 1) * xr[1] + P(1, 2) * xr[2] + P(1, 3);
      const double w = P(2, 0) * xr[0] + P(2, 1) * xr[1] + P(2, 2) * xr[2] + P(2, 3);
      // Behind the camera: a point that cannot be seen, far outside any image.
      (*out[s])[i] = w > 1e-9 ? cv::Point2d(u / w, v / w) : cv::Point2d(-1e9, -1e9);
    }
  }
}

void OpeningFitter::prepare_samples(const OpeningShape& shape, const cv::Matx44d& T) {
  project(shape, T, rim_px_[0], rim_px_[1]);
  const size_t n = rim_px_[0].size();
  for (int s = 0; s < 2; ++s) {
    samples_per_segment_[s].assign(n, 1);
    if (params_.sample_spacing_px <= 0) continue;
    // Fixed for the whole fit so that the objective does not jump when a count would change.
    for (size_t i = 0; i < n; ++i) {
      const double len = cv::norm(rim_px_[s][(i + 1) % n] - rim_px_[s][i]);
      samples_per_segment_[s][i] =
          std::clamp(static_cast<int>(std::lround(len / params_.sample_spacing_px)), 1, 200);
    }
  }
}

double OpeningFitter::image_score(int side, const Edges& edges, double& matched,
                                  double* alignment) const {
  const cv::Mat& f = edges.feature[side];
  const auto& px = rim_px_[side];
  const size_t n = px.size();
  const double thr2 = params_.edge_threshold * params_.edge_threshold;
  const bool tensor = params_.score == Score::kTensor;
  const double inv_thr = 1.0 / params_.edge_threshold;
  double sum = 0, align_sum = 0;
  int total = 0, hits = 0;
  float v[3];
  for (size_t i = 0; i < n; ++i) {
    const cv::Point2d a = px[i], d = px[(i + 1) % n] - px[i];
    const double len = std::sqrt(d.dot(d));
    const int m = samples_per_segment_[side][i];
    total += m;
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
        const double nJn = nx * nx * v[0] + 2 * nx * ny * v[1] + ny * ny * v[2];
        sum += std::sqrt(std::max(0.0, nJn)) * inv_thr;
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
  if (tensor) return total > 0 ? sum / total : 0.0;
  return hits > 0 ? sum / hits : 0.0;
}

void OpeningFitter::evaluate(const OpeningShape& shape, const cv::Matx44d& T_world_container,
                             bool fine, double& score_left, double& score_right,
                             double& matched_left, double& matched_right, double scale) {
  if (!has_images_) throw InputError("opening_fit", "evaluate() before set_images()");
  if (samples_per_segment_[0].size() != shape.polyline_m.size())
    prepare_samples(shape, T_world_container);
  project(shape, T_world_container, rim_px_[0], rim_px_[1], scale);
  const Edges& e = fine && !fine_.feature[0].empty() ? fine_ : coarse_;
  score_left = image_score(0, e, matched_left);
  score_right = image_score(1, e, matched_right);
}

void OpeningFitter::pose_from_params(const double* x, cv::Matx44d& T, double& scale) const {
  cv::Vec3d rvec(0, 0, 0);
  for (int i = 0; i < n_rot_; ++i) rvec += rot_basis_[i] * (x[3 + i] * bounds_.rotation_rad);
  scale = fit_scale_ ? 1.0 + x[3 + n_rot_] * bounds_.scale : 1.0;
  cv::Matx33d dR;
  cv::Rodrigues(rvec, dR);
  const cv::Matx33d R0 = rotation_of(T_init_);
  const cv::Matx33d R = dR * R0;
  // Rotate about the opening centre, so rotation and translation bounds are independent.
  const cv::Point3d c = shape_->centre();
  const cv::Vec3d cw = apply(T_init_, c);
  const cv::Vec3d t = cw + cv::Vec3d(x[0], x[1], x[2]) * bounds_.translation_m - R * cv::Vec3d(c.x, c.y, c.z);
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
  double x[7];
  double penalty;
  clamp_to_bounds(x_raw, x, penalty);
  cv::Matx44d T;
  double scale;
  pose_from_params(x, T, scale);
  double sl, sr, ml, mr;
  evaluate(*shape_, T, fine, sl, sr, ml, mr, scale);
  ++evaluations_;
  const double worst = std::min(ml, mr);
  // Infeasible poses rank behind every feasible one (feasible values are <= 0) but still
  // point toward more matched samples.
  const double f = worst < params_.min_matched ? 1.0 + (params_.min_matched - worst) : -(sl + sr);
  return f + 10.0 * penalty;
}

void OpeningFitter::run_cmaes(double* x_io, int iterations, double sigma, bool fine) {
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
  const double cmu = std::min(1.0 - c1, 2.0 * (mueff - 2.0 + 1.0 / mueff) / ((n + 2.0) * (n + 2.0) + mueff));
  const double damps = 1.0 + 2.0 * std::max(0.0, std::sqrt((mueff - 1.0) / (n + 1.0)) - 1.0) + cs;
  const double chi_n = std::sqrt(static_cast<double>(n)) * (1.0 - 1.0 / (4.0 * n) + 1.0 / (21.0 * n * n));

  std::mt19937 rng(params_.seed);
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
    const bool hsig = ps_norm / std::sqrt(1 - std::pow(1 - cs, 2.0 * (gen + 1))) / chi_n < 1.4 + 2.0 / (n + 1);
    pc = (1 - cc) * pc + (hsig ? std::sqrt(cc * (2 - cc) * mueff) : 0.0) * yw;
    Mat rank_mu = Mat::Zero(n, n);
    for (int i = 0; i < mu; ++i) rank_mu += w[i] * ys.col(order[i]) * ys.col(order[i]).transpose();
    C = (1 - c1 - cmu) * C + c1 * (pc * pc.transpose() + (hsig ? 0.0 : cc * (2 - cc)) * C) + cmu * rank_mu;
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
  if (shape.polyline_m.size() < 3) throw InputError("opening_fit.polyline", "needs at least 3 points");
  if (!(bounds.translation_m > 0) || !(bounds.rotation_rad > 0) || bounds.rotation_rad > CV_PI ||
      !(bounds.scale >= 0 && bounds.scale < 0.9))
    throw InputError("opening_fit.bounds",
                     "translation must be > 0 m, rotation in (0, pi] rad, scale in [0, 0.9)");
  shape_ = &shape;
  T_init_ = T_world_container_init;
  bounds_ = bounds;
  n_rot_ = shape.axisymmetric ? 2 : 3;
  fit_scale_ = bounds.scale > 0;
  dof_ = 3 + n_rot_ + (fit_scale_ ? 1 : 0);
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
  prepare_samples(shape, T_init_);

  double x[7] = {0, 0, 0, 0, 0, 0, 0};
  run_cmaes(x, params_.coarse_iterations, params_.coarse_sigma, false);
  const bool has_fine = !fine_.feature[0].empty() && params_.fine_iterations > 0;
  if (has_fine) run_cmaes(x, params_.fine_iterations, params_.fine_sigma, true);

  OpeningFit out;
  // Report the pose actually scored (inside the bounds).
  double xc[7], unused_penalty;
  clamp_to_bounds(x, xc, unused_penalty);
  pose_from_params(xc, out.T_world_container, out.scale);
  evaluate(shape, out.T_world_container, has_fine, out.score_left, out.score_right,
           out.matched_left, out.matched_right, out.scale);
  const cv::Matx33d R = rotation_of(out.T_world_container);
  out.axis = cv::Vec3d(R(0, 2), R(1, 2), R(2, 2));
  out.centre_m = apply(out.T_world_container, shape.centre());
  out.evaluations = evaluations_;

  // Quality: mean alignment over all samples of both images, on the edges last optimized.
  {
    const Edges& e = has_fine ? fine_ : coarse_;
    double m, align_l, align_r;
    image_score(0, e, m, &align_l);
    image_score(1, e, m, &align_r);
    out.quality = 0.5 * (align_l + align_r);
  }
  double r_norm = 0;
  for (int i = 3; i < 3 + n_rot_; ++i) r_norm += xc[i] * xc[i];
  const double edge = 1.0 - params_.bound_margin;
  out.at_bound = std::sqrt(r_norm) > edge;
  for (int i = 0; i < dof_; ++i)
    if ((i < 3 || i >= 3 + n_rot_) && std::abs(xc[i]) > edge) out.at_bound = true;

  char buf[200];
  if (out.matched_left < params_.min_matched || out.matched_right < params_.min_matched) {
    std::snprintf(buf, sizeof buf, "rim on edges at only %.0f%% (left) / %.0f%% (right) of its samples, need %.0f%%",
                  100 * out.matched_left, 100 * out.matched_right, 100 * params_.min_matched);
    out.reason = buf;
  } else if (out.at_bound) {
    out.reason = "best pose lies on the search bounds: the opening is probably outside them";
  } else if (out.quality < params_.min_quality) {
    std::snprintf(buf, sizeof buf, "quality %.2f below the minimum %.2f", out.quality, params_.min_quality);
    out.reason = buf;
  }
  out.fitted = out.reason.empty();
  return out;
}

}  // namespace stereoflow
