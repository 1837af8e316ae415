// Depth-flow pipeline stages at 640x480 on two rendered frames of the walking-people scene:
// Disparity, DenseFlowDIS, DepthFlow, EgoMotion, MovingObjects, ObjectTracker, Avoidance and
// the whole DepthFlowPipeline (default: disparity || flow; /0 the serial order; /2 the
// default with the explicit left-right check, the earlier default). Stages split
// work over OpenCV's pool, so every benchmark reports wall time (UseRealTime): CPU time would
// count the calling thread only.
#include <benchmark/benchmark.h>

#include "daemon/core/depth_flow_pipeline.hpp"
#include "daemon/sim/walking_scene.hpp"

namespace stereoflow {
namespace {

struct Frames {
  cv::Mat left[2], right[2];
  int64_t t_ns[2];
  DisparityGeometry geometry;
  cv::Matx44d T_base_rect;
};

// The walking scene's rig (f = 480 px, B = 0.12 m: 64 disparities from the working range) or,
// with `long_rig`, f = 995 px and B = 0.19 m (192 disparities).
Frames render_frames(bool long_rig) {
  WalkingSceneParams p;
  p.supersample = 1;
  p.frames = 2;
  if (long_rig) {
    p.focal_px = 995.0;
    p.baseline_m = 0.19;
  }
  WalkingScene scene(p);
  Frames out;
  for (int i = 0; i < 2; ++i) {
    scene.render(i, out.left[i], out.right[i]);
    out.t_ns[i] = scene.t_ns(i);
  }
  const Rectifier rect(scene.calibration());
  out.geometry = geometry_of(rect);
  out.T_base_rect = base_from_rectified(rect);
  return out;
}

const Frames& frames(bool long_rig = false) {
  if (long_rig) {
    static const Frames f_long = render_frames(true);
    return f_long;
  }
  static const Frames f = render_frames(false);
  return f;
}

// The intermediate results the later stages consume.
struct Upstream {
  cv::Mat disp[2], flow, flow_valid;
  DepthFlowField field;
  RelativeFlow relative;
  std::vector<MovingObject> detections;
};

const Upstream& upstream() {
  static const Upstream u = [] {
    const Frames& f = frames();
    Upstream out;
    Disparity d;
    for (int i = 0; i < 2; ++i) d.process(f.left[i], f.right[i], out.disp[i]);
    DenseOpticalFlow fl;
    fl.process(f.left[0], f.left[1], out.flow, out.flow_valid);
    DepthFlow(f.geometry)
        .process(out.disp[1], out.disp[0], out.flow, out.flow_valid, (f.t_ns[1] - f.t_ns[0]) * 1e-9,
                 out.field);
    EgoMotion::Params ep;
    ep.source = EgoMotion::Source::kEstimated;
    EgoMotion(f.geometry, ep).process(out.field, nullptr, f.t_ns[0], f.t_ns[1], out.relative);
    MovingObjects(f.geometry, MovingObjects::Params{})
        .process(out.field, out.relative, out.detections);
    return out;
  }();
  return u;
}

// Args: matcher (0 BM, 1 SGBM); left-right check (0 none, 1 the matcher's own = default,
// 2 explicit on a mirrored second pass = the earlier default); passes as two pool
// tasks (only matters for 2).
void Disparity_(benchmark::State& state) {
  const Frames& f = frames();
  Disparity::Params p;
  p.matcher = state.range(0) ? Disparity::Matcher::kSGBM : Disparity::Matcher::kBM;
  const int check = static_cast<int>(state.range(1));
  p.matcher_disp12_max_diff = check == 1 ? p.matcher_disp12_max_diff : -1;
  p.left_right_check = check == 2;
  p.parallel_passes = state.range(2) != 0;
  Disparity d(p);
  cv::Mat out;
  for (auto _ : state) {
    d.process(f.left[1], f.right[1], out);
    benchmark::DoNotOptimize(out.data);
  }
  static const char* const kCheck[] = {"", " + matcher's LR check", " + explicit LR check"};
  state.SetLabel(std::string(state.range(0) ? "SGBM" : "BM") + kCheck[check] +
                 (check == 2 && !state.range(2) ? ", passes in series" : ""));
}
BENCHMARK(Disparity_)
    ->Name("Disparity")
    ->Args({0, 1, 1})
    ->Args({0, 2, 1})
    ->Args({0, 2, 0})
    ->Args({0, 0, 1})
    ->Args({1, 1, 1})
    ->Args({1, 2, 1})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void DenseFlowDIS(benchmark::State& state) {
  const Frames& f = frames();
  DenseOpticalFlow::Params p;
  p.forward_backward_check = state.range(0) != 0;
  p.parallel_directions = state.range(1) != 0;
  DenseOpticalFlow fl(p);
  cv::Mat flow, valid;
  for (auto _ : state) {
    fl.process(f.left[0], f.left[1], flow, valid);
    benchmark::DoNotOptimize(flow.data);
  }
  state.SetLabel(
      std::string(state.range(0) ? "backward + forward-backward check" : "backward only") +
      (state.range(0) && !state.range(1) ? ", directions in series" : ""));
}
BENCHMARK(DenseFlowDIS)
    ->Args({1, 1})
    ->Args({1, 0})
    ->Args({0, 1})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void DenseFlowLK(benchmark::State& state) {
  const Frames& f = frames();
  DenseOpticalFlow::Params p;
  p.method = DenseOpticalFlow::Method::kLucasKanade;
  DenseOpticalFlow fl(p);
  cv::Mat flow, valid;
  for (auto _ : state) {
    fl.process(f.left[0], f.left[1], flow, valid);
    benchmark::DoNotOptimize(flow.data);
  }
}
BENCHMARK(DenseFlowLK)->Unit(benchmark::kMillisecond)->UseRealTime();

void DepthFlow_(benchmark::State& state) {
  const Frames& f = frames();
  const Upstream& u = upstream();
  DepthFlow df(f.geometry);
  DepthFlowField out;
  for (auto _ : state) {
    df.process(u.disp[1], u.disp[0], u.flow, u.flow_valid, 1.0 / 30.0, out);
    benchmark::DoNotOptimize(out.n_valid);
  }
}
BENCHMARK(DepthFlow_)->Name("DepthFlow")->Unit(benchmark::kMillisecond)->UseRealTime();

void EgoMotion_(benchmark::State& state) {
  const Frames& f = frames();
  const Upstream& u = upstream();
  EgoMotion::Params p;
  p.source = state.range(0) ? EgoMotion::Source::kEstimated : EgoMotion::Source::kOdometry;
  p.T_base_rect = f.T_base_rect;
  EgoMotion ego(f.geometry, p);
  Odometry odo;
  odo.add_pose(f.t_ns[0], cv::Matx44d::eye());
  odo.add_pose(f.t_ns[1], cv::Matx44d::eye());
  RelativeFlow out;
  for (auto _ : state) {
    ego.process(u.field, &odo, f.t_ns[0], f.t_ns[1], out);
    benchmark::DoNotOptimize(out.inliers);
  }
  state.SetLabel(state.range(0) ? "estimated (RANSAC + Gauss-Newton)" : "odometry");
}
BENCHMARK(EgoMotion_)
    ->Name("EgoMotion")
    ->Arg(1)
    ->Arg(0)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void MovingObjects_(benchmark::State& state) {
  const Frames& f = frames();
  const Upstream& u = upstream();
  MovingObjects mo(f.geometry, MovingObjects::Params{});
  std::vector<MovingObject> out;
  for (auto _ : state) {
    mo.process(u.field, u.relative, out);
    benchmark::DoNotOptimize(out.data());
  }
}
BENCHMARK(MovingObjects_)->Name("MovingObjects")->Unit(benchmark::kMillisecond)->UseRealTime();

void ObjectTracker_(benchmark::State& state) {
  const Frames& f = frames();
  const Upstream& u = upstream();
  ObjectTracker tracker(f.geometry, ObjectTracker::Params{});
  std::vector<TrackedObject> out;
  for (auto _ : state) {
    tracker.update(u.detections, u.relative.motion, 1.0 / 30.0, out);
    benchmark::DoNotOptimize(out.data());
  }
}
BENCHMARK(ObjectTracker_)->Name("ObjectTracker")->Unit(benchmark::kMicrosecond)->UseRealTime();

void Avoidance_(benchmark::State& state) {
  const Frames& f = frames();
  const Upstream& u = upstream();
  MovingObjects mo(f.geometry, MovingObjects::Params{});
  std::vector<MovingObject> objs;
  mo.process(u.field, u.relative, objs);
  Avoidance av;
  AvoidanceResult out;
  for (auto _ : state) {
    av.process(mo.cells(), 640 * 480, 1.0 / 30.0, out);
    benchmark::DoNotOptimize(out.potential);
  }
}
BENCHMARK(Avoidance_)->Name("Avoidance")->Unit(benchmark::kMicrosecond)->UseRealTime();

void DepthFlowPipeline_(benchmark::State& state) {
  const int variant = static_cast<int>(state.range(0));
  const Frames& f = frames(variant == 4);
  DepthFlowPipeline::Params p;
  p.parallel_stages = variant != 0;
  if (variant == 2) {  // the earlier default: explicit left-right check
    p.disparity.left_right_check = true;
    p.disparity.matcher_disp12_max_diff = -1;
  }
  if (variant == 3) {  // without the left-right margin and the margin gate
    p.disparity.compute_margin = false;
    p.objects.min_check_margin = 0.f;
  }
  p.ego_motion.source = EgoMotion::Source::kEstimated;
  p.ego_motion.T_base_rect = f.T_base_rect;
  DepthFlowPipeline pipe(f.geometry, p);
  DepthFlowFrame out;
  int64_t t = f.t_ns[0];
  int i = 0;
  pipe.process(f.left[0], f.right[0], t, nullptr, out);
  double wall[DepthFlowTimings::kStages] = {}, cpu[DepthFlowTimings::kStages] = {};
  for (auto _ : state) {
    // Alternate the two frames with increasing timestamps: every call is a full frame.
    i ^= 1;
    t += 33'333'333;
    pipe.process(f.left[i], f.right[i], t, nullptr, out);
    benchmark::DoNotOptimize(out.field.n_valid);
    for (int s = 0; s < DepthFlowTimings::kStages; ++s) {
      wall[s] += out.timings.wall_ms[s];
      cpu[s] += out.timings.cpu_ms[s];
    }
  }
  static const char* const kLabel[] = {"serial order, stages split rows", "disparity || flow",
                                       "disparity (explicit LR check) || flow",
                                       "disparity || flow, no LR margin, no margin gate",
                                       "disparity || flow, f 995 px B 0.19 m (192 disparities)"};
  state.SetLabel(kLabel[variant]);
  state.counters["fps"] =
      benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
  // Each stage inside the pipeline (DepthFlowFrame::timings): wall ms per frame (summed over
  // the pool tasks for disparity and flow) and its CPU ms (those threads' CPU time).
  for (int s = 0; s < DepthFlowTimings::kStages; ++s) {
    const std::string name = DepthFlowTimings::name(s);
    state.counters[name] = benchmark::Counter(wall[s], benchmark::Counter::kAvgIterations);
    state.counters[name + "_cpu"] = benchmark::Counter(cpu[s], benchmark::Counter::kAvgIterations);
  }
}
// Primary figure: wall time per frame. The CPU column is the whole process's CPU time (all
// pool threads), i.e. the work per frame; wall >= CPU / 2 on two cores.
// Arg: 1 default (disparity || flow), 0 serial order, 2 as 1 with the explicit left-right check,
// 3 as 1 without the left-right margin and the margin gate, 4 as 1 on the long rig (the range
// derived: 192 disparities).
BENCHMARK(DepthFlowPipeline_)
    ->Name("DepthFlowPipeline")
    ->Arg(1)
    ->Arg(0)
    ->Arg(2)
    ->Arg(3)
    ->Arg(4)
    ->Unit(benchmark::kMillisecond)
    ->MeasureProcessCPUTime()
    ->UseRealTime();

}  // namespace
}  // namespace stereoflow
