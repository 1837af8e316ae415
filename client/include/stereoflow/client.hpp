// stereoflow::Client: a planner's connection to stereoflowd. Subscribes to the published
// topics (flow frames, summaries, status) and sends control requests (ROI, camera pose,
// tunables, pause, recording). ZeroMQ and protobuf stay behind the implementation, so this
// header needs only the standard library.
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "stereoflow/client_export.hpp"
#include "stereoflow/client_types.hpp"

namespace stereoflow::client {

/// Where the daemon is and how long to wait for it.
struct ClientOptions {
  std::string pub_endpoint = "tcp://127.0.0.1:5555";      ///< the daemon's PUB socket
  std::string control_endpoint = "tcp://127.0.0.1:5556";  ///< the daemon's control socket
  /// How long one attempt of a request waits for the reply.
  std::chrono::milliseconds request_timeout{1000};
  /// Extra attempts for requests that change nothing (status, latest, config, snapshot) after
  /// a timeout. Requests that change the daemon's state are sent once: a timeout is reported,
  /// because the daemon may have applied it.
  int read_retries = 1;
  /// Messages from the daemon larger than this are refused by ZeroMQ (ZMQ_MAXMSGSIZE: the
  /// connection is dropped and the request times out) rather than allocated. The largest the
  /// daemon sends is a snapshot: 4 images of W x H bytes plus the points (~1.5 MB at 640x480).
  int64_t max_message_bytes = 64 << 20;
  /// Extra wait of snapshot() on top of request_timeout: the daemon answers GetSnapshot only
  /// after the next processed pair (it waits up to its service.snapshot_timeout_s, 1 s default).
  std::chrono::milliseconds snapshot_wait{2000};
  /// How often the subscriber thread wakes up to notice unsubscribe(); bounds its latency.
  std::chrono::milliseconds subscriber_poll{50};
  /// CURVE, for a daemon with api.security (docs/service.md): the daemon's public key file
  /// (SERVER.pub) and this client's secret key file (CLIENT.secret, whose CLIENT.pub is in the
  /// daemon's authorized_keys_dir), as `stereoflowctl keygen` writes them. Both empty: no
  /// CURVE (a daemon on loopback or ipc://). A key file that cannot be read fails every call
  /// with kInvalidUsage; a daemon that refuses the key answers nothing (calls time out).
  std::string server_public_key_file;
  std::string client_secret_key_file;
};

/// Callbacks for subscribe(). A topic is subscribed to when its callback is set. All
/// callbacks run on the client's subscriber thread, one at a time, in arrival order; a slow
/// callback delays only this client (the daemon drops messages for it, never stalls).
struct Subscription {
  std::function<void(const FlowFrame&)> on_frame;         ///< topic "flow" (with points)
  std::function<void(const SummaryMessage&)> on_summary;  ///< topic "flow.summary"
  std::function<void(const Status&)> on_status;           ///< topic "status" (1 Hz)
  /// A published message that could not be decoded (optional).
  std::function<void(const Error&)> on_error;
  // Depth flow (service.pipeline depth_flow | both); after on_error so that designated
  // initializers written for the earlier members keep their order.
  std::function<void(const DepthFlowUpdate&)>
      on_depth_flow;                                      ///< topic "depth_flow" (with the grid)
  std::function<void(const ObjectsMessage&)> on_objects;  ///< topic "objects"
  std::function<void(const AvoidanceMessage&)> on_avoidance;  ///< topic "avoidance"
};

/// Counters of the subscriber thread.
struct SubscriberStats {
  uint64_t frames = 0, summaries = 0, statuses = 0;
  uint64_t depth_flows = 0, objects = 0, avoidances = 0;
  uint64_t decode_errors = 0;
  /// Updates missed, from gaps in header.sequence (per topic, summed).
  uint64_t sequence_gaps = 0;
};

/// A connection to one stereoflowd. Control calls are thread-safe (serialized internally);
/// each has a timeout and returns a Result carrying the daemon's error on failure. After a
/// timeout the request socket is recreated (the "lazy pirate" pattern), so a daemon restart is
/// survived; the subscriber reconnects by itself.
class STEREOFLOW_CLIENT_API Client {
 public:
  explicit Client(ClientOptions options = {});
  ~Client();
  Client(const Client&) = delete;
  Client& operator=(const Client&) = delete;

  const ClientOptions& options() const;

  /// Starts (or restarts with new callbacks) the subscriber thread. Fails only when the
  /// endpoint is unusable (e.g. malformed); a daemon that is not running yet is fine.
  Result<void> subscribe(Subscription subscription);
  /// Stops the subscriber thread; returns when no callback runs any more. Safe to call twice.
  void unsubscribe();
  /// Counters of the current or last subscription.
  SubscriberStats subscriber_stats() const;

  /// GetStatus.
  Result<Status> status();
  /// GetLatestFlow: the last published update, at once (a late joiner never waits for the next
  /// publish). nullopt until the daemon has published its first update.
  Result<std::optional<FlowFrame>> latest(bool include_points = true);
  /// GetSnapshot: rectified images, flow images, points, projections and the ROI of the next
  /// pair the daemon processes (the paper's Fig. 3 view). The daemon waits up to about a
  /// second for that pair, so this call waits options().snapshot_wait longer than
  /// request_timeout. Fails with kUnavailable when the daemon processed no pair in time.
  /// nullopt when the daemon had no pair to show (e.g. paused).
  Result<std::optional<Snapshot>> snapshot();

  /// FitOpening: fits the receiving container's opening to the next processed pair (waits
  /// like snapshot()). When fitted, every later flow summary carries the average flow
  /// position relative to it; when not, the previous opening stays and `reason` says why.
  Result<OpeningResult> fit_opening(const OpeningRequest& request);

  /// GetLatestDepthFlow: the last depth_flow, objects and avoidance messages at once (a late
  /// joiner never waits). nullopt until the first depth-flow update (or without that pipeline).
  Result<std::optional<LatestDepthFlow>> latest_depth_flow(bool include_grid = false);
  /// The tracked objects of the last depth-flow update (latest_depth_flow without the grid).
  Result<std::optional<ObjectsMessage>> latest_objects();
  /// StreamOdometry: odometry of the mobile base for the ego-motion, in time order (times must
  /// increase across calls). All or nothing; the error names the offending sample's field.
  Result<OdometryAck> send_odometry(const std::vector<OdometrySample>& samples);

  /// SetRoi: replaces the whole ROI from the next frame; returns the ROI version that frames
  /// processed with it carry in header.roi_version.
  Result<uint64_t> set_roi(const Roi& roi);
  /// ClearRoi: back to the daemon configuration's static ROI (everything is inside only when
  /// the configuration has none); returns the new ROI version.
  Result<uint64_t> clear_roi();
  /// SetCameraPose: X_world = T_world_camera * X_left at capture time t_ns (0 = now). Returns
  /// how many pose samples the daemon holds.
  Result<uint32_t> set_camera_pose(int64_t t_ns, const Transform4d& T_world_camera);
  /// SetSourceContainer / ClearSourceContainer: the container removed from the images and
  /// points from the next frame; returns the container version.
  Result<uint64_t> set_source_container(const SourceContainer& container);
  Result<uint64_t> clear_source_container();
  /// SetContainerPose: X_world = T_world_container * X_container at capture time t_ns (0 =
  /// now), interpolated per frame as the camera pose. Returns the container samples held.
  Result<uint32_t> set_container_pose(int64_t t_ns, const Transform4d& T_world_container);

  /// GetConfig: the effective configuration (YAML) and the runtime tunables with ranges.
  Result<Config> get_config();
  /// SetParams: all or nothing; the error names the first rejected parameter.
  Result<ParamsUpdate> set_params(const std::vector<std::pair<std::string, double>>& params);

  /// Pause/Resume processing; returns whether the daemon is paused afterwards.
  Result<bool> pause();
  Result<bool> resume();

  /// StartRecording into `dir` (relative: under the daemon's recordings dir; empty: a new
  /// time-stamped one); image_format "png" or "jpg". The recording stops by itself after
  /// `max_seconds` or `max_bytes` (0: the daemon's service.recording_max_* limits, which a
  /// request may only tighten). The daemon replies once the recording's buffers are allocated
  /// and its first files written, so this call waits up to 10 s longer than request_timeout.
  Result<RecordingState> start_recording(const std::string& dir = {},
                                         const std::string& image_format = "png",
                                         double max_seconds = 0, uint64_t max_bytes = 0);
  /// StopRecording: the totals of the recording. The daemon replies once what was queued is
  /// written (at most 60 s), so this call waits up to 60 s longer than request_timeout.
  Result<RecordingState> stop_recording();

  class Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace stereoflow::client

namespace stereoflow {
/// The planner-facing name: stereoflow::Client.
using Client = client::Client;
using ClientOptions = client::ClientOptions;
}  // namespace stereoflow
