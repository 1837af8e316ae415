// The evaluator's detection scores on a hand-made truth/result pair with known answers: the
// false-positive rate over every no-flow frame (before, between and after pours), the
// exclusion around truth changes, and the flow-on / flow-off latencies (first of three
// consecutive rows in the new state; censored when never reached), and the split of the point
// errors into image and range errors.
#include "daemon/tools/evaluator.hpp"

#include <filesystem>
#include <fstream>
#include <sstream>

#include <unistd.h>

#include <gtest/gtest.h>

#include "daemon/core/rectification.hpp"
#include "daemon/io/calibration_io.hpp"
#include "daemon/io/sequence.hpp"
#include "daemon/sim/pouring_scene.hpp"
#include "daemon/tools/results_io.hpp"

namespace stereoflow {
namespace {

namespace fs = std::filesystem;

constexpr int64_t kPeriodNs = 20'000'000;  // 50 rows per second: 0.1 s is exactly 5 rows

// Truth: no flow 0–29, flow 30–89, no flow 90–119, flow 120–149.
bool truth_flow(int i) { return (i >= 30 && i < 90) || i >= 120; }
// Results: false flow at 5 and 6; flow at 33, not 34, then 35–91; never again.
bool result_flow(int i) { return i == 5 || i == 6 || i == 33 || (i >= 35 && i <= 91); }

class EvaluatorTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("stereoflow_eval_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_ / "seq");
    fs::create_directories(dir_ / "out");
    save_calibration(dir_ / "seq" / "calib.yaml", pouring_rig_calibration());
    std::vector<TruthRow> truth;
    ResultsWriter results(dir_ / "out" / "results.csv");
    for (int i = 0; i < 150; ++i) {
      TruthRow t;
      t.index = i;
      t.t_ns = 1'000'000'000 + i * kPeriodNs;
      t.flow = truth_flow(i);
      t.avg = {0.01, 0.02, 0.15};
      t.n_visible = t.flow ? 40 : 0;
      truth.push_back(t);
      ResultRow r;
      r.index = i;
      r.t_ns = t.t_ns;
      r.flow = result_flow(i);
      r.n_points = r.flow ? 100 : 0;
      r.avg = t.avg;
      results.add(r);
    }
    write_truth(dir_ / "seq" / "truth.csv", truth);
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

TEST_F(EvaluatorTest, FalsePositiveRateCountsEveryNoFlowFrameAwayFromAChange) {
  const EvalReport r = evaluate_run(dir_ / "seq", dir_ / "out");
  EXPECT_EQ(r.frames, 150);
  // Changes at rows 30, 90, 120; rows within 5 of each are excluded (33 rows).
  EXPECT_EQ(r.excluded, 33);
  // No flow: rows 0–24 (before the pour) and 96–114 (the pause).
  EXPECT_EQ(r.truth_no_flow_frames, 25 + 19);
  EXPECT_DOUBLE_EQ(r.false_positive_rate, 2.0 / 44.0);
  // Flow: rows 36–84 (all detected) and 126–149 (none).
  EXPECT_EQ(r.truth_flow_frames, 49 + 24);
  EXPECT_DOUBLE_EQ(r.recall, 49.0 / 73.0);
}

TEST_F(EvaluatorTest, LatenciesRunToTheFirstOfThreeRowsInTheNewState) {
  const EvalReport r = evaluate_run(dir_ / "seq", dir_ / "out");
  // Flow on at 30: 33 alone does not count, 35–37 do: 5 rows. At 120: never, watched to 149.
  ASSERT_EQ(r.flow_on.latencies_s.size(), 2u);
  EXPECT_NEAR(r.flow_on.latencies_s[0], 0.100, 1e-9);
  EXPECT_NEAR(r.flow_on.latencies_s[1], 0.580, 1e-9);
  EXPECT_EQ(r.flow_on.censored, 1);
  EXPECT_NEAR(r.flow_on.p95_s, 0.580, 1e-9);
  // Flow off at 90: results stop after 91, so 92–94 confirm: 2 rows.
  ASSERT_EQ(r.flow_off.latencies_s.size(), 1u);
  EXPECT_NEAR(r.flow_off.latencies_s[0], 0.040, 1e-9);
  EXPECT_EQ(r.flow_off.censored, 0);
  EXPECT_NEAR(r.flow_off.median_s, 0.040, 1e-9);
  EXPECT_NEAR(r.flow_off.p95_s, 0.040, 1e-9);
}

TEST_F(EvaluatorTest, ReportsCarryTheLatencies) {
  const EvalReport r = evaluate_run(dir_ / "seq", dir_ / "out");
  const std::string json = report_json(r);
  EXPECT_NE(json.find("\"flow_on_latency_s\":[0.1000,0.5800]"), std::string::npos) << json;
  EXPECT_NE(json.find("\"flow_off_latency_s\":[0.0400]"), std::string::npos) << json;
  EXPECT_NE(json.find("\"flow_on_censored\":1"), std::string::npos) << json;
  EXPECT_NE(json.find("\"flow_off_latency_p95_s\":0.0400"), std::string::npos) << json;
  EXPECT_NE(json.find("\"false_positive_rate\":0.0455"), std::string::npos) << json;
  EXPECT_EQ(json.back(), '}');
  const std::string text = format_report(r);
  EXPECT_NE(text.find("flow-on latency     median 580 ms, p95 580 ms (2 events, 1 censored)"),
            std::string::npos)
      << text;
  EXPECT_NE(text.find("flow-off latency    median 40 ms, p95 40 ms (1 events, 0 censored)"),
            std::string::npos)
      << text;
}

TEST(FlowLatency, NoChangeNoEvent) {
  std::vector<FlowStateRow> rows;
  for (int i = 0; i < 10; ++i) rows.push_back({i * kPeriodNs, true, i > 3});
  const FlowLatency on = flow_latency(rows, true, 3);
  EXPECT_TRUE(on.latencies_s.empty());
  EXPECT_TRUE(std::isnan(on.p95_s));
}

TEST(FlowLatency, AStateShorterThanTheConfirmationIsNoEvent) {
  // Truth: flow 0–5, none 6–7 (two rows), flow 8–9 (two rows, the end).
  std::vector<FlowStateRow> rows;
  for (int i = 0; i < 10; ++i) rows.push_back({i * kPeriodNs, i < 6 || i > 7, true});
  EXPECT_TRUE(flow_latency(rows, false, 3).latencies_s.empty());
  EXPECT_TRUE(flow_latency(rows, true, 3).latencies_s.empty());
  EXPECT_EQ(flow_latency(rows, false, 2).latencies_s.size(), 1u);
}

// Point errors split against the truth point nearest in the image: result points moved 5 mm
// farther along their truth point's ray from the left camera and 2 mm across it (horizontally,
// the truth a vertical line of points 2 mm apart) read a range error of +5 mm and an image
// error of 2 mm (at the point's range), whatever the 3D nearest point says.
TEST_F(EvaluatorTest, PointErrorsSplitIntoImageAndRange) {
  const StereoCalibration calib = pouring_rig_calibration();
  const cv::Point3f C(static_cast<float>(calib.T_world_camera(0, 3)),
                      static_cast<float>(calib.T_world_camera(1, 3)),
                      static_cast<float>(calib.T_world_camera(2, 3)));
  fs::create_directories(dir_ / "seq" / "truth_points");
  fs::create_directories(dir_ / "out" / "points");
  std::vector<cv::Point3f> truth, result;
  for (int k = 0; k < 50; ++k)
    truth.emplace_back(0.01f, 0.02f, 0.10f + 0.002f * static_cast<float>(k));
  for (const cv::Point3f& q : truth) {
    const cv::Point3f r = (q - C) * (1.0f / static_cast<float>(cv::norm(q - C)));
    cv::Point3f s(-r.y, r.x, 0.f);
    s *= 1.0f / static_cast<float>(cv::norm(s));
    result.push_back(q + r * 0.005f + s * 0.002f);
  }
  write_points_csv(dir_ / "seq" / "truth_points" / "000040.csv", truth);
  write_points_csv(dir_ / "out" / "points" / "000040.csv", result);
  const EvalReport r = evaluate_run(dir_ / "seq", dir_ / "out");
  ASSERT_TRUE(r.has_points);
  EXPECT_EQ(r.points_scored, 50);
  EXPECT_NEAR(r.point_range_error_median_m, 0.005, 1e-4);
  EXPECT_NEAR(r.point_range_error_median_abs_m, 0.005, 1e-4);
  EXPECT_NEAR(r.point_image_error_median_m, 0.002, 1e-4);
  EXPECT_NE(report_json(r).find("\"point_range_error_median_m\":0.005"), std::string::npos)
      << report_json(r);
}

// Result points moved along their rays to a disparity 0.5 px larger than the truth's (f·B/z in
// the rectified left camera) read a disparity error of +0.5 px; the per-point CSV carries it,
// and the truth's sideways image velocity from the frame before.
TEST_F(EvaluatorTest, PointDisparityErrorAndItsPerPointCsv) {
  const StereoCalibration calib = pouring_rig_calibration();
  const Rectifier rect(calib);
  const double fb = rect.focal_px() * rect.baseline_m();
  const cv::Matx44d T = calib.T_world_camera;
  const cv::Point3f C(static_cast<float>(T(0, 3)), static_cast<float>(T(1, 3)),
                      static_cast<float>(T(2, 3)));
  const cv::Matx44d Tinv = T.inv();
  auto rectified = [&](const cv::Point3f& q) {
    const cv::Vec4d c = Tinv * cv::Vec4d(q.x, q.y, q.z, 1.0);
    return rect.R1() * cv::Vec3d(c[0], c[1], c[2]);
  };
  fs::create_directories(dir_ / "seq" / "truth_points");
  fs::create_directories(dir_ / "out" / "points");
  constexpr double kDelta = 0.5;
  std::vector<cv::Point3f> truth[2], result;
  for (int k = 0; k < 50; ++k) {
    truth[0].emplace_back(0.01f, 0.02f, 0.10f + 0.002f * static_cast<float>(k));
    truth[1].emplace_back(0.01f, 0.025f, 0.10f + 0.002f * static_cast<float>(k));  // 5 mm sideways
  }
  for (const cv::Point3f& q : truth[1]) {
    const double z = rectified(q)[2];
    const double scale = 1.0 / (1.0 + kDelta * z / fb);  // z' = f B / (f B / z + delta)
    result.push_back(C + (q - C) * static_cast<float>(scale));
  }
  write_points_csv(dir_ / "seq" / "truth_points" / "000040.csv", truth[0]);
  write_points_csv(dir_ / "seq" / "truth_points" / "000041.csv", truth[1]);
  write_points_csv(dir_ / "out" / "points" / "000040.csv", truth[0]);
  write_points_csv(dir_ / "out" / "points" / "000041.csv", result);
  EvalOptions opt;
  opt.point_errors_csv = dir_ / "out" / "point_errors.csv";
  const EvalReport r = evaluate_run(dir_ / "seq", dir_ / "out", opt);
  ASSERT_EQ(r.points_scored, 100);
  EXPECT_NEAR(r.point_disparity_error_median_abs_px, kDelta,
              1e-3);  // nearest rank: 50 exact, 50 off
  std::ifstream f(opt.point_errors_csv);
  std::string line;
  ASSERT_TRUE(std::getline(f, line));
  EXPECT_EQ(line,
            "index,t_ns,u_px,v_px,disparity_px,disparity_error_px,range_error_m,truth_du_dt_px_s");
  int rows40 = 0, rows41 = 0;
  while (std::getline(f, line)) {
    std::stringstream ss(line);
    std::string c[8];
    for (auto& x : c) std::getline(ss, x, ',');
    const double de = std::stod(c[5]);
    if (c[0] == "40") {
      ++rows40;
      EXPECT_NEAR(de, 0.0, 1e-3) << line;
      EXPECT_EQ(c[7], "nan") << "no frame before 40 was scored: " << line;
      continue;
    }
    ++rows41;
    EXPECT_NEAR(de, kDelta, 1e-3) << line;
    // The truth point of this row one frame earlier: its rectified u then and now.
    const double v = std::stod(c[3]);
    const cv::Matx34d& P = rect.P1();
    double best = 1e9, du = 0;
    for (int k = 0; k < 50; ++k) {
      const cv::Vec3d a = rectified(truth[0][static_cast<size_t>(k)]),
                      b = rectified(truth[1][static_cast<size_t>(k)]);
      const double vb = P(1, 1) * b[1] / b[2] + P(1, 2);
      if (std::abs(vb - v) < best) {
        best = std::abs(vb - v);
        du = P(0, 0) * (b[0] / b[2] - a[0] / a[2]);
      }
    }
    ASSERT_NE(c[7], "nan") << line;
    EXPECT_NEAR(std::stod(c[7]), du / (kPeriodNs * 1e-9),
                0.1 * std::abs(du) / (kPeriodNs * 1e-9) + 10.0)
        << line;
  }
  EXPECT_EQ(rows40, 50);
  EXPECT_EQ(rows41, 50);
  EXPECT_NE(report_json(r).find("\"point_disparity_error_median_px\":"), std::string::npos);
}

}  // namespace
}  // namespace stereoflow
