#include "daemon/tools/stereo_calibrator.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <map>
#include <optional>
#include <set>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/core/input_error.hpp"
#include "daemon/core/rectification.hpp"

namespace stereoflow {
namespace fs = std::filesystem;
namespace {

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

bool is_image(const fs::path& p) {
  static const std::set<std::string> kExt = {".jpg",  ".jpeg", ".png", ".bmp", ".tif",
                                             ".tiff", ".pgm",  ".ppm", ".webp"};
  return fs::is_regular_file(p) && kExt.count(lower(p.extension().string())) > 0;
}

/// The last run of digits in `s` as a number, if any: left03 and left3 are the same view.
std::optional<long> last_number(const std::string& s) {
  auto end = s.find_last_of("0123456789");
  if (end == std::string::npos) return std::nullopt;
  auto begin = end;
  while (begin > 0 && std::isdigit(static_cast<unsigned char>(s[begin - 1]))) --begin;
  const std::string digits = s.substr(begin, std::min<size_t>(end - begin + 1, 15));
  return std::stol(digits);
}

/// Sort/match key of an image: its number when it has one, else the text itself.
struct Key {
  std::optional<long> number;
  std::string text;
  bool operator<(const Key& o) const {
    if (number.has_value() != o.number.has_value()) return number.has_value();
    if (number && *number != *o.number) return *number < *o.number;
    return text < o.text;
  }
};

/// Numbered names match by number alone (L_0003 and R_3 are one pair).
Key key_of(const std::string& rest) {
  auto n = last_number(rest);
  return Key{n, n ? std::string() : lower(rest)};
}

/// Reports numbers missing inside the range of numbered pairs (OpenCV's sample set has no 10).
void report_gaps(const std::set<long>& present, std::vector<std::string>& problems) {
  if (present.size() < 2) return;
  const long lo = *present.begin(), hi = *present.rbegin();
  if (hi - lo > 10000) return;  // sparse numbering (timestamps): gaps mean nothing
  for (long n = lo; n <= hi; ++n)
    if (!present.count(n))
      problems.push_back("pair number " + std::to_string(n) +
                         " is missing: neither a left nor a right image carries it");
}

CalibrationPairList pair_by_key(const std::map<Key, fs::path>& left,
                                const std::map<Key, fs::path>& right,
                                const std::string& left_prefix, const std::string& right_prefix) {
  CalibrationPairList out;
  std::set<long> numbers;
  for (const auto& [k, path] : left) {
    if (k.number) numbers.insert(*k.number);
    auto it = right.find(k);
    if (it == right.end()) {
      out.problems.push_back(left_prefix + path.filename().string() + " has no right image");
      continue;
    }
    out.pairs.push_back({left_prefix + path.filename().string() + " + " + right_prefix +
                             it->second.filename().string(),
                         path, it->second});
  }
  for (const auto& [k, path] : right) {
    if (k.number) numbers.insert(*k.number);
    if (!left.count(k))
      out.problems.push_back(right_prefix + path.filename().string() + " has no left image");
  }
  report_gaps(numbers, out.problems);
  return out;
}

CalibrationPairList pairs_from_subdirs(const fs::path& dir) {
  std::map<Key, fs::path> left, right;
  for (const auto& e : fs::directory_iterator(dir / "left"))
    if (is_image(e.path())) left[key_of(e.path().stem().string())] = e.path();
  for (const auto& e : fs::directory_iterator(dir / "right"))
    if (is_image(e.path())) right[key_of(e.path().stem().string())] = e.path();
  return pair_by_key(left, right, "left/", "right/");
}

CalibrationPairList pairs_from_flat_dir(const fs::path& dir) {
  std::map<Key, fs::path> left, right;
  for (const auto& e : fs::directory_iterator(dir)) {
    if (!is_image(e.path())) continue;
    const std::string stem = e.path().stem().string();
    const std::string l = lower(stem);
    if (l.rfind("left", 0) == 0) left[key_of(stem.substr(4))] = e.path();
    if (l.rfind("right", 0) == 0) right[key_of(stem.substr(5))] = e.path();
  }
  return pair_by_key(left, right, "", "");
}

CalibrationPairList pairs_from_list(const fs::path& list, const std::vector<fs::path>& fallback) {
  const std::string file = list.string();
  cv::FileStorage store;
  try {
    if (!store.open(file, cv::FileStorage::READ)) throw InputError(file, "cannot open or parse");
  } catch (const cv::Exception& e) {
    throw InputError(file, std::string("not a directory nor a cv::FileStorage list: ") + e.err);
  }
  const cv::FileNode node = store["imagelist"];
  if (node.empty() || !node.isSeq()) throw InputError(file + ": imagelist", "missing sequence");
  std::vector<std::string> names;
  for (const auto& n : node) {
    if (!n.isString()) throw InputError(file + ": imagelist", "entries must be strings");
    names.push_back(static_cast<std::string>(n));
  }
  if (names.size() % 2 != 0)
    throw InputError(file + ": imagelist", "odd number of entries (" +
                                               std::to_string(names.size()) +
                                               "); expected alternating left, right");
  std::vector<fs::path> dirs{list.parent_path()};
  dirs.insert(dirs.end(), fallback.begin(), fallback.end());
  auto resolve = [&](const std::string& name) -> std::optional<fs::path> {
    const fs::path p(name);
    if (p.is_absolute()) return fs::exists(p) ? std::optional(p) : std::nullopt;
    for (const auto& d : dirs)
      if (fs::exists(d / p)) return d / p;
    return std::nullopt;
  };
  CalibrationPairList out;
  std::set<long> numbers;
  for (size_t i = 0; i < names.size(); i += 2) {
    const std::string name = names[i] + " + " + names[i + 1];
    if (auto n = last_number(fs::path(names[i]).stem().string())) numbers.insert(*n);
    const auto l = resolve(names[i]), r = resolve(names[i + 1]);
    if (!l || !r) {
      out.problems.push_back(name + ": " + (!l ? names[i] : names[i + 1]) + " not found");
      continue;
    }
    out.pairs.push_back({name, *l, *r});
  }
  report_gaps(numbers, out.problems);
  return out;
}

std::vector<cv::Point3f> board_points(cv::Size board, double square_m) {
  std::vector<cv::Point3f> pts;
  pts.reserve(static_cast<size_t>(board.area()));
  for (int i = 0; i < board.height; ++i)
    for (int j = 0; j < board.width; ++j)
      pts.emplace_back(static_cast<float>(j * square_m), static_cast<float>(i * square_m), 0.f);
  return pts;
}

/// Per-view reprojection RMS of a fisheye stereo model (fisheye::stereoCalibrate in OpenCV 4.6
/// reports no per-view errors): the left board pose is estimated from the left view, the right
/// pose follows from R, T, so a bad extrinsic shows up in the right error.
void fisheye_view_errors(const StereoCalibration& c, const std::vector<cv::Point3f>& obj,
                         const std::vector<cv::Point2f>& l, const std::vector<cv::Point2f>& r,
                         double& rms_l, double& rms_r) {
  std::vector<cv::Point2f> norm;
  cv::fisheye::undistortPoints(l, norm, c.K1, c.D1);
  cv::Vec3d rvec, tvec;
  cv::solvePnP(obj, norm, cv::Matx33d::eye(), cv::noArray(), rvec, tvec);
  cv::Matx33d Rl;
  cv::Rodrigues(rvec, Rl);
  const cv::Matx33d Rr = c.R * Rl;
  const cv::Vec3d tr = c.R * tvec + c.T;
  cv::Vec3d rvec_r;
  cv::Rodrigues(Rr, rvec_r);
  std::vector<cv::Point2f> pl, pr;
  cv::fisheye::projectPoints(obj, pl, rvec, tvec, c.K1, c.D1);
  cv::fisheye::projectPoints(obj, pr, rvec_r, tr, c.K2, c.D2);
  double sl = 0, sr = 0;
  for (size_t i = 0; i < obj.size(); ++i) {
    const cv::Point2f dl = pl[i] - l[i], dr = pr[i] - r[i];
    sl += dl.dot(dl);
    sr += dr.dot(dr);
  }
  rms_l = std::sqrt(sl / static_cast<double>(obj.size()));
  rms_r = std::sqrt(sr / static_cast<double>(obj.size()));
}

/// Sum of |y_left - y_right| of corresponding points undistorted and rectified with `rect`
/// (rl, rr receive the rectified points).
double sum_abs_dy(const StereoCalibration& c, const Rectifier& rect,
                  const std::vector<cv::Point2f>& l, const std::vector<cv::Point2f>& r,
                  std::vector<cv::Point2f>& rl, std::vector<cv::Point2f>& rr) {
  if (c.model == LensModel::kFisheye) {
    cv::fisheye::undistortPoints(l, rl, c.K1, c.D1, rect.R1(), rect.P1());
    cv::fisheye::undistortPoints(r, rr, c.K2, c.D2, rect.R2(), rect.P2());
  } else {
    cv::undistortPoints(l, rl, c.K1, c.D1, rect.R1(), rect.P1());
    cv::undistortPoints(r, rr, c.K2, c.D2, rect.R2(), rect.P2());
  }
  double s = 0;
  for (size_t i = 0; i < rl.size(); ++i) s += std::abs(rl[i].y - rr[i].y);
  return s;
}

}  // namespace

CalibrationPairList find_calibration_pairs(const fs::path& input,
                                           const std::vector<fs::path>& fallback_dirs) {
  if (!fs::exists(input)) throw InputError(input.string(), "no such file or directory");
  CalibrationPairList out;
  if (fs::is_directory(input)) {
    out = fs::is_directory(input / "left") && fs::is_directory(input / "right")
              ? pairs_from_subdirs(input)
              : pairs_from_flat_dir(input);
  } else {
    out = pairs_from_list(input, fallback_dirs);
  }
  return out;
}

StereoCalibrator::StereoCalibrator(const Params& params) : params_(params) {
  if (params.board.width < 2 || params.board.height < 2)
    throw InputError("board", "needs at least 2x2 inner corners");
  if (!(params.square_m > 0)) throw InputError("square", "must be > 0 metres");
  if (params.min_pairs < 1) throw InputError("min-pairs", "must be >= 1");
}

bool StereoCalibrator::detect_board(const cv::Mat& gray, std::vector<cv::Point2f>& corners) const {
  corners.clear();
  bool found = false;
  cv::Mat scaled;
  // Small boards in large images are found more reliably upscaled (as OpenCV's sample does).
  for (int scale = 1; scale <= std::max(1, params_.max_detection_scale) && !found; ++scale) {
    const cv::Mat* img = &gray;
    if (scale > 1) {
      cv::resize(gray, scaled, cv::Size(), scale, scale, cv::INTER_LINEAR);
      img = &scaled;
    }
    found = cv::findChessboardCorners(*img, params_.board, corners,
                                      cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE);
    if (found && scale > 1)
      for (auto& p : corners) p *= 1.0f / static_cast<float>(scale);
  }
  if (!found) return false;
  const int w = params_.subpix_half_window_px;
  cv::cornerSubPix(gray, corners, cv::Size(w, w), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 30, 0.01));
  return true;
}

StereoCalibrator::Result StereoCalibrator::calibrate(
    const std::vector<CalibrationPair>& pairs) const {
  std::vector<PairReport> reports;
  std::vector<std::string> names;
  std::vector<std::vector<cv::Point2f>> left, right;
  std::vector<size_t> report_of_view;
  cv::Size size;
  for (const auto& pair : pairs) {
    PairReport rep;
    rep.name = pair.name;
    const cv::Mat l = cv::imread(pair.left.string(), cv::IMREAD_GRAYSCALE);
    const cv::Mat r = cv::imread(pair.right.string(), cv::IMREAD_GRAYSCALE);
    std::vector<cv::Point2f> cl, cr;
    if (l.empty() || r.empty()) {
      rep.reason = "cannot read " + (l.empty() ? pair.left : pair.right).string();
    } else if (l.size() != r.size() || (!size.empty() && l.size() != size)) {
      rep.reason = "image size " + std::to_string(l.cols) + "x" + std::to_string(l.rows) +
                   (l.size() != r.size() ? " differs between left and right"
                                         : " differs from the first pair's");
    } else {
      const bool fl = detect_board(l, cl), fr = detect_board(r, cr);
      if (!fl || !fr) {
        rep.reason = std::string("board not found in ") +
                     (!fl && !fr ? "left and right images" : (!fl ? "left image" : "right image"));
      } else {
        size = l.size();
        rep.used = true;
        names.push_back(pair.name);
        left.push_back(std::move(cl));
        right.push_back(std::move(cr));
        report_of_view.push_back(reports.size());
      }
    }
    reports.push_back(std::move(rep));
  }
  if (static_cast<int>(left.size()) < params_.min_pairs) {
    throw InputError("pairs",
                     "only " + std::to_string(left.size()) + " of " + std::to_string(pairs.size()) +
                         " pairs show the " + std::to_string(params_.board.width) + "x" +
                         std::to_string(params_.board.height) + " board in both images; at least " +
                         std::to_string(params_.min_pairs) + " are needed");
  }
  Result res = calibrate_corners(size, names, left, right);
  // Merge the per-view results of the used pairs back into the report of every input pair.
  for (size_t v = 0; v < report_of_view.size(); ++v) reports[report_of_view[v]] = res.pairs[v];
  if (res.best_pair >= 0) res.best_pair = static_cast<int>(report_of_view[res.best_pair]);
  res.pairs = std::move(reports);
  res.pairs_found = static_cast<int>(pairs.size());
  return res;
}

StereoCalibrator::Result StereoCalibrator::calibrate_corners(
    cv::Size image_size, const std::vector<std::string>& names,
    const std::vector<std::vector<cv::Point2f>>& left,
    const std::vector<std::vector<cv::Point2f>>& right) const {
  const int n = static_cast<int>(left.size());
  if (right.size() != left.size() || names.size() != left.size())
    throw InputError("calibrate_corners", "left, right and names differ in length");
  if (n < params_.min_pairs)
    throw InputError("pairs", "only " + std::to_string(n) + " usable pairs; at least " +
                                  std::to_string(params_.min_pairs) + " are needed");
  const size_t corners = static_cast<size_t>(params_.board.area());
  for (int v = 0; v < n; ++v)
    if (left[v].size() != corners || right[v].size() != corners)
      throw InputError(names[v], "corner count does not match the board size");
  const std::vector<std::vector<cv::Point3f>> obj(n, board_points(params_.board, params_.square_m));
  const cv::TermCriteria crit(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 100, 1e-5);

  Result res;
  StereoCalibration& c = res.calibration;
  c.image_size = image_size;
  c.model = params_.model;
  cv::Mat K1 = cv::Mat::eye(3, 3, CV_64F), K2 = cv::Mat::eye(3, 3, CV_64F), D1, D2, R, T;
  cv::Mat per_view;
  try {
    if (params_.model == LensModel::kFisheye) {
      // fisheye::stereoCalibrate needs intrinsics to start from; calibrate each camera first.
      const int cam_flags = cv::fisheye::CALIB_RECOMPUTE_EXTRINSIC | cv::fisheye::CALIB_FIX_SKEW;
      D1 = cv::Mat::zeros(1, 4, CV_64F);
      D2 = cv::Mat::zeros(1, 4, CV_64F);
      cv::fisheye::calibrate(obj, left, image_size, K1, D1, cv::noArray(), cv::noArray(), cam_flags,
                             crit);
      cv::fisheye::calibrate(obj, right, image_size, K2, D2, cv::noArray(), cv::noArray(),
                             cam_flags, crit);
      const int stereo_flags = params_.strategy == CalibrationStrategy::kPerCameraFixed
                                   ? cv::fisheye::CALIB_FIX_INTRINSIC
                                   : cv::fisheye::CALIB_USE_INTRINSIC_GUESS | cam_flags;
      res.rms_px = cv::fisheye::stereoCalibrate(obj, left, right, K1, D1, K2, D2, image_size, R, T,
                                                stereo_flags, crit);
    } else {
      int model_flags = 0;
      if (params_.fix_aspect_ratio) model_flags |= cv::CALIB_FIX_ASPECT_RATIO;
      if (params_.zero_tangent_dist) model_flags |= cv::CALIB_ZERO_TANGENT_DIST;
      if (params_.rational_model) model_flags |= cv::CALIB_RATIONAL_MODEL;
      if (params_.fix_k3_k5) model_flags |= cv::CALIB_FIX_K3 | cv::CALIB_FIX_K4 | cv::CALIB_FIX_K5;
      int stereo_flags = model_flags | cv::CALIB_USE_INTRINSIC_GUESS;
      if (params_.strategy == CalibrationStrategy::kJoint) {
        K1 = cv::initCameraMatrix2D(obj, left, image_size, 0);
        K2 = cv::initCameraMatrix2D(obj, right, image_size, 0);
        if (params_.same_focal_length) stereo_flags |= cv::CALIB_SAME_FOCAL_LENGTH;
      } else {
        // Aspect ratio fixed at 1 (K starts as identity): square pixels, as USB cameras have.
        cv::calibrateCamera(obj, left, image_size, K1, D1, cv::noArray(), cv::noArray(),
                            model_flags, crit);
        cv::calibrateCamera(obj, right, image_size, K2, D2, cv::noArray(), cv::noArray(),
                            model_flags, crit);
        if (params_.strategy == CalibrationStrategy::kPerCameraFixed)
          stereo_flags = cv::CALIB_FIX_INTRINSIC;
      }
      cv::Mat E, F;
      res.rms_px = cv::stereoCalibrate(obj, left, right, K1, D1, K2, D2, image_size, R, T, E, F,
                                       per_view, stereo_flags, crit);
    }
  } catch (const cv::Exception& e) {
    throw InputError("calibration",
                     std::string("OpenCV could not calibrate these views: ") + e.err);
  }
  c.K1 = cv::Matx33d(K1);
  c.K2 = cv::Matx33d(K2);
  D1.convertTo(c.D1, CV_64F);
  D2.convertTo(c.D2, CV_64F);
  // OpenCV may hand back 14 coefficients of which only the model's first 5 or 8 can be non-zero;
  // keep the file to the model that was fitted.
  const int n_coeffs = params_.model == LensModel::kFisheye ? 4 : (params_.rational_model ? 8 : 5);
  for (cv::Mat* d : {&c.D1, &c.D2}) {
    const cv::Mat row = d->reshape(1, 1);
    *d = row.colRange(0, std::min(n_coeffs, row.cols)).clone();
  }
  c.R = cv::Matx33d(R);
  c.T = cv::Vec3d(T.reshape(1, 3));
  if (!std::isfinite(res.rms_px) || c.baseline_m() <= 0)
    throw InputError("calibration", "the optimisation diverged (no finite solution)");

  const Rectifier rect(c);
  double sum_epi = 0;
  size_t count = 0;
  double best = 1e300;
  std::vector<cv::Point2f> rl, rr;
  for (int v = 0; v < n; ++v) {
    PairReport rep;
    rep.name = names[v];
    rep.used = true;
    if (c.model == LensModel::kFisheye) {
      fisheye_view_errors(c, obj[v], left[v], right[v], rep.rms_left_px, rep.rms_right_px);
    } else {
      rep.rms_left_px = per_view.at<double>(v, 0);
      rep.rms_right_px = per_view.at<double>(v, 1);
    }
    const double s = sum_abs_dy(c, rect, left[v], right[v], rl, rr);
    rep.epipolar_mean_px = s / static_cast<double>(rl.size());
    sum_epi += s;
    count += rl.size();
    if (rep.epipolar_mean_px < best) {
      best = rep.epipolar_mean_px;
      res.best_pair = v;
    }
    res.pairs.push_back(std::move(rep));
  }
  res.epipolar_mean_px = sum_epi / static_cast<double>(count);
  res.pairs_found = n;
  res.pairs_used = n;
  return res;
}

double mean_epipolar_error_px(const StereoCalibration& calib, const std::vector<cv::Point2f>& left,
                              const std::vector<cv::Point2f>& right) {
  if (left.size() != right.size() || left.empty())
    throw InputError("mean_epipolar_error_px", "needs the same, non-zero number of points");
  const Rectifier rect(calib);
  std::vector<cv::Point2f> rl, rr;
  return sum_abs_dy(calib, rect, left, right, rl, rr) / static_cast<double>(left.size());
}

cv::Mat rectified_preview(const StereoCalibration& calib, const cv::Mat& left, const cv::Mat& right,
                          int line_spacing_px) {
  if (left.empty() || right.empty()) throw InputError("preview", "empty image");
  const Rectifier rect(calib);
  cv::Mat gl, gr, l, r, lc, rc, out;
  // The pipeline's Rectifier takes gray frames; the preview shows what the pipeline sees.
  if (left.channels() == 1)
    gl = left;
  else
    cv::cvtColor(left, gl, cv::COLOR_BGR2GRAY);
  if (right.channels() == 1)
    gr = right;
  else
    cv::cvtColor(right, gr, cv::COLOR_BGR2GRAY);
  rect.rectify(Side::kLeft, gl, l);
  rect.rectify(Side::kRight, gr, r);
  cv::cvtColor(l, lc, cv::COLOR_GRAY2BGR);
  cv::cvtColor(r, rc, cv::COLOR_GRAY2BGR);
  cv::hconcat(lc, rc, out);
  const int step = std::max(4, line_spacing_px);
  for (int y = step / 2; y < out.rows; y += step)
    cv::line(out, {0, y}, {out.cols - 1, y}, cv::Scalar(0, 255, 0), 1, cv::LINE_8);
  cv::line(out, {lc.cols, 0}, {lc.cols, out.rows - 1}, cv::Scalar(0, 0, 255), 1);
  return out;
}

}  // namespace stereoflow
