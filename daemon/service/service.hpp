// stereoflowd's real-time loop: per camera a capture thread and a flow thread, one stereo thread
// that pairs, processes and publishes, and a control thread on the request socket.
//
//   capture L -> FrameQueue (drop oldest) -> flow L (CameraFlowStage) -> slot ring -+
//                                                                                   +-> stereo:
//   capture R -> FrameQueue (drop oldest) -> flow R (CameraFlowStage) -> slot ring -+ StereoPairer,
//        StereoFlowStage, PUB "flow" / "flow.summary" / "status"      control: ROUTER ->
//        ControlHandler
//
// Nothing downstream can block capture: the frame queues drop the oldest frame, the flow rings
// drop a new flow image when the stereo thread holds every slot, and PUB drops per subscriber
// at its high-water mark (subscribers see gaps in Header.sequence).
#pragma once

#include <array>
#include <atomic>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "daemon/capture/frame_source.hpp"
#include "daemon/service/daemon_config.hpp"
#include "daemon/service/service_state.hpp"

namespace stereoflow {

class SystemdNotifier;

/// The rig calibration the configuration implies: cameras.calibration when set, else the
/// replay's SEQ/calib.yaml, else the synthetic scene's true calibration (taken from a
/// synthetic source when one is given, else from a scene built for it). Throws InputError.
StereoCalibration rig_calibration(const DaemonConfig& config, const FrameSource* left = nullptr,
                                  const FrameSource* right = nullptr);

class Service {
 public:
  /// Opens the sources and binds the sockets; throws InputError / zmq::error_t on failure.
  /// `notifier` may be null (no systemd).
  Service(const DaemonConfig& config, SystemdNotifier* notifier);
  /// The same with the two cameras' sources given ([0] left, [1] right) instead of made from
  /// config.cameras, which still says what they are (kinds, sizes, the calibration).
  Service(const DaemonConfig& config, SystemdNotifier* notifier,
          std::array<std::unique_ptr<FrameSource>, 2> sources);
  ~Service();
  Service(const Service&) = delete;
  Service& operator=(const Service&) = delete;

  /// Starts the threads.
  void start();
  /// Stops every thread and joins them (an active recording is finished, bounded in time).
  void stop();
  /// Applies the tunables, log level and ROI of a freshly loaded configuration (SIGHUP).
  /// Settings that need a restart are reported in the log and otherwise ignored.
  void reload(const DaemonConfig& fresh);

  ServiceState& state() { return *state_; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::unique_ptr<ServiceState> state_;
};

}  // namespace stereoflow
