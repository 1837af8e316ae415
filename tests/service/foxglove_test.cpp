// The Foxglove WebSocket server of the real stereoflowd (foxglove.enabled), driven by a client
// that is not ours: @foxglove/ws-protocol's FoxgloveClient under node (tests/node, installed by
// scripts/node_deps.sh; without node or the packages the client tests skip, saying so). The
// configuration checks need nothing.
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>
#include <future>
#include <memory>
#include <set>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "command_output.hpp"
#include "daemon/service/daemon_config.hpp"
#include "daemon_harness.hpp"

namespace stereoflow::testing {
namespace {

using json = nlohmann::json;
const std::string kNodeModules = std::string(STEREOFLOW_BINARY_DIR) + "/node/node_modules";

using Output = stereoflow::testing::CommandOutput;
Output run(const std::string& cmd) { return stereoflow::testing::run_command(cmd); }

std::string node_missing() {
  if (run("node --version").code != 0) return "node is not installed";
  if (!fs::exists(kNodeModules + "/@foxglove/ws-protocol") || !fs::exists(kNodeModules + "/ws"))
    return "the npm test packages are not installed in " + kNodeModules +
           " (bash scripts/node_deps.sh, which scripts/test.sh runs)";
  return "";
}

// A TCP port that was free a moment ago on the loopback interface.
int free_port() {
  const int s = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ::bind(s, reinterpret_cast<sockaddr*>(&a), sizeof a);
  socklen_t len = sizeof a;
  ::getsockname(s, reinterpret_cast<sockaddr*>(&a), &len);
  ::close(s);
  return ntohs(a.sin_port);
}

bool port_open(int port) {
  const int s = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<uint16_t>(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  const bool ok = ::connect(s, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
  ::close(s);
  return ok;
}

std::string client_command(int port, const std::string& mode, int seconds) {
  return "NODE_PATH=" + kNodeModules + " node " + std::string(STEREOFLOW_SOURCE_DIR) +
         "/tests/node/foxglove_client.js ws://127.0.0.1:" + std::to_string(port) + " " + mode +
         " " + std::to_string(seconds * wait_scale());
}
Output client(int port, const std::string& mode, int seconds) {
  return run(client_command(port, mode, seconds));
}

// A client whose output is read line by line while it runs (the scene mode prints a line per
// change of the ROI cones); the destructor ends it.
class LineClient {
 public:
  explicit LineClient(const std::string& cmd) {
    int fds[2];
    if (::pipe(fds) != 0) return;
    pid_ = ::fork();
    if (pid_ == 0) {
      ::dup2(fds[1], 1);
      ::dup2(fds[1], 2);
      ::close(fds[0]);
      ::close(fds[1]);
      ::execl("/bin/sh", "sh", "-c", ("exec env " + cmd).c_str(), static_cast<char*>(nullptr));
      ::_exit(127);
    }
    ::close(fds[1]);
    out_ = ::fdopen(fds[0], "r");
  }
  ~LineClient() {
    if (pid_ > 0) {
      ::kill(pid_, SIGTERM);
      ::waitpid(pid_, nullptr, 0);
    }
    if (out_) std::fclose(out_);
  }
  /// The next line, or "" once the client exited.
  std::string next() {
    char buf[65536];
    return out_ && std::fgets(buf, sizeof buf, out_) ? std::string(buf) : std::string();
  }

 private:
  pid_t pid_ = -1;
  FILE* out_ = nullptr;
};

v1::Request cone_roi(std::initializer_list<double> apex_z) {
  v1::Request req;
  for (double z : apex_z) {
    v1::RoiCone* c = req.mutable_set_roi()->add_cones();
    c->mutable_apex()->set_x(0.05);
    c->mutable_apex()->set_z(z);
    c->mutable_axis()->set_z(-1);
    c->set_half_angle_deg(20);
    c->set_length_m(0.25);
  }
  return req;
}

// The client's summaries cover at least half of the updates published while it listened, with
// points for about as many (a loaded machine may delay the client, never the daemon).
void expect_most_updates(const json& r, const std::string& out) {
  ASSERT_TRUE(r.contains("summarySeq")) << out;
  const double first = r["summarySeq"]["first"], last = r["summarySeq"]["last"],
               n = r["summarySeq"]["n"];
  ASSERT_GT(last - first, 5.0) << out;
  EXPECT_GE(n, 0.5 * (last - first + 1)) << out;
  EXPECT_GE(r["counts"]["/flow/points"].get<double>(), 0.8 * n) << out;
}

class FoxgloveDaemon : public ::testing::Test {
 protected:
  void SetUp() override {
    if (const std::string why = node_missing(); !why.empty()) GTEST_SKIP() << why;
    port_ = free_port();
    d_ = std::make_unique<Daemon>(
        "foxglove:\n  enabled: true\n  port: " + std::to_string(port_) +
            "\n  client_buffer_kib: 256\n  image_rate_hz: 10\n  image_overlay: true\n",
        "foxglove");
    ASSERT_TRUE(d_->wait_ready()) << d_->log();
    ASSERT_TRUE(wait_for([&] { return port_open(port_); }, 10000ms)) << d_->log();
  }
  int port_ = 0;
  std::unique_ptr<Daemon> d_;
};

TEST_F(FoxgloveDaemon, AdvertisesDecodableChannelsDeliversThemAndAnswersBadMessages) {
  const uint64_t before = d_->status().pairs();
  const auto t0 = std::chrono::steady_clock::now();
  const Output c = client(port_, "check", 3);
  const uint64_t published = d_->status().pairs() - before;
  const double pair_rate =
      static_cast<double>(published) /
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_EQ(c.code, 0) << c.out;
  const json r = json::parse(c.out.substr(c.out.find('{')));
  EXPECT_EQ(r["serverInfo"]["name"], "stereoflowd");
  // The "time" capability: the server's clock is the capture clock of the newest update,
  // advancing with every update and never behind the log time of the points and summaries
  // that follow it; its base is CLOCK_MONOTONIC (the client's process.hrtime), not wall time.
  const json caps = r["serverInfo"]["capabilities"];
  EXPECT_NE(std::find(caps.begin(), caps.end(), "time"), caps.end()) << c.out;
  ASSERT_TRUE(r.contains("time")) << c.out;
  EXPECT_GE(r["time"]["n"].get<int>(), 10) << c.out;
  EXPECT_TRUE(r["time"]["increasing"].get<bool>()) << c.out;
  EXPECT_EQ(r["time"]["updatesAfterTime"].get<int>(), 0) << c.out;
  EXPECT_GE(r["time"]["behindMs"].get<double>(), 0.0) << c.out;
  EXPECT_LT(r["time"]["behindMs"].get<double>(), 60000.0) << c.out;
  std::set<std::string> topics;
  for (const auto& ch : r["channels"]) topics.insert(ch["topic"].get<std::string>());
  for (const char* t :
       {"/flow/points", "/flow/summary", "/status", "/depth_flow/objects", "/scene"})
    EXPECT_TRUE(topics.count(t)) << t << " not advertised: " << c.out;
  // Every topic the shipped Foxglove layout shows is one the server advertises.
  std::ifstream layout_file(std::string(STEREOFLOW_SOURCE_DIR) + "/docs/foxglove-layout.json");
  const json layout = json::parse(layout_file);
  int used = 0;
  std::function<void(const json&)> visit = [&](const json& j) {
    if (j.is_string()) {
      const std::string v = j.get<std::string>();
      if (!v.empty() && v[0] == '/') {
        ++used;
        EXPECT_TRUE(topics.count(v.substr(0, v.find('.')))) << "the layout uses " << v;
      }
    } else if (j.is_structured()) {
      for (const auto& [k, e] : j.items()) {
        if (!k.empty() && k[0] == '/') {
          ++used;
          EXPECT_TRUE(topics.count(k)) << "the layout uses " << k;
        }
        visit(e);
      }
    }
  };
  visit(layout);
  EXPECT_GE(used, 4);
  // Its 3D panel shows the points, the scene and the left camera.
  for (const char* t : {"/flow/points", "/scene", "/camera/left"})
    EXPECT_TRUE(layout["configById"]["3D!flow"]["topics"].contains(t)) << t;
  EXPECT_EQ(r["decoded"]["/flow/points"], "foxglove.PointCloud") << c.out;
  EXPECT_EQ(r["decoded"]["/flow/summary"], "stereoflow.v1.FlowSummaryMsg") << c.out;
  EXPECT_EQ(r["decoded"]["/scene"], "foxglove.SceneUpdate") << c.out;
  EXPECT_EQ(r["decoded"]["/tf"], "foxglove.FrameTransform") << c.out;
  for (const char* side : {"left", "right"}) {
    const std::string topic = std::string("/camera/") + side;
    EXPECT_EQ(r["decoded"][topic], "foxglove.CompressedImage") << c.out;
    EXPECT_EQ(r["decoded"][topic + "/calibration"], "foxglove.CameraCalibration") << c.out;
    // About foxglove.image_rate_hz (10; the pair rate when that is lower: slow-motion cameras),
    // measured between the first and the last arrival.
    ASSERT_TRUE(r.contains("images") && r["images"].contains(topic)) << c.out;
    const json& q = r["images"][topic];
    EXPECT_EQ(q["frameId"], std::string("rectified_") + side) << c.out;
    const double n = q["n"], span = q["last"].get<double>() - q["first"].get<double>();
    ASSERT_GE(n, 5) << c.out;
    const double rate = (n - 1) / span, expected = std::min(10.0, pair_rate);
    EXPECT_GT(rate, 0.5 * expected) << c.out;
    EXPECT_LT(rate, 1.25 * expected) << c.out;
  }
  // While subscribed, the client got most updates: of the summaries between the first and the
  // last it saw (by their header sequence), and as many points messages.
  ASSERT_GT(published, 10u);
  expect_most_updates(r, c.out);
  // Not JSON, an unknown channel, a binary message: three error statuses, no crash.
  int errors = 0;
  for (const auto& s : r["statuses"]) errors += s["level"] == 2;
  EXPECT_EQ(errors, 3) << c.out;
  // ... and the daemon goes on publishing.
  EXPECT_TRUE(wait_for([&] { return d_->status().pairs() > before + published; }, 10000ms))
      << d_->log();
}

TEST_F(FoxgloveDaemon, AStalledClientSlowsNeitherThePipelineNorAnotherClient) {
  auto slow = std::async(std::launch::async, [&] { return client(port_, "slow", 6); });
  // A normal client beside the stalled one (whose 256 KiB buffer fills within a second).
  const uint64_t before = d_->status().pairs();
  const Output fast = client(port_, "check", 3);
  const uint64_t published = d_->status().pairs() - before;
  const Output s = slow.get();
  ASSERT_EQ(fast.code, 0) << fast.out;
  ASSERT_EQ(s.code, 0) << s.out;
  const json r = json::parse(fast.out.substr(fast.out.find('{')));
  ASSERT_GT(published, 10u);
  expect_most_updates(r, fast.out);
  EXPECT_TRUE(d_->alive());
}

TEST_F(FoxgloveDaemon, SceneCarriesTheRoiConesInForceAndFollowsSetRoi) {
  v1::Reply reply;
  ASSERT_TRUE(d_->request(cone_roi({0.3, 0.4}), reply)) << d_->log();
  ASSERT_TRUE(reply.has_set_roi()) << reply.DebugString();
  LineClient c(client_command(port_, "scene", 30));
  // A cone as a CylinderPrimitive: its box centred half its length below the apex (the axis
  // points down), 2 L tan(20 deg) wide, the apex end (top, +z up) of scale 0.
  const auto expect_cones = [](const json& cones, std::initializer_list<double> apex_z) {
    ASSERT_EQ(cones.size(), apex_z.size()) << cones;
    size_t i = 0;
    for (double z : apex_z) {
      const json& k = cones[i++];
      EXPECT_EQ(k["centre"], json::array({50, 0, std::lround((z - 0.125) * 1000)})) << k;
      const long d = std::lround(2 * 250 * std::tan(20 * M_PI / 180));
      EXPECT_EQ(k["size"], json::array({d, d, 250})) << k;
      EXPECT_EQ(k["top"], 0) << k;
      EXPECT_EQ(k["bottom"], 1) << k;
    }
  };
  std::string line = c.next();
  ASSERT_FALSE(line.empty()) << d_->log();
  json first = json::parse(line, nullptr, false);
  ASSERT_TRUE(first.is_object()) << line;
  expect_cones(first["cones"], {0.3, 0.4});
  for (const char* id : {"roi", "exclusions", "flow"})
    EXPECT_NE(std::find(first["ids"].begin(), first["ids"].end(), id), first["ids"].end())
        << id << line;
  // A new ROI: the next /scene that differs carries it.
  ASSERT_TRUE(d_->request(cone_roi({0.35}), reply)) << d_->log();
  ASSERT_TRUE(reply.has_set_roi());
  line = c.next();
  ASSERT_FALSE(line.empty()) << d_->log();
  const json second = json::parse(line, nullptr, false);
  ASSERT_TRUE(second.is_object()) << line;
  expect_cones(second["cones"], {0.35});
}

TEST(FoxgloveDepthFlow, TheCamerasComeFromTheDepthFlowPipelineAlone) {
  if (const std::string why = node_missing(); !why.empty()) GTEST_SKIP() << why;
  const int port = free_port();
  // The harness's service section goes on with the pipeline.
  Daemon d("  pipeline: depth_flow\nfoxglove:\n  enabled: true\n  port: " + std::to_string(port) +
               "\n  image_rate_hz: 10\n",
           "foxglove_df");
  // Running at speed: the walking scene renders each frame once at first, at a few frames per
  // second; 40 depth-flow updates in, its frames come from memory.
  v1::Request req;
  req.mutable_get_latest_depth_flow();
  ASSERT_TRUE(wait_for(
      [&] {
        v1::Reply r;
        return d.request(req, r, 500ms) && r.has_latest_depth_flow() &&
               r.latest_depth_flow().available() &&
               r.latest_depth_flow().objects().header().sequence() >= 40;
      },
      120000ms))
      << d.log();
  ASSERT_TRUE(wait_for([&] { return port_open(port); }, 10000ms)) << d.log();
  const Output c = client(port, "check", 3);
  ASSERT_EQ(c.code, 0) << c.out;
  const json r = json::parse(c.out.substr(c.out.find('{')));
  for (const char* side : {"left", "right"}) {
    const std::string topic = std::string("/camera/") + side;
    EXPECT_EQ(r["decoded"][topic], "foxglove.CompressedImage") << c.out;
    ASSERT_TRUE(r.contains("images") && r["images"].contains(topic)) << c.out;
    EXPECT_GE(r["images"][topic]["n"].get<double>(), 2) << c.out;  // the rate: the pouring test
  }
  EXPECT_EQ(r["decoded"]["/tf"], "foxglove.FrameTransform") << c.out;
  EXPECT_GE(r["counts"]["/depth_flow/objects"].get<double>(), 2) << c.out;
}

TEST(FoxgloveConfig, KeysAreCheckedAndDefaultToOffOnLoopback) {
  const DaemonConfig def = parse_daemon_config("", "t.yaml");
  EXPECT_FALSE(def.foxglove.enabled);
  EXPECT_EQ(def.foxglove.address, "127.0.0.1");
  EXPECT_EQ(def.foxglove.port, 8765);
  EXPECT_EQ(def.foxglove.image_rate_hz, 5.0);
  EXPECT_FALSE(def.foxglove.image_overlay);
  EXPECT_EQ(def.foxglove.jpeg_quality, 80);
  const DaemonConfig on = parse_daemon_config(
      "foxglove: {enabled: true, port: 9000, max_clients: 2, image_rate_hz: 2.5, image_overlay: "
      "true, jpeg_quality: 60}",
      "t.yaml");
  EXPECT_EQ(on.foxglove.image_rate_hz, 2.5);
  EXPECT_TRUE(on.foxglove.image_overlay);
  EXPECT_EQ(on.foxglove.jpeg_quality, 60);
  EXPECT_TRUE(on.foxglove.enabled);
  EXPECT_EQ(on.foxglove.port, 9000);
  EXPECT_EQ(on.foxglove.max_clients, 2);
  for (const char* bad : {"foxglove: {port: 70000}", "foxglove: {address: localhost}",
                          "foxglove: {max_clients: 0}", "foxglove: {enable: true}",
                          "foxglove: {image_rate_hz: 61}", "foxglove: {image_rate_hz: -1}",
                          "foxglove: {jpeg_quality: 0}", "foxglove: {image_overlay: 2}"}) {
    EXPECT_THROW(parse_daemon_config(bad, "t.yaml"), ConfigError) << bad;
  }
  // The emitted configuration (a recording's config.yaml) reads back the same.
  const DaemonConfig back = parse_daemon_config(daemon_config_yaml(on), "t.yaml");
  EXPECT_EQ(back.foxglove.port, 9000);
  EXPECT_TRUE(back.foxglove.enabled);
  EXPECT_EQ(back.foxglove.image_rate_hz, 2.5);
  EXPECT_TRUE(back.foxglove.image_overlay);
  EXPECT_EQ(back.foxglove.jpeg_quality, 60);
}

}  // namespace
}  // namespace stereoflow::testing
