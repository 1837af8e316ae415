// Reading and writing SEQ/calib.yaml (cv::FileStorage YAML, docs/formats.md "Sequence directory").
#pragma once

#include <filesystem>

#include "daemon/core/stereo_calibration.hpp"

namespace stereoflow {

/// Loads calib.yaml. Keys: image_width, image_height, K1, D1, K2, D2, R, T (3x1, metres),
/// optional T_world_camera (4x4, identity when absent), optional model ("pinhole"|"fisheye").
/// Throws InputError naming the file and the key that is missing or malformed.
StereoCalibration load_calibration(const std::filesystem::path& path);

/// Writes calib.yaml in the same format. Throws InputError when the file cannot be written.
void save_calibration(const std::filesystem::path& path, const StereoCalibration& calib);

}  // namespace stereoflow
