// The whole pouring stereo update at 640x480 on one thread, on frames of the synthetic
// coke-pouring scene with its planner ROI: `StereoUpdate` is the budget (two cameras'
// flow + masks on rectified frames, flow stereo, triangulation, ROI, summary), `Rectify` one
// camera's remap, `PouringPipelinePair` everything the daemon does per pair (both rectifications
// included). Compare ratios within one run: the machines are shared.
#include <benchmark/benchmark.h>

#include <memory>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/pouring_pipeline.hpp"
#include "daemon/sim/pouring_scene.hpp"

namespace {

using namespace stereoflow;

constexpr int kFrames = 16;
// More than the hold's first background epoch (background_frames, 30) and the change cue's
// sustained ring.
constexpr int kWarmupFrames = 48;

struct Clip {
  StereoCalibration calib;
  std::vector<cv::Mat> raw[2];
  std::vector<int64_t> t[2];
  Roi roi;
};

const Clip& clip() {
  static const Clip c = [] {
    Clip out;
    PouringScene scene(pouring_scenario("coke"), 1);
    out.calib = scene.calibration();
    for (int s = 0; s < 2; ++s) {
      out.raw[s].resize(kFrames);
      for (int i = 0; i < kFrames; ++i) {
        scene.render(static_cast<Side>(s), 120 + i, out.raw[s][static_cast<size_t>(i)]);
        out.t[s].push_back(scene.capture_time_ns(static_cast<Side>(s), 120 + i));
      }
    }
    for (const auto& e : scene.planner_requests())
      if (e.kind == ControlEntry::Kind::kSetRoi && e.t_ns <= out.t[0][0]) out.roi = e.roi;
    return out;
  }();
  return c;
}

void Rectify(benchmark::State& state) {
  cv::setNumThreads(1);
  const Clip& c = clip();
  Rectifier rect(c.calib);
  cv::Mat out;
  size_t i = 0;
  for (auto _ : state) {
    rect.rectify(Side::kLeft, c.raw[0][i++ % kFrames], out);
    benchmark::DoNotOptimize(out.data);
  }
}
BENCHMARK(Rectify)->Unit(benchmark::kMillisecond);

void stereo_update(benchmark::State& state, bool hold) {
  cv::setNumThreads(1);
  const Clip& c = clip();
  auto rect = std::make_shared<const Rectifier>(c.calib);
  PouringParams params;
  params.mask.hold.enabled = hold;
  std::vector<cv::Mat> rectified[2];
  for (int s = 0; s < 2; ++s)
    for (const auto& m : c.raw[s]) {
      rectified[s].emplace_back();
      rect->rectify(static_cast<Side>(s), m, rectified[s].back());
    }
  FlowMask masks[2] = {FlowMask(c.calib.image_size, params.mask),
                       FlowMask(c.calib.image_size, params.mask)};
  StereoFlowStage stereo(rect, params);
  stereo.set_roi(c.roi);
  FlowImage flow[2];
  PouringResult result;
  int64_t i = 0;
  auto step = [&] {
    const size_t k = static_cast<size_t>(i % kFrames);
    for (int s = 0; s < 2; ++s) {
      masks[s].process(rectified[s][k], c.t[s][k] + i, i, flow[s]);
      flow[s].gray = rectified[s][k];  // as CameraFlowStage hands it over (edge_refine)
    }
    // The right camera's previous frame (skew_compensation), as CameraFlowStage hands it over.
    const size_t kp = static_cast<size_t>((i + kFrames - 1) % kFrames);
    flow[1].prev_gray = rectified[1][kp];
    flow[1].prev_t_ns = c.t[1][kp] + i - 1;
    stereo.process(flow[0], flow[1], c.calib.T_world_camera, result);
    benchmark::DoNotOptimize(result.summary.n_points);
    ++i;
  };
  // Untimed start-up: the change cue's rings fill and the hold's first background epoch ends
  // (until then it renews the whole background every frame), so that the loop measures the
  // steady state the daemon runs in. Google Benchmark runs this function afresh for every
  // repetition, and one repetition is only ~100 frames: without this, a third of the timed
  // frames were start-up frames.
  for (int w = 0; w < kWarmupFrames; ++w) step();
  for (auto _ : state) step();
  state.SetItemsProcessed(state.iterations());
}
// The default pipeline (the still-stream hold on): the 4 ms budget.
void StereoUpdate(benchmark::State& state) { stereo_update(state, true); }
BENCHMARK(StereoUpdate)->Unit(benchmark::kMillisecond);
// The same with the still-stream hold off (pipeline.mask.hold.enabled: false).
void StereoUpdateHoldOff(benchmark::State& state) { stereo_update(state, false); }
BENCHMARK(StereoUpdateHoldOff)->Name("StereoUpdate/hold_off")->Unit(benchmark::kMillisecond);

void PouringPipelinePair(benchmark::State& state) {
  cv::setNumThreads(1);
  const Clip& c = clip();
  auto rect = std::make_shared<const Rectifier>(c.calib);
  PouringPipeline pipe(rect, PouringParams{});
  pipe.set_roi(c.roi);
  int64_t i = 0, results = 0;
  const int64_t period = 16'666'667;
  auto sink = [&](const PouringResult&) { ++results; };
  auto step = [&] {
    const size_t k = static_cast<size_t>(i % kFrames);
    const int64_t base = (i / kFrames) * kFrames * period;
    pipe.push(Side::kLeft, c.raw[0][k], base + c.t[0][k], i, sink);
    pipe.push(Side::kRight, c.raw[1][k], base + c.t[1][k], i, sink);
    ++i;
  };
  // The same untimed start-up as StereoUpdate's: the steady state, not the hold's first epoch.
  for (int w = 0; w < kWarmupFrames; ++w) step();
  for (auto _ : state) step();
  benchmark::DoNotOptimize(results);
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(PouringPipelinePair)->Unit(benchmark::kMillisecond);

}  // namespace
