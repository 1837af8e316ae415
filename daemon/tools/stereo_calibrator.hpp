// Stereo calibration from chessboard image pairs: finding the pairs on disk, detecting the
// board, calibrating (pinhole or fisheye) and judging the result the way the pipeline uses it
// (reprojection RMS and the vertical disparity left after rectification).
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/stereo_calibration.hpp"

namespace stereoflow {

/// One left/right image pair on disk. `name` is how the pair is reported
/// ("left03.jpg/right03.jpg").
struct CalibrationPair {
  std::string name;
  std::filesystem::path left;
  std::filesystem::path right;
};

/// Pairs found in an input plus what could not be paired (a file without its partner, a gap in
/// the numbering, a listed file that does not exist), one human-readable line each.
struct CalibrationPairList {
  std::vector<CalibrationPair> pairs;
  std::vector<std::string> problems;
};

/// Finds calibration pairs in `input`, which is either
/// - a directory with left/ and right/ subdirectories (files matched by the number in their
///   name, or by the whole name when they carry none),
/// - a directory with left*.{jpg,png,...} and right*.{...} files (matched by what follows
///   "left"/"right", e.g. left03.jpg with right03.jpg), or
/// - a cv::FileStorage list file with an "imagelist" sequence alternating left and right
///   (OpenCV's stereo_calib.xml). Relative names are looked up in the list file's directory,
///   then in each of `fallback_dirs` (e.g. the opencv-doc data directory).
/// Pairs are sorted by name. Throws InputError when `input` does not exist or a list file is
/// malformed (no imagelist, odd number of entries).
CalibrationPairList find_calibration_pairs(
    const std::filesystem::path& input,
    const std::vector<std::filesystem::path>& fallback_dirs = {});

/// How the intrinsics and extrinsics are estimated; see docs/algorithms/calibration.md for the
/// measurements behind the default.
enum class CalibrationStrategy {
  /// One joint stereoCalibrate from initCameraMatrix2D guesses, with the flags of OpenCV's
  /// stereo_calib sample (fixed aspect ratio, zero tangential distortion, same focal length,
  /// rational model with k3..k5 fixed).
  kJoint,
  /// calibrateCamera per camera first (each camera from all views where it sees the board),
  /// then stereoCalibrate of all parameters starting from those (CALIB_USE_INTRINSIC_GUESS).
  kPerCameraThenJoint,
  /// calibrateCamera per camera, then stereoCalibrate of R, T only (CALIB_FIX_INTRINSIC).
  kPerCameraFixed,
};

/// Calibrates a stereo pair from chessboard views.
class StereoCalibrator {
 public:
  struct Params {
    /// Inner corners of the chessboard (columns x rows), as OpenCV counts them.
    cv::Size board{9, 6};
    /// Side of one chessboard square in metres; sets the scale of T.
    double square_m = 0.025;
    LensModel model = LensModel::kPinhole;
    CalibrationStrategy strategy = CalibrationStrategy::kPerCameraThenJoint;
    /// Pinhole only: model flags of the joint stage. Defaults are OpenCV's stereo_calib sample.
    bool fix_aspect_ratio = true;
    bool zero_tangent_dist = true;
    bool same_focal_length = true;
    /// 8-coefficient rational model; with fix_k3_k5 only k1, k2 and k6 (the denominator) move.
    bool rational_model = true;
    bool fix_k3_k5 = true;
    /// Fewer usable pairs than this is an error: the calibration would be underdetermined or
    /// dominated by one view.
    int min_pairs = 5;
    /// cornerSubPix half window (px) and the sample's try at 2x scale for small boards.
    int subpix_half_window_px = 11;
    int max_detection_scale = 2;
  };

  /// What happened to one pair.
  struct PairReport {
    std::string name;
    bool used = false;
    std::string reason;      ///< why it was skipped (empty when used)
    double rms_left_px = 0;  ///< reprojection RMS of this view, left camera
    double rms_right_px = 0;
    double epipolar_mean_px = 0;  ///< mean |y_left - y_right| of its corners after rectification
  };

  struct Result {
    StereoCalibration calibration;
    double rms_px = 0;            ///< stereoCalibrate's RMS over all corners of both cameras
    double epipolar_mean_px = 0;  ///< mean |y_left - y_right| over all corners after rectification
    int pairs_found = 0;
    int pairs_used = 0;
    std::vector<PairReport> pairs;  ///< in input order, used and skipped
    /// Index into `pairs` of the used pair with the lowest epipolar error (for a preview).
    int best_pair = -1;
  };

  StereoCalibrator() : StereoCalibrator(Params{}) {}
  explicit StereoCalibrator(const Params& params);

  /// Detects the board with sub-pixel corners. Returns false when it is not (fully) visible.
  bool detect_board(const cv::Mat& gray, std::vector<cv::Point2f>& corners) const;

  /// Loads each pair, detects the board in both images and calibrates from the pairs where both
  /// succeed. Pairs whose images cannot be read, differ in size or miss the board are reported
  /// as skipped with the reason. Throws InputError when fewer than min_pairs pairs are usable.
  Result calibrate(const std::vector<CalibrationPair>& pairs) const;

  /// Calibrates from corners already detected (one entry per view, both cameras, same order).
  /// `names` label the views in the per-view report. Throws InputError below min_pairs.
  Result calibrate_corners(cv::Size image_size, const std::vector<std::string>& names,
                           const std::vector<std::vector<cv::Point2f>>& left,
                           const std::vector<std::vector<cv::Point2f>>& right) const;

  const Params& params() const { return params_; }

 private:
  Params params_;
};

/// Mean |y_left - y_right| (px) of corresponding points after undistorting and rectifying them
/// with `calib` exactly as the pipeline's Rectifier does.
double mean_epipolar_error_px(const StereoCalibration& calib, const std::vector<cv::Point2f>& left,
                              const std::vector<cv::Point2f>& right);

/// Rectified side-by-side image of one pair (left | right, BGR) with horizontal lines every
/// `line_spacing_px`, for a person to check that features lie on the same row in both halves.
cv::Mat rectified_preview(const StereoCalibration& calib, const cv::Mat& left, const cv::Mat& right,
                          int line_spacing_px = 24);

}  // namespace stereoflow
