#include "daemon/service/fit_worker.hpp"

namespace stereoflow {

FitWorker::FitWorker(zmq::context_t& ctx, const std::string& endpoint, ControlHandler& handler,
                     ThreadGuard& guard, const std::string& name, size_t capacity)
    : handler_(handler),
      replies_(ctx, zmq::socket_type::pair),
      out_(ctx, zmq::socket_type::pair),
      capacity_(capacity) {
  replies_.set(zmq::sockopt::linger, 0);
  out_.set(zmq::sockopt::linger, 0);
  replies_.bind(endpoint);
  out_.connect(endpoint);
  thread_ = std::thread([this, &guard, name] { guard.run(name, [this] { run(); }); });
}

FitWorker::~FitWorker() { stop(); }

bool FitWorker::submit(std::vector<std::string> route, v1::Request request) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (held_ >= capacity_ || stopping_) return false;
    ++held_;
    jobs_.push_back({std::move(route), std::move(request)});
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
    Job job;
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait(lock, [&] { return !jobs_.empty() || stopping_; });
      if (stopping_) return;  // the one in progress was finished; queued ones go unanswered
      job = std::move(jobs_.front());
      jobs_.pop_front();
    }
    handler_.handle(job.request, reply);
    reply.SerializeToString(&bytes);
    {
      std::lock_guard<std::mutex> lock(mu_);
      --held_;  // the next request may come as soon as this reply can reach its peer
    }
    for (const std::string& r : job.route) out_.send(zmq::buffer(r), zmq::send_flags::sndmore);
    out_.send(zmq::buffer(bytes), zmq::send_flags::none);
  }
}

}  // namespace stereoflow
