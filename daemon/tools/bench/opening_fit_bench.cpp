// OpeningFit: container-opening fit on a synthetic pouring scene (640x480, one core).
// Reports the time of one fit and, as counters, its accuracy against the scene's truth.
// OpeningFitEdges: the per-image-pair edge preprocessing (set_images).
#include <cmath>
#include <memory>

#include <benchmark/benchmark.h>
#include <opencv2/calib3d.hpp>

#include "daemon/core/opening_fit.hpp"
#include "daemon/core/rectification.hpp"
#include "daemon/sim/pouring_scene.hpp"

namespace stereoflow {
namespace {

/// One rendered, rectified frame of the water scenario without the stream, plus its truth.
struct OpeningScene {
  std::unique_ptr<PouringScene> scene;
  std::unique_ptr<Rectifier> rect;
  cv::Mat left, right;
  cv::Vec3d centre, axis{0, 0, 1};
  double radius_m = 0;

  static const OpeningScene& get() {
    static const OpeningScene s = [] {
      OpeningScene o;
      o.scene = std::make_unique<PouringScene>(pouring_scenario("water_path"), 7);
      o.rect = std::make_unique<Rectifier>(o.scene->calibration());
      cv::Mat raw;
      o.scene->render(Side::kLeft, 0, raw, false);
      o.rect->rectify(Side::kLeft, raw, o.left);
      o.scene->render(Side::kRight, 0, raw, false);
      o.rect->rectify(Side::kRight, raw, o.right);
      const PouringLayout& L = o.scene->layout();
      o.centre = L.receiver_centre_m + cv::Vec3d(0, 0, L.rim_height_m);
      o.radius_m = L.receiver_radius_m;
      return o;
    }();
    return s;
  }

  cv::Matx44d truth() const {
    return {1, 0, 0, centre[0], 0, 1, 0, centre[1], 0, 0, 1, centre[2], 0, 0, 0, 1};
  }
};

/// Truth moved 2 cm and tilted 5° in one of eight fixed directions.
cv::Matx44d start_pose(const cv::Matx44d& truth, int k) {
  const double a = k * CV_PI / 4.0;
  const cv::Vec3d shift =
      cv::normalize(cv::Vec3d(std::cos(a), std::sin(a), k % 2 ? 0.5 : -0.5)) * 0.02;
  cv::Matx33d dR;
  cv::Rodrigues(cv::Vec3d(std::cos(a + 1.0), std::sin(a + 1.0), 0) * (5.0 * CV_PI / 180.0), dR);
  cv::Matx44d T = truth;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) T(r, c) = dR(r, c);
    T(r, 3) += shift[r];
  }
  return T;
}

void OpeningFit(benchmark::State& state) {
  const OpeningScene& s = OpeningScene::get();
  OpeningFitter::Params p;
  const bool original = state.range(1) != 0;
  if (original) {
    p.score = OpeningFitter::Score::kOriginal;
    p.sample_spacing_px = 0;
    p.restarts = 1;
    p.fine_modes = 1;
    p.depth_iterations = 0;
  }
  const OpeningShape shape = OpeningShape::circle(s.radius_m, original ? 20 : 64);
  OpeningBounds bnd;
  if (original) bnd.scale = 0, bnd.wall_max_m = 0;  // the original fitted the pose of one edge only
  OpeningFitter fitter(*s.rect, s.scene->calibration().T_world_camera, p);
  fitter.set_images(s.left, s.right);
  const cv::Matx44d start = start_pose(s.truth(), static_cast<int>(state.range(0)));
  struct OpeningFit fit;  // "struct": the benchmark function shares the name
  for (auto _ : state) {
    fit = fitter.fit(shape, start, bnd);
    benchmark::DoNotOptimize(fit.quality);
  }
  state.counters["centre_err_mm"] = cv::norm(fit.centre_m - s.centre) * 1000;
  state.counters["axis_err_deg"] =
      std::acos(std::clamp(fit.axis.dot(s.axis), -1.0, 1.0)) * 180.0 / CV_PI;
  state.counters["quality"] = fit.quality;
  state.counters["fitted"] = fit.fitted;
  state.counters["evals"] = fit.evaluations;
  state.counters["margin"] = fit.margin;
  state.counters["wall_mm"] = fit.wall_m * 1000;
}
// Args: start direction 0..7, score (0 tensor, 1 original).
BENCHMARK(OpeningFit)
    ->ArgsProduct({{0, 1, 2, 3, 4, 5, 6, 7}, {0}})
    ->ArgsProduct({{0, 1}, {1}})
    ->Unit(benchmark::kMillisecond)
    ->Iterations(3);

void OpeningFitEdges(benchmark::State& state) {
  const OpeningScene& s = OpeningScene::get();
  OpeningFitter fitter(*s.rect, s.scene->calibration().T_world_camera);
  for (auto _ : state) fitter.set_images(s.left, s.right);
}
BENCHMARK(OpeningFitEdges)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace stereoflow
