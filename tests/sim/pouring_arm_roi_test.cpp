// An untextured arm moving sideways, at pipeline level: the change cue's rigid test no longer
// rejects it (rigid_min_isotropy, FlowMask.RigidTestOnAnUntexturedArm), so what keeps it out of
// the pouring result is the image ROI (the planner's upright cone below the source opening,
// projected into the images) and the exclusion volumes. Rendered scenes (PlainArm) through the
// whole PouringPipeline with the planner's requests; asserted on what a user reads: the 3D flow
// points, "flow on" and the average flow position against the scene's truth.
// docs/algorithms/flow_detection.md step 6 has the numbers.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <vector>

#include <gtest/gtest.h>

#include "daemon/core/pouring_pipeline.hpp"
#include "daemon/core/roi_mask.hpp"
#include "daemon/sim/pouring_scene.hpp"

namespace stereoflow {
namespace {

// A scene whose container holds still, tilted for pouring, above the cup (target (0, 0)), and
// pours water from 0.25 s on (or nothing), with the arm.
PouringScenario arm_scenario(PourMaterial material, const PlainArm& arm, double seconds) {
  PouringScenario s;
  s.name = "arm";
  s.material = material;
  s.duration_s = seconds;
  if (material != PourMaterial::kNone) s.pour_intervals_s = {{0.25, seconds}};
  s.plain_arm = arm;
  return s;
}

// What one run of the pipeline gave, against the scene's truth and the arm's swept box.
struct Tally {
  int results = 0, with_flow = 0;
  int truth_flow = 0, detected = 0;  // frames from 0.5 s on (the stream has arrived)
  int false_flow = 0;                // frames with flow where the truth has none
  long points = 0;
  long arm_points = 0;    // points within 3 cm of the arm's swept box, 1.5 cm from the truth
  long stray_points = 0;  // points farther than 1 cm from every truth point of their frame
  long arm_matches = 0;   // matches (before the 3D ROI) on the arm's image region
  std::vector<double> horizontal_m;  // |avg - truth avg| in x, y, frames with flow in both
  double horizontal(double q) const {
    if (horizontal_m.empty()) return -1;
    std::vector<double> h = horizontal_m;
    const auto k = static_cast<long>(q * static_cast<double>(h.size() - 1));
    std::nth_element(h.begin(), h.begin() + k, h.end());
    return h[static_cast<size_t>(k)];
  }
  void print(const char* what) const {
    std::printf(
        "%s: %d results, %d with flow (%d without truth flow), recall %d/%d, points %ld "
        "(arm %ld, stray %ld), arm matches %ld, horizontal median %.1f mm p95 %.1f mm\n",
        what, results, with_flow, false_flow, detected, truth_flow, points, arm_points,
        stray_points, arm_matches, 1000 * horizontal(0.5), 1000 * horizontal(0.95));
  }
};

// Runs the full pipeline over the scene, with the planner's ROI requests (plus `exclusions` in
// every one) applied to the pairs at or after their time, as the offline runner does, and a
// second stereo stage on the same flow images with `control_roi` instead (none: everything),
// for the controls. Counts the left camera's flow-mask pixels on the arm's image region.
struct ArmRun {
  Tally main, control;
  long arm_mask_px = 0;    // left flow-mask pixels on the arm's image region, all frames
  long arm_in_roi_px = 0;  // of those, inside the planner's image ROI
};

enum class ControlRoi { kNone, kPlanner };

ArmRun run(const PouringScenario& s, const std::vector<RoiBox>& exclusions, ControlRoi control_roi,
           const FlowMask::Params& mask = {}) {
  PouringScene scene(s, 1);
  auto rect = std::make_shared<const Rectifier>(scene.calibration());
  PouringParams params;
  params.mask = mask;
  // The planner knows the receiver: the average over the scene's height band (as the
  // end-to-end tests and eval_scenarios.sh configure it).
  params.summary.z_min_m = scene.layout().receiver_centre_m[2] + scene.layout().avg_z_min_m;
  params.summary.z_max_m = scene.layout().receiver_centre_m[2] + scene.layout().avg_z_max_m;
  PouringPipeline pipe(rect, params);
  StereoFlowStage control(rect, params);
  PouringResult control_result;

  // The arm's image region: the rays through its swept box (rectified left image).
  cv::Vec3d lo, hi;
  s.plain_arm.swept_box(0.0, lo, hi);
  Roi arm_roi;
  arm_roi.boxes.push_back({lo, hi, RoiApply::kImage});
  RoiMaskRenderer renderer(*rect);
  cv::Mat arm_left, arm_right;
  renderer.render(arm_roi, scene.calibration().T_world_camera, arm_left, arm_right);
  s.plain_arm.swept_box(0.03, lo, hi);

  // The paper protocol with ROI-1 at the paper's own 15° (not widened for the arc: this
  // scene's 0.25 m/s stream fits it), the ROI these tests and their figures were made with.
  std::vector<ControlEntry> requests = scene.planner_requests(PlannerProtocol::kPaper);
  for (ControlEntry& e : requests)
    if (e.kind == ControlEntry::Kind::kSetRoi) e.roi.cones.at(0).half_angle_deg = 15.0;
  size_t next = 0;
  Roi planner_roi;  // the planner's, without the exclusions
  cv::Mat planner_left, planner_right;
  pipe.set_before_stereo([&](int64_t t_left) {
    for (; next < requests.size() && requests[next].t_ns <= t_left; ++next) {
      ControlEntry& e = requests[next];
      if (e.kind == ControlEntry::Kind::kSetCameraPose) {
        pipe.set_camera_pose(e.t_ns, e.T_world_camera);
      } else if (e.kind == ControlEntry::Kind::kSetRoi) {
        planner_roi = e.roi;
        if (control_roi == ControlRoi::kPlanner) control.set_roi(e.roi);
        e.roi.exclusions.insert(e.roi.exclusions.end(), exclusions.begin(), exclusions.end());
        pipe.set_roi(e.roi);
      }
    }
  });

  ArmRun out;
  std::vector<cv::Point3f> truth_pts;
  const auto tally = [&](const PouringResult& r, Tally& t) {
    ++t.results;
    t.with_flow += r.summary.flow;
    const TruthRow truth = scene.truth(r.left_sequence);
    const double ts = static_cast<double>(r.left_sequence) / scene.fps();
    if (ts >= 0.5 && truth.flow) {
      ++t.truth_flow;
      t.detected += r.summary.flow;
    }
    t.false_flow += !truth.flow && r.summary.flow;
    if (truth.flow && r.summary.flow)
      t.horizontal_m.push_back(
          std::hypot(r.summary.avg[0] - truth.avg[0], r.summary.avg[1] - truth.avg[1]));
    scene.truth_points(r.left_sequence, truth_pts);
    for (const cv::Point3f& p : r.points) {
      ++t.points;
      double best = 1e9;
      for (const cv::Point3f& q : truth_pts)
        best = std::min(best, static_cast<double>(cv::norm(p - q)));
      t.stray_points += best > 0.01;
      t.arm_points += best > 0.015 && p.x >= lo[0] && p.x <= hi[0] && p.y >= lo[1] &&
                      p.y <= hi[1] && p.z >= lo[2] && p.z <= hi[2];
    }
    for (const StereoMatch& m : r.matches) {
      const int u = static_cast<int>(std::lround(m.u)), v = static_cast<int>(std::lround(m.v));
      if (u >= 0 && v >= 0 && u < arm_left.cols && v < arm_left.rows)
        t.arm_matches += arm_left.at<uint8_t>(v, u) != 0;
    }
  };
  const auto sink = [&](const PouringResult& r) {
    tally(r, out.main);
    const FlowImage* left = pipe.result_flow(Side::kLeft);
    const FlowImage* right = pipe.result_flow(Side::kRight);
    if (right)
      control.process(*left, *right, r.T_world_camera, control_result);
    else
      control.process_unpaired(*left, r.T_world_camera, control_result);
    tally(control_result, out.control);
    renderer.render(planner_roi, r.T_world_camera, planner_left, planner_right);
    const cv::Mat& roi = planner_left;
    for (int y = 0; y < left->flow.rows; ++y) {
      const uint8_t* f = left->flow.ptr<uint8_t>(y);
      const uint8_t* a = arm_left.ptr<uint8_t>(y);
      const uint8_t* m = roi.empty() ? nullptr : roi.ptr<uint8_t>(y);
      for (int x = 0; x < left->flow.cols; ++x) {
        if (!f[x] || !a[x]) continue;
        ++out.arm_mask_px;
        out.arm_in_roi_px += m == nullptr || m[x] != 0;
      }
    }
  };
  cv::Mat frame;
  for (int64_t i = 0; i < scene.frame_count(); ++i) {
    scene.render(Side::kLeft, i, frame);
    pipe.push(Side::kLeft, frame, scene.capture_time_ns(Side::kLeft, i), i, sink);
    scene.render(Side::kRight, i, frame);
    pipe.push(Side::kRight, frame, scene.capture_time_ns(Side::kRight, i), i, sink);
  }
  pipe.finish(sink);
  return out;
}

// A plain vertical arm swaying sideways (along world y: image horizontal) at 1 Hz.
PlainArm arm_at(cv::Vec3d centre, cv::Vec3d half_size, double sway_m) {
  PlainArm a;
  a.enabled = true;
  a.centre_m = centre;
  a.half_size_m = half_size;
  a.sway_m = {0, sway_m, 0};
  a.sway_hz = 1.0;
  return a;
}

// (a) Beside the pour, outside the planner's cones, reaching from above the image down to
// 5 cm above the table; nothing is poured. Measured (seed 1, 1 s): without an ROI 59 of 60
// frames have flow and 28171 points (the arm passes the flow mask: 503350 mask pixels on its
// image region); with the planner's ROI none.
TEST(PouringArmRoi, AnUntexturedArmOutsideTheRoiConeYieldsNoFlow) {
  const PlainArm arm = arm_at({0.0, -0.17, 0.27}, {0.02, 0.025, 0.22}, 0.02);
  const ArmRun r = run(arm_scenario(PourMaterial::kNone, arm, 1.0), {}, ControlRoi::kNone);
  r.main.print("planner ROI");
  r.control.print("no ROI (control)");
  std::printf("arm flow-mask px %ld, inside the image ROI %ld\n", r.arm_mask_px, r.arm_in_roi_px);
  // Control: the arm passes the flow mask and, without an ROI, is reported as flow.
  EXPECT_GT(r.arm_mask_px, 10000) << "the arm's pixels pass the flow mask (else the test is weak)";
  EXPECT_GT(r.control.with_flow, r.control.results / 2);
  EXPECT_GT(r.control.arm_points, 1000);
  // The image ROI removes it: it lies outside the projected cone, no match is made on it.
  EXPECT_EQ(r.arm_in_roi_px, 0) << "the arm must be outside the planner's image ROI";
  EXPECT_EQ(r.main.arm_matches, 0);
  EXPECT_EQ(r.main.points, 0);
  EXPECT_EQ(r.main.with_flow, 0);
}

// (b) Beside the stream, inside the planner's image cone, and inside an exclusion box around
// its sweep (what a planner sends for its own arm) with a 2 cm margin: with 1 cm, 133 points in
// 90 frames remain just below the arm's lower end (never 10 in a frame, so never flow); water
// is poured into the cup.
// (c) The control is the same run without the exclusion: an arm inside the image ROI that is
// not excluded IS taken for flow, the rigid test does not catch it. Measured (seed 1, 1.25 s):
// without the exclusion flow in all 15 frames before the stream arrives, 5328 matches on the
// arm, the average 19.7 mm (median; p95 35.2) from the truth; with it 1.2 / 3.7 mm, recall
// 45 / 45 (1.5 s of the scene without the arm: 1.1 / 3.9 mm). docs/algorithms/flow_detection.md
// step 6 has the same arm with nothing poured and with the rigid test before e790535.
TEST(PouringArmRoi, AnExcludedArmInsideTheRoiConeYieldsNoPointsAndTheStreamIsStillPlaced) {
  const PlainArm arm = arm_at({0.0, -0.08, 0.11}, {0.015, 0.012, 0.08}, 0.012);
  cv::Vec3d lo, hi;
  arm.swept_box(0.02, lo, hi);
  const ArmRun r = run(arm_scenario(PourMaterial::kWater, arm, 1.25), {{lo, hi, RoiApply::kBoth}},
                       ControlRoi::kPlanner);
  r.main.print("planner ROI + exclusion");
  r.control.print("planner ROI (control)");
  std::printf("arm flow-mask px %ld, inside the image ROI %ld\n", r.arm_mask_px, r.arm_in_roi_px);
  EXPECT_GT(r.arm_mask_px, 5000) << "the arm's pixels pass the flow mask (else the test is weak)";
  EXPECT_GT(r.arm_in_roi_px, r.arm_mask_px / 4) << "the arm must be inside the planner's image ROI";
  // Control (c): without the exclusion the arm gives matches, points and flow.
  EXPECT_GT(r.control.arm_matches, 1000);
  EXPECT_GT(r.control.arm_points, 1000);
  EXPECT_GT(r.control.false_flow, 0) << "if the arm is no longer taken for flow, update the docs";
  // With it: nothing from the arm, no flow before the stream, the stream found and placed
  // (the pouring bars, as the end-to-end tests score them).
  EXPECT_EQ(r.main.arm_matches, 0);
  EXPECT_EQ(r.main.arm_points, 0);
  EXPECT_EQ(r.main.false_flow, 0);
  ASSERT_GT(r.main.truth_flow, 30);
  EXPECT_GE(r.main.detected, r.main.truth_flow * 95 / 100);
  EXPECT_LE(r.main.horizontal(0.5), 0.005);
  EXPECT_LE(r.main.horizontal(0.95), 0.015);
}

}  // namespace
}  // namespace stereoflow
