// Region of interest volumes (paper II.D), defined in the world frame, metres.
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

namespace stereoflow {

/// A finite cone: points X with (X - apex)·axis in [0, length_m] and angle to axis
/// <= half_angle_deg. `axis` is a unit vector from the apex into the cone.
struct RoiCone {
  cv::Vec3d apex{0, 0, 0};
  cv::Vec3d axis{0, 0, -1};
  double half_angle_deg = 30.0;
  double length_m = 0.3;
};

/// An axis-aligned box in the world frame.
struct RoiBox {
  cv::Vec3d min{0, 0, 0};
  cv::Vec3d max{0, 0, 0};
};

/// Where an ROI acts: on the image planes (stereo runs only inside the projected volume),
/// on the 3D points (points outside are dropped), or both (the default, paper II.D).
enum class RoiApply : uint8_t { kBoth, kImage, kPoints };

/// The ROI: the union of cones and boxes minus the exclusion boxes. An ROI with no cones and
/// no boxes means "everything" (minus exclusions).
struct Roi {
  std::vector<RoiCone> cones;
  std::vector<RoiBox> boxes;
  std::vector<RoiBox> exclusions;
  RoiApply apply = RoiApply::kBoth;
  uint64_t version = 0;  ///< bumped by whoever sets it; echoed in results

  bool empty() const { return cones.empty() && boxes.empty() && exclusions.empty(); }
};

}  // namespace stereoflow
