// The stream model's per-frame rows: OUT/dynamics.csv of the offline runner and
// SEQ/truth_dynamics.csv of the scene writer (docs/formats.md).
#pragma once

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace stereoflow {

/// One OUT/dynamics.csv row: the stream model of one left frame's update (world, m, m/s).
struct DynamicsRow {
  int64_t index = 0;
  int64_t t_ns = 0;
  std::string fit;  ///< StreamFitStatus name
  double inlier_share = 0, residual_rms_m = 0;
  bool landing = false;               ///< landing_point meaningful
  cv::Vec3d landing_point{0, 0, 0};   ///< the parcel leaving now
  cv::Vec3d crossing_point{0, 0, 0};  ///< the fitted stream's crossing now
  double landing_sigma_m = 0;
  cv::Vec3d exit_velocity{0, 0, 0};  ///< meaningful when exit_speed_mps > 0
  double exit_speed_mps = 0;
  std::string speed_source;   ///< StreamSpeedSource name
  double flow_speed_mps = 0;  ///< 0 when speed_source is "none"
  double texture_speed_ratio = 0;
  double rate_m3ps = 0;  ///< 0: no estimate
};

/// One SEQ/truth_dynamics.csv row at a left frame's time: the parcel leaving the spout then.
struct TruthDynamicsRow {
  int64_t index = 0;
  int64_t t_ns = 0;
  bool stream = false;  ///< material leaves the spout at this time
  cv::Vec3d exit_point{0, 0, 0};
  cv::Vec3d exit_velocity{0, 0, 0};
  cv::Vec3d landing_point{0, 0, 0};  ///< where it crosses the receiver's rim plane
  double rim_speed_mps = 0;          ///< its speed there
  double rate_m3ps = 0;              ///< volumetric rate at the rim: pi r^2 v
  /// Where the stream crosses the rim plane at t_ns (the parcel arriving there now); false
  /// when no continuous stream reaches it.
  bool crossing = false;
  cv::Vec3d crossing_point{0, 0, 0};
};

std::vector<DynamicsRow> read_dynamics(const std::filesystem::path& path);
std::vector<TruthDynamicsRow> read_truth_dynamics(const std::filesystem::path& path);
void write_truth_dynamics(const std::filesystem::path& path,
                          const std::vector<TruthDynamicsRow>& rows);

/// Writes OUT/dynamics.csv incrementally (flushed per row).
class DynamicsWriter {
 public:
  explicit DynamicsWriter(const std::filesystem::path& path);
  ~DynamicsWriter();
  DynamicsWriter(const DynamicsWriter&) = delete;
  DynamicsWriter& operator=(const DynamicsWriter&) = delete;
  void add(const DynamicsRow& row);

 private:
  std::FILE* f_ = nullptr;
};

}  // namespace stereoflow
