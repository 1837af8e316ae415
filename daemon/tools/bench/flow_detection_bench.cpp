// Flow detection benchmarks (paper II.A) at 640x480 on one thread: DenseLK, DenseLK/window5,
// FlowMask (paper preset), FlowMask/default and FlowMask/combined (default + LK cue), on frames of
// the synthetic water-pouring scene (daemon/sim), which pours a thin transparent stream in front of
// a textured background while the camera vibrates.
#include <benchmark/benchmark.h>

#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/dense_lk.hpp"
#include "daemon/core/flow_mask.hpp"
#include "daemon/sim/pouring_scene.hpp"

namespace {

using stereoflow::DenseLucasKanade;
using stereoflow::FlowImage;
using stereoflow::FlowMask;

constexpr int kFrames = 12;

// Left-camera frames while the stream pours (rendered once per process).
const std::vector<cv::Mat>& frames() {
  static const std::vector<cv::Mat> f = [] {
    stereoflow::PouringScene scene(stereoflow::pouring_scenario("water_path"), 1);
    std::vector<cv::Mat> out(kFrames);
    for (int i = 0; i < kFrames; ++i)
      scene.render(stereoflow::Side::kLeft, 90 + i, out[static_cast<size_t>(i)]);
    return out;
  }();
  return f;
}

void run_lk(benchmark::State& state, int window) {
  cv::setNumThreads(1);
  const auto& f = frames();
  DenseLucasKanade lk(DenseLucasKanade::Params{window});
  cv::Mat s;
  size_t i = 0;
  for (auto _ : state) {
    lk.speed_squared(f[i % (kFrames - 1)], f[i % (kFrames - 1) + 1], s);
    benchmark::DoNotOptimize(s.data);
    ++i;
  }
  state.SetItemsProcessed(state.iterations());
}

void run_mask(benchmark::State& state, const FlowMask::Params& p) {
  cv::setNumThreads(1);
  const auto& f = frames();
  FlowMask mask(f[0].size(), p);
  FlowImage out;
  int64_t i = 0;
  for (auto _ : state) {
    mask.process(f[static_cast<size_t>(i % kFrames)], i, i, out);
    benchmark::DoNotOptimize(out.flow.data);
    ++i;
  }
  state.SetItemsProcessed(state.iterations());
}

void BM_DenseLK(benchmark::State& state) { run_lk(state, 3); }
void BM_DenseLK_window5(benchmark::State& state) { run_lk(state, 5); }
void BM_FlowMask_paper(benchmark::State& state) { run_mask(state, FlowMask::paper_preset()); }
void BM_FlowMask_default(benchmark::State& state) { run_mask(state, FlowMask::Params{}); }
void BM_FlowMask_combined(benchmark::State& state) {
  FlowMask::Params p;
  p.cue = FlowMask::Cue::kCombined;  // the default plus the LK cue
  run_mask(state, p);
}

}  // namespace

BENCHMARK(BM_DenseLK)->Name("DenseLK")->Unit(benchmark::kMillisecond);
BENCHMARK(BM_DenseLK_window5)->Name("DenseLK/window5")->Unit(benchmark::kMillisecond);
BENCHMARK(BM_FlowMask_paper)->Name("FlowMask")->Unit(benchmark::kMillisecond);
BENCHMARK(BM_FlowMask_default)->Name("FlowMask/default")->Unit(benchmark::kMillisecond);
BENCHMARK(BM_FlowMask_combined)->Name("FlowMask/combined")->Unit(benchmark::kMillisecond);
