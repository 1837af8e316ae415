#include "daemon/core/opening_fit_series.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include <opencv2/calib3d.hpp>

#include "daemon/core/input_error.hpp"
#include "daemon/core/rigid_transform.hpp"

namespace stereoflow {

OpeningFit combine_opening_fits(const std::vector<OpeningFit>& fits,
                                const OpeningSeriesLimits& limits) {
  if (fits.empty()) throw InputError("opening_fit.pairs", "no fits to combine");
  std::vector<const OpeningFit*> ok;
  for (const OpeningFit& f : fits)
    if (f.fitted) ok.push_back(&f);
  char buf[240];
  if (2 * ok.size() < fits.size() || ok.empty()) {
    const OpeningFit* failed = &fits.front();
    for (const OpeningFit& f : fits)
      if (!f.fitted) {
        failed = &f;
        break;
      }
    OpeningFit out = *failed;
    out.fitted = false;
    out.pairs = static_cast<int>(ok.size());
    std::snprintf(buf, sizeof buf, "fitted on only %zu of %zu pairs: %s", ok.size(), fits.size(),
                  failed->reason.c_str());
    out.reason = buf;
    return out;
  }
  // The medoid (smallest summed distance to the others) keeps one real pose. Its centre and
  // axis are then replaced by the pairs' means, which average the pairs' noise: measured from
  // the medoid's own axis, two pairs tilted symmetrically would look twice as far apart as they
  // are from their common estimate. The pose turns by the smallest rotation taking its axis
  // onto the mean axis, about the opening centre, which then moves to the mean centre.
  size_t medoid = 0;
  double best = 1e300;
  for (size_t i = 0; i < ok.size(); ++i) {
    double sum = 0;
    for (const OpeningFit* g : ok) sum += cv::norm(ok[i]->centre_m - g->centre_m);
    if (sum < best) best = sum, medoid = i;
  }
  OpeningFit out = *ok[medoid];
  cv::Vec3d mean(0, 0, 0), axis_sum(0, 0, 0);
  for (const OpeningFit* g : ok) {
    mean += g->centre_m;
    axis_sum += g->axis.dot(out.axis) < 0 ? -g->axis : g->axis;
  }
  mean *= 1.0 / static_cast<double>(ok.size());
  const cv::Vec3d axis = axis_sum * (1.0 / cv::norm(axis_sum));
  const cv::Matx33d R = rotation_of(out.T_world_container);
  const cv::Vec3d t(out.T_world_container(0, 3), out.T_world_container(1, 3),
                    out.T_world_container(2, 3));
  const cv::Vec3d centre_local = R.t() * (out.centre_m - t);
  const cv::Vec3d turn = out.axis.cross(axis);
  const double sin_turn = cv::norm(turn), cos_turn = std::clamp(out.axis.dot(axis), -1.0, 1.0);
  cv::Matx33d turned = R;
  if (sin_turn > 1e-15) {
    cv::Matx33d dR;
    cv::Rodrigues(turn * (std::atan2(sin_turn, cos_turn) / sin_turn), dR);
    turned = dR * R;
  }
  const cv::Vec3d t_new = mean - turned * centre_local;
  for (int r = 0; r < 3; ++r) {
    for (int k = 0; k < 3; ++k) out.T_world_container(r, k) = turned(r, k);
    out.T_world_container(r, 3) = t_new[r];
  }
  out.centre_m = mean;
  out.axis = cv::Vec3d(turned(0, 2), turned(1, 2), turned(2, 2));
  out.pairs = static_cast<int>(ok.size());
  out.spread_centre_m = 0;
  out.spread_axis_deg = 0;
  for (const OpeningFit* g : ok) {
    out.spread_centre_m = std::max(out.spread_centre_m, cv::norm(g->centre_m - mean));
    const double c = std::clamp(g->axis.dot(out.axis), -1.0, 1.0);
    out.spread_axis_deg = std::max(out.spread_axis_deg, std::acos(c) * 180.0 / CV_PI);
    out.margin = std::min(out.margin, g->margin);
    out.quality = std::min(out.quality, g->quality);
  }
  if (out.spread_centre_m > limits.max_spread_m || out.spread_axis_deg > limits.max_spread_deg) {
    std::snprintf(buf, sizeof buf,
                  "unstable over pairs: centres within %.1f mm, axes within %.2f deg (limits %.1f "
                  "mm, %.2f deg)",
                  1000 * out.spread_centre_m, out.spread_axis_deg, 1000 * limits.max_spread_m,
                  limits.max_spread_deg);
    out.fitted = false;
    out.reason = buf;
  }
  return out;
}

}  // namespace stereoflow
