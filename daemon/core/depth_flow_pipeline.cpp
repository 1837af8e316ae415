#include "daemon/core/depth_flow_pipeline.hpp"

#include <time.h>

#include <atomic>
#include <chrono>

#include <opencv2/core/utility.hpp>

#include "daemon/core/disparity_range.hpp"
#include "daemon/core/input_error.hpp"

namespace stereoflow {
namespace {

int64_t thread_cpu_ns() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1'000'000'000LL + ts.tv_nsec;
}

int64_t wall_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

// Wall and thread-CPU time of a stage's work (atomic: the pool task of disparity or flow may
// run on another thread than the caller's part).
struct StageClock {
  std::atomic<int64_t> wall{0}, cpu{0};
  template <class Fn>
  void time(Fn&& fn) {
    const int64_t w0 = wall_ns(), c0 = thread_cpu_ns();
    fn();
    cpu += thread_cpu_ns() - c0;
    wall += wall_ns() - w0;
  }
  void store(DepthFlowTimings& t, int stage) const {
    t.wall_ms[stage] = static_cast<double>(wall.load()) * 1e-6;
    t.cpu_ms[stage] = static_cast<double>(cpu.load()) * 1e-6;
  }
};

}  // namespace

const char* DepthFlowTimings::name(int stage) {
  static const char* const kNames[kStages] = {"disparity",  "flow",    "depth_flow",
                                              "ego_motion", "objects", "avoidance"};
  return stage >= 0 && stage < kStages ? kNames[stage] : "";
}

DisparityGeometry geometry_of(const Rectifier& rectifier) {
  DisparityGeometry g;
  g.Q = rectifier.Q();
  return g;
}

cv::Matx44d base_from_rectified(const Rectifier& rectifier) {
  return rectifier.calibration().T_world_camera * rectifier.T_camera_rectified();
}

Disparity::Params disparity_from_working_range() {
  Disparity::Params d;
  d.num_disparities = 0;
  d.min_disparity = -1;
  return d;
}

DepthFlowPipeline::Params DepthFlowPipeline::resolved(const DisparityGeometry& geometry, Params p) {
  const double fb = geometry.focal_px() * geometry.baseline_m();
  if (p.disparity.min_disparity < 0)
    p.disparity.min_disparity =
        disparity_of_far_limit(fb, p.depth_flow.max_depth_m, "depth_flow.consistency.max_depth_m");
  if (p.disparity.num_disparities <= 0) {
    if (!(p.min_depth_m < p.depth_flow.max_depth_m))
      throw InputError("depth_flow.min_depth_m",
                       "must be less than depth_flow.consistency.max_depth_m");
    const int near = disparity_of_near_limit(fb, p.min_depth_m, "depth_flow.min_depth_m");
    p.disparity.num_disparities = matcher_num_disparities(p.disparity.min_disparity, near);
  }
  return p;
}

DepthFlowPipeline::DepthFlowPipeline(const DisparityGeometry& geometry, const Params& params)
    : geometry_(geometry),
      params_(resolved(geometry, params)),
      disparity_(params_.disparity),
      flow_(params_.flow),
      depth_flow_(geometry, params_.depth_flow),
      ego_(geometry, params_.ego_motion),
      objects_(geometry, params_.objects),
      tracker_(geometry, params_.tracker),
      avoidance_(params_.avoidance) {}

void DepthFlowPipeline::reset() {
  have_prev_ = false;
  flow_.reset();
  tracker_.reset();
}

void DepthFlowPipeline::process(const cv::Mat& left, const cv::Mat& right, int64_t t_ns,
                                const Odometry* odometry, DepthFlowFrame& out) {
  if (left.empty() || left.type() != CV_8UC1 || right.size() != left.size() ||
      right.type() != CV_8UC1)
    throw InputError("DepthFlowPipeline::process", "need two CV_8UC1 images of the same size");
  if (have_prev_ && (t_ns <= prev_t_ns_ || left.size() != left_[cur_].size() ||
                     static_cast<double>(t_ns - prev_t_ns_) * 1e-9 > params_.max_frame_gap_s)) {
    // A time jump or a new image size: start over rather than relate unrelated frames.
    reset();
  }
  using T = DepthFlowTimings;
  const int64_t t0 = wall_ns();
  StageClock clocks[T::kStages];
  const int prev = cur_;
  const int cur = 1 - cur_;
  const bool with_flow = have_prev_;
  StageClock& disp_clock = clocks[T::kDisparity];
  StageClock& flow_clock = clocks[T::kFlow];
  disp_clock.time([&] { left.copyTo(left_[cur]); });

  auto run_disparity = [&] {
    disp_clock.time([&] { disparity_.process(left_[cur], right, disp_[cur]); });
  };
  auto run_flow = [&] {
    flow_clock.time([&] { flow_.process(left_[prev], left_[cur], out.flow_px, out.flow_valid); });
  };
  if (with_flow && params_.parallel_stages) {
    cv::parallel_for_(
        cv::Range(0, 2),
        [&](const cv::Range& r) {
          for (int i = r.start; i < r.end; ++i) {
            if (i == 0)
              run_disparity();
            else
              run_flow();
          }
        },
        2);
  } else {
    run_disparity();
    if (with_flow) run_flow();
  }

  out.t_ns = t_ns;
  out.t_prev_ns = with_flow ? prev_t_ns_ : 0;
  out.has_flow = with_flow;
  out.disparity_px = disp_[cur];
  out.detections.clear();
  out.objects.clear();
  out.avoidance = AvoidanceResult{};
  if (with_flow) {
    out.prev_disparity_px = disp_[prev];
    const double dt = static_cast<double>(t_ns - prev_t_ns_) * 1e-9;
    clocks[T::kDepthFlow].time([&] {
      depth_flow_.process(disp_[cur], disp_[prev], out.flow_px, out.flow_valid, dt, out.field,
                          disparity_.left_right_margin(), flow_.check_margin());
    });
    clocks[T::kEgoMotion].time(
        [&] { ego_.process(out.field, odometry, prev_t_ns_, t_ns, out.relative); });
    clocks[T::kObjects].time([&] {
      objects_.process(out.field, out.relative, out.detections, left_[cur]);
      tracker_.update(out.detections, out.relative.motion, dt, out.objects);
    });
    clocks[T::kAvoidance].time(
        [&] { avoidance_.process(objects_.cells(), left.cols * left.rows, dt, out.avoidance); });
  } else {
    out.prev_disparity_px = cv::Mat();
  }
  for (int s = 0; s < T::kStages; ++s) clocks[s].store(out.timings, s);
  out.timings.total_ms = static_cast<double>(wall_ns() - t0) * 1e-6;
  cur_ = cur;
  have_prev_ = true;
  prev_t_ns_ = t_ns;
}

}  // namespace stereoflow
