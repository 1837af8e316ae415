// Decodes, validates and carries out control requests (proto/stereoflow/v1/control.proto).
// Every input, including bytes that are not a Request, gets a Reply; a rejected request
// changes nothing. Transport-free so that tests and the fuzzer drive exactly what the daemon
// runs.
#pragma once

#include <cstddef>
#include <string>

#include "daemon/service/service_state.hpp"
#include "stereoflow/v1/control.pb.h"

namespace stereoflow {

class ControlHandler {
 public:
  /// Requests larger than this are refused undecoded (the socket also caps messages). The
  /// largest valid request, a StreamOdometry of 1024 poses, is ~150 kB.
  static constexpr size_t kMaxRequestBytes = 256 << 10;

  explicit ControlHandler(ServiceState& state) : state_(state) {}

  /// Handles the bytes of one request; `reply` receives the serialized Reply.
  void handle(const void* data, size_t size, std::string& reply);
  /// Handles a decoded request.
  void handle(const v1::Request& request, v1::Reply& reply);

 private:
  void dispatch(const v1::Request& request, v1::Reply& reply);
  void set_params(const v1::SetParams& m, v1::Reply& reply);
  void start_recording(const v1::StartRecording& m, v1::Reply& reply);
  void get_config(v1::Reply& reply);
  void fit_opening(const v1::FitOpening& m, v1::Reply& reply);  // the opening fit
  void latest_flow(const v1::GetLatestFlow& m, v1::Reply& reply);
  void set_roi(const v1::SetRoi& m, v1::Reply& reply);
  void set_camera_pose(const v1::SetCameraPose& m, v1::Reply& reply);
  void set_container_pose(const v1::SetContainerPose& m, v1::Reply& reply);
  void stop_recording(v1::Reply& reply);
  void get_snapshot(v1::Reply& reply);
  void stream_odometry(const v1::StreamOdometry& m, v1::Reply& reply);
  void latest_depth_flow(const v1::GetLatestDepthFlow& m, v1::Reply& reply);

  ServiceState& state_;
};

/// The recording directory a StartRecording.dir names: relative to `root` ("" = a new
/// time-stamped name), never outside it (no "..", absolute paths only inside root). Throws
/// RequestError.
std::string recording_dir_for(const std::string& requested, const std::string& root);

}  // namespace stereoflow
