// Runs slow requests off the control thread, one at a time in arrival order: FitOpening waits
// for the next pair and then searches for hundreds of milliseconds, GetSnapshot waits for the
// next pair (up to service.snapshot_timeout_s when none comes); meanwhile the control thread
// keeps answering. The reply goes back to the control thread over an inproc socket (ZeroMQ
// sockets are single-threaded), with the ROUTER identity frames of the peer that asked.
#pragma once

#include <condition_variable>
#include <deque>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <zmq.hpp>

#include "daemon/service/control_handler.hpp"
#include "daemon/service/thread_guard.hpp"

namespace stereoflow {

class FitWorker {
 public:
  /// Binds the reply socket (`endpoint`, inproc://...) and starts the thread (its top is
  /// guarded by `guard` under `name`); it holds up to `capacity` requests (running or queued).
  FitWorker(zmq::context_t& ctx, const std::string& endpoint, ControlHandler& handler,
            ThreadGuard& guard, const std::string& name = "fit", size_t capacity = 1);
  ~FitWorker();
  FitWorker(const FitWorker&) = delete;
  FitWorker& operator=(const FitWorker&) = delete;

  /// Takes `request` for the peer whose identity frames are `route`; false (nothing taken)
  /// while it holds `capacity` requests.
  bool submit(std::vector<std::string> route, v1::Request request);
  /// Readable when a reply is done: [route..., serialized Reply]. Control thread only.
  zmq::socket_t& replies() { return replies_; }
  /// Finishes the request in progress (its reply is still sent) and joins the thread.
  void stop();

 private:
  void run();

  ControlHandler& handler_;
  zmq::socket_t replies_;  // control thread
  zmq::socket_t out_;      // worker thread
  struct Job {
    std::vector<std::string> route;
    v1::Request request;
  };
  std::mutex mu_;
  std::condition_variable cv_;
  const size_t capacity_;
  size_t held_ = 0;  // queued + running
  bool stopping_ = false;
  std::deque<Job> jobs_;
  std::thread thread_;
};

}  // namespace stereoflow
