// Tests of the synthetic pouring scenes: determinism, unsynchronized timestamps, agreement of
// rendering and truth, the no-flow scenario, and the written sequence directory.
#include "daemon/sim/pouring_scene.hpp"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <random>
#include <thread>

#include <unistd.h>

#include <gtest/gtest.h>
#include <yaml-cpp/yaml.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/core/input_error.hpp"
#include "daemon/io/calibration_io.hpp"
#include "daemon/io/control_script.hpp"
#include "daemon/io/sequence.hpp"

namespace stereoflow {
namespace {

namespace fs = std::filesystem;

// Projects world points into one camera of the calibration with OpenCV (independently of the
// scene's own projection code).
std::vector<cv::Point2f> project(const StereoCalibration& c, Side side,
                                 const std::vector<cv::Point3f>& world) {
  const cv::Matx44d Tcw = c.T_world_camera.inv();
  cv::Matx33d R(Tcw(0, 0), Tcw(0, 1), Tcw(0, 2), Tcw(1, 0), Tcw(1, 1), Tcw(1, 2), Tcw(2, 0),
                Tcw(2, 1), Tcw(2, 2));
  cv::Vec3d t(Tcw(0, 3), Tcw(1, 3), Tcw(2, 3));
  if (side == Side::kRight) {
    t = c.R * t + c.T;
    R = c.R * R;
  }
  cv::Mat rvec;
  cv::Rodrigues(cv::Mat(R), rvec);
  std::vector<cv::Point2f> px;
  cv::projectPoints(world, rvec, cv::Mat(t), cv::Mat(side == Side::kLeft ? c.K1 : c.K2),
                    side == Side::kLeft ? c.D1 : c.D2, px);
  return px;
}

// Fraction of truth points whose projection lies on a pixel the stream changed.
double fraction_on_stream(PouringScene& scene, Side side, int64_t frame) {
  std::vector<cv::Point3f> pts;
  scene.truth_points(frame, pts);
  if (pts.empty()) return -1;
  cv::Mat with, without;
  scene.render(side, frame, with, true);
  scene.render(side, frame, without, false);
  const auto px = project(scene.calibration(), side, pts);
  int hits = 0;
  for (const auto& p : px) {
    bool changed = false;
    const int x0 = static_cast<int>(std::lround(p.x)), y0 = static_cast<int>(std::lround(p.y));
    for (int dy = -1; dy <= 1 && !changed; ++dy)
      for (int dx = -1; dx <= 1 && !changed; ++dx) {
        const int x = x0 + dx, y = y0 + dy;
        if (x < 0 || y < 0 || x >= with.cols || y >= with.rows) continue;
        changed = std::abs(int(with.at<uint8_t>(y, x)) - int(without.at<uint8_t>(y, x))) >= 2;
      }
    hits += changed;
  }
  return static_cast<double>(hits) / static_cast<double>(px.size());
}

TEST(PouringScene, ScenarioNamesAreValidAndUnknownNamesListThem) {
  const auto names = pouring_scenario_names();
  ASSERT_GE(names.size(), 8u);
  for (const auto& n : names) EXPECT_EQ(pouring_scenario(n).name, n);
  try {
    pouring_scenario("lava");
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("water_path"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("lava"), std::string::npos);
  }
}

TEST(PouringScene, RigLensIsInvertibleOverTheWholeImage) {
  const StereoCalibration c = pouring_rig_calibration();
  PouringScene scene(pouring_scenario("dish", 0.5), 1);
  EXPECT_EQ(cv::norm(cv::Mat(c.K1), cv::Mat(scene.calibration().K1)), 0.0);
  // The radial polynomial is strictly increasing out beyond the image corners, so every raw
  // pixel has exactly one ray. (cv::undistortPoints' fixed-point iteration does not converge
  // near the borders of a lens this wide; the scene inverts the model by Newton's method.)
  for (Side side : {Side::kLeft, Side::kRight}) {
    const cv::Matx33d& K = side == Side::kLeft ? c.K1 : c.K2;
    const cv::Mat& D = side == Side::kLeft ? c.D1 : c.D2;
    const double k1 = D.at<double>(0), k2 = D.at<double>(1), k3 = D.at<double>(4);
    const double corner = std::hypot(std::max(K(0, 2), 640 - K(0, 2)) / K(0, 0),
                                     std::max(K(1, 2), 480 - K(1, 2)) / K(1, 1));
    double prev = 0;
    for (double r = 0.01; r < 4.0; r += 0.01) {
      const double r2 = r * r, rd = r * (1 + r2 * (k1 + r2 * (k2 + r2 * k3)));
      ASSERT_GT(rd, prev) << "radius " << r;
      prev = rd;
    }
    EXPECT_GT(prev, corner * 1.2);
    // A point seen at a corner re-projects there through OpenCV's own model.
    const double xn = 1.6, yn = 1.2;  // beyond the corner ray
    std::vector<cv::Point2f> px;
    cv::projectPoints(std::vector<cv::Point3f>{{float(xn), float(yn), 1.f}}, cv::Vec3d(0, 0, 0),
                      cv::Vec3d(0, 0, 0), K, D, px);
    EXPECT_GT(px[0].x, 640 - 80);
    EXPECT_GT(px[0].y, 480 - 80);
  }
}

TEST(PouringScene, SameSeedRendersIdenticalImagesAndTruth) {
  const auto s = pouring_scenario("coke", 1.0);
  PouringScene a(s, 7), b(s, 7), c(s, 8);
  cv::Mat ia, ib, ic;
  for (int64_t f : {5, 40}) {
    for (Side side : {Side::kLeft, Side::kRight}) {
      a.render(side, f, ia);
      b.render(side, f, ib);
      c.render(side, f, ic);
      ASSERT_EQ(ia.type(), CV_8UC1);
      EXPECT_EQ(cv::norm(ia, ib, cv::NORM_INF), 0.0) << "frame " << f;
      EXPECT_GT(cv::norm(ia, ic, cv::NORM_L1), 0.0) << "another seed must differ";
      EXPECT_EQ(a.capture_time_ns(side, f), b.capture_time_ns(side, f));
    }
    const TruthRow ta = a.truth(f), tb = b.truth(f);
    EXPECT_EQ(ta.flow, tb.flow);
    EXPECT_EQ(ta.n_visible, tb.n_visible);
    EXPECT_EQ(ta.avg, tb.avg);
  }
  // Rendering out of order gives the same image (no hidden per-frame state).
  a.render(Side::kLeft, 40, ia);
  b.render(Side::kLeft, 3, ib);
  b.render(Side::kLeft, 40, ib);
  EXPECT_EQ(cv::norm(ia, ib, cv::NORM_INF), 0.0);
}

TEST(PouringScene, TimestampsAreUnsynchronizedAndMonotonic) {
  PouringScene scene(pouring_scenario("water_path", 2.0), 3);
  const double period = 1e9 / scene.fps();
  EXPECT_GT(scene.right_offset_ns(), 0);
  EXPECT_LT(scene.right_offset_ns(), static_cast<int64_t>(period));
  double sum_offset = 0, sum_sq_jitter = 0;
  const int n = 300;
  for (int i = 0; i < n; ++i) {
    const int64_t l = scene.capture_time_ns(Side::kLeft, i),
                  r = scene.capture_time_ns(Side::kRight, i);
    if (i > 0) {
      EXPECT_GT(l, scene.capture_time_ns(Side::kLeft, i - 1));
      EXPECT_GT(r, scene.capture_time_ns(Side::kRight, i - 1));
    }
    sum_offset += static_cast<double>(r - l);
    const double jl = static_cast<double>(l - scene.capture_time_ns(Side::kLeft, 0)) - i * period;
    sum_sq_jitter += jl * jl;
  }
  const double mean_offset = sum_offset / n;
  EXPECT_NEAR(mean_offset, static_cast<double>(scene.right_offset_ns()), 0.2e6);
  const double rms = std::sqrt(sum_sq_jitter / n);
  EXPECT_GT(rms, 0.1e6) << "timestamps must jitter";
  EXPECT_LT(rms, 1.5e6);
}

TEST(PouringScene, TruthPointsProjectOntoRenderedStream) {
  for (const char* name : {"water_path", "coke", "dish", "jelly"}) {
    PouringScene scene(pouring_scenario(name), 11);
    int checked = 0;
    for (int64_t f : {60, 90, 150}) {
      const TruthRow row = scene.truth(f);
      if (!row.flow) continue;
      for (Side side : {Side::kLeft, Side::kRight}) {
        // Truth is at the left frame's time; the right camera renders at its own time, so
        // only the left image must agree point by point.
        if (side == Side::kRight) continue;
        const double frac = fraction_on_stream(scene, side, f);
        EXPECT_GT(frac, 0.9) << name << " frame " << f;
        ++checked;
      }
    }
    EXPECT_GT(checked, 0) << name << ": no frame with flow";
  }
}

TEST(PouringScene, TruthPointsProjectOntoTheRenderedStreamForDrawnRigs) {
  for (const char* name : {"water_path", "coke", "jelly", "dish"}) {
    for (uint64_t seed : {2, 3, 4}) {
      PouringScene scene(pouring_family_member(name, seed), seed);
      int checked = 0;
      std::vector<cv::Point3f> pts;
      for (int64_t f = scene.frame_count() / 3; f < scene.frame_count();
           f += scene.frame_count() / 4) {
        scene.truth_points(f, pts);
        if (pts.size() < 10) continue;  // no flow, or mostly hidden behind the cup or container
        EXPECT_GT(fraction_on_stream(scene, Side::kLeft, f), 0.85)
            << name << " seed " << seed << " frame " << f;
        ++checked;
      }
      EXPECT_GT(checked, 0) << name << " seed " << seed << ": no frame with a visible stream";
    }
  }
}

TEST(PouringScene, TruthAverageLiesOnTheStreamAboveTheCup) {
  PouringScene scene(pouring_scenario("water_path"), 2);
  const auto& L = scene.layout();
  int with_flow = 0;
  for (int64_t f = 0; f < scene.frame_count(); f += 7) {
    const TruthRow r = scene.truth(f);
    if (!r.flow) continue;
    ++with_flow;
    EXPECT_GE(r.avg[2], L.avg_z_min_m - 1e-9);
    EXPECT_LE(r.avg[2], L.avg_z_max_m + 1e-9);
    // The paper's path keeps the stream within ~r + margin of the cup centre.
    EXPECT_LT(std::hypot(r.avg[0], r.avg[1]), 0.06) << "frame " << f;
    EXPECT_GT(r.n_visible, 20);
  }
  EXPECT_GT(with_flow, 40);
}

TEST(PouringScene, NoFlowScenarioHasNoFlowAnywhere) {
  PouringScene scene(pouring_scenario("no_flow_moving"), 5);
  std::vector<cv::Point3f> pts;
  for (int64_t f = 0; f < scene.frame_count(); ++f) {
    EXPECT_FALSE(scene.truth(f).flow) << "frame " << f;
    scene.truth_points(f, pts);
    EXPECT_TRUE(pts.empty());
  }
  // ...but the container does move between frames.
  cv::Mat a, b;
  scene.render(Side::kLeft, 30, a);
  scene.render(Side::kLeft, 60, b);
  cv::Mat diff;
  cv::absdiff(a, b, diff);
  EXPECT_GT(cv::countNonZero(diff > 40), 200);
}

// The optional untextured arm (PlainArm): drawn only where its box projects, one value per
// face (no texture), in front of the stream it hides (truth), and written to scene.yaml.
TEST(PouringScene, PlainArmIsUntexturedHidesTheStreamAndIsWritten) {
  PouringScenario s = pouring_scenario("water_path", 1.0);
  s.noise_sigma = 0;
  s.flicker = 0;
  s.vibration_px = 0;
  PouringScenario with_arm = s;
  PlainArm& arm = with_arm.plain_arm;
  arm.enabled = true;
  arm.centre_m = {-0.10, -0.02, 0.15};  // between the camera and the stream
  arm.half_size_m = {0.01, 0.01, 0.03};
  arm.sway_m = {0, 0, 0};
  PouringScene plain(s, 4), armed(with_arm, 4);
  const int64_t f = 40;  // pouring
  cv::Mat a, b, changed;
  plain.render(Side::kLeft, f, a);
  armed.render(Side::kLeft, f, b);
  cv::compare(a, b, changed, cv::CMP_NE);
  cv::Vec3d lo, hi;
  arm.swept_box(0, lo, hi);
  std::vector<cv::Point3f> corners;
  for (int i = 0; i < 8; ++i)
    corners.emplace_back(cv::Vec3f(
        cv::Vec3d((i & 1) ? hi[0] : lo[0], (i & 2) ? hi[1] : lo[1], (i & 4) ? hi[2] : lo[2])));
  const std::vector<cv::Point2f> px = project(armed.calibration(), Side::kLeft, corners);
  const cv::Rect box = cv::boundingRect(px) + cv::Size(12, 12) - cv::Point(6, 6);  // edges bow
  const int n_changed = cv::countNonZero(changed);
  EXPECT_GT(n_changed, 300);
  EXPECT_EQ(cv::countNonZero(changed(box & cv::Rect({}, changed.size()))), n_changed)
      << "pixels changed outside the arm's box " << box;
  // Untextured: inside its outline (2 px in) a few values, one per visible face.
  cv::Mat inner;
  cv::erode(changed, inner, cv::Mat(), {-1, -1}, 2);
  std::vector<int> values;
  for (int y = 0; y < inner.rows; ++y)
    for (int x = 0; x < inner.cols; ++x)
      if (inner.at<uint8_t>(y, x)) values.push_back(b.at<uint8_t>(y, x));
  ASSERT_GT(values.size(), 100u);
  std::sort(values.begin(), values.end());
  values.erase(std::unique(values.begin(), values.end()), values.end());
  EXPECT_LE(values.size(), 3u);
  // It hides part of the stream from the left camera.
  const TruthRow t0 = plain.truth(f), t1 = armed.truth(f);
  ASSERT_TRUE(t0.flow);
  EXPECT_LT(t1.n_visible, t0.n_visible - 5);
  const fs::path yaml =
      fs::temp_directory_path() / ("stereoflow_arm_" + std::to_string(::getpid()) + ".yaml");
  write_scene_yaml(yaml, armed);
  const YAML::Node y = YAML::LoadFile(yaml.string());
  ASSERT_TRUE(y["plain_arm"]);
  EXPECT_DOUBLE_EQ(y["plain_arm"]["centre"][0].as<double>(), -0.10);
  fs::remove(yaml);
  write_scene_yaml(yaml, plain);
  EXPECT_FALSE(YAML::LoadFile(yaml.string())["plain_arm"]);
  fs::remove(yaml);
}

TEST(PouringScene, PausesStartAndStopTheFlow) {
  const auto s = pouring_scenario("pauses");
  PouringScene scene(s, 1);
  ASSERT_GE(s.pour_intervals_s.size(), 2u);
  auto flow_at = [&](double t) {
    const int64_t f = static_cast<int64_t>(std::lround(t * scene.fps()));
    return scene.truth(f).flow;
  };
  for (const auto& iv : s.pour_intervals_s) EXPECT_TRUE(flow_at(0.5 * (iv[0] + iv[1])));
  for (size_t i = 0; i + 1 < s.pour_intervals_s.size(); ++i) {
    // The tail has fallen ~0.25 s after the pour stops.
    const double gap_mid = 0.5 * (s.pour_intervals_s[i][1] + s.pour_intervals_s[i + 1][0]);
    if (s.pour_intervals_s[i + 1][0] - s.pour_intervals_s[i][1] > 0.5) {
      EXPECT_FALSE(flow_at(gap_mid));
    }
  }
}

TEST(PouringScene, PlannerRequestsFollowTheOpening) {
  PouringScene scene(pouring_scenario("water_path", 2.0), 1);
  const auto req = scene.planner_requests();
  ASSERT_GT(req.size(), 10u);
  EXPECT_EQ(req.front().kind, ControlEntry::Kind::kSetCameraPose);
  for (size_t i = 1; i < req.size(); ++i) {
    EXPECT_GE(req[i].t_ns, req[i - 1].t_ns);
    ASSERT_EQ(req[i].kind, ControlEntry::Kind::kSetRoi);
    ASSERT_EQ(req[i].roi.cones.size(), 2u);
    const RoiCone& up = req[i].roi.cones[0];
    const RoiCone& along = req[i].roi.cones[1];
    EXPECT_EQ(up.apply, RoiApply::kImage);
    EXPECT_EQ(along.apply, RoiApply::kPoints);
    // The paper's 15°, widened to hold the arc of this 0.25 m/s stream (planner_protocol_test).
    EXPECT_GE(up.half_angle_deg, 15);
    EXPECT_LE(up.half_angle_deg, 25);
    EXPECT_DOUBLE_EQ(along.half_angle_deg, 30);
    EXPECT_LT(along.axis[2], -0.8);
    EXPECT_EQ(roi_validate(req[i].roi), "");
  }
  // The truth stream is inside both cones while pouring steadily.
  const int64_t f = 40;
  const TruthRow row = scene.truth(f);
  ASSERT_TRUE(row.flow);
  const ControlEntry* active = nullptr;
  for (const auto& r : req)
    if (r.kind == ControlEntry::Kind::kSetRoi && r.t_ns <= row.t_ns) active = &r;
  ASSERT_NE(active, nullptr);
  EXPECT_TRUE(roi_contains(active->roi, row.avg));
}

TEST(PouringScene, FramesBeyondTheScenarioLoopAndStayMonotonic) {
  PouringScene scene(pouring_scenario("dish", 1.0), 4);
  const int64_t n = scene.frame_count();
  ASSERT_EQ(n, 60);
  EXPECT_GT(scene.capture_time_ns(Side::kLeft, n + 5), scene.capture_time_ns(Side::kLeft, n + 4));
  cv::Mat img;
  scene.render(Side::kLeft, 3 * n + 30, img);
  EXPECT_EQ(img.size(), cv::Size(640, 480));
  // One loop later the scene is where it was (same stream truth), only the clock moved on.
  const TruthRow a = scene.truth(30), b = scene.truth(n + 30);
  EXPECT_EQ(a.flow, b.flow);
  EXPECT_GT(b.t_ns, a.t_ns);
  EXPECT_LT(cv::norm(a.avg - b.avg), 0.01);
}

TEST(PouringScene, BothCamerasRenderConcurrently) {
  PouringScene scene(pouring_scenario("powder_shake", 1.0), 6);
  cv::Mat ref_l, ref_r;
  scene.render(Side::kLeft, 33, ref_l);
  scene.render(Side::kRight, 33, ref_r);
  cv::Mat l, r;
  std::thread tl([&] {
    for (int i = 0; i < 5; ++i) scene.render(Side::kLeft, 33, l);
  });
  std::thread tr([&] {
    for (int i = 0; i < 5; ++i) scene.render(Side::kRight, 33, r);
  });
  tl.join();
  tr.join();
  EXPECT_EQ(cv::norm(l, ref_l, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(r, ref_r, cv::NORM_INF), 0.0);
  EXPECT_GT(cv::norm(l, r, cv::NORM_L1), 0.0);
}

std::string slurp(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), {});
}

TEST(PouringScene, SameSeedWritesByteIdenticalFiles) {
  const fs::path base =
      fs::temp_directory_path() / ("stereoflow_sim_det_" + std::to_string(::getpid()));
  fs::remove_all(base);
  const auto s = pouring_scenario("jelly", 0.25);
  write_pouring_sequence(base / "a", s, 21);
  write_pouring_sequence(base / "b", s, 21);
  int compared = 0;
  for (const auto& e : fs::recursive_directory_iterator(base / "a")) {
    if (!e.is_regular_file()) continue;
    const fs::path rel = fs::relative(e.path(), base / "a");
    ASSERT_TRUE(fs::exists(base / "b" / rel)) << rel;
    EXPECT_EQ(slurp(e.path()), slurp(base / "b" / rel)) << rel;
    ++compared;
  }
  EXPECT_GT(compared, 40);
  fs::remove_all(base);
}

TEST(PouringScene, WrittenSequenceIsReadable) {
  const fs::path dir =
      fs::temp_directory_path() / ("stereoflow_sim_test_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  const auto s = pouring_scenario("water_path", 0.4);
  write_pouring_sequence(dir, s, 9);
  PouringScene scene(s, 9);
  const Sequence seq = open_sequence(dir);
  ASSERT_EQ(static_cast<int64_t>(seq.frames.size()), scene.frame_count());
  EXPECT_EQ(seq.calib.image_size, cv::Size(640, 480));
  EXPECT_NEAR(seq.calib.baseline_m(), 0.0958, 0.001);
  EXPECT_LT(cv::norm(seq.calib.T_world_camera - scene.calibration().T_world_camera), 1e-9);
  for (size_t i = 0; i < seq.frames.size(); ++i) {
    EXPECT_EQ(seq.frames[i].t_left_ns, scene.capture_time_ns(Side::kLeft, static_cast<int64_t>(i)));
    EXPECT_EQ(seq.frames[i].t_right_ns,
              scene.capture_time_ns(Side::kRight, static_cast<int64_t>(i)));
  }
  cv::Mat img, ref;
  read_gray(dir / seq.frames[10].left, img, seq.calib.image_size);
  scene.render(Side::kLeft, 10, ref);
  EXPECT_EQ(cv::norm(img, ref, cv::NORM_INF), 0.0);
  const auto truth = read_truth(dir / "truth.csv");
  ASSERT_EQ(truth.size(), seq.frames.size());
  for (size_t i = 0; i < truth.size(); ++i) {
    EXPECT_EQ(truth[i].t_ns, seq.frames[i].t_left_ns);
    const auto pts =
        read_points_csv(dir / "truth_points" / cv::format("%06d.csv", static_cast<int>(i)));
    EXPECT_EQ(truth[i].flow, pts.size() >= 3u) << i;
  }
  const auto control = load_control_script(dir / "control.yaml");
  EXPECT_EQ(control.size(), scene.planner_requests().size());
  const YAML::Node y = YAML::LoadFile((dir / "scene.yaml").string());
  EXPECT_EQ(y["scenario"].as<std::string>(), "water_path");
  EXPECT_EQ(y["seed"].as<uint64_t>(), 9u);
  EXPECT_DOUBLE_EQ(y["receiver"]["radius_m"].as<double>(), 0.05);
  EXPECT_EQ(y["rim_polyline"].size(), 36u);
  EXPECT_LT(y["avg_z_min"].as<double>(), y["avg_z_max"].as<double>());
  // The parameters a family draws are recorded (here the reference member's).
  EXPECT_EQ(y["path"].size(), s.path.size());
  EXPECT_NEAR(y["path"][0]["t"][1].as<double>(), s.path[0].t1_s, 1e-8);  // 8 digits written
  EXPECT_EQ(y["source_container"]["shape"].as<std::string>(), "cylinder");
  EXPECT_DOUBLE_EQ(y["rig"]["baseline_m"].as<double>(), 0.0958);
  EXPECT_NEAR(y["rig"]["distance_m"].as<double>(), 0.362, 0.001);
  EXPECT_EQ(y["receiver"]["look"].as<std::string>(), "white");
  EXPECT_DOUBLE_EQ(y["materials"]["dish_opacity"].as<double>(), 0.35);
  EXPECT_EQ(y["structure"]["mat_contrast"].as<double>(), 0.0);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace stereoflow
