#include "daemon/core/disparity_range.hpp"

#include <algorithm>
#include <cmath>

#include "daemon/core/input_error.hpp"

namespace stereoflow {
namespace {

void check_depth(double depth_m, const std::string& key) {
  if (!(depth_m > 0) || !std::isfinite(depth_m))
    throw InputError(key, "must be a positive finite number");
}

}  // namespace

int disparity_of_far_limit(double fb, double max_depth_m, const std::string& key) {
  check_depth(max_depth_m, key);
  return static_cast<int>(std::floor(fb / max_depth_m));
}

int disparity_of_near_limit(double fb, double min_depth_m, const std::string& key) {
  check_depth(min_depth_m, key);
  return static_cast<int>(std::ceil(fb / min_depth_m));
}

int matcher_num_disparities(int min_disparity, int max_disparity) {
  return std::max(16, (max_disparity - min_disparity + 1 + 15) / 16 * 16);
}

}  // namespace stereoflow
