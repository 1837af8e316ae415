// Test helpers for the client tests: a real stereoflowd on the synthetic scene with ipc://
// sockets in a temporary directory, and running a command as a process with a deadline. The
// waits are scaled by STEREOFLOW_TEST_WAIT_SCALE (tests/wait_scale.hpp) for the sanitizer passes.
#pragma once

#include <sys/prctl.h>

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "stereoflow/client.hpp"
#include "wait_scale.hpp"

namespace stereoflow::client::testing {

namespace fs = std::filesystem;

/// A fresh directory under /tmp (short: ipc:// paths are limited to ~107 bytes), removed on
/// destruction.
class TempDir {
 public:
  TempDir() {
    std::string tmpl = "/tmp/sfclient-XXXXXX";
    if (!mkdtemp(tmpl.data())) throw std::runtime_error("mkdtemp failed");
    path_ = tmpl;
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

inline std::string read_file(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

/// The complete data rows of the recording `seq`'s frames.csv (not its header, nor a row still
/// being written: the recorder flushes after each row); 0 while it does not exist.
inline size_t frames_csv_rows(const fs::path& seq) {
  const std::string text = read_file(seq / "frames.csv");
  const auto lines = static_cast<size_t>(std::count(text.begin(), text.end(), '\n'));
  return lines > 0 ? lines - 1 : 0;
}

/// Polls `pred` every 20 ms until it holds or `timeout` (scaled) passes.
template <class Pred>
bool eventually(Pred pred, std::chrono::milliseconds timeout = std::chrono::seconds(10)) {
  const auto end = std::chrono::steady_clock::now() + ::stereoflow::testing::scaled(timeout);
  while (std::chrono::steady_clock::now() < end) {
    if (pred()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return pred();
}

/// Result of a finished process.
struct ProcessResult {
  int exit_code = -1;  ///< -1: killed after the deadline or by a signal
  std::string out, err;
};

/// Runs argv[0] with arguments, stdout/stderr captured through files in `dir`; kills it after
/// `deadline`. `env` entries ("K=V") are added to the environment.
inline ProcessResult run_process(const std::vector<std::string>& argv, const fs::path& dir,
                                 std::chrono::milliseconds deadline = std::chrono::seconds(60),
                                 const std::vector<std::string>& env = {}) {
  static int counter = 0;
  const fs::path out = dir / ("proc" + std::to_string(counter) + ".out");
  const fs::path err = dir / ("proc" + std::to_string(counter++) + ".err");
  const pid_t pid = fork();
  if (pid == 0) {
    prctl(PR_SET_PDEATHSIG, SIGKILL);
    const int o = open(out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int e = open(err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    dup2(o, 1);
    dup2(e, 2);
    const int in = open("/dev/null", O_RDONLY);
    dup2(in, 0);
    for (const auto& kv : env) putenv(const_cast<char*>(kv.c_str()));
    std::vector<char*> args;
    for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    execv(args[0], args.data());
    _exit(127);
  }
  ProcessResult r;
  const auto end = std::chrono::steady_clock::now() + ::stereoflow::testing::scaled(deadline);
  int status = 0;
  for (;;) {
    const pid_t w = waitpid(pid, &status, WNOHANG);
    if (w == pid) break;
    if (std::chrono::steady_clock::now() > end) {
      kill(pid, SIGKILL);
      waitpid(pid, &status, 0);
      r.out = read_file(out);
      r.err = read_file(err) + "\n[killed after the deadline]";
      return r;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  if (WIFEXITED(status)) r.exit_code = WEXITSTATUS(status);
  r.out = read_file(out);
  r.err = read_file(err);
  return r;
}

/// A running stereoflowd on the synthetic pouring scene, sockets in its own directory.
class DaemonProcess {
 public:
  /// Starts the daemon; `extra_yaml` is appended to the configuration (top-level sections
  /// other than api/service); `service_yaml` and `api_yaml` hold more keys of the service and
  /// api sections, each line indented by two spaces ("  pipeline: depth_flow\n").
  explicit DaemonProcess(const std::string& extra_yaml = "", const std::string& service_yaml = "",
                         const std::string& api_yaml = "") {
    const std::string exe = STEREOFLOWD_PATH;
    if (exe.empty() || !fs::exists(exe)) {
      skip_reason_ = "stereoflowd is not built (" + exe + ")";
      return;
    }
    pub_ = "ipc://" + (dir_.path() / "pub.sock").string();
    control_ = "ipc://" + (dir_.path() / "control.sock").string();
    fs::create_directories(dir_.path() / "recordings");
    config_ = dir_.path() / "stereoflowd.yaml";
    std::ofstream(config_) << "api:\n  pub_endpoint: " << pub_
                           << "\n  control_endpoint: " << control_ << "\n"
                           << api_yaml << "service:\n  status_period_s: 0.25\n  recordings_dir: "
                           << (dir_.path() / "recordings").string() << "\n"
                           << snapshot_timeout_yaml() << service_yaml << extra_yaml;
    // The walking scene (pipeline depth_flow alone) has its own fps; slow motion is for pouring.
    if (extra_yaml.find("cameras:") == std::string::npos &&
        service_yaml.find("depth_flow") == std::string::npos)
      std::ofstream(config_, std::ios::app) << ::stereoflow::testing::slow_cameras_yaml();
    start();
  }
  ~DaemonProcess() { stop(); }

  /// Starts (or restarts) the daemon process.
  void start() {
    log_ = dir_.path() / "stereoflowd.log";
    pid_ = fork();
    if (pid_ == 0) {
      // The daemon dies with the test, even when ctest kills a test that timed out.
      prctl(PR_SET_PDEATHSIG, SIGKILL);
      const int fd = open(log_.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      dup2(fd, 1);
      dup2(fd, 2);
      execl(STEREOFLOWD_PATH, STEREOFLOWD_PATH, "--config", config_.c_str(), "--log-level",
            "notice", static_cast<char*>(nullptr));
      _exit(127);
    }
  }

  /// SIGTERM, then SIGKILL if it has not exited within 5 s.
  void stop() {
    if (pid_ <= 0) return;
    kill(pid_, SIGTERM);
    int status = 0;
    for (int i = 0; i < 500 * ::stereoflow::testing::wait_scale(); ++i) {
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        return;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    kill(pid_, SIGKILL);
    waitpid(pid_, &status, 0);
    pid_ = -1;
  }

  /// Waits until the daemon answers and has published a first update. False after `timeout`.
  bool wait_ready(std::chrono::seconds timeout = std::chrono::seconds(30)) {
    ClientOptions o = options();
    o.request_timeout = ::stereoflow::testing::scaled(
        std::chrono::milliseconds(1000));  // a loaded machine answers slowly
    o.read_retries = 0;
    Client c(o);
    const auto end = std::chrono::steady_clock::now() + ::stereoflow::testing::scaled(timeout);
    while (std::chrono::steady_clock::now() < end) {
      int status = 0;
      if (pid_ > 0 && waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        return false;  // exited
      }
      auto r = c.latest(false);
      if (r && r.value()) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    return false;
  }

  /// GetSnapshot waits service.snapshot_timeout_s (1 s) for the next pair: scaled like the
  /// harness's own waits, and left at the default in the default run.
  static std::string snapshot_timeout_yaml() {
    const int k = std::min(::stereoflow::testing::wait_scale(), 10);  // the key's range is 0..10 s
    return k > 1 ? "  snapshot_timeout_s: " + std::to_string(k) + ".0\n" : std::string();
  }

  /// CURVE key files for options() (and wait_ready()), for a daemon with api.security.
  void use_keys(const std::string& server_public_key_file,
                const std::string& client_secret_key_file) {
    server_key_ = server_public_key_file;
    client_key_ = client_secret_key_file;
  }

  ClientOptions options() const {
    ClientOptions o;
    o.pub_endpoint = pub_;
    o.control_endpoint = control_;
    o.server_public_key_file = server_key_;
    o.client_secret_key_file = client_key_;
    o.request_timeout = ::stereoflow::testing::scaled(std::chrono::milliseconds(3000));
    return o;
  }
  const std::string& skip_reason() const { return skip_reason_; }
  const std::string& pub() const { return pub_; }
  const std::string& control() const { return control_; }
  const fs::path& dir() const { return dir_.path(); }
  std::string log() const { return read_file(log_); }

 private:
  TempDir dir_;
  std::string skip_reason_;
  std::string pub_, control_;
  std::string server_key_, client_key_;
  fs::path config_, log_;
  pid_t pid_ = -1;
};

/// A test suite that shares one daemon: started once per suite (a failed start fails every test
/// with the daemon's log), and each test leaves it as it found it (ROI cleared, processing
/// resumed). `Suite` keeps the daemon of each suite apart.
/// A suite may configure its daemon with `static constexpr const char* kServiceYaml` (more
/// service keys, see DaemonProcess) and decide when it is ready with `static bool
/// ready(DaemonProcess&)` (default: wait_ready(), a first pouring update).
template <typename Suite>
class SharedDaemonTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    if constexpr (requires { Suite::kServiceYaml; }) {
      daemon_ = new DaemonProcess("", Suite::kServiceYaml);
    } else {
      daemon_ = new DaemonProcess();
    }
    if (!daemon_->skip_reason().empty()) return;
    bool up = false;
    if constexpr (requires { Suite::ready(*daemon_); }) {
      up = Suite::ready(*daemon_);
    } else {
      up = daemon_->wait_ready();
    }
    if (!up) ready_error_ = "stereoflowd did not come up; its log:\n" + daemon_->log();
  }
  static void TearDownTestSuite() {
    delete daemon_;
    daemon_ = nullptr;
  }
  void SetUp() override {
    if (!daemon_->skip_reason().empty()) GTEST_SKIP() << daemon_->skip_reason();
    ASSERT_TRUE(ready_error_.empty()) << ready_error_;
  }
  void TearDown() override {
    if (!daemon_ || !daemon_->skip_reason().empty()) return;
    Client c(daemon_->options());
    (void)c.clear_roi();
    (void)c.resume();
  }

  static inline DaemonProcess* daemon_ = nullptr;
  static inline std::string ready_error_;
};

}  // namespace stereoflow::client::testing
