// Flow detection benchmarks (paper II.A) at 640x480 on one thread: DenseLK, DenseLK/window5,
// FlowMask (paper preset) and FlowMask/default.
#include <benchmark/benchmark.h>

#include <cmath>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/core/dense_lk.hpp"

namespace {

using stereoflow::DenseLucasKanade;

// A textured static background with a textured vertical band whose texture falls 18 px/frame,
// plus mild sensor noise: the kind of frame the detector sees while liquid pours.
std::vector<cv::Mat> make_frames(int n) {
  cv::RNG rng(7);
  cv::Mat noise(480 + 40 * n, 640, CV_32F);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 255);
  cv::Mat tex;
  cv::GaussianBlur(noise, tex, cv::Size(0, 0), 2.0);
  cv::normalize(tex, tex, 30, 220, cv::NORM_MINMAX);
  std::vector<cv::Mat> frames;
  for (int i = 0; i < n; ++i) {
    cv::Mat f = tex(cv::Rect(0, 0, 640, 480)).clone();
    cv::Mat band = tex(cv::Rect(0, 18 * i + 100, 14, 480));
    band.copyTo(f(cv::Rect(300, 0, 14, 480)));
    cv::Mat n8(480, 640, CV_32F);
    rng.fill(n8, cv::RNG::NORMAL, 0, 2.0);
    f += n8;
    cv::Mat g;
    f.convertTo(g, CV_8U);
    frames.push_back(g);
  }
  return frames;
}

void run_lk(benchmark::State& state, int window) {
  cv::setNumThreads(1);
  const auto frames = make_frames(8);
  DenseLucasKanade lk({window});
  cv::Mat s;
  size_t i = 0;
  for (auto _ : state) {
    lk.speed_squared(frames[i % 7], frames[i % 7 + 1], s);
    benchmark::DoNotOptimize(s.data);
    ++i;
  }
}

void BM_DenseLK(benchmark::State& state) { run_lk(state, 3); }
void BM_DenseLK_window5(benchmark::State& state) { run_lk(state, 5); }

}  // namespace

BENCHMARK(BM_DenseLK)->Name("DenseLK")->Unit(benchmark::kMillisecond);
BENCHMARK(BM_DenseLK_window5)->Name("DenseLK/window5")->Unit(benchmark::kMillisecond);
