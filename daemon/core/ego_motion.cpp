#include "daemon/core/ego_motion.hpp"

#include <algorithm>
#include <cmath>

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/utility.hpp>

#include "daemon/core/input_error.hpp"
#include "daemon/core/rigid_transform.hpp"

namespace stereoflow {
namespace {

Eigen::Matrix4d to_eigen(const cv::Matx44d& T) {
  Eigen::Matrix4d m;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) m(r, c) = T(r, c);
  return m;
}

cv::Matx44d to_cv(const Eigen::Matrix4d& m) {
  cv::Matx44d T;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) T(r, c) = m(r, c);
  return T;
}

cv::Matx44d interpolate(const cv::Matx44d& A, const cv::Matx44d& B, double a) {
  const Eigen::Matrix4d ea = to_eigen(A), eb = to_eigen(B);
  const Eigen::Quaterniond qa(Eigen::Matrix3d(ea.block<3, 3>(0, 0)));
  const Eigen::Quaterniond qb(Eigen::Matrix3d(eb.block<3, 3>(0, 0)));
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.block<3, 3>(0, 0) = qa.slerp(a, qb).normalized().toRotationMatrix();
  m.block<3, 1>(0, 3) = (1.0 - a) * ea.block<3, 1>(0, 3) + a * eb.block<3, 1>(0, 3);
  return to_cv(m);
}

RigidMotion from_eigen(const Eigen::Matrix3d& R, const Eigen::Vector3d& t) {
  RigidMotion m;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) m.R(r, c) = R(r, c);
    m.t[r] = t(r);
  }
  return m;
}

}  // namespace

double rotation_angle_deg(const cv::Matx33d& R) {
  const double c = std::clamp((cv::trace(R) - 1.0) * 0.5, -1.0, 1.0);
  return std::acos(c) * 180.0 / CV_PI;
}

Odometry::Odometry(size_t capacity) : ring_(std::max<size_t>(capacity, 2)) {}

void Odometry::add_pose(int64_t t_ns, const cv::Matx44d& T_odom_base) {
  if (size_ > 0 && t_ns <= at(size_ - 1).t_ns)
    throw InputError("odometry.t_ns", "samples must come in increasing time");
  if (size_ == ring_.size()) {
    head_ = (head_ + 1) % ring_.size();
    --size_;
  }
  ring_[(head_ + size_) % ring_.size()] = Sample{t_ns, T_odom_base};
  ++size_;
}

void Odometry::add_twist(int64_t t_ns, const cv::Vec3d& v_mps, const cv::Vec3d& omega_radps) {
  if (size_ == 0) {
    add_pose(t_ns, cv::Matx44d::eye());
    return;
  }
  const Sample& last = at(size_ - 1);
  if (t_ns <= last.t_ns) throw InputError("odometry.t_ns", "samples must come in increasing time");
  const double dt = static_cast<double>(t_ns - last.t_ns) * 1e-9;
  // Constant body twist over dt: exact SE(3) exponential is overkill at odometry rates; the
  // midpoint rotation keeps arcs accurate to second order.
  cv::Matx33d dR, half;
  cv::Rodrigues(omega_radps * dt, dR);
  cv::Rodrigues(omega_radps * (0.5 * dt), half);
  const cv::Vec3d dp = half * (v_mps * dt);
  cv::Matx44d step(dR(0, 0), dR(0, 1), dR(0, 2), dp[0], dR(1, 0), dR(1, 1), dR(1, 2), dp[1],
                   dR(2, 0), dR(2, 1), dR(2, 2), dp[2], 0, 0, 0, 1);
  add_pose(t_ns, last.T * step);
}

bool Odometry::pose_at(int64_t t_ns, cv::Matx44d& T) const {
  if (size_ == 0) return false;
  if (t_ns < at(0).t_ns || t_ns > at(size_ - 1).t_ns) return false;
  // Binary search in the ring for the last sample at or before t_ns.
  size_t lo = 0, hi = size_ - 1;
  while (lo < hi) {
    const size_t mid = (lo + hi + 1) / 2;
    if (at(mid).t_ns <= t_ns)
      lo = mid;
    else
      hi = mid - 1;
  }
  const Sample& a = at(lo);
  if (a.t_ns == t_ns || lo + 1 >= size_) {
    T = a.T;
    return true;
  }
  const Sample& b = at(lo + 1);
  T = interpolate(a.T, b.T,
                  static_cast<double>(t_ns - a.t_ns) / static_cast<double>(b.t_ns - a.t_ns));
  return true;
}

EgoMotion::EgoMotion(const DisparityGeometry& geometry, const Params& params)
    : geometry_(geometry), params_(params), rng_(params.seed) {
  if (params_.sample_step_px < 1) throw InputError("ego_motion.sample_step_px", "must be >= 1");
  if (params_.ransac_iterations < 1)
    throw InputError("ego_motion.ransac_iterations", "must be >= 1");
  if (params_.inlier_sigmas <= 0) throw InputError("ego_motion.inlier_sigmas", "must be > 0");
}

RigidMotion EgoMotion::from_poses(const cv::Matx44d& T_prev, const cv::Matx44d& T_t) const {
  // X_rect(t) = inv(B) inv(T_t) T_prev B X_rect(t-1), B = T_base_rect.
  const cv::Matx44d B = params_.T_base_rect;
  const cv::Matx44d M = rigid_inverse(B) * rigid_inverse(T_t) * T_prev * B;
  RigidMotion m;
  m.R =
      cv::Matx33d(M(0, 0), M(0, 1), M(0, 2), M(1, 0), M(1, 1), M(1, 2), M(2, 0), M(2, 1), M(2, 2));
  m.t = {M(0, 3), M(1, 3), M(2, 3)};
  return m;
}

double EgoMotion::residual2(const Corr& c, const RigidMotion& m) const {
  const cv::Vec3d r = c.p1 - m.apply(c.p0);
  const double along = r.dot(c.ray);
  const double perp2 = std::max(0.0, r.dot(r) - along * along);
  return perp2 * c.w_perp + along * along * c.w_ray;
}

int EgoMotion::count_inliers(const RigidMotion& m, std::vector<uint8_t>* mask, int beat) const {
  const double gate2 = params_.inlier_sigmas * params_.inlier_sigmas;
  const int total = static_cast<int>(corr_.size());
  int n = 0;
  for (int i = 0; i < total; ++i) {
    const bool in = residual2(corr_[static_cast<size_t>(i)], m) <= gate2;
    if (mask) (*mask)[static_cast<size_t>(i)] = in;
    n += in;
    // Even if every remaining sample were an inlier m would not beat the best: stop.
    if (beat >= 0 && !in && n + (total - 1 - i) <= beat) return n;
  }
  return n;
}

bool EgoMotion::within_correction(const RigidMotion& m, const RigidMotion& prior) const {
  return cv::norm(m.t - prior.t) <= params_.max_correction_m &&
         rotation_angle_deg(prior.R.t() * m.R) <= params_.max_correction_deg;
}

bool EgoMotion::estimate(const DepthFlowField& field, RigidMotion& motion, int& inliers,
                         int& samples, const RigidMotion* prior) {
  const double f = geometry_.focal_px(), fb = f * geometry_.baseline_m();
  const int step = params_.sample_step_px;
  corr_.clear();
  for (int v = step / 2; v < field.valid.rows; v += step) {
    const uint8_t* ok = field.valid.ptr<uint8_t>(v);
    const cv::Vec3f* p1 = field.position_m.ptr<cv::Vec3f>(v);
    const cv::Vec3f* p0 = field.prev_position_m.ptr<cv::Vec3f>(v);
    for (int u = step / 2; u < field.valid.cols; u += step) {
      if (!ok[u]) continue;
      Corr c;
      c.p1 = cv::Vec3d(p1[u]);
      c.p0 = cv::Vec3d(p0[u]);
      const double range = cv::norm(c.p1);
      const double z = c.p1[2];
      c.ray = c.p1 * (1.0 / range);
      // Both endpoints are noisy: variances add.
      const double s_perp = std::max(params_.min_sigma_m, range / f * params_.flow_sigma_px);
      const double s_ray = std::max(params_.min_sigma_m, z * z / fb * params_.disparity_sigma_px);
      c.w_perp = 1.0 / (2.0 * s_perp * s_perp);
      c.w_ray = 1.0 / (2.0 * s_ray * s_ray);
      corr_.push_back(c);
    }
  }
  samples = static_cast<int>(corr_.size());
  inliers = 0;
  if (corr_.size() < 6) return false;
  inlier_mask_.resize(corr_.size());
  best_mask_.resize(corr_.size());

  rng_.seed(params_.seed);
  std::uniform_int_distribution<size_t> pick(0, corr_.size() - 1);
  // The identity hypothesis (a still rig), or the prior, competes too, so a static scene never
  // loses to a lucky fit on a moving object.
  RigidMotion best_m = prior ? *prior : RigidMotion{};
  int best = count_inliers(best_m, &best_mask_);
  Eigen::Matrix3d src, dst;
  for (int it = 0; it < params_.ransac_iterations; ++it) {
    const size_t a = pick(rng_), b = pick(rng_), c = pick(rng_);
    if (a == b || b == c || a == c) continue;
    for (int k = 0; k < 3; ++k) {
      const Corr& q = corr_[k == 0 ? a : (k == 1 ? b : c)];
      src.col(k) << q.p0[0], q.p0[1], q.p0[2];
      dst.col(k) << q.p1[0], q.p1[1], q.p1[2];
    }
    // Degenerate (nearly collinear) triples give unstable rotations.
    const double area = (src.col(1) - src.col(0)).cross(src.col(2) - src.col(0)).norm();
    if (area < 1e-3) continue;
    const Eigen::Matrix4d T = Eigen::umeyama(src, dst, false);
    const RigidMotion m = from_eigen(T.block<3, 3>(0, 0), T.block<3, 1>(0, 3));
    if (prior && !within_correction(m, *prior)) continue;
    const int n = count_inliers(m, &inlier_mask_, best);
    if (n > best) {
      best = n;
      best_m = m;
      best_mask_.swap(inlier_mask_);
    }
  }

  // Gauss-Newton on the inliers with the anisotropic noise weights, re-gating each round.
  RigidMotion m = best_m;
  for (int it = 0; it < params_.refine_iterations; ++it) {
    Eigen::Matrix<double, 6, 6> H = Eigen::Matrix<double, 6, 6>::Zero();
    Eigen::Matrix<double, 6, 1> g = Eigen::Matrix<double, 6, 1>::Zero();
    int used = 0;
    for (size_t i = 0; i < corr_.size(); ++i) {
      if (!best_mask_[i]) continue;
      const Corr& c = corr_[i];
      const cv::Vec3d q = m.R * c.p0;
      const cv::Vec3d r = c.p1 - (q + m.t);
      const Eigen::Vector3d n(c.ray[0], c.ray[1], c.ray[2]);
      const Eigen::Matrix3d W = c.w_perp * (Eigen::Matrix3d::Identity() - n * n.transpose()) +
                                c.w_ray * (n * n.transpose());
      // r(x) ~ r + [q]x w - dt for the update R <- exp(w) R, t <- t + dt.
      Eigen::Matrix<double, 3, 6> J;
      J << 0, -q[2], q[1], -1, 0, 0,  //
          q[2], 0, -q[0], 0, -1, 0,   //
          -q[1], q[0], 0, 0, 0, -1;
      const Eigen::Vector3d re(r[0], r[1], r[2]);
      H += J.transpose() * W * J;
      g += J.transpose() * W * re;
      ++used;
    }
    if (used < 6) break;
    const Eigen::Matrix<double, 6, 1> x = H.ldlt().solve(-g);
    if (!x.allFinite()) break;
    cv::Matx33d dR;
    cv::Rodrigues(cv::Vec3d(x(0), x(1), x(2)), dR);
    m.R = dR * m.R;
    m.t += cv::Vec3d(x(3), x(4), x(5));
    best = count_inliers(m, &best_mask_);
  }
  inliers = best;
  if (best < params_.min_inlier_fraction * static_cast<double>(corr_.size())) return false;
  if (prior && !within_correction(m, *prior)) return false;
  motion = m;
  return true;
}

void EgoMotion::process(const DepthFlowField& field, const Odometry* odometry, int64_t t_prev_ns,
                        int64_t t_ns, RelativeFlow& out) {
  out.has_motion = false;
  out.estimated = false;
  out.inliers = 0;
  out.samples = 0;
  out.motion = RigidMotion{};
  out.has_odometry = false;
  out.odometry_motion = RigidMotion{};
  out.refined = false;
  out.correction_m = 0.0;
  out.correction_deg = 0.0;
  if (params_.source != Source::kEstimated && odometry) {
    cv::Matx44d a, b;
    if (odometry->pose_at(t_prev_ns, a) && odometry->pose_at(t_ns, b)) {
      out.odometry_motion = from_poses(a, b);
      out.has_odometry = true;
      out.has_motion = true;
      out.motion = out.odometry_motion;
      if (params_.refine_odometry &&
          estimate(field, out.motion, out.inliers, out.samples, &out.odometry_motion)) {
        out.refined = true;
        out.correction_m = cv::norm(out.motion.t - out.odometry_motion.t);
        out.correction_deg = rotation_angle_deg(out.odometry_motion.R.t() * out.motion.R);
      }
    }
  }
  if (!out.has_motion && params_.source != Source::kOdometry) {
    out.has_motion = estimate(field, out.motion, out.inliers, out.samples);
    out.estimated = out.has_motion;
  }
  out.valid = field.valid;
  out.velocity_mps.create(field.valid.size(), CV_32FC3);
  if (!out.has_motion) {
    // Without ego-motion nothing is known to move relative to the world.
    out.velocity_mps.setTo(cv::Scalar::all(0));
    return;
  }
  const cv::Matx33f R(out.motion.R);
  const cv::Vec3f t(out.motion.t);
  const float inv_dt = static_cast<float>(1.0 / field.dt_s);
  // Rows are independent: OpenCV's pool splits them (serially when nested).
  cv::parallel_for_(cv::Range(0, field.valid.rows), [&](const cv::Range& rows) {
    for (int v = rows.start; v < rows.end; ++v) {
      const uint8_t* ok = field.valid.ptr<uint8_t>(v);
      const cv::Vec3f* p1 = field.position_m.ptr<cv::Vec3f>(v);
      const cv::Vec3f* p0 = field.prev_position_m.ptr<cv::Vec3f>(v);
      cv::Vec3f* rel = out.velocity_mps.ptr<cv::Vec3f>(v);
      for (int u = 0; u < field.valid.cols; ++u)
        rel[u] = ok[u] ? (p1[u] - (R * p0[u] + t)) * inv_dt : cv::Vec3f(0.f, 0.f, 0.f);
    }
  });
}

}  // namespace stereoflow
