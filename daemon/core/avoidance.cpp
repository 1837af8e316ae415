#include "daemon/core/avoidance.hpp"

#include <cmath>

#include "daemon/core/input_error.hpp"

namespace stereoflow {

Avoidance::Avoidance() : Avoidance(Params{}) {}

Avoidance::Avoidance(const Params& params) : params_(params) {
  if (params_.alpha < 0.f || params_.beta < 0.f || params_.gamma < 0.f ||
      params_.alpha + params_.beta + params_.gamma <= 0.f)
    throw InputError("avoidance.alpha/beta/gamma", "weights must be >= 0 and not all zero");
  if (params_.horizon_s < 0.f) throw InputError("avoidance.horizon_s", "must be >= 0");
  if (cv::norm(params_.up) <= 0.0) throw InputError("avoidance.up", "must be non-zero");
  params_.up *= static_cast<float>(1.0 / cv::norm(params_.up));
}

void Avoidance::process(const std::vector<FlowCell>& cells, int image_area_px, double dt_s,
                        AvoidanceResult& out) const {
  if (image_area_px <= 0) throw InputError("Avoidance::process", "image area must be > 0");
  out = AvoidanceResult{};
  const float horizon = params_.horizon_s > 0.f ? params_.horizon_s : static_cast<float>(dt_s);
  const cv::Vec3f a(params_.alpha, params_.beta, params_.gamma);
  const float inv_area = 1.f / static_cast<float>(image_area_px);
  const float max_range2 = params_.max_range_m * params_.max_range_m;
  double u_sum = 0.0;
  cv::Vec3d g(0, 0, 0);
  for (const FlowCell& c : cells) {
    if (c.count == 0 || (params_.moving_only && !c.moving)) continue;
    const cv::Vec3f q = c.position_m + c.velocity_mps * horizon;
    const cv::Vec3f e = q - params_.robot_position_m;
    if (e.dot(e) > max_range2) continue;
    const float dist = std::sqrt(a[0] * e[0] * e[0] + a[1] * e[1] * e[1] + a[2] * e[2] * e[2]);
    const float w = static_cast<float>(c.count) * inv_area;
    const float one_plus = 1.f + dist;
    u_sum += w / one_plus;
    // dU/dr_k = w a_k e_k / (dist (1 + dist)^2): rises towards the obstacle.
    if (dist > 1e-6f) {
      const float s = w / (dist * one_plus * one_plus);
      for (int k = 0; k < 3; ++k) g[k] += s * a[k] * e[k];
    }
    out.points += c.count;
  }
  out.potential = static_cast<float>(u_sum);
  out.gradient = cv::Vec3f(g);
  cv::Vec3f away = -out.gradient;
  away -= params_.up * away.dot(params_.up);
  out.magnitude = static_cast<float>(cv::norm(away));
  if (out.magnitude > 0.f) out.direction = away * (1.f / out.magnitude);
}

}  // namespace stereoflow
