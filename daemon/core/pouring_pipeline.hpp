// The pouring pipeline (paper 000) as two stages that the daemon runs on separate threads and
// the offline runner runs in one: a per-camera flow stage and a stereo stage on pairs.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/flow_image.hpp"
#include "daemon/core/flow_mask.hpp"
#include "daemon/core/flow_stereo.hpp"
#include "daemon/core/flow_summary.hpp"
#include "daemon/core/pose_track.hpp"
#include "daemon/core/rectification.hpp"
#include "daemon/core/roi.hpp"
#include "daemon/core/roi_mask.hpp"
#include "daemon/core/source_container.hpp"
#include "daemon/core/stereo_match.hpp"
#include "daemon/core/stereo_pairer.hpp"
#include "daemon/core/stream_model.hpp"
#include "daemon/core/stream_speed.hpp"
#include "daemon/core/triangulation.hpp"

namespace stereoflow {

/// Every parameter of the pouring pipeline, grouped by stage.
struct PouringParams {
  Rectifier::Params rectify;
  FlowMask::Params mask;
  FlowStereo::Params stereo;
  FlowSummarizer::Params summary;
  StreamModel::Params stream;
  StereoPairer::Params pairing;
  /// Daemon only: run the stereo stage on every n-th pair (1 = every pair). The paper ran it on
  /// every third detection; stereoflow is fast enough for every pair. The offline runner always
  /// processes every pair.
  int stereo_decimation = 1;

  /// The paper's chain as published (the values of docs/algorithms/flow_detection.md §2): the
  /// LK-only mask, one sample row per block, binary correlation, integer disparity. Defects of the
  /// original code (no disparity range, stale blocks, undivided W, intensity AND) stay fixed.
  static PouringParams paper();
};

/// One camera's half: rectify the raw gray frame, then detect flow. One instance per camera
/// thread; allocates nothing per frame after the first.
class CameraFlowStage {
 public:
  CameraFlowStage(std::shared_ptr<const Rectifier> rectifier, Side side, const FlowMask::Params& p);

  /// raw_gray: the camera's unrectified 8-bit frame. `out` is the caller's (a ring slot):
  /// its buffers are reused when it is passed again.
  void process(const cv::Mat& raw_gray, int64_t t_ns, int64_t sequence, FlowImage& out);
  /// The rectified frame of the last `process` (for snapshots and recordings); it shares the
  /// buffer of that call's `out.gray`.
  const cv::Mat& rectified() const { return rectified_; }
  void set_params(const FlowMask::Params& p) { mask_.set_params(p); }
  /// Tells the flow detector which image direction is "down" (world -z) for this camera at
  /// pose T_world_camera: liquid falls, rigid distractors need not.
  void set_camera_pose(const cv::Matx44d& T_world_camera);
  /// set_camera_pose(T_world_camera) when its "down" differs from the one in use by more than
  /// `min_change_deg` (a wrist camera's streamed pose: the direction follows it without being
  /// recomputed, or recorded, for every frame). Returns whether it did.
  bool follow_camera_pose(const cv::Matx44d& T_world_camera, double min_change_deg);
  /// The pose the falling direction was last set from.
  const cv::Matx44d& camera_pose() const { return pose_; }
  /// Forget the temporal history (after a camera reconnect or a replay loop).
  void reset() {
    mask_.reset();
    have_last_ = false;
  }
  /// The stage's temporal state, e.g. at a recording's start: the flow detector's
  /// (FlowMask::save_state), then for the right camera its previous rectified frame
  /// (FlowImage::prev_gray; docs/formats.md, SEQ/state/).
  void save_state(std::vector<uint8_t>& out) const;
  size_t state_bytes() const;
  /// Continues from a saved state (a recording's replay); a right state without the previous
  /// frame (an older recording) starts without one. Throws InputError.
  void load_state(const std::vector<uint8_t>& bytes, const std::string& what);
  Side side() const { return side_; }
  /// The flow detector (diagnostics).
  const FlowMask& mask() const { return mask_; }

 private:
  std::shared_ptr<const Rectifier> rect_;
  Side side_;
  FlowMask mask_;
  cv::Mat rectified_;
  // Right camera: its last rectified frame, handed to the next frame as FlowImage::prev_gray.
  cv::Mat last_gray_;
  int64_t last_t_ns_ = 0;
  bool have_last_ = false;
  cv::Matx44d pose_;
  cv::Vec3d down_;  // world -z in the rectified camera frame, unit
};

/// The result of one stereo update.
struct PouringResult {
  int64_t t_left_ns = 0, t_right_ns = 0;
  int64_t left_sequence = 0, right_sequence = 0;
  bool paired = false;              ///< false: no right frame close enough; no points
  StereoMatches matches;            ///< rectified-left pixels + disparity, before the 3D ROI
  std::vector<cv::Point3f> points;  ///< world frame, metres, after the 3D ROI
  FlowSummary summary;
  FlowDynamics dynamics;  ///< the stream model of these points
  uint64_t roi_version = 0;
  cv::Matx44d T_world_camera = cv::Matx44d::eye();
};

/// The stereo half: image-plane ROI (minus the source container's silhouette), flow stereo,
/// triangulation, 3D ROI (minus the container's volume), summary, stream model.
/// Allocates nothing per frame after warm-up.
class StereoFlowStage {
 public:
  StereoFlowStage(std::shared_ptr<const Rectifier> rectifier, const PouringParams& p);

  /// Replaces the ROI from the next `process` on.
  void set_roi(const Roi& roi);
  const Roi& roi() const { return roi_; }
  /// The source container to remove from the next `process` on (validated by the caller).
  void set_source_container(const SourceContainerModel& c) {
    container_.set(c);
    masks_valid_ = false;
  }
  void clear_source_container() {
    container_.clear();
    masks_valid_ = false;
  }
  const SourceContainerExclusion& source_container() const { return container_; }
  /// The container's pose for the next `process` (its exclusion and the ROI volumes given in
  /// the container frame); the world until set.
  void set_container_pose(const cv::Matx44d& T_world_container) {
    roi_.T_world_container = T_world_container;
  }
  /// Replaces the tunable parameters (flow stereo, summary, stream model).
  void set_params(const PouringParams& p);
  /// The plane the stream model predicts the landing on (the fitted opening's rim plane),
  /// instead of PouringParams::stream.landing_z_m.
  void set_landing_plane(const StreamPlane& p) { stream_model_.set_landing_plane(p); }
  void clear_landing_plane() { stream_model_.clear_landing_plane(); }

  void process(const FlowImage& left, const FlowImage& right, const cv::Matx44d& T_world_camera,
               PouringResult& out);
  /// An unpaired left frame: an empty result carrying its time and the ROI version.
  void process_unpaired(const FlowImage& left, const cv::Matx44d& T_world_camera,
                        PouringResult& out);

  /// The image-plane ROI masks of the last update (empty Mats when none is active).
  const cv::Mat& roi_mask(Side side) const { return roi_mask_[static_cast<int>(side)]; }
  const Rectifier& rectifier() const { return *rect_; }

 private:
  std::shared_ptr<const Rectifier> rect_;
  Roi roi_;
  bool image_roi_active_ = false;
  FlowStereo stereo_;
  Triangulator triangulator_;
  RoiMaskRenderer roi_renderer_;
  SourceContainerExclusion container_;
  FlowSummarizer summarizer_;
  StreamModel stream_model_;
  StreamSpeed stream_speed_;
  cv::Mat roi_mask_[2];
  // roi_mask_ holds the masks of this ROI and container at these poses (rendered again only
  // when one of them changes).
  bool masks_valid_ = false;
  cv::Matx44d masks_T_world_camera_, masks_T_world_container_;
  cv::Mat empty_;
};

/// The whole pipeline in one thread, for the offline runner and tests: frames of the two
/// cameras are fed in capture-time order, each camera's flow stage sees its own frames in
/// order, pairs are formed by StereoPairer exactly as the daemon forms them, and every decided
/// left frame yields one result.
class PouringPipeline {
 public:
  PouringPipeline(std::shared_ptr<const Rectifier> rectifier, const PouringParams& p);

  /// Feeds one frame. Results decided by it are handed to `sink(const PouringResult&)`.
  template <typename Sink>
  void push(Side side, const cv::Mat& raw_gray, int64_t t_ns, int64_t sequence, Sink&& sink) {
    push_frame(side, raw_gray, t_ns, sequence);
    while (next_result()) sink(static_cast<const PouringResult&>(result_));
  }
  /// No more frames: decides the remaining left frames.
  template <typename Sink>
  void finish(Sink&& sink) {
    pairer_.finish();
    while (next_result()) sink(static_cast<const PouringResult&>(result_));
  }

  void set_roi(const Roi& roi) { stereo_.set_roi(roi); }
  /// Called with the left frame's capture time just before the stereo stage processes a pair:
  /// the place to apply what is due "from the first left frame at or after t" (ROI, pose,
  /// stereo parameters), since a left frame is decided only after later frames arrived.
  void set_before_stereo(std::function<void(int64_t t_left_ns)> fn) {
    before_stereo_ = std::move(fn);
  }
  /// A time-stamped camera pose; frames use the pose interpolated at their capture time, and
  /// both flow stages take its falling direction now.
  void set_camera_pose(int64_t t_ns, const cv::Matx44d& T);
  /// Only the first part of set_camera_pose: a sample for the world transform and the ROI.
  void add_pose_sample(int64_t t_ns, const cv::Matx44d& T) { poses_.add(t_ns, T); }
  /// A time-stamped T_world_container; frames use it interpolated at their capture time, as
  /// the camera pose.
  void add_container_pose(int64_t t_ns, const cv::Matx44d& T) { container_poses_.add(t_ns, T); }
  StereoFlowStage& stereo() { return stereo_; }
  CameraFlowStage& camera(Side s) { return cameras_[static_cast<int>(s)]; }
  /// The pairer, e.g. to follow a recording's pairs (StereoPairer::follow).
  StereoPairer& pairer() { return pairer_; }
  const StereoFlowStage& stereo() const { return stereo_; }
  const CameraFlowStage& camera(Side s) const { return cameras_[static_cast<int>(s)]; }
  /// Flow image of a camera's most recent frame (for snapshots / debugging).
  const FlowImage& latest_flow(Side s) const;
  /// The flow images the last result was computed from (right: nullptr when unpaired). Valid
  /// inside the sink; for debugging views.
  const FlowImage* result_flow(Side s) const { return result_flow_[static_cast<int>(s)]; }

 private:
  // The pairer holds up to kCapacity frames of a camera (a stalled other camera): a smaller
  // ring would overwrite left frames it still holds, and they would come out as newer ones.
  static constexpr int kRing = static_cast<int>(StereoPairer::kCapacity) + 1;
  void push_frame(Side side, const cv::Mat& raw_gray, int64_t t_ns, int64_t sequence);
  bool next_result();

  std::shared_ptr<const Rectifier> rect_;
  PouringParams params_;
  CameraFlowStage cameras_[2];
  StereoFlowStage stereo_;
  StereoPairer pairer_;
  FlowImage ring_[2][kRing];
  int64_t count_[2] = {0, 0};
  int64_t pairs_ = 0;
  PouringResult result_;
  const FlowImage* result_flow_[2] = {nullptr, nullptr};
  PoseTrack poses_;
  PoseTrack container_poses_;
  std::function<void(int64_t)> before_stereo_;
};

}  // namespace stereoflow
