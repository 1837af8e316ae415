// SEQ/control.yaml: the planner's requests (ROI, camera pose) in time order, as DESIGN.md
// specifies. The offline runner applies them at their times; the daemon's recorder writes
// what it received, so a replay sees what the live run saw.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <yaml-cpp/yaml.h>

#include "daemon/core/roi.hpp"

namespace stereoflow {

/// One time-stamped request.
struct ControlEntry {
  enum class Kind { kSetRoi, kClearRoi, kSetCameraPose };
  int64_t t_ns = 0;
  Kind kind = Kind::kClearRoi;
  Roi roi;                                        ///< kSetRoi
  cv::Matx44d T_world_camera = cv::Matx44d::eye();  ///< kSetCameraPose
};

/// Parses an ROI map {cones, boxes, exclusions, apply}. Each cone/box may carry its own
/// `apply` (stereoflow's extension of the DESIGN.md format); without one it takes the map's.
/// Geometry is validated (finite numbers, unit-normalisable axis, 0 < half angle < 90,
/// length > 0, min <= max); errors name file, line and key path.
Roi parse_roi(const YAML::Node& node, const std::string& file, const std::string& path);

/// Emits an ROI in the same format (every volume with its own apply).
void emit_roi(YAML::Emitter& out, const Roi& roi);

/// Parses "both" | "image" | "points".
RoiApply parse_roi_apply(const YAML::Node& node, const std::string& file, const std::string& path);
const char* roi_apply_name(RoiApply a);

/// Loads control.yaml: a sequence of entries, each with t_ns and exactly one of set_roi,
/// clear_roi, set_camera_pose; t_ns must not decrease. Throws InputError.
std::vector<ControlEntry> load_control_script(const std::filesystem::path& path);

/// Writes entries in the same format.
void save_control_script(const std::filesystem::path& path, const std::vector<ControlEntry>& entries);

/// Applies entries in time order as the daemon would receive them: `apply_due` hands every
/// entry with t_ns <= t to `fn`, once, in order.
class ControlScriptPlayer {
 public:
  explicit ControlScriptPlayer(std::vector<ControlEntry> entries) : entries_(std::move(entries)) {}
  template <typename Fn>
  void apply_due(int64_t t_ns, Fn&& fn) {
    while (next_ < entries_.size() && entries_[next_].t_ns <= t_ns) fn(entries_[next_++]);
  }
  size_t size() const { return entries_.size(); }

 private:
  std::vector<ControlEntry> entries_;
  size_t next_ = 0;
};

}  // namespace stereoflow
