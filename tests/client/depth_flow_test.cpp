// The depth-flow pipeline in the real stereoflowd `service.pipeline: depth_flow`
// on the synthetic walking-people scene publishes depth_flow / objects / avoidance, tracks the
// walking person, takes odometry (and rejects bad odometry naming the field), and stereoflowctl
// shows it (watch-objects, snapshot --view depth-flow).
#include <time.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>
#include <mutex>
#include <thread>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon_process.hpp"
#include "stereoflow/client.hpp"

namespace stereoflow::client {
namespace {

using namespace std::chrono_literals;
using testing::DaemonProcess;
using testing::run_process;

int64_t monotonic_ns() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1'000'000'000LL + ts.tv_nsec;
}

template <class Pred>
bool eventually(Pred pred, std::chrono::milliseconds timeout) {
  const auto end = std::chrono::steady_clock::now() + ::stereoflow::testing::scaled(timeout);
  while (std::chrono::steady_clock::now() < end) {
    if (pred()) return true;
    std::this_thread::sleep_for(50ms);
  }
  return pred();
}

double norm(const Vec3& v) { return std::sqrt(v.x * v.x + v.y * v.y + v.z * v.z); }

OdometrySample twist_at(int64_t t_ns, double vx, double wz) {
  OdometrySample s;
  s.t_ns = t_ns;
  Twist t;
  t.linear_mps.x = vx;
  t.angular_radps.z = wz;
  s.motion = t;
  return s;
}

// One daemon for the suite: the walking scene renders each scene frame once (about 6 s of
// scene at 10 frames/s), so the first start is the slow part.
class DepthFlowDaemon : public testing::SharedDaemonTest<DepthFlowDaemon> {
 public:
  static constexpr const char* kServiceYaml = "  pipeline: depth_flow\n";
  static bool ready(DaemonProcess& d) {
    ClientOptions o = d.options();
    o.read_retries = 0;
    Client c(o);
    return eventually(
        [&] {
          auto r = c.latest_depth_flow(false);
          return r && r.value() && r.value()->depth_flow.has_flow;
        },
        90s);
  }
};

TEST_F(DepthFlowDaemon, PublishesDepthFlowObjectsAndAvoidanceWithOneHeaderPerUpdate) {
  Client c(daemon_->options());
  std::mutex m;
  std::vector<DepthFlowUpdate> flows;
  std::vector<ObjectsMessage> objects;
  std::vector<AvoidanceMessage> avoidances;
  Subscription sub;
  sub.on_depth_flow = [&](const DepthFlowUpdate& d) {
    std::lock_guard lock(m);
    flows.push_back(d);
  };
  sub.on_objects = [&](const ObjectsMessage& o) {
    std::lock_guard lock(m);
    objects.push_back(o);
  };
  sub.on_avoidance = [&](const AvoidanceMessage& a) {
    std::lock_guard lock(m);
    avoidances.push_back(a);
  };
  ASSERT_TRUE(c.subscribe(sub));
  // While the walking source renders its first cycle it delivers few frames, often further
  // apart than depth_flow.max_frame_gap_s (those updates have no flow): wait for enough with flow.
  auto with_flow_count = [&] {
    size_t n = 0;
    for (const DepthFlowUpdate& d : flows) n += d.has_flow;
    return n;
  };
  ASSERT_TRUE(eventually(
      [&] {
        std::lock_guard lock(m);
        return with_flow_count() >= 5 && objects.size() >= 5 && avoidances.size() >= 5;
      },
      60s))
      << daemon_->log();
  c.unsubscribe();
  EXPECT_EQ(c.subscriber_stats().decode_errors, 0u);

  std::lock_guard lock(m);
  size_t with_flow = 0;
  for (const DepthFlowUpdate& d : flows) {
    EXPECT_EQ(d.header.frame_id, "rectified_left");
    EXPECT_TRUE(d.header.paired);
    EXPECT_GT(d.header.t_left_ns, 0);
    EXPECT_EQ(d.image_width, 320);
    EXPECT_EQ(d.image_height, 240);
    EXPECT_EQ(d.grid_step_px, 16);
    if (!d.has_flow) continue;
    ++with_flow;
    EXPECT_GT(d.dt_s, 0.05);  // 10 frames/s, a frame or more apart
    ASSERT_FALSE(d.grid.empty());
    EXPECT_LE(d.grid.size(), static_cast<size_t>((320 / 16) * (240 / 16)));
    for (const DepthFlowSample& g : d.grid) {
      ASSERT_GE(g.u, 0.f);
      ASSERT_LT(g.u, 320.f);
      ASSERT_GE(g.v, 0.f);
      ASSERT_LT(g.v, 240.f);
      ASSERT_GT(g.z, 0.f) << "points lie in front of the camera";
      ASSERT_TRUE(std::isfinite(g.vx) && std::isfinite(g.vy) && std::isfinite(g.vz));
    }
    EXPECT_GT(d.n_valid, d.grid.size());
    // The rig drives: the ego-motion is estimated (no odometry streamed by this test).
    EXPECT_NE(d.ego_motion_source, "odometry");
  }
  EXPECT_GE(with_flow, 5u);
  // The three topics of one update share its header.
  for (const ObjectsMessage& o : objects) {
    for (const DepthFlowUpdate& d : flows) {
      if (d.header.sequence != o.header.sequence) continue;
      EXPECT_EQ(d.header.t_left_ns, o.header.t_left_ns);
      EXPECT_EQ(d.header.t_done_ns, o.header.t_done_ns);
    }
  }
  for (const AvoidanceMessage& a : avoidances) {
    const double n = norm(a.direction);
    EXPECT_TRUE(n < 1e-6 || std::abs(n - 1.0) < 1e-3) << n;
    EXPECT_GE(a.potential, 0.0);
    EXPECT_GE(a.magnitude, 0.0);
  }
  // Sequences increase by one per update.
  for (size_t i = 1; i < flows.size(); ++i)
    EXPECT_GT(flows[i].header.sequence, flows[i - 1].header.sequence);
}

TEST_F(DepthFlowDaemon, TracksTheWalkingPersonAndALateJoinerGetsThemAtOnce) {
  Client c(daemon_->options());
  // The crossing person walks at ~1.2 m/s in front of the robot (the diagonal one at ~1 m/s):
  // within one ping-pong cycle of the scene (12 s) a confirmed track with a walking speed shows.
  std::optional<TrackedObject> walker;
  const bool seen = eventually(
      [&] {
        auto r = c.latest_objects();
        if (!r || !r.value()) return false;
        for (const TrackedObject& o : r.value()->objects) {
          const double speed = norm(o.velocity);
          if (o.confirmed && speed > 0.6 && speed < 1.8 && o.points >= 300 && o.centroid.z > 0.5 &&
              o.centroid.z < 12) {
            walker = o;
            return true;
          }
        }
        return false;
      },
      40s);
  ASSERT_TRUE(seen) << daemon_->log();
  EXPECT_GT(walker->id, 0u);
  EXPECT_GT(walker->bbox.width, 0);
  EXPECT_GT(walker->bbox.height, walker->bbox.width) << "a person is taller than wide";
  EXPECT_GT(walker->confidence, 0.0);
  EXPECT_LE(walker->confidence, 1.0);
  EXPECT_GE(walker->age_frames, 3u);  // confirmed after confirm_hits detections
  EXPECT_LT(walker->extent_min.x, walker->extent_max.x);

  // Status reports the pipeline and its stages; a status period in which the stage finished
  // no frame with flow (a loaded machine) has empty windows, so wait for one that has some.
  auto st = c.status();
  ASSERT_TRUE(eventually(
      [&] {
        st = c.status();
        if (!st) return false;
        for (const LatencyStat& s : st->stages)
          if (s.name == "depth_flow.flow") return s.count > 0;
        return false;
      },
      20s));
  ASSERT_TRUE(st) << st.error().to_string();
  EXPECT_EQ(st->pipeline, "depth_flow");
  EXPECT_GT(st->depth_flow_updates, 0u);
  EXPECT_EQ(st->pairs, 0u) << "the pouring pipeline does not run";
  auto stage = [&](const std::string& name) -> const LatencyStat* {
    for (const LatencyStat& s : st->stages)
      if (s.name == name) return &s;
    return nullptr;
  };
  const LatencyStat* total = stage("depth_flow");
  ASSERT_NE(total, nullptr);
  ASSERT_GT(total->count, 0u);
  // Each stage of the pipeline in the same window. A status may fall between the adds of
  // one frame, hence the +-1 on the counts.
  for (const char* name :
       {"disparity", "flow", "depth_flow", "ego_motion", "objects", "avoidance"}) {
    const LatencyStat* s = stage(std::string("depth_flow.") + name);
    ASSERT_NE(s, nullptr) << name;
    EXPECT_GT(s->count, 0u) << name;
    EXPECT_LE(s->count, total->count + 1) << name;
    EXPECT_LE(s->p50_ms, s->p99_ms) << name;
    EXPECT_LE(s->p99_ms, s->max_ms) << name;
  }
  EXPECT_NEAR(static_cast<double>(stage("depth_flow.disparity")->count),
              static_cast<double>(total->count), 1.0);
  // The matchers and DIS take measurable time; the sequential stages fit in the whole call.
  EXPECT_GT(stage("depth_flow.disparity")->p50_ms, 0.0);
  EXPECT_GT(stage("depth_flow.flow")->p50_ms, 0.0);
  EXPECT_GT(stage("depth_flow.depth_flow")->p50_ms, 0.0);
  for (const char* name : {"depth_flow", "ego_motion", "objects", "avoidance"})
    EXPECT_LE(stage(std::string("depth_flow.") + name)->p50_ms, total->max_ms) << name;
}

TEST_F(DepthFlowDaemon, StreamedOdometryIsUsedAndEstimationTakesOverWithoutIt) {
  Client c(daemon_->options());
  auto source_of_latest = [&]() -> std::string {
    auto r = c.latest_depth_flow(false);
    if (!r || !r.value() || !r.value()->depth_flow.has_flow) return "";
    return r.value()->depth_flow.ego_motion_source;
  };
  ASSERT_TRUE(eventually([&] { return source_of_latest() == "estimated"; }, 10s))
      << source_of_latest();

  // The scene's base drives at 0.5 m/s with 0.06 rad/s yaw; stream that twist at 20 Hz.
  std::atomic<bool> stop{false};
  std::atomic<uint64_t> accepted{0};
  std::string stream_error;
  std::thread streamer([&] {
    Client s(daemon_->options());
    while (!stop) {
      const auto r = s.send_odometry({twist_at(monotonic_ns(), 0.5, 0.06)});
      if (r) {
        accepted = r->samples_total;
      } else if (stream_error.empty()) {
        stream_error = r.error().to_string();
      }
      std::this_thread::sleep_for(50ms);
    }
  });
  // Keep streaming until an update used it *and* more than five samples went in: the daemon can
  // pick the twist up from the very first samples, and the streamer's count is asserted below.
  const bool used = eventually([&] { return source_of_latest() == "odometry"; }, 15s);
  const bool streamed = eventually([&] { return accepted.load() > 5u; }, 5s);
  // The status reports how far the image refined the streamed odometry (a period with refined
  // updates; the twist is the scene's own base motion, so the corrections stay in bounds).
  EgoMotionStatus ego;
  const bool reported = eventually(
      [&] {
        const auto s = c.status();
        if (!s || s->ego_motion.refined_updates == 0) return false;
        ego = s->ego_motion;
        return true;
      },
      10s);
  stop = true;
  streamer.join();
  EXPECT_TRUE(stream_error.empty()) << stream_error;
  EXPECT_TRUE(used) << "no depth-flow update used the streamed odometry";
  EXPECT_TRUE(streamed) << "only " << accepted.load() << " samples accepted in 5 s at 20 Hz";
  ASSERT_TRUE(reported) << "no status period with a refined update";
  EXPECT_LE(ego.refined_updates, ego.odometry_updates);
  EXPECT_LE(ego.odometry_updates + ego.estimated_updates, ego.updates);
  EXPECT_LE(ego.correction_m_p50, ego.correction_m_p99);
  EXPECT_LE(ego.correction_m_p99, ego.correction_m_max);
  EXPECT_LE(ego.correction_deg_p50, ego.correction_deg_p99);
  EXPECT_LE(ego.correction_deg_p99, ego.correction_deg_max);
  EXPECT_GT(ego.correction_m_max + ego.correction_deg_max, 0.0);
  EXPECT_LE(ego.correction_m_max, 0.02);   // ego_motion.max_correction_m
  EXPECT_LE(ego.correction_deg_max, 0.3);  // ego_motion.max_correction_deg
  const auto st = c.status();
  ASSERT_TRUE(st);
  EXPECT_GE(st->odometry_samples, accepted.load());
  // Odometry stopped: newer frames are not covered, the ego-motion is estimated again.
  EXPECT_TRUE(eventually([&] { return source_of_latest() == "estimated"; }, 10s))
      << source_of_latest();
}

TEST_F(DepthFlowDaemon, BadOdometryIsRejectedNamingTheField) {
  Client c(daemon_->options());
  const double nan = std::numeric_limits<double>::quiet_NaN();
  {
    auto r = c.send_odometry({twist_at(monotonic_ns(), nan, 0)});
    ASSERT_FALSE(r);
    EXPECT_EQ(r.error().code, ErrorCode::kInvalidArgument);
    EXPECT_EQ(r.error().field, "stream_odometry.samples[0].twist.linear_mps.x")
        << r.error().to_string();
  }
  {
    const int64_t t = monotonic_ns();
    auto r = c.send_odometry({twist_at(t, 0.5, 0), twist_at(t - 1'000'000, 0.5, 0)});
    ASSERT_FALSE(r);
    EXPECT_EQ(r.error().code, ErrorCode::kOutOfRange);
    EXPECT_EQ(r.error().field, "stream_odometry.samples[1].t_ns") << r.error().to_string();
  }
  {
    // Accepted, then one older than it is out of order across requests too.
    const int64_t t = monotonic_ns();
    auto ok = c.send_odometry({twist_at(t, 0.5, 0)});
    ASSERT_TRUE(ok) << ok.error().to_string();
    EXPECT_EQ(ok->accepted, 1u);
    EXPECT_EQ(ok->last_t_ns, t);
    auto r = c.send_odometry({twist_at(t - 5'000'000, 0.5, 0)});
    ASSERT_FALSE(r);
    EXPECT_EQ(r.error().code, ErrorCode::kOutOfRange);
    EXPECT_EQ(r.error().field, "stream_odometry.samples[0].t_ns") << r.error().to_string();
  }
  {
    OdometrySample s;
    s.t_ns = monotonic_ns();
    Transform4d T = identity_transform();
    T[0] = 2.0;  // not a rotation
    s.motion = T;
    auto r = c.send_odometry({s});
    ASSERT_FALSE(r);
    EXPECT_EQ(r.error().code, ErrorCode::kOutOfRange);
    EXPECT_EQ(r.error().field, "stream_odometry.samples[0].pose.m") << r.error().to_string();
  }
  {
    auto r = c.send_odometry({});
    ASSERT_FALSE(r);
    EXPECT_EQ(r.error().field, "stream_odometry.samples");
  }
  // The daemon keeps serving.
  EXPECT_TRUE(c.status());
}

// The CLI's reply timeout for a snapshot (3 s), scaled like the harness's waits: a sanitizer
// daemon waits up to service.snapshot_timeout_s (scaled too) for the next pair.
std::string reply_timeout_ms() {
  return std::to_string(3000 * ::stereoflow::testing::wait_scale());
}

TEST_F(DepthFlowDaemon, CtlWatchObjectsAndTheDepthFlowSnapshot) {
  const auto& d = *daemon_;
  const auto w = run_process({STEREOFLOWCTL_PATH, "--pub", d.pub(), "--control", d.control(),
                              "watch-objects", "--seconds", "3"},
                             d.dir(), 30s);
  ASSERT_EQ(w.exit_code, 0) << w.out << w.err;
  EXPECT_NE(w.out.find("centroid [m]"), std::string::npos) << w.out;
  EXPECT_NE(w.out.find("depth-flow seq"), std::string::npos) << w.out;
  EXPECT_NE(w.out.find("avoidance: direction"), std::string::npos) << w.out;
  // `status` shows the ego-motion line (odometry vs the image's refinement), in text and JSON.
  const auto st = run_process(
      {STEREOFLOWCTL_PATH, "--pub", d.pub(), "--control", d.control(), "status"}, d.dir(), 30s);
  ASSERT_EQ(st.exit_code, 0) << st.out << st.err;
  EXPECT_NE(st.out.find("ego-motion     updates "), std::string::npos) << st.out;
  EXPECT_NE(st.out.find(" refined "), std::string::npos) << st.out;
  const auto sj = run_process(
      {STEREOFLOWCTL_PATH, "--pub", d.pub(), "--control", d.control(), "status", "--json"}, d.dir(),
      30s);
  ASSERT_EQ(sj.exit_code, 0) << sj.out << sj.err;
  EXPECT_NE(sj.out.find("\"ego_motion\":{\"updates\":"), std::string::npos) << sj.out;
  EXPECT_NE(sj.out.find("\"correction_deg_max\":"), std::string::npos) << sj.out;

  const std::string png = (d.dir() / "depth.png").string();
  // While the source renders its first cycle a pair may come too late after the one before
  // (no flow, no vectors): take snapshots until one shows the depth flow.
  size_t vectors = 0;
  for (int attempt = 0; attempt < 8 && vectors < 50; ++attempt) {
    const auto s = run_process({STEREOFLOWCTL_PATH, "--pub", d.pub(), "--control", d.control(),
                                "-t", reply_timeout_ms(), "snapshot", "--view", "depth-flow", png},
                               d.dir(), 60s);
    ASSERT_EQ(s.exit_code, 0) << s.out << s.err;
    const auto at = s.out.find(" vectors");
    ASSERT_NE(at, std::string::npos) << s.out;
    const auto comma = s.out.rfind(", ", at);
    vectors = std::stoul(s.out.substr(comma + 2, at - comma - 2));
  }
  ASSERT_GE(vectors, 50u);
  const cv::Mat img = cv::imread(png, cv::IMREAD_COLOR);
  ASSERT_FALSE(img.empty());
  EXPECT_EQ(img.cols, 640);  // 320x240 scaled to 640 wide
  EXPECT_EQ(img.rows, 480);
  // Arrows and boxes are drawn in colour on the gray image.
  cv::Mat hsv;
  cv::cvtColor(img, hsv, cv::COLOR_BGR2HSV);
  std::vector<cv::Mat> ch;
  cv::split(hsv, ch);
  EXPECT_GT(cv::countNonZero(ch[1] > 100), 500);

  // The pouring view does not exist with depth flow alone, but auto picks the depth-flow one.
  const auto a = run_process({STEREOFLOWCTL_PATH, "--pub", d.pub(), "--control", d.control(), "-t",
                              reply_timeout_ms(), "snapshot", (d.dir() / "auto.png").string()},
                             d.dir(), 60s);
  ASSERT_EQ(a.exit_code, 0) << a.out << a.err;
  EXPECT_NE(a.out.find("depth flow sequence"), std::string::npos) << a.out;
}

// The static variant of the walking scene (the robot drives, nobody walks) is the
// false-positive case: the paper's target is no moving object on >= 99 % of the frames.
TEST(DepthFlowStaticScene, ReportsNoMovingObjects) {
  DaemonProcess d(
      "cameras:\n  left: {scenario: walking_static}\n  right: {scenario: walking_static}\n",
      "  pipeline: depth_flow\n");
  if (!d.skip_reason().empty()) GTEST_SKIP() << d.skip_reason();
  ASSERT_TRUE(DepthFlowDaemon::ready(d)) << d.log();
  Client c(d.options());
  std::mutex m;
  size_t messages = 0, with_objects = 0;
  Subscription sub;
  sub.on_objects = [&](const ObjectsMessage& o) {
    std::lock_guard lock(m);
    ++messages;
    with_objects += !o.objects.empty();
  };
  ASSERT_TRUE(c.subscribe(sub));
  ASSERT_TRUE(eventually(
      [&] {
        std::lock_guard lock(m);
        return messages >= 100;
      },
      90s))
      << d.log();
  c.unsubscribe();
  std::lock_guard lock(m);
  EXPECT_LE(with_objects, messages / 100)
      << with_objects << " of " << messages << " updates reported objects";
}

// Both pipelines on the pouring scene (640x480 at 60 frames/s): the depth-flow stage is far
// slower than the pouring path; its queue drops the oldest pairs instead of holding them up.
TEST(BothPipelines, PouringKeepsPublishingWhileTheDepthFlowStageDropsWhatItCannotTake) {
  DaemonProcess d("", "  pipeline: both\n");
  if (!d.skip_reason().empty()) GTEST_SKIP() << d.skip_reason();
  ASSERT_TRUE(d.wait_ready(60s)) << d.log();  // a first pouring update
  Client c(d.options());
  ASSERT_TRUE(eventually(
      [&] {
        auto r = c.latest_depth_flow(false);
        return r && r.value() && r.value()->depth_flow.header.sequence >= 3;
      },
      90s))
      << d.log();
  const auto st = c.status();
  ASSERT_TRUE(st) << st.error().to_string();
  EXPECT_EQ(st->pipeline, "both");
  bool stereo = false, depth = false;
  for (const LatencyStat& s : st->stages) {
    stereo = stereo || s.name == "stereo";
    depth = depth || s.name == "depth_flow";
  }
  EXPECT_TRUE(stereo && depth);
  EXPECT_GT(st->pairs, 0u);
  // Every pair handed to the depth-flow stage is processed, dropped (counted), queued (at most
  // depth_flow.queue_depth = 2) or in process (1); only paired pouring updates hand one over.
  EXPECT_LE(st->depth_flow_updates + st->depth_flow_drops, st->pairs + 3) << "pairs " << st->pairs;
  // The pouring results keep coming, in order, while the depth-flow stage runs.
  const auto a = c.latest(false);
  ASSERT_TRUE(a && a.value());
  EXPECT_TRUE(eventually(
      [&] {
        auto b = c.latest(false);
        return b && b.value() && b.value()->header.sequence > a.value()->header.sequence + 10;
      },
      20s));
  // The snapshot is the pouring one and carries the latest depth-flow result.
  const auto snap = c.snapshot();
  ASSERT_TRUE(snap && snap.value()) << (snap ? "no pair" : snap.error().to_string());
  EXPECT_FALSE(snap.value()->flow_left.empty());
  ASSERT_TRUE(snap.value()->depth_flow.has_value());
  EXPECT_EQ(snap.value()->depth_flow->header.frame_id, "rectified_left");
}

}  // namespace
}  // namespace stereoflow::client
