// Dense disparity of a rectified pair from OpenCV's block matchers, sub-pixel, with the
// left-right consistency check of the depth-flow paper (§3.2): the matcher's own (one run,
// default) or an explicit one on two matcher runs.
#pragma once

#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

namespace stereoflow {

/// Disparity value of pixels without a trustworthy match.
inline constexpr float kInvalidDisparity = -1.0f;
/// True for a disparity that can be triangulated (strictly positive, not the invalid mark).
inline bool is_valid_disparity(float d_px) { return d_px > 0.0f; }

/// Dense disparity d = u_left - u_right of the rectified left image (CV_32F, pixels, sub-pixel
/// 1/16 px from the matcher), invalid pixels set to kInvalidDisparity.
///
/// The paper's "box-filter SAD with consistency checking" is StereoBM plus a left-right check;
/// StereoSGBM is offered for accuracy. By default the check is the matcher's own
/// (matcher_disp12_max_diff: one pass, the right disparity derived from the left pass's
/// costs). The explicit check (left_right_check) takes the right-image disparity from a
/// second run of the same matcher on the horizontally mirrored pair (mirroring turns the right
/// image into a valid "left" input), so both maps have the same quality, at twice the cost.
/// docs/algorithms/depth_flow.md compares the two. All buffers are members and reused; not
/// thread-safe (one instance per pipeline).
class Disparity {
 public:
  enum class Matcher { kBM, kSGBM };

  struct Params {
    /// kBM is the paper's correlation stereo (and fast); kSGBM is more accurate, ~3x slower.
    Matcher matcher = Matcher::kBM;
    /// Disparity search range in px (multiple of 16). 64 covers 0.9 m at f = 500 px, B = 0.12 m.
    /// DepthFlowPipeline derives it (and min_disparity) from its working depth range.
    int num_disparities = 64;
    /// Smallest disparity searched, px.
    int min_disparity = 0;
    /// Correlation window side in px (odd). 0 = the matcher's default: 15 for BM (the paper's
    /// W = 15), 5 for SGBM.
    int block_size = 0;
    /// Best cost must beat the second best by this percentage (0 disables).
    int uniqueness_ratio = 10;
    /// BM only: minimum summed texture in the window; weaker windows are invalid.
    int texture_threshold = 10;
    /// Speckle filter: largest blob (px) of similar disparity to remove, 0 disables.
    int speckle_window_size = 100;
    /// Speckle filter: disparity variation (px) inside one blob.
    int speckle_range_px = 2;
    /// Prefilter clip (BM x-Sobel normalisation / SGBM gradient clip).
    int pre_filter_cap = 31;
    /// SGBM smoothness penalties; 0 = 8*cn*bs^2 and 32*cn*bs^2 (OpenCV's sample).
    int P1 = 0, P2 = 0;
    /// SGBM mode (cv::StereoSGBM::MODE_SGBM, MODE_HH, MODE_SGBM_3WAY, MODE_HH4).
    int sgbm_mode = cv::StereoSGBM::MODE_SGBM_3WAY;
    /// The matcher's own left-right check (OpenCV's disp12MaxDiff, px; -1 disables), the
    /// default check: both matchers derive the right image's disparity from the left pass's
    /// costs (per right pixel, the disparity of the lowest-cost left pixel that lands there)
    /// and reject left pixels whose disparity differs from it by more than this
    /// (cv::validateDisparity). One matcher pass: half the cost of the explicit check below,
    /// and weaker (docs/algorithms/depth_flow.md has the measured difference).
    int matcher_disp12_max_diff = 1;
    /// Run the explicit left-right consistency check (paper §3.2) on a second, mirrored
    /// matcher pass (off by default: it doubles the cost of disparity, the pipeline's critical
    /// path). With it on, set matcher_disp12_max_diff = -1 for the earlier default (two matcher
    /// passes).
    bool left_right_check = false;
    /// Largest |d_left(u) - d_right(u - d_left(u))| in px that still counts as consistent.
    float left_right_max_diff_px = 1.0f;
    /// Pad both images by num_disparities replicated columns on the left before matching, so
    /// the matcher also answers for the first num_disparities columns (OpenCV leaves them
    /// invalid even where the match lies inside the image). With the mirrored run this also
    /// fills the right border of the right disparity, which the left-right check needs.
    bool pad_borders = true;
    /// Run the two matcher passes of the left-right check (left image, mirrored right image)
    /// as two tasks on OpenCV's pool, each with its own matcher instance. The result is the
    /// same as running them one after the other (tests/core/disparity_test.cpp). Inside an
    /// outer cv::parallel_for_ (DepthFlowPipeline) OpenCV runs them serially.
    bool parallel_passes = true;
    /// Compute the left-right margin of every valid disparity (left_right_margin()).
    bool compute_margin = true;
  };

  Disparity();
  explicit Disparity(const Params& params);

  /// left, right: rectified CV_8UC1 of the same size. disparity_px: CV_32F output, reused.
  /// Throws InputError on empty, mistyped or mismatched inputs.
  void process(const cv::Mat& left, const cv::Mat& right, cv::Mat& disparity_px);

  /// The right image's disparity (u_left = u_right + d) of the last process() call when the
  /// left-right check ran; empty otherwise. CV_32F, invalid marked.
  const cv::Mat& right_disparity() const { return right_disp_; }
  /// Left-right consistency margin of the last call, CV_8UC1: 255 * (1 - e / limit) for a
  /// valid disparity whose left-right difference is e (0 where invalid), with the limit and
  /// the right disparity of the check in use: the explicit check's mirrored pass, or, for the
  /// matcher's own check, the right disparity the left map implies (each right pixel takes the
  /// largest left disparity landing on it). Empty unless compute_margin.
  const cv::Mat& left_right_margin() const { return margin_; }
  /// Pixels the left-right check rejected in the last call.
  int rejected_by_left_right() const { return rejected_lr_; }
  const Params& params() const { return params_; }
  /// Window side actually used (Params::block_size resolved).
  int block_size() const;

 private:
  // One matcher pass with its own matcher instance and buffers, so the left pass and the
  // mirrored right pass can run concurrently.
  struct Pass {
    cv::Ptr<cv::StereoMatcher> matcher;
    cv::Mat pad_left, pad_right, pad_raw;  // inputs padded on the left, raw CV_16S output
    cv::Mat raw;                           // CV_16S disparity * 16 (a view into pad_raw)
  };
  cv::Ptr<cv::StereoMatcher> create_matcher() const;
  void to_float(const cv::Mat& raw16, cv::Mat& out) const;
  void match(Pass& pass, const cv::Mat& left, const cv::Mat& right);
  void left_pass(const cv::Mat& left, const cv::Mat& right, cv::Mat& disparity_px);
  void right_pass(const cv::Mat& left, const cv::Mat& right);
  int left_right_check(cv::Mat& disparity_px) const;
  void margin_pass(const cv::Mat& disparity_px);

  Params params_;
  Pass pass_[2];                    // [0] left image, [1] mirrored right image
  cv::Mat flip_left_, flip_right_;  // mirrored inputs for the right-image pass
  cv::Mat right_flipped_f_, right_disp_;
  cv::Mat implied_right_, margin_;  // the left map's implied right disparity; the margin
  int rejected_lr_ = 0;
};

}  // namespace stereoflow
