#include "daemon/tools/stereo_calibrator.hpp"

#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/core/input_error.hpp"
#include "daemon/io/calibration_io.hpp"

namespace stereoflow {
namespace {
namespace fs = std::filesystem;

const fs::path kData = STEREOFLOW_OPENCV_DATA_DIR;
const fs::path kTool = fs::path(STEREOFLOW_BINARY_DIR) / "daemon/tools/stereoflow-calibrate";

#define SKIP_WITHOUT_DATA()                                                         \
  if (!fs::exists(kData / "stereo_calib.xml") || !fs::exists(kData / "left01.jpg")) \
  GTEST_SKIP() << "opencv-doc sample data not found in " << kData << " (apt-get install opencv-doc)"

/// A fresh temporary directory removed at the end of the test.
struct TempDir {
  fs::path path;
  TempDir() {
    path = fs::temp_directory_path() /
           ("stereo_calibrator_test_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~TempDir() { fs::remove_all(path); }
};

std::string two_digits(int i) { return (i < 10 ? "0" : "") + std::to_string(i); }

struct RunResult {
  int exit_code;
  std::string output;
};

RunResult run_tool(const std::string& args, const fs::path& dir) {
  const fs::path log = dir / "tool.log";
  const std::string cmd = kTool.string() + " " + args + " > " + log.string() + " 2>&1";
  const int status = std::system(cmd.c_str());
  std::ifstream in(log);
  std::stringstream ss;
  ss << in.rdbuf();
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, ss.str()};
}

bool any_contains(const std::vector<std::string>& lines, const std::string& what) {
  for (const auto& l : lines)
    if (l.find(what) != std::string::npos) return true;
  return false;
}

TEST(StereoCalibrator, OpenCvSampleListMeetsAccuracy) {
  SKIP_WITHOUT_DATA();
  const CalibrationPairList list = find_calibration_pairs(kData / "stereo_calib.xml");
  ASSERT_EQ(list.pairs.size(), 13u);
  EXPECT_TRUE(any_contains(list.problems, "pair number 10 is missing")) << "pair 10 not reported";
  const StereoCalibrator::Result res = StereoCalibrator().calibrate(list.pairs);
  EXPECT_EQ(res.pairs_found, 13);
  EXPECT_EQ(res.pairs_used, 13);
  EXPECT_LE(res.rms_px, 0.70);
  EXPECT_LT(res.epipolar_mean_px, 0.5);
  // The sample rig's cameras sit side by side: the baseline is mostly along x.
  EXPECT_GT(std::abs(res.calibration.T[0]), 0.9 * res.calibration.baseline_m());
  ASSERT_EQ(res.pairs.size(), 13u);
  for (const auto& rep : res.pairs) {
    EXPECT_TRUE(rep.used) << rep.name;
    EXPECT_GT(rep.rms_left_px, 0.0) << rep.name;
    EXPECT_LT(rep.rms_left_px, 2.0) << rep.name;
    EXPECT_LT(rep.epipolar_mean_px, 1.0) << rep.name;
  }
}

TEST(StereoCalibrator, JointStrategyReproducesOpenCvSample) {
  SKIP_WITHOUT_DATA();
  StereoCalibrator::Params p;
  p.strategy = CalibrationStrategy::kJoint;
  const auto res =
      StereoCalibrator(p).calibrate(find_calibration_pairs(kData / "stereo_calib.xml").pairs);
  // OpenCV's stereo_calib sample reports 0.634 with these flags.
  EXPECT_NEAR(res.rms_px, 0.634, 0.02);
  EXPECT_LT(res.epipolar_mean_px, 0.5);
  EXPECT_EQ(res.calibration.D1.cols, 8);  // rational model
}

TEST(StereoCalibrator, DirectoryReportsSkippedPairsByName) {
  SKIP_WITHOUT_DATA();
  const CalibrationPairList list = find_calibration_pairs(kData);
  // left01..14 without 10, plus the unnumbered left.jpg/right.jpg stereo-matching pair.
  ASSERT_EQ(list.pairs.size(), 14u);
  EXPECT_TRUE(any_contains(list.problems, "pair number 10 is missing"));
  EXPECT_EQ(list.pairs.front().name, "left01.jpg + right01.jpg");

  TempDir tmp;
  for (int i = 1; i <= 5; ++i)
    for (const char* side : {"left", "right"})
      fs::copy_file(kData / (side + two_digits(i) + ".jpg"),
                    tmp.path / (side + two_digits(i) + ".jpg"));
  // Pair 06: the right image has no board (blurred into a blank).
  fs::copy_file(kData / "left06.jpg", tmp.path / "left06.jpg");
  cv::Mat blank = cv::imread((kData / "right06.jpg").string(), cv::IMREAD_GRAYSCALE);
  cv::blur(blank, blank, cv::Size(61, 61));
  cv::imwrite((tmp.path / "right06.jpg").string(), blank);
  // A left image without its partner.
  fs::copy_file(kData / "left07.jpg", tmp.path / "left07.jpg");

  const CalibrationPairList small = find_calibration_pairs(tmp.path);
  ASSERT_EQ(small.pairs.size(), 6u);
  EXPECT_TRUE(any_contains(small.problems, "left07.jpg has no right image"));
  const auto res = StereoCalibrator().calibrate(small.pairs);
  EXPECT_EQ(res.pairs_found, 6);
  EXPECT_EQ(res.pairs_used, 5);
  ASSERT_EQ(res.pairs.size(), 6u);
  EXPECT_EQ(res.pairs[5].name, "left06.jpg + right06.jpg");
  EXPECT_FALSE(res.pairs[5].used);
  EXPECT_EQ(res.pairs[5].reason, "board not found in right image");
}

TEST(StereoCalibrator, SubdirectoriesMatchByNumber) {
  SKIP_WITHOUT_DATA();
  TempDir tmp;
  fs::create_directories(tmp.path / "left");
  fs::create_directories(tmp.path / "right");
  for (int i : {1, 2, 3}) {
    fs::copy_file(kData / ("left0" + std::to_string(i) + ".jpg"),
                  tmp.path / "left" / ("L_000" + std::to_string(i) + ".jpg"));
    fs::copy_file(kData / ("right0" + std::to_string(i) + ".jpg"),
                  tmp.path / "right" / ("R_" + std::to_string(i) + ".jpg"));
  }
  fs::copy_file(kData / "right04.jpg", tmp.path / "right" / "R_4.jpg");
  const CalibrationPairList list = find_calibration_pairs(tmp.path);
  ASSERT_EQ(list.pairs.size(), 3u);
  EXPECT_EQ(list.pairs[1].left.filename(), "L_0002.jpg");
  EXPECT_EQ(list.pairs[1].right.filename(), "R_2.jpg");
  EXPECT_TRUE(any_contains(list.problems, "right/R_4.jpg has no left image"));
}

TEST(StereoCalibrator, TooFewPairsIsAnError) {
  SKIP_WITHOUT_DATA();
  TempDir tmp;
  const fs::path list = tmp.path / "three.xml";
  {
    cv::FileStorage fs(list.string(), cv::FileStorage::WRITE);
    fs << "imagelist"
       << "[";
    for (int i = 1; i <= 3; ++i)
      fs << ("left0" + std::to_string(i) + ".jpg") << ("right0" + std::to_string(i) + ".jpg");
    fs << "]";
  }
  // Names resolve through the fallback directory, as for OpenCV's own list file.
  const CalibrationPairList pairs = find_calibration_pairs(list, {kData});
  ASSERT_EQ(pairs.pairs.size(), 3u);
  EXPECT_THROW(StereoCalibrator().calibrate(pairs.pairs), InputError);

  const RunResult run = run_tool(
      list.string() + " --data-dir " + kData.string() + " --out " + (tmp.path / "c.yaml").string(),
      tmp.path);
  EXPECT_EQ(run.exit_code, 2) << run.output;
  EXPECT_NE(run.output.find("at least 5 are needed"), std::string::npos) << run.output;
  EXPECT_FALSE(fs::exists(tmp.path / "c.yaml"));
}

TEST(StereoCalibrator, MalformedListIsAnInputError) {
  TempDir tmp;
  const fs::path odd = tmp.path / "odd.yaml";
  {
    cv::FileStorage fs(odd.string(), cv::FileStorage::WRITE);
    fs << "imagelist"
       << "["
       << "a.jpg"
       << "b.jpg"
       << "c.jpg"
       << "]";
  }
  EXPECT_THROW(find_calibration_pairs(odd), InputError);
  EXPECT_THROW(find_calibration_pairs(tmp.path / "nope.xml"), InputError);
  std::ofstream(tmp.path / "garbage.txt") << "not a list\n";
  EXPECT_THROW(find_calibration_pairs(tmp.path / "garbage.txt"), InputError);
}

TEST(StereoCalibrator, ToolWritesLoadableCalibrationAndPreview) {
  SKIP_WITHOUT_DATA();
  TempDir tmp;
  const fs::path out = tmp.path / "calib.yaml", png = tmp.path / "preview.png";
  const RunResult run =
      run_tool((kData / "stereo_calib.xml").string() + " --board 9x6 --square 0.025 --out " +
                   out.string() + " --preview " + png.string(),
               tmp.path);
  ASSERT_EQ(run.exit_code, 0) << run.output;
  EXPECT_NE(run.output.find("pairs used: 13 of 13"), std::string::npos) << run.output;
  EXPECT_NE(run.output.find("pair number 10 is missing"), std::string::npos) << run.output;
  EXPECT_NE(run.output.find("mean epipolar error after rectification"), std::string::npos);
  const StereoCalibration c = load_calibration(out);
  EXPECT_EQ(c.image_size, cv::Size(640, 480));
  EXPECT_EQ(c.model, LensModel::kPinhole);
  EXPECT_GT(c.K1(0, 0), 300.0);
  EXPECT_LT(c.K1(0, 0), 900.0);
  // 25 mm squares: the sample rig's baseline is a few centimetres.
  EXPECT_GT(c.baseline_m(), 0.02);
  EXPECT_LT(c.baseline_m(), 0.3);
  const cv::Mat preview = cv::imread(png.string());
  EXPECT_EQ(preview.size(), cv::Size(1280, 480));
}

TEST(StereoCalibrator, FisheyeModelWritesFourCoefficients) {
  SKIP_WITHOUT_DATA();
  TempDir tmp;
  StereoCalibrator::Params p;
  p.model = LensModel::kFisheye;
  const auto res =
      StereoCalibrator(p).calibrate(find_calibration_pairs(kData / "stereo_calib.xml").pairs);
  EXPECT_EQ(res.calibration.D1.cols, 4);
  EXPECT_LE(res.rms_px, 0.70);
  EXPECT_LT(res.epipolar_mean_px, 0.5);
  save_calibration(tmp.path / "fisheye.yaml", res.calibration);
  const StereoCalibration c = load_calibration(tmp.path / "fisheye.yaml");
  EXPECT_EQ(c.model, LensModel::kFisheye);
  EXPECT_NEAR(
      mean_epipolar_error_px(c, {cv::Point2f(100, 100)}, {cv::Point2f(60, 100)}),
      mean_epipolar_error_px(res.calibration, {cv::Point2f(100, 100)}, {cv::Point2f(60, 100)}),
      1e-6);
}

}  // namespace
}  // namespace stereoflow
