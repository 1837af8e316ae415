// SEQ/control.yaml: the planner's requests (ROI, camera pose) in time order, and
// stereoflow's extensions (runtime parameters, a flow stage's restart, each
// optionally for one stage; docs/formats.md). The offline runner applies them at their times;
// the daemon's recorder writes what took effect, so a replay sees what the live run saw.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include <yaml-cpp/yaml.h>
#include <opencv2/core.hpp>

#include "daemon/core/roi.hpp"
#include "daemon/core/source_container.hpp"

namespace stereoflow {

/// One time-stamped request.
struct ControlEntry {
  /// kSetParams: runtime parameters by tunable name (daemon/io/tunables.hpp), as SetParams;
  /// kRestartFlow: a flow stage forgets its history (the daemon's flow stages do after a pause).
  /// kSetSourceContainer / kClearSourceContainer / kSetContainerPose: the stereo stage's source
  /// container and a sample of its pose track (as SetSourceContainer etc.).
  enum class Kind {
    kSetRoi,
    kClearRoi,
    kSetCameraPose,
    kSetParams,
    kRestartFlow,
    kSetSourceContainer,
    kClearSourceContainer,
    kSetContainerPose
  };
  /// Which stage an entry is for (the `stage` key; kSetParams, kRestartFlow and
  /// kSetCameraPose). kAll: each stage from its own first frame at or after t_ns (the stereo
  /// stage: the first left frame); kLeft / kRight: that camera's flow stage (for a pose: its
  /// falling direction only); kStereo: the stereo stage (for a pose: a sample of the pose
  /// track, the world transform and ROI projection, only). A daemon recording names the
  /// stage: each took a change at its own frame.
  enum class Stage { kAll, kLeft, kRight, kStereo };
  int64_t t_ns = 0;
  Kind kind = Kind::kClearRoi;
  Stage stage = Stage::kAll;
  Roi roi;                                             ///< kSetRoi
  cv::Matx44d T_world_camera = cv::Matx44d::eye();     ///< kSetCameraPose
  std::vector<std::pair<std::string, double>> params;  ///< kSetParams: (name, value)
  SourceContainerModel container;                      ///< kSetSourceContainer
  cv::Matx44d T_world_container = cv::Matx44d::eye();  ///< kSetContainerPose

  /// Whether this entry is a sample of the pose track: a kSetCameraPose for stage kAll or
  /// kStereo (the stereo stage's world transform and ROI projection, and the poses the
  /// evaluator scores against). A pose for kLeft / kRight is that flow stage's falling
  /// direction only. The one rule the runner and the evaluator both split poses by.
  bool is_pose_track_sample() const {
    return kind == Kind::kSetCameraPose && (stage == Stage::kAll || stage == Stage::kStereo);
  }
};

const char* control_stage_name(ControlEntry::Stage s);

/// Parses an ROI map {cones, boxes, exclusions, apply}. Each cone/box may carry its own
/// `apply` (without one it takes the map's) and `frame` (world or container, default world).
/// Geometry is validated (finite numbers, unit-normalisable axis, 0 < half angle < 90,
/// length > 0, min <= max); errors name file, line and key path.
Roi parse_roi(const YAML::Node& node, const std::string& file, const std::string& path);

/// Emits an ROI in the same format (every volume with its own apply).
void emit_roi(YAML::Emitter& out, const Roi& roi);

/// Parses "both" | "image" | "points".
RoiApply parse_roi_apply(const YAML::Node& node, const std::string& file, const std::string& path);
const char* roi_apply_name(RoiApply a);

/// Loads control.yaml: a sequence of entries, each with t_ns and exactly one of set_roi,
/// clear_roi, set_camera_pose, set_params, restart_flow (the last two optionally with a
/// `stage`), set_source_container, clear_source_container, set_container_pose; t_ns must not
/// decrease. set_params names must be live tunables and their values
/// in range. Throws InputError.
std::vector<ControlEntry> load_control_script(const std::filesystem::path& path);

/// Writes entries in the same format.
void save_control_script(const std::filesystem::path& path,
                         const std::vector<ControlEntry>& entries);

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
