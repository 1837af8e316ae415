// The stream model per stereo update, one thread: StreamModel (the ballistic fit of this
// update's points and two earlier updates') and StreamModel/speed (the fit plus the texture
// speed along the curve between two frames). Points: a 5 mm stream falling 13 cm from 0.25
// m/s, 600 per update, 1.5 mm noise, 20 % replaced by clutter: the model thins them to its cap
// (450 fitted), with the rig's viewpoint and a cone's axis through the spout; images: the scene
// writer's rig, a random texture in each of the two frames.
#include <benchmark/benchmark.h>

#include <cmath>
#include <random>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/rectification.hpp"
#include "daemon/core/stream_model.hpp"
#include "daemon/core/stream_speed.hpp"
#include "daemon/sim/pouring_scene.hpp"

namespace {

using namespace stereoflow;

constexpr double kG = 9.81;

std::vector<cv::Point3f> stream_points(unsigned seed) {
  const cv::Vec3d S(0.0, -0.03, 0.22), v0(0.0, 0.25, -0.05);
  std::mt19937 rng(seed);
  std::normal_distribution<double> gauss(0, 0.0015);
  std::uniform_real_distribution<double> uni(0, 1);
  std::vector<cv::Point3f> out;
  for (int i = 0; i < 600; ++i) {
    cv::Vec3d p;
    if (uni(rng) < 0.2) {
      p = {-0.05 + 0.1 * uni(rng), -0.05 + 0.1 * uni(rng), 0.09 + 0.15 * uni(rng)};
    } else {
      const double dz = 0.13 * uni(rng);
      const double t = (v0[2] + std::sqrt(v0[2] * v0[2] + 2 * kG * dz)) / kG;
      p = S + v0 * t + cv::Vec3d(gauss(rng), gauss(rng), -0.5 * kG * t * t + gauss(rng));
    }
    out.emplace_back(static_cast<float>(p[0]), static_cast<float>(p[1]), static_cast<float>(p[2]));
  }
  return out;
}

void BM_StreamModel(benchmark::State& state) {
  const std::vector<cv::Point3f> pts[3] = {stream_points(1), stream_points(2), stream_points(3)};
  StreamModel m;
  m.set_landing_plane({{0, 0, 0.09}, {0, 0, 1}});
  // As the stereo stage sets them: the rig's viewpoint and a planner's cone axis.
  m.set_viewpoint({-0.6, -0.25, 0.22}, 0.08);
  m.set_exit_line({0.0, -0.035, 0.23}, cv::normalize(cv::Vec3d(0, 0.5, -1)));
  StreamFit f;
  int64_t t = 0;
  for (auto _ : state) {
    t += 16'666'667;
    m.update(pts[(t / 16'666'667) % 3], t, f);
    benchmark::DoNotOptimize(f.landing_point[0]);
  }
  state.counters["points"] = f.n_points;
  state.counters["ballistic"] = f.status == StreamFitStatus::kBallistic;
}

void BM_StreamModel_speed(benchmark::State& state) {
  const StereoCalibration calib = pouring_rig_calibration();
  const Rectifier rect(calib);
  const std::vector<cv::Point3f> pts[3] = {stream_points(1), stream_points(2), stream_points(3)};
  cv::Mat frames[2];
  cv::RNG rng(5);
  for (cv::Mat& g : frames) {
    g.create(rect.size(), CV_8UC1);
    rng.fill(g, cv::RNG::UNIFORM, 0, 255);
  }
  StreamModel m;
  m.set_landing_plane({{0, 0, 0.09}, {0, 0, 1}});
  // As the stereo stage sets them: the rig's viewpoint and a planner's cone axis.
  m.set_viewpoint({-0.6, -0.25, 0.22}, 0.08);
  m.set_exit_line({0.0, -0.035, 0.23}, cv::normalize(cv::Vec3d(0, 0.5, -1)));
  StreamSpeed speed(rect);
  FlowDynamics d;
  int64_t t = 0;
  int k = 0;
  for (auto _ : state) {
    t += 16'666'667;
    ++k;
    m.update(pts[k % 3], t, d.fit);
    speed.process(d.fit, frames[k % 2], t, calib.T_world_camera, 0.005, d);
    benchmark::DoNotOptimize(d.flow_speed_mps);
  }
  state.counters["points"] = d.fit.n_points;
}

}  // namespace

BENCHMARK(BM_StreamModel)->Name("StreamModel")->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_StreamModel_speed)->Name("StreamModel/speed")->Unit(benchmark::kMicrosecond);
