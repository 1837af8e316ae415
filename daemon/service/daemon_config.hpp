// stereoflowd's configuration file (config/stereoflowd.yaml): cameras, api and service sections
// parsed here, the pipeline sections (pipeline, roi, summary) by daemon/io/pipeline_config.hpp.
// Every error names the file, line and key path; all errors of a file are collected so that
// `stereoflowd --check-config` reports them at once.
#pragma once

#include <stdexcept>
#include <string>
#include <vector>

#include "daemon/capture/capture_log.hpp"
#include "daemon/capture/source_config.hpp"
#include "daemon/core/pouring_pipeline.hpp"
#include "daemon/core/roi.hpp"
#include "daemon/io/depth_flow_config.hpp"

namespace stereoflow {

/// The two cameras.
struct CamerasConfig {
  SourceConfig left, right;
  /// calib.yaml (docs/formats.md). Empty: the source's own (the synthetic scene's true
  /// calibration, SEQ/calib.yaml of a replay); required for v4l2 cameras.
  std::string calibration;
};

/// Where the daemon listens.
struct ApiConfig {
  std::string pub_endpoint = "tcp://127.0.0.1:5555";      ///< PUB: flow, flow.summary, status
  std::string control_endpoint = "tcp://127.0.0.1:5556";  ///< ROUTER: control requests
  /// Messages queued per subscriber before ZeroMQ drops for that subscriber (ZMQ_SNDHWM):
  /// ~2.5 s of the pouring pipeline's 120 messages/s at 60 pairs/s (a FlowFrame with points is
  /// ~10-100 kB, so a stalled subscriber holds at most a few tens of MB).
  int pub_hwm = 300;
  /// Publish the points blob on "flow" (false: FlowFrames carry the summary only).
  bool publish_points = true;
  /// `api.security`: CURVE on both sockets (docs/service.md) with the server's secret key file
  /// and a directory of authorised client public keys (*.pub); both set or both empty. Without
  /// them both endpoints must be local (ipc://, loopback tcp://).
  struct Security {
    std::string server_secret_key_file, authorized_keys_dir;
    bool enabled() const { return !server_secret_key_file.empty(); }
  } security;
};

/// The optional Foxglove WebSocket server (daemon/service/foxglove_server.hpp).
struct FoxgloveConfig {
  bool enabled = false;               ///< `foxglove.enabled`
  std::string address = "127.0.0.1";  ///< `foxglove.address`: the interface (an IP address)
  int port = 8765;                    ///< `foxglove.port` (0: any free port, logged)
  int client_buffer_kib = 4096;       ///< `foxglove.client_buffer_kib`: per-client send buffer
  int max_clients = 8;                ///< `foxglove.max_clients`
  double image_rate_hz = 5;    ///< `foxglove.image_rate_hz`: camera images per second (0: none)
  bool image_overlay = false;  ///< `foxglove.image_overlay`: the flow mask in red on the images
  int jpeg_quality = 80;       ///< `foxglove.jpeg_quality`: 1-100
};

/// Which pipelines the daemon runs on the camera pairs.
enum class PipelineMode {
  kPouring,    ///< paper 000: topics flow, flow.summary (the default)
  kDepthFlow,  ///< paper 001: topics depth_flow, objects, avoidance
  kBoth,       ///< both, the depth-flow stage on its own thread
};
const char* pipeline_mode_name(PipelineMode m);
inline bool runs_pouring(PipelineMode m) { return m != PipelineMode::kDepthFlow; }
inline bool runs_depth_flow(PipelineMode m) { return m != PipelineMode::kPouring; }

/// The loop's own settings.
struct ServiceParams {
  /// `service.pipeline`: pouring | depth_flow | both. With depth_flow alone, synthetic cameras
  /// whose scenario is not given show the walking-people scene.
  PipelineMode pipeline = PipelineMode::kPouring;
  std::string camera_id = "stereoflow";  ///< echoed in Header.camera_id
  int queue_depth = 4;                   ///< capture -> flow queue per camera, frames (drop-oldest)
  double status_period_s = 1.0;          ///< "status" topic period, s (live)
  std::string recordings_dir = "/var/lib/stereoflow/recordings";  ///< StartRecording root
  int recorder_queue = 240;              ///< pairs buffered for the recorder's writer thread
  std::string recording_format = "png";  ///< "png" (lossless: replays match) or "jpg"
  /// A recording stops by itself after this wall time, s (0: no limit; StartRecording may tighten).
  double recording_max_seconds = 3600;
  /// ... after writing this many bytes of images and frames.csv (0: no limit).
  double recording_max_bytes = 0;
  /// StartRecording is refused, and a recording stops, below this free space on the
  /// recordings' file system, bytes (0: no check).
  double recording_min_free_bytes = 1073741824.0;
  double pair_wait_ms = 250;  ///< a left frame waits this long (source time) for its right
  LogLevel log_level = LogLevel::kInfo;
  double snapshot_timeout_s = 1.0;  ///< GetSnapshot waits this long for the next pair
};

/// The whole file.
struct DaemonConfig {
  std::string file;  ///< where it came from ("" for defaults)
  std::string text;  ///< the YAML text it was parsed from (a recording's SEQ/config.yaml)
  CamerasConfig cameras;
  ApiConfig api;
  FoxgloveConfig foxglove;
  ServiceParams service;
  PouringParams pipeline;  ///< pipeline + summary sections (stereo_decimation is live)
  Roi roi;                 ///< initial ROI (roi section); empty = everything
  DepthFlowConfig
      depth_flow;  ///< depth_flow section (used with service.pipeline depth_flow | both)
};

/// All errors of one configuration file, each "file:line: key.path: message".
class ConfigError : public std::runtime_error {
 public:
  explicit ConfigError(std::vector<std::string> errors);
  const std::vector<std::string>& errors() const { return errors_; }

 private:
  std::vector<std::string> errors_;
};

/// Parses YAML text. `file` is used in messages. Checks values, ranges, unknown keys (with a
/// "did you mean"), and what the source kinds need (a device for v4l2, an existing sequence
/// directory for replay, a known scenario for synthetic). Throws ConfigError.
DaemonConfig parse_daemon_config(const std::string& yaml_text, const std::string& file);
/// Reads and parses a file. Throws ConfigError (also when unreadable).
DaemonConfig load_daemon_config(const std::string& path);

/// The effective configuration as YAML (every key of the sections parsed here, defaults
/// filled in), for GetConfig.
std::string daemon_config_yaml(const DaemonConfig& c);

}  // namespace stereoflow
