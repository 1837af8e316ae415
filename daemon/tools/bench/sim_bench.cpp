// SimRender: one raw 640x480 camera frame of the synthetic pouring scene (static background
// copy, container ray cast, stream rasterization, vibration shift, flicker and noise). The
// daemon's live synthetic source renders two of these per 1/60 s alongside processing.
#include <benchmark/benchmark.h>

#include <string>

#include <opencv2/core.hpp>

#include "daemon/sim/pouring_scene.hpp"

namespace {

// seed 1: the reference member; another seed: a family member (a drawn rig with a rotating
// vibration, static structure, another container).
void render_bench(benchmark::State& state, const char* scenario, uint64_t seed = 1) {
  stereoflow::PouringScene scene(stereoflow::pouring_family_member(scenario, seed), seed);
  cv::Mat out;
  int64_t frame = 60;
  for (auto _ : state) {
    scene.render(stereoflow::Side::kLeft, frame, out);
    benchmark::DoNotOptimize(out.data);
    frame = 60 + (frame + 1) % 240;
  }
  state.SetItemsProcessed(state.iterations());
}

void SimRender(benchmark::State& state) { render_bench(state, "water_path"); }
void SimRenderPowder(benchmark::State& state) { render_bench(state, "powder_shake"); }
void SimRenderFamily(benchmark::State& state) { render_bench(state, "water_path", 3); }

void SimTruth(benchmark::State& state) {
  stereoflow::PouringScene scene(stereoflow::pouring_scenario("water_path"), 1);
  int64_t frame = 60;
  for (auto _ : state) {
    benchmark::DoNotOptimize(scene.truth(frame));
    frame = 60 + (frame + 1) % 240;
  }
}

}  // namespace

BENCHMARK(SimRender)->Unit(benchmark::kMillisecond);
BENCHMARK(SimRenderPowder)->Unit(benchmark::kMillisecond);
BENCHMARK(SimRenderFamily)->Unit(benchmark::kMillisecond);
BENCHMARK(SimTruth)->Unit(benchmark::kMillisecond);
