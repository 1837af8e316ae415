// The Foxglove WebSocket server (protocol foxglove.websocket.v1; docs/protocol.md, "Foxglove
// WebSocket"): an optional thread of the daemon that re-publishes its topics to Foxglove and
// other clients of that protocol, with their schemas (protobuf FileDescriptorSets). It reads
// the daemon's PUB socket through an inproc endpoint, and the scene in force (ROI, container,
// opening) from the ServiceState by version, so it can never slow the pipeline: a slow
// WebSocket client loses messages (counted) once its send buffer is full.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <thread>

#include <opencv2/core.hpp>
#include <zmq.hpp>

#include "daemon/service/daemon_config.hpp"
#include "daemon/service/service_state.hpp"

namespace stereoflow {

class FoxgloveServer {
 public:
  /// `feed`: an inproc endpoint that the daemon's PUB socket (of the same `ctx`) binds;
  /// `state` (outliving the server): where the scene in force is read.
  FoxgloveServer(zmq::context_t& ctx, std::string feed, FoxgloveConfig config,
                 const ServiceState& state);
  ~FoxgloveServer();  // stops
  FoxgloveServer(const FoxgloveServer&) = delete;
  FoxgloveServer& operator=(const FoxgloveServer&) = delete;

  /// Listens and starts the thread. Throws std::runtime_error when the address cannot be bound.
  void start();
  void stop();
  int port() const { return port_.load(); }  ///< the bound port (after start)

  /// The pipeline's hand-over of a pair for the camera channels (FoxgloveImages::offer): the
  /// rectified gray frames, their flow masks, capture times and T_world_camera. Never waits.
  bool offer_images(const cv::Mat& left, const cv::Mat& right, const cv::Mat& flow_left,
                    const cv::Mat& flow_right, int64_t t_left_ns, int64_t t_right_ns,
                    const cv::Matx44d& T_world_camera);

  struct Counters {
    uint64_t clients = 0;  ///< connected now
    uint64_t sent = 0;     ///< messages sent to clients
    uint64_t dropped = 0;  ///< messages not sent because a client's buffer was full
  };
  Counters counters() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::atomic<int> port_{0};
  std::thread thread_;
};

}  // namespace stereoflow
