// Camera faults injected into the real daemon: Service (its capture, flow, stereo and control
// threads, its sockets) with two V4l2Camera sources, each on a LiveUvcDevice (a fake UVC camera
// on the real clock, live_uvc_device.hpp). Clients see it through the control socket only.
// Every wait is for a condition the status shows, never for a period.
#include <array>
#include <chrono>
#include <functional>
#include <memory>
#include <string>

#include <gtest/gtest.h>
#include <zmq.hpp>

#include "daemon/capture/v4l2_camera.hpp"
#include "daemon/service/daemon_config.hpp"
#include "daemon/service/log.hpp"
#include "daemon/service/service.hpp"
#include "faults/live_uvc_device.hpp"
#include "service/daemon_harness.hpp"
#include "service/scratch_rig.hpp"

namespace stereoflow {
namespace {

using namespace std::chrono_literals;
using testing::ControlClient;
using testing::LiveUvcCamera;
using testing::LiveUvcDevice;
using testing::TempDir;
using testing::wait_for;

constexpr double kFps = 30;

/// The daemon on two live fake cameras at 320x240, 30 FPS, the right one 5 ms after the left.
class CameraFaults : public ::testing::Test {
 protected:
  void SetUp() override { start(""); }
  void TearDown() override {
    if (service_) {
      EXPECT_TRUE(status_now().failed_threads().empty()) << status_now().failed_threads(0);
      service_->stop();
    }
  }

  void start(const std::string& camera_yaml) {
    static int runs = 0;  // ipc:// paths are short (108 bytes): no test name in them
    dir_ = std::make_unique<TempDir>("cam" + std::to_string(runs++));
    const cv::Size rendered = testing::write_synthetic_calibration(dir_->path / "calib.yaml", 0.5);
    size_ = cv::Size(rendered.width / 2, rendered.height / 2);
    const std::string cam = "{source: v4l2, width: " + std::to_string(size_.width) +
                            ", height: " + std::to_string(size_.height) +
                            ", fps: " + std::to_string(kFps) + camera_yaml;
    const std::string yaml = "api:\n  pub_endpoint: ipc://" + (dir_->path / "pub.sock").string() +
                             "\n  control_endpoint: ipc://" + (dir_->path / "ctl.sock").string() +
                             "\nservice:\n  status_period_s: 0.25\n  log_level: warning\n" +
                             "cameras:\n  calibration: " + (dir_->path / "calib.yaml").string() +
                             "\n  left: " + cam +
                             ", device: /dev/v4l/by-path/fake-left}\n  right: " + cam +
                             ", device: /dev/v4l/by-path/fake-right}\n";
    const DaemonConfig config =
        parse_daemon_config(yaml, (dir_->path / "stereoflowd.yaml").string());
    set_log_level(config.service.log_level);
    std::array<std::unique_ptr<FrameSource>, 2> sources;
    for (int s = 0; s < 2; ++s) {
      cam_[s] = std::make_shared<LiveUvcCamera>(s == 0 ? "/dev/video10" : "/dev/video11",
                                                s == 0 ? 0 : 5'000'000, 7 + s);
      const SourceConfig& c = s == 0 ? config.cameras.left : config.cameras.right;
      sources[s] = std::make_unique<V4l2Camera>(c, std::make_unique<LiveUvcDevice>(cam_[s]),
                                                service_capture_log());
    }
    service_ = std::make_unique<Service>(config, nullptr, std::move(sources));
    service_->start();
    client_ = std::make_unique<ControlClient>(ctx_, config.api.control_endpoint);
    ASSERT_TRUE(wait_for(
        [&] {
          return streaming(status_now(), 0) && streaming(status_now(), 1) &&
                 status_now().pairs() >= 10;
        },
        20s))
        << status_now().DebugString();
  }

  v1::Status status_now() { return client_->status(); }
  static bool streaming(const v1::Status& s, int side) {
    return s.cameras_size() == 2 && s.cameras(side).state() == "streaming" && s.cameras(side).up();
  }
  /// Waits until `cond` holds on a fresh status; returns that status.
  v1::Status wait_status(const std::function<bool(const v1::Status&)>& cond,
                         std::chrono::milliseconds limit, bool* held = nullptr) {
    v1::Status s;
    const bool ok = wait_for(
        [&] {
          s = status_now();
          return cond(s);
        },
        limit);
    if (held) *held = ok;
    return s;
  }

  std::unique_ptr<TempDir> dir_;
  cv::Size size_;
  std::shared_ptr<LiveUvcCamera> cam_[2];
  std::unique_ptr<Service> service_;
  zmq::context_t ctx_{1};
  std::unique_ptr<ControlClient> client_;
};

TEST_F(CameraFaults,
       AnUnpluggedCameraIsBackWithinTwoSecondsOfTheReplugTheOtherUnaffectedTheGapCounted) {
  const v1::Status before = status_now();
  const auto t_unplug = std::chrono::steady_clock::now();
  cam_[0]->unplug();
  bool held = false;
  v1::Status s =
      wait_status([](const v1::Status& st) { return st.cameras(0).state() == "down"; }, 5s, &held);
  ASSERT_TRUE(held) << s.DebugString();
  EXPECT_FALSE(s.cameras(0).up());
  EXPECT_FALSE(s.cameras(0).stalled()) << "an absent camera is down, not stalled";
  // Unplugged for as long as the right camera takes to deliver another second of frames.
  const uint64_t right_frames = s.cameras(1).frames();
  s = wait_status(
      [&](const v1::Status& st) { return st.cameras(1).frames() >= right_frames + uint64_t(kFps); },
      10s, &held);
  ASSERT_TRUE(held) << s.DebugString();
  EXPECT_EQ(s.cameras(0).state(), "down");
  EXPECT_TRUE(streaming(s, 1));

  const auto t_replug = std::chrono::steady_clock::now();
  cam_[0]->replug();
  s = wait_status([](const v1::Status& st) { return streaming(st, 0); }, 10s, &held);
  const auto t_back = std::chrono::steady_clock::now();
  ASSERT_TRUE(held) << s.DebugString();
  EXPECT_LE(t_back - t_replug, 2s);

  // The gap: one outage, as long as the camera was away (from its last frame to its first).
  const double away_s = std::chrono::duration<double>(t_back - t_unplug).count();
  const double unplugged_s = std::chrono::duration<double>(t_replug - t_unplug).count();
  EXPECT_EQ(s.cameras(0).outages(), 1u);
  EXPECT_GE(s.cameras(0).outage_total_s(), unplugged_s);
  EXPECT_LE(s.cameras(0).outage_total_s(), away_s + 0.5);
  // The right camera never noticed: no outage, no drop, frames at its rate all along.
  const v1::CameraStatus& r = s.cameras(1);
  EXPECT_EQ(r.outages(), 0u);
  EXPECT_EQ(r.outage_total_s(), 0.0);
  EXPECT_EQ(r.source_drops(), before.cameras(1).source_drops());
  EXPECT_GE(static_cast<double>(r.frames() - before.cameras(1).frames()), 0.8 * kFps * away_s);
  // Pairs again.
  const uint64_t pairs = s.pairs();
  s = wait_status(
      [&](const v1::Status& st) { return st.pairs() >= pairs + 10 && st.cameras(0).frames() > 0; },
      10s, &held);
  EXPECT_TRUE(held) << s.DebugString();
  // No outage is open any more: its time stays put.
  EXPECT_EQ(status_now().cameras(0).outage_total_s(), s.cameras(0).outage_total_s());
}

TEST_F(CameraFaults, AStalledStreamIsReportedStalledTheDaemonServesOnAndRecoversWhenFramesResume) {
  cam_[0]->stall();
  bool held = false;
  // The default stall timeout (1 s): reported stalled while present and silent.
  v1::Status s =
      wait_status([](const v1::Status& st) { return st.cameras(0).stalled(); }, 10s, &held);
  ASSERT_TRUE(held) << s.DebugString();
  EXPECT_FALSE(s.cameras(0).up());
  EXPECT_FALSE(s.cameras(1).stalled());
  EXPECT_TRUE(streaming(s, 1));
  // It keeps serving requests while the camera is being reopened: status, the latest flow.
  const int opens = cam_[0]->opens();
  s = wait_status(
      [&](const v1::Status& st) { return st.cameras(0).stalled() && cam_[0]->opens() > opens; },
      10s, &held);
  ASSERT_TRUE(held) << "the stalled camera was not reopened: " << s.DebugString();
  v1::Request latest;
  latest.mutable_get_latest_flow();
  v1::Reply r;
  EXPECT_TRUE(client_->request(latest, r, 1000ms));
  EXPECT_TRUE(r.has_latest_flow());

  const uint64_t left_frames = s.cameras(0).frames();
  cam_[0]->resume();
  s = wait_status(
      [&](const v1::Status& st) {
        return streaming(st, 0) && st.cameras(0).frames() > left_frames + 10;
      },
      10s, &held);
  ASSERT_TRUE(held) << s.DebugString();
  EXPECT_FALSE(s.cameras(0).stalled());
  EXPECT_EQ(s.cameras(0).outages(), 1u);
  EXPECT_GE(s.cameras(0).outage_total_s(), 1.0);
  EXPECT_EQ(s.cameras(1).outages(), 0u);
  const uint64_t pairs = s.pairs();
  s = wait_status([&](const v1::Status& st) { return st.pairs() >= pairs + 10; }, 10s, &held);
  EXPECT_TRUE(held) << s.DebugString();
}

TEST_F(CameraFaults, CorruptAndTruncatedMjpegFramesAreDroppedAndCounted) {
  const v1::Status before = status_now();
  cam_[0]->damage_next(LiveUvcCamera::Damage::kCorrupt, 3);
  cam_[0]->damage_next(LiveUvcCamera::Damage::kTruncated, 3);
  cam_[1]->damage_next(LiveUvcCamera::Damage::kTruncated, 2);
  bool held = false;
  v1::Status s = wait_status(
      [&](const v1::Status& st) {
        return cam_[0]->damaged() == 6 && cam_[1]->damaged() == 2 &&
               st.cameras(0).frames() > before.cameras(0).frames() + 20;
      },
      10s, &held);
  ASSERT_TRUE(held) << s.DebugString();
  EXPECT_EQ(s.cameras(0).corrupt_drops() - before.cameras(0).corrupt_drops(), 6u);
  EXPECT_EQ(s.cameras(1).corrupt_drops() - before.cameras(1).corrupt_drops(), 2u);
  EXPECT_GE(s.cameras(0).source_drops() - before.cameras(0).source_drops(), 6u);
  EXPECT_EQ(s.cameras(0).size_drops(), 0u);
  EXPECT_TRUE(streaming(s, 0));
  EXPECT_EQ(s.cameras(0).outages(), 0u);
  const uint64_t pairs = s.pairs();
  s = wait_status([&](const v1::Status& st) { return st.pairs() >= pairs + 10; }, 10s, &held);
  EXPECT_TRUE(held) << s.DebugString();
}

TEST_F(CameraFaults,
       FramesOfAnotherSizeMidStreamAreDroppedCountedAndTheCameraReportedMisconfigured) {
  const cv::Size other(size_.width * 2, size_.height * 2);
  cam_[1]->send_size(other);
  bool held = false;
  v1::Status s = wait_status(
      [](const v1::Status& st) {
        return st.cameras(1).misconfigured() && st.cameras(1).size_drops() >= 10;
      },
      10s, &held);
  ASSERT_TRUE(held) << s.DebugString();
  const std::string what = std::to_string(other.width) + "x" + std::to_string(other.height);
  EXPECT_NE(s.cameras(1).problem().find("frames of " + what), std::string::npos)
      << s.cameras(1).problem();
  EXPECT_FALSE(s.cameras(0).misconfigured());
  EXPECT_EQ(s.cameras(0).size_drops(), 0u);
  EXPECT_LE(s.cameras(1).size_drops(), cam_[1]->resized());  // only those frames

  cam_[1]->send_size({});
  const uint64_t pairs = s.pairs();
  s = wait_status(
      [&](const v1::Status& st) {
        return !st.cameras(1).misconfigured() && st.pairs() >= pairs + 10;
      },
      10s, &held);
  ASSERT_TRUE(held) << s.DebugString();
  EXPECT_EQ(s.cameras(1).size_drops(), cam_[1]->resized());  // every one of them, and only them
  EXPECT_EQ(s.cameras(1).outages(), 0u);
}

}  // namespace
}  // namespace stereoflow
