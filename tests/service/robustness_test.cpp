// No frame, request or file kills the daemon: frames that do not fit the calibration, files
// that cannot be examined, a broken file on SIGHUP, an exception in a worker thread.
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <memory>
#include <string>
#include <thread>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "daemon/capture/start_clock.hpp"
#include "daemon/capture/synthetic_source.hpp"
#include "daemon/core/input_error.hpp"
#include "daemon/io/calibration_io.hpp"
#include "daemon/service/control_handler.hpp"
#include "daemon/service/daemon_config.hpp"
#include "daemon/service/depth_flow_convert.hpp"
#include "daemon/service/proto_convert.hpp"
#include "daemon/service/service.hpp"
#include "daemon/service/thread_guard.hpp"
#include "daemon/sim/pouring_scene.hpp"
#include "daemon_harness.hpp"
#include "scratch_rig.hpp"

namespace stereoflow {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using stereoflow::testing::Daemon;
using stereoflow::testing::scaled;

using testing::TempDir;

/// A path whose examination fails with ELOOP (a symlink cycle): std::filesystem's throwing
/// calls throw on it, as they do on EACCES (which root, running the tests, never gets).
fs::path looping_path(const fs::path& dir) {
  fs::create_symlink(dir / "loop_b", dir / "loop_a");
  fs::create_symlink(dir / "loop_a", dir / "loop_b");
  return dir / "loop_a";
}

using testing::write_synthetic_calibration;

std::string size_text(cv::Size s) {
  return std::to_string(s.width) + "x" + std::to_string(s.height);
}

using testing::wait_for;

/// Runs `stereoflowd ARGS...` to its end; returns its exit code (128 + signal when killed).
int run_daemon(const std::vector<std::string>& args, std::string& output) {
  std::string cmd = testing::daemon_path();
  for (const auto& a : args) cmd += " '" + a + "'";
  cmd += " 2>&1";
  FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) return -1;
  char buf[4096];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, p)) > 0) output.append(buf, n);
  const int st = ::pclose(p);
  return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

TEST(ThreadGuard, RecordsWhatEscapesAThreadInsteadOfTerminating) {
  ThreadGuard g;
  EXPECT_TRUE(g.run("quiet", [] {}));
  EXPECT_FALSE(g.any_failed());
  // What Rectifier::rectify's CV_Assert throws on a frame of another size.
  EXPECT_FALSE(g.run("flow left", [] { CV_Assert(1 == 2); }));
  EXPECT_TRUE(g.any_failed());
  EXPECT_FALSE(g.run("odd", [] { throw 42; }));
  const std::vector<std::string> f = g.failures();
  ASSERT_EQ(f.size(), 2u);
  EXPECT_EQ(f[0].rfind("flow left: ", 0), 0u) << f[0];
  EXPECT_NE(f[0].find("1 == 2"), std::string::npos) << f[0];
  EXPECT_EQ(f[1].rfind("odd: ", 0), 0u) << f[1];
}

TEST(PathChecks, AnUnexaminablePathIsAConfigurationErrorNotAnAbort) {
  TempDir t("paths");
  const fs::path loop = looping_path(t.path);
  try {
    parse_daemon_config("cameras:\n  calibration: " + loop.string() +
                            "\n  left: {source: replay, sequence_dir: " + loop.string() + "}\n",
                        "t.yaml");
    FAIL() << "accepted";
  } catch (const ConfigError& e) {
    std::string all;
    for (const auto& l : e.errors()) all += l + "\n";
    EXPECT_NE(all.find("cameras.calibration: " + loop.string() + ": cannot examine it"),
              std::string::npos)
        << all;
    EXPECT_NE(all.find("cameras.left.sequence_dir: " + loop.string() + ": "), std::string::npos)
        << all;
  }
  EXPECT_THROW(load_calibration(loop), InputError);

  // --check-config reports it and exits 2 (it aborted with std::filesystem_error).
  const fs::path cfg = t.path / "c.yaml";
  std::ofstream(cfg) << "cameras:\n  calibration: " << loop.string() << "\n";
  std::string out;
  EXPECT_EQ(run_daemon({"--check-config", cfg.string()}, out), 2) << out;
  EXPECT_NE(out.find("cannot examine it"), std::string::npos) << out;
}

TEST(Config, ReconnectDelayOfZeroIsRejectedWithItsRange) {
  try {
    parse_daemon_config("cameras:\n  left: {reconnect_min_s: 0}\n", "t.yaml");
    FAIL() << "a zero reopen delay (a busy loop while the camera is absent) was accepted";
  } catch (const ConfigError& e) {
    ASSERT_EQ(e.errors().size(), 1u) << e.what();
    EXPECT_NE(e.errors()[0].find("cameras.left.reconnect_min_s"), std::string::npos) << e.what();
    EXPECT_NE(e.errors()[0].find("0.05"), std::string::npos) << e.what();
  }
}

TEST(FrameSize, FramesOfAnotherSizeThanTheCalibrationAreDroppedAndReported) {
  TempDir t("framesize");
  // The calibration is for half the size the synthetic cameras render.
  const cv::Size rendered = write_synthetic_calibration(t.path / "calib.yaml", 0.5);
  const cv::Size calibrated(rendered.width / 2, rendered.height / 2);
  Daemon d("cameras:\n  calibration: " + (t.path / "calib.yaml").string() + "\n", "framesize");
  v1::Status st;
  ASSERT_TRUE(wait_for(
      [&] {
        if (!d.alive()) return true;
        v1::Request req;
        req.mutable_get_status();
        v1::Reply r;
        if (!d.request(req, r, 1000ms)) return false;
        st = r.status();
        return st.cameras_size() == 2 && st.cameras(0).size_drops() > 0 &&
               st.cameras(1).size_drops() > 0;
      },
      20s))
      << d.log();
  ASSERT_TRUE(d.alive()) << "the daemon died on a frame of the wrong size:\n" << d.log();
  for (const v1::CameraStatus& c : st.cameras()) {
    EXPECT_TRUE(c.misconfigured()) << c.side();
    EXPECT_NE(c.problem().find("frames of " + size_text(rendered)), std::string::npos)
        << c.problem();
    EXPECT_NE(c.problem().find("calibration is for " + size_text(calibrated)), std::string::npos)
        << c.problem();
  }
  EXPECT_EQ(st.pairs(), 0u);
  EXPECT_EQ(st.failed_threads_size(), 0);
  // Rate-limited: one line per camera so far, not one per frame.
  const std::string log = d.log();
  size_t lines = 0;
  for (size_t at = log.find("but the calibration is for"); at != std::string::npos;
       at = log.find("but the calibration is for", at + 1))
    ++lines;
  EXPECT_EQ(lines, 2u) << log;
  EXPECT_EQ(d.stop(), 0) << d.log();
}

TEST(FrameSize, AV4l2CameraSetToAnotherSizeThanTheCalibrationRefusesToStart) {
  TempDir t("v4l2size");
  const cv::Size calibrated = write_synthetic_calibration(t.path / "calib.yaml", 1.0);
  Daemon d("cameras:\n  calibration: " + (t.path / "calib.yaml").string() +
               "\n  left: {source: v4l2, device: /dev/sf-no-such-camera, width: 320, height: 240}"
               "\n  right: {source: v4l2, device: /dev/sf-no-such-camera-2, width: " +
               std::to_string(calibrated.width) + ", height: " + std::to_string(calibrated.height) +
               "}\n",
           "v4l2size");
  // Without the check it runs with both cameras down (and every frame would be dropped).
  ASSERT_TRUE(wait_for([&] { return !d.alive(); }, 10s)) << d.log();
  EXPECT_EQ(d.stop(), 1);
  EXPECT_NE(d.log().find("cameras.left: width x height 320x240 differs from the calibration's " +
                         size_text(calibrated)),
            std::string::npos)
      << d.log();
}

TEST(Reload, ABrokenFileOnSighupKeepsTheRunningConfigurationAndSaysWhy) {
  TempDir t("reload");
  const fs::path loop = looping_path(t.path);
  Daemon d("", "reload");
  ASSERT_TRUE(d.wait_ready()) << d.log();
  const auto reload_error = [&] {
    v1::Request req;
    req.mutable_get_status();
    v1::Reply r;
    return d.request(req, r, 1000ms) ? r.status().reload_error() : std::string("(no answer)");
  };
  EXPECT_EQ(reload_error(), "");
  const std::string good = [&] {
    std::ifstream f(d.config_path());
    return std::string(std::istreambuf_iterator<char>(f), {});
  }();
  // A path the reload cannot examine (std::filesystem_error escaped the reload and ended the
  // process), then a YAML error.
  std::ofstream(d.config_path(), std::ios::app)
      << "cameras:\n  calibration: " << loop.string() << "\n";
  d.signal(SIGHUP);
  ASSERT_TRUE(wait_for(
      [&] { return !d.alive() || reload_error().find("cannot examine") != std::string::npos; },
      10s))
      << reload_error() << "\n"
      << d.log();
  ASSERT_TRUE(d.alive()) << d.log();
  const std::string first = reload_error();
  std::ofstream(d.config_path()) << good << "service: [unclosed\n";
  d.signal(SIGHUP);
  ASSERT_TRUE(wait_for(
      [&] { return !d.alive() || (!reload_error().empty() && reload_error() != first); }, 10s))
      << reload_error();
  EXPECT_NE(reload_error().find(d.config_path()), std::string::npos) << reload_error();
  ASSERT_TRUE(d.alive()) << d.log();
  EXPECT_TRUE(d.wait_ready()) << d.log();  // still publishing with the running configuration
  std::ofstream(d.config_path()) << good;
  d.signal(SIGHUP);
  EXPECT_TRUE(wait_for([&] { return reload_error().empty(); }, 10s)) << reload_error();
  EXPECT_EQ(d.stop(), 0) << d.log();
}

// A real ServiceState for the synthetic rig, no threads (as in control_handler_test.cpp).
class HostileRequests : public ::testing::Test {
 protected:
  void SetUp() override {
    DaemonConfig c;
    c.service.pipeline = PipelineMode::kBoth;  // StreamOdometry needs the depth-flow pipeline
    state_ =
        std::make_unique<ServiceState>(c, std::make_shared<const Rectifier>(rig_calibration(c)));
    handler_ = std::make_unique<ControlHandler>(*state_);
  }
  v1::Reply call(const v1::Request& req) {
    v1::Reply r;
    handler_->handle(req, r);
    return r;
  }
  std::unique_ptr<ServiceState> state_;
  std::unique_ptr<ControlHandler> handler_;
};

TEST_F(HostileRequests, SetParamsIsCappedAndNamesEachParameterOnce) {
  v1::Request req;
  for (int i = 0; i < 2; ++i) {
    auto* p = req.mutable_set_params()->add_params();
    p->set_name("pipeline.stereo.match_threshold");
    p->set_value(20 + i);
  }
  const uint64_t v0 = state_->params_version();
  v1::Reply r = call(req);
  ASSERT_TRUE(r.has_error());
  EXPECT_EQ(r.error().code(), v1::Error::INVALID_ARGUMENT);
  EXPECT_EQ(r.error().field(), "set_params.params[1].name");
  EXPECT_EQ(state_->params_version(), v0);

  v1::Request many;
  for (int i = 0; i <= kMaxSetParams; ++i) many.mutable_set_params()->add_params()->set_name("x");
  r = call(many);
  EXPECT_EQ(r.error().code(), v1::Error::OUT_OF_RANGE);
  EXPECT_EQ(r.error().field(), "set_params.params");
  EXPECT_NE(r.error().message().find(std::to_string(kMaxSetParams)), std::string::npos)
      << r.error().message();
}

TEST_F(HostileRequests, TimeStampsFarAheadOfTheClockAreRefusedAndLockNothingOut) {
  v1::Request pose;
  pose.mutable_set_camera_pose()->set_t_ns(std::numeric_limits<int64_t>::max());
  for (int i = 0; i < 16; ++i)
    pose.mutable_set_camera_pose()->add_t_world_camera(i % 5 == 0 ? 1.0 : 0.0);
  v1::Reply r = call(pose);
  ASSERT_TRUE(r.has_error());
  EXPECT_EQ(r.error().code(), v1::Error::OUT_OF_RANGE);
  EXPECT_EQ(r.error().field(), "set_camera_pose.t_ns");
  EXPECT_FALSE(state_->pose_streamed());
  pose.mutable_set_camera_pose()->set_t_ns(monotonic_now_ns() +
                                           kMaxTimeAheadNs / 2);  // a prediction: fine
  EXPECT_TRUE(call(pose).has_set_camera_pose());

  v1::Request odo;
  auto* s = odo.mutable_stream_odometry()->add_samples();
  s->set_t_ns(std::numeric_limits<int64_t>::max());
  s->mutable_twist()->mutable_linear_mps()->set_x(0.1);
  s->mutable_twist()->mutable_angular_radps();
  r = call(odo);
  ASSERT_TRUE(r.has_error());
  EXPECT_EQ(r.error().field(), "stream_odometry.samples[0].t_ns");
  // A sample now is still accepted: nothing was stored from the one far ahead.
  s->set_t_ns(0);
  r = call(odo);
  ASSERT_TRUE(r.has_stream_odometry()) << r.error().message();
  EXPECT_EQ(r.stream_odometry().accepted(), 1u);
}

TEST_F(HostileRequests, TheOdometryInboxKeepsTheNewestSamplesInOrder) {
  const size_t n = ServiceState::kMaxPendingOdometry + 100;
  std::vector<OdometryInput> in(n);
  for (size_t i = 0; i < n; ++i) in[i].t_ns = static_cast<int64_t>(i + 1);
  EXPECT_EQ(state_->add_odometry(std::vector<OdometryInput>(in.begin(), in.begin() + 10)), 10u);
  EXPECT_EQ(state_->add_odometry(std::vector<OdometryInput>(in.begin() + 10, in.end())), n);
  std::vector<OdometryInput> out;
  state_->take_odometry(out);
  ASSERT_EQ(out.size(), ServiceState::kMaxPendingOdometry);
  for (size_t i = 0; i < out.size(); ++i)
    ASSERT_EQ(out[i].t_ns, static_cast<int64_t>(n - out.size() + i + 1)) << i;
  state_->take_odometry(out);
  EXPECT_TRUE(out.empty());
  state_->add_odometry({in.back()});
  state_->take_odometry(out);
  ASSERT_EQ(out.size(), 1u);
}

TEST(Printable, EscapesControlCharactersBeforeTheyReachTheLog) {
  EXPECT_EQ(printable("rec\n<3>forged line\x1b[2J\x7f\\ok"),
            "rec\\n<3>forged line\\x1b[2J\\x7f\\\\ok");
  EXPECT_EQ(printable(std::string(300, 'a')).size(), 203u);
  EXPECT_EQ(printable(std::string("a\0b", 3)), "a\\x00b");
}

/// A DEALER on the control socket that keeps its replies apart from the other peers'.
struct Peer {
  zmq::socket_t sock;
  Peer(zmq::context_t& ctx, const std::string& endpoint) : sock(ctx, zmq::socket_type::dealer) {
    sock.set(zmq::sockopt::linger, 0);
    sock.connect(endpoint);
  }
  void send(const v1::Request& r) {
    sock.send(zmq::buffer(r.SerializeAsString()), zmq::send_flags::none);
  }
  bool ready(std::chrono::milliseconds t) {
    zmq::pollitem_t item{static_cast<void*>(sock), 0, ZMQ_POLLIN, 0};
    zmq::poll(&item, 1, t);
    return (item.revents & ZMQ_POLLIN) != 0;
  }
  bool recv(v1::Reply& r, std::chrono::milliseconds t) {
    if (!ready(t)) return false;
    zmq::message_t m;
    return sock.recv(m) && r.ParseFromArray(m.data(), static_cast<int>(m.size()));
  }
};

// `slow` has just sent a request that waits (a fit, a snapshot); `b` sends GetStatus until the
// daemon counts that request (taken) and each GetStatus, or `slow`'s reply is there. True when
// the GetStatus were answered while `slow`'s request was still pending: with that request on
// the control thread the first GetStatus would wait for its end. `before`: control_requests
// of a GetStatus answered just before `slow` sent.
bool status_answered_meanwhile(Peer& slow, Peer& b, uint64_t before, const std::string& log) {
  v1::Request status;
  status.set_request_id(8);
  status.mutable_get_status();
  v1::Reply rb;
  uint64_t sent = 0;
  do {
    b.send(status);
    ++sent;
    if (!b.recv(rb, scaled(10000ms)) || !rb.has_status()) {
      ADD_FAILURE() << "GetStatus unanswered\n" << log;
      return false;
    }
    EXPECT_EQ(rb.request_id(), 8u);
  } while (rb.status().control_requests() < before + sent + 1 && !slow.ready(0ms));
  return !slow.ready(0ms);
}

TEST(FitOpening, TheControlSocketAnswersWhileAFitRuns) {
  Daemon d("", "fitbusy");
  ASSERT_TRUE(d.wait_ready()) << d.log();
  // The largest rim a FitOpening takes: 4096 points on the synthetic receiver's circle.
  const PouringLayout L;
  v1::Request fit;
  fit.set_request_id(7);
  v1::FitOpening* m = fit.mutable_fit_opening();
  for (int i = 0; i < 4096; ++i) {
    const double a = 2 * CV_PI * i / 4096;
    m->add_polyline(L.receiver_radius_m * std::cos(a));
    m->add_polyline(L.receiver_radius_m * std::sin(a));
    m->add_polyline(0.0);
  }
  const double T[16] = {1, 0, 0, L.receiver_centre_m[0],
                        0, 1, 0, L.receiver_centre_m[1],
                        0, 0, 1, L.receiver_centre_m[2] + L.rim_height_m,
                        0, 0, 0, 1};
  for (double v : T) m->add_t_world_container(v);
  v1::Request status;
  status.set_request_id(8);
  status.mutable_get_status();

  Peer a(d.ctx(), d.control_endpoint()), b(d.ctx(), d.control_endpoint()),
      c(d.ctx(), d.control_endpoint());
  v1::Reply rb;
  b.send(status);
  ASSERT_TRUE(b.recv(rb, scaled(10000ms))) << d.log();
  const uint64_t before = rb.status().control_requests();  // this GetStatus included
  a.send(fit);
  // Answered while the fit still runs: its reply has not come yet.
  EXPECT_TRUE(status_answered_meanwhile(a, b, before, d.log()))
      << "the fit was answered before a GetStatus sent after it";
  // A second fit meanwhile is refused, not queued.
  fit.set_request_id(9);
  c.send(fit);
  v1::Reply rc;
  ASSERT_TRUE(c.recv(rc, scaled(10000ms))) << d.log();
  EXPECT_EQ(rc.request_id(), 9u);
  ASSERT_TRUE(rc.has_error());
  EXPECT_EQ(rc.error().code(), v1::Error::UNAVAILABLE) << rc.error().message();
  // The fit's reply reaches the peer that asked, and only it.
  v1::Reply ra;
  ASSERT_TRUE(a.recv(ra, scaled(30000ms))) << d.log();
  EXPECT_EQ(ra.request_id(), 7u);
  EXPECT_TRUE(ra.has_fit_opening()) << ra.error().message();
  EXPECT_FALSE(b.ready(0ms));
  EXPECT_FALSE(c.ready(0ms));
  EXPECT_EQ(d.stop(), 0) << d.log();
}

// GetSnapshot waits for the next processed pair (here up to half a second: cameras at 2 FPS);
// a GetStatus sent meanwhile is answered before it. A first attempt may meet a pair that was
// about to be processed, so it is tried a few times; with the snapshot on the control thread no
// attempt can succeed.
TEST(Snapshot, TheControlSocketAnswersWhileASnapshotWaitsForItsPair) {
  Daemon d("cameras:\n  left: {fps: 2}\n  right: {fps: 2}\n", "snapbusy");
  ASSERT_TRUE(d.wait_ready()) << d.log();
  v1::Request snap;
  snap.set_request_id(7);
  snap.mutable_get_snapshot();
  v1::Request status;
  status.set_request_id(8);
  status.mutable_get_status();
  Peer a(d.ctx(), d.control_endpoint()), b(d.ctx(), d.control_endpoint());
  bool answered_meanwhile = false;
  for (int attempt = 0; attempt < 5 && !answered_meanwhile; ++attempt) {
    v1::Reply rb;
    b.send(status);
    ASSERT_TRUE(b.recv(rb, scaled(10000ms))) << d.log();
    const uint64_t before = rb.status().control_requests();  // this GetStatus included
    a.send(snap);
    answered_meanwhile = status_answered_meanwhile(a, b, before, d.log());
    v1::Reply ra;
    ASSERT_TRUE(a.recv(ra, scaled(10000ms))) << d.log();
    EXPECT_EQ(ra.request_id(), 7u);
    EXPECT_TRUE(ra.has_snapshot()) << ra.error().message();
  }
  EXPECT_TRUE(answered_meanwhile)
      << "no GetStatus was answered while a GetSnapshot waited for its pair";
  EXPECT_EQ(d.stop(), 0) << d.log();
}

// The request size limit is sized to the largest valid request, not far above it.
TEST(RequestLimits, TheLargestValidRequestsFitTheSizeLimit) {
  v1::Request odo;
  for (int i = 0; i < kMaxOdometrySamples; ++i) {
    v1::OdometrySample* s = odo.mutable_stream_odometry()->add_samples();
    s->set_t_ns(std::numeric_limits<int64_t>::max() - 1024 + i);
    for (int k = 0; k < 16; ++k) s->mutable_pose()->add_m(1.0 / 3.0);
  }
  v1::Request fit;
  for (int i = 0; i < 3 * 4096; ++i) fit.mutable_fit_opening()->add_polyline(1.0 / 3.0);
  for (int i = 0; i < 16; ++i) fit.mutable_fit_opening()->add_t_world_container(1.0 / 3.0);
  v1::Request roi;
  const auto vec = [](v1::Vec3* v) { v->set_x(1.0 / 3), v->set_y(1.0 / 3), v->set_z(1.0 / 3); };
  for (int i = 0; i < kMaxRoiVolumes; ++i) {
    v1::RoiCone* c = roi.mutable_set_roi()->add_cones();
    vec(c->mutable_apex()), vec(c->mutable_axis());
    c->set_half_angle_deg(1.0 / 3), c->set_length_m(1.0 / 3), c->set_apply(v1::ROI_APPLY_POINTS);
    for (auto* b : {roi.mutable_set_roi()->add_boxes(), roi.mutable_set_roi()->add_exclusions()}) {
      vec(b->mutable_min()), vec(b->mutable_max());
      b->set_apply(v1::ROI_APPLY_POINTS);
    }
  }
  size_t largest = 0;
  for (const v1::Request* r : {&odo, &fit, &roi}) {
    EXPECT_LE(r->ByteSizeLong(), ControlHandler::kMaxRequestBytes) << r->kind_case();
    largest = std::max(largest, r->ByteSizeLong());
  }
  EXPECT_GT(largest, ControlHandler::kMaxRequestBytes / 4)
      << "the limit is far above any valid request";
}

TEST(RequestLimits, ABoundedPublisherQueueByDefault) {
  // A few seconds of the pouring pipeline's messages (flow + flow.summary at 60 pairs/s).
  EXPECT_LE(ApiConfig{}.pub_hwm, 5 * 2 * 60);
  EXPECT_GE(ApiConfig{}.pub_hwm, 2 * 60);
}

TEST(RequestLimits, MultipartFloodsAndOversizedRequestsAreRefusedAndTheDaemonServesOn) {
  Daemon d("", "reqlimits");
  ASSERT_TRUE(d.wait_ready()) << d.log();
  Peer flood(d.ctx(), d.control_endpoint());
  const int kFrames = 20000;
  for (int i = 0; i < kFrames; ++i) flood.sock.send(zmq::str_buffer("x"), zmq::send_flags::sndmore);
  flood.sock.send(zmq::str_buffer("x"), zmq::send_flags::none);
  v1::Reply r;
  ASSERT_TRUE(flood.recv(r, scaled(10000ms))) << d.log();
  ASSERT_TRUE(r.has_error());
  EXPECT_EQ(r.error().code(), v1::Error::DECODE);
  EXPECT_NE(r.error().message().find("got " + std::to_string(kFrames + 1)), std::string::npos)
      << r.error().message();

  // Over the socket's limit: ZeroMQ drops the connection, nothing is answered or allocated.
  Peer big(d.ctx(), d.control_endpoint());
  const std::string huge(ControlHandler::kMaxRequestBytes + 4096, 'x');
  big.sock.send(zmq::buffer(huge), zmq::send_flags::none);
  // Between the handler's limit and the socket's: answered with DECODE.
  Peer over(d.ctx(), d.control_endpoint());
  over.sock.send(zmq::buffer(huge.data(), ControlHandler::kMaxRequestBytes + 1),
                 zmq::send_flags::none);
  ASSERT_TRUE(over.recv(r, scaled(10000ms))) << d.log();
  EXPECT_EQ(r.error().code(), v1::Error::DECODE);
  EXPECT_FALSE(big.ready(0ms));
  EXPECT_TRUE(d.alive());
  EXPECT_TRUE(d.status().cameras_size() == 2);
  EXPECT_EQ(d.stop(), 0) << d.log();
}

}  // namespace
}  // namespace stereoflow
