// The disparity range of a working depth range, d = f B / z: the one definition the pouring
// pipeline's flow stereo and the depth-flow pipeline's dense matcher take their search from.
#pragma once

#include <string>

namespace stereoflow {

/// Smallest disparity magnitude (px) of a point up to max_depth_m away: floor(fB / max_depth_m).
/// `fb_px_m` = focal length (px) * baseline (m). Throws InputError named `key` unless
/// max_depth_m is positive and finite.
int disparity_of_far_limit(double fb_px_m, double max_depth_m, const std::string& key);
/// Largest disparity magnitude (px) of a point at least min_depth_m away: ceil(fB / min_depth_m).
/// Throws InputError named `key` unless min_depth_m is positive and finite.
int disparity_of_near_limit(double fb_px_m, double min_depth_m, const std::string& key);

/// Disparities a block matcher searching from min_disparity needs to reach max_disparity: the
/// span rounded up to a multiple of 16 (OpenCV's matchers), at least 16.
int matcher_num_disparities(int min_disparity, int max_disparity);

}  // namespace stereoflow
