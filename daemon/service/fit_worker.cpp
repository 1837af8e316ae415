#include "daemon/service/fit_worker.hpp"

namespace stereoflow {

FitWorker::FitWorker(zmq::context_t& ctx, const std::string& endpoint, ControlHandler& handler, ThreadGuard& guard)
    : handler_(handler), replies_(ctx, zmq::socket_type::pair), out_(ctx, zmq::socket_type::pair) {
  replies_.set(zmq::sockopt::linger, 0);
  out_.set(zmq::sockopt::linger, 0);
  replies_.bind(endpoint);
  out_.connect(endpoint);
  thread_ = std::thread([this, &guard] { guard.run("fit", [this] { run(); }); });
}

FitWorker::~FitWorker() { stop(); }

bool FitWorker::submit(std::vector<std::string> route, v1::Request request) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (busy_ || stopping_) return false;
    busy_ = has_job_ = true;
    route_ = std::move(route);
    request_ = std::move(request);
  }
  cv_.notify_one();
  return true;
}

void FitWorker::stop() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stopping_ = true;
  }
  cv_.notify_one();
  if (thread_.joinable()) thread_.join();
}

void FitWorker::run() {
  v1::Reply reply;
  std::string bytes;
  for (;;) {
    std::vector<std::string> route;
    v1::Request request;
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait(lock, [&] { return has_job_ || stopping_; });
      if (!has_job_) return;
      has_job_ = false;
      route.swap(route_);
      request.Swap(&request_);
    }
    handler_.handle(request, reply);
    reply.SerializeToString(&bytes);
    {
      std::lock_guard<std::mutex> lock(mu_);
      busy_ = false;  // the next fit may come as soon as this reply can reach its peer
    }
    for (const std::string& r : route) out_.send(zmq::buffer(r), zmq::send_flags::sndmore);
    out_.send(zmq::buffer(bytes), zmq::send_flags::none);
  }
}

}  // namespace stereoflow
