// Filling the common fields of Foxglove's messages (proto/foxglove) from the daemon's types:
// timestamps from CLOCK_MONOTONIC ns, vectors, rotations as unit quaternions.
#pragma once

#include <cstdint>

#include <google/protobuf/timestamp.pb.h>
#include <opencv2/core.hpp>
#include <opencv2/core/quaternion.hpp>

#include "foxglove/FrameTransform.pb.h"
#include "foxglove/Pose.pb.h"

namespace stereoflow {

inline void foxglove_set_time(google::protobuf::Timestamp* ts, int64_t t_ns) {
  ts->set_seconds(t_ns / 1000000000);
  ts->set_nanos(static_cast<int32_t>(t_ns % 1000000000));
}

inline void foxglove_set_vec(foxglove::Vector3* v, const cv::Vec3d& x) {
  v->set_x(x[0]);
  v->set_y(x[1]);
  v->set_z(x[2]);
}

/// q and -q are the same rotation: written with w >= 0.
inline void foxglove_set_rotation(foxglove::Quaternion* q, const cv::Quatd& r) {
  const double s = r.w < 0 ? -1.0 : 1.0;
  q->set_w(s * r.w);
  q->set_x(s * r.x);
  q->set_y(s * r.y);
  q->set_z(s * r.z);
}

inline void foxglove_set_rotation(foxglove::Quaternion* q, const cv::Matx33d& R) {
  foxglove_set_rotation(q, cv::Quatd::createFromRotMat(R));
}

/// The rotation of a rigid transform.
inline cv::Matx33d rotation_part(const cv::Matx44d& T) {
  return {T(0, 0), T(0, 1), T(0, 2), T(1, 0), T(1, 1), T(1, 2), T(2, 0), T(2, 1), T(2, 2)};
}

/// The right camera in the left camera's frame, from the stereo extrinsics X_right = R X_left + T:
/// rotation R^T, position -R^T T.
inline cv::Matx44d T_left_right(const cv::Matx33d& R, const cv::Vec3d& T) {
  const cv::Matx33d Rt = R.t();
  const cv::Vec3d t = -(Rt * T);
  return {Rt(0, 0), Rt(0, 1), Rt(0, 2), t[0], Rt(1, 0), Rt(1, 1), Rt(1, 2), t[1],
          Rt(2, 0), Rt(2, 1), Rt(2, 2), t[2], 0,        0,        0,        1};
}

/// A transform message: `child` in `parent`'s frame (X_parent = T_parent_child X_child).
inline void foxglove_set_transform(foxglove::FrameTransform* m, const char* parent,
                                   const char* child, const cv::Matx44d& T_parent_child) {
  m->set_parent_frame_id(parent);
  m->set_child_frame_id(child);
  foxglove_set_vec(m->mutable_translation(),
                   {T_parent_child(0, 3), T_parent_child(1, 3), T_parent_child(2, 3)});
  foxglove_set_rotation(m->mutable_rotation(), rotation_part(T_parent_child));
}

}  // namespace stereoflow
