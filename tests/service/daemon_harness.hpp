// Test support: starts the real stereoflowd on ipc:// sockets in a temporary directory and
// talks to it with plain ZeroMQ + the v1 messages, as any client would. Every wait below is
// scaled by STEREOFLOW_TEST_WAIT_SCALE (tests/wait_scale.hpp) for the sanitizer passes.
#pragma once

#include <sys/prctl.h>

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <zmq.hpp>

#include "stereoflow/v1/control.pb.h"
#include "stereoflow/v1/flow.pb.h"
#include "stereoflow/v1/status.pb.h"
#include "wait_scale.hpp"

namespace stereoflow::testing {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

inline std::string daemon_path() {
  return std::string(STEREOFLOW_BINARY_DIR) + "/daemon/service/stereoflowd";
}

/// Polls `cond` every 5 ms until it holds or `limit` (scaled) passed; returns whether it holds.
inline bool wait_for(const std::function<bool()>& cond, std::chrono::milliseconds limit) {
  const auto end = std::chrono::steady_clock::now() + scaled(limit);
  while (std::chrono::steady_clock::now() < end) {
    if (cond()) return true;
    std::this_thread::sleep_for(5ms);
  }
  return cond();
}

/// Requests to a daemon's control endpoint over a DEALER socket, as any client sends them.
class ControlClient {
 public:
  ControlClient(zmq::context_t& ctx, std::string endpoint)
      : ctx_(ctx), endpoint_(std::move(endpoint)) {}
  /// One request, answered within `timeout` (scaled); a lost reply cannot wedge the next one.
  bool request(const v1::Request& req, v1::Reply& reply,
               std::chrono::milliseconds timeout = 5000ms) {
    return request_bytes(req.SerializeAsString(), reply, timeout);
  }
  bool request_bytes(const std::string& bytes, v1::Reply& reply,
                     std::chrono::milliseconds timeout = 5000ms) {
    if (!sock_) {
      sock_ = std::make_unique<zmq::socket_t>(ctx_, zmq::socket_type::dealer);
      sock_->set(zmq::sockopt::linger, 0);
      sock_->connect(endpoint_);
    }
    sock_->send(zmq::buffer(bytes), zmq::send_flags::none);
    zmq::pollitem_t item{static_cast<void*>(*sock_), 0, ZMQ_POLLIN, 0};
    zmq::poll(&item, 1, scaled(timeout));
    if (!(item.revents & ZMQ_POLLIN)) {
      sock_.reset();  // drop a late reply with the socket
      return false;
    }
    zmq::message_t m;
    if (!sock_->recv(m)) return false;
    return reply.ParseFromArray(m.data(), static_cast<int>(m.size()));
  }
  /// GetStatus (a failed request is a test failure and an empty Status).
  v1::Status status() {
    v1::Request req;
    req.mutable_get_status();
    v1::Reply r;
    EXPECT_TRUE(request(req, r));
    return r.status();
  }

 private:
  zmq::context_t& ctx_;
  std::string endpoint_;
  std::unique_ptr<zmq::socket_t> sock_;
};

/// A running stereoflowd. The destructor stops it (SIGKILL if it does not stop on SIGTERM).
class Daemon {
 public:
  /// `extra_yaml` is appended to a config whose api section points at ipc sockets in `dir`;
  /// the status topic comes every `status_period_s`.
  explicit Daemon(const std::string& extra_yaml = "", const std::string& name = "d",
                  double status_period_s = 0.5)
      : status_period_s_(status_period_s) {
    dir_ = fs::temp_directory_path() / ("sf_daemon_" + name + "_" + std::to_string(::getpid()) +
                                        "_" + std::to_string(counter()++));
    fs::remove_all(dir_);
    fs::create_directories(dir_ / "rec");
    pub_ = "ipc://" + (dir_ / "pub.sock").string();
    ctl_ = "ipc://" + (dir_ / "ctl.sock").string();
    client_ = std::make_unique<ControlClient>(ctx_, ctl_);
    write_config(extra_yaml);
    start();
  }
  ~Daemon() {
    stop();
    fs::remove_all(dir_);
  }

  void write_config(const std::string& extra_yaml) {
    std::ofstream f(config_path());
    f << "api:\n  pub_endpoint: " << pub_ << "\n  control_endpoint: " << ctl_ << "\n";
    f << "service:\n  recordings_dir: " << (dir_ / "rec").string()
      << "\n  status_period_s: " << status_period_s_ << "\n";
    // GetSnapshot waits service.snapshot_timeout_s (1 s) for the next pair: scaled like the
    // waits here, and left at the default in the default run.
    if (wait_scale() > 1)
      f << "  snapshot_timeout_s: " << std::min(wait_scale(), 10) << ".0\n";  // range 0..10 s
    f << extra_yaml;
    if (extra_yaml.find("cameras:") == std::string::npos) f << slow_cameras_yaml();
  }

  void start() {
    const std::string log = (dir_ / "stderr.log").string();
    const std::string bin = daemon_path(), cfg = config_path();
    pid_ = ::fork();
    if (pid_ == 0) {
      // Only async-signal-safe calls between fork and exec (the parent has threads).
      // The daemon dies with the test, even when ctest kills a test that timed out.
      ::prctl(PR_SET_PDEATHSIG, SIGKILL);
      const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      if (fd >= 0) ::dup2(fd, 2);
      ::execl(bin.c_str(), bin.c_str(), "--config", cfg.c_str(), static_cast<char*>(nullptr));
      ::_exit(127);
    }
  }

  /// SIGTERM and wait; returns the exit status (or -1 when it had to be killed).
  int stop() {
    if (pid_ <= 0) return exit_status_;
    ::kill(pid_, SIGTERM);
    int status = 0;
    for (int i = 0; i < 1000 * wait_scale();
         ++i) {  // a safety net only: the test asserts that it exits
      if (::waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = 0;
        return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
      }
      std::this_thread::sleep_for(10ms);
    }
    ::kill(pid_, SIGKILL);
    ::waitpid(pid_, &status, 0);
    pid_ = 0;
    return -1;
  }

  /// True while the process has not exited (once it has, stop() returns its exit status).
  bool alive() {
    if (pid_ <= 0) return false;
    int status = 0;
    if (::waitpid(pid_, &status, WNOHANG) != pid_) return true;
    pid_ = 0;
    exit_status_ = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    return false;
  }

  void signal(int sig) { ::kill(pid_, sig); }
  pid_t pid() const { return pid_; }
  const std::string& pub_endpoint() const { return pub_; }
  const std::string& control_endpoint() const { return ctl_; }
  fs::path dir() const { return dir_; }
  std::string config_path() const { return (dir_ / "stereoflowd.yaml").string(); }
  std::string log() const {
    std::ifstream f(dir_ / "stderr.log");
    return std::string(std::istreambuf_iterator<char>(f), {});
  }

  zmq::context_t& ctx() { return ctx_; }

  /// One request, answered within `timeout` (ControlClient).
  bool request(const v1::Request& req, v1::Reply& reply,
               std::chrono::milliseconds timeout = 5000ms) {
    return client_->request(req, reply, timeout);
  }
  bool request_bytes(const std::string& bytes, v1::Reply& reply,
                     std::chrono::milliseconds timeout = 5000ms) {
    return client_->request_bytes(bytes, reply, timeout);
  }

  /// Waits until the daemon answers and has published a flow update.
  bool wait_ready(std::chrono::seconds limit = 60s) {
    const auto end = std::chrono::steady_clock::now() + scaled(limit);
    v1::Request req;
    req.mutable_get_latest_flow();
    while (std::chrono::steady_clock::now() < end) {
      if (!alive()) return false;
      v1::Reply r;
      if (request(req, r, 500ms) && r.has_latest_flow() && r.latest_flow().available()) return true;
      std::this_thread::sleep_for(50ms);
    }
    return false;
  }

  v1::Status status() { return client_->status(); }

 private:
  static int& counter() {
    static int c = 0;
    return c;
  }
  double status_period_s_;
  fs::path dir_;
  std::string pub_, ctl_;
  pid_t pid_ = 0;
  int exit_status_ = -1;  // of a process alive() saw exit
  zmq::context_t ctx_{1};
  std::unique_ptr<ControlClient> client_;
};

/// A SUB socket on one topic.
class Subscriber {
 public:
  Subscriber(zmq::context_t& ctx, const std::string& endpoint, const std::string& topic,
             int rcvhwm = 1000)
      : sock_(ctx, zmq::socket_type::sub) {
    sock_.set(zmq::sockopt::rcvhwm, rcvhwm);
    sock_.set(zmq::sockopt::linger, 0);
    sock_.set(zmq::sockopt::subscribe, topic);
    sock_.connect(endpoint);
  }
  /// Next [topic, payload] within `timeout`.
  bool next(std::string& topic, std::string& payload, std::chrono::milliseconds timeout = 3000ms) {
    zmq::pollitem_t item{static_cast<void*>(sock_), 0, ZMQ_POLLIN, 0};
    zmq::poll(&item, 1, scaled(timeout));
    if (!(item.revents & ZMQ_POLLIN)) return false;
    zmq::message_t t, p;
    if (!sock_.recv(t)) return false;
    if (!t.more() || !sock_.recv(p)) return false;
    topic.assign(static_cast<const char*>(t.data()), t.size());
    payload.assign(static_cast<const char*>(p.data()), p.size());
    return true;
  }
  bool next_flow(v1::FlowFrame& f, std::chrono::milliseconds timeout = 3000ms) {
    std::string topic, payload;
    while (next(topic, payload, timeout)) {
      if (topic == "flow") return f.ParseFromString(payload);
    }
    return false;
  }
  zmq::socket_t& socket() { return sock_; }

 private:
  zmq::socket_t sock_;
};

}  // namespace stereoflow::testing
