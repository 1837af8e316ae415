// Stereo-update stages after flow detection, 640x480, one thread: FlowStereo (defaults and the
// paper's variant), Triangulate, RoiMask, RoiFilter, SourceContainerCut, FlowSummary.
//
// The flow images are rendered from a falling stream seen by a rig like the scene writer's
// (f ~ 213 px wide-angle cameras, B = 9.6 cm, the left camera 0.36 m beside the pour, looking
// slightly down): a ballistic 5 mm stream from a spout 22 cm above the table, drawn into both
// rectified images, widened by 8 px on each side as the paper's temporal OR and dilations leave
// it, then the vertical 1x20 mean (step E); plus a few unmatched noise blobs in each image.
#include <benchmark/benchmark.h>

#include <cmath>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/core/flow_stereo.hpp"
#include "daemon/core/flow_summary.hpp"
#include "daemon/core/roi.hpp"
#include "daemon/core/roi_mask.hpp"
#include "daemon/core/source_container.hpp"
#include "daemon/core/triangulation.hpp"

namespace {

using namespace stereoflow;

StereoCalibration bench_rig() {
  StereoCalibration c;
  c.image_size = {640, 480};
  c.K1 = cv::Matx33d(212.8, 0, 323.1, 0, 213.4, 237.6, 0, 0, 1);
  c.K2 = cv::Matx33d(214.9, 0, 316.4, 0, 215.2, 243.9, 0, 0, 1);
  c.D1 = (cv::Mat_<double>(1, 5) << -0.262, 0.0521, 0.00091, -0.00062, 0.0);
  c.D2 = (cv::Mat_<double>(1, 5) << -0.254, 0.0494, -0.00071, 0.00043, 0.0);
  cv::Mat R;
  cv::Rodrigues(cv::Vec3d(0.0061, -0.0112, 0.0043), R);
  c.R = cv::Matx33d(R);
  c.T = cv::Vec3d(-0.0958, 0.0007, -0.0011);
  const cv::Vec3d C(-0.34, -0.03, 0.25), target(0.0, 0.005, 0.13);
  const cv::Vec3d zc = cv::normalize(target - C);
  const cv::Vec3d xc = cv::normalize(zc.cross(cv::Vec3d(0, 0, 1)));
  const cv::Vec3d yc = zc.cross(xc);
  c.T_world_camera = cv::Matx44d(xc[0], yc[0], zc[0], C[0], xc[1], yc[1], zc[1], C[1], xc[2], yc[2],
                                 zc[2], C[2], 0, 0, 0, 1);
  return c;
}

struct Fixture {
  StereoCalibration calib = bench_rig();
  Rectifier rect{calib};
  FlowImage left, right;
  Roi roi;

  Fixture() {
    const cv::Size size = calib.image_size;
    cv::Mat masks[2] = {cv::Mat::zeros(size, CV_8UC1), cv::Mat::zeros(size, CV_8UC1)};
    const cv::Matx44d T_cw = calib.T_world_camera.inv();
    const cv::Matx34d* P[2] = {&rect.P1(), &rect.P2()};
    // Ballistic stream: leaves the spout at 0.25 m/s along +y, falls to the rim at z = 0.09.
    const cv::Vec3d spout(0.0, -0.02, 0.22);
    for (double t = 0; t < 0.3; t += 0.0005) {
      const cv::Vec3d X = spout + cv::Vec3d(0, 0.25 * t, -4.905 * t * t);
      if (X[2] < 0.09) break;
      const cv::Vec4d Xc = T_cw * cv::Vec4d(X[0], X[1], X[2], 1);
      const cv::Vec3d Xr = rect.R1() * cv::Vec3d(Xc[0], Xc[1], Xc[2]);
      for (int i = 0; i < 2; ++i) {
        const cv::Vec3d p = *P[i] * cv::Vec4d(Xr[0], Xr[1], Xr[2], 1);
        const double r_px = rect.focal_px() * 0.0025 / Xr[2] + 8.0;
        cv::circle(masks[i], cv::Point(cvRound(p[0] / p[2] * 16), cvRound(p[1] / p[2] * 16)),
                   cvRound(r_px * 16), cv::Scalar(255), cv::FILLED, cv::LINE_8, 4);
      }
    }
    cv::RNG rng(3);
    for (int i = 0; i < 2; ++i)
      for (int b = 0; b < 4; ++b)
        cv::circle(masks[i], cv::Point(rng.uniform(0, 640), rng.uniform(0, 480)),
                   rng.uniform(4, 12), cv::Scalar(255), cv::FILLED);
    cv::blur(masks[0], left.flow, {1, 20});
    cv::blur(masks[1], right.flow, {1, 20});
    left.recent = masks[0];
    right.recent = masks[1];
    // Gray frames with the stream (and blobs) darker than a mid-gray background, edges soft,
    // so that edge_refine has outlines to work on.
    cv::Mat soft;
    FlowImage* img[2] = {&left, &right};
    for (int i = 0; i < 2; ++i) {
      cv::blur(masks[i], soft, {3, 3});
      soft.convertTo(img[i]->gray, CV_8UC1, -0.4, 170.0);
    }
    // Paper §VI: an upright cone over the opening on the images, a cone along the pour on the
    // points, and the container's arm excluded.
    RoiCone image_cone;
    image_cone.apex = {0.0, -0.02, 0.24};
    image_cone.axis = {0, 0, -1};
    image_cone.half_angle_deg = 15;
    image_cone.length_m = 0.25;
    image_cone.apply = RoiApply::kImage;
    RoiCone point_cone = image_cone;
    point_cone.axis = cv::normalize(cv::Vec3d(0, 0.15, -1));
    point_cone.half_angle_deg = 30;
    point_cone.apply = RoiApply::kPoints;
    roi.cones = {image_cone, point_cone};
    roi.exclusions.push_back({{-0.05, -0.12, 0.24}, {0.05, -0.04, 0.40}});
  }
};

const Fixture& fixture() {
  static const Fixture f;
  return f;
}

void run_flow_stereo(benchmark::State& state, const FlowStereo::Params& p, bool with_roi) {
  cv::setNumThreads(1);
  const Fixture& f = fixture();
  FlowStereo fs(f.rect, p);
  cv::Mat roi_l, roi_r;
  if (with_roi) RoiMaskRenderer(f.rect).render(f.roi, f.calib.T_world_camera, roi_l, roi_r);
  StereoMatches m;
  for (auto _ : state) {
    fs.process(f.left, f.right, roi_l, roi_r, m);
    benchmark::DoNotOptimize(m.data());
  }
  state.counters["matches"] = static_cast<double>(m.size());
  state.counters["blocks"] = fs.matched_blocks();
  state.counters["disparities"] = fs.d_max_px() - fs.d_min_px() + 1;
}

void BM_FlowStereo(benchmark::State& state) { run_flow_stereo(state, {}, false); }
void BM_FlowStereo_roi(benchmark::State& state) { run_flow_stereo(state, {}, true); }
// The ROI cutting the position runs at its edge (roi_whole_runs off), for the ratio to /roi.
void BM_FlowStereo_roi_cut(benchmark::State& state) {
  FlowStereo::Params p;
  p.roi_whole_runs = false;
  run_flow_stereo(state, p, true);
}
void BM_FlowStereo_paper(benchmark::State& state) {
  FlowStereo::Params p;
  p.correlation = FlowStereo::Correlation::kBinary;
  p.sum_block_rows = false;
  p.subpixel = false;
  run_flow_stereo(state, p, false);
}
void BM_FlowStereo_binary_sum(benchmark::State& state) {
  FlowStereo::Params p;
  p.correlation = FlowStereo::Correlation::kBinary;
  run_flow_stereo(state, p, false);
}

// Matches of the default configuration, for the stages downstream.
StereoMatches default_matches() {
  const Fixture& f = fixture();
  FlowStereo fs(f.rect, FlowStereo::Params{});
  StereoMatches m;
  fs.process(f.left, f.right, cv::Mat(), cv::Mat(), m);
  return m;
}

void BM_Triangulate(benchmark::State& state) {
  const Fixture& f = fixture();
  const StereoMatches m = default_matches();
  const Triangulator tri(f.rect);
  std::vector<cv::Point3f> pts;
  for (auto _ : state) {
    tri.process(m, f.calib.T_world_camera, pts);
    benchmark::DoNotOptimize(pts.data());
  }
  state.counters["points"] = static_cast<double>(pts.size());
}

void BM_RoiMask(benchmark::State& state) {
  cv::setNumThreads(1);
  const Fixture& f = fixture();
  RoiMaskRenderer renderer(f.rect);
  cv::Mat l, r;
  for (auto _ : state) {
    renderer.render(f.roi, f.calib.T_world_camera, l, r);
    benchmark::DoNotOptimize(l.data);
  }
  state.counters["inside_px"] = cv::countNonZero(l);
}

void BM_RoiFilter(benchmark::State& state) {
  const Fixture& f = fixture();
  std::vector<cv::Point3f> all;
  Triangulator(f.rect).process(default_matches(), f.calib.T_world_camera, all);
  std::vector<cv::Point3f> pts;
  pts.reserve(all.size());
  for (auto _ : state) {
    pts.assign(all.begin(), all.end());
    roi_filter_points(f.roi, pts);
    benchmark::DoNotOptimize(pts.data());
  }
  state.counters["points_in"] = static_cast<double>(all.size());
  state.counters["points_kept"] = static_cast<double>(pts.size());
}

// The source container's per-frame work on the RoiMask / RoiFilter fixture: a 8 x 8 x 12 cm box
// whose spout is the stream's, cut from both masks, then its volume from the points.
void BM_SourceContainer(benchmark::State& state) {
  cv::setNumThreads(1);
  const Fixture& f = fixture();
  SourceContainerModel c;
  c.box_min = {-0.04, -0.04, -0.06};
  c.box_max = {0.04, 0.04, 0.06};
  c.spout = {0.0, 0.04, 0.06};
  cv::Matx44d T_world_container = cv::Matx44d::eye();
  T_world_container(1, 3) = -0.06;
  T_world_container(2, 3) = 0.16;
  SourceContainerExclusion cut(f.rect);
  cut.set(c);
  cv::Mat l, r;
  RoiMaskRenderer(f.rect).render(f.roi, f.calib.T_world_camera, l, r);
  std::vector<cv::Point3f> all;
  Triangulator(f.rect).process(default_matches(), f.calib.T_world_camera, all);
  std::vector<cv::Point3f> pts;
  pts.reserve(all.size());
  for (auto _ : state) {
    cut.cut_masks(f.calib.T_world_camera, T_world_container, l, r);
    pts.assign(all.begin(), all.end());
    cut.filter_points(T_world_container, pts);
    benchmark::DoNotOptimize(pts.data());
  }
  state.counters["points_kept"] = static_cast<double>(pts.size());
}

void BM_FlowSummary(benchmark::State& state) {
  const Fixture& f = fixture();
  const StereoMatches m = default_matches();
  std::vector<cv::Point3f> pts;
  Triangulator(f.rect).process(m, f.calib.T_world_camera, pts);
  roi_filter_points(f.roi, pts);
  FlowSummarizer::Params p;
  p.z_max_m = 0.19;
  const FlowSummarizer s(p);
  FlowSummary out;
  for (auto _ : state) {
    s.process(pts, m, f.rect, out);
    benchmark::DoNotOptimize(out.avg[0]);
  }
  state.counters["points"] = out.n_points;
}

}  // namespace

BENCHMARK(BM_FlowStereo)->Name("FlowStereo")->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_FlowStereo_roi)->Name("FlowStereo/roi")->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_FlowStereo_roi_cut)->Name("FlowStereo/roi_cut")->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_FlowStereo_paper)->Name("FlowStereo/paper")->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_FlowStereo_binary_sum)->Name("FlowStereo/binary_sum")->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_Triangulate)->Name("Triangulate")->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_RoiMask)->Name("RoiMask")->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_RoiFilter)->Name("RoiFilter")->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_SourceContainer)->Name("SourceContainerCut")->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_FlowSummary)->Name("FlowSummary")->Unit(benchmark::kMicrosecond);
