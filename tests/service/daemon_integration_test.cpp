// Integration tests of the real stereoflowd (synthetic source, ipc:// sockets in a temporary
// directory). No wall-clock assertions: rates are compared as ratios within one run.
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>
#include <map>
#include <random>
#include <set>
#include <sstream>

#include <gtest/gtest.h>

#include "daemon/io/control_script.hpp"
#include "daemon/io/pair_log.hpp"
#include "daemon/io/sequence.hpp"
#include "daemon/service/proto_convert.hpp"
#include "daemon/service/stats.hpp"
#include "tests/service/daemon_harness.hpp"

namespace stereoflow {
namespace {

using namespace stereoflow::testing;

std::string run_capture(const std::string& cmd, int& exit_code) {
  std::string out;
  FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) {
    exit_code = -1;
    return out;
  }
  char buf[4096];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, p)) > 0) out.append(buf, n);
  const int st = ::pclose(p);
  exit_code = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return out;
}

v1::Request cone_roi(double half_angle_deg) {
  v1::Request req;
  v1::RoiCone* c = req.mutable_set_roi()->add_cones();
  c->mutable_apex()->set_z(0.2);
  c->mutable_axis()->set_z(-1);
  c->set_half_angle_deg(half_angle_deg);
  c->set_length_m(0.3);
  return req;
}

v1::Request box_roi(double lo, double hi, v1::RoiApply apply) {
  v1::Request req;
  v1::RoiBox* b = req.mutable_set_roi()->add_boxes();
  b->mutable_min()->set_x(lo);
  b->mutable_min()->set_y(lo);
  b->mutable_min()->set_z(lo);
  b->mutable_max()->set_x(hi);
  b->mutable_max()->set_y(hi);
  b->mutable_max()->set_z(hi);
  req.mutable_set_roi()->set_apply(apply);
  return req;
}

TEST(Stereoflowd, CheckConfigPrintsOkOrEveryError) {
  const fs::path dir = fs::temp_directory_path() / ("sf_check_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  {
    std::ofstream(dir / "good.yaml") << "service: {queue_depth: 3}\n";
    std::ofstream(dir / "bad.yaml")
        << "service:\n  queue_dpth: 3\n  status_period_s: -1\napi: {pub_hwm: x}\n";
  }
  int code = 0;
  std::string out =
      run_capture(daemon_path() + " --check-config " + (dir / "good.yaml").string(), code);
  EXPECT_EQ(code, 0) << out;
  EXPECT_NE(out.find("OK"), std::string::npos) << out;
  out = run_capture(daemon_path() + " --check-config " + (dir / "bad.yaml").string(), code);
  EXPECT_EQ(code, 2) << out;
  EXPECT_NE(out.find("bad.yaml:2: service.queue_dpth"), std::string::npos) << out;
  EXPECT_NE(out.find("did you mean 'queue_depth'"), std::string::npos) << out;
  EXPECT_NE(out.find("service.status_period_s"), std::string::npos) << out;
  EXPECT_NE(out.find("api.pub_hwm"), std::string::npos) << out;
  out = run_capture(daemon_path() + " --help", code);
  EXPECT_EQ(code, 0);
  EXPECT_NE(out.find("SIGHUP"), std::string::npos) << out;
  EXPECT_NE(out.find("--check-config"), std::string::npos) << out;
  fs::remove_all(dir);
}

TEST(Stereoflowd, ControlRequestsRoundTrip) {
  Daemon d("", "roundtrip");
  ASSERT_TRUE(d.wait_ready()) << d.log();

  const v1::Status st = d.status();
  ASSERT_EQ(st.cameras_size(), 2);
  EXPECT_EQ(st.cameras(0).side(), "left");
  EXPECT_FALSE(st.version().empty());

  v1::Request req;
  v1::Reply r;
  req.set_request_id(41);
  req.mutable_get_config();
  ASSERT_TRUE(d.request(req, r)) << d.log();
  EXPECT_EQ(r.request_id(), 41u);
  ASSERT_TRUE(r.has_config()) << r.error().message();
  EXPECT_NE(r.config().yaml().find(d.pub_endpoint()), std::string::npos);
  EXPECT_GT(r.config().params_size(), 5);

  req.mutable_get_latest_flow()->set_include_points(true);
  ASSERT_TRUE(d.request(req, r));
  ASSERT_TRUE(r.latest_flow().available());
  const v1::FlowFrame& f = r.latest_flow().frame();
  EXPECT_EQ(f.header().frame_id(), "world");
  EXPECT_GT(f.header().sequence(), 0u);
  EXPECT_EQ(f.points().point_stride(), 12u);
  EXPECT_EQ(f.points().data().size(), static_cast<size_t>(f.points().count()) * 12);

  // SetRoi: the version comes back and later FlowFrames echo it.
  Subscriber sub(d.ctx(), d.pub_endpoint(), "flow");
  ASSERT_TRUE(d.request(cone_roi(25), r));
  ASSERT_TRUE(r.has_set_roi()) << r.error().message();
  const uint64_t v = r.set_roi().roi_version();
  EXPECT_GE(v, 1u);
  bool echoed = false;
  v1::FlowFrame frame;
  for (int i = 0; i < 300 && !echoed; ++i) {
    ASSERT_TRUE(sub.next_flow(frame)) << d.log();
    echoed = frame.header().roi_version() == v;
  }
  EXPECT_TRUE(echoed);

  // Pause stops the updates, Resume brings them back.
  v1::Request pause;
  pause.mutable_pause();
  ASSERT_TRUE(d.request(pause, r));
  EXPECT_TRUE(r.pause().paused());
  std::this_thread::sleep_for(scaled(300ms));  // the pairs in flight are published
  req.mutable_get_latest_flow()->set_include_points(false);
  ASSERT_TRUE(d.request(req, r));
  const uint64_t s1 = r.latest_flow().frame().header().sequence();
  std::this_thread::sleep_for(scaled(500ms));
  ASSERT_TRUE(d.request(req, r));
  EXPECT_EQ(r.latest_flow().frame().header().sequence(), s1);
  EXPECT_TRUE(d.status().paused());
  v1::Request resume;
  resume.mutable_resume();
  ASSERT_TRUE(d.request(resume, r));
  EXPECT_FALSE(r.resume().paused());
  uint64_t s2 = s1;
  for (int i = 0; i < 100 * wait_scale() && s2 == s1; ++i) {
    std::this_thread::sleep_for(50ms);
    ASSERT_TRUE(d.request(req, r));
    s2 = r.latest_flow().frame().header().sequence();
  }
  EXPECT_GT(s2, s1);

  // Snapshot: both rectified images, flow images and the projections.
  v1::Request snap;
  snap.mutable_get_snapshot();
  ASSERT_TRUE(d.request(snap, r));
  ASSERT_TRUE(r.has_snapshot()) << r.error().message();
  EXPECT_EQ(r.snapshot().left().data().size(),
            static_cast<size_t>(r.snapshot().left().width()) * r.snapshot().left().height());
  EXPECT_GT(r.snapshot().left().width(), 0u);
  EXPECT_EQ(r.snapshot().flow_right().width(), r.snapshot().right().width());
  EXPECT_EQ(r.snapshot().p1_size(), 12);
  EXPECT_EQ(r.snapshot().t_rectified_world_size(), 16);
  EXPECT_EQ(r.snapshot().roi().cones_size(), 1);

  v1::Request pose;
  pose.mutable_set_camera_pose()->set_t_ns(0);
  for (int i = 0; i < 16; ++i)
    pose.mutable_set_camera_pose()->add_t_world_camera(i % 5 == 0 ? 1.0 : 0.0);
  ASSERT_TRUE(d.request(pose, r));
  EXPECT_EQ(r.set_camera_pose().poses_held(), 1u) << r.error().message();

  EXPECT_EQ(d.stop(), 0) << d.log();
}

// Malformed requests of every kind: random bytes, truncated messages, NaN and out-of-range
// fields, unknown kinds. Every one gets an error; the daemon keeps publishing and its memory
// stays flat.
std::vector<std::string> malformed_requests(int n) {
  std::mt19937 rng(12345);
  std::vector<std::string> out;
  v1::Request full = cone_roi(30);
  v1::RoiBox* ex = full.mutable_set_roi()->add_exclusions();
  ex->mutable_min()->set_x(0.3);
  ex->mutable_max()->set_x(0.4);
  const std::string full_bytes = full.SerializeAsString();  // starts with the set_roi field
  for (int i = 0; i < n; ++i) {
    switch (i % 6) {
      case 0: {  // random bytes behind an invalid tag (field number 0)
        std::string junk(1 + rng() % 200, '\0');
        for (size_t k = 1; k < junk.size(); ++k) junk[k] = static_cast<char>(rng());
        out.push_back(junk);
        break;
      }
      case 1:  // truncated inside the set_roi field
        out.push_back(full_bytes.substr(0, 1 + rng() % (full_bytes.size() - 1)));
        break;
      case 2: {  // NaN in the ROI
        v1::Request r = cone_roi(30);
        r.mutable_set_roi()->mutable_cones(0)->mutable_apex()->set_y(std::nan(""));
        out.push_back(r.SerializeAsString());
        break;
      }
      case 3: {  // NaN / wrong count in a pose
        v1::Request r;
        for (int k = 0; k < 16; ++k)
          r.mutable_set_camera_pose()->add_t_world_camera(k % 5 == 0 ? 1.0 : 0.0);
        if (rng() % 2)
          r.mutable_set_camera_pose()->set_t_world_camera(static_cast<int>(rng() % 16),
                                                          std::nan(""));
        else
          r.mutable_set_camera_pose()->mutable_t_world_camera()->RemoveLast();
        out.push_back(r.SerializeAsString());
        break;
      }
      case 4: {  // out of range
        v1::Request r = i % 12 == 4 ? cone_roi(120) : v1::Request();
        if (i % 12 != 4) {
          auto* p = r.mutable_set_params()->add_params();
          p->set_name("pipeline.stereo_decimation");
          p->set_value(i % 24 == 10 ? std::numeric_limits<double>::infinity() : -1);
        }
        out.push_back(r.SerializeAsString());
        break;
      }
      default: {  // a kind from the future, or no kind at all
        out.push_back(i % 12 == 5 ? std::string("\x9a\x06\x00", 3) : std::string());
        break;
      }
    }
  }
  return out;
}

// The status topic comes once a minute here (its first at start, before any pair): GetStatus
// must still answer the counters as they are when it is asked, not those of the last period.
TEST(Stereoflowd, GetStatusAnswersTheCurrentCounters) {
  Daemon d("", "live_status", 60.0);
  ASSERT_TRUE(d.wait_ready()) << d.log();
  v1::Request req;
  req.mutable_get_latest_flow();
  v1::Reply r;
  ASSERT_TRUE(d.request(req, r) && r.latest_flow().available()) << d.log();
  const v1::Header& h = r.latest_flow().frame().header();
  const v1::Status st = d.status();
  EXPECT_EQ(st.sequence(), 1u) << "a second status period has begun; the test proves nothing";
  EXPECT_GE(st.pairs(), h.sequence());
  ASSERT_EQ(st.cameras_size(), 2);
  EXPECT_GE(st.cameras(0).frames(), st.pairs());  // each update took a left frame of its own
  EXPECT_GT(st.cameras(1).frames(), 0u);
  EXPECT_EQ(st.cameras(0).state(), "streaming");
  // ... and they keep moving within the period.
  uint64_t later = st.pairs();
  for (int i = 0; i < 200 && later <= st.pairs(); ++i) {
    std::this_thread::sleep_for(50ms);
    later = d.status().pairs();
  }
  EXPECT_GT(later, st.pairs()) << d.log();
}

TEST(Stereoflowd, ThousandMalformedRequestsAllGetErrors) {
  Daemon d("", "malformed");
  ASSERT_TRUE(d.wait_ready()) << d.log();
  Subscriber sub(d.ctx(), d.pub_endpoint(), "flow");
  v1::FlowFrame frame;
  ASSERT_TRUE(sub.next_flow(frame));

  const auto requests = malformed_requests(1000);
  int64_t rss_warm = 0;
  int errors = 0;
  for (size_t i = 0; i < requests.size(); ++i) {
    v1::Reply r;
    ASSERT_TRUE(d.request_bytes(requests[i], r)) << "request " << i << " got no reply\n" << d.log();
    ASSERT_TRUE(r.has_error()) << "request " << i << " (kind " << i % 6 << ") was accepted";
    EXPECT_NE(r.error().code(), v1::Error::UNSPECIFIED);
    EXPECT_FALSE(r.error().message().empty());
    ++errors;
    if (i == 200) rss_warm = rss_kb(d.pid());
  }
  EXPECT_EQ(errors, 1000);
  const int64_t rss_end = rss_kb(d.pid());
  ASSERT_GT(rss_warm, 0);
  // Flat: 800 requests may not grow the daemon by more than a few MB of allocator noise. Not
  // under a sanitizer: ASan's quarantine keeps freed memory resident, and TSan's shadow memory
  // and allocator caches grow with the heap the whole (slowed, still streaming) daemon touches
  // (up to ~12 MB over these requests on a loaded machine). Leaks are
  // LeakSanitizer's part of the ASan pass; this bound holds in the Release run.
#if !defined(__SANITIZE_ADDRESS__) && !defined(__SANITIZE_THREAD__)
  EXPECT_LT(rss_end - rss_warm, 8 * 1024) << "RSS " << rss_warm << " kB -> " << rss_end << " kB";
#endif

  // Still publishing, still answering.
  const uint64_t seq0 = frame.header().sequence();
  bool advanced = false;
  for (int i = 0; i < 50 && !advanced; ++i) {
    ASSERT_TRUE(sub.next_flow(frame)) << d.log();
    advanced = frame.header().sequence() > seq0;
  }
  EXPECT_TRUE(advanced);
  const v1::Status st = d.status();
  EXPECT_GE(st.control_errors(), 1000u);
  EXPECT_TRUE(d.alive());
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
  // Everything else above is asserted under the sanitizers too; only the memory figure is not.
  GTEST_SKIP() << "RSS flatness is not asserted under a sanitizer (ASan's quarantine, TSan's "
                  "shadow memory; RSS "
               << rss_warm << " kB -> " << rss_end << " kB); the Release build asserts it";
#endif
}

TEST(Stereoflowd, RoiMakesFlowOutsideItDisappear) {
  Daemon d("", "roi");
  ASSERT_TRUE(d.wait_ready()) << d.log();
  Subscriber sub(d.ctx(), d.pub_endpoint(), "flow");
  v1::FlowFrame frame;
  bool flow_seen = false;
  for (int i = 0; i < 600 && !flow_seen; ++i) {
    ASSERT_TRUE(sub.next_flow(frame)) << d.log();
    flow_seen = frame.summary().flow() && frame.summary().n_points() > 0;
  }
  ASSERT_TRUE(flow_seen) << "the synthetic scene should pour";

  // A box far from the stream: every flow point is outside it.
  v1::Reply r;
  ASSERT_TRUE(d.request(box_roi(5.0, 6.0, v1::ROI_APPLY_POINTS), r));
  ASSERT_TRUE(r.has_set_roi()) << r.error().message();
  const uint64_t v = r.set_roi().roi_version();
  int checked = 0;
  for (int i = 0; i < 600 && checked < 30; ++i) {
    ASSERT_TRUE(sub.next_flow(frame));
    if (frame.header().roi_version() != v) continue;
    EXPECT_EQ(frame.summary().n_points(), 0u);
    EXPECT_FALSE(frame.summary().flow());
    EXPECT_EQ(frame.points().count(), 0u);
    ++checked;
  }
  EXPECT_EQ(checked, 30);

  // A box around everything: the flow comes back.
  ASSERT_TRUE(d.request(box_roi(-10.0, 10.0, v1::ROI_APPLY_BOTH), r));
  const uint64_t v2 = r.set_roi().roi_version();
  flow_seen = false;
  for (int i = 0; i < 600 && !flow_seen; ++i) {
    ASSERT_TRUE(sub.next_flow(frame));
    flow_seen = frame.header().roi_version() == v2 && frame.summary().flow();
  }
  EXPECT_TRUE(flow_seen);
}

struct LiveResult {
  bool paired = false;
  bool flow = false;
  uint32_t n = 0;
  double x = 0, y = 0, z = 0;
};

// Which rows of a replay's results.csv (a file's lines, header first) differ from the live
// run's published FlowFrames, of how many compared, skipping left frames the replay cannot
// reproduce (decided or paired after the stop: no pairs.csv row, or a right partner that was
// not recorded) and those the live run never published.
struct ReplayComparison {
  int rows = 0, compared = 0, equal = 0, unreplayable = 0;
  std::vector<std::string> differing;  // "row k t T: replay ... live ..."
};

ReplayComparison compare_replay(const fs::path& seq, const fs::path& results_csv,
                                const std::map<int64_t, LiveResult>& live) {
  ReplayComparison c;
  std::ifstream csv(results_csv);
  std::string line;
  std::getline(csv, line);  // header
  std::vector<std::string> lines;
  while (std::getline(csv, line)) lines.push_back(line);
  std::map<int64_t, int64_t> live_pair;
  for (const StereoPairer::Decision& dcs : load_pair_log(seq / "pairs.csv"))
    live_pair[dcs.t_left_ns] = dcs.t_right_ns;
  std::set<int64_t> recorded_right;
  for (const SequenceFrame& f : open_sequence(seq).frames) recorded_right.insert(f.t_right_ns);
  for (const std::string& row : lines) {
    ++c.rows;
    std::stringstream ss(row);
    std::string cell[7];
    for (auto& cl : cell) std::getline(ss, cl, ',');
    // The flow stages' history (temporal OR, noise model, the still-stream hold's background
    // and held set) reaches back before the recording: the replay starts from their state at
    // its first frame (SEQ/state/), so every row equals the live run's, from the first.
    const int64_t t = std::stoll(cell[1]);
    const auto lp = live_pair.find(t);
    if (lp == live_pair.end() ||
        (lp->second != StereoPairer::kUnpaired && !recorded_right.count(lp->second))) {
      ++c.unreplayable;
      continue;
    }
    auto it = live.find(t);
    // Left frames the live run never published (no free slot on an overloaded machine, a
    // pause) have no live result to compare with; every published one, paired or not, must
    // replay alike.
    if (it == live.end()) continue;
    ++c.compared;
    const LiveResult& l = it->second;
    const bool flow = cell[2] == "1";
    bool same = flow == l.flow && static_cast<uint32_t>(std::stoul(cell[3])) == l.n;
    if (same && flow) {
      same = std::abs(std::stod(cell[4]) - l.x) < 1e-4 &&
             std::abs(std::stod(cell[5]) - l.y) < 1e-4 && std::abs(std::stod(cell[6]) - l.z) < 1e-4;
    }
    c.equal += same;
    if (!same) {
      std::ostringstream m;
      m << "row " << c.rows << " t " << t << ": replay " << row << " live flow " << l.flow << " n "
        << l.n << " avg " << l.x << "," << l.y << "," << l.z;
      c.differing.push_back(m.str());
    }
  }
  return c;
}

// Records the running daemon for about 4 s (at least 40 published updates), calling `during`
// 1 s in, then replays the recording with stereoflow-run (`extra_args` added) into
// d.dir()/replay. The live FlowFrames go to `live`, the recording's directory to `seq`.
void record_and_replay(Daemon& d, const std::function<void()>& during,
                       std::map<int64_t, LiveResult>& live, fs::path& seq,
                       std::string& replay_log) {
  const std::string runner = std::string(STEREOFLOW_BINARY_DIR) + "/daemon/tools/stereoflow-run";
  ASSERT_TRUE(fs::exists(runner)) << runner << " is not built";
  std::atomic<bool> done{false};
  std::atomic<size_t> received{0};
  Subscriber sub(d.ctx(), d.pub_endpoint(), "flow");
  std::thread collector([&] {
    v1::FlowFrame f;
    while (!done.load()) {
      if (!sub.next_flow(f, 200ms)) continue;
      const auto& s = f.summary();
      live[f.header().t_left_ns()] = {f.header().paired(), s.flow(),    s.n_points(),
                                      s.avg().x(),         s.avg().y(), s.avg().z()};
      ++received;
    }
  });
  std::this_thread::sleep_for(300ms);
  v1::Request start;
  start.mutable_start_recording()->set_dir("take");
  v1::Reply r;
  ASSERT_TRUE(d.request(start, r));
  ASSERT_TRUE(r.has_start_recording()) << r.error().message();
  const size_t at_start = received.load();
  std::this_thread::sleep_for(scaled(1000ms));
  if (during) during();
  std::this_thread::sleep_for(scaled(3000ms));  // as many pairs when the daemon runs slower
  // Record until the daemon has published 40 updates (240 in the 4 s at 60 pairs/s; an
  // instrumented daemon in slow motion on a loaded machine published 16 in its 40 s).
  const auto limit = std::chrono::steady_clock::now() + scaled(120s);
  while (received.load() - at_start < 40 && std::chrono::steady_clock::now() < limit)
    std::this_thread::sleep_for(100ms);
  v1::Request stop;
  stop.mutable_stop_recording();
  ASSERT_TRUE(d.request(stop, r, 30000ms));
  ASSERT_TRUE(r.has_stop_recording()) << r.error().message();
  std::this_thread::sleep_for(300ms);
  done = true;
  collector.join();
  seq = r.stop_recording().dir();
  ASSERT_GT(r.stop_recording().pairs_written(), 10u) << d.log();
  EXPECT_EQ(r.stop_recording().pairs_dropped(), 0u);
  // The pairs the daemon formed: the replay follows them, so that a left frame the loaded live
  // run expired (paired with an earlier right frame, or with none) replays the same way.
  ASSERT_TRUE(fs::exists(seq / "pairs.csv"));

  const fs::path out = d.dir() / "replay";
  int code = 0;
  replay_log = run_capture(runner + " " + seq.string() + " --out " + out.string() + " 2>&1", code);
  ASSERT_EQ(code, 0) << replay_log;
}

// Replays `seq` with stereoflow-run and `args` into d.dir()/name; the results.csv path.
fs::path replay_with(Daemon& d, const fs::path& seq, const std::string& args,
                     const std::string& name) {
  const std::string runner = std::string(STEREOFLOW_BINARY_DIR) + "/daemon/tools/stereoflow-run";
  const fs::path out = d.dir() / name;
  int code = 0;
  const std::string log = run_capture(
      runner + " " + seq.string() + " --out " + out.string() + " " + args + " 2>&1", code);
  EXPECT_EQ(code, 0) << log;
  return out / "results.csv";
}

// Every published row that the replay can reproduce is equal, more than `min_compared` of them.
void expect_replay_equals_live(const ReplayComparison& c, const std::map<int64_t, LiveResult>& live,
                               int min_compared) {
  for (const std::string& m : c.differing) ADD_FAILURE() << m;
  EXPECT_GT(c.compared, min_compared) << "rows " << c.rows << ", live frames " << live.size();
  // Only the last left frames can have been decided, or paired, after the stop (more of them
  // the more the loaded stereo loop lags: 15 of 136 measured at load 12).
  EXPECT_LE(c.unreplayable, c.rows / 4) << "rows " << c.rows;
  EXPECT_EQ(c.equal, c.compared);
}

TEST(Stereoflowd, RecordingReplaysToTheSameResults) {
  Daemon d("", "record");
  ASSERT_TRUE(d.wait_ready()) << d.log();
  std::map<int64_t, LiveResult> live;
  fs::path seq;
  std::string log;
  record_and_replay(d, nullptr, live, seq, log);
  if (::testing::Test::HasFatalFailure()) return;
  // Both flow stages' states at the recording's start were recorded, and the replay used them.
  EXPECT_TRUE(fs::exists(seq / "state" / "left.bin") && fs::exists(seq / "state" / "right.bin"));
  EXPECT_NE(log.find("flow state: 2 camera(s)"), std::string::npos) << log;
  expect_replay_equals_live(compare_replay(seq, d.dir() / "replay" / "results.csv", live), live, 0);
}

// What a recording carries besides the frames: the daemon's configuration file (a parameter
// that is no runtime tunable, here edge_unmatched: drop), a SetParams of a flow-stage and a
// stereo-stage parameter, a Pause after which the live flow stages restart, and a streamed
// camera pose that rolls the camera 90 degrees about its optical axis (a wrist camera: "down"
// in the image turns, and the flow stages' falling direction follows it). The replay equals
// the live run, and without each of them it would not (so each is what makes it so).
TEST(Stereoflowd, RecordingWithParamsAPauseAndAPoseReplaysToTheSameResults) {
  Daemon d("pipeline:\n  stereo:\n    edge_unmatched: drop\n", "record_params");
  ASSERT_TRUE(d.wait_ready()) << d.log();
  std::map<int64_t, LiveResult> live;
  fs::path seq;
  std::string log;
  // One control socket: the requests go one after another (a REQ socket is not for two threads).
  const auto roll_camera = [&] {
    // Camera x along world x, image down along world -z (looking along world y), then rolled
    // by up to 90 degrees about the optical axis, in 50 samples 20 ms apart.
    for (int i = 0; i <= 50; ++i) {
      const double a = CV_PI / 2 * i / 50.0, c = std::cos(a), s = std::sin(a);
      const double R[9] = {c, -s, 0,  0, 0,
                           1, -s, -c, 0};  // rows; columns: x_c, y_c, z_c in the world
      v1::Request pose;
      pose.mutable_set_camera_pose()->set_t_ns(0);
      for (int r = 0; r < 4; ++r)
        for (int k = 0; k < 4; ++k)
          pose.mutable_set_camera_pose()->add_t_world_camera(
              r < 3 ? (k < 3 ? R[r * 3 + k] : 0.1 * r) : (k == 3));
      v1::Reply pr;
      EXPECT_TRUE(d.request(pose, pr));
      EXPECT_TRUE(pr.has_set_camera_pose()) << pr.error().message();
      std::this_thread::sleep_for(scaled(20ms));
    }
  };
  const auto during = [&] {
    v1::Request req;
    auto* sp = req.mutable_set_params();
    auto* a = sp->add_params();
    a->set_name("pipeline.mask.change.change_sigma");
    a->set_value(4.5);
    auto* b = sp->add_params();
    b->set_name("pipeline.stereo.match_threshold");
    b->set_value(24);
    v1::Reply r;
    ASSERT_TRUE(d.request(req, r));
    ASSERT_TRUE(r.has_set_params()) << r.error().message();
    roll_camera();
    v1::Request pause;
    pause.mutable_pause();
    ASSERT_TRUE(d.request(pause, r));
    std::this_thread::sleep_for(scaled(300ms));
    v1::Request resume;
    resume.mutable_resume();
    ASSERT_TRUE(d.request(resume, r));
  };
  record_and_replay(d, during, live, seq, log);
  if (::testing::Test::HasFatalFailure()) return;
  ASSERT_TRUE(fs::exists(seq / "config.yaml"));
  EXPECT_NE(log.find("config: SEQ/config.yaml"), std::string::npos) << log;
  const std::vector<ControlEntry> control = load_control_script(seq / "control.yaml");
  int params_entries[4] = {0, 0, 0, 0}, restarts = 0, camera_poses[4] = {0, 0, 0, 0};
  for (const ControlEntry& e : control) {
    if (e.kind == ControlEntry::Kind::kSetParams) ++params_entries[static_cast<int>(e.stage)];
    if (e.kind == ControlEntry::Kind::kRestartFlow) ++restarts;
    if (e.kind == ControlEntry::Kind::kSetCameraPose) ++camera_poses[static_cast<int>(e.stage)];
  }
  // Each flow stage: its pose at the first frame, then about one per degree of the roll (fewer
  // when the daemon runs slower than the poses come).
  EXPECT_GT(camera_poses[static_cast<int>(ControlEntry::Stage::kLeft)], 10);
  EXPECT_GT(camera_poses[static_cast<int>(ControlEntry::Stage::kRight)], 10);
  EXPECT_EQ(camera_poses[static_cast<int>(ControlEntry::Stage::kAll)], 0);
  // At the start and after the SetParams, for each stage; one restart per camera.
  EXPECT_EQ(params_entries[static_cast<int>(ControlEntry::Stage::kLeft)], 2);
  EXPECT_EQ(params_entries[static_cast<int>(ControlEntry::Stage::kRight)], 2);
  EXPECT_EQ(params_entries[static_cast<int>(ControlEntry::Stage::kStereo)], 2);
  EXPECT_EQ(restarts, 2);

  const ReplayComparison c = compare_replay(seq, d.dir() / "replay" / "results.csv", live);
  expect_replay_equals_live(c, live, 20);

  // Without each part, some published row replays differently.
  const auto without = [&](ControlEntry::Kind kind, const std::string& name) {
    std::vector<ControlEntry> kept;
    for (const ControlEntry& e : control) {
      const bool camera_pose =
          e.kind == ControlEntry::Kind::kSetCameraPose && !e.is_pose_track_sample();
      if (kind == ControlEntry::Kind::kSetCameraPose
              ? !camera_pose
              : e.kind != kind || (kind == ControlEntry::Kind::kSetParams && e.t_ns == 0))
        kept.push_back(e);
    }
    const fs::path script = d.dir() / (name + ".yaml");
    save_control_script(script, kept);
    return compare_replay(seq, replay_with(d, seq, "--control " + script.string(), name), live);
  };
  EXPECT_LT(without(ControlEntry::Kind::kSetParams, "no_set_params").equal, c.compared);
  EXPECT_LT(without(ControlEntry::Kind::kRestartFlow, "no_restart").equal, c.compared);
  EXPECT_LT(without(ControlEntry::Kind::kSetCameraPose, "no_falling_direction").equal, c.compared);
  EXPECT_LT(compare_replay(seq, replay_with(d, seq, "--no-seq-config", "no_config"), live).equal,
            c.compared);
}

// A source container around the whole scene, set before the recording (far away by its pose
// stream), moved over the scene by streamed container poses and then cleared: the recording
// carries the container at its start, the poses each frame used and the clear, and the replay
// equals the live run (flow, none, flow again); without the container's entries it would not.
TEST(Stereoflowd, RecordingWithASourceContainerAndItsPosesReplaysToTheSameResults) {
  Daemon d("", "record_container");
  ASSERT_TRUE(d.wait_ready()) << d.log();
  const auto container_pose = [&](double x) {
    v1::Request req;
    cv::Matx44d T = cv::Matx44d::eye();
    T(0, 3) = x;
    matx_to_proto(T, *req.mutable_set_container_pose()->mutable_t_world_container());
    v1::Reply r;
    EXPECT_TRUE(d.request(req, r));
    EXPECT_TRUE(r.has_set_container_pose()) << r.error().message();
  };
  container_pose(20.0);
  v1::Request set;
  auto* c = set.mutable_set_source_container();
  for (auto* v : {c->mutable_box()->mutable_min(), c->mutable_box()->mutable_max()}) {
    const double s = v == c->mutable_box()->mutable_min() ? -4.9 : 4.9;
    v->set_x(s);
    v->set_y(s);
    v->set_z(s);
  }
  c->mutable_spout()->set_x(5);
  c->mutable_spout()->set_y(5);
  c->mutable_spout()->set_z(5);
  c->set_keep_radius_m(0.01);
  v1::Reply r;
  ASSERT_TRUE(d.request(set, r));
  ASSERT_TRUE(r.has_set_source_container()) << r.error().message();
  const auto during = [&] {
    for (int i = 10; i >= 0; --i) {
      container_pose(2.0 * i);
      std::this_thread::sleep_for(scaled(30ms));
    }
    std::this_thread::sleep_for(scaled(1000ms));
    v1::Request clear;
    clear.mutable_clear_source_container();
    v1::Reply cr;
    ASSERT_TRUE(d.request(clear, cr));
    ASSERT_TRUE(cr.has_clear_source_container()) << cr.error().message();
  };
  std::map<int64_t, LiveResult> live;
  fs::path seq;
  std::string log;
  record_and_replay(d, during, live, seq, log);
  if (::testing::Test::HasFatalFailure()) return;
  const std::vector<ControlEntry> control = load_control_script(seq / "control.yaml");
  int sets = 0, clears = 0, poses = 0;
  for (const ControlEntry& e : control) {
    if (e.kind == ControlEntry::Kind::kSetSourceContainer) {
      ++sets;
      EXPECT_EQ(e.t_ns, 0);
      EXPECT_EQ(e.container.box_max[2], 4.9);
    }
    clears += e.kind == ControlEntry::Kind::kClearSourceContainer;
    poses += e.kind == ControlEntry::Kind::kSetContainerPose;
  }
  EXPECT_EQ(sets, 1);
  EXPECT_EQ(clears, 1);
  EXPECT_GT(poses, 20);
  int with_flow = 0, without = 0;
  for (const auto& [t, l] : live) (l.n > 0 ? with_flow : without) += 1;
  EXPECT_GT(with_flow, 10);
  EXPECT_GT(without, 10);
  const ReplayComparison cmp = compare_replay(seq, d.dir() / "replay" / "results.csv", live);
  expect_replay_equals_live(cmp, live, 20);
  const auto without_kinds = [&](std::initializer_list<ControlEntry::Kind> kinds,
                                 const std::string& name) {
    std::vector<ControlEntry> kept;
    for (const ControlEntry& e : control)
      if (std::find(kinds.begin(), kinds.end(), e.kind) == kinds.end()) kept.push_back(e);
    const fs::path script = d.dir() / (name + ".yaml");
    save_control_script(script, kept);
    return compare_replay(seq, replay_with(d, seq, "--control " + script.string(), name), live);
  };
  EXPECT_LT(without_kinds({ControlEntry::Kind::kSetContainerPose}, "no_container_pose").equal,
            cmp.compared);
  EXPECT_LT(without_kinds({ControlEntry::Kind::kSetSourceContainer,
                           ControlEntry::Kind::kClearSourceContainer},
                          "no_container")
                .equal,
            cmp.compared);
}

TEST(Stereoflowd, SighupReloadsTheTunables) {
  Daemon d("", "reload");
  ASSERT_TRUE(d.wait_ready()) << d.log();
  auto param = [&](const std::string& name, uint64_t* version) {
    v1::Request req;
    req.mutable_get_config();
    v1::Reply r;
    EXPECT_TRUE(d.request(req, r));
    if (version) *version = r.config().params_version();
    for (const auto& p : r.config().params())
      if (p.name() == name) return p.value();
    return std::nan("");
  };
  uint64_t v0 = 0, v1_ = 0;
  EXPECT_DOUBLE_EQ(param("service.status_period_s", &v0), 0.5);
  EXPECT_DOUBLE_EQ(param("pipeline.stereo_decimation", nullptr), 1);

  d.write_config("pipeline:\n  stereo_decimation: 2\n");
  // status_period_s is written by the harness as 0.5; change it too.
  {
    std::string cfg;
    {
      std::ifstream f(d.config_path());
      cfg.assign(std::istreambuf_iterator<char>(f), {});
    }
    const size_t at = cfg.find("status_period_s: 0.5");
    ASSERT_NE(at, std::string::npos);
    cfg.replace(at, 20, "status_period_s: 0.25");
    std::ofstream(d.config_path()) << cfg;
  }
  d.signal(SIGHUP);
  double period = 0.5;
  for (int i = 0; i < 100 * wait_scale() && period == 0.5; ++i) {
    std::this_thread::sleep_for(50ms);
    period = param("service.status_period_s", &v1_);
  }
  EXPECT_DOUBLE_EQ(period, 0.25) << d.log();
  EXPECT_DOUBLE_EQ(param("pipeline.stereo_decimation", nullptr), 2);
  EXPECT_GT(v1_, v0);

  // A broken file on reload: logged, the running values stay, the daemon carries on.
  std::ofstream(d.config_path()) << "service:\n  status_period_s: banana\n";
  d.signal(SIGHUP);
  std::this_thread::sleep_for(scaled(500ms));
  EXPECT_TRUE(d.alive());
  EXPECT_DOUBLE_EQ(param("service.status_period_s", nullptr), 0.25);
  EXPECT_NE(d.log().find("keeping the running one"), std::string::npos) << d.log();
}

TEST(Stereoflowd, SigtermStopsCleanly) {
  Daemon d("", "term");
  ASSERT_TRUE(d.wait_ready()) << d.log();
  EXPECT_EQ(d.stop(), 0) << d.log();  // exits by itself with status 0 (not killed)
  EXPECT_FALSE(d.alive());
  EXPECT_NE(d.log().find("stopped"), std::string::npos);
}

TEST(Stereoflowd, AStalledSubscriberCostsTheOthersNothing) {
  Daemon d("", "stall");
  ASSERT_TRUE(d.wait_ready()) << d.log();

  // Rate before anyone subscribes, from the daemon's own status messages.
  Subscriber status(d.ctx(), d.pub_endpoint(), "status");
  auto mean_rate = [&](int n) {
    double sum = 0;
    int got = 0;
    std::string topic, payload;
    while (got < n && status.next(topic, payload, 5000ms)) {
      v1::Status s;
      if (!s.ParseFromString(payload) || s.pairs_per_s() <= 0) continue;
      sum += s.pairs_per_s();
      ++got;
    }
    return got ? sum / got : 0.0;
  };
  // Slower builds (wait scale > 1) publish few pairs per status period: more periods, so that
  // the ratio below compares rates over as many pairs.
  const int periods = wait_scale();
  mean_rate(1);  // skip a partial period
  const double before = mean_rate(3 * periods);
  ASSERT_GT(before, 0);

  Subscriber stalled(d.ctx(), d.pub_endpoint(), "flow", /*rcvhwm=*/2);  // never read
  constexpr int kReaders = 3;
  std::vector<std::unique_ptr<Subscriber>> readers;
  for (int i = 0; i < kReaders; ++i)
    readers.push_back(std::make_unique<Subscriber>(d.ctx(), d.pub_endpoint(), "flow"));
  std::atomic<bool> done{false};
  std::vector<std::vector<uint64_t>> seqs(kReaders);
  std::vector<std::thread> threads;
  for (int i = 0; i < kReaders; ++i) {
    threads.emplace_back([&, i] {
      v1::FlowFrame f;
      while (!done.load()) {
        if (readers[i]->next_flow(f, 200ms)) seqs[i].push_back(f.header().sequence());
      }
    });
  }
  std::this_thread::sleep_for(500ms);
  const double during = mean_rate(4 * periods);
  done = true;
  for (auto& t : threads) t.join();

  EXPECT_GT(during / before, 0.75) << "before " << before << " pairs/s, during " << during;
  for (int i = 0; i < kReaders; ++i) {
    ASSERT_GT(seqs[i].size(), 10u) << "reader " << i;
    size_t gaps = 0;
    for (size_t k = 1; k < seqs[i].size(); ++k) gaps += seqs[i][k] != seqs[i][k - 1] + 1;
    EXPECT_EQ(gaps, 0u) << "reader " << i << " lost messages";
  }
}

}  // namespace
}  // namespace stereoflow
