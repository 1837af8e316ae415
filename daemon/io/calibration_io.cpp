#include "daemon/io/calibration_io.hpp"

#include <cmath>
#include <string>

#include "daemon/core/input_error.hpp"
#include "daemon/io/path_check.hpp"

namespace stereoflow {
namespace {

cv::Mat read_matrix(const cv::FileStorage& fs, const std::string& file, const char* key, int rows,
                    int cols, bool required) {
  const cv::FileNode node = fs[key];
  if (node.empty()) {
    if (required) throw InputError(file + ": " + key, "missing key");
    return {};
  }
  cv::Mat m;
  try {
    node >> m;
  } catch (const cv::Exception& e) {
    throw InputError(file + ": " + key, "not an opencv-matrix");
  }
  if (m.empty()) throw InputError(file + ": " + key, "not an opencv-matrix");
  m.convertTo(m, CV_64F);
  if (rows > 0 && cols > 0 && m.total() == static_cast<size_t>(rows * cols)) m = m.reshape(1, rows);
  if ((rows > 0 && m.rows != rows) || (cols > 0 && m.cols != cols)) {
    throw InputError(file + ": " + key, "expected a " + std::to_string(rows) + "x" +
                                            std::to_string(cols) + " matrix, got " +
                                            std::to_string(m.rows) + "x" + std::to_string(m.cols));
  }
  for (auto it = m.begin<double>(); it != m.end<double>(); ++it)
    if (!std::isfinite(*it)) throw InputError(file + ": " + key, "contains NaN or infinity");
  return m;
}

cv::Mat read_distortion(const cv::FileStorage& fs, const std::string& file, const char* key) {
  cv::Mat d = read_matrix(fs, file, key, 0, 0, true);
  d = d.reshape(1, 1);
  const int n = d.cols;
  if (n != 4 && n != 5 && n != 8 && n != 12 && n != 14)
    throw InputError(file + ": " + key,
                     "expected 4, 5, 8, 12 or 14 coefficients, got " + std::to_string(n));
  return d.clone();
}

int read_int(const cv::FileStorage& fs, const std::string& file, const char* key) {
  const cv::FileNode node = fs[key];
  if (node.empty()) throw InputError(file + ": " + key, "missing key");
  if (!node.isInt()) throw InputError(file + ": " + key, "expected an integer");
  const int v = static_cast<int>(node);
  if (v <= 0 || v > 16384) throw InputError(file + ": " + key, "out of range (1..16384)");
  return v;
}

}  // namespace

StereoCalibration load_calibration(const std::filesystem::path& path) {
  const std::string file = path.string();
  if (const std::string why = file_problem(path); !why.empty()) throw InputError(file, why);
  cv::FileStorage fs;
  try {
    if (!fs.open(file, cv::FileStorage::READ)) throw InputError(file, "cannot open or parse");
  } catch (const cv::Exception& e) {
    throw InputError(file, std::string("cannot parse: ") + e.err);
  }
  StereoCalibration c;
  c.image_size = {read_int(fs, file, "image_width"), read_int(fs, file, "image_height")};
  c.K1 = cv::Matx33d(read_matrix(fs, file, "K1", 3, 3, true));
  c.K2 = cv::Matx33d(read_matrix(fs, file, "K2", 3, 3, true));
  c.D1 = read_distortion(fs, file, "D1");
  c.D2 = read_distortion(fs, file, "D2");
  c.R = cv::Matx33d(read_matrix(fs, file, "R", 3, 3, true));
  const cv::Mat T = read_matrix(fs, file, "T", 3, 1, true);
  c.T = cv::Vec3d(T.at<double>(0), T.at<double>(1), T.at<double>(2));
  const cv::Mat Tw = read_matrix(fs, file, "T_world_camera", 4, 4, false);
  if (!Tw.empty()) c.T_world_camera = cv::Matx44d(Tw);
  const cv::FileNode model = fs["model"];
  if (!model.empty()) {
    const std::string m = model.isString() ? static_cast<std::string>(model) : "";
    if (m == "pinhole") {
      c.model = LensModel::kPinhole;
    } else if (m == "fisheye") {
      c.model = LensModel::kFisheye;
    } else {
      throw InputError(file + ": model", "expected \"pinhole\" or \"fisheye\"");
    }
  }
  if (c.model == LensModel::kFisheye && (c.D1.cols != 4 || c.D2.cols != 4))
    throw InputError(file + ": D1/D2", "the fisheye model takes exactly 4 coefficients");
  if (c.baseline_m() <= 0) throw InputError(file + ": T", "baseline must be non-zero");
  return c;
}

void save_calibration(const std::filesystem::path& path, const StereoCalibration& c) {
  const std::string file = path.string();
  cv::FileStorage fs(file, cv::FileStorage::WRITE | cv::FileStorage::FORMAT_YAML);
  if (!fs.isOpened()) throw InputError(file, "cannot open for writing");
  fs << "image_width" << c.image_size.width << "image_height" << c.image_size.height;
  fs << "model" << (c.model == LensModel::kFisheye ? "fisheye" : "pinhole");
  fs << "K1" << cv::Mat(c.K1) << "D1" << c.D1 << "K2" << cv::Mat(c.K2) << "D2" << c.D2;
  fs << "R" << cv::Mat(c.R) << "T" << cv::Mat(c.T);
  fs << "T_world_camera" << cv::Mat(c.T_world_camera);
}

}  // namespace stereoflow
