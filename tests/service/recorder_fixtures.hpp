// Test support for the recorder's tests: a scratch directory, a tiny rig, noise frames.
#pragma once

#include <unistd.h>

#include <filesystem>
#include <string>

#include <opencv2/core.hpp>

#include "daemon/core/stereo_calibration.hpp"

namespace stereoflow::testing {

/// A fresh, empty directory under the temporary directory.
inline std::filesystem::path temp_dir(const std::string& name) {
  std::filesystem::path d = std::filesystem::temp_directory_path() /
                            ("sf_recorder_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d;
}

/// A 32x24 rig.
inline StereoCalibration small_calib() {
  StereoCalibration c;
  c.image_size = {32, 24};
  c.K1 = c.K2 = cv::Matx33d(30, 0, 16, 0, 30, 12, 0, 0, 1);
  return c;
}

/// A 32x24 frame of uniform noise (incompressible: its PNG is ~800 bytes).
inline cv::Mat noise(int seed) {
  cv::Mat m(24, 32, CV_8UC1);
  cv::RNG rng(static_cast<uint64_t>(seed));
  rng.fill(m, cv::RNG::UNIFORM, 0, 256);
  return m;
}

}  // namespace stereoflow::testing
