// stereoflow::Client against the real stereoflowd (synthetic pouring scene, ipc:// sockets in a
// temporary directory), and against an endpoint with no daemon.
#include "stereoflow/client.hpp"

#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <limits>
#include <mutex>
#include <thread>

#include <gtest/gtest.h>

#include "daemon_process.hpp"

namespace stereoflow::client {
namespace {

using namespace std::chrono_literals;
using testing::DaemonProcess;
using testing::eventually;
using testing::frames_csv_rows;
using testing::SharedDaemonTest;
using testing::TempDir;

TEST(ClientNoDaemon, RequestsTimeOutWithinTheirTimeoutAndReportTheEndpoint) {
  TempDir dir;
  ClientOptions o;
  o.control_endpoint = "ipc://" + (dir.path() / "nobody.sock").string();
  o.pub_endpoint = "ipc://" + (dir.path() / "nobody-pub.sock").string();
  o.request_timeout = 200ms;
  o.read_retries = 1;
  Client c(o);

  auto t0 = std::chrono::steady_clock::now();
  const auto st = c.status();
  const auto read_elapsed = std::chrono::steady_clock::now() - t0;
  ASSERT_FALSE(st.ok());
  EXPECT_EQ(st.error().code, ErrorCode::kTimeout);
  EXPECT_FALSE(st.error().from_daemon());
  EXPECT_NE(st.error().message.find(o.control_endpoint), std::string::npos) << st.error().message;
  EXPECT_NE(st.error().message.find("2 attempts"), std::string::npos) << st.error().message;
  // Two attempts of 200 ms: generous bound, the point is "no hang".
  EXPECT_LT(read_elapsed, 3s);

  // A request that changes state is sent once, then reported.
  t0 = std::chrono::steady_clock::now();
  Roi roi;
  roi.cones.push_back({});
  const auto v = c.set_roi(roi);
  const auto write_elapsed = std::chrono::steady_clock::now() - t0;
  ASSERT_FALSE(v.ok());
  EXPECT_EQ(v.error().code, ErrorCode::kTimeout);
  EXPECT_NE(v.error().message.find("1 attempt"), std::string::npos) << v.error().message;
  EXPECT_LT(write_elapsed, 3s);

  // The socket was recreated after each timeout: the client still works (and times out again).
  EXPECT_EQ(c.latest().error().code, ErrorCode::kTimeout);

  // Subscribing without a daemon is fine (the SUB socket connects when the daemon appears).
  ASSERT_TRUE(c.subscribe({.on_frame = {},
                           .on_summary = [](const SummaryMessage&) {},
                           .on_status = {},
                           .on_error = {},
                           .on_depth_flow = {},
                           .on_objects = {},
                           .on_avoidance = {}}));
  c.unsubscribe();
  EXPECT_EQ(c.subscriber_stats().summaries, 0u);
}

TEST(ClientNoDaemon, MalformedEndpointIsATransportError) {
  ClientOptions o;
  o.control_endpoint = "nonsense://x";
  o.pub_endpoint = "nonsense://y";
  Client c(o);
  const auto st = c.status();
  ASSERT_FALSE(st.ok());
  EXPECT_EQ(st.error().code, ErrorCode::kTransport);
  const auto sub = c.subscribe({.on_frame = [](const FlowFrame&) {},
                                .on_summary = {},
                                .on_status = {},
                                .on_error = {},
                                .on_depth_flow = {},
                                .on_objects = {},
                                .on_avoidance = {}});
  ASSERT_FALSE(sub.ok());
  EXPECT_EQ(sub.error().code, ErrorCode::kTransport);
}

TEST(ClientErrors, ToStringNamesCodeMessageAndField) {
  const Error e{ErrorCode::kOutOfRange, "must be in (0, 90)", "set_roi.cones[0].half_angle_deg"};
  EXPECT_EQ(e.to_string(),
            "OUT_OF_RANGE: must be in (0, 90) (field set_roi.cones[0].half_angle_deg)");
  EXPECT_TRUE(e.from_daemon());
  EXPECT_STREQ(error_code_name(ErrorCode::kTimeout), "TIMEOUT");
}

class ClientDaemon : public SharedDaemonTest<ClientDaemon> {};

// Subscribes to the summaries only, appending each to `seen` under `m`.
Result<void> subscribe_summaries(Client& c, std::mutex& m, std::vector<SummaryMessage>& seen) {
  return c.subscribe({.on_frame = {},
                      .on_summary =
                          [&m, &seen](const SummaryMessage& s) {
                            std::lock_guard lock(m);
                            seen.push_back(s);
                          },
                      .on_status = {},
                      .on_error = {},
                      .on_depth_flow = {},
                      .on_objects = {},
                      .on_avoidance = {}});
}

TEST_F(ClientDaemon, LateJoinerGetsTheLatestFrameAtOnce) {
  Client c(daemon_->options());
  const auto r = c.latest(true);
  ASSERT_TRUE(r.ok()) << r.error().to_string();
  ASSERT_TRUE(r.value().has_value());
  const FlowFrame& f = *r.value();
  EXPECT_GT(f.header.sequence, 0u);
  EXPECT_EQ(f.header.frame_id, "world");
  EXPECT_GT(f.header.t_left_ns, 0);
  EXPECT_GE(f.header.t_done_ns, f.header.t_left_ns);
  EXPECT_EQ(f.points.size(), f.summary.n_points);
  for (const auto& p : f.points) {
    ASSERT_TRUE(std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z));
  }
  // Without points the reply carries the summary only.
  const auto small = c.latest(false);
  ASSERT_TRUE(small.ok() && small.value().has_value());
  EXPECT_TRUE(small.value()->points.empty());
}

TEST_F(ClientDaemon, SubscriptionDeliversFramesSummariesAndStatusOnItsOwnThread) {
  Client c(daemon_->options());
  std::mutex m;
  std::vector<uint64_t> summary_seq;
  std::atomic<int> frames{0}, statuses{0};
  std::atomic<bool> wrong_thread{false}, bad_frame{false};
  const auto test_thread = std::this_thread::get_id();
  Subscription s;
  s.on_summary = [&](const SummaryMessage& msg) {
    if (std::this_thread::get_id() == test_thread) wrong_thread = true;
    std::lock_guard lock(m);
    summary_seq.push_back(msg.header.sequence);
  };
  s.on_frame = [&](const FlowFrame& f) {
    if (f.points.size() != f.summary.n_points) bad_frame = true;
    ++frames;
  };
  s.on_status = [&](const Status& st) {
    if (!st.cameras.empty()) ++statuses;
  };
  ASSERT_TRUE(c.subscribe(s));
  EXPECT_TRUE(eventually([&] {
    std::lock_guard lock(m);
    return summary_seq.size() >= 20 && frames >= 20 && statuses >= 2;
  })) << "summaries "
      << summary_seq.size() << " frames " << frames << " statuses " << statuses;
  c.unsubscribe();
  EXPECT_FALSE(wrong_thread);
  EXPECT_FALSE(bad_frame);
  std::lock_guard lock(m);
  for (size_t i = 1; i < summary_seq.size(); ++i) EXPECT_GT(summary_seq[i], summary_seq[i - 1]);
  const auto stats = c.subscriber_stats();
  EXPECT_EQ(stats.summaries, summary_seq.size());
  EXPECT_EQ(stats.decode_errors, 0u);
  EXPECT_GE(stats.frames, 20u);
}

// "flow" is a prefix of "flow.summary" for ZeroMQ's filter: the client must match exactly.
TEST_F(ClientDaemon, FrameOnlySubscriberGetsNoSummaries) {
  Client c(daemon_->options());
  std::atomic<int> frames{0};
  ASSERT_TRUE(c.subscribe({.on_frame = [&](const FlowFrame&) { ++frames; },
                           .on_summary = {},
                           .on_status = {},
                           .on_error = {},
                           .on_depth_flow = {},
                           .on_objects = {},
                           .on_avoidance = {}}));
  EXPECT_TRUE(eventually([&] { return frames >= 10; }));
  c.unsubscribe();
  EXPECT_EQ(c.subscriber_stats().summaries, 0u);
  EXPECT_GE(c.subscriber_stats().frames, 10u);
}

TEST_F(ClientDaemon, RoiVersionIsEchoedAndFlowOutsideTheRoiDisappears) {
  Client c(daemon_->options());
  std::mutex m;
  std::vector<SummaryMessage> seen;
  ASSERT_TRUE(subscribe_summaries(c, m, seen));
  // The synthetic scene pours: flow shows up without an ROI.
  ASSERT_TRUE(eventually(
      [&] {
        std::lock_guard lock(m);
        for (const auto& s : seen)
          if (s.summary.flow && s.summary.n_points > 0) return true;
        return false;
      },
      20s))
      << "no flow seen in the synthetic scene";

  // A cone one metre away from the scene: nothing is inside it.
  Roi far;
  far.cones.push_back({{1.0, 1.0, 1.0}, {0, 0, 1}, 10.0, 0.1, std::nullopt});
  const auto v = c.set_roi(far);
  ASSERT_TRUE(v.ok()) << v.error().to_string();
  ASSERT_TRUE(eventually([&] {
    std::lock_guard lock(m);
    int n = 0;
    for (const auto& s : seen) n += s.header.roi_version == v.value() ? 1 : 0;
    return n >= 30;
  })) << "frames never carried roi_version "
      << v.value();
  {
    std::lock_guard lock(m);
    for (const auto& s : seen) {
      if (s.header.roi_version != v.value()) continue;
      EXPECT_EQ(s.summary.n_points, 0u) << "sequence " << s.header.sequence;
      EXPECT_FALSE(s.summary.flow);
    }
    seen.clear();
  }
  const auto status = c.status();
  ASSERT_TRUE(status.ok());
  EXPECT_EQ(status->roi_version, v.value());

  // Clearing gives a newer version and the flow comes back.
  const auto v2 = c.clear_roi();
  ASSERT_TRUE(v2.ok());
  EXPECT_GT(v2.value(), v.value());
  EXPECT_TRUE(eventually(
      [&] {
        std::lock_guard lock(m);
        for (const auto& s : seen)
          if (s.header.roi_version == v2.value() && s.summary.flow) return true;
        return false;
      },
      20s));
  c.unsubscribe();
}

// The source container through the client: a box around the whole scene removes every point;
// its pose stream moves it away (the flow returns) and back (gone again); clearing brings the
// flow back; a bad polygon is refused with the daemon's code and field.
TEST_F(ClientDaemon, SourceContainerRemovesTheFlowAndFollowsItsPoseStream) {
  Client c(daemon_->options());
  std::mutex m;
  std::vector<SummaryMessage> seen;
  ASSERT_TRUE(subscribe_summaries(c, m, seen));
  const auto flow_seen = [&] {
    std::lock_guard lock(m);
    for (const auto& s : seen)
      if (s.summary.flow && s.summary.n_points > 0) return true;
    return false;
  };
  const auto quiet = [&] {  // the last 30 summaries have no point
    std::lock_guard lock(m);
    if (seen.size() < 30) return false;
    for (size_t i = seen.size() - 30; i < seen.size(); ++i)
      if (seen[i].summary.n_points > 0) return false;
    return true;
  };
  const auto restart = [&] {
    std::lock_guard lock(m);
    seen.clear();
  };
  ASSERT_TRUE(eventually(flow_seen, 20s)) << "no flow seen in the synthetic scene";
  SourceContainer box;
  box.box_min = {-4.9, -4.9, -4.9};
  box.box_max = {4.9, 4.9, 4.9};
  box.spout = {5, 5, 5};
  box.keep_radius_m = 0.01;
  const auto v = c.set_source_container(box);
  ASSERT_TRUE(v.ok()) << v.error().to_string();
  restart();
  EXPECT_TRUE(eventually(quiet, 20s)) << "points inside the container remained";
  Transform4d T = identity_transform();
  T[3] = 20;  // x: 20 m away
  const auto held = c.set_container_pose(0, T);
  ASSERT_TRUE(held.ok()) << held.error().to_string();
  EXPECT_EQ(held.value(), 1u);
  restart();
  EXPECT_TRUE(eventually(flow_seen, 20s)) << "the container's pose did not move it away";
  T[3] = 0;
  const auto held2 = c.set_container_pose(0, T);
  ASSERT_TRUE(held2.ok()) << held2.error().to_string();
  EXPECT_GE(held2.value(), 1u);  // 2, or 1 when no frame was captured since (same "now": replaced)
  restart();
  EXPECT_TRUE(eventually(quiet, 20s)) << "the container's pose did not bring it back";
  const auto v2 = c.clear_source_container();
  ASSERT_TRUE(v2.ok()) << v2.error().to_string();
  EXPECT_GT(v2.value(), v.value());
  restart();
  EXPECT_TRUE(eventually(flow_seen, 20s)) << "the flow did not come back after the clear";
  c.unsubscribe();

  SourceContainer bad;
  bad.shape = SourceContainer::Shape::kPrism;
  bad.polygon = {{0, 0}, {0.1, 0}, {0.02, 0.01}, {0, 0.1}};
  bad.z_max_m = 0.1;
  const auto r = c.set_source_container(bad);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().code, ErrorCode::kOutOfRange) << r.error().to_string();
  EXPECT_EQ(r.error().field, "set_source_container.prism.polygon");
}

TEST_F(ClientDaemon, InvalidRequestsReturnTheDaemonsCodeAndField) {
  Client c(daemon_->options());
  Roi bad;
  bad.cones.push_back({{0, 0, 0.1}, {0, 0, 1}, 95.0, 0.2, std::nullopt});
  const auto r = c.set_roi(bad);
  ASSERT_FALSE(r.ok());
  EXPECT_TRUE(r.error().from_daemon());
  EXPECT_EQ(r.error().code, ErrorCode::kOutOfRange) << r.error().to_string();
  EXPECT_NE(r.error().field.find("cones[0].half_angle_deg"), std::string::npos) << r.error().field;

  Roi nan_roi;
  nan_roi.cones.push_back(
      {{std::numeric_limits<double>::quiet_NaN(), 0, 0}, {0, 0, 1}, 20.0, 0.2, std::nullopt});
  const auto rn = c.set_roi(nan_roi);
  ASSERT_FALSE(rn.ok());
  EXPECT_EQ(rn.error().code, ErrorCode::kInvalidArgument) << rn.error().to_string();
  EXPECT_NE(rn.error().field.find("apex"), std::string::npos) << rn.error().field;

  const auto p = c.set_params({{"no.such.param", 1}});
  ASSERT_FALSE(p.ok());
  EXPECT_EQ(p.error().code, ErrorCode::kNotFound) << p.error().to_string();
  EXPECT_NE(p.error().field.find("set_params.params[0]"), std::string::npos);

  const auto stop = c.stop_recording();  // not recording
  ASSERT_FALSE(stop.ok());
  EXPECT_EQ(stop.error().code, ErrorCode::kFailedPrecondition) << stop.error().to_string();

  Transform4d T = identity_transform();
  T[3] = std::numeric_limits<double>::infinity();
  const auto pose = c.set_camera_pose(0, T);
  ASSERT_FALSE(pose.ok());
  EXPECT_EQ(pose.error().code, ErrorCode::kInvalidArgument) << pose.error().to_string();
}

TEST_F(ClientDaemon, ConfigParamsAndPose) {
  Client c(daemon_->options());
  const auto cfg = c.get_config();
  ASSERT_TRUE(cfg.ok()) << cfg.error().to_string();
  EXPECT_NE(cfg->yaml.find("pub_endpoint"), std::string::npos);
  const ParamInfo* period = nullptr;
  for (const auto& p : cfg->params)
    if (p.name == "service.status_period_s") period = &p;
  ASSERT_NE(period, nullptr);
  EXPECT_TRUE(period->live);
  const double old_value = period->value;

  const auto u = c.set_params({{"service.status_period_s", 0.5}});
  ASSERT_TRUE(u.ok()) << u.error().to_string();
  EXPECT_GT(u->params_version, cfg->params_version);
  const auto after = c.get_config();
  ASSERT_TRUE(after.ok());
  for (const auto& p : after->params)
    if (p.name == "service.status_period_s") {
      EXPECT_DOUBLE_EQ(p.value, 0.5);
    }
  ASSERT_TRUE(c.set_params({{"service.status_period_s", old_value}}).ok());

  const auto out_of_range = c.set_params({{"service.status_period_s", 1e6}});
  ASSERT_FALSE(out_of_range.ok());
  EXPECT_EQ(out_of_range.error().code, ErrorCode::kOutOfRange);

  const auto pose = c.set_camera_pose(0, identity_transform());
  ASSERT_TRUE(pose.ok()) << pose.error().to_string();
  EXPECT_GE(pose.value(), 1u);
}

TEST_F(ClientDaemon, WithoutTheDepthFlowPipelineOdometryIsRefusedAndThereIsNoDepthFlow) {
  Client c(daemon_->options());
  OdometrySample s;
  s.t_ns = 1;
  s.motion = Twist{};
  const auto r = c.send_odometry({s});
  ASSERT_FALSE(r);
  EXPECT_EQ(r.error().code, ErrorCode::kFailedPrecondition);
  EXPECT_EQ(r.error().field, "stream_odometry");
  const auto l = c.latest_depth_flow(true);
  ASSERT_TRUE(l) << l.error().to_string();
  EXPECT_FALSE(l.value().has_value());
  const auto st = c.status();
  ASSERT_TRUE(st);
  EXPECT_EQ(st->pipeline, "pouring");
  EXPECT_EQ(st->depth_flow_updates, 0u);
}

// malloc's figures travel from the daemon's status through the client's conversion.
TEST_F(ClientDaemon, StatusCarriesTheDaemonsHeapInUseAndHeld) {
  Client c(daemon_->options());
  const auto st = c.status();
  ASSERT_TRUE(st) << st.error().to_string();
  EXPECT_GT(st->heap_in_use_kb, 0);
  EXPECT_GE(st->heap_held_kb, st->heap_in_use_kb);
}

TEST_F(ClientDaemon, PauseAndResume) {
  Client c(daemon_->options());
  const auto p = c.pause();
  ASSERT_TRUE(p.ok()) << p.error().to_string();
  EXPECT_TRUE(p.value());
  // Status is assembled once per status period, so it may lag the reply by one period.
  EXPECT_TRUE(eventually([&] { return c.status()->paused; }, 3s));
  const auto r = c.resume();
  ASSERT_TRUE(r.ok());
  EXPECT_FALSE(r.value());
  EXPECT_TRUE(eventually([&] { return !c.status()->paused; }, 3s));
}

TEST_F(ClientDaemon, RecordingWritesASequenceDirectory) {
  Client c(daemon_->options());
  const auto start = c.start_recording("client_test_rec", "png");
  ASSERT_TRUE(start.ok()) << start.error().to_string();
  EXPECT_TRUE(start->recording);
  ASSERT_FALSE(start->dir.empty());
  EXPECT_TRUE(std::filesystem::path(start->dir).is_absolute());
  EXPECT_TRUE(eventually([&] { return c.status()->recording; }, 2s));
  // Until the writer has put a few rows on disk (it flushes frames.csv after each), not for a
  // fixed time: a loaded or sanitized daemon may record nothing in any given interval.
  const std::filesystem::path dir = start->dir;
  size_t seen = 0;
  EXPECT_TRUE(eventually([&] { return (seen = frames_csv_rows(dir)) >= 3; }, 20s))
      << seen << " rows\n"
      << daemon_->log();
  const auto stop = c.stop_recording();
  ASSERT_TRUE(stop.ok()) << stop.error().to_string();
  EXPECT_FALSE(stop->recording);
  EXPECT_GT(stop->pairs_written, 0u) << daemon_->log();
  ASSERT_TRUE(std::filesystem::exists(dir / "frames.csv"));
  // The reply counts exactly the rows on disk, and StopRecording wrote what was queued.
  EXPECT_EQ(stop->pairs_written, frames_csv_rows(dir));
  EXPECT_GE(stop->pairs_written, seen);
  EXPECT_TRUE(std::filesystem::exists(dir / "left" / "000000.png"));
  EXPECT_TRUE(std::filesystem::exists(dir / "right" / "000000.png"));
}

TEST_F(ClientDaemon, SnapshotHasImagesProjectionsAndPoints) {
  Client c(daemon_->options());
  auto r = c.snapshot();
  for (int i = 0; i < 3 && !r.ok() && r.error().code == ErrorCode::kUnavailable; ++i)
    r = c.snapshot();  // a loaded machine may process no pair within the daemon's timeout
  ASSERT_TRUE(r.ok()) << r.error().to_string();
  ASSERT_TRUE(r.value().has_value());
  const Snapshot& s = *r.value();
  ASSERT_FALSE(s.left.empty());
  EXPECT_EQ(s.left.channels, 1);
  EXPECT_EQ(s.right.width, s.left.width);
  EXPECT_EQ(s.flow_left.width, s.left.width);
  EXPECT_EQ(s.flow_right.height, s.left.height);
  EXPECT_EQ(static_cast<size_t>(s.left.width * s.left.height), s.left.pixels.size());
  EXPECT_GT(s.p_left[0], 0.0);  // focal length
  EXPECT_GT(s.frame.header.sequence, 0u);
  EXPECT_EQ(s.frame.points.size(), s.frame.summary.n_points);
}

// Its own daemon: stopped and restarted under a live client.
TEST(ClientReconnect, SurvivesADaemonRestart) {
  DaemonProcess d;
  if (!d.skip_reason().empty()) GTEST_SKIP() << d.skip_reason();
  ASSERT_TRUE(d.wait_ready()) << d.log();
  ClientOptions o = d.options();
  o.request_timeout = 300ms;
  o.read_retries = 0;
  Client c(o);
  std::atomic<uint64_t> last_seq{0};
  std::atomic<int> received{0};
  ASSERT_TRUE(c.subscribe({.on_frame = {},
                           .on_summary =
                               [&](const SummaryMessage& m) {
                                 last_seq = m.header.sequence;
                                 ++received;
                               },
                           .on_status = {},
                           .on_error = {},
                           .on_depth_flow = {},
                           .on_objects = {},
                           .on_avoidance = {}}));
  ASSERT_TRUE(c.status().ok());
  ASSERT_TRUE(eventually([&] { return received > 5; }));

  d.stop();
  EXPECT_EQ(c.status().error().code, ErrorCode::kTimeout);
  d.start();
  ASSERT_TRUE(d.wait_ready()) << d.log();
  EXPECT_TRUE(eventually([&] { return c.status().ok(); })) << "the REQ socket did not recover";
  // The new daemon counts from 1 again; the subscriber hears it without being told.
  received = 0;
  EXPECT_TRUE(eventually([&] { return received > 5; })) << "the SUB socket did not reconnect";
  c.unsubscribe();
}

}  // namespace
}  // namespace stereoflow::client
