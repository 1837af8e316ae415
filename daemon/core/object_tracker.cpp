#include "daemon/core/object_tracker.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Dense>

#include "daemon/core/input_error.hpp"

namespace stereoflow {

ObjectTracker::ObjectTracker(const DisparityGeometry& geometry, const Params& params)
    : geometry_(geometry), params_(params) {
  if (params_.gate_m <= 0.f) throw InputError("object_tracker.gate_m", "must be > 0");
  if (params_.confirm_hits < 1) throw InputError("object_tracker.confirm_hits", "must be >= 1");
  if (params_.tentative_hits < 0) throw InputError("object_tracker.tentative_hits", "must be >= 0");
  if (params_.max_misses < 0) throw InputError("object_tracker.max_misses", "must be >= 0");
  if (params_.consistency_sigmas < 0.f)
    throw InputError("object_tracker.consistency_sigmas", "must be >= 0");
  tracks_.reserve(64);
  det_track_.reserve(64);
  track_used_.reserve(64);
}

void ObjectTracker::reset() { tracks_.clear(); }

void ObjectTracker::predict(Track& t, const RigidMotion& ego, double dt) const {
  Eigen::Matrix3d R;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) R(r, c) = ego.R(r, c);
  const Eigen::Vector3d te(ego.t[0], ego.t[1], ego.t[2]);
  // Move along the velocity in the old camera frame, then change frames.
  Mat6 F = Mat6::Zero();
  F.block<3, 3>(0, 0) = R;
  F.block<3, 3>(0, 3) = R * dt;
  F.block<3, 3>(3, 3) = R;
  Vec6 x = F * t.x;
  x.head<3>() += te;
  t.x = x;
  const double q = params_.accel_sigma_mps2 * params_.accel_sigma_mps2;
  Mat6 Q = Mat6::Zero();
  const double dt2 = dt * dt, dt3 = dt2 * dt, dt4 = dt3 * dt;
  for (int k = 0; k < 3; ++k) {
    Q(k, k) = q * dt4 / 4;
    Q(k, k + 3) = Q(k + 3, k) = q * dt3 / 2;
    Q(k + 3, k + 3) = q * dt2;
  }
  t.P = F * t.P * F.transpose() + Q;
}

ObjectTracker::Mat6 ObjectTracker::measurement_noise(const MovingObject& d, double dt) const {
  // Stereo noise lies along the viewing ray and grows with z^2; across it, it is small.
  const Eigen::Vector3d p(d.centroid_m[0], d.centroid_m[1], d.centroid_m[2]);
  const double range = std::max(p.norm(), 1e-3);
  const Eigen::Vector3d n = p / range;
  const double fb = geometry_.focal_px() * geometry_.baseline_m();
  const double sp = params_.position_sigma_m, sv = params_.velocity_sigma_mps;
  const double sp_ray = std::max(sp, p.z() * p.z() / fb * params_.disparity_sigma_px);
  const double sv_ray = std::max(sv, std::sqrt(2.0) * sp_ray / dt);
  const Eigen::Matrix3d nn = n * n.transpose();
  Mat6 Rm = Mat6::Zero();
  Rm.block<3, 3>(0, 0) = sp * sp * Eigen::Matrix3d::Identity() + (sp_ray * sp_ray - sp * sp) * nn;
  Rm.block<3, 3>(3, 3) = sv * sv * Eigen::Matrix3d::Identity() + (sv_ray * sv_ray - sv * sv) * nn;
  return Rm;
}

bool ObjectTracker::correct(Track& t, const MovingObject& d, double dt) const {
  Vec6 z;
  z << d.centroid_m[0], d.centroid_m[1], d.centroid_m[2], d.velocity_mps[0], d.velocity_mps[1],
      d.velocity_mps[2];
  const Mat6 Rm = measurement_noise(d, dt);
  const Mat6 S = t.P + Rm;
  const Vec6 innovation = z - t.x;
  // Velocity part of the innovation, normalised by its covariance (squared Mahalanobis
  // distance, 3 degrees of freedom: mean 3 for a consistent detection).
  const Eigen::Vector3d dv = innovation.tail<3>();
  const double nis_v = dv.dot(S.block<3, 3>(3, 3).ldlt().solve(dv));
  const double k = params_.consistency_sigmas;
  const bool consistent = k <= 0.0 || nis_v <= 3.0 * k * k;
  const Mat6 K = t.P * S.inverse();
  t.x += K * innovation;
  t.P = (Mat6::Identity() - K) * t.P;
  return consistent;
}

void ObjectTracker::update(const std::vector<MovingObject>& detections, const RigidMotion& ego,
                           double dt_s, std::vector<TrackedObject>& out) {
  if (!(dt_s > 0.0)) throw InputError("ObjectTracker::update", "dt must be > 0");
  out.clear();
  for (Track& t : tracks_) predict(t, ego, dt_s);

  // Greedy association: repeatedly take the closest free (track, detection) pair in the gate.
  det_track_.assign(detections.size(), -1);
  track_used_.assign(tracks_.size(), 0);
  const float gate2 = params_.gate_m * params_.gate_m;
  for (;;) {
    float best = std::numeric_limits<float>::max();
    int bt = -1, bd = -1;
    for (size_t i = 0; i < tracks_.size(); ++i) {
      if (track_used_[i]) continue;
      const cv::Vec3f p(static_cast<float>(tracks_[i].x(0)), static_cast<float>(tracks_[i].x(1)),
                        static_cast<float>(tracks_[i].x(2)));
      for (size_t j = 0; j < detections.size(); ++j) {
        if (det_track_[j] >= 0) continue;
        const cv::Vec3f e = detections[j].centroid_m - p;
        const float d2 = e.dot(e);
        if (d2 < gate2 && d2 < best) {
          best = d2;
          bt = static_cast<int>(i);
          bd = static_cast<int>(j);
        }
      }
    }
    if (bt < 0) break;
    track_used_[static_cast<size_t>(bt)] = 1;
    det_track_[static_cast<size_t>(bd)] = bt;
  }

  for (size_t j = 0; j < detections.size(); ++j) {
    const MovingObject& d = detections[j];
    if (det_track_[j] >= 0) {
      Track& t = tracks_[static_cast<size_t>(det_track_[j])];
      t.consistent_hits = correct(t, d, dt_s) ? t.consistent_hits + 1 : 0;
      ++t.hits;
      t.obj.misses = 0;
      t.obj.min_m = d.min_m;
      t.obj.max_m = d.max_m;
      t.obj.bbox_px = d.bbox_px;
      t.obj.points = d.points;
    } else {
      Track t;
      t.obj.id = next_id_++;
      t.x << d.centroid_m[0], d.centroid_m[1], d.centroid_m[2], d.velocity_mps[0],
          d.velocity_mps[1], d.velocity_mps[2];
      t.P = measurement_noise(d, dt_s);
      t.hits = 1;
      t.consistent_hits = 1;
      t.obj.age_frames = 0;
      t.obj.min_m = d.min_m;
      t.obj.max_m = d.max_m;
      t.obj.bbox_px = d.bbox_px;
      t.obj.points = d.points;
      track_used_.push_back(1);
      tracks_.push_back(t);
    }
  }
  for (size_t i = 0; i < tracks_.size(); ++i) {
    Track& t = tracks_[i];
    ++t.obj.age_frames;
    if (!track_used_[i]) ++t.obj.misses;
  }
  tracks_.erase(std::remove_if(tracks_.begin(), tracks_.end(),
                               [&](const Track& t) { return t.obj.misses > params_.max_misses; }),
                tracks_.end());

  for (Track& t : tracks_) {
    TrackedObject& o = t.obj;
    o.position_m = {static_cast<float>(t.x(0)), static_cast<float>(t.x(1)),
                    static_cast<float>(t.x(2))};
    o.velocity_mps = {static_cast<float>(t.x(3)), static_cast<float>(t.x(4)),
                      static_cast<float>(t.x(5))};
    if (t.consistent_hits >= params_.confirm_hits) o.confirmed = true;
    o.confidence =
        static_cast<float>(t.hits) / static_cast<float>(o.age_frames) *
        (1.f - static_cast<float>(o.misses) / static_cast<float>(params_.max_misses + 1));
    // A tentative track has been detected in every frame since it started (it neither
    // coasts nor resumes after a gap).
    const bool tentative = params_.tentative_hits > 0 &&
                           t.consistent_hits >= params_.tentative_hits && t.hits == o.age_frames;
    if ((o.confirmed && o.misses <= params_.report_misses) || tentative) out.push_back(o);
  }
}

}  // namespace stereoflow
