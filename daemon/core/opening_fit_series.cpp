#include "daemon/core/opening_fit_series.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "daemon/core/input_error.hpp"

namespace stereoflow {

OpeningFit combine_opening_fits(const std::vector<OpeningFit>& fits, const OpeningSeriesLimits& limits) {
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
  // The medoid (smallest summed distance to the others) keeps one real pose; its centre is
  // then moved to the mean, which averages the pairs' noise.
  size_t medoid = 0;
  double best = 1e300;
  for (size_t i = 0; i < ok.size(); ++i) {
    double sum = 0;
    for (const OpeningFit* g : ok) sum += cv::norm(ok[i]->centre_m - g->centre_m);
    if (sum < best) best = sum, medoid = i;
  }
  OpeningFit out = *ok[medoid];
  cv::Vec3d mean(0, 0, 0);
  for (const OpeningFit* g : ok) mean += g->centre_m;
  mean *= 1.0 / static_cast<double>(ok.size());
  for (int r = 0; r < 3; ++r) out.T_world_container(r, 3) += mean[r] - out.centre_m[r];
  out.centre_m = mean;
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
                  "unstable over pairs: centres within %.1f mm, axes within %.2f deg (limits %.1f mm, %.2f deg)",
                  1000 * out.spread_centre_m, out.spread_axis_deg, 1000 * limits.max_spread_m, limits.max_spread_deg);
    out.fitted = false;
    out.reason = buf;
  }
  return out;
}

}  // namespace stereoflow
