// The pouring pipeline composed: a falling textured stream seen by an unsynchronized,
// distorted stereo pair (rendered in the test) yields flow points at the right place, the ROI
// acts, and the steady state allocates nothing on the heap.
#include "daemon/core/pouring_pipeline.hpp"

// This file replaces the global operator new/delete with counting ones over malloc/free; GCC
// cannot see that the pair matches.
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"

#include <execinfo.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <new>
#include <random>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

namespace {
std::atomic<long> g_allocations{0};
std::atomic<bool> g_counting{false};
// Call stacks of the first counted allocations, printed when the test fails (no allocation
// while recording them).
constexpr int kStacks = 4, kDepth = 12;
void* g_stacks[kStacks][kDepth];
int g_depths[kStacks];
}  // namespace

void* operator new(std::size_t n) {
  if (g_counting.load(std::memory_order_relaxed)) {
    const long k = g_allocations.fetch_add(1, std::memory_order_relaxed);
    if (k < kStacks) {
      g_counting = false;  // backtrace() may allocate on its first call
      g_depths[k] = backtrace(g_stacks[k], kDepth);
      g_counting = true;
    }
  }
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) { return operator new(n); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }

namespace stereoflow {
namespace {

// A rig like the paper's: wide lens, ~9.6 cm baseline, slight relative rotation, distortion.
StereoCalibration make_rig() {
  StereoCalibration c;
  c.image_size = {640, 480};
  c.K1 = {260, 0, 322, 0, 260, 238, 0, 0, 1};
  c.K2 = {262, 0, 317, 0, 262, 243, 0, 0, 1};
  c.D1 = (cv::Mat_<double>(1, 5) << -0.12, 0.02, 0.0005, -0.0004, 0.0);
  c.D2 = (cv::Mat_<double>(1, 5) << -0.11, 0.018, -0.0003, 0.0002, 0.0);
  cv::Mat R;
  cv::Rodrigues(cv::Vec3d(0.004, -0.008, 0.003), R);
  c.R = cv::Matx33d(R);
  c.T = {-0.096, 0.0005, 0.001};
  // World: z up. The camera looks along world +y from 0.4 m away, its x = world x.
  c.T_world_camera = cv::Matx44d(1, 0, 0, 0,      //
                                 0, 0, 1, -0.40,  //
                                 0, -1, 0, 0.15,  //
                                 0, 0, 0, 1);
  return c;
}

// Renders one camera: static texture plus a vertical stream at world x = stream_x whose
// texture falls with time.
class TestScene {
 public:
  explicit TestScene(const StereoCalibration& c) : c_(c) {
    std::mt19937 rng(7);
    std::uniform_int_distribution<int> u(40, 200);
    background_.create(c.image_size, CV_8UC1);
    for (int y = 0; y < background_.rows; ++y)
      for (int x = 0; x < background_.cols; ++x)
        background_.at<uint8_t>(y, x) = static_cast<uint8_t>(u(rng));
    cv::GaussianBlur(background_, background_, {0, 0}, 2.0);
  }

  void render(Side side, double t_s, double stream_x, cv::Mat& out) {
    background_.copyTo(out);
    // Stream: samples along z from 0.25 down to 0.02 m, 4 mm wide, texture phase moving down
    // at 1.5 m/s.
    std::vector<cv::Point3d> pts;
    std::vector<double> shade;
    for (double z = 0.02; z < 0.25; z += 0.0008) {
      for (double dx = -0.002; dx <= 0.002; dx += 0.0008) {
        pts.emplace_back(stream_x + dx, 0.0, z);
        shade.push_back(0.5 + 0.5 * std::sin((z + 1.5 * t_s) * 900.0));
      }
    }
    const cv::Matx44d Tcw = c_.T_world_camera.inv();
    std::vector<cv::Point3d> cam;
    for (const auto& p : pts) {
      const cv::Vec4d q = Tcw * cv::Vec4d(p.x, p.y, p.z, 1);
      cv::Vec3d x(q[0], q[1], q[2]);
      if (side == Side::kRight) x = c_.R * x + c_.T;
      cam.emplace_back(x);
    }
    std::vector<cv::Point2d> px;
    const cv::Matx33d& K = side == Side::kLeft ? c_.K1 : c_.K2;
    const cv::Mat& D = side == Side::kLeft ? c_.D1 : c_.D2;
    cv::projectPoints(cam, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), K, D, px);
    for (size_t i = 0; i < px.size(); ++i) {
      const cv::Point p(static_cast<int>(std::lround(px[i].x)),
                        static_cast<int>(std::lround(px[i].y)));
      if (p.inside(cv::Rect(0, 0, out.cols, out.rows)))
        out.at<uint8_t>(p) = static_cast<uint8_t>(20 + 230 * shade[i]);
    }
  }

 private:
  StereoCalibration c_;
  cv::Mat background_;
};

// The right camera's stage hands its previous rectified frame on (FlowStereo's exposure-offset
// compensation), the left one none; the previous frame is part of the saved state, so a stage
// that loads it hands the same one on (a replay equals the live run from its first frame), and
// a state without it (an older recording) loads and starts without one.
TEST(CameraFlowStage, TheRightStageHandsItsPreviousFrameOnAndSavesIt) {
  const StereoCalibration calib = make_rig();
  auto rect = std::make_shared<const Rectifier>(calib);
  TestScene scene(calib);
  CameraFlowStage left(rect, Side::kLeft, FlowMask::Params{}),
      live(rect, Side::kRight, FlowMask::Params{});
  FlowImage a[2], b;
  cv::Mat raw;
  const int64_t period = 16'666'667;
  for (int i = 0; i < 4; ++i) {
    scene.render(Side::kRight, i / 60.0, 0.01 + 0.001 * i, raw);
    FlowImage& f = a[i % 2];
    live.process(raw, (i + 1) * period, i, f);
    if (i == 0) {
      EXPECT_EQ(f.prev_t_ns, 0);
    } else {
      EXPECT_EQ(f.prev_t_ns, i * period);
      EXPECT_EQ(cv::norm(f.prev_gray, a[(i + 1) % 2].gray, cv::NORM_INF), 0.0) << "frame " << i;
    }
    left.process(raw, (i + 1) * period, i, b);
    EXPECT_TRUE(b.prev_gray.empty());
    EXPECT_EQ(b.prev_t_ns, 0);
  }
  std::vector<uint8_t> state;
  live.save_state(state);
  EXPECT_EQ(state.size(), live.state_bytes());
  CameraFlowStage replay(rect, Side::kRight, FlowMask::Params{});
  replay.load_state(state, "test");
  scene.render(Side::kRight, 4 / 60.0, 0.014, raw);
  FlowImage x, y;
  live.process(raw, 5 * period, 4, x);
  replay.process(raw, 5 * period, 4, y);
  EXPECT_EQ(y.prev_t_ns, 4 * period);
  EXPECT_EQ(cv::norm(x.prev_gray, y.prev_gray, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(x.flow, y.flow, cv::NORM_INF), 0.0);
  // The flow detector's state alone: no previous frame.
  std::vector<uint8_t> mask_only;
  live.mask().save_state(mask_only);
  CameraFlowStage older(rect, Side::kRight, FlowMask::Params{});
  older.load_state(mask_only, "test");
  FlowImage z;
  older.process(raw, 6 * period, 5, z);
  EXPECT_EQ(z.prev_t_ns, 0);
}

// Regression: the right camera stalls for 12 frames (a recording whose right frames were
// dropped). The pairer holds the left frames meanwhile; each must come out once, as itself, not
// as a newer frame that reused its ring slot (results.csv had duplicated rows).
// A wrist camera's streamed pose: a flow stage takes its falling direction only when "down" in
// the image turned by more than the step, and keeps the pose it took it from.
TEST(CameraFlowStage, FollowsTheCameraPoseInStepsOfTheGivenAngle) {
  const StereoCalibration calib = make_rig();
  auto rect = std::make_shared<const Rectifier>(calib);
  CameraFlowStage stage(rect, Side::kRight, FlowMask::Params{});
  const auto rolled = [&](double deg) {  // about the left camera's optical axis
    const double a = deg * CV_PI / 180.0;
    const cv::Matx44d roll(std::cos(a), -std::sin(a), 0, 0, std::sin(a), std::cos(a), 0, 0, 0, 0, 1,
                           0, 0, 0, 0, 1);
    return calib.T_world_camera * roll;
  };
  EXPECT_FALSE(stage.follow_camera_pose(calib.T_world_camera, 1.0));
  EXPECT_FALSE(stage.follow_camera_pose(rolled(0.8), 1.0));
  EXPECT_EQ(stage.camera_pose(), calib.T_world_camera);
  EXPECT_TRUE(stage.follow_camera_pose(rolled(1.3), 1.0));
  EXPECT_EQ(stage.camera_pose(), rolled(1.3));
  EXPECT_FALSE(stage.follow_camera_pose(rolled(2.1), 1.0)) << "0.8 degrees from the one in use";
  EXPECT_TRUE(stage.follow_camera_pose(rolled(-0.5), 1.0));
  // A translation does not turn "down".
  cv::Matx44d moved = rolled(-0.5);
  moved(0, 3) += 0.3;
  EXPECT_FALSE(stage.follow_camera_pose(moved, 1.0));
}

TEST(PouringPipeline, ARightCameraGapYieldsEveryLeftFrameOnceAsItself) {
  const StereoCalibration calib = make_rig();
  auto rect = std::make_shared<const Rectifier>(calib);
  PouringPipeline pipe(rect, PouringParams{});
  TestScene scene(calib);
  cv::Mat frame(calib.image_size, CV_8UC1);
  const int64_t frame_ns = 16'666'667, offset_ns = 7'000'000;
  std::vector<int64_t> seen;
  auto sink = [&](const PouringResult& r) {
    EXPECT_EQ(r.t_left_ns, r.left_sequence * frame_ns) << "left frame " << r.left_sequence;
    seen.push_back(r.left_sequence);
  };
  for (int i = 0; i < 40; ++i) {
    scene.render(Side::kLeft, i * frame_ns * 1e-9, 0.01, frame);
    pipe.push(Side::kLeft, frame, i * frame_ns, i, sink);
    if (i >= 10 && i < 22) continue;  // the gap
    scene.render(Side::kRight, (i * frame_ns + offset_ns) * 1e-9, 0.01, frame);
    pipe.push(Side::kRight, frame, i * frame_ns + offset_ns, i, sink);
  }
  pipe.finish(sink);
  ASSERT_EQ(seen.size(), 40u);
  for (int i = 0; i < 40; ++i) EXPECT_EQ(seen[static_cast<size_t>(i)], i);
}

// Pushes 60 frame pairs of `scene` (the right camera `offset_ns` after the left) and returns
// the heap allocations of the last 20, the steady state. `before_left(i)` runs before frame
// i's left push, inside the counted region for the counted frames (a request the daemon
// receives every frame must not allocate either).
template <class Sink, class Hook>
long push_sixty_pairs(PouringPipeline& pipe, TestScene& scene, cv::Mat& frame, int64_t frame_ns,
                      int64_t offset_ns, Sink& sink, Hook&& before_left) {
  g_allocations = 0;
  for (int i = 0; i < 60; ++i) {
    const bool count = i >= 40;
    scene.render(Side::kLeft, i * frame_ns * 1e-9, 0.01, frame);
    g_counting = count;
    before_left(i);
    pipe.push(Side::kLeft, frame, i * frame_ns, i, sink);
    g_counting = false;
    scene.render(Side::kRight, (i * frame_ns + offset_ns) * 1e-9, 0.01, frame);
    g_counting = count;
    pipe.push(Side::kRight, frame, i * frame_ns + offset_ns, i, sink);
    g_counting = false;
  }
  return g_allocations;
}

TEST(PouringPipeline, FindsTheStreamAndAllocatesNothingInSteadyState) {
  const StereoCalibration calib = make_rig();
  auto rect = std::make_shared<const Rectifier>(calib);
  PouringParams params;
  PouringPipeline pipe(rect, params);
  Roi roi;
  roi.cones.push_back({{0.0, 0.0, 0.30}, {0, 0, -1}, 20.0, 0.35, RoiApply::kImage});
  roi.boxes.push_back({{-0.1, -0.1, 0.0}, {0.1, 0.1, 0.3}, RoiApply::kPoints});
  roi.version = 3;
  pipe.set_roi(roi);
  TestScene scene(calib);
  cv::Mat frame(calib.image_size, CV_8UC1);
  const int64_t frame_ns = 16'666'667, offset_ns = 7'000'000;
  std::vector<double> xs;
  int with_flow = 0, results = 0;
  long steady_allocations = 0;
  auto sink = [&](const PouringResult& r) {
    ++results;
    EXPECT_EQ(r.roi_version, 3u);
    if (r.summary.flow) {
      ++with_flow;
      xs.push_back(r.summary.avg[0]);
    }
  };
  xs.reserve(128);  // the sink runs inside the counted region
  // The camera pose is streamed every frame (wrist camera), as the daemon receives it.
  steady_allocations = push_sixty_pairs(pipe, scene, frame, frame_ns, offset_ns, sink, [&](int i) {
    pipe.set_camera_pose(i * frame_ns, calib.T_world_camera);
  });
  pipe.finish(sink);
  EXPECT_EQ(results, 60);
  EXPECT_GT(with_flow, 40);
  ASSERT_FALSE(xs.empty());
  std::nth_element(xs.begin(), xs.begin() + static_cast<long>(xs.size() / 2), xs.end());
  EXPECT_NEAR(xs[xs.size() / 2], 0.01, 0.004);
  EXPECT_EQ(steady_allocations, 0) << "heap allocations in 20 steady-state frames";
  if (steady_allocations > 0)
    for (int k = 0; k < kStacks && k < steady_allocations; ++k) {
      std::fprintf(stderr, "allocation %d:\n", k);
      backtrace_symbols_fd(g_stacks[k], g_depths[k], STDERR_FILENO);
    }
}

// The source container over the stream's upper part, moved there by its pose stream: frames
// before the move find the stream, frames after it keep only the points in the keep tube
// below the spout; every frame's container pose is the stream interpolated at its capture time; and
// the steady state allocates nothing.
TEST(PouringPipeline, SourceContainerFollowsItsPoseStreamAndRemovesItsVolume) {
  const StereoCalibration calib = make_rig();
  auto rect = std::make_shared<const Rectifier>(calib);
  PouringPipeline pipe(rect, PouringParams{});
  Roi roi;
  roi.cones.push_back({{0.0, 0.0, 0.30}, {0, 0, -1}, 20.0, 0.35, RoiApply::kBoth});
  pipe.set_roi(roi);
  SourceContainerModel c;  // around the whole stream; container frame = world at x = 0
  c.shape = SourceContainerModel::Shape::kBox;
  c.box_min = {-0.02, -0.02, -0.05};
  c.box_max = {0.03, 0.02, 0.26};
  c.spout = {0.01, 0.0, 0.12};
  c.keep_radius_m = 0.02;  // exit velocity 0: the tube hangs straight down from the spout
  c.keep_length_m = 0.05;
  ASSERT_EQ(source_container_validate(c), "");
  pipe.stereo().set_source_container(c);
  const int64_t frame_ns = 16'666'667, offset_ns = 7'000'000;
  auto at_x = [](double x) {
    cv::Matx44d T = cv::Matx44d::eye();
    T(0, 3) = x;
    return T;
  };
  // Far to the side until frame 20, over the stream from frame 21 on; samples every 3 frames
  // from then, all at the same place (the interpolation between them is that place).
  pipe.add_container_pose(0, at_x(0.5));
  pipe.add_container_pose(20 * frame_ns, at_x(0.5));
  pipe.add_container_pose(21 * frame_ns, at_x(0.0));
  TestScene scene(calib);
  cv::Mat frame(calib.image_size, CV_8UC1);
  int flow_before = 0, points_after = 0, far_from_spout = 0, results = 0;
  auto sink = [&](const PouringResult& r) {
    ++results;
    const double x = pipe.stereo().roi().T_world_container(0, 3);
    const double s =
        std::clamp((static_cast<double>(r.t_left_ns) - 20.0 * frame_ns) / frame_ns, 0.0, 1.0);
    EXPECT_NEAR(x, 0.5 * (1 - s), 1e-9) << r.t_left_ns;
    if (r.t_left_ns <= 20 * frame_ns) {
      flow_before += r.summary.flow;
    } else if (r.t_left_ns >= 21 * frame_ns) {
      points_after += static_cast<int>(r.points.size());
      for (const cv::Point3f& p : r.points) {
        const double below = c.spout[2] - p.z, off = std::hypot(p.x - c.spout[0], p.y - c.spout[1]);
        far_from_spout +=
            below < -1e-6 || below > c.keep_length_m + 1e-6 || off > c.keep_radius_m + 1e-6;
      }
    }
  };
  const long steady_allocations =
      push_sixty_pairs(pipe, scene, frame, frame_ns, offset_ns, sink, [&](int i) {
        if (i > 21 && i % 3 == 0) pipe.add_container_pose(i * frame_ns, at_x(0.0));
      });
  pipe.finish(sink);
  EXPECT_EQ(results, 60);
  EXPECT_GT(flow_before, 8);
  EXPECT_EQ(far_from_spout, 0) << "points on the container outside the keep tube";
  EXPECT_GT(points_after, 0) << "the keep tube below the spout keeps the stream's start";
  EXPECT_EQ(steady_allocations, 0) << "heap allocations in 20 steady-state frames";
  // Cleared: nothing is removed any more.
  EXPECT_TRUE(pipe.stereo().source_container().excludes(at_x(0.0), {0.01, 0.0, 0.05}));
  pipe.stereo().clear_source_container();
  EXPECT_FALSE(pipe.stereo().source_container().excludes(at_x(0.0), {0.01, 0.0, 0.05}));
}

}  // namespace
}  // namespace stereoflow
