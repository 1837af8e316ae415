// Potential-field avoidance from 3D Depth Flow (depth-flow paper §4.2).
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/moving_objects.hpp"

namespace stereoflow {

/// The avoidance output of one frame, camera frame at t.
struct AvoidanceResult {
  float potential = 0.f;         ///< U at the robot position (mean of 1/(1+dist) over pixels)
  cv::Vec3f gradient{0, 0, 0};   ///< dU/dr at the robot position (points towards obstacles), 1/m
  cv::Vec3f direction{0, 0, 0};  ///< unit vector to move along: -gradient in the ground plane
  float magnitude = 0.f;         ///< |-gradient in the ground plane|, 1/m (0 = nothing near)
  int points = 0;                ///< valid pixels that contributed
};

/// U(r) = sum_i w_i / (1 + dist(q_i - r)), dist(x, y, z) = sqrt(a x^2 + b y^2 + g z^2), where q_i
/// is a pixel's 3D position moved on by its relative velocity over `horizon_s` (the paper's
/// (x + mx, y + my, d + md) in metric form) and w_i = 1 / (image pixels), evaluated on the grid
/// cells of MovingObjects (cell medians, weighted by their valid pixel count). The robot moves
/// along -grad U projected onto the ground plane: away from what is (or will be) near.
class Avoidance {
 public:
  struct Params {
    /// The paper's weights alpha, beta, gamma on x (right), y (down), z (forward).
    float alpha = 1.f, beta = 1.f, gamma = 1.f;
    /// Look-ahead along the relative velocity, s; 0 = one frame (the paper's x + mx).
    float horizon_s = 0.f;
    /// Robot reference point in the camera frame, m (default: the camera itself).
    cv::Vec3f robot_position_m{0, 0, 0};
    /// Up direction in the camera frame (y points down in the rectified frame).
    cv::Vec3f up{0, -1, 0};
    /// Only moving cells contribute (false: every valid pixel, as the paper).
    bool moving_only = false;
    /// Ignore points farther than this from the robot, m.
    float max_range_m = 10.f;
  };

  Avoidance();
  explicit Avoidance(const Params& params);

  /// cells/grid from MovingObjects::cells(); image_area_px normalises the weights; dt_s is the
  /// frame interval (used when horizon_s == 0).
  void process(const std::vector<FlowCell>& cells, int image_area_px, double dt_s,
               AvoidanceResult& out) const;
  const Params& params() const { return params_; }

 private:
  Params params_;
};

}  // namespace stereoflow
