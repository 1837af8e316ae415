// CURVE on the daemon's sockets (api.security) through the real stereoflowd: keys made by
// `stereoflowctl keygen`, an authorised client works, unauthorised ones (another key, no key,
// a wrong server key) receive nothing and change nothing, and an endpoint other hosts reach is
// refused without keys.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/stat.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <thread>

#include <gtest/gtest.h>

#include "daemon_process.hpp"

namespace stereoflow::client {
namespace {

using namespace std::chrono_literals;
using testing::DaemonProcess;
using testing::eventually;
using testing::ProcessResult;
using testing::run_process;
using testing::TempDir;
namespace fs = std::filesystem;

ProcessResult keygen(const fs::path& base, const fs::path& dir) {
  return run_process({STEREOFLOWCTL_PATH, "keygen", base.string()}, dir);
}

// Keys for a server, one authorised client and one stranger; the authorised one's .pub in
// keys/clients.
struct Keys {
  TempDir dir;
  fs::path server, planner, stranger, clients;
  Keys() {
    server = dir.path() / "server";
    planner = dir.path() / "planner";
    stranger = dir.path() / "stranger";
    clients = dir.path() / "clients";
    fs::create_directories(clients);
    for (const fs::path& b : {server, planner, stranger}) {
      const ProcessResult r = keygen(b, dir.path());
      EXPECT_EQ(r.exit_code, 0) << r.err;
    }
    fs::copy_file(fs::path(planner.string() + ".pub"), clients / "planner.pub");
  }
  std::string api_yaml() const {
    return "  security:\n    server_secret_key_file: " + server.string() +
           ".secret\n    authorized_keys_dir: " + clients.string() + "\n";
  }
};

// Counts the status messages a client receives.
struct StatusCounter {
  std::atomic<int> n{0};
  Result<void> subscribe(Client& c) {
    return c.subscribe({.on_frame = {},
                        .on_summary = {},
                        .on_status = [this](const Status&) { ++n; },
                        .on_error = {},
                        .on_depth_flow = {},
                        .on_objects = {},
                        .on_avoidance = {}});
  }
};

class SecureDaemon : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    keys_ = new Keys;
    daemon_ = new DaemonProcess("", "", keys_->api_yaml());
    daemon_->use_keys(keys_->server.string() + ".pub", keys_->planner.string() + ".secret");
    if (daemon_->skip_reason().empty() && !daemon_->wait_ready())
      ready_error_ = "stereoflowd did not come up; its log:\n" + daemon_->log();
  }
  static void TearDownTestSuite() {
    delete daemon_;
    delete keys_;
  }
  void SetUp() override {
    if (!daemon_->skip_reason().empty()) GTEST_SKIP() << daemon_->skip_reason();
    ASSERT_TRUE(ready_error_.empty()) << ready_error_;
  }
  static ClientOptions with_keys(const std::string& server_pub, const std::string& client_secret) {
    ClientOptions o = daemon_->options();
    o.server_public_key_file = server_pub;
    o.client_secret_key_file = client_secret;
    o.request_timeout = ::stereoflow::testing::scaled(std::chrono::milliseconds(700));
    o.read_retries = 0;
    return o;
  }
  static inline Keys* keys_ = nullptr;
  static inline DaemonProcess* daemon_ = nullptr;
  static inline std::string ready_error_;
};

TEST_F(SecureDaemon, KeygenWritesAPublicAndAPrivateSecretFileAndNeverOverwrites) {
  const fs::path base = keys_->dir.path() / "fresh";
  const ProcessResult r = keygen(base, keys_->dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  struct stat st {};
  ASSERT_EQ(::stat((base.string() + ".secret").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0600u);
  ASSERT_EQ(::stat((base.string() + ".pub").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0077, 0044u & st.st_mode);  // readable by others unless the umask says no
  const std::string before = testing::read_file(base.string() + ".secret");
  const ProcessResult again = keygen(base, keys_->dir.path());
  EXPECT_EQ(again.exit_code, 1);
  EXPECT_NE(again.err.find("File exists"), std::string::npos) << again.err;
  EXPECT_EQ(testing::read_file(base.string() + ".secret"), before);
}

TEST_F(SecureDaemon, AuthorisedClientIsAnsweredAndReceives) {
  Client c(daemon_->options());
  const auto s = c.status();
  ASSERT_TRUE(s.ok()) << s.error().to_string();
  StatusCounter counter;
  ASSERT_TRUE(counter.subscribe(c).ok());
  EXPECT_TRUE(eventually([&] { return counter.n >= 2; })) << "no status message over CURVE";
  Roi roi;
  roi.boxes.push_back({{-1, -1, -1}, {1, 1, 1}, std::nullopt});
  const auto v = c.set_roi(roi);
  ASSERT_TRUE(v.ok()) << v.error().to_string();
  ASSERT_TRUE(c.clear_roi().ok());
  c.unsubscribe();
}

TEST_F(SecureDaemon, UnauthorisedClientsGetNothingAndChangeNothing) {
  Client owner(daemon_->options());
  const auto before = owner.status();
  ASSERT_TRUE(before.ok()) << before.error().to_string();
  ASSERT_FALSE(before->paused);
  const std::string server_pub = keys_->server.string() + ".pub";
  struct Intruder {
    const char* what;
    ClientOptions options;
  };
  std::vector<Intruder> intruders = {
      {"an unauthorised key", with_keys(server_pub, keys_->stranger.string() + ".secret")},
      {"no key", with_keys("", "")},
      // The authorised client's own key, but it takes the stranger for the server.
      {"a wrong server key",
       with_keys(keys_->stranger.string() + ".pub", keys_->planner.string() + ".secret")},
  };
  std::vector<std::unique_ptr<Client>> clients;
  std::vector<std::unique_ptr<StatusCounter>> counters;
  Roi far;
  far.boxes.push_back({{50, 50, 50}, {51, 51, 51}, std::nullopt});
  for (const Intruder& in : intruders) {
    clients.push_back(std::make_unique<Client>(in.options));
    counters.push_back(std::make_unique<StatusCounter>());
    Client& c = *clients.back();
    ASSERT_TRUE(counters.back()->subscribe(c).ok()) << in.what;
    const auto s = c.status();
    ASSERT_FALSE(s.ok()) << in.what << " was answered";
    EXPECT_EQ(s.error().code, ErrorCode::kTimeout) << in.what << ": " << s.error().to_string();
    const auto r = c.set_roi(far);
    ASSERT_FALSE(r.ok()) << in.what << " set the ROI";
    EXPECT_EQ(r.error().code, ErrorCode::kTimeout) << in.what;
    EXPECT_FALSE(c.pause().ok()) << in.what << " paused the daemon";
  }
  // The owner, subscribed after the intruders, receives status messages; they receive none.
  StatusCounter owner_counter;
  ASSERT_TRUE(owner_counter.subscribe(owner).ok());
  ASSERT_TRUE(eventually([&] { return owner_counter.n >= 3; }))
      << "the authorised client received no status";
  for (size_t i = 0; i < intruders.size(); ++i)
    EXPECT_EQ(counters[i]->n.load(), 0) << intruders[i].what << " received published messages";
  const auto after = owner.status();
  ASSERT_TRUE(after.ok()) << after.error().to_string();
  EXPECT_EQ(after->roi_version, before->roi_version) << "an intruder's SetRoi was applied";
  EXPECT_FALSE(after->paused) << "an intruder's Pause was applied";
  // The intruders' requests never reached the handler: only the owner's second GetStatus counts.
  EXPECT_LE(after->control_requests, before->control_requests + 1);
  EXPECT_NE(daemon_->log().find("is not authorised"), std::string::npos) << daemon_->log();
  owner.unsubscribe();
}

TEST_F(SecureDaemon, StereoflowctlTakesTheKeyFiles) {
  const std::vector<std::string> base = {
      STEREOFLOWCTL_PATH, "--pub",        daemon_->pub(), "--control",
      daemon_->control(), "--timeout-ms", "700"};
  auto with = [&](std::vector<std::string> extra) {
    std::vector<std::string> argv = base;
    argv.insert(argv.end(), extra.begin(), extra.end());
    return run_process(argv, keys_->dir.path());
  };
  const ProcessResult ok = with({"--server-key", keys_->server.string() + ".pub", "--client-key",
                                 keys_->planner.string() + ".secret", "status", "--json"});
  EXPECT_EQ(ok.exit_code, 0) << ok.err;
  EXPECT_NE(ok.out.find("\"pairs_per_s\""), std::string::npos) << ok.out;
  const ProcessResult stranger =
      with({"--server-key", keys_->server.string() + ".pub", "--client-key",
            keys_->stranger.string() + ".secret", "status"});
  EXPECT_EQ(stranger.exit_code, 1);
  EXPECT_NE(stranger.err.find("TIMEOUT"), std::string::npos) << stranger.err;
  const ProcessResult missing = with({"--server-key", "/nonexistent.pub", "--client-key",
                                      keys_->planner.string() + ".secret", "status"});
  EXPECT_EQ(missing.exit_code, 1);
  EXPECT_NE(missing.err.find("/nonexistent.pub"), std::string::npos) << missing.err;
}

// stereoflow-loadtest attached to the CURVE daemon: with the authorised key it measures the
// daemon's updates; with a stranger's key it receives none. Only what it received is asserted
// (its PASS/FAIL verdict is about latency on this machine).
TEST_F(SecureDaemon, StereoflowLoadtestTakesTheKeyFiles) {
  const std::string loadtest =
      std::string(STEREOFLOW_BINARY_DIR) + "/daemon/service/stereoflow-loadtest";
  auto run = [&](const std::string& client_secret) {
    return run_process({loadtest, "--pub", daemon_->pub(), "--control", daemon_->control(),
                        "--warmup", "0", "--seconds", "2", "--server-key",
                        keys_->server.string() + ".pub", "--client-key", client_secret},
                       keys_->dir.path(),
                       ::stereoflow::testing::scaled(std::chrono::milliseconds(60000)));
  };
  const auto updates = [](const std::string& out) {
    const size_t at = out.find("updates received");
    return at == std::string::npos ? -1L
                                   : std::atol(out.c_str() + at + std::strlen("updates received"));
  };
  const ProcessResult owner = run(keys_->planner.string() + ".secret");
  EXPECT_GT(updates(owner.out), 0) << owner.out << owner.err;
  const ProcessResult stranger = run(keys_->stranger.string() + ".secret");
  EXPECT_EQ(updates(stranger.out), 0) << stranger.out << stranger.err;
  EXPECT_EQ(stranger.exit_code, 1) << "a loadtest that received nothing must FAIL";
  const ProcessResult missing = run_process(
      {loadtest, "--pub", daemon_->pub(), "--control", daemon_->control(), "--server-key",
       "/nonexistent.pub", "--client-key", keys_->planner.string() + ".secret"},
      keys_->dir.path());
  EXPECT_EQ(missing.exit_code, 2);
  EXPECT_NE(missing.err.find("/nonexistent.pub"), std::string::npos) << missing.err;
  const ProcessResult alone =
      run_process({loadtest, "--server-key", keys_->server.string() + ".pub"}, keys_->dir.path());
  EXPECT_EQ(alone.exit_code, 2) << "keys without the endpoints to attach to";
}

TEST_F(SecureDaemon, AClientKeyAddedToTheDirectoryIsAdmittedAtItsNextConnection) {
  Client late(with_keys(keys_->server.string() + ".pub", keys_->stranger.string() + ".secret"));
  ASSERT_FALSE(late.status().ok());
  fs::copy_file(keys_->stranger.string() + ".pub", keys_->clients / "stranger.pub");
  // The timed-out request's socket was dropped; the next call connects (and handshakes) anew.
  const auto s = late.status();
  fs::remove(keys_->clients / "stranger.pub");
  ASSERT_TRUE(s.ok()) << s.error().to_string();
}

// --check-config and the start itself, for endpoints other hosts reach.
struct ConfigCase {
  std::string api_yaml;
  int exit_code;
  std::string message;  // expected in stderr (when refused)
};

ProcessResult check(const TempDir& dir, const std::string& api_yaml, bool start) {
  const fs::path cfg = dir.path() / "stereoflowd.yaml";
  std::ofstream(cfg) << "api:\n" << api_yaml;
  std::vector<std::string> argv = {STEREOFLOWD_PATH};
  if (start)
    argv.insert(argv.end(), {"--config", cfg.string()});
  else
    argv.insert(argv.end(), {"--check-config", cfg.string()});
  return run_process(argv, dir.path(), 30s);
}

TEST(SecurityConfig, AnEndpointOtherHostsReachNeedsKeysLoopbackDoesNot) {
  Keys keys;
  TempDir dir;
  const std::string sec = keys.api_yaml();
  const std::vector<ConfigCase> cases = {
      {"  pub_endpoint: tcp://127.0.0.1:15555\n  control_endpoint: tcp://127.0.0.1:15556\n", 0, ""},
      {"  pub_endpoint: tcp://localhost:15555\n  control_endpoint: tcp://[::1]:15556\n", 0, ""},
      {"  pub_endpoint: tcp://0.0.0.0:15555\n  control_endpoint: tcp://127.0.0.1:15556\n", 2,
       "api.pub_endpoint"},
      {"  pub_endpoint: tcp://127.0.0.1:15555\n  control_endpoint: tcp://*:15556\n", 2,
       "api.control_endpoint"},
      {"  pub_endpoint: tcp://192.168.1.5:15555\n  control_endpoint: tcp://eth0:15556\n", 2,
       "stereoflowctl keygen"},
      {"  pub_endpoint: tcp://0.0.0.0:15555\n  control_endpoint: tcp://0.0.0.0:15556\n" + sec, 0,
       ""},
      {"  security:\n    server_secret_key_file: " + (dir.path() / "missing.secret").string() +
           "\n    authorized_keys_dir: " + keys.clients.string() + "\n",
       2, "missing.secret"},
      {"  security:\n    authorized_keys_dir: " + keys.clients.string() + "\n", 2, "set both"},
  };
  for (const ConfigCase& c : cases) {
    const ProcessResult r = check(dir, c.api_yaml, false);
    EXPECT_EQ(r.exit_code, c.exit_code) << c.api_yaml << r.out << r.err;
    if (c.exit_code != 0) {
      EXPECT_NE((r.out + r.err).find(c.message), std::string::npos) << c.api_yaml << r.out << r.err;
    }
  }
  // The start refuses it too, saying how to make keys.
  const ProcessResult s = check(dir, "  pub_endpoint: tcp://0.0.0.0:15555\n", true);
  EXPECT_EQ(s.exit_code, 2) << s.out << s.err;
  EXPECT_NE((s.out + s.err).find("stereoflowctl keygen"), std::string::npos) << s.out << s.err;
}

// A TCP port free on 127.0.0.1 right now.
int free_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof a;
  int port = -1;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0 &&
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) == 0)
    port = ntohs(a.sin_port);
  ::close(fd);
  return port;
}

TEST(SecurityConfig, LoopbackTcpWithoutKeysIsAnswered) {
  TempDir dir;
  const std::string pub = "tcp://127.0.0.1:" + std::to_string(free_port());
  const std::string control = "tcp://127.0.0.1:" + std::to_string(free_port());
  const fs::path cfg = dir.path() / "stereoflowd.yaml";
  std::ofstream(cfg) << "api:\n  pub_endpoint: " << pub << "\n  control_endpoint: " << control
                     << "\nservice:\n  recordings_dir: " << dir.path().string() << "\n";
  const pid_t pid = fork();
  if (pid == 0) {
    prctl(PR_SET_PDEATHSIG, SIGKILL);
    const int fd = open((dir.path() / "log").c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    dup2(fd, 1);
    dup2(fd, 2);
    execl(STEREOFLOWD_PATH, STEREOFLOWD_PATH, "--config", cfg.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  ClientOptions o;
  o.pub_endpoint = pub;
  o.control_endpoint = control;
  o.request_timeout = ::stereoflow::testing::scaled(std::chrono::milliseconds(1000));
  o.read_retries = 0;
  Client c(o);
  const bool answered = eventually([&] { return c.status().ok(); }, 30s);
  kill(pid, SIGTERM);
  int st = 0;
  waitpid(pid, &st, 0);
  EXPECT_TRUE(answered) << testing::read_file(dir.path() / "log");
}

}  // namespace
}  // namespace stereoflow::client
