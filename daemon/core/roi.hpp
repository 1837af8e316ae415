// Region of interest volumes (paper II.D), defined in the world frame, metres.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace stereoflow {

/// Where an ROI volume acts: on the image planes (stereo runs only inside the projected
/// volume), on the 3D points (points outside are dropped), or both (paper II.D).
enum class RoiApply : uint8_t { kBoth, kImage, kPoints };

/// The frame a volume is given in: the world, or the source container's (docs/algorithms/roi.md),
/// which moves with the container's pose stream, so the volume follows it without being resent.
enum class RoiFrame : uint8_t { kWorld, kContainer };

/// A finite cone: points X with (X - apex)·axis in [0, length_m] and angle to axis
/// <= half_angle_deg. `axis` is a unit vector from the apex into the cone.
struct RoiCone {
  cv::Vec3d apex{0, 0, 0};
  cv::Vec3d axis{0, 0, -1};
  double half_angle_deg = 30.0;
  double length_m = 0.3;
  RoiApply apply = RoiApply::kBoth;   ///< where this volume acts (see Roi)
  RoiFrame frame = RoiFrame::kWorld;  ///< apex and axis are in this frame
};

/// A box, axis-aligned in its frame (the world's, or the container's).
struct RoiBox {
  cv::Vec3d min{0, 0, 0};
  cv::Vec3d max{0, 0, 0};
  RoiApply apply = RoiApply::kBoth;  ///< where this volume acts (see Roi); exclusions too
  RoiFrame frame = RoiFrame::kWorld;
};

/// The ROI: the union of cones and boxes minus the exclusion boxes.
/// Each volume carries its own `apply`, because the paper's robot experiment (§VI) uses an
/// upright cone on the image planes and a second cone, along the pouring direction, on the 3D
/// points. So: the image-plane mask is the union of the volumes whose apply is kBoth or kImage
/// minus the exclusions whose apply is kBoth or kImage; the 3D filter likewise with kPoints.
/// Where no volume acts (e.g. no cones/boxes with image apply), that stage keeps everything
/// (minus its exclusions). `apply` below is the request-level default that parsers copy into
/// volumes that do not name their own.
struct Roi {
  std::vector<RoiCone> cones;
  std::vector<RoiBox> boxes;
  std::vector<RoiBox> exclusions;
  RoiApply apply = RoiApply::kBoth;
  uint64_t version = 0;  ///< bumped by whoever sets it; echoed in results
  /// Where the volumes given in RoiFrame::kContainer are: the stereo stage sets it for each
  /// frame from the container's pose stream (identity, i.e. the world, until a pose arrives).
  /// Not part of a request.
  cv::Matx44d T_world_container = cv::Matx44d::eye();

  bool empty() const { return cones.empty() && boxes.empty() && exclusions.empty(); }
  /// The transform from a volume's frame to the world.
  const cv::Matx44d& frame_to_world(RoiFrame f) const {
    static const cv::Matx44d kIdentity = cv::Matx44d::eye();
    return f == RoiFrame::kContainer ? T_world_container : kIdentity;
  }
};

/// The cone with apex and axis moved by T (its frame to the world).
RoiCone roi_cone_to_world(const RoiCone& c, const cv::Matx44d& T);

/// The cone a planner sends from the spout along the stream: the ROI's only cone that acts on
/// both the images and the points, in the world (the spout lies on its axis, at or below its
/// apex). False when there is none or more than one.
bool roi_spout_cone(const Roi& roi, RoiCone& cone_world);

/// True when a volume whose apply is `volume` acts at `stage` (kImage: the image-plane mask,
/// kPoints: the 3D filter, kBoth: any stage, i.e. every volume).
inline bool roi_acts_on(RoiApply volume, RoiApply stage) {
  return stage == RoiApply::kBoth || volume == RoiApply::kBoth || volume == stage;
}

/// True when p_world lies in the union of the cones and boxes acting at `stage` (everything
/// when there are none) and in none of the exclusions acting at `stage`. Boundaries count as
/// inside; cone axes are normalised here. The default stage is the 3D-point filter's.
bool roi_contains(const Roi& roi, const cv::Vec3d& p_world, RoiApply stage = RoiApply::kPoints);

/// The 3D ROI: removes, in place and keeping the order, the points that
/// roi_contains(roi, p, kPoints) rejects. Allocates nothing.
void roi_filter_points(const Roi& roi, std::vector<cv::Point3f>& pts);

/// "" when the ROI is usable, otherwise a message naming the first bad field, e.g.
/// "cones[1].half_angle_deg: must be in (0, 90)". Checks finiteness, a non-zero axis,
/// half angle in (0, 90) degrees, length_m > 0, box min <= max, the apply and frame values.
std::string roi_validate(const Roi& roi);

}  // namespace stereoflow
