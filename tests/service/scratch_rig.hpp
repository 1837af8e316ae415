// Test support: a scratch directory, and calibration files for the synthetic pouring rig at
// another scale (cameras of another size than the synthetic ones render).
#pragma once

#include <unistd.h>

#include <filesystem>
#include <string>

#include <opencv2/core.hpp>

#include "daemon/capture/source_config.hpp"
#include "daemon/capture/synthetic_source.hpp"
#include "daemon/io/calibration_io.hpp"

namespace stereoflow::testing {

/// A scratch directory, removed at the end.
struct TempDir {
  std::filesystem::path path;
  explicit TempDir(const std::string& name)
      : path(std::filesystem::temp_directory_path() /
             ("sf_" + name + "_" + std::to_string(::getpid()))) {
    std::filesystem::remove_all(path);
    std::filesystem::create_directories(path);
  }
  ~TempDir() { std::filesystem::remove_all(path); }
};

/// The synthetic pouring rig's calibration scaled by `scale` (the image size with it), written
/// to `path`; returns the size the synthetic cameras render.
inline cv::Size write_synthetic_calibration(const std::filesystem::path& path, double scale) {
  StereoCalibration c = synthetic_calibration(SourceConfig{});
  const cv::Size rendered = c.image_size;
  c.image_size =
      cv::Size(static_cast<int>(rendered.width * scale), static_cast<int>(rendered.height * scale));
  for (cv::Matx33d* K : {&c.K1, &c.K2})
    for (int i = 0; i < 6; ++i) K->val[i] *= scale;
  save_calibration(path, c);
  return rendered;
}

}  // namespace stereoflow::testing
