#include "daemon/io/calibration_io.hpp"

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "daemon/core/input_error.hpp"

namespace stereoflow {
namespace {

std::filesystem::path temp_file(const char* name) {
  auto dir = std::filesystem::temp_directory_path() / ("sf_calib_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return dir / name;
}

TEST(CalibrationIo, RoundTripKeepsEveryField) {
  StereoCalibration c;
  c.image_size = {640, 480};
  c.K1 = {185, 0, 320, 0, 186, 240, 0, 0, 1};
  c.K2 = {187, 0, 318, 0, 188, 242, 0, 0, 1};
  c.D1 = (cv::Mat_<double>(1, 5) << -0.2, 0.05, 0.001, -0.002, 0.0);
  c.D2 = (cv::Mat_<double>(1, 5) << -0.21, 0.04, 0.0, 0.001, 0.0);
  c.T = {-0.096, 0.001, 0.002};
  c.T_world_camera(0, 3) = 0.5;
  const auto path = temp_file("rt.yaml");
  save_calibration(path, c);
  const StereoCalibration r = load_calibration(path);
  EXPECT_EQ(r.image_size, c.image_size);
  EXPECT_LT(cv::norm(cv::Mat(r.K1), cv::Mat(c.K1)), 1e-9);
  EXPECT_LT(cv::norm(cv::Mat(r.K2), cv::Mat(c.K2)), 1e-9);
  EXPECT_LT(cv::norm(r.D1, c.D1), 1e-12);
  EXPECT_LT(cv::norm(r.T - c.T), 1e-12);
  EXPECT_DOUBLE_EQ(r.T_world_camera(0, 3), 0.5);
  EXPECT_EQ(r.model, LensModel::kPinhole);
}

TEST(CalibrationIo, MissingKeyIsNamed) {
  const auto path = temp_file("missing.yaml");
  std::ofstream(path) << "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n";
  try {
    load_calibration(path);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("K1"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(path.string()), std::string::npos) << e.what();
  }
}

TEST(CalibrationIo, MissingFileIsAnInputError) {
  EXPECT_THROW(load_calibration("/nonexistent/calib.yaml"), InputError);
}

}  // namespace
}  // namespace stereoflow
