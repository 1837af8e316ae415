// What the control thread and the processing threads share: the ROI, the camera pose history,
// the live parameters, pause, the recorder, the latest result and status, and the snapshot
// hand-over. Every member is safe to use from any thread.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/opening_fit.hpp"
#include "daemon/core/pose_track.hpp"
#include "daemon/core/rectification.hpp"
#include "daemon/core/roi.hpp"
#include "daemon/core/source_container.hpp"
#include "daemon/io/tunables.hpp"
#include "daemon/service/daemon_config.hpp"
#include "daemon/service/depth_flow_convert.hpp"
#include "daemon/service/recorder.hpp"
#include "daemon/service/thread_guard.hpp"
#include "stereoflow/v1/control.pb.h"
#include "stereoflow/v1/status.pb.h"

namespace stereoflow {

class ServiceState {
 public:
  /// `rectifier` describes the rig (calibration, rectified projections); its calibration's
  /// T_world_camera is the pose until SetCameraPose says otherwise.
  ServiceState(const DaemonConfig& config, std::shared_ptr<const Rectifier> rectifier);

  const DaemonConfig& config() const { return config_; }
  const Rectifier& rectifier() const { return *rect_; }
  std::shared_ptr<const Rectifier> rectifier_ptr() const { return rect_; }
  int64_t start_ns() const { return start_ns_; }

  // --- ROI: a new version applies from the next frame processed -----------------------
  /// Stores the ROI with a new version; returns the version.
  uint64_t set_roi(Roi roi);
  /// Back to the configuration's ROI (the roi section; everything when it has none).
  uint64_t clear_roi();
  /// Replaces the configuration's ROI (SIGHUP reload).
  void set_base_roi(const Roi& roi);
  uint64_t roi_version() const { return roi_version_.load(std::memory_order_acquire); }
  /// Copies the ROI into `out` when its version differs from `have`.
  bool roi_if_changed(uint64_t have, Roi& out) const;
  Roi roi() const;

  // --- camera pose ---------------------------------------------------------------------
  /// Adds a pose sample; t_ns 0 means "now" (the newest capture time). Returns samples held.
  size_t add_pose(int64_t t_ns, const cv::Matx44d& T_world_camera);
  cv::Matx44d pose_at(int64_t t_ns) const;
  /// True once any SetCameraPose arrived.
  bool pose_streamed() const { return pose_streamed_.load(); }
  /// The loop reports the newest capture time it saw (for "now").
  void note_capture_time(int64_t t_ns);

  // --- source container and its pose stream (interpolated as the camera pose) -----------
  /// Replaces the container (null: none); returns the new version.
  uint64_t set_source_container(std::shared_ptr<const SourceContainerModel> c);
  uint64_t container_version() const { return container_version_.load(std::memory_order_acquire); }
  /// The container in force (null: none) and its version, when that differs from `have`.
  bool source_container_if_changed(uint64_t have, std::shared_ptr<const SourceContainerModel>& out,
                                   uint64_t& version) const;
  /// As add_pose, for T_world_container.
  size_t add_container_pose(int64_t t_ns, const cv::Matx44d& T_world_container);
  cv::Matx44d container_pose_at(int64_t t_ns) const;
  bool container_pose_streamed() const { return container_pose_streamed_.load(); }

  // --- live parameters -----------------------------------------------------------------
  LiveParams params() const;
  uint64_t params_version() const { return params_version_.load(std::memory_order_acquire); }
  /// Replaces them (already validated) and bumps the version.
  void set_params(const LiveParams& p);

  /// The configuration file's text last applied (at start, or by a SIGHUP reload): what a
  /// recording writes as SEQ/config.yaml, so that its replay runs with the same parameters.
  std::string config_text() const;
  void set_config_text(const std::string& text);

  // --- pause ---------------------------------------------------------------------------
  std::atomic<bool> paused{false};

  // --- recording -----------------------------------------------------------------------
  Recorder& recorder() { return recorder_; }

  // --- results -------------------------------------------------------------------------
  /// The serialized FlowFrame of the last update published.
  void set_latest_flow(const std::string& bytes);
  bool latest_flow(std::string& bytes) const;
  /// The last status assembled by the loop (serialized Status).
  void set_status(const std::string& bytes);
  /// The last status, or one with the fields this object knows when none was assembled yet;
  /// the counters are the current ones (those this object holds, and those `fill` writes).
  void status(v1::Status& out) const;
  /// Writes the running service's current counters (cameras' frames and drops, pairs, updates)
  /// into a status; called by status() on the caller's thread. Set before the service starts.
  void set_live_counters(std::function<void(v1::Status&)> fill) {
    live_counters_ = std::move(fill);
  }

  // --- snapshot: the control thread asks, the stereo thread fills ------------------------
  /// Waits up to `timeout_s` for the next processed pair's snapshot. False on timeout.
  bool request_snapshot(v1::SnapshotReply& out, double timeout_s);
  bool snapshot_wanted() const { return snapshot_wanted_.load(std::memory_order_acquire); }
  void deliver_snapshot(v1::SnapshotReply&& s);

  // --- opening fit: the control thread sets, the stereo thread reads -----------
  /// A fitted receiving-container opening (FitOpening).
  struct Opening {
    OpeningShape shape;
    OpeningFit fit;
  };
  void set_opening(std::shared_ptr<const Opening> opening);
  /// The opening in force, or null.
  std::shared_ptr<const Opening> opening() const;

  // --- depth flow: odometry in (control thread -> depth-flow thread), latest results out ---
  /// Most samples waiting for the depth-flow thread; beyond it the oldest are dropped.
  static constexpr size_t kMaxPendingOdometry = 4096;
  /// Time of the newest odometry sample accepted (0: none yet).
  int64_t odometry_last_t_ns() const;
  /// Queues validated samples (in time order, after odometry_last_t_ns); returns the total
  /// accepted since start.
  uint64_t add_odometry(const std::vector<OdometryInput>& samples);
  /// Moves the queued samples into `out` (cleared first, its capacity reused).
  void take_odometry(std::vector<OdometryInput>& out);
  uint64_t odometry_total() const;
  /// The serialized depth_flow (with its grid), objects and avoidance messages of the last
  /// depth-flow update.
  void set_latest_depth_flow(const std::string& depth_flow, const std::string& objects,
                             const std::string& avoidance);
  bool latest_depth_flow(std::string& depth_flow, std::string& objects,
                         std::string& avoidance) const;

  // --- counters ------------------------------------------------------------------------
  std::atomic<uint64_t> control_requests{0};
  std::atomic<uint64_t> control_errors{0};

  // --- faults survived (Status.failed_threads, Status.reload_error) ----------------------
  ThreadGuard& threads() { return threads_; }
  /// Why the last SIGHUP reload was refused; "" once one is applied.
  void set_reload_error(const std::string& why);
  /// Sets those two fields of `out`.
  void fill_faults(v1::Status& out) const;
  /// Sets the recording fields of `out` (recording, recording_dir, _bytes, _error, _stopped).
  void fill_recording(v1::Status& out) const;

 private:
  DaemonConfig config_;
  std::shared_ptr<const Rectifier> rect_;
  int64_t start_ns_;

  mutable std::mutex roi_mu_;
  Roi roi_;
  Roi base_roi_;
  std::atomic<uint64_t> roi_version_{0};

  mutable std::mutex pose_mu_;
  PoseTrack poses_;
  std::atomic<bool> pose_streamed_{false};
  std::atomic<int64_t> newest_capture_ns_{0};
  int64_t resolve_now(int64_t t_ns) const;  // t_ns 0 = the newest capture time

  mutable std::mutex container_mu_;
  std::shared_ptr<const SourceContainerModel> container_;
  std::atomic<uint64_t> container_version_{0};
  PoseTrack container_poses_;
  std::atomic<bool> container_pose_streamed_{false};

  mutable std::mutex params_mu_;
  std::string config_text_;  // params_mu_
  LiveParams params_;
  std::atomic<uint64_t> params_version_{1};
  std::string reload_error_;  // params_mu_
  ThreadGuard threads_;

  Recorder recorder_;

  mutable std::mutex latest_mu_;
  std::string latest_flow_;
  std::string status_;
  std::function<void(v1::Status&)> live_counters_;

  mutable std::mutex odom_mu_;
  std::vector<OdometryInput> odom_ring_;  // kMaxPendingOdometry, from the first sample on
  size_t odom_head_ = 0, odom_size_ = 0;
  int64_t odom_last_t_ns_ = 0;
  uint64_t odom_total_ = 0;

  mutable std::mutex latest_df_mu_;
  std::string latest_df_, latest_objects_, latest_avoidance_;

  mutable std::mutex opening_mu_;
  std::shared_ptr<const Opening> opening_;

  std::mutex snap_mu_;
  std::condition_variable snap_cv_;
  std::atomic<bool> snapshot_wanted_{false};
  uint64_t snap_generation_ = 0;
  v1::SnapshotReply snapshot_;
};

}  // namespace stereoflow
